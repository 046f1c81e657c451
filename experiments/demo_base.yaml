# The demo's pretrained base (model_zoo/ynet_synthetic_demo): the narrow Y-Net of experiments/demo.yaml trained on
# the synthetic pedestrians of the embedded world, long enough to forecast its own domain (the demo then only
# adapts). To rebuild it:
#
#   peft-motion pretrain experiments/demo_base.yaml
#   cp runs/demo_base/pretrained/model/* model_zoo/ynet_synthetic_demo/
#
# Same world, data split and model as experiments/demo.yaml (so the demo's source test windows were never seen);
# every source training window instead of 400, x8 augmentation, Adam 1e-3 with x0.1 after 3 of 4 epochs, no
# gradient clipping, predictor bias -log(96^2); a 96-px crop (768 original px at resize 0.125) centred 6 steps
# ahead, the geometry the demo adapts with (a base trained on one crop geometry forecasts worse on another).
name: demo_base
torch_threads: 1
output_dir: runs/demo_base
data:
  dataset: synthetic
  root: runs/demo/world
  synthetic_seed: 0
  horizon: shortterm
  mode: crop
  crop_size: 96
  crop_ahead: 6                          # centred 6 steps ahead: every demo target goal lies inside the crop
  source: {labels: [Pedestrian]}
  source_split: [0.7, 0.1, 0.2]
  split_seed: 1
model:
  type: ynet
  preset: sdd_shortterm
  overrides:
    resize_factor: 0.125
    encoder_channels: [16, 16, 32, 32, 32]
    decoder_channels: [32, 32, 32, 16, 16]
    predictor_bias_init: -9.129          # -log(96 * 96)
pretrain:
  epochs: 4
  learning_rate: 1.0e-3
  lr_schedule: step
  lr_milestones: [3]
  lr_gamma: 0.1
  batch_size: 10
  augment: true
  max_grad_norm: null
evaluation:
  num_samples: 20
  num_rounds: 1
  val_rounds: 1
