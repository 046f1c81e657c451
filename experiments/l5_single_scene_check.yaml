# Level 5 pipeline check on the one real scene in ../shared/data/l5 (l5kit's test artefact single_scene.zarr:
# 248 frames, upper route). NOT the paper's experiment and not comparable with its numbers: one scene cannot
# separate routes, so the "source" is the scene's first half and the "target" the next 76 frames; validation and
# test are the last 48 frames, and the closed loop unrolls frames 200-247 (held out from training, but the same
# scene, road and traffic). The shared semantic_map.pb is l5kit's 40-byte mock without a geo-frame (refused by
# the map loader), so no map is configured: the semantic channels are zeros (a warning says so).
name: l5_single_scene_check
output_dir: runs/l5_single_scene_check
torch_threads: 2
data:
  dataset: l5
  root: ../shared/data/l5
  source: {zarr: single_scene.zarr, frames: [0, 124], step: 2}
  target: {zarr: single_scene.zarr, frames: [124, 200]}
  validation: {zarr: single_scene.zarr, frames: [200, 224], step: 2}
  test: {zarr: single_scene.zarr, frames: [224, 248], closed_loop: {start_frame: 200, batch_size: 1}}
  raster: {history_num_frames: 0, raster_size: [224, 224], pixel_size: 0.5, ego_center: [0.25, 0.5], semantic: true}
  source_split: [0.9, 0.1, 0.0]
  n_target_rule: first
model:
  type: vit_planner
  overrides: {backbone: vit_tiny_patch16_224, in_channels: 5, image_size: 224, future_num_frames: 12}
pretrain:
  epochs: 4
  batch_size: 16
  learning_rate: 5.0e-4
  lr_schedule: one_cycle
adapt:
  epochs: 4
  batch_size: 16
  lr_schedule: one_cycle
  n_target: [32]
  seeds: [1]
  methods:
    full: {learning_rate: 1.0e-4}
    mosa: {learning_rate: 3.0e-3, r: 8, groups: [attention_qv, mlp], bias: all}
evaluation:
  num_samples: 1
  num_rounds: 1
