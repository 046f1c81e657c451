"""Stanford Drone Dataset reader: raw `annotations.txt` files → fixed-length trajectory windows.

Owns the SDD on-disk format (`annotations/<scene>/video<N>/annotations.txt`, no header, 10 space-separated
columns `track xmin ymin xmax ymax frame lost occluded generated "label"`), the :class:`Windows` container
that every reader returns, and the dataset-independent windowing (:func:`window_rows`): tracks split at
frame gaps, downsampled to every `step`-th frame, cut into non-overlapping windows.

Same pipeline as the authors' `load_and_window_sdd` (Y-Net / MoSA), with one deliberate difference: the
authors read each file with `pandas.read_csv(header=0)`, which silently drops the **first row of every
file**; this reader keeps it (`keep_first_row=False` reproduces the drop). Tracks whose label changes
mid-track are split at the change (SDD labels are constant per track, so this never fires on real data).
"""

from __future__ import annotations

import io
import os
from collections import Counter
from dataclasses import dataclass, field, fields
from functools import partial
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from ..errors import DataError, DataFileNotFoundError
from .cache import cached_arrays, resolve_cache_dir


LABELS = ("Pedestrian", "Biker", "Skater", "Cart", "Car", "Bus")
NUM_COLUMNS = 10
SHORT_TERM = {"step": 12, "window": 20, "stride": 20, "obs_len": 8}  # 30 fps → 2.5 fps, 8 + 12
LONG_TERM = {"step": 30, "window": 35, "stride": 35, "obs_len": 5}  # 30 fps → 1 fps, 5 + 30
_DEFAULT_OBS_LEN = {SHORT_TERM["window"]: SHORT_TERM["obs_len"], LONG_TERM["window"]: LONG_TERM["obs_len"]}


@dataclass
class Windows:
    """Trajectory windows of one dataset, one row per window, in original pixels.

    Attributes:
        scene_id (`np.ndarray` of str, (N,)): e.g. `"deathCircle_2"`.
        label (`np.ndarray` of str, (N,)): agent class, e.g. `"Biker"`.
        track_id (`np.ndarray` of int64, (N,)): the dataset's track id (windows of one track share it).
        frames (`np.ndarray` of int64, (N, T)): raw frame numbers.
        xy (`np.ndarray` of float32, (N, T, 2)): positions `(x, y)` in original pixels.
        avg_speed (`np.ndarray` of float32, (N,)): mean step length per raw frame over the first `obs_len`
            positions (the authors' `avg_vel`, px/frame), for speed buckets.
        obs_len (`int`): observed steps per window; the rest is the future.
        step (`int`): raw frames between consecutive positions.
    """

    scene_id: np.ndarray
    label: np.ndarray
    track_id: np.ndarray
    frames: np.ndarray
    xy: np.ndarray
    avg_speed: np.ndarray
    obs_len: int
    step: int = field(default=1)

    _per_window = ("scene_id", "label", "track_id", "frames", "xy", "avg_speed")

    def __post_init__(self):
        n = len(self.xy)
        for name in self._per_window:
            if len(getattr(self, name)) != n:
                raise DataError(f"Windows.{name} has {len(getattr(self, name))} rows, expected {n} (as xy).")
        if self.xy.ndim != 3 or self.xy.shape[2] != 2:
            raise DataError(f"Windows.xy must have shape (N, T, 2), got {self.xy.shape}.")
        if not 1 < self.obs_len < self.xy.shape[1]:
            raise DataError(f"obs_len must be in [2, T-1] = [2, {self.xy.shape[1] - 1}], got {self.obs_len}.")

    def __len__(self) -> int:
        return len(self.xy)

    @property
    def window(self) -> int:
        return self.xy.shape[1]

    def select(self, index) -> Windows:
        """The windows at `index` (int array or boolean mask), in that order."""
        index = np.asarray(index)
        return Windows(
            **{name: getattr(self, name)[index] for name in self._per_window}, obs_len=self.obs_len, step=self.step
        )

    def filter(self, scenes=None, labels=None) -> np.ndarray:
        """Boolean mask of the windows whose scene is in `scenes` and label in `labels` (`None` = any)."""
        mask = np.ones(len(self), dtype=bool)
        if scenes is not None:
            mask &= np.isin(self.scene_id, list(scenes))
        if labels is not None:
            mask &= np.isin(self.label, list(labels))
        return mask

    def counts(self) -> dict[tuple[str, str], int]:
        """Number of windows per `(scene_id, label)`, sorted."""
        return dict(sorted(Counter(zip(self.scene_id.tolist(), self.label.tolist())).items()))

    @classmethod
    def concat(cls, parts: list[Windows]) -> Windows:
        """Windows of all `parts`, in order (same window length, obs_len and step)."""
        if not parts:
            raise DataError("Windows.concat needs at least one part.")
        first = parts[0]
        for part in parts[1:]:
            if (part.window, part.obs_len, part.step) != (first.window, first.obs_len, first.step):
                raise DataError(
                    f"Cannot concatenate windows of (T, obs_len, step) {(part.window, part.obs_len, part.step)} "
                    f"and {(first.window, first.obs_len, first.step)}."
                )
        arrays = {name: np.concatenate([getattr(p, name) for p in parts]) for name in cls._per_window}
        return cls(**arrays, obs_len=first.obs_len, step=first.step)

    def __eq__(self, other) -> bool:
        if not isinstance(other, Windows):
            return NotImplemented
        return all(np.array_equal(getattr(self, f.name), getattr(other, f.name)) for f in fields(self))


def average_speed(xy: np.ndarray, frames: np.ndarray, obs_len: int) -> np.ndarray:
    """Mean step length per raw frame over the first `obs_len` positions: (N, T, 2), (N, T) → (N,)."""
    steps = np.linalg.norm(np.diff(xy[:, :obs_len], axis=1), axis=-1)
    return (steps / np.diff(frames[:, :obs_len], axis=1)).mean(axis=1).astype(np.float32)


def window_rows(
    track_id: np.ndarray,
    frame: np.ndarray,
    *,
    step: int,
    window: int,
    stride: int,
    split_gaps: bool = True,
    group: np.ndarray | None = None,
) -> np.ndarray:
    """Row indices `(N, window)` of the windows of a table of `(track_id, frame)` rows.

    Rows are ordered by track then frame; a track is split into fragments at frame gaps (`split_gaps`)
    and wherever `group` changes; each fragment keeps its rows `[::step]` (from its first frame) and is
    cut into windows of `window` rows starting every `stride` rows; incomplete windows are dropped.
    Windows come out in (track, frame) order.
    """
    if min(step, window, stride) < 1:
        raise DataError(f"step, window and stride must be >= 1, got {step}, {window}, {stride}.")
    n = len(track_id)
    if n == 0:
        return np.empty((0, window), dtype=np.int64)
    keys = (frame, track_id) if group is None else (frame, group, track_id)
    order = np.lexsort(keys)
    track, frm = track_id[order], frame[order]
    starts_fragment = np.ones(n, dtype=bool)
    starts_fragment[1:] = track[1:] != track[:-1]
    if split_gaps:
        starts_fragment[1:] |= np.diff(frm) != 1
    if group is not None:
        grp = group[order]
        starts_fragment[1:] |= grp[1:] != grp[:-1]
    fragment = np.cumsum(starts_fragment) - 1
    position = np.arange(n) - np.flatnonzero(starts_fragment)[fragment]
    kept = position % step == 0
    kept_rows, kept_fragment = order[kept], fragment[kept]
    kept_length = np.bincount(kept_fragment, minlength=fragment[-1] + 1)
    kept_start = np.cumsum(kept_length) - kept_length
    n_windows = np.where(kept_length >= window, (kept_length - window) // stride + 1, 0)
    window_fragment = np.repeat(np.arange(len(n_windows)), n_windows)
    first_of_fragment = np.repeat(np.cumsum(n_windows) - n_windows, n_windows)
    window_index = np.arange(len(window_fragment)) - first_of_fragment
    start = kept_start[window_fragment] + window_index * stride
    return kept_rows[start[:, None] + np.arange(window)]


def scene_id_of(annotation_file: str | os.PathLike) -> str:
    """`.../annotations/deathCircle/video2/annotations.txt` → `"deathCircle_2"`."""
    video_dir = Path(annotation_file).parent
    video = video_dir.name
    if not video.startswith("video") or not video[5:].isdigit():
        raise DataError(f"{annotation_file}: expected the folder layout <scene>/video<N>/annotations.txt.")
    return f"{video_dir.parent.name}_{int(video[5:])}"


def find_annotation_files(root: str | os.PathLike) -> dict[str, Path]:
    """Scene id → annotation file for every `annotations/<scene>/video<N>/annotations.txt` under `root`."""
    root = Path(root)
    base = root / "annotations" if (root / "annotations").is_dir() else root
    files = sorted(base.glob("*/video*/annotations.txt"))
    if not files:
        raise DataFileNotFoundError(
            f"No SDD annotation files under {root}: expected {root}/annotations/<scene>/video<N>/annotations.txt "
            "(see DATASETS.md)."
        )
    return {scene_id_of(path): path for path in files}


def bad_number(path: Path, lineno: int, tokens: list[str]) -> str | None:
    """The message for the first of ``tokens`` (columns 1, 2, ... of line ``lineno``) that is not a finite number."""
    for column, token in enumerate(tokens, start=1):
        try:
            value = float(token)
        except ValueError:
            return f"{path}, line {lineno}, column {column}: expected a number, got {token!r}"
        if not np.isfinite(value):
            return f"{path}, line {lineno}, column {column}: expected a finite number, got {token!r}"
    return None


def _locate_bad_line(path: Path, text: str) -> str:
    """Diagnose the first malformed line of an annotation file (slow; only called after a parse failure)."""
    known = {f'"{label}"' for label in LABELS} | set(LABELS)
    for lineno, line in enumerate(text.splitlines(), start=1):
        tokens = line.split()
        if not tokens:
            continue
        if len(tokens) != NUM_COLUMNS:
            return (
                f"{path}, line {lineno}: expected {NUM_COLUMNS} space-separated columns, got {len(tokens)}: {line!r}"
            )
        problem = bad_number(path, lineno, tokens[:-1])
        if problem:
            return problem
        if tokens[-1] not in known:
            return f"{path}, line {lineno}: unknown label {tokens[-1]}; expected one of {', '.join(LABELS)}"
    return f"{path}: could not be parsed as SDD annotations"


def read_annotations(path: str | os.PathLike) -> np.ndarray:
    """All rows of one `annotations.txt` as float64 (R, 10); the label column holds indices into `LABELS`.

    Raises `ValueError` naming the file and line for a wrong column count, a non-numeric or NaN value, or an
    unknown label.
    """
    path = Path(path)
    text = path.read_bytes().decode("utf-8", errors="replace")
    numeric = text
    for code, label in enumerate(LABELS):
        numeric = numeric.replace(f'"{label}"', str(code))
    return numeric_rows(path, numeric, NUM_COLUMNS, lambda: _locate_bad_line(path, text), what="annotation")


def numeric_rows(path: Path, text: str, num_columns: int, diagnose, what: str = "data") -> np.ndarray:
    """The whitespace-separated numeric table ``text`` of file ``path`` as float64 ``(R, num_columns)``; on a
    malformed or non-finite row, a ``ValueError`` with ``diagnose()``'s message (which names the line)."""
    try:
        rows = np.loadtxt(io.StringIO(text), dtype=np.float64, comments=None, ndmin=2)
    except ValueError:
        raise DataError(diagnose()) from None
    if rows.size == 0:
        raise DataError(f"{path}: no {what} rows.")
    if rows.shape[1] != num_columns or not np.isfinite(rows).all():
        raise DataError(diagnose())
    return rows


def _window_file(path: Path, *, step: int, window: int, stride: int, keep_first_row: bool) -> dict[str, np.ndarray]:
    """Windows of every label in one file: `label_code`, `track_id`, `frames`, `xy` (all in original pixels)."""
    rows = read_annotations(path)
    if not keep_first_row:
        rows = rows[1:]
    rows = rows[rows[:, 6] == 0]  # lost == 1: outside the view, box frozen
    track_id = rows[:, 0].astype(np.int64)
    frame = rows[:, 5].astype(np.int64)
    label_code = rows[:, 9].astype(np.int64)
    xy = np.stack([(rows[:, 1] + rows[:, 3]) / 2, (rows[:, 2] + rows[:, 4]) / 2], axis=-1).astype(np.float32)
    index = window_rows(track_id, frame, step=step, window=window, stride=stride, group=label_code)
    return gather_windows(index, label_code, track_id, frame, xy)


def gather_windows(index: np.ndarray, label_code, track_id, frame, xy) -> dict[str, np.ndarray]:
    """Per-window arrays (what the readers cache) from per-row arrays and the `(N, window)` row `index`."""
    return {
        "label_code": label_code[index[:, 0]],
        "track_id": track_id[index[:, 0]],
        "frames": frame[index],
        "xy": xy[index],
    }


def resolve_obs_len(window: int, obs_len: int | None) -> int:
    """`obs_len`, or the standard one for the short-term (20 → 8) and long-term (35 → 5) windows."""
    if obs_len is not None:
        return obs_len
    if window not in _DEFAULT_OBS_LEN:
        raise DataError(f"obs_len is needed for window={window} (known defaults: {_DEFAULT_OBS_LEN}).")
    return _DEFAULT_OBS_LEN[window]


def load_windows(
    root: str | os.PathLike,
    scenes=None,
    labels=None,
    step: int = SHORT_TERM["step"],
    window: int = SHORT_TERM["window"],
    stride: int = SHORT_TERM["stride"],
    obs_len: int | None = None,
    cache_dir: str | os.PathLike | None = "auto",
    keep_first_row: bool = True,
    show_progress: bool = False,
) -> Windows:
    """Trajectory windows of the SDD videos under `root`, by the authors' conventions.

    Args:
        root: folder holding `annotations/<scene>/video<N>/annotations.txt` (or the `annotations` folder).
        scenes: scene ids (`"deathCircle_2"`) or scene names (`"deathCircle"`, all its videos); `None` = all.
        labels: agent classes to keep, from `LABELS`; `None` = all.
        step, window, stride: keep every `step`-th frame, windows of `window` positions every `stride`
            (defaults: short term, 8 + 12 at 2.5 fps; `LONG_TERM` gives 5 + 30 at 1 fps).
        obs_len: observed positions (for `avg_speed`); inferred for the two standard windows (20 → 8, 35 → 5).
        cache_dir: where the windows of each file are cached (`"auto"`: `$PEFT_MOTION_CACHE` or
            `~/.cache/peft_motion`; `None`: no cache). Entries are keyed on the file's path, size and mtime
            and on the settings.
        keep_first_row: `False` reproduces the authors' accidental drop of each file's first row.

    Windows are ordered by scene id, then track id, then time; that order defines window ids.
    """
    obs_len = resolve_obs_len(window, obs_len)
    if labels is not None:
        labels = [labels] if isinstance(labels, str) else list(labels)
        unknown = sorted(set(labels) - set(LABELS))
        if unknown:
            raise DataError(f"Unknown SDD label(s) {unknown}; expected a subset of {list(LABELS)}.")
    files = find_annotation_files(root)
    requested = _select_scenes(files, scenes, root)
    cache = resolve_cache_dir(cache_dir)
    settings = {"reader": "sdd", "step": step, "window": window, "stride": stride, "keep_first_row": keep_first_row}
    label_codes = None if labels is None else [LABELS.index(label) for label in labels]

    parts = []
    for scene_id in tqdm(requested, desc="SDD videos", unit="video", disable=not show_progress):
        path = files[scene_id]
        arrays = cached_arrays(
            cache,
            f"sdd/{scene_id}",
            [path],
            settings,
            partial(_window_file, path, step=step, window=window, stride=stride, keep_first_row=keep_first_row),
        )
        keep = (
            np.ones(len(arrays["xy"]), dtype=bool)
            if label_codes is None
            else np.isin(arrays["label_code"], label_codes)
        )
        if scenes is not None and not keep.any():
            raise DataError(
                f"{path}: no {window}-position windows (step {step}) left for scene {scene_id} after filtering "
                f"labels={labels}."
            )
        n = int(keep.sum())
        parts.append(
            Windows(
                scene_id=np.full(n, scene_id),
                label=np.asarray(LABELS)[arrays["label_code"][keep]],
                track_id=arrays["track_id"][keep],
                frames=arrays["frames"][keep],
                xy=arrays["xy"][keep],
                avg_speed=average_speed(arrays["xy"][keep], arrays["frames"][keep], obs_len),
                obs_len=obs_len,
                step=step,
            )
        )
    result = Windows.concat(parts)
    if len(result) == 0:
        raise DataError(f"No SDD windows under {root} for scenes={scenes}, labels={labels}, window={window}.")
    return result


def _select_scenes(files: dict[str, Path], scenes, root) -> list[str]:
    """Sorted scene ids matching `scenes` (ids or scene names); an unmatched entry is an error."""
    if scenes is None:
        return sorted(files)
    scenes = [scenes] if isinstance(scenes, str) else list(scenes)
    selected = set()
    for name in scenes:
        matches = {sid for sid in files if sid == name or sid.rsplit("_", 1)[0] == name}
        if not matches:
            raise DataError(f"Scene {name!r} not found under {root}; available: {', '.join(sorted(files))}.")
        selected |= matches
    return sorted(selected)
