# inD, modular adaptation across agents: Y-Net-Mod trained on cars of scene 1 (short term, 8 + 12), adapted
# to trucks/buses of scene 1 with N_target = 20 and 40 validation windows; windows slower than 0.2 px/frame
# on average (observed part) are filtered out, as the authors' car_filter / truck_bus_filter sets. FT 5e-5,
# MoSA rank 1 lr 1e-3 on the encoder groups; 300 epochs, constant learning rate
# (scripts/inD/scene1_car_to_truck/ynetmod). data.root holds the inD recordings (XX_tracks.csv, ...,
# XX_background.png, directly or under data/). Real inD has no label masks: set data.segmentation to the
# authors' inD_segmentation.pth (with segmentation_trust_pickle: true for their pickled file, only if you
# trust it), or put masks/scene1_mask.png beside the recordings.
name: ind_car_to_truck
output_dir: runs/ind_car_to_truck
data:
  dataset: ind
  root: ../shared/data/ind
  horizon: shortterm
  mode: scene
  source: {labels: [car], scenes: [scene1], min_avg_speed: 0.2}
  target: {labels: [truck_bus], scenes: [scene1], min_avg_speed: 0.2}
  # segmentation: ../shared/data/ind/inD_segmentation.pth
  # segmentation_trust_pickle: true
  target_val: 40
  target_test: 0.2
model:
  type: ynet_mod
  preset: ind_shortterm
pretrain:
  epochs: 300
  learning_rate: 1.0e-4
adapt:
  epochs: 300
  early_stop: null
  lr_schedule: constant
  n_target: [20]
  seeds: [1, 2, 3]
  methods:
    full: {learning_rate: 5.0e-5}
    mosa_S: {method: mosa, learning_rate: 1.0e-3, r: 1, groups: S, selection_window: 9}
    mosa_A: {method: mosa, learning_rate: 1.0e-3, r: 1, groups: A, selection_window: 9}
    mosa_F: {method: mosa, learning_rate: 1.0e-3, r: 1, groups: F, selection_window: 9}
    mosa_S+F: {method: mosa, learning_rate: 1.0e-3, r: 1, groups: S+F, selection_window: 9}
    mosa_A+F: {method: mosa, learning_rate: 1.0e-3, r: 1, groups: A+F, selection_window: 9}
    mosa_S+A+F: {method: mosa, learning_rate: 1.0e-3, r: 1, groups: S+A+F, selection_window: 9}
evaluation:
  num_samples: 20
  num_rounds: 3
