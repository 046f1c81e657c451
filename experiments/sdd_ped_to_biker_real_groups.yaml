# Issue 29 on the real data: which of Y-Net-Mod's module groups should MoSA adapt for the real SDD cyclists, and
# does the automatic choice find them? experiments/sdd_ped_to_biker_real.yaml (the same cyclists, splits, geometry
# and protocol; MoSA r = 1 at 3e-3 on the raw validation) from the zoo's Y-Net-Mod TrajNet pedestrian base instead of
# Y-Net: every non-empty subset of {scene, agent, fusion} as a manual method, beside the three selectors
# (sensitivity, probe-and-prune, exhaustive), each choosing from the run's N_target training windows and the
# validation windows only; full fine-tuning as the second reference. One command, resumable:
#
#   peft-motion benchmark experiments/sdd_ped_to_biker_real_groups.yaml
#   peft-motion benchmark experiments/sdd_ped_to_biker_real_groups.yaml --tabulate-only \
#       --set evaluation.paired_against=<the lowest manual subset>     # pairs every row against that subset
#
# Base: model_zoo/ynet_mod_sdd_trajnet_192 (experiments/ynet_mod_trajnet.sh: the zoo Y-Net's two-stage TrajNet
# recipe with model.type ynet_mod). Pretraining is skipped (pretrain.checkpoint).
name: sdd_ped_to_biker_real_groups
output_dir: runs/sdd_ped_to_biker_real_groups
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
  source: {labels: [Pedestrian], scenes: [gates_2, hyang_8, nexus_5, quad_0, quad_1, quad_2, quad_3]}
  target: {labels: [Biker]}
  missing_scene_maps: skip
  source_split: [0.0, 0.0, 1.0]
  target_val: 40
  target_test: 73
  n_target_rule: first
  split_seed: 1
  split_seeds: [1, 2]
model:
  type: ynet_mod
  preset: sdd_shortterm
  overrides:
    predictor_bias_init: -9.704
pretrain:
  checkpoint: model_zoo/ynet_mod_sdd_trajnet_192
adapt:
  epochs: 100
  early_stop: 30
  batch_size: 10
  lr_schedule: step
  lr_milestones: [20]
  lr_gamma: 0.1
  max_grad_norm: null               # the authors do not clip
  n_target: [10, 30]
  seeds: [1, 2, 3]
  methods:
    full: {learning_rate: 5.0e-5}     # the paired intervals' second reference
    mosa_S: {method: mosa, learning_rate: 3.0e-3, r: 1, groups: S}
    mosa_A: {method: mosa, learning_rate: 3.0e-3, r: 1, groups: A}
    mosa_F: {method: mosa, learning_rate: 3.0e-3, r: 1, groups: F}
    mosa_S+A: {method: mosa, learning_rate: 3.0e-3, r: 1, groups: S+A}
    mosa_S+F: {method: mosa, learning_rate: 3.0e-3, r: 1, groups: S+F}
    mosa_A+F: {method: mosa, learning_rate: 3.0e-3, r: 1, groups: A+F}
    mosa_S+A+F: {method: mosa, learning_rate: 3.0e-3, r: 1, groups: S+A+F}
    auto_sensitivity: {method: mosa, learning_rate: 3.0e-3, r: 1, groups: auto, selection: {selector: sensitivity}}
    auto_probe_prune: {method: mosa, learning_rate: 3.0e-3, r: 1, groups: auto, selection: {selector: probe_prune}}
    auto_exhaustive: {method: mosa, learning_rate: 3.0e-3, r: 1, groups: auto, selection: {selector: exhaustive}}
evaluation:
  num_samples: 20
  num_rounds: 5
  val_rounds: 1
  val_metric: fde
  plot_scenes: 4
