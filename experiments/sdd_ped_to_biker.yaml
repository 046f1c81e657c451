# SDD, motion style transfer across agents (paper Table 1, left): Y-Net pretrained on the pedestrians of all
# videos (the authors' filter/shortterm/agent_type/Pedestrian.pkl, deathCircle_0 included), adapted to the
# cyclists of deathCircle_0 with N_target = 10, 20, 30, five seeds.
# One source for every adaptation setting, the authors' scripts/sdd/ped_to_biker (reference-implementation.md
# §4.4): learning rates FT 5e-5, ET 5e-4, PA 5e-5, MoSA rank 1 (`mosa_1`) at 3e-3 with --smooth_val, 100 epochs,
# early stop 30, x0.1 after epoch 20. (The paper's text states rank 3 at 5e-3; the scripts are what ran.)
# For the data this workplace has, see sdd_ped_to_biker_real.yaml. Set the data root with
# PEFT_MOTION_DATA_ROOT or data.root (the folder holding annotations/ and masks/).
# selection_window: 9 is the authors' --smooth_val (selection on the mean of the last 9 validation ADEs), set
# where their scripts set it; unlike their code, the weights kept are those of the best-scoring epoch.
name: sdd_ped_to_biker
output_dir: runs/sdd_ped_to_biker
data:
  dataset: sdd
  root: ../shared/data/sdd
  horizon: shortterm          # 8 observed + 12 predicted at 2.5 fps
  mode: scene                 # the authors' whole-scene input; `crop` (crop_size 256) for CPUs
  crop_size: 256
  source: {labels: [Pedestrian]}
  target: {labels: [Biker], scenes: [deathCircle_0]}
  source_split: [0.7, 0.1, 0.2]   # the paper's 7:1:2
  target_val: 80                  # "80 trajectories for validation"
  target_test: 500
  n_target_rule: first            # the authors' first-N ids, the same subset for every seed
  split_seed: 1
model:
  type: ynet
  preset: sdd_shortterm
pretrain:
  epochs: 100
  learning_rate: 5.0e-5
  batch_size: 10
  augment: true                   # rotations 90/180/270 and flips (x8)
  lr_schedule: constant           # pretraining has no scheduler
adapt:
  epochs: 100
  early_stop: 30
  batch_size: 10
  lr_schedule: step               # MultiStepLR, x0.1 after epoch 20 (--steps 20)
  lr_milestones: [20]
  lr_gamma: 0.1
  n_target: [10, 20, 30]
  seeds: [1, 2, 3, 4, 5]
  methods:
    full: {learning_rate: 5.0e-5}
    encoder: {learning_rate: 5.0e-4}
    parallel: {learning_rate: 5.0e-5}
    mosa: {learning_rate: 3.0e-3, r: 1, selection_window: 9}
evaluation:
  num_samples: 20
  num_rounds: 3                   # test() averages 3 sampling rounds
  val_rounds: 1
