# `make demo`: the paper's few-shot protocol on the embedded synthetic world, sized for 2 CPU cores (< 15 min).
# Source style: synthetic pedestrians; target style: synthetic cyclists. The base is the zoo's
# model_zoo/ynet_synthetic_demo (experiments/demo_base.yaml: this world's pedestrians, this data split), which
# forecasts its own domain; the demo adapts it with FT, ET, PA and MoSA at N_target = 10, 20, 30, three seeds,
# and prints the table with the constant-velocity, own-domain and generalization rows.
#
# What is the paper's (the authors' scripts/sdd/ped_to_biker) and what is CPU-sized:
# - paper: learning rates per method (FT 5e-5, ET 5e-4, PA 5e-5, MoSA rank 1 at 3e-3 with the smoothed selection
#   over 9 validations), Adam, batch 10, 100 epochs, early stop 30, x0.1 after epoch 20; top-20 ADE/FDE in
#   original pixels (the authors' convention); model selection on validation.
# - CPU-sized: a narrow network (encoder 16-16-32-32-32, decoder 32-32-32-16-16) at resize 0.125 on a 96-px crop
#   centred 6 steps ahead (every target goal lies inside it), selection on validation FDE (goals only, no
#   trajectory decoding), 10 validation and 60 test windows, one sampling round at test time, 3 seeds.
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
  crop_size: 96
  crop_ahead: 6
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
    predictor_bias_init: -9.129
pretrain:
  checkpoint: model_zoo/ynet_synthetic_demo
adapt:
  max_grad_norm: null             # the authors do not clip
  epochs: 100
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
    mosa: {learning_rate: 3.0e-3, r: 1, selection_window: 9}
evaluation:
  num_samples: 20
  num_rounds: 1
  val_rounds: 1
  val_metric: fde
  plot_scenes: 4
