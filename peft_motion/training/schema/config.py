"""The experiment config: one YAML file per paper setup, loaded into dataclasses and validated up front.

Everything a run needs is checked when the file is loaded (unknown keys, methods, groups, schedules,
missing files) or, for what needs the data or the checkpoint, by ``check_*`` helpers the commands call
before any training starts. Relative paths are resolved against the current directory; the environment
variable ``PEFT_MOTION_DATA_ROOT`` overrides ``data.root`` (its ``sdd/``, ``ind/`` or ``l5/`` subfolder when it
holds one, so one variable serves every dataset).
"""

import dataclasses
import json
import math
import os
import re
import types
import typing
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from peft_motion.adaptation import METHODS as ADAPTATION_METHODS
from peft_motion.deprecation import moved_names
from peft_motion.errors import ConfigError, OutputDirError
from peft_motion.precision import PRECISIONS
from peft_motion.tasks import task_named
from peft_motion.training.schema.registry import DATASET_SECTIONS, DATASETS, MODEL_TYPES, model_entry
from peft_motion.tuners.mosa.presets import GROUP_PATTERNS


__all__ = [
    "ADAPTATION_METHODS",
    "DATASETS",
    "DATA_ROOT_ENV",
    "AdaptConfig",
    "ConfigError",
    "DataConfig",
    "EvaluationConfig",
    "ExperimentConfig",
    "MethodSpec",
    "ModelConfig",
    "PretrainConfig",
    "check_checkpoint_fits",
    "check_n_target",
    "check_output_dir",
    "load_experiment_config",
    "parse_setting",
]

DATA_ROOT_ENV = "PEFT_MOTION_DATA_ROOT"
BATCHINGS = ("random", "scene")
"""``random`` batches over the whole training set, or ``scene``: each batch from one scene (the authors' loader)."""
LR_SCHEDULES = ("constant", "step", "one_cycle")
"""``constant`` (inD), ``step`` (MultiStepLR, SDD: ×gamma after the milestone epochs), ``one_cycle`` (Level 5)."""
VALIDATION_METRICS = ("ade", "fde")
"""What the per-epoch validation measures: whole trajectories (``ade``, the authors') or the sampled goals only."""


@dataclass
class DataConfig:
    """Where the data lives and which windows form the source and target domains.

    ``source`` and ``target`` are selections handed to the data package (scenes, labels, speed range, …);
    ``mode`` is ``scene`` (the authors' whole-scene input) or ``crop`` (a ``crop_size`` window around the
    last observed position, or ``crop_ahead`` steps ahead of it along the observed velocity, for CPUs).
    ``source_test`` (a selection), when set, is the source test set instead of ``source_split``'s test fraction
    (the TrajNet test videos); an empty ``target`` means a pretraining-only experiment. ``masks`` overrides the
    folder of ``<scene>_mask.png`` files; ``missing_scene_maps: skip`` leaves out (with a warning naming them) the
    scenes that have no mask, instead of failing. Scene maps come from the label masks by default; ``segmentation``
    (a checkpoint for ``peft_motion.data.scenes.load_smp_segmentation``) segments the scene images instead
    (SDD ``reference.jpg``, inD ``XX_background.png``), ``segmentation_trust_pickle`` allowing the authors'
    pickled file. Level 5 (``dataset: l5``) uses ``source``, ``target``, ``validation`` and ``test`` as zarr
    selections and ``raster`` for the raster options (``peft_motion.training.datasets.level5``). ``split_seed`` seeds the
    source split and the target's validation/test/pool split; ``split_seeds`` (distinct integers), when set,
    makes a benchmark repeat the target split once per seed (the base and its source split stay those of
    ``split_seed``), so that its spread includes which windows were drawn. For ``dataset: synthetic``, a ``root``
    without a world gets one generated there: ``synthetic_world`` (a name of ``peft_motion.data.synthetic.WORLDS``;
    default ``demo``) with ``synthetic_seed`` (default 0); a ``root`` that holds a world is used as it is, unless
    ``synthetic_world`` is set and names another world or seed (then a clear error).
    """

    dataset: str = "sdd"
    root: str = "../shared/data"
    horizon: str = "shortterm"
    mode: str = "scene"
    crop_size: int = 256
    crop_ahead: int = 0
    source: dict = field(default_factory=dict)
    source_test: dict = field(default_factory=dict)
    target: dict = field(default_factory=dict)
    source_split: tuple[float, float, float] = (0.7, 0.1, 0.2)
    target_val: int = 80
    target_test: int | None = None
    n_target_rule: str = "first"
    split_seed: int = 1
    split_seeds: tuple[int, ...] | None = None
    synthetic_seed: int | None = None
    synthetic_world: str | None = None
    segmentation: str | None = None
    segmentation_trust_pickle: bool = False
    masks: str | None = None
    missing_scene_maps: str = "error"
    validation: dict = field(default_factory=dict)
    test: dict = field(default_factory=dict)
    raster: dict = field(default_factory=dict)


@dataclass
class ModelConfig:
    """Which forecaster: ``type`` (ynet, ynet_mod, vit_planner), a preset of the authors' settings, and overrides.

    ``vit_planner`` (Level 5) has no preset: ``overrides`` go to ``ViTPlannerConfig``.
    """

    type: str = "ynet"
    preset: str = "sdd_shortterm"
    overrides: dict = field(default_factory=dict)


@dataclass
class TrainConfig:
    """Optimisation settings shared by pretraining and adaptation (Adam, the paper's batch of 10)."""

    epochs: float = 100  # fractions allowed (the Trainer stops mid-epoch)
    batch_size: int = 10
    learning_rate: float = 5e-5
    lr_schedule: str = "constant"
    lr_milestones: tuple[float, ...] = (20,)
    lr_gamma: float = 0.1
    early_stop: int | None = None
    max_steps: int = -1
    # Gradient clipping: None (the authors: no clipping) or a max norm (transformers' own default is 1.0).
    max_grad_norm: float | None = None
    # 'random' batches over the whole training set, or 'scene': each batch from one scene (the authors' loader).
    batching: str = "random"
    # Validate and checkpoint every N optimiser steps (None: once per epoch). Resuming restarts from the last one.
    eval_steps: int | None = None
    dataloader_workers: int = 0
    # Model selection on the mean of the last N validation ADEs (the authors' --smooth_val uses 9); 1 = raw ADE.
    selection_window: int = 1


@dataclass
class PretrainConfig(TrainConfig):
    """Pretraining on the source domain; ``checkpoint`` skips it and loads that model instead; ``init_from`` trains
    starting from that model's weights (e.g. the zoo's TrajNet base continued on another crop size)."""

    augment: bool = False
    checkpoint: str | None = None
    init_from: str | None = None
    max_train_windows: int | None = None


@dataclass
class MethodSpec:
    """One adaptation method of the benchmark: ``method`` for ``prepare_for_adaptation`` plus its options."""

    name: str
    method: str
    learning_rate: float
    options: dict = field(default_factory=dict)
    selection_window: int | None = None  # None: the adapt section's
    n_target: tuple[int, ...] | None = None  # None: the adapt section's (a rank study may run only N = 30)

    @property
    def groups(self):
        """The method's groups option: a list, ``"auto"`` (chosen per run by ``peft_motion.select_groups`` from the
        run's N_target and validation windows, with the ``selection`` options), or None."""
        return self.options.get("groups")


@dataclass
class AdaptConfig(TrainConfig):
    """The few-shot protocol: methods × ``n_target`` × ``seeds``, each trained with these settings. ``augment``
    trains on the ×8 rotations and flips of the N_target windows (pretraining's augmentation; the authors'
    adaptation does not augment): an epoch is then 8 passes' worth of steps."""

    augment: bool = False
    methods: list[MethodSpec] = field(default_factory=list)
    n_target: tuple[int, ...] = (10, 20, 30)
    seeds: tuple[int, ...] = (1, 2, 3, 4, 5)


@dataclass
class EvaluationConfig:
    """K samples per agent, sampling rounds averaged at test time, plots of a few test scenes.

    ``val_metric`` is what the per-epoch validation measures and model selection / early stopping read: ``ade``
    (top-K ADE: whole trajectories, as the authors) or ``fde`` (top-K FDE of the sampled goals: no trajectory
    decoding, several times cheaper per validation). Test metrics are always both. ``paired_against`` names the
    method every cell is also compared with, paired, in the tables (default: the first full fine-tuning method);
    it changes the tables only, not a run (``--tabulate-only --set evaluation.paired_against=NAME`` re-tabulates).
    ``val_loss`` makes the per-epoch validation also report the training objective on the validation windows
    (``eval_loss`` in each run's learning curve and figure); it changes no error and no selection, so it is left
    out of the runs' settings digests.
    """

    num_samples: int = 20
    num_rounds: int = 3
    val_rounds: int = 1
    val_metric: str = "ade"
    plot_scenes: int = 4
    max_test_windows: int | None = None
    paired_against: str | None = None
    val_loss: bool = False

    @property
    def goals_only(self) -> bool:
        """Whether a validation samples the goals alone (``val_metric: fde``), decoding no trajectory."""
        return self.val_metric == "fde"


@dataclass
class ExperimentConfig:
    name: str
    path: Path
    output_dir: Path
    data: DataConfig
    model: ModelConfig
    pretrain: PretrainConfig
    adapt: AdaptConfig
    evaluation: EvaluationConfig
    show_progress: bool = True
    torch_threads: int | None = None
    workers: int = 1
    channels_last: bool | None = None
    precision: str = "auto"  # bf16 where the CPU computes it natively (AMX or AVX512-BF16), else fp32

    @property
    def data_root(self) -> Path:
        """``data.root``; for real datasets ``$PEFT_MOTION_DATA_ROOT`` overrides it (not for the generated world)."""
        entry = DATASETS.get(self.data.dataset)
        override = os.environ.get(DATA_ROOT_ENV) if entry is None or entry.environment_root else None
        if not override:
            return Path(self.data.root).expanduser().resolve()
        override = Path(override).expanduser().resolve()
        return override / self.data.dataset if (override / self.data.dataset).is_dir() else override

    def method(self, name: str) -> MethodSpec:
        for spec in self.adapt.methods:
            if spec.name == name:
                return spec
        raise ConfigError(
            f"{self.path}: adapt.methods has no method {name!r}; known: {[m.name for m in self.adapt.methods]}"
        )


def _fail(path: Path, field_name: str, message: str) -> ConfigError:
    return ConfigError(f"{path}: field '{field_name}': {message}")


def _build(cls, values: Any, path: Path, prefix: str, **extra):
    """Dataclass ``cls`` from a mapping, rejecting unknown keys and converting lists to tuples."""
    if values is None:
        values = {}
    if not isinstance(values, dict):
        raise _fail(path, prefix, f"expected a mapping, got {type(values).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields) - set(extra))
    if unknown:
        raise _fail(path, prefix, f"unknown keys {unknown}; valid keys: {sorted(set(fields) - set(extra))}")
    kwargs = {}
    for key, value in values.items():
        default = fields[key].default
        kwargs[key] = tuple(value) if isinstance(value, list) and isinstance(default, tuple) else value
    try:
        return cls(**kwargs, **extra)
    except TypeError as error:
        raise _fail(path, prefix, str(error)) from None


def normalise_groups(groups, path: Path, field_name: str, model_type: str) -> list[str]:
    """Group names from a list or an ``S+F``-style string, checked against the model's group presets."""
    if isinstance(groups, str):
        groups = groups.replace("+", ",").split(",")
    entry = model_entry(model_type)
    names = [entry.group_aliases.get(str(g).strip(), str(g).strip()) for g in groups]
    presets = GROUP_PATTERNS[entry.group_family]
    patterns = [re.escape(key).replace(re.escape("{N}"), r"\d+") for key in presets]
    unknown = [g for g in names if not any(re.fullmatch(p, g) for p in patterns)]
    if unknown or not names:
        valid = sorted(presets) + list(entry.group_aliases)
        raise _fail(path, field_name, f"unknown groups {unknown or groups} for {model_type}; valid: {valid}")
    return names


def _methods(values: Any, path: Path, model_type: str, pretrain_only: bool = False) -> list[MethodSpec]:
    if values is None and pretrain_only:
        return []
    if not isinstance(values, dict) or not values:
        raise _fail(path, "adapt.methods", "expected a non-empty mapping of name -> {learning_rate, ...}")
    specs = []
    for name, options in values.items():
        where = f"adapt.methods.{name}"
        options = dict(options or {})
        method = options.pop("method", name)
        if method not in ADAPTATION_METHODS:
            raise _fail(path, where, f"unknown method {method!r}; valid: {list(ADAPTATION_METHODS)}")
        if "learning_rate" not in options:
            raise _fail(path, where, "missing learning_rate (the paper sets one per method)")
        learning_rate = _number(path, f"{where}.learning_rate", options.pop("learning_rate"), strict_low=0)
        selection_window = options.pop("selection_window", None)
        if selection_window is not None and (not isinstance(selection_window, int) or selection_window < 1):
            raise _fail(path, f"{where}.selection_window", f"expected an integer >= 1, got {selection_window!r}")
        n_target = options.pop("n_target", None)
        if n_target is not None:
            if not isinstance(n_target, list) or not n_target:
                raise _fail(path, f"{where}.n_target", f"expected a non-empty list of sample counts, got {n_target!r}")
            n_target = tuple(_number(path, f"{where}.n_target", v, integer=True, low=1) for v in n_target)
        if options.get("groups") == "auto":
            if method != "mosa":
                raise _fail(path, f"{where}.groups", f"'auto' chooses MoSA's groups; method {method!r} takes a list")
        elif "groups" in options:
            options["groups"] = normalise_groups(options["groups"], path, f"{where}.groups", model_type)
        if "selection" in options:
            _check_selection(path, f"{where}.selection", options)
        specs.append(
            MethodSpec(
                name=str(name),
                method=method,
                learning_rate=learning_rate,
                options=options,
                selection_window=selection_window,
                n_target=n_target,
            )
        )
    return specs


SELECTION_OPTIONS = ("selector", "steps", "lr", "batch_size", "max_groups", "max_parameters", "keep_fraction")
"""The ``selection`` options of a method with ``groups: auto`` (``peft_motion.select_groups`` keywords)."""


def _check_selection(path: Path, field_name: str, options: dict) -> None:
    """``selection`` goes with ``groups: auto`` and takes :data:`SELECTION_OPTIONS` only."""
    selection = options["selection"]
    if options.get("groups") != "auto":
        raise _fail(path, field_name, "selection options need groups: auto (the groups are then chosen per run)")
    if not isinstance(selection, dict):
        raise _fail(path, field_name, f"expected a mapping of {list(SELECTION_OPTIONS)}, got {selection!r}")
    unknown = sorted(set(selection) - set(SELECTION_OPTIONS))
    if unknown:
        raise _fail(path, field_name, f"unknown keys {unknown}; valid: {list(SELECTION_OPTIONS)}")


def _number(path: Path, field_name: str, value, *, integer: bool = False, low=None, strict_low=None):
    """``value`` as a checked int/float (YAML may give a string such as ``"1e-4"``); errors name the field."""
    if isinstance(value, bool):
        raise _fail(path, field_name, f"expected a number, got {value!r}")
    if integer:
        if not isinstance(value, int):
            raise _fail(path, field_name, f"expected an integer, got {value!r}")
    else:
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise _fail(path, field_name, f"expected a number, got {value!r}") from None
        if not math.isfinite(value):
            raise _fail(path, field_name, f"expected a finite number, got {value!r}")
    if low is not None and value < low:
        raise _fail(path, field_name, f"expected a value >= {low}, got {value!r}")
    if strict_low is not None and value <= strict_low:
        raise _fail(path, field_name, f"expected a value > {strict_low}, got {value!r}")
    return value


def _check_train(config: TrainConfig, path: Path, prefix: str) -> None:
    config.epochs = _number(path, f"{prefix}.epochs", config.epochs, strict_low=0)
    config.batch_size = _number(path, f"{prefix}.batch_size", config.batch_size, integer=True, low=1)
    config.max_steps = _number(path, f"{prefix}.max_steps", config.max_steps, integer=True, low=-1)
    config.learning_rate = _number(path, f"{prefix}.learning_rate", config.learning_rate, strict_low=0)
    config.lr_gamma = _number(path, f"{prefix}.lr_gamma", config.lr_gamma, strict_low=0)
    if config.early_stop is not None:
        config.early_stop = _number(path, f"{prefix}.early_stop", config.early_stop, integer=True, low=1)
    if not isinstance(config.lr_milestones, tuple):
        raise _fail(path, f"{prefix}.lr_milestones", f"expected a list of epochs, got {config.lr_milestones!r}")
    config.lr_milestones = tuple(
        _number(path, f"{prefix}.lr_milestones", m, strict_low=0) for m in config.lr_milestones
    )
    if config.lr_schedule not in LR_SCHEDULES:
        raise _fail(path, f"{prefix}.lr_schedule", f"expected one of {list(LR_SCHEDULES)}, got {config.lr_schedule!r}")
    if config.batching not in BATCHINGS:
        raise _fail(path, f"{prefix}.batching", f"expected one of {list(BATCHINGS)}, got {config.batching!r}")
    if config.max_grad_norm is not None:
        config.max_grad_norm = _number(path, f"{prefix}.max_grad_norm", config.max_grad_norm, strict_low=0)
    for name in ("eval_steps", "dataloader_workers"):
        value, low = getattr(config, name), 1 if name == "eval_steps" else 0
        if value is not None and (not isinstance(value, int) or isinstance(value, bool) or value < low):
            raise _fail(path, f"{prefix}.{name}", f"expected an integer >= {low}, got {value!r}")
    if not isinstance(config.selection_window, int) or config.selection_window < 1:
        raise _fail(path, f"{prefix}.selection_window", f"expected an integer >= 1, got {config.selection_window!r}")


def _merged(raw: dict, overrides: dict) -> dict:
    """``raw`` with ``overrides`` merged in, mapping into mapping at every depth (a value replaces a value)."""
    merged = dict(raw)
    for key, value in overrides.items():
        current = merged.get(key)
        merged[key] = _merged(current, value) if isinstance(value, dict) and isinstance(current, dict) else value
    return merged


def parse_setting(setting: str, overrides: dict | None = None) -> dict:
    """``overrides`` with one ``dotted.field=value`` setting added (the value read as YAML: ``1e-3`` a number,
    ``[1, 2]`` a list, ``random`` a string), for :func:`load_experiment_config`."""
    field_name, separator, text = setting.partition("=")
    keys = field_name.strip().split(".")
    if not separator or not all(keys):
        raise ConfigError(f"--set {setting!r}: expected FIELD=VALUE with a dotted field, e.g. data.split_seed=2")
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise ConfigError(f"--set {setting!r}: the value is not valid YAML: {error}") from None
    for key in reversed(keys):
        value = {key: value}
    return _merged(overrides or {}, value)


def load_experiment_config(path: str | os.PathLike, overrides: dict | None = None) -> ExperimentConfig:
    """Read and validate an experiment YAML; ``overrides`` (nested mappings, merged into the file's at every
    depth, see :func:`parse_setting`) are applied first."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: experiment config not found")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise ConfigError(f"{path}: not valid YAML: {error}") from None
    if raw is None:
        raise ConfigError(
            f"{path}: the file is empty (or only comments); an experiment needs at least data, model and adapt "
            "(see experiments/)"
        )
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {type(raw).__name__}")
    raw = _merged(raw, overrides or {})
    _reject_non_finite(path, raw)
    known = {
        "name",
        "output_dir",
        "data",
        "model",
        "pretrain",
        "adapt",
        "evaluation",
        "show_progress",
        "torch_threads",
        "workers",
        "channels_last",
        "precision",
    }
    unknown = sorted(set(raw) - known)
    if unknown:
        raise ConfigError(f"{path}: unknown top-level keys {unknown}; valid: {sorted(known)}")

    model = _build(ModelConfig, raw.get("model"), path, "model")
    if model.type not in MODEL_TYPES:
        raise _fail(path, "model.type", f"expected one of {list(MODEL_TYPES)}, got {model.type!r}")
    adapt_raw = dict(raw.get("adapt") or {})
    dataset = DATASETS.get((raw.get("data") or {}).get("dataset", DataConfig.dataset))
    pretrain_only = not (raw.get("data") or {}).get("target") and not (dataset and dataset.needs_target)
    methods = _methods(adapt_raw.pop("methods", None), path, model.type, pretrain_only)
    config = ExperimentConfig(
        name=str(raw.get("name") or path.stem),
        path=path,
        output_dir=Path(raw.get("output_dir") or Path("runs") / path.stem),
        data=_build(DataConfig, raw.get("data"), path, "data"),
        model=model,
        pretrain=_build(PretrainConfig, raw.get("pretrain"), path, "pretrain"),
        adapt=_build(AdaptConfig, adapt_raw, path, "adapt", methods=methods),
        evaluation=_build(EvaluationConfig, raw.get("evaluation"), path, "evaluation"),
        show_progress=_boolean(path, "show_progress", raw.get("show_progress", True)),
        torch_threads=raw.get("torch_threads"),
        workers=_number(path, "workers", raw.get("workers", 1), integer=True, low=1),
        channels_last=raw.get("channels_last"),
        precision=raw.get("precision", "auto"),
    )
    if config.precision not in PRECISIONS:
        raise _fail(
            path,
            "precision",
            f"expected one of {list(PRECISIONS)} (auto: bf16 where the CPU has it), got {config.precision!r}",
        )
    if config.torch_threads is not None:
        config.torch_threads = _number(path, "torch_threads", config.torch_threads, integer=True, low=1)
    if config.channels_last not in (None, True, False):
        raise _fail(
            path, "channels_last", f"expected true, false or null (null: on CPU), got {config.channels_last!r}"
        )
    _check_train(config.pretrain, path, "pretrain")
    _check_train(config.adapt, path, "adapt")
    if config.data.dataset not in DATASETS:
        raise _fail(path, "data.dataset", f"expected one of {list(DATASETS)}, got {config.data.dataset!r}")
    _check_dataset_and_model(config)
    _check_sections(config, raw)
    if config.data.segmentation is not None and not Path(config.data.segmentation).expanduser().is_file():
        raise _fail(path, "data.segmentation", f"segmentation checkpoint {config.data.segmentation} not found")
    if config.data.mode not in ("scene", "crop"):
        raise _fail(path, "data.mode", f"expected 'scene' or 'crop', got {config.data.mode!r}")
    if config.data.missing_scene_maps not in ("error", "skip"):
        raise _fail(
            path, "data.missing_scene_maps", f"expected 'error' or 'skip', got {config.data.missing_scene_maps!r}"
        )
    if not isinstance(config.data.crop_ahead, int) or config.data.crop_ahead < 0:
        raise _fail(path, "data.crop_ahead", f"expected an integer >= 0 (steps), got {config.data.crop_ahead!r}")
    if config.data.n_target_rule not in ("first", "random"):
        raise _fail(path, "data.n_target_rule", f"expected 'first' or 'random', got {config.data.n_target_rule!r}")
    if not config.adapt.n_target or min(config.adapt.n_target) < 1:
        raise _fail(path, "adapt.n_target", f"expected positive sample counts, got {config.adapt.n_target}")
    for name in ("checkpoint", "init_from"):
        folder = getattr(config.pretrain, name)
        if folder is not None and not (Path(folder) / "config.json").is_file():
            raise _fail(path, f"pretrain.{name}", f"{folder} is not a saved model folder (no config.json)")
    if config.pretrain.checkpoint is not None and config.pretrain.init_from is not None:
        raise _fail(
            path, "pretrain.init_from", "set checkpoint (no pretraining) or init_from (pretrain from it), not both"
        )
    return config


def _reject_non_finite(path: Path, value, field_name: str = "") -> None:
    """No ``.nan`` / ``.inf`` anywhere in the file (selections, raster options, overrides, method options included)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise _fail(path, field_name, f"expected a finite number, got {value!r}")
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for key, item in items:
        _reject_non_finite(
            path, item, f"{field_name}[{key}]" if isinstance(key, int) else f"{field_name}.{key}".lstrip(".")
        )


def _type_hints(cls) -> dict:
    """The field types of a config class (``torch`` resolvable, as the Hugging Face configs name ``torch.dtype``)."""
    import torch

    return typing.get_type_hints(cls, localns={"torch": torch})


def _check_typed(path: Path, field_name: str, value, hint) -> None:
    """``value`` must fit the type ``hint`` (``int``, ``float``, ``bool``, ``str``, ``X | None``, ``list[X]``,
    ``tuple[X, ...]``, ``Literal[...]``); other hints are not checked."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return
        for arg in (a for a in args if a is not type(None)):
            try:
                return _check_typed(path, field_name, value, arg)
            except ConfigError:
                continue
        raise _fail(path, field_name, f"expected {_describe(hint)}, got {value!r}")
    if origin is typing.Literal:
        if value not in args:
            raise _fail(path, field_name, f"expected one of {list(args)}, got {value!r}")
    elif origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise _fail(path, field_name, f"expected a list ({_describe(hint)}), got {value!r}")
        element = args[0] if args and (origin is list or args[-1] is Ellipsis or len(args) == 1) else None
        for index, item in enumerate(value):
            if element is not None:
                _check_typed(path, f"{field_name}[{index}]", item, element)
    elif hint is bool and not isinstance(value, bool):
        raise _fail(path, field_name, f"expected true or false, got {value!r}")
    elif hint is int and (not isinstance(value, int) or isinstance(value, bool)):
        raise _fail(path, field_name, f"expected an integer, got {value!r}")
    elif hint is float and (
        not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value)
    ):
        raise _fail(path, field_name, f"expected a finite number, got {value!r}")
    elif hint is str and not isinstance(value, str):
        raise _fail(path, field_name, f"expected a string, got {value!r}")


def _describe(hint) -> str:
    return getattr(hint, "__name__", None) if isinstance(hint, type) else str(hint).replace("typing.", "")


def check_output_dir(config: ExperimentConfig) -> None:
    """``output_dir`` must be a folder or creatable as one: no regular file at it or above it."""
    for folder in (config.output_dir, *config.output_dir.parents):
        if folder.exists():
            if not folder.is_dir():
                raise OutputDirError(
                    f"{config.path}: field 'output_dir': {config.output_dir} cannot be a folder, {folder} is a file"
                )
            return


def _boolean(path: Path, field_name: str, value) -> bool:
    if not isinstance(value, bool):
        raise _fail(path, field_name, f"expected true or false, got {value!r}")
    return value


def _check_sections(config: ExperimentConfig, raw: dict) -> None:
    """Types and ranges of the data, model, adapt and evaluation fields, and every method's options (MoSA's against
    ``MoSAConfig``), so that a bad value stops the run before any pretraining."""
    path, data = config.path, config.data
    split = data.source_split
    if not isinstance(split, tuple) or len(split) != 3:
        raise _fail(path, "data.source_split", f"expected [train, val, test] fractions, got {split!r}")
    split = tuple(_number(path, "data.source_split", v, low=0) for v in split)
    if abs(sum(split) - 1) > 1e-6:
        raise _fail(path, "data.source_split", f"the fractions must sum to 1, got {list(split)} (sum {sum(split):g})")
    data.source_split = split
    data.crop_size = _number(path, "data.crop_size", data.crop_size, integer=True, low=32)
    if data.crop_size % 32:
        raise _fail(path, "data.crop_size", f"expected a multiple of 32 (Y-Net's 5 poolings), got {data.crop_size}")
    data.target_val = _number(path, "data.target_val", data.target_val, low=0)
    data.split_seed = _number(path, "data.split_seed", data.split_seed, integer=True)
    if data.split_seeds is not None:
        seeds = data.split_seeds
        if not isinstance(seeds, (list, tuple)) or not seeds:
            raise _fail(path, "data.split_seeds", f"expected a non-empty list of integers, got {seeds!r}")
        seeds = tuple(_number(path, "data.split_seeds", v, integer=True) for v in seeds)
        if len(set(seeds)) != len(seeds):
            raise _fail(
                path, "data.split_seeds", f"expected distinct seeds, got {list(seeds)} (a repeat is one split)"
            )
        if not DATASETS[data.dataset].resplit:
            raise _fail(path, "data.split_seeds", f"{data.dataset} splits are set by its selections; remove it")
        data.split_seeds = seeds
    if data.target_test is not None:
        # a count stays an int (a fraction a float): the runs' settings digests hold the value as written
        count = isinstance(data.target_test, int)  # a bool is refused by _number either way
        data.target_test = _number(path, "data.target_test", data.target_test, integer=count, low=0)
    if data.synthetic_seed is not None:
        data.synthetic_seed = _number(path, "data.synthetic_seed", data.synthetic_seed, integer=True, low=0)
    if data.synthetic_world is not None:
        from peft_motion.data.synthetic import WORLDS

        if data.synthetic_world not in WORLDS:
            raise _fail(
                path, "data.synthetic_world", f"expected one of {sorted(WORLDS)}, got {data.synthetic_world!r}"
            )
    for section, name in (("pretrain", "max_train_windows"), ("evaluation", "max_test_windows")):
        value = getattr(getattr(config, section), name)
        if value is not None:
            setattr(getattr(config, section), name, _number(path, f"{section}.{name}", value, integer=True, low=1))
    for name in ("source", "source_test", "target"):
        if not isinstance(getattr(data, name), dict):
            raise _fail(path, f"data.{name}", f"expected a mapping (a selection), got {getattr(data, name)!r}")
    data.segmentation_trust_pickle = _boolean(path, "data.segmentation_trust_pickle", data.segmentation_trust_pickle)
    for section in ("pretrain", "adapt"):
        settings = getattr(config, section)
        settings.augment = _boolean(path, f"{section}.augment", settings.augment)
    adapt = config.adapt
    for name in ("n_target", "seeds"):
        values = getattr(adapt, name)
        if not isinstance(values, tuple) or (not values and (name == "n_target" or adapt.methods)):
            raise _fail(path, f"adapt.{name}", f"expected a non-empty list, got {values!r}")
        setattr(
            adapt,
            name,
            tuple(_number(path, f"adapt.{name}", v, integer=True, low=1 if name == "n_target" else 0) for v in values),
        )
    evaluation = config.evaluation
    for name in ("num_samples", "num_rounds", "val_rounds"):
        setattr(evaluation, name, _number(path, f"evaluation.{name}", getattr(evaluation, name), integer=True, low=1))
    evaluation.plot_scenes = _number(path, "evaluation.plot_scenes", evaluation.plot_scenes, integer=True, low=0)
    evaluation.val_loss = _boolean(path, "evaluation.val_loss", evaluation.val_loss)
    names = [m.name for m in config.adapt.methods]
    if evaluation.paired_against is not None and evaluation.paired_against not in names:
        raise _fail(
            path,
            "evaluation.paired_against",
            f"expected a method of adapt.methods {names}, got {evaluation.paired_against!r}",
        )
    if evaluation.val_metric not in VALIDATION_METRICS:
        expected = " or ".join(map(repr, VALIDATION_METRICS))
        raise _fail(path, "evaluation.val_metric", f"expected {expected}, got {evaluation.val_metric!r}")
    _check_model_overrides(config)
    _check_method_options(config)


def _check_model_overrides(config: ExperimentConfig) -> None:
    """Unknown ``model.overrides`` keys (a typo such as ``encoder_chanels``) are errors, not config attributes."""
    model = config.model
    if not isinstance(model.overrides, dict):
        raise _fail(config.path, "model.overrides", f"expected a mapping, got {model.overrides!r}")
    config_cls = MODEL_TYPES[model.type].config_class
    known = set(config_cls().to_dict())
    unknown = sorted(set(model.overrides) - known)
    if unknown:
        raise _fail(
            config.path,
            "model.overrides",
            f"unknown {config_cls.__name__} fields {unknown}; valid: {sorted(k for k in known if not k.startswith('_'))}",
        )
    hints = _type_hints(config_cls)
    for key, value in model.overrides.items():
        _check_typed(config.path, f"model.overrides.{key}", value, hints.get(key))


def _check_method_options(config: ExperimentConfig) -> None:
    """Each method's options must build its config (MoSA: ``MoSAConfig``, PA: ``ParallelConfig``) or be empty."""
    from peft_motion.tuners import MoSAConfig, ParallelConfig

    for spec in config.adapt.methods:
        where = f"adapt.methods.{spec.name}"
        _number(config.path, f"{where}.learning_rate", spec.learning_rate, strict_low=0)
        chosen_per_run = ("extra_trainable", "adapter_name", "selection", *(("groups",) * (spec.groups == "auto")))
        options = {k: v for k, v in spec.options.items() if k not in chosen_per_run}
        if spec.method in ("mosa", "parallel"):
            config_cls = MoSAConfig if spec.method == "mosa" else ParallelConfig
            hints = _type_hints(config_cls)
            for key, value in options.items():
                if key != "groups":
                    _check_typed(config.path, f"{where}.{key}", value, hints.get(key))
            try:
                config_cls(**options)
            except (TypeError, ValueError) as error:
                raise _fail(config.path, where, f"invalid {config_cls.__name__} options {options}: {error}") from None
        elif set(options) - {"groups"}:
            raise _fail(
                config.path, where, f"method {spec.method!r} takes no options but groups, got {sorted(options)}"
            )


def _check_dataset_and_model(config: ExperimentConfig) -> None:
    """The dataset and the model serve the same task (``peft_motion.tasks``; Level 5 data with the ViT planner, the
    heatmap datasets with Y-Net), K fits the task's model, the ``data`` sections set are the dataset's own, and the
    dataset's own check passes."""
    path, data, model = config.path, config.data, config.model
    dataset, model_type = DATASETS[data.dataset], MODEL_TYPES[model.type]
    if dataset.task != model_type.task:
        fitting = [name for name, entry in MODEL_TYPES.items() if entry.task == dataset.task]
        raise _fail(
            path,
            "model.type",
            f"{model.type!r} does not fit data.dataset {data.dataset!r}: {dataset.label or dataset.name} data goes "
            f"with {' / '.join(fitting)} (the {dataset.task} task)",
        )
    task = task_named(dataset.task)
    if task.samples is not None and config.evaluation.num_samples != task.samples:
        raise _fail(
            path, "evaluation.num_samples", f"the {model.type} model makes {task.samples} forecast(s): set it to that"
        )
    foreign = [name for name in DATASET_SECTIONS if getattr(data, name) and name not in dataset.sections]
    if foreign:
        readers = [name for name, entry in DATASETS.items() if set(foreign) <= set(entry.sections)]
        raise _fail(path, "data", f"{', '.join(foreign)}: selections of datasets {readers}, not of {data.dataset}")
    if dataset.check is not None:
        dataset.check(config)


def check_n_target(config: ExperimentConfig, num_target_train: int) -> None:
    """Every requested N_target must fit in the target training set."""
    requested = {*config.adapt.n_target, *(n for m in config.adapt.methods for n in m.n_target or ())}
    too_large = sorted(n for n in requested if n > num_target_train)
    if too_large:
        raise _fail(
            config.path,
            "adapt.n_target",
            f"{too_large} larger than the target training set ({num_target_train} windows after the "
            f"{config.data.target_val} validation and test windows are set aside)",
        )


_ARCHITECTURE_FIELDS = (
    "model_type",
    "backbone",
    "in_channels",
    "image_size",
    "future_num_frames",
    "semantic_classes",
    "obs_len",
    "pred_len",
    "waypoints",
    "encoder_channels",
    "decoder_channels",
    "n_fusion",
)


def check_checkpoint_fits(checkpoint: str | os.PathLike, expected_config) -> None:
    """Raise ``ConfigError`` when a saved model's architecture differs from ``expected_config``'s."""
    config_file = Path(checkpoint) / "config.json"
    if not config_file.is_file():
        raise ConfigError(f"{checkpoint}: not a saved model folder (no config.json)")
    saved = json.loads(config_file.read_text())
    expected = expected_config.to_dict()
    mismatched = {
        key: (saved.get(key), expected.get(key))
        for key in _ARCHITECTURE_FIELDS
        if key in expected or key in saved
        if saved.get(key) != expected.get(key)
    }
    if mismatched:
        details = ", ".join(f"{key}: checkpoint {got!r} vs config {want!r}" for key, (got, want) in mismatched.items())
        raise ConfigError(f"{checkpoint}: the checkpoint does not fit the experiment's model ({details})")


_moved = moved_names(__name__, {"GROUP_ALIASES": "peft_motion.training.schema.model_types.YNET_MOD_GROUP_ALIASES"})


def __getattr__(name: str):
    """The moved tables: ``GROUP_ALIASES`` (now the ``ynet_mod`` model type's) and ``GROUP_FAMILIES`` (now each
    model type's ``group_family``, ``training.schema.registry.MODEL_TYPES``), with a ``DeprecationWarning``."""
    if name != "GROUP_FAMILIES":
        return _moved(name)
    warnings.warn(
        f"{__name__}.GROUP_FAMILIES moved to peft_motion.training.schema.registry.MODEL_TYPES[type].group_family; the old "
        "name is removed in the next release",
        DeprecationWarning,
        stacklevel=2,
    )
    return {model_type: entry.group_family for model_type, entry in MODEL_TYPES.items()}
