"""Train/val/test splits and the few-shot N_target selection, saved as small JSON files of window ids.

Follows the authors' protocol (reference-implementation §4.3, §5.1):

- :func:`random_split`: seeded shuffle of the ids, `val`/`test` given as counts (> 1) or fractions (≤ 1)
  of all ids — e.g. SDD ped→biker on deathCircle: `val=80, test=500, seed=1`.
- :func:`sequential_split`: in id order, train first, then val, then test = the last ids — the
  authors' pretraining split (`val=0.1, test=1500`).
- :func:`select_n_target`: the N_target training ids, either the authors' rule (the first N ids in sorted
  order, the same for every seed) or a seeded random subset.

Ids are window indices of a :class:`~peft_motion.data.sdd.Windows` (its order is deterministic). The
authors' own pickles are not reproduced id for id: their shuffle used pandas/NumPy global state.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from ..errors import DataError
from .cache import save_json


SPLIT_FORMAT_VERSION = 1


@dataclass
class Split:
    """Window ids of a train/val/test split, with how they were made.

    Attributes:
        train, val, test (`np.ndarray` of int64): disjoint window ids.
        info (`dict`): JSON-able provenance (method, seed, sizes, dataset description).
    """

    train: np.ndarray
    val: np.ndarray
    test: np.ndarray
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        for name in ("train", "val", "test"):
            setattr(self, name, np.asarray(getattr(self, name), dtype=np.int64).reshape(-1))
        overlap = (
            np.intersect1d(self.train, self.val).size
            + np.intersect1d(self.train, self.test).size
            + np.intersect1d(self.val, self.test).size
        )
        if overlap:
            raise DataError(f"Split parts overlap in {overlap} id(s).")

    def with_train(self, train: np.ndarray, **info) -> Split:
        """The same val/test with another training set (e.g. the N_target subset)."""
        return Split(train, self.val, self.test, {**self.info, **info})

    def check(self, windows) -> None:
        """Raise if this split cannot index `windows` (ids out of range, or another window count recorded)."""
        recorded = self.info.get("num_windows")
        if recorded is not None and recorded != len(windows):
            raise DataError(
                f"Split made for {recorded} windows, given {len(windows)} (other scenes/labels/settings?)."
            )
        largest = max(
            (int(getattr(self, n).max()) for n in ("train", "val", "test") if getattr(self, n).size), default=-1
        )
        if largest >= len(windows):
            raise DataError(f"Split id {largest} out of range for {len(windows)} windows.")

    def save(self, path: str | os.PathLike) -> Path:
        """Write the split atomically as JSON."""
        payload = {
            "format_version": SPLIT_FORMAT_VERSION,
            "info": self.info,
            **{name: getattr(self, name).tolist() for name in ("train", "val", "test")},
        }
        return save_json(path, payload)

    @classmethod
    def load(cls, path: str | os.PathLike) -> Split:
        """Read a split written by :meth:`save`."""
        try:
            payload = json.loads(Path(path).read_text())
        except json.JSONDecodeError as error:
            raise DataError(f"{path}: not a valid split file ({error}).") from None
        missing = [key for key in ("format_version", "train", "val", "test") if key not in payload]
        if missing:
            raise DataError(f"{path}: split file lacks {missing}.")
        if payload["format_version"] != SPLIT_FORMAT_VERSION:
            raise DataError(f"{path}: split format {payload['format_version']}, expected {SPLIT_FORMAT_VERSION}.")
        return cls(payload["train"], payload["val"], payload["test"], payload.get("info", {}))

    def __eq__(self, other) -> bool:
        if not isinstance(other, Split):
            return NotImplemented
        return all(np.array_equal(getattr(self, n), getattr(other, n)) for n in ("train", "val", "test")) and (
            self.info == other.info
        )


def resolve_count(value: float, total: int, name: str) -> int:
    """A count (`value > 1`, must be whole) or a fraction of `total` (`0 <= value <= 1`, rounded down)."""
    if value < 0:
        raise DataError(f"{name} must be >= 0, got {value}.")
    if value > 1:
        if float(value) != int(value):
            raise DataError(f"{name}={value}: counts (> 1) must be whole numbers.")
        return int(value)
    return int(value * total)


def _sizes(total: int, val: float, test: float) -> tuple[int, int]:
    n_val, n_test = resolve_count(val, total, "val"), resolve_count(test, total, "test")
    if n_val + n_test > total:
        raise DataError(f"val ({n_val}) + test ({n_test}) exceed the {total} available ids.")
    return n_val, n_test


def random_split(ids, val: float, test: float, seed: int, **info) -> Split:
    """Seeded random split: shuffle `ids`, then test, val, and the rest is train (each part sorted)."""
    ids = np.unique(np.asarray(ids, dtype=np.int64))
    n_val, n_test = _sizes(len(ids), val, test)
    shuffled = np.random.default_rng(seed).permutation(ids)
    test_ids, val_ids, train_ids = np.split(shuffled, [n_test, n_test + n_val])
    meta = {"method": "random", "seed": seed, "val": val, "test": test, **info}
    return Split(np.sort(train_ids), np.sort(val_ids), np.sort(test_ids), meta)


def sequential_split(ids, val: float, test: float, **info) -> Split:
    """The authors' pretraining split: in id order, train = first, then val, test = the last ids."""
    ids = np.unique(np.asarray(ids, dtype=np.int64))
    n_val, n_test = _sizes(len(ids), val, test)
    n_train = len(ids) - n_val - n_test
    train_ids, val_ids, test_ids = np.split(ids, [n_train, n_train + n_val])
    return Split(train_ids, val_ids, test_ids, {"method": "sequential", "val": val, "test": test, **info})


def select_n_target(
    train_ids, n: int, rule: Literal["first", "random"] = "first", seed: int | None = None
) -> np.ndarray:
    """The N_target training ids: the first `n` sorted ids (authors) or `n` drawn with `seed` (sorted)."""
    train_ids = np.unique(np.asarray(train_ids, dtype=np.int64))
    if n < 1:
        raise DataError(f"N_target must be >= 1, got {n}.")
    if n > len(train_ids):
        raise DataError(f"N_target={n} exceeds the {len(train_ids)} training windows available.")
    if rule == "first":
        return train_ids[:n]
    if rule == "random":
        if seed is None:
            raise DataError("rule='random' needs a seed.")
        return np.sort(np.random.default_rng(seed).choice(train_ids, size=n, replace=False))
    raise DataError(f"rule must be 'first' or 'random', got {rule!r}.")


def few_shot_split(split: Split, n_target: int, rule: Literal["first", "random"] = "first", seed=None) -> Split:
    """`split` with its training set cut to N_target ids (see :func:`select_n_target`)."""
    train = select_n_target(split.train, n_target, rule=rule, seed=seed)
    return split.with_train(train, n_target=n_target, n_target_rule=rule, n_target_seed=seed)


def split_info(windows, **info) -> dict:
    """JSON-able description of the windows a split indexes (count, scenes, labels) for provenance."""
    return {
        "num_windows": len(windows),
        "scenes": sorted(set(windows.scene_id.tolist())),
        "labels": sorted(set(windows.label.tolist())),
        **info,
    }
