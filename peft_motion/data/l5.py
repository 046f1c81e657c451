"""Lyft Level 5 prediction data without l5kit: the zarr v2 reader, the authors' route split and the ego-centred
bird's-eye raster dataset of MoSA's planning experiments.

The on-disk layout is l5kit's ``ChunkedDataset`` (format version 2): four 1-D structured arrays ``scenes``,
``frames``, ``agents`` and ``traffic_light_faces`` whose ``*_index_interval`` fields are ``[start, end)`` indices into
the next array, 10 Hz. The raster follows l5kit's ``BoxRasterizer`` / ``SemBoxRasterizer`` with
``set_origin_to_bottom=True``: the ego faces +x (right), its left is up, channels are
``[agents_t, agents_t-1, ..., ego_t, ego_t-1, ..., semantic R, G, B]``.

Semantic channels: l5kit draws lanes and crosswalks from ``semantic_map.pb``; pass a ``semantic_renderer`` to fill
the three channels (``peft_motion.data.l5_map.SemanticRasterizer`` decodes the map and draws them as l5kit does, with
the frame's traffic-light faces), otherwise they are zeros and a warning says so.
"""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
import zarr
from torch.utils.data import Dataset

from ..errors import DataError, DataFileNotFoundError


__all__ = [
    "AGENT_DTYPE",
    "EGO_EXTENT",
    "FRAME_DTYPE",
    "ROUTE_Y_THRESHOLD",
    "SCENE_DTYPE",
    "TL_FACE_DTYPE",
    "L5RasterDataset",
    "L5Zarr",
    "draw_boxes",
    "open_zarr",
    "raster_from_world",
    "rotation_yaw",
    "scene_route_labels",
]

FORMAT_VERSION = 2
SCENE_DTYPE = np.dtype(
    [("frame_index_interval", np.int64, (2,)), ("host", "<U16"), ("start_time", np.int64), ("end_time", np.int64)]
)
FRAME_DTYPE = np.dtype(
    [
        ("timestamp", np.int64),
        ("agent_index_interval", np.int64, (2,)),
        ("traffic_light_faces_index_interval", np.int64, (2,)),
        ("ego_translation", np.float64, (3,)),
        ("ego_rotation", np.float64, (3, 3)),
    ]
)
AGENT_DTYPE = np.dtype(
    [
        ("centroid", np.float64, (2,)),
        ("extent", np.float32, (3,)),
        ("yaw", np.float32),
        ("velocity", np.float32, (2,)),
        ("track_id", np.uint64),
        ("label_probabilities", np.float32, (17,)),
    ]
)
TL_FACE_DTYPE = np.dtype(
    [("face_id", "<U16"), ("traffic_light_id", "<U16"), ("traffic_light_face_status", np.float32, (3,))]
)
_ARRAY_DTYPES = {
    "scenes": SCENE_DTYPE,
    "frames": FRAME_DTYPE,
    "agents": AGENT_DTYPE,
    "traffic_light_faces": TL_FACE_DTYPE,
}

# Ego box (length, width) in metres: l5kit's EGO_EXTENT_LENGTH / EGO_EXTENT_WIDTH (a Ford Fusion).
EGO_EXTENT = (4.87, 1.85)
# Label columns l5kit counts as agents (CAR .. ANIMAL); their summed probability must exceed the filter threshold.
_AGENT_LABEL_COLUMNS = slice(3, 16)
# MoSA-L5 `scripts/divide_scenes.py`: a scene is "lower" when the ego's minimum world y is below this.
ROUTE_Y_THRESHOLD = -1350.0
# fillPoly sub-pixel precision, as l5kit's CV2_SHIFT.
_CV2_SHIFT = 8

SemanticRenderer = Callable[[np.ndarray, tuple[int, int]], np.ndarray]
"""``renderer(raster_from_world (3, 3), (height, width)) -> (3, height, width)`` float32 in [0, 1]; a renderer with
``uses_tl_faces = True`` also gets ``tl_faces=`` the current frame's ``traffic_light_faces`` rows."""


class CheckedArray:
    """A zarr array whose read errors (a corrupt or truncated chunk file) say which array folder failed."""

    def __init__(self, array: zarr.Array, folder: Path):
        self.array, self.folder = array, folder

    def _read(self, method, *args, **kwargs):
        try:
            return method(*args, **kwargs)
        except (RuntimeError, ValueError, OSError, EOFError) as error:
            raise DataError(
                f"{self.folder}: cannot read the chunk(s) of selection {args[0] if args else ''!r}: {error}. A chunk "
                "file under this folder is corrupt or truncated; re-copy the dataset."
            ) from error

    def __getitem__(self, selection):
        return self._read(self.array.__getitem__, selection)

    def get_basic_selection(self, selection, **kwargs):
        return self._read(self.array.get_basic_selection, selection, **kwargs)

    def __len__(self) -> int:
        return len(self.array)

    def __getattr__(self, name):
        return getattr(self.array, name)


@dataclass(frozen=True)
class L5Zarr:
    """An opened Level 5 zarr: ``scenes`` and ``frames`` in memory, ``agents`` and faces read lazily by slice."""

    path: Path
    scenes: np.ndarray
    frames: CheckedArray
    agents: CheckedArray
    traffic_light_faces: CheckedArray

    def frame_intervals(self) -> np.ndarray:
        """(num_scenes, 2) ``[start, end)`` frame indices of each scene."""
        return np.asarray(self.scenes["frame_index_interval"], dtype=np.int64)

    def ego_translations(self) -> np.ndarray:
        """(num_frames, 3) ego positions, reading only that field."""
        return self.frames.get_basic_selection(slice(None), fields="ego_translation")


def open_zarr(path: str | os.PathLike) -> L5Zarr:
    """Open an l5kit zarr (format 2) read-only, checking its metadata against the data before trusting it.

    Checked: every metadata file parses (a truncated ``.zarray`` names its file), the four arrays and their fields
    are there, each array's chunk files match its shape, each ``*_index_interval`` lies inside the next array, in
    order, and ends where that array ends (a shape claiming more rows than were written would read zeros), and the
    timestamps rise within each scene. Reads the frames' intervals and timestamps once.
    """
    path = Path(path)
    if not path.is_dir():
        raise DataFileNotFoundError(f"{path}: Level 5 zarr folder not found (expected e.g. scenes/sample.zarr)")
    _parse_metadata(path)
    try:
        group = zarr.open_group(str(path), mode="r")
    except (zarr.errors.GroupNotFoundError, ValueError) as err:
        raise DataError(f"{path}: not a zarr v2 group (missing .zgroup): {err}") from err
    version = group.attrs.get("format_version", FORMAT_VERSION)
    if version != FORMAT_VERSION:
        raise DataError(f"{path}: zarr format_version {version}, expected {FORMAT_VERSION} (l5kit ChunkedDataset)")
    present = set(group.array_keys())
    missing = [name for name in _ARRAY_DTYPES if name not in present]
    if missing:
        raise DataError(
            f"{path}: missing zarr array(s) {missing}; an l5kit dataset has {list(_ARRAY_DTYPES)} (found {sorted(present)})"
        )
    for name, dtype in _ARRAY_DTYPES.items():
        fields = group[name].dtype.names or ()
        absent = [field for field in dtype.names if field not in fields]
        if absent:
            raise DataError(f"{path}/{name}: missing field(s) {absent}; expected dtype {dtype.descr}")
        _check_chunks(path, name, group[name])
    arrays = {name: CheckedArray(group[name], path / name) for name in _ARRAY_DTYPES}
    data = L5Zarr(path, arrays["scenes"][:], arrays["frames"], arrays["agents"], arrays["traffic_light_faces"])
    _check_indices(data)
    return data


def _parse_metadata(path: Path) -> None:
    """Parse the group's and the arrays' metadata files first, so that a truncated or hand-edited one is an error
    naming that file (zarr itself raises a bare ``JSONDecodeError``)."""
    files = [path / ".zgroup", path / ".zattrs"]
    files += [path / name / key for name in _ARRAY_DTYPES for key in (".zarray", ".zattrs")]
    for file in files:
        if not file.is_file():
            continue
        try:
            meta = json.loads(file.read_text())
        except (UnicodeDecodeError, ValueError) as error:
            raise DataError(
                f"{file}: not valid zarr metadata JSON ({error}); the file is truncated or edited, re-copy the dataset"
            ) from None
        if file.name != ".zarray":
            continue
        for key, low in (("shape", 0), ("chunks", 1)):
            value = meta.get(key) if isinstance(meta, dict) else None
            if not (isinstance(value, list) and len(value) == 1 and type(value[0]) is int and value[0] >= low):
                raise DataError(f"{file}: '{key}' must be a one-element list of an integer >= {low}, got {value!r}")


def _check_chunks(path: Path, name: str, array) -> None:
    """A missing chunk file reads as zeros (zarr's fill value): refuse it instead, naming the chunks. A chunk file
    past the shape's last chunk means the shape was cut short: refuse that too."""
    if not hasattr(array.store, "listdir"):
        return
    keys = set(array.store.listdir(array.path))
    expected = [".".join(map(str, index)) for index in np.ndindex(*array.cdata_shape)]
    missing = [key for key in expected if key not in keys]
    if missing:
        raise DataError(
            f"{path}/{name}: {len(missing)} of {len(expected)} chunk files are missing (e.g. "
            f"{path / name / missing[0]}); they would read as zeros. Re-copy the dataset."
        )
    extra = sorted(key for key in keys if key.isdigit() and key not in expected)
    if extra:
        raise DataError(
            f"{path / name / '.zarray'}: shape {list(array.shape)} with chunks {list(array.chunks)} has "
            f"{len(expected)} chunk(s), but chunk file(s) {extra[:5]} lie past it; the shape was edited. "
            "Re-copy the dataset."
        )


def _check_indices(data: L5Zarr) -> None:
    """Scenes -> frames -> agents (and faces) intervals in range, in order and covering each array to its end; frame
    timestamps increasing within every scene."""
    path = data.path
    names = ["timestamp", "agent_index_interval", "traffic_light_faces_index_interval"]
    frames = data.frames.get_basic_selection(slice(None), fields=names)
    scenes = np.asarray(data.scenes["frame_index_interval"], dtype=np.int64).reshape(-1, 2)
    _check_intervals(path, "scenes", "frame_index_interval", scenes, "frames", len(data.frames))
    timestamps = np.asarray(frames["timestamp"], dtype=np.int64)
    rising = np.diff(timestamps) > 0
    starts = scenes[:, 0]
    rising[starts[(starts > 0) & (starts <= len(rising))] - 1] = True  # a scene may start before the last one ended
    if not rising.all():
        frame = int(np.flatnonzero(~rising)[0]) + 1
        scene = int(np.searchsorted(scenes[:, 1], frame, side="right"))
        raise DataError(
            f"{path / 'frames'}: timestamps must increase within a scene, but frame {frame} (scene {scene}) has "
            f"{timestamps[frame]} after {timestamps[frame - 1]}; zeros there mean frames/.zarray claims rows that "
            "were never written. Re-copy the dataset."
        )
    _check_intervals(path, "frames", names[1], frames[names[1]], "agents", len(data.agents))
    _check_intervals(path, "frames", names[2], frames[names[2]], "traffic_light_faces", len(data.traffic_light_faces))


def _check_intervals(path: Path, owner: str, field: str, intervals, target: str, length: int) -> None:
    """``owner``'s ``[start, end)`` rows of ``field`` must index ``target`` in order and end at its last row."""
    intervals = np.asarray(intervals, dtype=np.int64).reshape(-1, 2)
    start, end = intervals[:, 0], intervals[:, 1]
    bad = np.flatnonzero((start < 0) | (end < start) | (end > length))
    if bad.size:
        row = int(bad[0])
        raise DataError(
            f"{path / owner}: {field} of row {row} is [{start[row]}, {end[row]}), not inside the {length} rows that "
            f"{path / target / '.zarray'} declares ({bad.size} row(s) out of range). Re-copy the dataset."
        )
    behind = np.flatnonzero(start[1:] < end[:-1])
    if behind.size:
        row = int(behind[0]) + 1
        raise DataError(
            f"{path / owner}: {field} of row {row} starts at {start[row]}, before row {row - 1} ends at "
            f"{end[row - 1]}; the intervals must be in order without overlap"
        )
    covered = int(end[-1]) if len(end) else 0
    if covered != length:
        raise DataError(
            f"{path / target / '.zarray'}: shape claims {length} rows but the last {owner}.{field} ends at row "
            f"{covered}; the rows past it would read as zeros (the shape was edited, or {target} was cut short). "
            "Re-copy the dataset."
        )


def rotation_yaw(rotations: np.ndarray) -> np.ndarray:
    """Yaw (rad) of (..., 3, 3) rotation matrices, as l5kit's ``rotation33_as_yaw`` (transforms3d 'sxyz')."""
    return np.arctan2(rotations[..., 1, 0], rotations[..., 0, 0])


def _world_from_local(xy: np.ndarray, yaw: float) -> np.ndarray:
    cos, sin = np.cos(yaw), np.sin(yaw)
    return np.array([[cos, -sin, xy[0]], [sin, cos, xy[1]], [0.0, 0.0, 1.0]])


def raster_from_world(
    ego_xy: np.ndarray,
    ego_yaw: float,
    raster_size: tuple[int, int] = (224, 224),
    pixel_size: float = 0.5,
    ego_center: tuple[float, float] = (0.25, 0.5),
) -> np.ndarray:
    """3x3 world → raster transform, l5kit's ``RenderContext`` with ``set_origin_to_bottom=True``.

    ``raster_size`` is (width, height); ``ego_center`` the ego's position as a fraction of it, measured from the
    bottom-left corner, so the ego lands on pixel ``(ego_center[0] * width, height - ego_center[1] * height)``.
    """
    width, height = raster_size
    scale = 1.0 / pixel_size
    raster_from_local = np.array(
        [
            [scale, 0.0, ego_center[0] * width],
            [0.0, -scale, height - ego_center[1] * height],
            [0.0, 0.0, 1.0],
        ]
    )
    return raster_from_local @ np.linalg.inv(_world_from_local(ego_xy, ego_yaw))


def _transform(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    return points @ matrix[:2, :2].T + matrix[:2, 2]


def _box_corners(centroids: np.ndarray, extents: np.ndarray, yaws: np.ndarray) -> np.ndarray:
    """(N, 4, 2) world corners of boxes with (length, width) ``extents`` along/across the heading."""
    unit = np.array([[-1.0, -1.0], [-1.0, 1.0], [1.0, 1.0], [1.0, -1.0]]) * 0.5
    local = unit[None] * extents[:, None, :2]
    cos, sin = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
    rotated = np.stack([cos * local[..., 0] - sin * local[..., 1], sin * local[..., 0] + cos * local[..., 1]], -1)
    return rotated + centroids[:, None, :2]


def draw_boxes(corners_px: np.ndarray, raster_size: tuple[int, int]) -> np.ndarray:
    """Fill all (N, 4, 2) raster-space boxes in one ``cv2.fillPoly`` call; returns (height, width) float32 in [0, 1]."""
    width, height = raster_size
    image = np.zeros((height, width), dtype=np.uint8)
    if len(corners_px):
        polygons = np.round(corners_px * (1 << _CV2_SHIFT)).astype(np.int32)
        cv2.fillPoly(image, list(polygons), color=255, lineType=cv2.LINE_AA, shift=_CV2_SHIFT)
    return image.astype(np.float32) / 255.0


def scene_route_labels(zarr_path: str | os.PathLike, y_threshold: float = ROUTE_Y_THRESHOLD) -> np.ndarray:
    """Per scene ``"lower"`` when the ego's minimum world y is below ``y_threshold`` metres, else ``"upper"``."""
    data = open_zarr(zarr_path)
    intervals = data.frame_intervals()
    if np.any(intervals[:, 1] <= intervals[:, 0]):
        empty = np.flatnonzero(intervals[:, 1] <= intervals[:, 0]).tolist()
        raise DataError(f"{data.path}/scenes: scene(s) {empty[:10]} have no frames; cannot label their route")
    ego_y = data.ego_translations()[:, 1]
    min_y = np.minimum.reduceat(ego_y, intervals[:, 0])
    return np.where(min_y < y_threshold, "lower", "upper")


class L5RasterDataset(Dataset):
    """Ego planning samples of a Level 5 zarr as bird's-eye rasters and ego-frame future targets.

    Each item holds ``image`` (C, H, W) float32 with ``C = 2 * (history_num_frames + 1) (+ 3 semantic)``,
    ``target_positions`` (F, 2) and ``target_yaws`` (F, 1) in the current ego frame (metres, radians, x forward,
    y left), ``target_availabilities`` (F,) (0 past the scene's end), ``world_from_agent`` and ``raster_from_agent``
    (3, 3), ``centroid`` (2,), ``yaw``, ``scene_index`` and ``frame_index``.

    Args:
        zarr_path: folder of the zarr (e.g. ``scenes/train.zarr``).
        history_num_frames: past frames drawn besides the current one (missing ones at a scene start stay empty).
        future_num_frames: target frames (0.1 s apart).
        step: keep every ``step``-th frame of the selection (the authors' ``--step``).
        route: ``"upper"`` / ``"lower"`` keeps those scenes (see `scene_route_labels`); ``None`` keeps all.
        ratio: keep the first ``int(ratio * frames)`` selected frames before subsampling (the authors' ``--ratio``:
            a contiguous block, not a random subset).
        scene_indices: restrict to these scenes (applied before ``route``).
        raster_size, pixel_size, ego_center: raster geometry (width, height), metres per pixel, ego position.
        filter_agents_threshold: minimum summed agent-class probability for an agent to be drawn.
        semantic: add the 3 semantic channels.
        semantic_renderer: fills them; ``None`` leaves zeros (with a warning).
    """

    def __init__(
        self,
        zarr_path: str | os.PathLike,
        history_num_frames: int = 0,
        future_num_frames: int = 12,
        step: int = 1,
        route: str | None = None,
        ratio: float = 1.0,
        scene_indices: Sequence[int] | None = None,
        raster_size: tuple[int, int] = (224, 224),
        pixel_size: float = 0.5,
        ego_center: tuple[float, float] = (0.25, 0.5),
        filter_agents_threshold: float = 0.5,
        semantic: bool = True,
        semantic_renderer: SemanticRenderer | None = None,
    ) -> None:
        if history_num_frames < 0 or future_num_frames < 1 or step < 1:
            raise DataError(
                f"history_num_frames >= 0, future_num_frames >= 1 and step >= 1 expected, got "
                f"{history_num_frames}, {future_num_frames}, {step}"
            )
        if route not in (None, "upper", "lower"):
            raise DataError(f"route must be None, 'upper' or 'lower', got {route!r}")
        if not 0.0 < ratio <= 1.0:
            raise DataError(f"ratio must be in (0, 1], got {ratio}")
        self.data = open_zarr(zarr_path)
        self.history_num_frames = history_num_frames
        self.future_num_frames = future_num_frames
        self.raster_size = tuple(raster_size)
        self.pixel_size = pixel_size
        self.ego_center = tuple(ego_center)
        self.filter_agents_threshold = filter_agents_threshold
        self.semantic = semantic
        self.semantic_renderer = semantic_renderer
        if semantic and semantic_renderer is None:
            warnings.warn(
                "L5RasterDataset: no semantic_renderer given, the 3 semantic channels are zeros "
                "(peft_motion.data.l5_map.SemanticRasterizer draws semantic_map.pb)",
                stacklevel=2,
            )

        intervals = self.data.frame_intervals()
        scenes = np.arange(len(intervals)) if scene_indices is None else np.asarray(scene_indices, dtype=np.int64)
        if scenes.size and (scenes.min() < 0 or scenes.max() >= len(intervals)):
            raise IndexError(
                f"{self.data.path}: scene_indices must be in [0, {len(intervals)}), got {scenes.tolist()}"
            )
        if route is not None:
            scenes = scenes[scene_route_labels(self.data.path)[scenes] == route]
        lengths = intervals[scenes, 1] - intervals[scenes, 0]
        frame_scene = np.repeat(scenes, lengths)
        frame_index = np.repeat(intervals[scenes, 0], lengths) + _ranges(lengths)
        keep = int(ratio * len(frame_index))
        self.frame_index = frame_index[:keep:step]
        self.scene_index = frame_scene[:keep:step]
        self._intervals = intervals

    @property
    def num_channels(self) -> int:
        return 2 * (self.history_num_frames + 1) + (3 if self.semantic else 0)

    def __len__(self) -> int:
        return len(self.frame_index)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        frame_index = int(self.frame_index[index])
        scene_index = int(self.scene_index[index])
        scene_start, scene_end = self._intervals[scene_index]
        first = max(scene_start, frame_index - self.history_num_frames)
        last = min(scene_end, frame_index + self.future_num_frames + 1)
        frames = self.data.frames[first:last]
        current = frame_index - first
        ego_xy = frames["ego_translation"][:, :2]
        ego_yaws = rotation_yaw(frames["ego_rotation"])

        world_from_agent = _world_from_local(ego_xy[current], ego_yaws[current])
        agent_from_world = np.linalg.inv(world_from_agent)
        to_raster = raster_from_world(
            ego_xy[current], ego_yaws[current], self.raster_size, self.pixel_size, self.ego_center
        )
        image = np.zeros((self.num_channels, self.raster_size[1], self.raster_size[0]), dtype=np.float32)
        history = frames[: current + 1][::-1]  # current first, as l5kit
        agents_all = self.data.agents[history["agent_index_interval"][-1, 0] : history["agent_index_interval"][0, 1]]
        offset = history["agent_index_interval"][-1, 0]
        ego_extents = np.broadcast_to(np.array(EGO_EXTENT), (1, 2))
        num_boxes = self.history_num_frames + 1
        for slot, frame in enumerate(history):
            start, end = frame["agent_index_interval"] - offset
            agents = agents_all[start:end]
            drawn = agents["label_probabilities"][:, _AGENT_LABEL_COLUMNS].sum(axis=1) > self.filter_agents_threshold
            agents = agents[drawn]
            agent_corners = _box_corners(agents["centroid"], agents["extent"][:, :2].astype(np.float64), agents["yaw"])
            ego_corners = _box_corners(
                frame["ego_translation"][None, :2], ego_extents, rotation_yaw(frame["ego_rotation"])[None]
            )
            image[slot] = draw_boxes(_transform(agent_corners, to_raster), self.raster_size)
            image[num_boxes + slot] = draw_boxes(_transform(ego_corners, to_raster), self.raster_size)
        if self.semantic and self.semantic_renderer is not None:
            shape = (self.raster_size[1], self.raster_size[0])
            if getattr(self.semantic_renderer, "uses_tl_faces", False):
                faces = self.data.traffic_light_faces[slice(*frames[current]["traffic_light_faces_index_interval"])]
                semantic = np.asarray(self.semantic_renderer(to_raster, shape, tl_faces=faces))
            else:
                semantic = np.asarray(self.semantic_renderer(to_raster, shape))
            expected = (3, self.raster_size[1], self.raster_size[0])
            if semantic.shape != expected:
                raise DataError(f"semantic_renderer returned shape {semantic.shape}, expected {expected}")
            image[2 * num_boxes :] = semantic

        future = slice(current + 1, None)
        available = len(ego_xy) - current - 1
        positions = np.zeros((self.future_num_frames, 2), dtype=np.float32)
        yaws = np.zeros((self.future_num_frames, 1), dtype=np.float32)
        availabilities = np.zeros(self.future_num_frames, dtype=np.float32)
        positions[:available] = _transform(ego_xy[future], agent_from_world)
        yaws[:available, 0] = _wrap_angle(ego_yaws[future] - ego_yaws[current])
        availabilities[:available] = 1.0
        raster_from_agent = to_raster @ world_from_agent
        return {
            "image": torch.from_numpy(image),
            "target_positions": torch.from_numpy(positions),
            "target_yaws": torch.from_numpy(yaws),
            "target_availabilities": torch.from_numpy(availabilities),
            "world_from_agent": torch.from_numpy(world_from_agent.astype(np.float32)),
            "raster_from_agent": torch.from_numpy(raster_from_agent.astype(np.float32)),
            "centroid": torch.from_numpy(ego_xy[current].astype(np.float32)),
            "yaw": torch.tensor(float(ego_yaws[current])),
            "scene_index": torch.tensor(scene_index),
            "frame_index": torch.tensor(frame_index),
        }


def _ranges(lengths: np.ndarray) -> np.ndarray:
    """Concatenated ``arange(n)`` for each n in ``lengths``."""
    total = int(lengths.sum())
    starts = np.repeat(np.cumsum(lengths) - lengths, lengths)
    return np.arange(total) - starts


def _wrap_angle(angles: np.ndarray) -> np.ndarray:
    return (angles + np.pi) % (2 * np.pi) - np.pi
