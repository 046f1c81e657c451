# Level 5, motion style transfer across scenes (routes), PLACEHOLDER. The paper trains ViT-Tiny on the
# majority route (15 epochs, batch 64) and adapts to the unseen lower route with N_batches = 4, 8, 15, 24, 36
# of 64 frames for 250 epochs under a one-cycle schedule: FT 1e-4, final layers 3e-4, LayerNorm 1e-4,
# MoSA rank 8 lr 3e-3 on q and v. The raster dataset (peft_motion.data.l5.L5RasterDataset) and the ViT
# planner (peft_motion.models.vit_l5) are separate from the heatmap Trainer used here; this file records
# the settings, and `peft-motion benchmark` refuses it with a clear error until that path is wired in.
name: l5_route_transfer
output_dir: runs/l5_route_transfer
data:
  dataset: l5
  root: ../shared/data/l5
model:
  type: ynet
adapt:
  epochs: 250
  batch_size: 64
  lr_schedule: one_cycle
  n_target: [256, 512, 960, 1536, 2304]
  seeds: [1, 2, 3, 4, 5]
  methods:
    full: {learning_rate: 1.0e-4}
    head: {learning_rate: 3.0e-4}
    norm: {learning_rate: 1.0e-4}
    mosa: {learning_rate: 3.0e-3, r: 8}
