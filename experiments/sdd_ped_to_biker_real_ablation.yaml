# The ablation of issue 24: which deviation from the paper hides MoSA's gain on the real SDD cyclists?
# experiments/sdd_ped_to_biker_real.yaml with the benchmark's statistics switched on (2 target splits x 3 seeds,
# 5 test rounds, per-window errors and paired intervals), N_target = 10 and 30, and a grid of learning rates,
# ranks and selections as extra methods. Each other factor is one command line on this file, from
# experiments/ablation.sh (resumable; one output folder per factor), e.g.
#
#   peft-motion benchmark experiments/sdd_ped_to_biker_real_ablation.yaml --methods full mosa encoder \
#       --set data.n_target_rule=random --output-dir runs/sdd_ped_to_biker_real_ablation/random_draw
#
name: sdd_ped_to_biker_real_ablation
output_dir: runs/sdd_ped_to_biker_real_ablation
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
  split_seeds: [1, 2]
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
  n_target: [10, 30]
  seeds: [1, 2, 3]
  methods:
    # The shipped setting of each method (the reference every factor is compared with) ...
    full: {learning_rate: 5.0e-5}
    mosa: {learning_rate: 3.0e-3, r: 1, selection_window: 9}
    encoder: {learning_rate: 5.0e-4}
    # ... and the grid of learning rates, ranks and selections (chosen on validation only). The grid's MoSA entries
    # select on the raw validation, as mosa_raw (the MoSA the shipped config now runs, chosen on the re-read).
    full_lr1e-5: {method: full, learning_rate: 1.0e-5}
    full_lr2e-4: {method: full, learning_rate: 2.0e-4}
    full_smoothed: {method: full, learning_rate: 5.0e-5, selection_window: 9}
    mosa_lr1e-3: {method: mosa, learning_rate: 1.0e-3, r: 1}
    mosa_lr1e-2: {method: mosa, learning_rate: 1.0e-2, r: 1}
    mosa_r3: {method: mosa, learning_rate: 3.0e-3, r: 3}
    mosa_r8: {method: mosa, learning_rate: 3.0e-3, r: 8}
    mosa_raw: {method: mosa, learning_rate: 3.0e-3, r: 1}
evaluation:
  num_samples: 20
  num_rounds: 5
  val_rounds: 1
  # Model selection and early stopping on validation top-20 FDE, not ADE (the authors'): the FDE needs the
  # sampled goals only, and the trajectory decoder is ~90 % of a forecast (bench/bench_protocol.py).
  val_metric: fde
  plot_scenes: 4
