"""The model zoo: the folders of ``model_zoo/`` (one per model: ``config.json``, a model card, weights when trained).

``list()`` names the entries, ``list(trained=True)`` those with weights, ``load(name)`` returns the model
(``YNet`` / ``YNetMod`` through the Auto classes). The folder is ``$PEFT_MOTION_ZOO`` or the repository's
``model_zoo/`` beside this package. Entries without ``model.safetensors`` hold the authors' configurations only:
their weights come from ``YNet.from_official_checkpoint`` (see each card).
"""

from __future__ import annotations

import builtins
import os
from pathlib import Path


__all__ = ["WEIGHTS_NAME", "ZOO_ENV", "list", "load", "path", "zoo_dir"]

ZOO_ENV = "PEFT_MOTION_ZOO"
WEIGHTS_NAME = "model.safetensors"


def zoo_dir() -> Path:
    """``$PEFT_MOTION_ZOO``, else the ``model_zoo/`` folder beside the ``peft_motion`` package."""
    override = os.environ.get(ZOO_ENV)
    return Path(override).expanduser() if override else Path(__file__).resolve().parents[1] / "model_zoo"


def list(trained: bool = False) -> builtins.list[str]:
    """Sorted entry names (folders with a ``config.json``); ``trained=True``: only those that ship weights."""
    root = zoo_dir()
    if not root.is_dir():
        return []
    return sorted(
        folder.name
        for folder in root.iterdir()
        if (folder / "config.json").is_file() and (not trained or (folder / WEIGHTS_NAME).is_file())
    )


def path(name: str) -> Path:
    """The folder of entry ``name``; a ``KeyError`` lists the entries when there is none."""
    folder = zoo_dir() / name
    if not (folder / "config.json").is_file():
        raise KeyError(f"no model-zoo entry {name!r} under {zoo_dir()}; entries: {list()}")
    return folder


def load(name: str, **kwargs):
    """The trained model of entry ``name`` (``AutoModel.from_pretrained`` on its folder; ``kwargs`` passed on)."""
    from transformers import AutoModel

    import peft_motion  # noqa: F401  (registers the model types)

    folder = path(name)
    if not (folder / WEIGHTS_NAME).is_file():
        raise FileNotFoundError(
            f"model-zoo entry {name!r} ships no weights ({folder / WEIGHTS_NAME} missing): it holds the authors' "
            f"configuration; convert their checkpoint with from_official_checkpoint (see {folder / 'README.md'}). "
            f"Entries with weights: {list(trained=True)}"
        )
    return AutoModel.from_pretrained(folder, **kwargs)
