# inD, motion style transfer across scenes (paper Table 1, right): Y-Net on pedestrians of scenes 2, 3, 4
# (long term, 5 + 30), adapted to pedestrians of scene 1, 40 validation windows. Constant learning rate,
# 300 epochs, no early stop (the scripts' 3000), MoSA lr 5e-3 (scripts/inD/ped2ped_scene234to1/ynet).
# data.root holds the inD recordings (XX_tracks.csv, XX_tracksMeta.csv, XX_recordingMeta.csv,
# XX_background.png, directly or under data/). Real inD has no label masks: set data.segmentation to the
# authors' inD_segmentation.pth (segmentation_trust_pickle: true for their pickled file, only if you trust
# it), or put masks/scene<N>_mask.png beside the recordings. Long-term pedestrians are not speed-filtered.
name: ind_scenes234_to_1
output_dir: runs/ind_scenes234_to_1
data:
  dataset: ind
  root: ../shared/data/ind
  horizon: longterm
  mode: scene
  source: {labels: [pedestrian], scenes: [scene2, scene3, scene4]}
  target: {labels: [pedestrian], scenes: [scene1]}
  target_val: 40
  target_test: 0.2
  n_target_rule: first
  # segmentation: ../shared/data/ind/inD_segmentation.pth
  # segmentation_trust_pickle: true
model:
  type: ynet
  preset: ind_longterm
pretrain:
  epochs: 300
  learning_rate: 1.0e-4
  augment: true
adapt:
  epochs: 300
  early_stop: null
  lr_schedule: constant
  n_target: [10, 20, 30]
  seeds: [1, 2, 3, 4, 5]
  methods:
    full: {learning_rate: 5.0e-5}
    encoder: {learning_rate: 5.0e-4, selection_window: 9}
    parallel: {learning_rate: 5.0e-5, selection_window: 9}
    mosa: {learning_rate: 5.0e-3, r: 1, selection_window: 9}
evaluation:
  num_samples: 20
  num_rounds: 3
