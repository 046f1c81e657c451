# SDD ped -> biker on the SDD videos shipped in ../shared/data (20 of the 60 videos), sized for a 2-core CPU.
# The shared copy has no deathCircle_0 and no single video with enough cyclist windows (deathCircle_2 has 7,
# gates_5 the most with 38), so the target is the cyclists of the five gates videos (119 windows: 20
# validation, 60 test, N_target from the other 39); the source is the pedestrians of every shipped video
# that has a semantic mask (hyang_12/13/14 and nexus_10 have none), as the paper pretrains on pedestrians
# of all scenes.
# Paper settings kept: adaptation learning rates per method, MoSA rank 3, Adam, batch 10, N_target 10/20/30,
# the first-N rule, step-decay/early-stop values, top-20 metrics in original pixels (authors' convention).
# CPU-sized (as experiments/demo.yaml, see there): crop mode (64 px at resize 0.0625 instead of whole scenes
# at 0.25, so that a cyclist's 12-step future, median 400 px, stays inside the crop), a narrower network,
# 8 adaptation epochs, pretraining 6 epochs of at most 400 windows at 1e-3, 20 validation / 60 test windows
# (paper: 80 / 500), one sampling round at test time, 3 seeds.
name: sdd_ped_to_biker_cpu
output_dir: runs/sdd_ped_to_biker_cpu
torch_threads: 1
workers: 2
data:
  dataset: sdd
  root: ../shared/data/sdd
  horizon: shortterm
  mode: crop
  crop_size: 64
  source:
    labels: [Pedestrian]
    scenes: [deathCircle_2, gates_2, gates_5, gates_6, gates_7, gates_8, hyang_7, hyang_8, hyang_9, nexus_3,
             nexus_4, nexus_5, quad_0, quad_1, quad_2, quad_3]
  target: {labels: [Biker], scenes: [gates]}
  source_split: [0.7, 0.1, 0.2]
  target_val: 20
  target_test: 60
  n_target_rule: first
  split_seed: 1
model:
  type: ynet
  preset: sdd_shortterm
  overrides:
    resize_factor: 0.0625
    encoder_channels: [16, 16, 32, 32, 32]
    decoder_channels: [32, 32, 32, 16, 16]
pretrain:
  # transformers' default clipping, kept so that the tables measured with it stand (the authors do not clip)
  max_grad_norm: 1.0
  epochs: 6
  max_train_windows: 400
  learning_rate: 1.0e-3
  batch_size: 10
adapt:
  # transformers' default clipping, kept so that the tables measured with it stand (the authors do not clip)
  max_grad_norm: 1.0
  epochs: 8
  early_stop: 30
  batch_size: 10
  lr_schedule: step
  lr_milestones: [20]
  n_target: [10, 20, 30]
  seeds: [1, 2, 3]
  methods:
    full: {learning_rate: 5.0e-5}
    encoder: {learning_rate: 5.0e-4}
    parallel: {learning_rate: 5.0e-5}
    mosa: {learning_rate: 3.0e-3, r: 3}
evaluation:
  num_samples: 20
  num_rounds: 1
  plot_scenes: 4
