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

import importlib
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from peft_motion.errors import DataError
from peft_motion.tasks import HEATMAP
from peft_motion.training.schema.config import ConfigError, ExperimentConfig, check_n_target
from peft_motion.training.schema.registry import DatasetEntry, dataset_entry, register_dataset


__all__ = [
    "WINDOW_READERS",
    "ExperimentData",
    "WindowReader",
    "build_experiment_data",
    "build_window_data",
    "ensure_synthetic_world",
    "register_window_dataset",
]

_SELECTION_KEYS = {"split", "scenes", "exclude_scenes", "labels", "speed", "min_avg_speed"}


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
            crop_ahead=data.crop_ahead,
            augment=augment,
        )

    def target_ids(self, n_target: int, seed: int) -> np.ndarray:
        from peft_motion.data.splits import select_n_target

        rule = self.config.data.n_target_rule
        return select_n_target(self.target_pool, n_target, rule=rule, seed=seed if rule == "random" else None)

    def target_subset(self, n_target: int, seed: int, augment: bool = False):
        return self.dataset(self.target_ids(n_target, seed), augment=augment)


def ensure_synthetic_world(config: ExperimentConfig) -> Path:
    """Generate the synthetic world of ``data.synthetic_world`` (default ``demo``) at the data root unless one is
    already there (saying so in one line on stderr, so that a mistyped ``data.root`` is seen); returns its SDD root.
    A world already there is used as it is, unless ``data.synthetic_world`` is set and the world differs from it."""
    from peft_motion.data.synthetic import WORLDS, world_matches, write_world

    root = config.data_root
    name = config.data.synthetic_world or "demo"
    seed = config.data.synthetic_seed or 0
    if (root / "world.json").is_file():
        if config.data.synthetic_world is not None and not world_matches(root, seed, WORLDS[name]):
            raise ConfigError(
                f"{config.path}: field 'data.synthetic_world': {root} holds another synthetic world than "
                f"{name!r} with seed {seed} (its world.json); choose a new data.root for it"
            )
        return root / "sdd"
    try:
        write_world(root, seed=seed, config=WORLDS[name])
    except FileExistsError as error:
        raise ConfigError(f"{config.path}: field 'data.root': {error}") from None
    print(
        f"peft-motion: data.root {root} held no synthetic world: generated a new one there ({name!r}, seed {seed})",
        file=sys.stderr,
    )
    return root / "sdd"


@dataclass(frozen=True)
class WindowReader:
    """How the heatmap protocol reads one trajectory dataset: the part of its :class:`DatasetEntry` that
    :func:`build_window_data` asks (one entry of :data:`WINDOW_READERS`).

    ``module`` (a module path, e.g. ``peft_motion.data.sdd``) has ``load_windows`` and the ``SHORT_TERM`` (and,
    where the dataset has it, ``LONG_TERM``) horizon; ``root(config)`` is the folder it loads (checked: a
    ``ConfigError`` otherwise); ``scene_file(config, root, scene_id, kind)`` the mask or image of a scene;
    ``splits(root)``, for a dataset with a predefined split, ``{split: [scene ids]}`` (the ``split`` key of a
    selection); ``check_masks(config, root, sources)``, where scene images exist beside the masks, refuses a mask
    whose size differs from its image's. ``filters`` adds selection keys of its own (key -> ``(windows, value) ->
    boolean mask``, e.g. inD's ``recordings``); ``missing_masks`` is the hint when scene masks are missing.
    """

    module: str
    root: Callable
    scene_file: Callable
    splits: Callable | None = None
    check_masks: Callable | None = None
    filters: dict = field(default_factory=dict)
    missing_masks: str = "or set data.missing_scene_maps: skip to leave those scenes out"

    @property
    def reader(self):
        return importlib.import_module(self.module)

    def load(self, root: Path, horizon: dict):
        return self.reader.load_windows(root, step=horizon["step"], window=horizon["window"], stride=horizon["stride"])


def _sdd_root(config: ExperimentConfig, root: Path | None = None) -> Path:
    root = config.data_root if root is None else root
    if not (root / "annotations").is_dir():
        raise ConfigError(f"{config.path}: field 'data.root': no SDD annotations/ folder under {root}")
    return root


def _synthetic_root(config: ExperimentConfig) -> Path:
    return _sdd_root(config, ensure_synthetic_world(config))


def _checked_root(finder: str):
    """A ``root(config)`` that checks the data root with ``peft_motion.data.<module>.<function>``."""
    module, function = finder.split(".")

    def root(config: ExperimentConfig) -> Path:
        try:
            getattr(importlib.import_module(f"peft_motion.data.{module}"), function)(config.data_root)
        except (FileNotFoundError, ValueError) as error:
            raise ConfigError(f"{config.path}: field 'data.root': {error}") from None
        return config.data_root

    return root


def _masks_folder(config: ExperimentConfig, default: Path) -> Path:
    return Path(config.data.masks).expanduser().resolve() if config.data.masks else default


def _sdd_scene_file(config: ExperimentConfig, root: Path, scene_id: str, kind: str) -> Path:
    from peft_motion.data.scenes import sdd_scene_file

    if kind == "mask":
        return _masks_folder(config, root / "masks") / f"{scene_id}_mask.png"
    return sdd_scene_file(root, scene_id, kind)


def _ind_scene_file(config: ExperimentConfig, root: Path, scene_id: str, kind: str) -> Path:
    from peft_motion.data import ind

    if kind == "mask" and config.data.masks:
        return _masks_folder(config, root) / f"{scene_id}_mask.png"
    found = ind.scene_masks(root) if kind == "mask" else ind.scene_backgrounds(root)
    return found.get(scene_id, root / "masks" / f"{scene_id}_mask.png")


def _check_sdd_mask_sizes(config: ExperimentConfig, root: Path, sources: dict[str, Path]) -> None:
    """An SDD mask must have its reference image's size (the trajectories are in that image's pixels). A video
    without ``reference.jpg`` cannot be checked: an error, or with ``data.missing_scene_maps: skip`` a warning,
    naming the videos and the skipped check."""
    images = {scene_id: _sdd_scene_file(config, root, scene_id, "image") for scene_id in sources}
    unchecked = sorted(scene_id for scene_id, image in images.items() if not image.is_file())
    if unchecked:
        message = (
            f"{config.path}: no reference image for {unchecked} (expected {images[unchecked[0]]}): the check that "
            "each mask has its reference image's size is skipped for them"
        )
        if config.data.missing_scene_maps == "error":
            raise ConfigError(f"{message}; add the images, or set data.missing_scene_maps: skip to go on unchecked")
        warnings.warn(f"{message} (data.missing_scene_maps: skip)", stacklevel=2)
    for scene_id, mask in sources.items():
        image = images[scene_id]
        if image.is_file():
            with _open_image(image) as reference, _open_image(mask) as labels:
                if reference.size != labels.size:
                    raise ConfigError(
                        f"{config.path}: scene mask {mask} is {labels.size[0]}x{labels.size[1]} px but its reference "
                        f"image {image} is {reference.size[0]}x{reference.size[1]} (width x height): the mask does not "
                        "belong to this video"
                    )


def _open_image(path: Path):
    """``PIL.Image.open`` whose failure (not an image, unreadable) is a ``DataError`` naming the file."""
    from PIL import Image, UnidentifiedImageError

    try:
        return Image.open(path)
    except (UnidentifiedImageError, OSError) as error:
        raise DataError(f"{path}: not a readable image ({type(error).__name__}: {error})") from None


def _trajnet_scene_file(config: ExperimentConfig, root: Path, scene_id: str, kind: str) -> Path:
    if kind != "mask":
        raise ConfigError(f"{config.path}: field 'data.segmentation': TrajNet files come without scene images")
    return _masks_folder(config, root.parent / "sdd" / "masks") / f"{scene_id}_mask.png"


def _trajnet_splits(root: Path) -> dict:
    from peft_motion.data import trajnet

    return trajnet.split_scenes(root)


def _ind_recordings(windows, recordings) -> np.ndarray:
    from peft_motion.data.ind import split_track_id

    return np.isin(split_track_id(windows.track_id)[0], [int(recording) for recording in recordings])


WINDOW_READERS: dict[str, WindowReader] = {}
"""``data.dataset`` → its :class:`WindowReader`, for the datasets registered by :func:`register_window_dataset`."""


def register_window_dataset(name: str, reader: WindowReader, label: str = "", **entry) -> DatasetEntry:
    """Register a trajectory dataset read through ``reader`` as a heatmap-task :class:`DatasetEntry` (built by
    :func:`build_window_data`); ``entry`` passes the entry's other fields (``environment_root``, ``resplit``…)."""
    registered = register_dataset(DatasetEntry(name, HEATMAP.name, build_window_data, label, **entry))
    WINDOW_READERS[name] = reader
    return registered


def _entry(config: ExperimentConfig) -> WindowReader:
    if config.data.dataset not in WINDOW_READERS:
        raise ConfigError(
            f"{config.path}: field 'data.dataset': {config.data.dataset!r} is not read by the heatmap protocol; "
            f"expected one of {sorted(WINDOW_READERS)}"
        )
    return WINDOW_READERS[config.data.dataset]


def _selection(windows, selection: dict, config: ExperimentConfig, name: str, root: Path) -> np.ndarray:
    filters = _entry(config).filters
    unknown = sorted(set(selection) - _SELECTION_KEYS - set(filters))
    if unknown:
        raise ConfigError(
            f"{config.path}: field 'data.{name}': unknown keys {unknown} for {config.data.dataset}; valid: "
            f"{sorted(_SELECTION_KEYS | set(filters))}"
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

    if selection.get("split"):
        splits_of = _entry(config).splits
        if splits_of is None:
            raise ConfigError(
                f"{config.path}: field 'data.{name}.split': {config.data.dataset} has no predefined split"
            )
        splits = splits_of(root)
        if selection["split"] not in splits:
            raise ConfigError(
                f"{config.path}: field 'data.{name}.split': expected one of {sorted(splits)}, "
                f"got {selection['split']!r}"
            )
        mask &= np.isin(windows.scene_id, splits[selection["split"]])
    if selection.get("scenes"):
        mask &= in_scenes(selection["scenes"])
    if selection.get("exclude_scenes"):
        mask &= ~in_scenes(selection["exclude_scenes"])
    if selection.get("speed"):
        low, high = selection["speed"]
        mask &= (windows.avg_speed >= low) & (windows.avg_speed < high)
    if selection.get("min_avg_speed") is not None:
        mask &= windows.avg_speed >= float(selection["min_avg_speed"])
    for key, keep in filters.items():
        if selection.get(key):
            mask &= keep(windows, selection[key])
    ids = np.flatnonzero(mask)
    if not len(ids):
        raise ConfigError(f"{config.path}: field 'data.{name}': no windows match {selection} under {config.data_root}")
    return ids


def _load_windows(config: ExperimentConfig, root: Path, obs_len: int, pred_len: int):
    data = config.data
    entry = _entry(config)
    if data.horizon not in ("shortterm", "longterm"):
        raise ConfigError(
            f"{config.path}: field 'data.horizon': expected 'shortterm' or 'longterm', got {data.horizon!r}"
        )
    reader = entry.reader
    if data.horizon == "longterm" and not hasattr(reader, "LONG_TERM"):
        raise ConfigError(f"{config.path}: field 'data.horizon': {data.dataset} has only the short-term horizon")
    horizon = reader.LONG_TERM if data.horizon == "longterm" else reader.SHORT_TERM
    if horizon["obs_len"] != obs_len or horizon["window"] != obs_len + pred_len:
        raise ConfigError(
            f"{config.path}: data.horizon {data.horizon!r} gives {horizon['obs_len']} + "
            f"{horizon['window'] - horizon['obs_len']} steps but the model expects {obs_len} + {pred_len}"
        )
    try:
        return entry.load(root, horizon)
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
    entry = _entry(config)
    sources = {sid: entry.scene_file(config, root, sid, kind) for sid in scene_ids}
    missing = sorted(sid for sid, path in sources.items() if not path.is_file())
    if missing:
        hint = entry.missing_masks if kind == "mask" else WindowReader.missing_masks
        raise ConfigError(
            f"{config.path}: no scene {kind} for {missing} under {root} (expected {sources[missing[0]]}); {hint}"
        )
    return sources


def _drop_scenes_without_maps(config: ExperimentConfig, root: Path, windows):
    """With ``data.missing_scene_maps: skip``, the windows of scenes that have no mask / image are left out (warned)."""
    if config.data.missing_scene_maps == "error":
        return windows
    kind = "image" if config.data.segmentation else "mask"
    entry = _entry(config)
    missing = [
        sid
        for sid in sorted(set(windows.scene_id.tolist()))
        if not entry.scene_file(config, root, sid, kind).is_file()
    ]
    if not missing:
        return windows
    dropped = np.isin(windows.scene_id, missing)
    warnings.warn(
        f"{config.path}: no scene {kind} for {missing}: left out their {int(dropped.sum())} of {len(windows)} "
        "windows (data.missing_scene_maps: skip)",
        stacklevel=2,
    )
    return windows.select(np.flatnonzero(~dropped))


def _scene_maps(config: ExperimentConfig, root: Path, scene_ids: list[str], resize_factor: float):
    from peft_motion.data.scenes import SceneMaps

    if config.data.segmentation is None:
        sources = _scene_sources(config, root, scene_ids, "mask")
        if _entry(config).check_masks is not None:
            _entry(config).check_masks(config, root, sources)
        return SceneMaps(sources, resize_factor, kind="mask")
    sources = _scene_sources(config, root, scene_ids, "image")
    network, network_id = _segmentation_network(config)
    return SceneMaps(
        sources, resize_factor, kind="image", segmentation=network, cache_dir="auto", segmentation_id=network_id
    )


def build_experiment_data(config: ExperimentConfig, model_config, target_split_seed: int | None = None):
    """The experiment's datasets, built by its dataset's registry entry (``training.schema.registry``): the window
    datasets' :func:`build_window_data`, Level 5's ``training.datasets.level5.build_l5_data``, or a plug-in's."""
    entry = dataset_entry(config.data.dataset)
    if target_split_seed is not None and not entry.resplit:
        raise ConfigError(f"{config.path}: field 'data.split_seeds': {entry.name} splits are set by the selections")
    return entry.build(config, model_config, target_split_seed)


def build_window_data(config: ExperimentConfig, model_config, target_split_seed: int | None = None) -> ExperimentData:
    """Load the windows and scene maps and cut the source/target splits; checks N_target fits.

    The source split is seeded by ``data.split_seed``; the target's validation/test/pool split by
    ``target_split_seed`` (one of ``data.split_seeds``) when given, else by ``data.split_seed`` too.
    """
    from peft_motion.data.datasets import TrajectoryCollator
    from peft_motion.data.splits import random_split

    data = config.data
    root = _entry(config).root(config)
    windows = _load_windows(config, root, model_config.obs_len, model_config.pred_len)
    windows = _drop_scenes_without_maps(config, root, windows)
    source_ids = _selection(windows, data.source, config, "source", root)
    held_out = {"target": data.target, "source_test": data.source_test}
    held_out_ids = {name: _selection(windows, sel, config, name, root) for name, sel in held_out.items() if sel}
    for name, ids in held_out_ids.items():
        overlap = np.intersect1d(source_ids, ids).size
        if overlap:
            raise ConfigError(f"{config.path}: data.source and data.{name} share {overlap} windows")
    val_fraction, test_fraction = data.source_split[1], data.source_split[2]
    if data.source_test:
        test_fraction = 0.0  # the source test set is the data.source_test selection
    source = random_split(source_ids, val=val_fraction, test=test_fraction, seed=data.split_seed)
    if data.source_test:
        source = replace(source, test=held_out_ids["source_test"])
    if config.pretrain.max_train_windows:
        source = source.with_train(source.train[: config.pretrain.max_train_windows])
    target_ids = held_out_ids.get("target", np.empty(0, dtype=np.int64))
    if len(target_ids):
        target_test = data.target_test if data.target_test is not None else 0.2
        try:
            target_seed = data.split_seed if target_split_seed is None else target_split_seed
            target = random_split(target_ids, val=data.target_val, test=target_test, seed=target_seed)
        except ValueError as error:
            raise ConfigError(f"{config.path}: fields 'data.target_val'/'data.target_test': {error}") from None
        check_n_target(config, len(target.train))
    else:  # a pretraining-only experiment (e.g. the TrajNet benchmark): no target domain
        target = random_split(target_ids, val=0, test=0, seed=data.split_seed)
    test_ids = target.test
    if config.evaluation.max_test_windows:
        test_ids = test_ids[: config.evaluation.max_test_windows]
    used = np.concatenate([source_ids, *held_out_ids.values()])
    scene_ids = sorted(set(windows.scene_id[used].tolist()))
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
    if len(target_ids):
        experiment.target_val = experiment.dataset(target.val)
        experiment.target_test = experiment.dataset(test_ids)
    for name in ("source_test", "target_test"):
        _warn_goals_outside(config, name, getattr(experiment, name))
    return experiment


def _warn_goals_outside(config: ExperimentConfig, name: str, dataset) -> None:
    """Count the test windows whose true goal lies outside the model's input, and warn when there are any."""
    if dataset is None or not len(dataset.indices):
        return
    outside = len(dataset.goals_outside_input())
    if outside:
        where = f"a {config.data.crop_size}-px crop" if config.data.mode == "crop" else "the scene"
        warnings.warn(
            f"{config.path}: {outside} of {len(dataset.indices)} {name} windows have their true goal outside the "
            f"model's input ({where}): their FDE cannot reach 0 (grow data.crop_size, set data.crop_ahead, or use "
            "data.mode: scene)",
            stacklevel=4,  # the caller of build_experiment_data
        )


_SDD = WindowReader("peft_motion.data.sdd", _sdd_root, _sdd_scene_file, check_masks=_check_sdd_mask_sizes)
register_window_dataset("sdd", _SDD, "SDD")
register_window_dataset(
    "synthetic",
    replace(_SDD, root=_synthetic_root),
    "the synthetic world's",
    environment_root=False,
)
register_window_dataset(
    "ind",
    WindowReader(
        "peft_motion.data.ind",
        _checked_root("ind.find_recordings"),
        _ind_scene_file,
        filters={"recordings": _ind_recordings},
        missing_masks="real inD ships no masks: set data.segmentation to a segmentation checkpoint (e.g. the "
        "authors' inD_segmentation.pth) to segment the XX_background.png images, or provide the masks",
    ),
    "inD",
)
register_window_dataset(
    "sdd_trajnet",
    WindowReader(
        "peft_motion.data.trajnet", _checked_root("trajnet.find_track_files"), _trajnet_scene_file, _trajnet_splits
    ),
    "TrajNet",
)
