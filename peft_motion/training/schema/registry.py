"""The two registries ``training/`` asks instead of naming a dataset or a model type.

``data.dataset`` names a :class:`DatasetEntry` and ``model.type`` a :class:`ModelEntry`; both name the task
(``peft_motion.tasks``) whose batches they make or read, and a config whose dataset and model serve different tasks
is refused. The schema (``training.schema.config``), the data assembly, the experiment steps, the protocol and the commands
look every dataset- or model-specific answer up here. The built-in entries register themselves on import: the
window datasets (SDD, the generated world, inD, TrajNet) in ``training.datasets.windows``, Level 5 in ``training.datasets.level5``, the
three model types in ``training.schema.model_types``. A new dataset is one module that calls :func:`register_dataset`
(``tests/training/test_dataset_plugin.py`` does it from a test, touching no file of the package).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from peft_motion.errors import ConfigError


__all__ = [
    "DATASETS",
    "DATASET_SECTIONS",
    "MODEL_TYPES",
    "DatasetEntry",
    "ModelEntry",
    "dataset_entry",
    "model_entry",
    "register_dataset",
    "register_model_type",
]

DATASET_SECTIONS = ("validation", "test", "raster")
"""``data`` fields that only some datasets read (Level 5's selections and raster options); a dataset names the ones
it reads in :attr:`DatasetEntry.sections`, and a config that sets another is refused."""


@dataclass(frozen=True)
class DatasetEntry:
    """One value of ``data.dataset``: how an experiment reads it and what it supports.

    ``label`` names it in messages (default: ``name``). ``build(config, model_config, target_split_seed)`` returns the experiment's datasets (an object with the
    attributes of ``training.datasets.windows.ExperimentData``: ``source_train`` … ``target_test``, ``target_pool``,
    ``collator``, ``target_subset(n, seed)``); it raises ``ConfigError`` for what it cannot use. ``task`` is the
    task its batches are for. ``check(config)``, when set, validates the dataset's own fields at load time.
    ``environment_root``: ``$PEFT_MOTION_DATA_ROOT`` overrides ``data.root`` (not for generated data).
    ``resplit``: ``data.split_seeds`` may repeat the target split. ``sections``: which :data:`DATASET_SECTIONS`
    it reads. ``needs_target``: a config without a target is an error rather than a pretraining-only experiment.
    ``closed_loop``: ``evaluate --closed-loop`` applies. (Its reader's ``peft-motion prepare`` command, when it has
    one, is the data room's: ``peft_motion.data.commands.PREPARE_COMMANDS``.)
    """

    name: str
    task: str
    build: Callable
    label: str = ""
    check: Callable | None = None
    environment_root: bool = True
    resplit: bool = True
    sections: tuple[str, ...] = ()
    needs_target: bool = False
    closed_loop: bool = False


@dataclass(frozen=True)
class ModelEntry:
    """One value of ``model.type``: its config and model classes and what the experiment may do with it.

    ``build_config(preset, overrides)`` is the model config (``config_class.from_preset`` when the type has
    presets, else ``config_class(**overrides)``). ``group_family`` keys its MoSA group presets
    (``peft_motion.tuners.mosa.presets.GROUP_PATTERNS``), ``group_aliases`` the short names a config may use
    (Y-Net-Mod's S, A, F). ``authors_checkpoint``: a checkpoint file loads with ``from_official_checkpoint``.
    ``attention_maps``: ``visualize --attention`` applies.
    """

    name: str
    task: str
    config_class: type
    model_class: type
    group_family: str
    presets: bool = True
    group_aliases: dict = field(default_factory=dict)
    authors_checkpoint: bool = False
    attention_maps: bool = False

    def build_config(self, preset: str, overrides: dict):
        if self.presets:
            return self.config_class.from_preset(preset, **overrides)
        return self.config_class(**overrides)


DATASETS: dict[str, DatasetEntry] = {}
"""``data.dataset`` -> its entry, in registration order."""
MODEL_TYPES: dict[str, ModelEntry] = {}
"""``model.type`` -> its entry, in registration order."""


def _register(table: dict, entry, kind: str):
    if entry.name in table and table[entry.name] != entry:
        raise ValueError(f"{kind} {entry.name!r} is already registered ({table[entry.name]!r})")
    table[entry.name] = entry
    return entry


def register_dataset(entry: DatasetEntry) -> DatasetEntry:
    """Add a dataset; registering another entry under a taken name is an error (the same entry again is not)."""
    unknown = sorted(set(entry.sections) - set(DATASET_SECTIONS))
    if unknown:
        raise ValueError(f"dataset {entry.name!r}: unknown sections {unknown}; known: {list(DATASET_SECTIONS)}")
    return _register(DATASETS, entry, "dataset")


def register_model_type(entry: ModelEntry) -> ModelEntry:
    """Add a model type; registering another entry under a taken name is an error."""
    return _register(MODEL_TYPES, entry, "model type")


def dataset_entry(name: str) -> DatasetEntry:
    """The entry of ``name``; a ``ConfigError`` naming the registered datasets otherwise."""
    if name not in DATASETS:
        raise ConfigError(f"field 'data.dataset': expected one of {list(DATASETS)}, got {name!r}")
    return DATASETS[name]


def model_entry(name: str) -> ModelEntry:
    """The entry of ``name``; a ``ConfigError`` naming the registered model types otherwise."""
    if name not in MODEL_TYPES:
        raise ConfigError(f"field 'model.type': expected one of {list(MODEL_TYPES)}, got {name!r}")
    return MODEL_TYPES[name]
