# Level 5, motion style transfer across routes (paper, L5 experiments): the ViT-Tiny raster planner pretrained
# on the scenes of the majority route ("upper": the ego's minimum world y >= -1350 m) and adapted to the unseen
# "lower" route. The authors' settings (vita-epfl/motion-style-transfer-l5kit, reference-implementation.md §6):
# pretraining on upper scenes of train.zarr every 5th frame, 15 epochs, one-cycle max_lr 5e-4; adaptation on
# the first frames of the lower scenes of train.zarr, every 5th (N = 4, 8, 15, 24, 36 batches of 64), 250 epochs,
# one-cycle schedule, batch 64, Adam: FT 1e-4, final layer 3e-4, LayerNorm (+ head) 1e-4, MoSA rank 8 on q and v
# (+ all biases) 3e-3. Validation on lower scenes 1000-1999 of validate.zarr, test on lower scenes 0-999.
#
# Evaluation: closed loop as the authors (l5kit's ClosedLoopSimulator / ClosedLoopEvaluator semantics, re-done in
# peft_motion.training.datasets.closed_loop): the ego is driven by the planner through each whole test scene while the
# other agents replay the log; closed_loop_ade / _fde (metres, per-frame L2 to the logged ego) and the counts of
# scenes failing l5kit's default validators (displacement 30 m, distance to the reference trajectory 4 m, front /
# rear / side collisions, off-road with the map) go into each run's metrics beside the open-loop ADE / FDE of the
# 12 predicted positions (min_ade_1 / min_fde_1, K = 1). Not run here: the full dataset is not in ../shared.
#
# data.root holds the l5kit dataset's scenes folder: train.zarr and validate.zarr (zarr v2, format 2); the
# semantic map and meta.json are beside it (l5kit's semantic_map/semantic_map.pb and meta.json keys).
name: l5_route_transfer
output_dir: runs/l5_route_transfer
data:
  dataset: l5
  root: ../shared/data/l5/scenes
  source: {zarr: train.zarr, route: upper, step: 5}
  target: {zarr: train.zarr, route: lower, step: 5}
  validation: {zarr: validate.zarr, route: lower, scenes: [1000, 2000], step: 5}
  test: {zarr: validate.zarr, route: lower, scenes: [0, 1000], step: 5, closed_loop: {start_frame: 0, batch_size: 16}}
  raster:
    history_num_frames: 0
    raster_size: [224, 224]
    pixel_size: 0.5
    ego_center: [0.25, 0.5]
    semantic: true
    semantic_map: ../semantic_map/semantic_map.pb
    dataset_meta: ../meta.json
  source_split: [0.99, 0.01, 0.0]
  n_target_rule: first
model:
  type: vit_planner
  overrides: {backbone: vit_tiny_patch16_224, in_channels: 5, image_size: 224, future_num_frames: 12}
pretrain:
  epochs: 15
  batch_size: 64
  learning_rate: 5.0e-4
  lr_schedule: one_cycle
adapt:
  epochs: 250
  batch_size: 64
  lr_schedule: one_cycle
  n_target: [256, 512, 960, 1536, 2304]
  seeds: [1, 2, 3]
  methods:
    full: {learning_rate: 1.0e-4}
    head: {learning_rate: 3.0e-4}
    norm: {learning_rate: 1.0e-4, extra_trainable: [model.head]}
    # The released code adapts q and v of every block's qkv AND the MLP's fc1 / fc2 (mosa_transformer.py), with
    # every bias trainable: groups attention_qv + mlp. (groups: [attention_qv] alone is the paper text's q / v.)
    mosa: {learning_rate: 3.0e-3, r: 8, groups: [attention_qv, mlp], bias: all}
evaluation:
  num_samples: 1
  num_rounds: 1
