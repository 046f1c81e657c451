"""Datasets in their original layouts → trajectory windows → torch samples and batches.

- `sdd`, `ind`, `l5`: one reader per dataset (`sdd.load_windows`, `ind.load_windows`, `l5.L5RasterDataset`);
  the window readers return :class:`Windows`.
- `scenes`: semantic maps at model resolution (masks or a segmentation network), padding, crops, ×8 augmentation.
- `splits`: train/val/test and N_target selection, saved as JSON id files.
- `datasets`: :class:`TrajectoryDataset`, :class:`TrajectoryCollator` (the batch of ARCHITECTURE.md) and
  :class:`SceneGroupedBatchSampler`.
- `synthetic`: a seeded style-shift world written in the SDD and inD formats.
- `cache`: on-disk cache and atomic writes.

`ind`, `l5` and `synthetic` are imported on use (`from peft_motion.data import ind`).
"""

from .datasets import BATCH_KEYS, SceneGroupedBatchSampler, TrajectoryCollator, TrajectoryDataset
from .scenes import SceneMap, SceneMaps, SegmentationNetwork, load_smp_segmentation
from .sdd import LONG_TERM, SHORT_TERM, Windows
from .splits import Split, few_shot_split, random_split, select_n_target, sequential_split


__all__ = [
    "BATCH_KEYS",
    "LONG_TERM",
    "SHORT_TERM",
    "SceneGroupedBatchSampler",
    "SceneMap",
    "SceneMaps",
    "SegmentationNetwork",
    "Split",
    "TrajectoryCollator",
    "TrajectoryDataset",
    "Windows",
    "few_shot_split",
    "load_smp_segmentation",
    "random_split",
    "select_n_target",
    "sequential_split",
]
