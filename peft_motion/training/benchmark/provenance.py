"""Every cached or resumed artefact is keyed by the settings that made it.

A pretraining folder, an adaptation run folder and a row of ``results.jsonl`` carry the digest of their settings
(``settings.json`` in a folder, ``"settings"`` in a row). A folder whose digest differs from the current settings
(or that has none, or when a fresh run is asked for) is moved aside to ``<name>.stale-<k>`` with a warning, never
deleted nor reused; rows of other settings are ignored by the tables. A shipped checkpoint counts by its weights'
content, so artefacts move between checkouts and machines; the precision counts as what it resolved to (``auto``
is ``bf16`` on a CPU with native bfloat16 and ``fp32`` on one without), so runs of two machines never mix.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import platform
from pathlib import Path

import torch

from peft_motion.data.cache import file_identity, save_json
from peft_motion.output import warn
from peft_motion.precision import native_bf16, run_precision


__all__ = [
    "adaptation_settings",
    "claim_folder",
    "generalization_settings",
    "machine",
    "move_aside",
    "pretrain_settings",
    "settings_digest",
]

SETTINGS_FILE = "settings.json"


def settings_digest(settings: dict) -> str:
    """A short stable digest of a JSON-able mapping."""
    text = json.dumps(settings, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _fields(obj, drop=()) -> dict:
    return {k: v for k, v in dataclasses.asdict(obj).items() if k not in drop}


def _data_fields(config) -> dict:
    """The data section without ``split_seeds`` (each run is keyed by its own target split, ``target_split``) and
    without ``synthetic_world`` when it is unset (the runs logged before the field existed keep their digests)."""
    unset = ("synthetic_world",) if config.data.synthetic_world is None else ()
    return _fields(config.data, drop=("split_seeds", *unset))


def pretrain_settings(config) -> dict:
    """What the pretrained model depends on: data, model, pretraining, precision and the validation sampling."""
    return {
        "data": _data_fields(config),
        "model": _fields(config.model),
        "pretrain": _fields(config.pretrain, drop=("checkpoint",)),
        "precision": run_precision(config.precision),  # auto keyed by what it ran in
        "validation": {"num_samples": config.evaluation.num_samples, "val_rounds": config.evaluation.val_rounds},
    }


@functools.lru_cache(maxsize=64)
def _sha256(path: str, size: int, mtime_ns: int) -> str:
    """The file's SHA-256; cached by path, size and mtime, so that planning many runs hashes each file once."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _weights_by_content(pretrained: Path) -> dict:
    """A checkpoint's weight files by name, size and SHA-256: the same in any checkout, copy or machine."""
    identities = {}
    for weights in sorted(Path(pretrained).glob("*.safetensors")):
        where = file_identity(weights)
        identities[weights.name] = {
            "size": where["size"],
            "sha256": _sha256(where["path"], where["size"], where["mtime_ns"]),
        }
    return identities


def _weights_by_location(pretrained: Path) -> dict:
    """How the rows logged before the content identity were keyed: the files' resolved path, size and mtime, and
    the checkpoint's path. Such a row counts only in the checkout (and with the file times) that made it."""
    weights = sorted(Path(pretrained).glob("*.safetensors"))
    return {str(w.name): file_identity(w) for w in weights} | {"path": str(Path(pretrained))}


def pretrained_identity(config, pretrained: Path, by_location: bool = False) -> str:
    """The pretrained model an adaptation starts from: its settings when the experiment trains it, else its weight
    files' content (``by_location``: the older key by path and file time, accepted when reading a log)."""
    if not config.pretrain.checkpoint:
        return settings_digest(pretrain_settings(config))
    if by_location:
        return settings_digest(_weights_by_location(pretrained))
    return settings_digest({"weights": _weights_by_content(pretrained)})


def generalization_settings(config, pretrained: Path, by_location: bool = False) -> dict:
    return {
        "pretrained": pretrained_identity(config, pretrained, by_location),
        "data": _data_fields(config),
        # paired_against is a table setting; val_loss adds a curve and changes no error or selection
        "evaluation": _fields(config.evaluation, drop=("paired_against", "val_loss")),
        "precision": run_precision(config.precision),  # auto keyed by what it ran in
    }


def adaptation_settings(config, method, n_target: int, seed: int, pretrained: Path, by_location: bool = False) -> dict:
    return {
        **generalization_settings(config, pretrained, by_location),
        "adapt": _fields(config.adapt, drop=("methods", "n_target", "seeds")),
        "method": dataclasses.asdict(method),
        "n_target": n_target,
        "seed": seed,
    }


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            return next(line.split(":", 1)[1].strip() for line in cpuinfo if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or platform.machine()


@functools.cache
def machine() -> dict:
    """Where a run computed, logged beside its row but not in its digest (CPU kinds round some sums differently, so
    a table says which machines made its rows): the CPU model, whether it has native bfloat16, the device, torch."""
    device = torch.cuda.get_device_name() if torch.cuda.is_available() else "cpu"
    return {"cpu": _cpu_name(), "native_bf16": native_bf16("cpu"), "device": device, "torch": torch.__version__}


def move_aside(path: Path, reason: str) -> Path:
    """Rename ``path`` to the first free ``<name>.stale-<k>`` beside it (with a warning); returns the new path."""
    k = 1
    while (aside := path.with_name(f"{path.name}.stale-{k}")).exists():
        k += 1
    os.replace(path, aside)
    warn(f"{path}: {reason}; moved to {aside} (nothing deleted)")
    return aside


def claim_folder(folder: Path, settings: dict, fresh: bool = False) -> str:
    """Make ``folder`` the home of artefacts made with ``settings``; returns their digest.

    A non-empty folder of other or unknown settings, or any non-empty folder when ``fresh``, is moved aside first.
    """
    folder = Path(folder)
    digest = settings_digest(settings)
    record = folder / SETTINGS_FILE
    if folder.is_dir() and any(folder.iterdir()):
        try:
            current = json.loads(record.read_text()).get("digest") if record.is_file() else None
        except (OSError, ValueError):
            current = None
        if fresh:
            move_aside(folder, "a fresh run was asked for (--no-resume)")
        elif current != digest:
            why = "made with other settings" if current else "made with unrecorded settings"
            move_aside(folder, f"{why} than the current config")
    folder.mkdir(parents=True, exist_ok=True)
    if not record.is_file():
        save_json(record, {"digest": digest, "settings": settings})
    return digest
