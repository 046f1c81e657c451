# The zoo's TrajNet base continued on a 192-px crop: the input geometry of the real pedestrian -> cyclist
# benchmark (experiments/sdd_ped_to_biker_real.yaml), where every cyclist goal lies inside the input.
#
#   peft-motion pretrain experiments/sdd_trajnet_192.yaml      # resumable: rerun the same command after a kill
#   peft-motion evaluate experiments/sdd_trajnet_192.yaml --checkpoint runs/sdd_trajnet_192/pretrained/model \
#       --split source_test
#
# Why: the crop size is part of the model. On the same 100 TrajNet test windows the 128-px base gives
# 7.53 / 12.73 ADE / FDE at 128 px and 17.60 / 24.54 at 192 px (model_zoo/ynet_sdd_trajnet/README.md).
# Recipe: everything as experiments/sdd_trajnet.yaml (data, split, resize 0.25, x8 augmentation, random batches of
# 10, bf16, channels_last, no clipping) except the crop (192 px = 768 original px, centred 6 steps ahead) and the
# optimisation: it starts from model_zoo/ynet_sdd_trajnet (pretrain.init_from) at Adam 1e-4 for 0.3 epoch
# (about 1,940 steps), x0.1 after 0.2 epoch, validating every 650 steps on top-20 FDE (goals only: a whole-trajectory
# validation of the 424 held-out tracks at 192 px would cost more than the 650 steps between them).
name: sdd_trajnet_192
torch_threads: 2
precision: bf16
channels_last: true
output_dir: runs/sdd_trajnet_192
data:
  dataset: sdd_trajnet
  root: ../shared/data/sdd_trajnet
  horizon: shortterm
  mode: crop
  crop_size: 192
  crop_ahead: 6
  source: {split: train}
  source_test: {split: test}
  source_split: [0.95, 0.05, 0.0]
  missing_scene_maps: skip
  split_seed: 1
model:
  type: ynet
  preset: sdd_shortterm
pretrain:
  init_from: model_zoo/ynet_sdd_trajnet
  epochs: 0.3
  learning_rate: 1.0e-4
  lr_schedule: step
  lr_milestones: [0.2]
  lr_gamma: 0.1
  batch_size: 10
  augment: true
  max_grad_norm: null
  batching: random
  eval_steps: 650
evaluation:
  num_samples: 20
  num_rounds: 3
  val_rounds: 1
  val_metric: fde
