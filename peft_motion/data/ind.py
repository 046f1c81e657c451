"""inD (levelXdata intersection drone dataset) reader: ``XX_tracks.csv``, ``XX_tracksMeta.csv`` and
``XX_recordingMeta.csv`` → the same :class:`~peft_motion.data.sdd.Windows` as the SDD reader, in background pixels.

Conventions are MoSA's (``utils/inD_dataset.py``): the class comes from ``tracksMeta.csv``; ``yCenter`` is negated;
rows with x < 0 or y < 0 are dropped; metres become pixels of ``XX_background.png`` by dividing by
``orthoPxToMeter * 12`` (the background is the orthophoto downscaled 12 times); recordings map to the authors' scene
names (scene1 = vendor location 4, recordings 00–06; scene2 = 07–17; scene3 = 18–29; scene4 = 30–32). Two deliberate
differences, each with a switch back: the scale is the recording's own ``orthoPxToMeter`` (the authors hard-code
0.0127 and 0.00814; ``scale="authors"``), and tracks are split where dropped rows leave a frame gap (the authors
assume inD is continuous; ``split_gaps=False``).
"""

from __future__ import annotations

import csv
import io
import os
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from ..errors import DataError, DataFileNotFoundError
from .cache import cached_arrays, resolve_cache_dir
from .sdd import Windows, average_speed, gather_windows, resolve_obs_len, window_rows


__all__ = [
    "BACKGROUND_SCALE_DOWN",
    "CLASSES",
    "LOCATIONS",
    "LONG_TERM",
    "SHORT_TERM",
    "TRACK_ID_STRIDE",
    "VEHICLE_MIN_AVG_SPEED",
    "Location",
    "find_recordings",
    "load_windows",
    "location_of_recording",
    "read_recording_meta",
    "read_tracks",
    "read_tracks_meta",
    "scene_backgrounds",
    "scene_masks",
    "split_track_id",
]

CLASSES = ("pedestrian", "bicycle", "car", "truck_bus")
BACKGROUND_SCALE_DOWN = 12  # XX_background.png is the orthophoto downscaled by 12 (drone-dataset-tools, lxd-io)
SHORT_TERM = {"step": 10, "window": 20, "stride": 20, "obs_len": 8}  # 25 fps → 2.5 fps, 8 + 12
LONG_TERM = {"step": 25, "window": 35, "stride": 35, "obs_len": 5}  # 25 fps → 1 fps, 5 + 30
# MoSA filters car, truck_bus (and short-term pedestrian) windows with avg_vel >= 0.2 px/frame.
VEHICLE_MIN_AVG_SPEED = 0.2
# Window track ids are recordingId * TRACK_ID_STRIDE + trackId, unique across the recordings of a scene.
TRACK_ID_STRIDE = 100_000
TRACK_COLUMNS = ("recordingId", "trackId", "frame", "xCenter", "yCenter")
TRACKS_META_COLUMNS = ("trackId", "class")
RECORDING_META_COLUMNS = ("recordingId", "locationId", "frameRate", "orthoPxToMeter")


@dataclass(frozen=True)
class Location:
    """One inD intersection: vendor id and name, the authors' scene name, its recordings and pixel size."""

    location_id: int
    name: str
    scene: str
    recordings: range
    ortho_px_to_meter: float  # orthophoto metres per pixel, from the recordings' recordingMeta.csv
    authors_ortho_px_to_meter: float  # the constant MoSA / Y-Net hard-code for this scene


LOCATIONS = (
    Location(4, "Aseag", "scene1", range(7), 0.0126999352667008, 0.0127),
    Location(1, "Bendplatz", "scene2", range(7, 18), 0.00814636091724916, 0.00814),
    Location(2, "Frankenburg", "scene3", range(18, 30), 0.00814636091724502, 0.00814),
    Location(3, "Heckstrasse", "scene4", range(30, 33), 0.00814635379575616, 0.00814),
)


def location_of_recording(recording: int) -> Location:
    """The location holding inD recording ``recording`` (0–32)."""
    for location in LOCATIONS:
        if recording in location.recordings:
            return location
    raise DataError(f"inD recording {recording:02d} is not one of the dataset's recordings 00–32")


def split_track_id(track_id: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Window ``track_id`` → (recordingId, trackId)."""
    track_id = np.asarray(track_id)
    return track_id // TRACK_ID_STRIDE, track_id % TRACK_ID_STRIDE


def find_recordings(root: str | os.PathLike) -> dict[str, Path]:
    """Recording id (``"00"``) → folder, for every ``XX_tracks.csv`` in ``root``, ``root/data`` or
    ``root/inD-dataset-v1.0/data``."""
    root = Path(root)
    for folder in (root, root / "data", root / "inD-dataset-v1.0" / "data"):
        files = sorted(folder.glob("*_tracks.csv"))
        if files:
            return {path.name[: -len("_tracks.csv")]: folder for path in files}
    raise DataFileNotFoundError(
        f"No inD recordings under {root}: expected XX_tracks.csv (with XX_tracksMeta.csv, XX_recordingMeta.csv, "
        f"XX_background.png) in {root}, {root}/data or {root}/inD-dataset-v1.0/data (see DATASETS.md)"
    )


def _require(path: Path) -> Path:
    if not path.is_file():
        raise DataFileNotFoundError(
            f"{path}: missing; an inD recording needs XX_tracks.csv, XX_tracksMeta.csv, "
            "XX_recordingMeta.csv and XX_background.png side by side"
        )
    return path


def _header(path: Path, required: tuple[str, ...]) -> list[str]:
    with open(path, newline="") as handle:
        header = next(csv.reader(handle), None)
    if header is None:
        raise DataError(f"{path}: empty file, expected a header line")
    header = [name.strip() for name in header]
    missing = [name for name in required if name not in header]
    if missing:
        raise DataError(f"{path}, line 1: missing column(s) {missing}; header is {header}")
    return header


def read_recording_meta(path: str | os.PathLike) -> dict[str, str]:
    """The single row of a ``XX_recordingMeta.csv`` as column → text."""
    path = _require(Path(path))
    _header(path, RECORDING_META_COLUMNS)
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    if len(rows) != 1:
        raise DataError(f"{path}: expected exactly one recording row, got {len(rows)}")
    row = {key.strip(): value.strip() for key, value in rows[0].items()}
    for name in RECORDING_META_COLUMNS:
        try:
            float(row[name])
        except (TypeError, ValueError):
            raise DataError(f"{path}, line 2, column {name}: expected a number, got {row[name]!r}") from None
    return row


def read_tracks_meta(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """(trackId int64, class str) of a ``XX_tracksMeta.csv``; an unknown class is an error naming its line."""
    path = _require(Path(path))
    header = _header(path, TRACKS_META_COLUMNS)
    table = np.loadtxt(path, dtype=str, delimiter=",", skiprows=1, ndmin=2, comments=None)
    if table.shape[1] != len(header):
        raise DataError(f"{path}: expected {len(header)} columns per row (as the header), got {table.shape[1]}")
    track_text = np.char.strip(table[:, header.index("trackId")])
    classes = np.char.strip(table[:, header.index("class")])
    unknown = np.flatnonzero(~np.isin(classes, CLASSES))
    if unknown.size:
        line = unknown[0] + 2
        raise DataError(f"{path}, line {line}: unknown class {str(classes[unknown[0]])!r}; expected one of {CLASSES}")
    numeric = np.char.isdigit(track_text)
    if not numeric.all():
        line = np.flatnonzero(~numeric)[0]
        raise DataError(f"{path}, line {line + 2}, column trackId: expected an integer, got {str(track_text[line])!r}")
    return track_text.astype(np.int64), classes


def _locate_bad_row(path: Path, header: list[str], columns: list[int]) -> str:
    """Diagnose the first malformed row of a tracks.csv (slow; only called after a parse failure)."""
    with open(path, newline="") as handle:
        reader = csv.reader(handle)
        next(reader)
        for lineno, row in enumerate(reader, start=2):
            if not row:
                continue
            if len(row) != len(header):
                return f"{path}, line {lineno}: expected {len(header)} comma-separated columns, got {len(row)}"
            for column in columns:
                try:
                    value = float(row[column])
                except ValueError:
                    return f"{path}, line {lineno}, column {header[column]}: expected a number, got {row[column]!r}"
                if not np.isfinite(value):
                    return f"{path}, line {lineno}, column {header[column]}: expected a finite number, got {row[column]!r}"
    return f"{path}: could not be parsed as inD tracks"


def read_tracks(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """The columns ``recordingId, trackId, frame, xCenter, yCenter`` of a ``XX_tracks.csv`` (metres, y up)."""
    path = _require(Path(path))
    header = _header(path, TRACK_COLUMNS)
    columns = [header.index(name) for name in TRACK_COLUMNS]
    text = path.read_text()
    try:
        table = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1, usecols=columns, ndmin=2, comments=None)
    except ValueError:
        raise DataError(_locate_bad_row(path, header, columns)) from None
    if table.size == 0:
        raise DataError(f"{path}: no track rows after the header")
    # every non-blank line must have the header's column count: count the commas instead of splitting lines
    if text.count(",") != (len(header) - 1) * (len(table) + 1) or not np.isfinite(table).all():
        raise DataError(_locate_bad_row(path, header, columns))
    return {
        "recordingId": table[:, 0].astype(np.int64),
        "trackId": table[:, 1].astype(np.int64),
        "frame": table[:, 2].astype(np.int64),
        "xCenter": table[:, 3],
        "yCenter": table[:, 4],
    }


def _meters_per_pixel(folder: Path, recording: str, scale: str) -> tuple[Location, float]:
    meta_path = folder / f"{recording}_recordingMeta.csv"
    meta = read_recording_meta(meta_path)
    location = location_of_recording(int(meta["recordingId"]))
    if int(meta["recordingId"]) != int(recording):
        raise DataError(f"{meta_path}: recordingId {meta['recordingId']} does not match the file name ({recording})")
    if int(meta["locationId"]) != location.location_id:
        raise DataError(
            f"{meta_path}: locationId {meta['locationId']}, but recording {recording} belongs to location "
            f"{location.location_id} ({location.name}, {location.scene}) in the authors' mapping"
        )
    if scale == "recording":
        ortho = float(meta["orthoPxToMeter"])
    elif scale == "authors":
        ortho = location.authors_ortho_px_to_meter
    else:
        raise DataError(f"scale must be 'recording' or 'authors', got {scale!r}")
    return location, ortho * BACKGROUND_SCALE_DOWN


def _window_recording(folder: Path, recording: str, *, step, window, stride, scale, split_gaps):
    """Windows of every class in one recording: ``label_code``, ``track_id``, ``frames``, ``xy`` (pixels)."""
    _require(folder / f"{recording}_background.png")
    _, meters_per_pixel = _meters_per_pixel(folder, recording, scale)
    tracks_path = folder / f"{recording}_tracks.csv"
    tracks = read_tracks(tracks_path)
    meta_ids, meta_classes = read_tracks_meta(folder / f"{recording}_tracksMeta.csv")
    order = np.argsort(meta_ids)
    where = np.clip(np.searchsorted(meta_ids[order], tracks["trackId"]), 0, len(order) - 1)
    known = meta_ids[order][where] == tracks["trackId"]
    if not known.all():
        row = np.flatnonzero(~known)[0]
        raise DataError(
            f"{tracks_path}, line {row + 2}: trackId {tracks['trackId'][row]} is not in {recording}_tracksMeta.csv"
        )
    meta_codes = (meta_classes[:, None] == np.array(CLASSES)[None, :]).argmax(axis=1)
    label_code = meta_codes[order][where]
    xy = np.stack([tracks["xCenter"], -tracks["yCenter"]], axis=1)
    inside = (xy >= 0).all(axis=1)
    xy = (xy[inside] / meters_per_pixel).astype(np.float32)
    track_id = tracks["recordingId"][inside] * TRACK_ID_STRIDE + tracks["trackId"][inside]
    frame, label_code = tracks["frame"][inside], label_code[inside]
    index = window_rows(track_id, frame, step=step, window=window, stride=stride, split_gaps=split_gaps)
    return gather_windows(index, label_code, track_id, frame, xy)


def load_windows(
    root: str | os.PathLike,
    recordings=None,
    classes=None,
    step: int = SHORT_TERM["step"],
    window: int = SHORT_TERM["window"],
    stride: int = SHORT_TERM["stride"],
    min_avg_speed: float | None = None,
    *,
    scenes=None,
    obs_len: int | None = None,
    scale: str = "recording",
    split_gaps: bool = True,
    cache_dir: str | os.PathLike | None = "auto",
    show_progress: bool = False,
) -> Windows:
    """Trajectory windows of the inD recordings under ``root``, by the authors' conventions.

    Args:
        root: folder holding ``XX_tracks.csv`` etc. (or its ``data`` / ``inD-dataset-v1.0/data`` subfolder).
        recordings: recording ids (``"00"`` or ``0``); ``None`` = all found.
        classes: inD classes to keep, from `CLASSES`; ``None`` = all.
        step, window, stride: every ``step``-th frame, windows of ``window`` positions every ``stride``
            (defaults: short term, 8 + 12 at 2.5 fps; `LONG_TERM` gives 5 + 30 at 1 fps).
        min_avg_speed: keep windows whose observed average speed (px/frame) is at least this
            (the authors use `VEHICLE_MIN_AVG_SPEED` for car, truck_bus and short-term pedestrian sets).
        scenes: keep these authors' scenes (``"scene1"`` …) only.
        obs_len: observed positions (for ``avg_speed``); inferred for the two standard windows.
        scale: ``"recording"`` (the recording's ``orthoPxToMeter``) or ``"authors"`` (0.0127 / 0.00814).
        split_gaps: split tracks where dropped rows leave a frame gap (the authors do not).
        cache_dir: as in `peft_motion.data.sdd.load_windows`.

    ``scene_id`` is the authors' scene name, ``label`` the inD class and ``track_id`` is
    ``recordingId * TRACK_ID_STRIDE + trackId`` (see `split_track_id`). Windows are ordered by recording, track, time.
    """
    obs_len = resolve_obs_len(window, obs_len)
    if classes is not None:
        classes = [classes] if isinstance(classes, str) else list(classes)
        unknown = sorted(set(classes) - set(CLASSES))
        if unknown:
            raise DataError(f"Unknown inD class(es) {unknown}; expected a subset of {list(CLASSES)}.")
    found = find_recordings(root)
    if recordings is None:
        selected = sorted(found)
    else:
        recordings = [recordings] if isinstance(recordings, (str, int)) else list(recordings)
        selected = sorted({f"{int(r):02d}" for r in recordings})
        missing = [r for r in selected if r not in found]
        if missing:
            raise DataError(f"inD recording(s) {missing} not found under {root}; available: {sorted(found)}")
    if scenes is not None:
        scenes = {scenes} if isinstance(scenes, str) else set(scenes)
        known = {location.scene for location in LOCATIONS}
        if not scenes <= known:
            raise DataError(f"Unknown inD scene(s) {sorted(scenes - known)}; expected some of {sorted(known)}")
        selected = [r for r in selected if location_of_recording(int(r)).scene in scenes]
    cache = resolve_cache_dir(cache_dir)
    settings = {
        "reader": "ind",
        "step": step,
        "window": window,
        "stride": stride,
        "scale": scale,
        "split_gaps": split_gaps,
    }
    class_codes = None if classes is None else [CLASSES.index(name) for name in classes]

    parts = []
    for recording in tqdm(selected, desc="inD recordings", unit="recording", disable=not show_progress):
        folder = found[recording]
        sources = [folder / f"{recording}_{name}.csv" for name in ("tracks", "tracksMeta", "recordingMeta")]
        arrays = cached_arrays(
            cache,
            f"ind/{recording}",
            [_require(p) for p in sources],
            settings,
            partial(
                _window_recording,
                folder,
                recording,
                step=step,
                window=window,
                stride=stride,
                scale=scale,
                split_gaps=split_gaps,
            ),
        )
        avg_speed = average_speed(arrays["xy"], arrays["frames"], obs_len)
        keep = np.ones(len(arrays["xy"]), dtype=bool)
        if class_codes is not None:
            keep &= np.isin(arrays["label_code"], class_codes)
        if min_avg_speed is not None:
            keep &= avg_speed >= min_avg_speed
        n = int(keep.sum())
        parts.append(
            Windows(
                scene_id=np.full(n, location_of_recording(int(recording)).scene),
                label=np.asarray(CLASSES)[arrays["label_code"][keep]],
                track_id=arrays["track_id"][keep],
                frames=arrays["frames"][keep],
                xy=arrays["xy"][keep],
                avg_speed=avg_speed[keep],
                obs_len=obs_len,
                step=step,
            )
        )
    if not parts:
        raise DataError(f"No inD recordings under {root} match recordings={recordings}, scenes={scenes}.")
    result = Windows.concat(parts)
    if len(result) == 0:
        raise DataError(
            f"No inD windows under {root} for recordings={selected}, classes={classes}, window={window}, "
            f"min_avg_speed={min_avg_speed}."
        )
    return result


def scene_backgrounds(root: str | os.PathLike) -> dict[str, Path]:
    """Authors' scene → ``XX_background.png`` of its first recording present (the authors use 00, 07, 18, 30)."""
    backgrounds: dict[str, Path] = {}
    for recording, folder in sorted(find_recordings(root).items()):
        scene = location_of_recording(int(recording)).scene
        if scene not in backgrounds:
            backgrounds[scene] = _require(folder / f"{recording}_background.png")
    return backgrounds


def scene_masks(root: str | os.PathLike) -> dict[str, Path]:
    """Authors' scene → semantic mask ``<scene>_mask.png`` (Y-Net's naming) found in ``root/masks``.

    Real inD ships no masks (the authors segment the backgrounds); the synthetic world writes them.
    """
    folder = Path(root) / "masks"
    known = {location.scene for location in LOCATIONS}
    return {
        path.name[: -len("_mask.png")]: path
        for path in sorted(folder.glob("scene*_mask.png"))
        if path.name[: -len("_mask.png")] in known
    }
