# SDD, modular adaptation across agent motion: Y-Net-Mod pretrained on slow cyclists of deathCircle_0, 1 and 3
# (the scripts' avg_vel/dc_013; average speed 0.5-3.5 px/frame), adapted to fast ones (4-8) with N_target = 20,
# 50 validation windows.
# MoSA on the scene (S), agent-motion (A) and fusion (F) encoders and their combinations, rank 2,
# lr 5e-4; FT 5e-5; early stop 30, step decay at 20, seeds 1-3 (scripts/sdd/biker_low_to_high).
name: sdd_biker_slow_to_fast
output_dir: runs/sdd_biker_slow_to_fast
data:
  dataset: sdd
  root: ../shared/data/sdd
  horizon: shortterm
  mode: scene
  crop_size: 256
  source: {labels: [Biker], scenes: [deathCircle_0, deathCircle_1, deathCircle_3], speed: [0.5, 3.5]}
  target: {labels: [Biker], scenes: [deathCircle_0, deathCircle_1, deathCircle_3], speed: [4.0, 8.0]}
  source_split: [0.7, 0.1, 0.2]
  target_val: 50
  target_test: 0.2
  n_target_rule: first
model:
  type: ynet_mod
  preset: sdd_shortterm
  overrides: {n_fusion: 2}
pretrain:
  epochs: 100
  learning_rate: 5.0e-5
  augment: true
adapt:
  epochs: 100
  early_stop: 30
  lr_schedule: step
  lr_milestones: [20]
  n_target: [20]
  seeds: [1, 2, 3]
  methods:
    full: {learning_rate: 5.0e-5}
    mosa_S: {method: mosa, learning_rate: 5.0e-4, r: 2, groups: S}
    mosa_A: {method: mosa, learning_rate: 5.0e-4, r: 2, groups: A}
    mosa_F: {method: mosa, learning_rate: 5.0e-4, r: 2, groups: F}
    mosa_S+F: {method: mosa, learning_rate: 5.0e-4, r: 2, groups: S+F}
    mosa_A+F: {method: mosa, learning_rate: 5.0e-4, r: 2, groups: A+F}
    mosa_S+A+F: {method: mosa, learning_rate: 5.0e-4, r: 2, groups: S+A+F}
evaluation:
  num_samples: 20
  num_rounds: 3
