"""An experiment's datasets, built from its ``data`` config section through ``peft_motion.data``.

Windows come from the SDD reader (``dataset: sdd`` or the generated ``synthetic`` world) or the inD reader
(``dataset: ind``), with the horizon's preset (short term 8 + 12, long term 5 + 30). Scene maps are the
label masks (SDD ``masks/<scene>_<N>_mask.png``, inD ``masks/<scene>_mask.png``) or, with
``data.segmentation``, the scene images (SDD ``reference.jpg``, inD ``XX_background.png``) through that
segmentation checkpoint.

Source domain: the windows matching ``data.source``, split train/val/test (the paper's 7:1:2, seeded).
Target domain: the windows matching ``data.target``, with ``target_val`` and ``target_test`` windows set
aside (seeded) and the rest as the pool the N_target training windows are taken from (the authors'
"first N ids" rule, or a seeded subset). A selection is a mapping with ``scenes`` (ids or names),
``exclude_scenes``, ``labels``, ``speed`` (``[low, high)`` average speed, px/frame), ``min_avg_speed``
(px/frame; the authors keep inD car, truck_bus and short-term pedestrian windows with at least
``peft_motion.data.ind.VEHICLE_MIN_AVG_SPEED``) and, for inD, ``recordings`` (ids such as ``"00"``).
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from peft_motion.training.config import ConfigError, ExperimentConfig, check_n_target


__all__ = ["ExperimentData", "build_experiment_data", "ensure_synthetic_world"]

_SELECTION_KEYS = {"scenes", "exclude_scenes", "labels", "speed", "min_avg_speed", "recordings"}


@dataclass
class ExperimentData:
    """Datasets of one experiment; ``target_subset(n, seed)`` gives the N_target training set."""

    config: ExperimentConfig
    windows: object
    scene_maps: object
    source_train: object
    source_val: object
    source_test: object
    target_pool: np.ndarray
    target_val: object
    target_test: object
    collator: object

    def dataset(self, indices, augment: bool = False):
        from peft_motion.data.datasets import TrajectoryDataset

        data = self.config.data
        return TrajectoryDataset(
            self.windows,
            self.scene_maps,
            indices=indices,
            crop_size=data.crop_size if data.mode == "crop" else None,
            augment=augment,
        )

    def target_ids(self, n_target: int, seed: int) -> np.ndarray:
        from peft_motion.data.splits import select_n_target

        rule = self.config.data.n_target_rule
        return select_n_target(self.target_pool, n_target, rule=rule, seed=seed if rule == "random" else None)

    def target_subset(self, n_target: int, seed: int):
        return self.dataset(self.target_ids(n_target, seed))


def ensure_synthetic_world(config: ExperimentConfig) -> Path:
    """Generate the embedded synthetic world at the data root unless it is already there; returns its SDD root."""
    from peft_motion.data.synthetic import write_world

    root = config.data_root
    if not (root / "world.json").is_file():
        write_world(root, seed=config.data.synthetic_seed or 0)
    return root / "sdd"


def _reader(config: ExperimentConfig):
    """The data package module reading the experiment's windows (``sdd`` or ``ind``)."""
    from peft_motion.data import ind, sdd

    dataset = config.data.dataset
    if dataset not in ("sdd", "synthetic", "ind"):
        raise ConfigError(
            f"{config.path}: field 'data.dataset': {dataset!r} is not read by the heatmap protocol; "
            "expected 'sdd', 'synthetic' or 'ind'"
        )
    return ind if dataset == "ind" else sdd


def _dataset_root(config: ExperimentConfig) -> Path:
    """The folder the reader loads: SDD ``annotations/`` parent, or inD recordings' folder (or its parent)."""
    from peft_motion.data import ind

    if config.data.dataset == "ind":
        root = config.data_root
        try:
            ind.find_recordings(root)
        except FileNotFoundError as error:
            raise ConfigError(f"{config.path}: field 'data.root': {error}") from None
        return root
    root = ensure_synthetic_world(config) if config.data.dataset == "synthetic" else config.data_root
    if not (root / "annotations").is_dir():
        raise ConfigError(f"{config.path}: field 'data.root': no SDD annotations/ folder under {root}")
    return root


def _selection(windows, selection: dict, config: ExperimentConfig, name: str) -> np.ndarray:
    unknown = sorted(set(selection) - _SELECTION_KEYS)
    if unknown:
        raise ConfigError(
            f"{config.path}: field 'data.{name}': unknown keys {unknown}; valid: {sorted(_SELECTION_KEYS)}"
        )
    absent = sorted(set(selection.get("labels") or ()) - set(windows.label.tolist()))
    if absent:
        raise ConfigError(
            f"{config.path}: field 'data.{name}.labels': {absent} not in the data under {config.data_root} "
            f"(labels present: {sorted(set(windows.label.tolist()))})"
        )
    mask = windows.filter(scenes=None, labels=selection.get("labels"))
    scene_names = np.char.rpartition(windows.scene_id.astype(str), "_")[:, 0]

    def in_scenes(scenes):
        return np.isin(windows.scene_id, list(scenes)) | np.isin(scene_names, list(scenes))

    if selection.get("scenes"):
        mask &= in_scenes(selection["scenes"])
    if selection.get("exclude_scenes"):
        mask &= ~in_scenes(selection["exclude_scenes"])
    if selection.get("speed"):
        low, high = selection["speed"]
        mask &= (windows.avg_speed >= low) & (windows.avg_speed < high)
    if selection.get("min_avg_speed") is not None:
        mask &= windows.avg_speed >= float(selection["min_avg_speed"])
    if selection.get("recordings"):
        if config.data.dataset != "ind":
            raise ConfigError(f"{config.path}: field 'data.{name}.recordings': only inD data has recordings")
        from peft_motion.data.ind import split_track_id

        wanted = [int(recording) for recording in selection["recordings"]]
        mask &= np.isin(split_track_id(windows.track_id)[0], wanted)
    ids = np.flatnonzero(mask)
    if not len(ids):
        raise ConfigError(f"{config.path}: field 'data.{name}': no windows match {selection} under {config.data_root}")
    return ids


def _load_windows(config: ExperimentConfig, root: Path, obs_len: int, pred_len: int):
    data = config.data
    reader = _reader(config)
    if data.horizon not in ("shortterm", "longterm"):
        raise ConfigError(
            f"{config.path}: field 'data.horizon': expected 'shortterm' or 'longterm', got {data.horizon!r}"
        )
    horizon = reader.LONG_TERM if data.horizon == "longterm" else reader.SHORT_TERM
    if horizon["obs_len"] != obs_len or horizon["window"] != obs_len + pred_len:
        raise ConfigError(
            f"{config.path}: data.horizon {data.horizon!r} gives {horizon['obs_len']} + "
            f"{horizon['window'] - horizon['obs_len']} steps but the model expects {obs_len} + {pred_len}"
        )
    try:
        return reader.load_windows(root, step=horizon["step"], window=horizon["window"], stride=horizon["stride"])
    except (FileNotFoundError, ValueError) as error:
        raise ConfigError(f"{config.path}: field 'data.root': {error}") from None


def _segmentation_network(config: ExperimentConfig):
    """The network of ``data.segmentation`` (the authors' smp checkpoint) and an id for its cached outputs."""
    from peft_motion.data import scenes
    from peft_motion.data.cache import file_identity

    path = Path(config.data.segmentation).expanduser()
    try:
        network = scenes.load_smp_segmentation(path, trust_pickle=config.data.segmentation_trust_pickle)
    except (ImportError, ValueError, RuntimeError, OSError) as error:
        raise ConfigError(f"{config.path}: field 'data.segmentation': cannot load {path}: {error}") from None
    return network, str(sorted(file_identity(path).items()))


def _scene_sources(config: ExperimentConfig, root: Path, scene_ids: list[str], kind: str) -> dict[str, Path]:
    """Scene id → mask or image file for the experiment's scenes; a missing one is a ``ConfigError``."""
    from peft_motion.data import ind
    from peft_motion.data.scenes import sdd_scene_file

    if config.data.dataset == "ind":  # every scene with windows has a background: only masks can be missing
        found = ind.scene_masks(root) if kind == "mask" else ind.scene_backgrounds(root)
        sources = {sid: found.get(sid, root / "masks" / f"{sid}_mask.png") for sid in scene_ids}
    else:
        sources = {sid: sdd_scene_file(root, sid, kind) for sid in scene_ids}
    missing = sorted(sid for sid, path in sources.items() if not path.is_file())
    if missing:
        hint = (
            "; real inD ships no masks: set data.segmentation to a segmentation checkpoint (e.g. the authors' "
            "inD_segmentation.pth) to segment the XX_background.png images, or provide the masks"
            if kind == "mask"
            else ""
        )
        raise ConfigError(
            f"{config.path}: no scene {kind} for {missing} under {root} (expected {sources[missing[0]]}){hint}"
        )
    return sources


def _scene_maps(config: ExperimentConfig, root: Path, scene_ids: list[str], resize_factor: float):
    from peft_motion.data.scenes import SceneMaps

    if config.data.segmentation is None:
        return SceneMaps(_scene_sources(config, root, scene_ids, "mask"), resize_factor, kind="mask")
    sources = _scene_sources(config, root, scene_ids, "image")
    network, network_id = _segmentation_network(config)
    return SceneMaps(
        sources, resize_factor, kind="image", segmentation=network, cache_dir="auto", segmentation_id=network_id
    )


def build_experiment_data(config: ExperimentConfig, model_config) -> ExperimentData:
    """Load the windows and scene maps and cut the source/target splits; checks N_target fits.

    Level 5 experiments get ``peft_motion.training.l5.L5ExperimentData`` (same attributes) instead.
    """
    from peft_motion.data.datasets import TrajectoryCollator
    from peft_motion.data.splits import random_split

    data = config.data
    if data.dataset == "l5":
        from peft_motion.training.l5 import build_l5_data

        return build_l5_data(config, model_config)
    root = _dataset_root(config)
    windows = _load_windows(config, root, model_config.obs_len, model_config.pred_len)
    source_ids = _selection(windows, data.source, config, "source")
    target_ids = _selection(windows, data.target, config, "target")
    overlap = np.intersect1d(source_ids, target_ids).size
    if overlap:
        raise ConfigError(f"{config.path}: data.source and data.target share {overlap} windows")
    val_fraction, test_fraction = data.source_split[1], data.source_split[2]
    source = random_split(source_ids, val=val_fraction, test=test_fraction, seed=data.split_seed)
    if config.pretrain.max_train_windows:
        source = source.with_train(source.train[: config.pretrain.max_train_windows])
    target_test = data.target_test if data.target_test is not None else 0.2
    try:
        target = random_split(target_ids, val=data.target_val, test=target_test, seed=data.split_seed)
    except ValueError as error:
        raise ConfigError(f"{config.path}: fields 'data.target_val'/'data.target_test': {error}") from None
    check_n_target(config, len(target.train))
    test_ids = target.test
    if config.evaluation.max_test_windows:
        test_ids = test_ids[: config.evaluation.max_test_windows]
    scene_ids = sorted(set(windows.scene_id[np.concatenate([source_ids, target_ids])].tolist()))
    scene_maps = _scene_maps(config, root, scene_ids, model_config.resize_factor)
    experiment = ExperimentData(
        config=config,
        windows=windows,
        scene_maps=scene_maps,
        source_train=None,
        source_val=None,
        source_test=None,
        target_pool=target.train,
        target_val=None,
        target_test=None,
        collator=TrajectoryCollator(model_config.heatmap_template_size),
    )
    experiment.source_train = experiment.dataset(source.train, augment=config.pretrain.augment)
    experiment.source_val = experiment.dataset(source.val)
    experiment.source_test = experiment.dataset(source.test)
    experiment.target_val = experiment.dataset(target.val)
    experiment.target_test = experiment.dataset(test_ids)
    return experiment
