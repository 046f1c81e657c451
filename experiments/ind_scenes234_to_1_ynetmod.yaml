# inD, scenes 2, 3, 4 -> 1 pedestrians with Y-Net-Mod (the modular "scene" experiment): the same data as
# ind_scenes234_to_1.yaml (long term, 5 + 30), FT 5e-5, ET 5e-4 on the scene, motion and fusion encoders,
# MoSA rank 1 lr 5e-3 on the encoder groups S / A / F and their combinations, 300 epochs, constant rate
# (scripts/inD/ped2ped_scene234to1/ynetmod; their tune_mosa_S_F.sh is a copy of tune_mosa_A.sh, here S+F
# means S+F). Data root and scene maps as in ind_scenes234_to_1.yaml.
name: ind_scenes234_to_1_ynetmod
output_dir: runs/ind_scenes234_to_1_ynetmod
data:
  dataset: ind
  root: ../shared/data/ind
  horizon: longterm
  mode: scene
  source: {labels: [pedestrian], scenes: [scene2, scene3, scene4]}
  target: {labels: [pedestrian], scenes: [scene1]}
  target_val: 20                # the paper and the scripts validate on 20
  target_test: 0.2
  n_target_rule: first
  # segmentation: ../shared/data/ind/inD_segmentation.pth
  # segmentation_trust_pickle: true
model:
  type: ynet_mod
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
    encoder: {learning_rate: 5.0e-4}
    mosa_S: {method: mosa, learning_rate: 5.0e-3, r: 1, groups: S, selection_window: 9}
    mosa_A: {method: mosa, learning_rate: 5.0e-3, r: 1, groups: A, selection_window: 9}
    mosa_F: {method: mosa, learning_rate: 5.0e-3, r: 1, groups: F, selection_window: 9}
    mosa_S+F: {method: mosa, learning_rate: 5.0e-3, r: 1, groups: S+F, selection_window: 9}
    mosa_A+F: {method: mosa, learning_rate: 5.0e-3, r: 1, groups: A+F, selection_window: 9}
    mosa_S+A+F: {method: mosa, learning_rate: 5.0e-3, r: 1, groups: S+A+F, selection_window: 9}
evaluation:
  num_samples: 20
  num_rounds: 3
