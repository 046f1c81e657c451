"""Torch side of the data: samples over :class:`~peft_motion.data.sdd.Windows`, the collator and the sampler.

:class:`TrajectoryDataset` turns windows plus scene maps into samples in model pixels (whole scene by
default, or a fixed-size crop around the last observed position), optionally ×8 augmented (rotations and
flips applied to the image and the coordinates together). :class:`TrajectoryCollator` stacks samples
into the batch of ARCHITECTURE.md and builds the observed distance maps batched through
:func:`peft_motion.models.ynet.heatmaps.crop_heatmaps`. :class:`SceneGroupedBatchSampler` keeps each
batch within one scene (and one augmentation), as the authors do.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset, Sampler

from ..errors import DataError
from ..models.ynet.heatmaps import crop_heatmaps, default_template_size, distance_template
from .scenes import NUM_TRANSFORMS, SceneMap, crop, rotate_flip
from .sdd import Windows


BATCH_KEYS = ("scene", "observed_maps", "observed", "future", "pixel_scale", "sample_id")


class TrajectoryDataset(Dataset):
    """Samples of trajectory windows on their scene maps, in model pixels.

    Args:
        windows: the windows (original pixels), e.g. from `peft_motion.data.sdd.load_windows`.
        scene_maps: scene id → :class:`~peft_motion.data.scenes.SceneMap` (e.g. a `SceneMaps`).
        indices: window ids to use (a split); default all. Each sample's `sample_id` is its window id.
        obs_len: observed positions; default `windows.obs_len`.
        crop_size: side of a square crop around the last observed position (model pixels, a multiple of
            32); `None` (default) gives the whole scene.
        crop_ahead: centre the crop this many steps ahead of the last observed position along the observed
            velocity (the mean of the last two steps), so that more of the future lies inside (0: on it).
        augment: ×8 the samples with the rotations by 0/90/180/270° and their left-right flips.

    Items are dicts with `scene` (C, H, W), `observed` (obs_len, 2), `future` (pred_len, 2),
    `pixel_scale`, `sample_id` and `resize_factor`.
    """

    def __init__(
        self,
        windows: Windows,
        scene_maps: Mapping[str, SceneMap],
        indices: Sequence[int] | np.ndarray | None = None,
        obs_len: int | None = None,
        crop_size: int | None = None,
        crop_ahead: int = 0,
        augment: bool = False,
    ):
        self.windows = windows
        self.scene_maps = scene_maps
        self.indices = np.arange(len(windows)) if indices is None else np.asarray(indices, dtype=np.int64)
        if len(self.indices) and (self.indices.min() < 0 or self.indices.max() >= len(windows)):
            raise IndexError(
                f"indices must lie in [0, {len(windows) - 1}], got {self.indices.min()}..{self.indices.max()}."
            )
        self.obs_len = windows.obs_len if obs_len is None else obs_len
        if not 1 <= self.obs_len < windows.window:
            raise DataError(f"obs_len must be in [1, {windows.window - 1}], got {self.obs_len}.")
        missing = sorted(set(windows.scene_id[self.indices].tolist()) - set(scene_maps))
        if missing:
            raise KeyError(f"No scene map for scene(s) {missing}.")
        self.crop_size = crop_size
        if crop_ahead < 0 or (crop_ahead and self.obs_len < 3):
            raise DataError(
                f"crop_ahead must be >= 0 and needs obs_len >= 3, got {crop_ahead} (obs_len {self.obs_len})."
            )
        self.crop_ahead = crop_ahead
        self.num_transforms = NUM_TRANSFORMS if augment else 1

    def __len__(self) -> int:
        return len(self.indices) * self.num_transforms

    def _locate(self, index: int) -> tuple[int, int]:
        if not 0 <= index < len(self):
            raise IndexError(f"sample {index} out of range for a dataset of {len(self)}.")
        return int(self.indices[index // self.num_transforms]), index % self.num_transforms

    @property
    def group_ids(self) -> np.ndarray:
        """Per sample, the key its whole-scene batch must share: scene id and augmentation."""
        scenes = np.repeat(self.windows.scene_id[self.indices], self.num_transforms)
        transforms = np.tile(np.arange(self.num_transforms), len(self.indices)).astype(str)
        return np.char.add(np.char.add(scenes.astype(str), "|"), transforms)

    @property
    def resize_factor(self) -> float:
        factors = {self.scene_maps[sid].resize_factor for sid in set(self.windows.scene_id[self.indices].tolist())}
        if len(factors) != 1:
            raise DataError(f"Scene maps mix resize factors {sorted(factors)}; set the collator's template size.")
        return factors.pop()

    @property
    def collate_fn(self) -> TrajectoryCollator:
        """A collator with the authors' distance template for this dataset's resize factor."""
        return TrajectoryCollator(default_template_size(self.resize_factor))

    def crop_center(self, xy: Tensor) -> Tensor:
        """Centre of the crop for a window's positions `xy` (T, 2): `crop_ahead` velocity steps past the last observed."""
        last = xy[self.obs_len - 1]
        if not self.crop_ahead:
            return last
        velocity = (last - xy[self.obs_len - 3]) / 2
        return last + self.crop_ahead * velocity

    def goals_outside_input(self) -> np.ndarray:
        """Window ids (of this dataset, unaugmented) whose true final position lies outside the model's input: the
        crop, or the padded scene. Their goal heatmap cannot hold the truth, so their FDE is bounded from below."""
        ids = self.indices
        if not len(ids):
            return ids
        xy = self.windows.xy[ids].astype(np.float64)
        factors = np.array([self.scene_maps[str(sid)].resize_factor for sid in self.windows.scene_id[ids]])
        xy *= factors[:, None, None]
        goal = xy[:, -1]
        if self.crop_size is not None:
            last = xy[:, self.obs_len - 1]
            centre = last + self.crop_ahead * (last - xy[:, self.obs_len - 3]) / 2 if self.crop_ahead else last
            goal = goal - (np.round(centre) - self.crop_size // 2)
            size = np.full((len(ids), 2), self.crop_size)
        else:
            size = np.array([self.scene_maps[str(sid)].tensor.shape[:0:-1] for sid in self.windows.scene_id[ids]])
        inside = (goal >= -0.5).all(axis=1) & (goal <= size - 0.5).all(axis=1)
        return ids[~inside]

    def __getitem__(self, index: int) -> dict:
        window_id, transform = self._locate(index)
        scene_map = self.scene_maps[str(self.windows.scene_id[window_id])]
        factor = scene_map.resize_factor
        xy = torch.from_numpy(self.windows.xy[window_id].astype(np.float32) * np.float32(factor))
        scene = scene_map.tensor
        if self.crop_size is not None:
            scene, origin = crop(scene, self.crop_center(xy).numpy(), self.crop_size)
            xy = xy - torch.from_numpy(origin)
        if transform:
            scene, xy = rotate_flip(scene, xy, transform)
        return {
            "scene": scene,
            "observed": xy[: self.obs_len],
            "future": xy[self.obs_len :],
            "pixel_scale": 1.0 / factor,
            "sample_id": window_id,
            "resize_factor": factor,
        }


class TrajectoryCollator:
    """Samples → the batch of ARCHITECTURE.md (`BATCH_KEYS`).

    Scenes of different sizes are zero-padded bottom/right to the largest; `observed_maps` are the
    authors' distance maps (template of side `template_size`, default `int(4200 * resize_factor)` of the
    first sample) cropped at every observed position in one batched call.
    """

    def __init__(self, template_size: int | None = None):
        self.template_size = template_size
        self._templates: dict[int, Tensor] = {}

    def template(self, size: int) -> Tensor:
        if size not in self._templates:
            self._templates[size] = distance_template(size)
        return self._templates[size]

    def __call__(self, samples: list[dict]) -> dict[str, Tensor]:
        if not samples:
            raise DataError("Cannot collate an empty batch.")
        size = self.template_size or default_template_size(samples[0]["resize_factor"])
        height = max(s["scene"].shape[-2] for s in samples)
        width = max(s["scene"].shape[-1] for s in samples)
        channels = {s["scene"].shape[0] for s in samples}
        if len(channels) != 1:
            raise DataError(f"Samples mix scene channel counts {sorted(channels)}.")
        first = samples[0]["scene"]
        if all(s["scene"] is first for s in samples):  # a whole-scene batch: one map, copied once per row
            scene = first.expand(len(samples), *first.shape).contiguous()
        elif all(s["scene"].shape == first.shape for s in samples):
            scene = torch.stack([s["scene"] for s in samples])
        else:
            scene = first.new_zeros((len(samples), channels.pop(), height, width))
            for row, sample in enumerate(samples):
                h, w = sample["scene"].shape[-2:]
                scene[row, :, :h, :w] = sample["scene"]
        observed = torch.stack([s["observed"] for s in samples]).float()
        return {
            "scene": scene,
            "observed_maps": crop_heatmaps(self.template(size), observed, height, width),
            "observed": observed,
            "future": torch.stack([s["future"] for s in samples]).float(),
            "pixel_scale": torch.tensor([s["pixel_scale"] for s in samples], dtype=torch.float32),
            "sample_id": torch.tensor([s["sample_id"] for s in samples], dtype=torch.int64),
        }


class SceneGroupedBatchSampler(Sampler[list[int]]):
    """Batches of sample indices that share a group (scene), as the authors' one-scene-per-step loader.

    With `shuffle`, the order inside each group and the order of the batches are permuted by a generator
    seeded with `seed + epoch` (call :meth:`set_epoch` each epoch); without, groups come in sorted order and
    samples in index order.
    """

    def __init__(
        self, group_ids: Sequence, batch_size: int, shuffle: bool = False, seed: int = 0, drop_last: bool = False
    ):
        if batch_size < 1:
            raise DataError(f"batch_size must be >= 1, got {batch_size}.")
        self.group_ids = np.asarray(group_ids)
        self.batch_size = batch_size
        self.shuffle = shuffle
        self.seed = seed
        self.drop_last = drop_last
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def _batches(self) -> list[np.ndarray]:
        if len(self.group_ids) == 0:
            return []
        rng = np.random.default_rng(self.seed + self.epoch)
        _, group = np.unique(self.group_ids, return_inverse=True)
        order = np.lexsort((rng.permutation(len(group)) if self.shuffle else np.arange(len(group)), group))
        boundaries = np.flatnonzero(np.diff(group[order])) + 1
        batches = []
        for members in np.split(order, boundaries):
            cut = range(self.batch_size, len(members), self.batch_size)
            chunks = np.split(members, cut)
            if self.drop_last and chunks and len(chunks[-1]) < self.batch_size:
                chunks = chunks[:-1]
            batches.extend(chunks)
        if self.shuffle:
            batches = [batches[i] for i in rng.permutation(len(batches))]
        return batches

    def __iter__(self) -> Iterator[list[int]]:
        return (batch.tolist() for batch in self._batches())

    def __len__(self) -> int:
        _, sizes = np.unique(self.group_ids, return_counts=True)
        if self.drop_last:
            return int((sizes // self.batch_size).sum())
        return int(np.ceil(sizes / self.batch_size).sum())
