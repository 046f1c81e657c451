"""Level 5 semantic map without l5kit: a protobuf schema for ``semantic_map.pb``, its decoder and l5kit's rasterizer.

``semantic_map.pb`` is a ``pb.lyft.maps.MapFragment`` (l5kit's public ``road_network.proto``). `map_schema` declares
the part of that wire format the rasterizer reads (message and field numbers as in the public file; every other
field is skipped by the protobuf runtime as unknown): lanes with their left/right boundaries and traffic controls,
pedestrian crosswalks and traffic-light faces. `load_semantic_map` converts every element to the world frame as
l5kit's ``MapAPI.unpack_deltas_cm`` does (centimetre deltas, cumulated, in the element's local ENU frame at its
geo-frame origin with altitude 0, then ECEF, then ``inv(meta.json["world_to_ecef"])``) and refuses a map whose
elements do not lie on the ground of that world frame, near its origin. `SemanticRasterizer` draws l5kit's
``SemanticRasterizer.render_semantic_map``: a white image, lanes within half the raster diagonal of the raster
centre filled (17, 17, 31) from their boundaries resampled to ``INTERPOLATION_POINTS`` (l5kit's
``INTER_ENSURE_LEN``), the boundaries drawn (255, 217, 82) or in the colour of an active traffic-light face that
controls the lane, crosswalks outlined (255, 117, 69), with ``cv2`` anti-aliased sub-pixel drawing (shift 9).
`write_semantic_map` encodes generated maps in the same format (for tests and synthetic worlds).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import cv2
import numpy as np


__all__ = [
    "COLORS",
    "INTERPOLATION_POINTS",
    "MAP_HEIGHT_TOLERANCE_M",
    "MAP_MAX_DISTANCE_M",
    "MapFrameError",
    "SemanticMap",
    "SemanticRasterizer",
    "load_semantic_map",
    "map_schema",
    "read_world_to_ecef",
    "world_to_ecef_at",
    "write_semantic_map",
]

# l5kit semantic_rasterizer.py: INTERPOLATION_POINTS, CV2_SUB_VALUES (shift 9, LINE_AA) and COLORS (RGB).
INTERPOLATION_POINTS = 20
_CV2_SHIFT = 9
COLORS = {
    "RED": (255, 0, 0),
    "GREEN": (0, 255, 0),
    "YELLOW": (255, 255, 0),
    "LANE_NOTL": (255, 217, 82),
    "ROAD": (17, 17, 31),
    "CROSSWALK": (255, 117, 69),
}
# l5kit map_api.py TrFacesColors order: the first colour whose face fields are set names the face.
_FACE_COLOURS = ("RED", "GREEN", "YELLOW")
# TrafficControlElement fields of road_network.proto that l5kit's MapAPI.is_traffic_face_colour reads, per colour.
_FACE_FIELDS = {
    "RED": {"signal_red_face": 11, "signal_left_arrow_red_face": 30, "signal_right_arrow_red_face": 32,
            "signal_upper_left_arrow_red_face": 38, "signal_upper_right_arrow_red_face": 41},
    "YELLOW": {"signal_yellow_face": 12, "signal_left_arrow_yellow_face": 36, "signal_right_arrow_yellow_face": 37,
               "signal_upper_left_arrow_yellow_face": 39, "signal_upper_right_arrow_yellow_face": 42},
    "GREEN": {"signal_green_face": 13, "signal_left_arrow_green_face": 31, "signal_right_arrow_green_face": 33,
              "signal_upper_left_arrow_green_face": 40, "signal_upper_right_arrow_green_face": 43},
}  # fmt: skip
# A map element's world z must be within this of the ground (the tangent plane's drop, d^2 / 2R, allowed for),
# and its world xy within MAP_MAX_DISTANCE_M of the world origin (a city-sized frame).
MAP_HEIGHT_TOLERANCE_M = 200.0
MAP_MAX_DISTANCE_M = 50_000.0
_WGS84_A = 6378137.0
_WGS84_E2 = 6.69437999014e-3
_EARTH_RADIUS_M = 6371000.0


class MapFrameError(ValueError):
    """The map's elements are not on the ground of ``meta.json``'s world frame (wrong map or meta file)."""


@cache
def map_schema() -> dict:
    """The message classes (``MapFragment``, ``MapElement``, ...) of the package's subset of road_network.proto."""
    from google.protobuf import descriptor_pb2, message_factory

    fdp = descriptor_pb2.FieldDescriptorProto
    proto = descriptor_pb2.FileDescriptorProto(name="peft_motion_l5_road_network.proto", package="pb.lyft.maps")
    proto.syntax = "proto3"

    def message(name, fields):
        msg = proto.message_type.add(name=name)
        for field_name, number, kind, label, type_name in fields:
            entry = msg.field.add(name=field_name, number=number, type=kind, label=label)
            if type_name:
                entry.type_name = f".pb.lyft.maps.{type_name}"
        return msg

    one, many = fdp.LABEL_OPTIONAL, fdp.LABEL_REPEATED
    msg, sint, sfixed = fdp.TYPE_MESSAGE, fdp.TYPE_SINT32, fdp.TYPE_SFIXED32
    message("GlobalId", [("id", 1, fdp.TYPE_BYTES, one, None)])
    message("GeoLocation", [("lat_e7", 1, sfixed, one, None), ("lng_e7", 2, sfixed, one, None)])
    message("GeoFrame", [("origin", 1, msg, one, "GeoLocation"), ("bearing_degrees", 2, fdp.TYPE_FLOAT, one, None)])
    message("Present", [])  # stands for any message whose presence alone matters (Empty, TrafficLightFaceState)
    message("Boundary", [(f"vertex_deltas_{a}_cm", i, sint, many, None) for i, a in enumerate("xyz", 1)])
    message(
        "Lane",
        [
            ("geo_frame", 2, msg, one, "GeoFrame"),
            ("left_boundary", 3, msg, one, "Boundary"),
            ("right_boundary", 4, msg, one, "Boundary"),
            ("traffic_controls", 8, msg, many, "GlobalId"),
        ],
    )
    faces = [(name, number, msg, one, "Present") for names in _FACE_FIELDS.values() for name, number in names.items()]
    message(
        "TrafficControlElement",
        [
            ("geo_frame", 2, msg, one, "GeoFrame"),
            *[(f"points_{a}_deltas_cm", i, sint, many, None) for i, a in enumerate("xyz", 3)],
            ("pedestrian_crosswalk", 16, msg, one, "Present"),
            ("traffic_light", 29, msg, one, "Present"),
            *faces,
        ],
    )
    message(
        "Element",
        [("lane", 3, msg, one, "Lane"), ("traffic_control_element", 4, msg, one, "TrafficControlElement")],
    )
    message("MapElement", [("id", 1, msg, one, "GlobalId"), ("element", 2, msg, one, "Element")])
    message("MapFragment", [("name", 1, fdp.TYPE_STRING, one, None), ("elements", 2, msg, many, "MapElement")])
    classes = message_factory.GetMessages([proto])
    return {name.rsplit(".", 1)[-1]: cls for name, cls in classes.items()}


def world_to_ecef_at(lat_deg: float, lng_deg: float) -> np.ndarray:
    """4x4 ``world_to_ecef`` of a world frame that is the ENU frame at (lat, lng), altitude 0 (generated maps)."""
    matrix = np.eye(4)
    matrix[:3, :3] = _enu_axes(lat_deg, lng_deg)
    matrix[:3, 3] = _geodetic_to_ecef(lat_deg, lng_deg)
    return matrix


def _enu_axes(lat_deg: float, lng_deg: float) -> np.ndarray:
    """3x3 with columns east, north, up in ECEF (pymap3d's ``enu2ecef`` rotation)."""
    lat, lng = np.radians(lat_deg), np.radians(lng_deg)
    east = [-np.sin(lng), np.cos(lng), 0.0]
    north = [-np.sin(lat) * np.cos(lng), -np.sin(lat) * np.sin(lng), np.cos(lat)]
    up = [np.cos(lat) * np.cos(lng), np.cos(lat) * np.sin(lng), np.sin(lat)]
    return np.array([east, north, up]).T


def _geodetic_to_ecef(lat_deg: float, lng_deg: float) -> np.ndarray:
    """ECEF of a WGS84 point at altitude 0."""
    lat, lng = np.radians(lat_deg), np.radians(lng_deg)
    normal = _WGS84_A / np.sqrt(1.0 - _WGS84_E2 * np.sin(lat) ** 2)
    return np.array(
        [
            normal * np.cos(lat) * np.cos(lng),
            normal * np.cos(lat) * np.sin(lng),
            normal * (1 - _WGS84_E2) * np.sin(lat),
        ]
    )


def read_world_to_ecef(meta_path: str | os.PathLike) -> np.ndarray:
    """``world_to_ecef`` (4, 4) of an l5kit ``meta.json``."""
    meta_path = Path(meta_path)
    try:
        matrix = np.asarray(json.loads(meta_path.read_text())["world_to_ecef"], dtype=np.float64)
    except (OSError, KeyError, TypeError, ValueError) as error:
        raise ValueError(f"{meta_path}: cannot read 'world_to_ecef' (a 4x4 list of lists expected): {error}") from None
    if matrix.shape != (4, 4) or not np.isfinite(matrix).all():
        raise ValueError(f"{meta_path}: 'world_to_ecef' must be a finite 4x4 matrix, got shape {matrix.shape}")
    return matrix


@dataclass
class SemanticMap:
    """Lanes, crosswalks and traffic-light faces of a semantic map, in world metres.

    ``lanes_left`` / ``lanes_right`` are (L, INTERPOLATION_POINTS, 2) boundaries resampled as l5kit's
    ``get_lane_as_interpolation(..., INTER_ENSURE_LEN)``; ``lane_polygons`` the raw boundaries as closed polygons
    (left, then the right reversed) for off-road tests; ``lane_controls[i]`` the traffic-control ids of lane i;
    ``crosswalks`` a list of (N, 2) polygons; ``face_colours`` maps a face id to ``"RED"`` / ``"GREEN"`` /
    ``"YELLOW"``; ``*_bounds`` are (N, 2, 2) ``[[x_min, y_min], [x_max, y_max]]``.
    """

    path: Path | None
    lane_ids: list[str]
    lanes_left: np.ndarray
    lanes_right: np.ndarray
    lane_polygons: list[np.ndarray]
    lane_controls: list[frozenset[str]]
    lane_bounds: np.ndarray
    crosswalks: list[np.ndarray]
    crosswalk_bounds: np.ndarray
    face_colours: dict[str, str] = field(default_factory=dict)

    def on_road(self, points: np.ndarray) -> np.ndarray:
        """(N,) True where a world point (N, 2) lies inside some lane polygon (the drivable area)."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        inside = np.zeros(len(points), dtype=bool)
        for polygon, bounds in zip(self.lane_polygons, self.lane_bounds):
            near = ~inside & np.all((points >= bounds[0]) & (points <= bounds[1]), axis=1)
            for index in np.flatnonzero(near):
                contour = polygon.astype(np.float32)[:, None, :]
                inside[index] = cv2.pointPolygonTest(contour, tuple(map(float, points[index])), False) >= 0
        return inside


def _unpack(dx, dy, dz, frame, ecef_to_world: np.ndarray) -> np.ndarray:
    """World (N, 3) of centimetre deltas in an element's geo-frame (l5kit ``MapAPI.unpack_deltas_cm``)."""
    local = np.cumsum(np.stack([np.asarray(d, dtype=np.float64) / 100.0 for d in (dx, dy, dz)], axis=1), axis=0)
    lat, lng = frame.origin.lat_e7 / 1e7, frame.origin.lng_e7 / 1e7
    ecef = local @ _enu_axes(lat, lng).T + _geodetic_to_ecef(lat, lng)
    return ecef @ ecef_to_world[:3, :3].T + ecef_to_world[:3, 3]


def _resample(polyline: np.ndarray, count: int = INTERPOLATION_POINTS) -> np.ndarray:
    """``count`` points evenly spaced along the polyline's length (l5kit ``MapAPI.interpolate``, INTER_ENSURE_LEN)."""
    distances = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(polyline, axis=0), axis=1))]
    steps = np.linspace(distances[0], distances[-1], count)
    return np.stack([np.interp(steps, distances, polyline[:, axis]) for axis in range(polyline.shape[1])], axis=1)


def _bounds(polylines: Sequence[np.ndarray]) -> np.ndarray:
    if not polylines:
        return np.zeros((0, 2, 2))
    return np.stack([np.stack([p[:, :2].min(axis=0), p[:, :2].max(axis=0)]) for p in polylines])


def _check_frame(path, element_id: str, xyz: np.ndarray) -> None:
    distance = np.linalg.norm(xyz[:, :2], axis=1)
    off = np.abs(xyz[:, 2] + distance**2 / (2 * _EARTH_RADIUS_M))
    if distance.max() > MAP_MAX_DISTANCE_M:
        raise MapFrameError(
            f"{path}: element {element_id!r} lies {distance.max() / 1000:.0f} km from the origin of meta.json's world "
            f"frame (at most {MAP_MAX_DISTANCE_M / 1000:.0f} km expected): the map and meta.json do not belong to the "
            "same dataset"
        )
    if off.max() > MAP_HEIGHT_TOLERANCE_M:
        raise MapFrameError(
            f"{path}: element {element_id!r} lies {off.max():.0f} m off the ground of meta.json's world frame (at "
            f"world xy {np.round(xyz[int(off.argmax()), :2]).tolist()}; at most {MAP_HEIGHT_TOLERANCE_M:.0f} m "
            "expected): the map and meta.json do not belong to the same dataset, or the element has no geo_frame"
        )


def load_semantic_map(
    map_path: str | os.PathLike, world_to_ecef: np.ndarray | str | os.PathLike, check_frame: bool = True
) -> SemanticMap:
    """Decode ``semantic_map.pb`` into world coordinates (``world_to_ecef`` a 4x4 or a ``meta.json`` path).

    Lanes need both boundaries with at least one vertex (as l5kit's ``MapAPI.get_bounds``); crosswalks are
    l5kit's ``is_crosswalk`` elements (a ``pedestrian_crosswalk`` with points). With ``check_frame``, an element off the world frame's ground by
    more than ``MAP_HEIGHT_TOLERANCE_M``, or farther than ``MAP_MAX_DISTANCE_M`` from the world origin, raises
    `MapFrameError` naming the file and the element.
    """
    from google.protobuf.message import DecodeError

    map_path = Path(map_path)
    if not isinstance(world_to_ecef, np.ndarray):
        world_to_ecef = read_world_to_ecef(world_to_ecef)
    ecef_to_world = np.linalg.inv(world_to_ecef)
    fragment = map_schema()["MapFragment"]()
    try:
        fragment.ParseFromString(map_path.read_bytes())
    except FileNotFoundError:
        raise FileNotFoundError(f"{map_path}: semantic map not found (l5kit's semantic_map/semantic_map.pb)") from None
    except DecodeError as error:
        raise ValueError(f"{map_path}: not a road_network.proto MapFragment: {error}") from None
    lane_ids, lefts, rights, polygons, controls, crosswalks, faces = [], [], [], [], [], [], {}
    for index, element in enumerate(fragment.elements):
        element_id = element.id.id.decode("utf-8", errors="replace") or f"#{index}"
        if element.element.HasField("lane"):
            lane = element.element.lane
            left, right = (
                _unpack(
                    b.vertex_deltas_x_cm, b.vertex_deltas_y_cm, b.vertex_deltas_z_cm, lane.geo_frame, ecef_to_world
                )
                for b in (lane.left_boundary, lane.right_boundary)
            )
            if not len(left) or not len(right):
                raise ValueError(
                    f"{map_path}: lane {element_id!r} has boundaries of {len(left)} and {len(right)} vertices; "
                    "at least 1 each expected"
                )
            if check_frame:
                _check_frame(map_path, element_id, np.vstack([left, right]))
            lane_ids.append(element_id)
            lefts.append(_resample(left[:, :2]))
            rights.append(_resample(right[:, :2]))
            polygons.append(np.vstack([left[:, :2], right[::-1, :2]]))
            controls.append(frozenset(tc.id.decode("utf-8", errors="replace") for tc in lane.traffic_controls))
        elif element.element.HasField("traffic_control_element"):
            control = element.element.traffic_control_element
            if control.HasField("pedestrian_crosswalk") and len(control.points_x_deltas_cm):
                xyz = _unpack(
                    control.points_x_deltas_cm,
                    control.points_y_deltas_cm,
                    control.points_z_deltas_cm,
                    control.geo_frame,
                    ecef_to_world,
                )
                if check_frame:
                    _check_frame(map_path, element_id, xyz)
                crosswalks.append(xyz[:, :2])
            colour = next((c for c in _FACE_COLOURS if any(control.HasField(name) for name in _FACE_FIELDS[c])), None)
            if colour is not None:
                faces[element_id] = colour
    empty = np.zeros((0, INTERPOLATION_POINTS, 2))
    return SemanticMap(
        path=map_path,
        lane_ids=lane_ids,
        lanes_left=np.stack(lefts) if lefts else empty,
        lanes_right=np.stack(rights) if rights else empty.copy(),
        lane_polygons=polygons,
        lane_controls=controls,
        lane_bounds=_bounds(polygons),
        crosswalks=crosswalks,
        crosswalk_bounds=_bounds(crosswalks),
        face_colours=faces,
    )


def write_semantic_map(
    path: str | os.PathLike,
    origin: tuple[float, float],
    lanes: Sequence[tuple] = (),
    crosswalks: Sequence[np.ndarray] = (),
    faces: dict[str, str] | None = None,
) -> Path:
    """Write a MapFragment with every element's geo-frame at ``origin`` (lat, lng degrees).

    With ``world_to_ecef_at(*origin)`` as the world frame, the coordinates given here are world metres:
    ``lanes`` are ``(left (N, 2), right (M, 2))`` or ``(left, right, traffic_control_ids)``, ``crosswalks`` (K, 2)
    polygons, ``faces`` maps a face id to ``"RED"`` / ``"GREEN"`` / ``"YELLOW"`` (a ``signal_<colour>_face``).
    """
    schema = map_schema()
    fragment = schema["MapFragment"](name="generated")
    lat_e7, lng_e7 = (round(value * 1e7) for value in origin)

    def deltas(points) -> tuple[list[int], list[int]]:
        cm = np.round(np.asarray(points, dtype=np.float64)[:, :2] * 100).astype(np.int64)
        steps = np.diff(cm, axis=0, prepend=0)
        return steps[:, 0].tolist(), steps[:, 1].tolist()

    for index, lane_spec in enumerate(lanes):
        element = fragment.elements.add()
        element.id.id = f"lane{index}".encode()
        lane = element.element.lane
        lane.geo_frame.origin.lat_e7, lane.geo_frame.origin.lng_e7 = lat_e7, lng_e7
        for boundary, points in zip((lane.left_boundary, lane.right_boundary), lane_spec[:2]):
            dx, dy = deltas(points)
            boundary.vertex_deltas_x_cm.extend(dx)
            boundary.vertex_deltas_y_cm.extend(dy)
            boundary.vertex_deltas_z_cm.extend([0] * len(dx))
        for control_id in lane_spec[2] if len(lane_spec) > 2 else ():
            lane.traffic_controls.add(id=control_id.encode())
    for index, polygon in enumerate(crosswalks):
        element = fragment.elements.add()
        element.id.id = f"crosswalk{index}".encode()
        control = element.element.traffic_control_element
        control.geo_frame.origin.lat_e7, control.geo_frame.origin.lng_e7 = lat_e7, lng_e7
        control.pedestrian_crosswalk.SetInParent()
        dx, dy = deltas(polygon)
        control.points_x_deltas_cm.extend(dx)
        control.points_y_deltas_cm.extend(dy)
        control.points_z_deltas_cm.extend([0] * len(dx))
    for face_id, colour in (faces or {}).items():
        if colour not in _FACE_COLOURS:
            raise ValueError(f"face {face_id!r}: colour must be one of {_FACE_COLOURS}, got {colour!r}")
        element = fragment.elements.add()
        element.id.id = face_id.encode()
        control = element.element.traffic_control_element
        control.geo_frame.origin.lat_e7, control.geo_frame.origin.lng_e7 = lat_e7, lng_e7
        getattr(control, f"signal_{colour.lower()}_face").SetInParent()
    path = Path(path)
    path.write_bytes(fragment.SerializeToString())
    return path


def _subpixel(points: np.ndarray) -> np.ndarray:
    """l5kit ``cv2_subpixel``: coordinates times 2**shift, truncated to int."""
    return (points * (1 << _CV2_SHIFT)).astype(np.int32)


class SemanticRasterizer:
    """l5kit's ``SemanticRasterizer`` over a `SemanticMap`: ``renderer(raster_from_world, (h, w), tl_faces)``.

    Returns (3, h, w) float32 RGB in [0, 1]. ``tl_faces`` is the current frame's ``traffic_light_faces`` rows; a
    face is active when its ``traffic_light_face_status[0]`` (ACTIVE) exceeds 0.5 (l5kit
    ``filter_tl_faces_by_status``). A lane controlled by several active faces takes the colour of the last one in
    sorted id order. ``pixel_size`` (metres per pixel) sets the element-selection radius.
    """

    uses_tl_faces = True

    def __init__(self, semantic_map: SemanticMap, pixel_size: float = 0.5):
        self.map = semantic_map
        self.pixel_size = float(pixel_size)
        self._image: np.ndarray | None = None

    def __call__(self, raster_from_world: np.ndarray, shape: tuple[int, int], tl_faces=None) -> np.ndarray:
        height, width = shape
        if self._image is None or self._image.shape[:2] != (height, width):
            self._image = np.empty((height, width, 3), dtype=np.uint8)
        image = self._image
        image.fill(255)
        centre = (np.linalg.inv(raster_from_world) @ np.array([width / 2, height / 2, 1.0]))[:2]
        radius = float(np.linalg.norm(np.array([width, height]) * self.pixel_size)) / 2
        active = set()
        if tl_faces is not None and len(tl_faces):
            active = set(tl_faces["face_id"][tl_faces["traffic_light_face_status"][:, 0] > 0.5].tolist())
        lanes = _in_bounds(centre, self.map.lane_bounds, radius)
        if len(lanes):
            boundaries = np.concatenate([self.map.lanes_left[lanes], self.map.lanes_right[lanes, ::-1]], axis=1)
            pixels = _subpixel(boundaries.reshape(-1, 2) @ raster_from_world[:2, :2].T + raster_from_world[:2, 2])
            pixels = pixels.reshape(len(lanes), 2 * INTERPOLATION_POINTS, 2)
            for polygon in pixels:
                cv2.fillPoly(image, [polygon], COLORS["ROAD"], lineType=cv2.LINE_AA, shift=_CV2_SHIFT)
            kinds: dict[str, list[np.ndarray]] = {}
            for lane, polygon in zip(lanes, pixels):
                kind = "LANE_NOTL"
                for face in sorted(self.map.lane_controls[lane] & active):
                    kind = self.map.face_colours.get(face, kind)
                kinds.setdefault(kind, []).extend(np.split(polygon, 2))
            for kind, lines in kinds.items():
                cv2.polylines(image, lines, False, COLORS[kind], lineType=cv2.LINE_AA, shift=_CV2_SHIFT)
        crosswalks = [
            _subpixel(self.map.crosswalks[i] @ raster_from_world[:2, :2].T + raster_from_world[:2, 2])
            for i in _in_bounds(centre, self.map.crosswalk_bounds, radius)
        ]
        if crosswalks:
            cv2.polylines(image, crosswalks, True, COLORS["CROSSWALK"], lineType=cv2.LINE_AA, shift=_CV2_SHIFT)
        return image.transpose(2, 0, 1).astype(np.float32) / 255.0


def _in_bounds(centre: np.ndarray, bounds: np.ndarray, half_extent: float) -> np.ndarray:
    """Indices of boxes that meet the square of half side ``half_extent`` at ``centre`` (l5kit ``indices_in_bounds``)."""
    if not len(bounds):
        return np.zeros(0, dtype=np.int64)
    inside = (centre > bounds[:, 0] - half_extent).all(axis=1) & (centre < bounds[:, 1] + half_extent).all(axis=1)
    return np.flatnonzero(inside)
