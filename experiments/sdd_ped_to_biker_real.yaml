# SDD pedestrians -> cyclists on the real SDD videos in ../shared/data, from the zoo's TrajNet pedestrian base
# (paper Table 1, left, with the data this workplace has). One command, resumable:
#
#   peft-motion benchmark experiments/sdd_ped_to_biker_real.yaml
#
# Source: model_zoo/ynet_sdd_trajnet_192 (Y-Net pretrained on the pedestrians of the 30 masked TrajNet train
# videos, model_zoo/ynet_sdd_trajnet, then continued on 192-px crops: experiments/sdd_trajnet_192.yaml). Pretraining
# is skipped (pretrain.checkpoint).
# Target: the cyclists (Biker) of every shipped raw SDD video with a mask (16 videos; hyang_12/13/14 and
# nexus_10 have none: left out with a warning): 143 windows of 8 + 12 steps. 40 validation, 73 test, and the
# N_target = 10 / 20 / 30 training windows are the first N ids of the remaining 30 (the authors' rule).
# Geometry: the base's resize 0.25, masks and 192-px crop (768 original px), centred 6 steps ahead as the base was
# trained: every target validation goal lies inside the input, and all but 0 / 2 / 1 of the 73 test goals on the
# target splits 1 / 2 / 3 (at the first base's 128 px, 17 of split 1's 73 lie outside).
# Protocol: the authors' scripts/sdd/ped_to_biker (reference-implementation.md §4.4): 100 epochs, early
# stop 30, x0.1 after epoch 20, Adam, batch 10, FT 5e-5, ET 5e-4, PA 5e-5, MoSA r = 1 at 3e-3; 5 seeds on each of
# 3 target splits (data.split_seeds), 5 test rounds. Rank study at N = 30: MoSA r = 3 and r = 10 at the same 3e-3.
# One setting is not the authors', chosen on validation by the ablation of issue 24 (experiments/README.md, "Why
# the paper's gain does not appear here"): MoSA selects its epoch on the raw validation, as every other method,
# not on the mean of the last 9 (their --smooth_val). On the kept models' validation re-read (`--revalidate`) the
# raw selection was better in every pairing: MoSA -1.40 / -1.66 px at N = 10 / 30 (not resolved), on one location
# -2.79 / -4.32 px (resolved), and full FT -1.07 / -2.39 px against its own smoothed selection.
# Deviations from the paper (see experiments/README.md): deathCircle_0 is not shipped, so the target is the
# cyclists of 16 videos instead of one; 73 test windows instead of 500; a 192-px crop instead of the whole
# scene; bf16 autocast (accuracy within 1 % of fp32 on the base, model_zoo/ynet_sdd_trajnet/README.md).
name: sdd_ped_to_biker_real
output_dir: runs/sdd_ped_to_biker_real
torch_threads: 1
workers: 2
precision: bf16
channels_last: true
data:
  dataset: sdd
  root: ../shared/data/sdd
  horizon: shortterm
  mode: crop
  crop_size: 192
  crop_ahead: 6
  # The base is loaded, not trained: the source is only its own-domain row, on pedestrians it never saw (the
  # shipped videos of the TrajNet test split).
  source: {labels: [Pedestrian], scenes: [gates_2, hyang_8, nexus_5, quad_0, quad_1, quad_2, quad_3]}
  target: {labels: [Biker]}
  missing_scene_maps: skip
  source_split: [0.0, 0.0, 1.0]
  target_val: 40
  target_test: 73
  n_target_rule: first
  split_seed: 1
  split_seeds: [1, 2, 3]
model:
  type: ynet
  preset: sdd_shortterm
  overrides:
    predictor_bias_init: -9.704
pretrain:
  checkpoint: model_zoo/ynet_sdd_trajnet_192
adapt:
  epochs: 100
  early_stop: 30
  batch_size: 10
  lr_schedule: step
  lr_milestones: [20]
  lr_gamma: 0.1
  max_grad_norm: null               # the authors do not clip
  n_target: [10, 20, 30]
  seeds: [1, 2, 3, 4, 5]
  methods:
    full: {learning_rate: 5.0e-5}
    encoder: {learning_rate: 5.0e-4}
    parallel: {learning_rate: 5.0e-5}
    mosa: {learning_rate: 3.0e-3, r: 1}
    mosa_r3: {method: mosa, learning_rate: 3.0e-3, r: 3, n_target: [30]}
    mosa_r10: {method: mosa, learning_rate: 3.0e-3, r: 10, n_target: [30]}
evaluation:
  num_samples: 20
  num_rounds: 5
  val_rounds: 1
  # Model selection and early stopping on validation top-20 FDE, not ADE (the authors'): the FDE needs the
  # sampled goals only, and the trajectory decoder is ~90 % of a forecast (bench/bench_protocol.py). With FDE, one
  # seed on the 3 splits (42 adaptation runs) took 1 h 16 min on 2 cores (experiments/README.md).
  val_metric: fde
  plot_scenes: 4
