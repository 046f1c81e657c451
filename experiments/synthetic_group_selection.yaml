# Issue 29: does the automatic choice of MoSA's module groups find the right ones where the truth is known?
# The generated world of `make demo` (seed 0: the plaza layout in two videos, the junction layout in one). A
# Y-Net-Mod base learns the plaza pedestrians; three style shifts then ask for different groups (the paper's
# Y-Net-Mod tables: [A] for an agent-style shift, [S+F] for a scene shift):
#   - agent shift (this file): cyclists in the same plaza layout;
#   - scene shift (experiments/group_selection.sh: --set data.target=...): pedestrians in the unseen junction layout;
#   - street shift (the same script): pedestrians walking in the lanes of the `street` scene of the `shared_street`
#     world (data.synthetic_world), a scene shift this base fails on.
# Every non-empty subset of {scene, agent, fusion} is a manual method, beside the three selectors (sensitivity,
# probe-and-prune, exhaustive), all with the demo's MoSA settings (rank 1, 3e-3, the smoothed selection over 9).
# Run the three shifts with `bash experiments/group_selection.sh` (resumable).
name: synthetic_group_selection
torch_threads: 1
workers: 2
output_dir: runs/synthetic_group_selection/agent
data:
  dataset: synthetic
  root: runs/demo/world          # the demo's world (generated on first use, seed 0)
  synthetic_seed: 0
  horizon: shortterm
  mode: crop
  crop_size: 96
  crop_ahead: 6
  source: {labels: [Pedestrian], scenes: [plaza]}
  target: {labels: [Biker], scenes: [plaza]}
  source_split: [0.7, 0.1, 0.2]
  target_val: 10
  target_test: 60
  n_target_rule: first
  split_seed: 1
model:
  type: ynet_mod
  preset: sdd_shortterm
  overrides:
    resize_factor: 0.125
    encoder_channels: [16, 16, 32, 32, 32]
    decoder_channels: [32, 32, 32, 16, 16]
    predictor_bias_init: -9.129          # -log(96 * 96)
pretrain:                                # the demo base's recipe (experiments/demo_base.yaml), on the plaza only
  epochs: 6
  learning_rate: 1.0e-3
  lr_schedule: step
  lr_milestones: [5]
  lr_gamma: 0.1
  batch_size: 10
  augment: true
  max_grad_norm: null
adapt:
  max_grad_norm: null
  epochs: 100
  early_stop: 30
  batch_size: 10
  lr_schedule: step
  lr_milestones: [20]
  lr_gamma: 0.1
  n_target: [10, 30]
  seeds: [1, 2, 3]
  methods:
    mosa_S: {method: mosa, learning_rate: 3.0e-3, r: 1, selection_window: 9, groups: S}
    mosa_A: {method: mosa, learning_rate: 3.0e-3, r: 1, selection_window: 9, groups: A}
    mosa_F: {method: mosa, learning_rate: 3.0e-3, r: 1, selection_window: 9, groups: F}
    mosa_S+A: {method: mosa, learning_rate: 3.0e-3, r: 1, selection_window: 9, groups: S+A}
    mosa_S+F: {method: mosa, learning_rate: 3.0e-3, r: 1, selection_window: 9, groups: S+F}
    mosa_A+F: {method: mosa, learning_rate: 3.0e-3, r: 1, selection_window: 9, groups: A+F}
    mosa_S+A+F: {method: mosa, learning_rate: 3.0e-3, r: 1, selection_window: 9, groups: S+A+F}
    auto_sensitivity:
      {method: mosa, learning_rate: 3.0e-3, r: 1, selection_window: 9, groups: auto, selection: {selector: sensitivity}}
    auto_probe_prune:
      {method: mosa, learning_rate: 3.0e-3, r: 1, selection_window: 9, groups: auto, selection: {selector: probe_prune}}
    auto_exhaustive:
      {method: mosa, learning_rate: 3.0e-3, r: 1, selection_window: 9, groups: auto, selection: {selector: exhaustive}}
evaluation:
  num_samples: 20
  num_rounds: 3
  val_rounds: 1
  val_metric: fde
  plot_scenes: 0
