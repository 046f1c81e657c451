# The SDD TrajNet benchmark (Y-Net, PECNet, ... report on it): pretrain Y-Net on the 30 masked train videos
# of the TrajNet split (nexus_2 has no mask: left out, as Y-Net does), evaluate top-20 ADE/FDE in original
# pixels on all 2,829 test tracks, with and without TTST.
#
#   peft-motion pretrain experiments/sdd_trajnet.yaml          # resumable: rerun the same command after a kill
#   peft-motion evaluate experiments/sdd_trajnet.yaml --checkpoint runs/sdd_trajnet/pretrained/model \
#       --split source_test [--ttst]
#
# A recipe for a 2-core CPU (the authors train on the whole scene at resize 0.25 on a GPU):
# - the authors' resize 0.25 and masks, but a 128 x 128 crop (512 original px) centred 6 steps ahead of the
#   last observed position along the observed velocity: the whole future of 99.3 % of the test tracks lies
#   inside it (95.2 % when centred on the last position); see model_zoo/ynet_sdd_trajnet/README.md.
# - the authors' x8 rotation / flip augmentation; batches drawn at random over all videos (crops of one
#   size batch fine; the authors group by scene only because their whole scenes differ in size).
# - Adam 3e-4 (the authors' 1e-4 for whole scenes; a crop's heatmap is 16x smaller), x0.1 after 2 epochs,
#   2.5 epochs (about 16,140 steps); no gradient clipping (as the authors); predictor bias -log(128^2) so that
#   training starts below the BCE plateau.
# - bf16 autocast and channels_last (this CPU has AMX-BF16; see bench/bench_precision.py).
name: sdd_trajnet
torch_threads: 2
precision: bf16
channels_last: true
output_dir: runs/sdd_trajnet
data:
  dataset: sdd_trajnet
  root: ../shared/data/sdd_trajnet      # masks from ../shared/data/sdd/masks (data.masks to change)
  horizon: shortterm
  mode: crop
  crop_size: 128
  crop_ahead: 6
  source: {split: train}
  source_test: {split: test}
  source_split: [0.95, 0.05, 0.0]        # 5 % of the train tracks for validation; the test set is the test split
  missing_scene_maps: skip               # nexus_2 (491 train tracks) has no mask
  split_seed: 1
model:
  type: ynet
  preset: sdd_shortterm
  overrides:
    predictor_bias_init: -9.704          # -log(128 * 128)
pretrain:
  epochs: 2.5
  learning_rate: 3.0e-4
  lr_schedule: step
  lr_milestones: [2.0]
  lr_gamma: 0.1
  batch_size: 10
  augment: true
  max_grad_norm: null
  batching: random
  eval_steps: 1500
evaluation:
  num_samples: 20
  num_rounds: 3
  val_rounds: 1
