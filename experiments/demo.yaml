# `make demo`: the whole protocol on the embedded synthetic world, sized for 2 CPU cores (< 15 min).
# Source style: synthetic pedestrians (all videos); target style: synthetic cyclists; Y-Net pretrained on
# the source, then adapted with FT, ET, PA and MoSA at N_target = 10, 20, 30 with three seeds.
#
# What is the paper's and what is CPU-sized:
# - paper: learning rates per method (FT 5e-5, ET 5e-4, PA 5e-5, MoSA 3e-3, rank 3), Adam, batch 10,
#   the step decay (x0.1 after epoch 20) and early stop (30 epochs) settings; top-20 ADE/FDE, authors'
#   convention; selection on validation ADE.
# - CPU-sized: crop mode (a crop_size window around the last observed position instead of the whole
#   scene), resize 0.125 instead of 0.25 (so a cyclist's 12-step future stays inside the crop), a
#   narrower network (encoder 16-16-32-32-32, decoder 32-32-32-16-16), 8 adaptation epochs (so the step
#   decay at epoch 20 and the early stop of 30 never trigger: the schedule is effectively constant), the
#   pretraining rate (see pretrain.learning_rate), a capped pretraining set, 10 validation and 60
#   test windows, one sampling round at test time instead of three.
name: demo
# One intra-op thread: on a busy 2-core machine OpenMP threads that wait on each other made every step
# ~10x slower in our measurements; one thread per process is robust.
torch_threads: 1
# The benchmark's runs are independent: two worker processes, one per core.
workers: 2
output_dir: runs/demo
data:
  dataset: synthetic
  root: runs/demo/world          # generated on first use (peft_motion.data.synthetic.write_world, seed 0)
  synthetic_seed: 0
  horizon: shortterm
  mode: crop
  crop_size: 64
  source: {labels: [Pedestrian]}
  target: {labels: [Biker]}
  source_split: [0.7, 0.1, 0.2]
  target_val: 10
  target_test: 60
  n_target_rule: first
  split_seed: 1
model:
  type: ynet
  preset: sdd_shortterm
  overrides:
    resize_factor: 0.125
    encoder_channels: [16, 16, 32, 32, 32]
    decoder_channels: [32, 32, 32, 16, 16]
pretrain:
  # transformers' default clipping, kept so that the tables measured with it stand (the authors do not clip)
  max_grad_norm: 1.0
  epochs: 6
  max_train_windows: 400
  # CPU-sized: the paper pretrains at 5e-5 for 100 epochs of x8-augmented data (~1e5 steps); in the 240
  # steps here 5e-5 leaves the heatmaps at their initial plateau (loss ~1390 = 2 * 1000 * ln 2, every
  # prediction the same), so pretraining uses 1e-3. The adaptation rates below are the paper's.
  learning_rate: 1.0e-3
  batch_size: 10
  augment: false
adapt:
  # transformers' default clipping, kept so that the tables measured with it stand (the authors do not clip)
  max_grad_norm: 1.0
  epochs: 8
  early_stop: 30
  batch_size: 10
  lr_schedule: step
  lr_milestones: [20]
  lr_gamma: 0.1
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
  val_rounds: 1
  plot_scenes: 4
