"""The Level 5 planning setup of the protocol: route-split raster datasets for ``ViTPlanner``, open- and closed-loop metrics.

The paper pretrains the ViT planner on the scenes of the majority route (``"upper"``) and adapts it to the unseen
route (``"lower"``, ``peft_motion.data.l5.scene_route_labels``). A ``data`` section with ``dataset: l5`` names
zarrs under ``data.root`` in four selections, each a mapping of ``zarr`` (path relative to the root), ``route``
(``upper`` / ``lower`` / omitted), ``scenes`` (``[start, end)`` scene indices), ``frames`` (``[first, last)``
scene-relative frames kept), ``step`` (every ``step``-th frame) and ``ratio`` (first ``ratio`` of the frames, the
authors' ``--ratio``): ``source`` (pretraining, split by
``source_split``), ``target`` (the adaptation pool), ``validation`` and ``test``. The N_target training samples are
the first N of the pool (the authors' rule: a contiguous block of the lower scenes' frames, every ``step``-th), or a
seeded subset with ``n_target_rule: random``. ``data.raster`` passes raster options to ``L5RasterDataset``;
its ``semantic_map`` and ``dataset_meta`` (paths relative to ``data.root``, l5kit's ``semantic_map_key`` and
``dataset_meta_key``) draw the semantic channels with ``peft_motion.data.l5_map.SemanticRasterizer``.

Evaluation is open loop (ADE / FDE in metres of the predicted positions against the logged future, over the
available steps, ``target_availabilities``) and, when the ``test`` selection has a ``closed_loop`` mapping
(``start_frame``, ``num_steps``, ``batch_size``, ``max_scenes``), also closed loop over the test scenes
(``peft_motion.training.datasets.closed_loop``): `L5ExperimentData.closed_loop_metrics` adds its aggregate to a run's metrics.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from peft_motion.tasks.planner import PLANNER, PLANNER_BATCH_KEYS, collate_planner, open_loop_errors
from peft_motion.training.schema.config import ConfigError, ExperimentConfig, check_n_target
from peft_motion.training.schema.registry import DATASET_SECTIONS, DatasetEntry, register_dataset


__all__ = [
    "PLANNER_BATCH_KEYS",
    "L5ExperimentData",
    "PlannerSamples",
    "build_l5_data",
    "closed_loop_settings",
    "collate_planner",
    "open_loop_errors",
]

_SELECTION_KEYS = {"zarr", "route", "scenes", "frames", "step", "ratio", "closed_loop"}
_RASTER_KEYS = {"history_num_frames", "raster_size", "pixel_size", "ego_center", "filter_agents_threshold", "semantic"}
_MAP_KEYS = {"semantic_map", "dataset_meta"}
_CLOSED_LOOP_KEYS = {"start_frame": 0, "num_steps": None, "batch_size": 8, "max_scenes": None}


class PlannerSamples(Dataset):
    """Items ``indices`` of an ``L5RasterDataset``, each with the batch keys of ``PLANNER_BATCH_KEYS``.

    ``sample_id`` is the item's index in the raster dataset (unique within one selection).
    """

    def __init__(self, rasters, indices):
        self.rasters = rasters
        self.indices = np.asarray(indices, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        item = self.rasters[int(self.indices[index])]
        item["sample_id"] = torch.tensor(int(self.indices[index]))
        return {key: item[key] for key in PLANNER_BATCH_KEYS}


@dataclass
class L5ExperimentData:
    """The Level 5 datasets of one experiment, with the interface of ``ExperimentData``."""

    config: ExperimentConfig
    target_rasters: object
    source_train: Dataset
    source_val: Dataset
    source_test: Dataset
    target_pool: np.ndarray
    target_val: Dataset
    target_test: Dataset
    collator: object = collate_planner
    test_rasters: object = None
    closed_loop: dict | None = None

    def closed_loop_scenes(self) -> np.ndarray:
        """The test selection's scenes (route and ``scenes`` applied), at most ``closed_loop.max_scenes``."""
        scenes = np.unique(self.test_rasters.scene_index)
        limit = (self.closed_loop or {}).get("max_scenes")
        return scenes[:limit] if limit else scenes

    def closed_loop_rows(self, model) -> list[dict]:
        """Per-scene closed-loop rows (``closed_loop_metrics.scene_metrics``) of ``model`` on the test scenes, the
        planner's forward in the experiment's ``precision``."""
        from peft_motion.training.datasets.closed_loop import closed_loop_unroll
        from peft_motion.training.datasets.closed_loop_metrics import scene_metrics

        if self.closed_loop is None:
            raise ConfigError(f"{self.config.path}: data.test has no 'closed_loop' mapping; closed loop is off")
        options = {k: v for k, v in self.closed_loop.items() if k != "max_scenes"}
        scenes = self.closed_loop_scenes()
        rollouts = closed_loop_unroll(model, self.test_rasters, scenes, precision=self.config.precision, **options)
        return [scene_metrics(rollout) for rollout in rollouts]

    def closed_loop_metrics(self, model) -> dict[str, float]:
        """``closed_loop_ade``, ``closed_loop_fde``, ``closed_loop_scenes`` and the ``closed_loop_failed_*`` counts
        (``aggregate_closed_loop``) of ``model`` on the test scenes; ``{}`` when closed loop is off."""
        from peft_motion.training.datasets.closed_loop_metrics import aggregate_closed_loop

        if self.closed_loop is None:
            return {}
        return {f"closed_loop_{k}": v for k, v in aggregate_closed_loop(self.closed_loop_rows(model)).items()}

    def target_ids(self, n_target: int, seed: int) -> np.ndarray:
        from peft_motion.data.splits import select_n_target

        rule = self.config.data.n_target_rule
        return select_n_target(self.target_pool, n_target, rule=rule, seed=seed if rule == "random" else None)

    def target_subset(self, n_target: int, seed: int, augment: bool = False) -> PlannerSamples:
        if augment:
            raise ConfigError(f"{self.config.path}: field 'adapt.augment': Level 5 rasters are not augmented")
        return PlannerSamples(self.target_rasters, self.target_ids(n_target, seed))


def _semantic_renderer(config: ExperimentConfig):
    """The ``SemanticRasterizer`` of ``data.raster.semantic_map`` / ``dataset_meta``, or ``None`` without them."""
    raster = config.data.raster
    where = f"{config.path}: field 'data.raster'"
    given = {key: raster[key] for key in _MAP_KEYS if raster.get(key)}
    if given and len(given) != len(_MAP_KEYS):
        raise ConfigError(f"{where}: semantic_map and dataset_meta go together (got only {sorted(given)})")
    if not raster.get("semantic", True):
        return None
    missing = "no semantic_map / dataset_meta" if not given else None
    if given and not (config.data_root / given["semantic_map"]).is_file():
        missing = f"semantic map {config.data_root / given['semantic_map']} not found"
    if missing:
        warnings.warn(f"{config.path}: data.raster: {missing}; the 3 semantic channels are zeros", stacklevel=3)
        return None
    from peft_motion.data.l5_map import SemanticRasterizer, load_semantic_map

    try:
        semantic_map = load_semantic_map(
            config.data_root / given["semantic_map"], config.data_root / given["dataset_meta"]
        )
    except (FileNotFoundError, ValueError) as error:
        raise ConfigError(f"{where}: {error}") from None
    return SemanticRasterizer(semantic_map, pixel_size=float(raster.get("pixel_size", 0.5)))


def closed_loop_settings(settings: dict | None, overrides: dict | None = None, where: str = "closed loop") -> dict:
    """``data.test.closed_loop`` with ``overrides`` applied over the defaults (``start_frame`` 0, ``num_steps``
    to the scene's end, ``batch_size`` 8, all scenes); unknown keys or non-integer values are a ``ConfigError``."""
    merged = {**_CLOSED_LOOP_KEYS, **(settings or {}), **(overrides or {})}
    if set(merged) - set(_CLOSED_LOOP_KEYS):
        raise ConfigError(f"{where}: unknown keys {sorted(set(merged) - set(_CLOSED_LOOP_KEYS))}; "
                          f"valid: {sorted(_CLOSED_LOOP_KEYS)}")  # fmt: skip
    for key, value in merged.items():
        low = 0 if key == "start_frame" else 1
        if not (value is None and key in ("num_steps", "max_scenes")) and (type(value) is not int or value < low):
            raise ConfigError(f"{where}: {key} must be an integer >= {low}, got {value!r}")
    return merged


def _closed_loop_options(config: ExperimentConfig) -> dict | None:
    options = (config.data.test or {}).get("closed_loop")
    if options is None:
        return None
    where = f"{config.path}: field 'data.test.closed_loop'"
    if not isinstance(options, dict):
        raise ConfigError(f"{where}: expected a mapping with keys from {sorted(_CLOSED_LOOP_KEYS)}, got {options!r}")
    return closed_loop_settings(options, where=where)


def _rasters(config: ExperimentConfig, name: str, future_num_frames: int, renderer=None):
    """The ``L5RasterDataset`` of selection ``data.<name>`` and the indices of its items with a logged future."""
    from peft_motion.data.l5 import L5RasterDataset

    selection = getattr(config.data, name)
    where = f"{config.path}: field 'data.{name}'"
    if not selection:
        raise ConfigError(f"{where}: missing; a Level 5 experiment needs source, target, validation and test")
    unknown = sorted(set(selection) - _SELECTION_KEYS)
    if unknown or "zarr" not in selection:
        raise ConfigError(f"{where}: expected keys {sorted(_SELECTION_KEYS)} with 'zarr', got {sorted(selection)}")
    if "closed_loop" in selection and name != "test":
        raise ConfigError(f"{where}: 'closed_loop' belongs to data.test (the scenes evaluated closed loop)")
    raster = {key: value for key, value in config.data.raster.items() if key not in _MAP_KEYS}
    unknown = sorted(set(raster) - _RASTER_KEYS)
    if unknown:
        valid = sorted(_RASTER_KEYS | _MAP_KEYS)
        raise ConfigError(f"{config.path}: field 'data.raster': unknown keys {unknown}; valid: {valid}")
    zarr_path = config.data_root / selection["zarr"]
    scenes = selection.get("scenes")
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="L5RasterDataset: no semantic_renderer")
            if scenes is not None:
                from peft_motion.data.l5 import open_zarr

                start, end = scenes
                scenes = np.arange(start, min(end, len(open_zarr(zarr_path).frame_intervals())))
            rasters = L5RasterDataset(
                zarr_path,
                future_num_frames=future_num_frames,
                step=int(selection.get("step", 1)),
                route=selection.get("route"),
                ratio=float(selection.get("ratio", 1.0)),
                scene_indices=scenes,
                semantic_renderer=renderer,
                **raster,
            )
    except (FileNotFoundError, ValueError, IndexError, TypeError) as error:
        raise ConfigError(f"{where}: {error}") from None
    scene_starts, scene_ends = rasters.data.frame_intervals()[rasters.scene_index].T
    keep = rasters.frame_index + 1 < scene_ends
    if "frames" in selection:
        first, last = _frame_range(where, selection["frames"])
        keep &= (rasters.frame_index - scene_starts >= first) & (rasters.frame_index - scene_starts < last)
    with_future = np.flatnonzero(keep)
    if not len(with_future):
        raise ConfigError(f"{where}: no frames with a logged future in {zarr_path} for {selection}")
    return rasters, with_future


def _frame_range(where: str, frames) -> tuple[int, int]:
    if not (isinstance(frames, (list, tuple)) and len(frames) == 2 and all(type(f) is int for f in frames)):
        raise ConfigError(f"{where}: 'frames' must be [first, last) scene-relative frame indices, got {frames!r}")
    if not 0 <= frames[0] < frames[1]:
        raise ConfigError(f"{where}: 'frames' [{frames[0]}, {frames[1]}) is empty or negative")
    return frames[0], frames[1]


def _shared_frames(first: tuple, second: tuple) -> int:
    """How many frames two ``(rasters, ids)`` selections share (0 unless they read the same zarr)."""
    (rasters_a, ids_a), (rasters_b, ids_b) = first, second
    if Path(rasters_a.data.path).resolve() != Path(rasters_b.data.path).resolve():
        return 0
    return np.intersect1d(rasters_a.frame_index[ids_a], rasters_b.frame_index[ids_b]).size


def build_l5_data(config: ExperimentConfig, planner_config) -> L5ExperimentData:
    """Route-split datasets of a Level 5 experiment; checks raster vs model shapes, overlaps and N_target."""
    from peft_motion.data.splits import random_split

    steps = planner_config.future_num_frames
    renderer = _semantic_renderer(config)
    closed_loop = _closed_loop_options(config)
    source_rasters, source_ids = _rasters(config, "source", steps, renderer)
    from peft_motion.training.datasets.closed_loop import raster_shapes

    expected, got = raster_shapes(planner_config, source_rasters)
    if got != expected:
        raise ConfigError(
            f"{config.path}: data.raster gives rasters of {got} (channels, height, width) but the model expects "
            f"{expected}; set model.overrides.in_channels / image_size or data.raster"
        )
    selections = {name: _rasters(config, name, steps, renderer) for name in ("target", "validation", "test")}
    selections["source"] = source_rasters, source_ids
    for name in ("source", "target"):
        for held_out in ("validation", "test"):
            shared = _shared_frames(selections[name], selections[held_out])
            if shared:
                raise ConfigError(f"{config.path}: data.{name} shares {shared} frames with data.{held_out}")
    if _shared_frames(selections["source"], selections["target"]):
        raise ConfigError(f"{config.path}: data.source and data.target share frames (use different routes or scenes)")
    (target_rasters, target_ids), (val_rasters, val_ids), (test_rasters, test_ids) = (
        selections[name] for name in ("target", "validation", "test")
    )
    check_n_target(config, len(target_ids))
    data = config.data
    source = random_split(source_ids, val=data.source_split[1], test=data.source_split[2], seed=data.split_seed)
    train_ids = (
        source.train[: config.pretrain.max_train_windows] if config.pretrain.max_train_windows else source.train
    )
    if config.evaluation.max_test_windows:
        test_ids = test_ids[: config.evaluation.max_test_windows]
    return L5ExperimentData(
        config=config,
        target_rasters=target_rasters,
        source_train=PlannerSamples(source_rasters, train_ids),
        source_val=PlannerSamples(source_rasters, source.val),
        source_test=PlannerSamples(source_rasters, source.test),
        target_pool=target_ids,
        target_val=PlannerSamples(val_rasters, val_ids),
        target_test=PlannerSamples(test_rasters, test_ids),
        test_rasters=test_rasters,
        closed_loop=closed_loop,
    )


def _build(config: ExperimentConfig, planner_config, target_split_seed: int | None = None) -> L5ExperimentData:
    return build_l5_data(config, planner_config)  # the registry refuses a target split seed (resplit=False)


register_dataset(
    DatasetEntry(
        "l5",
        PLANNER.name,
        _build,
        "Level 5",
        resplit=False,
        sections=DATASET_SECTIONS,
        needs_target=True,
        closed_loop=True,
    )
)
