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


__all__ = ["WEIGHTS_NAME", "ZOO_ENV", "check_local_path", "list", "load", "path", "resolve", "zoo_dir"]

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


def _entries_hint(name: str) -> str:
    """The zoo's entries, and the closest to ``name``'s last component when one is close."""
    import difflib

    close = difflib.get_close_matches(Path(str(name)).name, list(), n=1)
    return f"entries: {list()}" + (f"; did you mean {close[0]!r}?" if close else "")


def path(name: str) -> Path:
    """The folder of entry ``name``; a ``KeyError`` lists the entries when there is none."""
    folder = zoo_dir() / name
    if not (folder / "config.json").is_file():
        raise KeyError(f"no model-zoo entry {name!r} under {zoo_dir()}; {_entries_hint(name)}")
    return folder


def check_local_path(name_or_path) -> None:
    """A ``FileNotFoundError`` listing the zoo when ``name_or_path`` looks like a local folder and does not exist.

    It looks local when it is absolute, starts with ``.`` or ``~``, has a backslash or more than one ``/``, or its
    first component is an existing folder, ``model_zoo`` or the zoo folder's name. Anything else (a Hub repo
    id such as ``user/model``) is left to transformers.
    """
    if not isinstance(name_or_path, (str, os.PathLike)):
        return
    text = os.fspath(name_or_path)
    candidate = Path(text).expanduser()
    if candidate.exists():
        return
    first = Path(text).parts[0] if Path(text).parts else ""
    looks_local = (
        candidate.is_absolute()
        or text.startswith((".", "~"))
        or "\\" in text
        or text.count("/") > 1
        or ("/" in text and (Path(first).is_dir() or first in ("model_zoo", zoo_dir().name)))
    )
    if looks_local:
        raise FileNotFoundError(
            f"{text}: no such folder (a local path, so the Hub was not asked). Model-zoo folder {zoo_dir()}: "
            f"{_entries_hint(text)} (peft_motion.zoo.load(name) loads an entry by name)"
        )


def resolve(name_or_path):
    """``name_or_path`` as ``from_pretrained`` should read it: an existing path or a Hub id as it is, an entry name
    without such a local folder as the entry's folder; a missing local-looking path raises (``check_local_path``)."""
    check_local_path(name_or_path)
    if isinstance(name_or_path, str) and not Path(name_or_path).exists() and name_or_path in list():
        return path(name_or_path)
    return name_or_path


def load(name: str, **kwargs):
    """The trained model of entry ``name`` (``AutoModel.from_pretrained`` on its folder; ``kwargs`` passed on)."""
    from transformers import AutoModel  # knows the model types: importing peft_motion.zoo imported peft_motion

    folder = path(name)
    if not (folder / WEIGHTS_NAME).is_file():
        raise FileNotFoundError(
            f"model-zoo entry {name!r} ships no weights ({folder / WEIGHTS_NAME} missing): it holds the authors' "
            f"configuration; convert their checkpoint with from_official_checkpoint (see {folder / 'README.md'}). "
            f"Entries with weights: {list(trained=True)}"
        )
    return AutoModel.from_pretrained(folder, **kwargs)
