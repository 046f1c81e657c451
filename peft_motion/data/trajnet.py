"""TrajNet-format track files (SDD TrajNet split; the same text layout as the ETH/UCY and TrajNet files).

Folder tree (``../shared/data/sdd_trajnet``)::

    <root>/train/<scene>_<N>.txt     e.g. bookstore_0.txt  (31 videos, 8,985 tracks)
    <root>/test/<scene>_<N>.txt      e.g. coupa_0.txt      (17 videos, 2,829 tracks)

Each line is ``frame track_id x y`` (space separated; x, y the box centre in original pixels), one row every
``step`` raw frames (12 for SDD: 2.5 fps). A video's scene id is its file stem, which is also the name of its
semantic mask (``<scene>_<N>_mask.png``). Tracks are cut into windows of ``window`` positions like every other
reader (:func:`peft_motion.data.sdd.window_rows`); a track shorter than one window is skipped and counted in a
warning. A malformed line, a non-numeric field, a duplicated ``(frame, track_id)`` or frames off the ``step`` grid
are errors naming the file and line. Every window is labelled ``Pedestrian`` (the split holds pedestrians only).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from peft_motion.output import warn

from ..errors import DataError, DataFileNotFoundError
from .sdd import (
    SHORT_TERM,
    Windows,
    average_speed,
    bad_number,
    gather_windows,
    numeric_rows,
    resolve_obs_len,
    window_rows,
)


__all__ = ["SPLITS", "find_track_files", "load_windows", "read_tracks", "split_scenes"]

SPLITS = ("train", "test")
NUM_COLUMNS = 4
LABEL = "Pedestrian"


def find_track_files(root: str | os.PathLike, split: str | None = None) -> dict[str, Path]:
    """Scene id → track file of ``<root>/<split>/*.txt`` (``split=None``: both splits; ids are unique across them)."""
    root = Path(root)
    splits = SPLITS if split is None else (split,)
    if split is not None and split not in SPLITS:
        raise DataError(f"TrajNet split must be one of {SPLITS}, got {split!r}.")
    files: dict[str, Path] = {}
    for name in splits:
        for path in sorted((root / name).glob("*.txt")):
            if path.stem in files:
                raise DataError(f"{path}: scene {path.stem} is also in {files[path.stem]} (a video in two splits).")
            files[path.stem] = path
    if not files:
        raise DataFileNotFoundError(
            f"No TrajNet track files under {root}: expected {root}/{{train,test}}/<scene>_<N>.txt (see DATASETS.md)."
        )
    return files


def split_scenes(root: str | os.PathLike) -> dict[str, list[str]]:
    """The predefined split: ``{"train": [scene ids], "test": [scene ids]}`` (splits without files are empty)."""
    return {name: sorted(path.stem for path in sorted((Path(root) / name).glob("*.txt"))) for name in SPLITS}


def _locate_bad_line(path: Path, text: str) -> str:
    for lineno, line in enumerate(text.splitlines(), start=1):
        tokens = line.split()
        if not tokens:
            continue
        if len(tokens) != NUM_COLUMNS:
            return f"{path}, line {lineno}: expected {NUM_COLUMNS} columns 'frame track_id x y', got {len(tokens)}: {line!r}"
        problem = bad_number(path, lineno, tokens)
        if problem:
            return problem
    return f"{path}: could not be parsed as 'frame track_id x y' rows"


def read_tracks(path: str | os.PathLike) -> np.ndarray:
    """All rows of one track file as float64 ``(R, 4)``: frame, track id, x, y. Errors name the file and line."""
    path = Path(path)
    text = path.read_bytes().decode("utf-8", errors="replace")
    rows = numeric_rows(path, text, NUM_COLUMNS, lambda: _locate_bad_line(path, text), what="track")
    frames, tracks = rows[:, 0], rows[:, 1]
    for name, values in (("frame", frames), ("track_id", tracks)):
        fractional = np.flatnonzero(values != np.round(values))
        if len(fractional):
            line = fractional[0] + 1
            raise DataError(f"{path}, line {line}: {name} must be an integer, got {values[fractional[0]]}")
    order = np.lexsort((frames, tracks))
    same = (tracks[order][1:] == tracks[order][:-1]) & (frames[order][1:] == frames[order][:-1])
    if same.any():
        first, second = sorted(order[np.flatnonzero(same)[0] : np.flatnonzero(same)[0] + 2])
        raise DataError(
            f"{path}, line {second + 1}: duplicated (frame {int(frames[second])}, track_id {int(tracks[second])}), "
            f"first at line {first + 1}"
        )
    return rows


def _window_file(path: Path, *, step: int, window: int, stride: int) -> tuple[dict[str, np.ndarray], int]:
    """Windows of one file and the number of tracks skipped for being shorter than one window."""
    rows = read_tracks(path)
    frame = rows[:, 0].astype(np.int64)
    track_id = rows[:, 1].astype(np.int64)
    off_grid = np.flatnonzero(frame % step != frame[np.lexsort((frame, track_id))][0] % step)
    if len(off_grid):
        raise DataError(
            f"{path}, line {off_grid[0] + 1}: frame {frame[off_grid[0]]} is off the {step}-frame grid of the file "
            f"(set step to the file's frame spacing)"
        )
    # One row per `step` raw frames: the sample index is the frame / step, so gaps split tracks as in every reader.
    index = window_rows(track_id, frame // step, step=1, window=window, stride=stride)
    xy = rows[:, 2:4].astype(np.float32)
    arrays = gather_windows(index, np.zeros(len(rows), dtype=np.int64), track_id, frame, xy)
    windowed = np.unique(arrays["track_id"])
    return arrays, int(len(np.unique(track_id)) - len(windowed))


def load_windows(
    root: str | os.PathLike,
    split: str | None = None,
    scenes=None,
    step: int = SHORT_TERM["step"],
    window: int = SHORT_TERM["window"],
    stride: int = SHORT_TERM["stride"],
    obs_len: int | None = None,
) -> Windows:
    """Windows of the TrajNet track files under ``root`` (both splits, or ``split``), ordered by scene, track, time.

    Args:
        root: folder holding ``train/`` and ``test/``.
        split: ``"train"``, ``"test"`` or ``None`` (both).
        scenes: scene ids to keep (``None``: all files of the split).
        step: raw frames between rows (12 for SDD TrajNet); frames must lie on that grid.
        window, stride: positions per window and between window starts (TrajNet: 20 and 20, one window per track).
        obs_len: observed positions (default 8 for 20-position windows).
    """
    obs_len = resolve_obs_len(window, obs_len)
    files = find_track_files(root, split)
    if scenes is not None:
        scenes = [scenes] if isinstance(scenes, str) else list(scenes)
        unknown = sorted(set(scenes) - set(files))
        if unknown:
            raise DataError(f"Scenes {unknown} not found under {root}; available: {', '.join(sorted(files))}.")
        files = {sid: files[sid] for sid in sorted(scenes)}
    parts, skipped = [], {}
    for scene_id, path in sorted(files.items()):
        arrays, short = _window_file(path, step=step, window=window, stride=stride)
        if short:
            skipped[scene_id] = short
        n = len(arrays["xy"])
        parts.append(
            Windows(
                scene_id=np.full(n, scene_id),
                label=np.full(n, LABEL),
                track_id=arrays["track_id"],
                frames=arrays["frames"],
                xy=arrays["xy"],
                avg_speed=average_speed(arrays["xy"], arrays["frames"], obs_len),
                obs_len=obs_len,
                step=step,
            )
        )
    if skipped:
        warn(
            f"TrajNet reader: skipped {sum(skipped.values())} tracks shorter than {window} positions "
            f"(per scene: {skipped})"
        )
    result = Windows.concat(parts)
    if len(result) == 0:
        raise DataError(f"No {window}-position windows in the TrajNet files under {root} (split={split}).")
    return result
