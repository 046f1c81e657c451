"""Level 5 semantic map: decoding road_network.proto MapFragments, the world frame of meta.json, l5kit's colours.

Generated maps put every element's geo-frame at ORIGIN and use ``world_to_ecef_at(*ORIGIN)`` as the world frame,
so the coordinates written are world metres. Raster geometry is the package default (224 px, 0.5 m/px, ego at
pixel (56, 112), facing right), as l5kit's ``RenderContext`` with ``set_origin_to_bottom=True``.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_l5 import write_zarr

from peft_motion.data.l5 import TL_FACE_DTYPE, L5RasterDataset, raster_from_world
from peft_motion.data.l5_map import (
    COLORS,
    MapFrameError,
    SemanticRasterizer,
    load_semantic_map,
    world_to_ecef_at,
    write_semantic_map,
)


ORIGIN = (37.43, -122.15)
LANE = (np.array([[-20.0, 2.0], [30.0, 2.0], [80.0, 2.0]]), np.array([[-20.0, -2.0], [80.0, -2.0]]), ["face-1"])
CROSSWALK = np.array([[20.0, -6.0], [24.0, -6.0], [24.0, 6.0], [20.0, 6.0]])


@pytest.fixture
def lane_map(tmp_path):
    path = write_semantic_map(tmp_path / "semantic_map.pb", ORIGIN, lanes=[LANE], crosswalks=[CROSSWALK],
                              faces={"face-1": "GREEN", "face-2": "RED"})  # fmt: skip
    return load_semantic_map(path, world_to_ecef_at(*ORIGIN))


def _faces(*active_ids, inactive=()):
    faces = np.zeros(len(active_ids) + len(inactive), dtype=TL_FACE_DTYPE)
    faces["face_id"] = list(active_ids) + list(inactive)
    faces["traffic_light_face_status"][: len(active_ids), 0] = 1.0  # ACTIVE
    faces["traffic_light_face_status"][len(active_ids) :, 1] = 1.0  # INACTIVE
    return faces


def _render(semantic_map, tl_faces=None, yaw=0.0):
    to_raster = raster_from_world(np.zeros(2), yaw)
    return SemanticRasterizer(semantic_map)(to_raster, (224, 224), tl_faces=tl_faces)


def _rgb(image, col, row):
    return np.round(image[:, row, col] * 255).astype(int)


def test_generated_map_round_trips_to_world_metres(lane_map):
    assert lane_map.lane_ids == ["lane0"]
    np.testing.assert_allclose(lane_map.lane_polygons[0][[0, 2]], LANE[0][[0, 2]], atol=1e-6)
    assert lane_map.lanes_left.shape == (1, 20, 2)  # l5kit INTERPOLATION_POINTS, INTER_ENSURE_LEN
    np.testing.assert_allclose(lane_map.lanes_right[0, [0, -1]], LANE[1], atol=1e-6)
    np.testing.assert_allclose(np.diff(lane_map.lanes_left[0, :, 0]), 100.0 / 19, atol=1e-6)
    np.testing.assert_allclose(lane_map.crosswalks[0], CROSSWALK, atol=1e-6)
    assert lane_map.face_colours == {"face-1": "GREEN", "face-2": "RED"}
    assert lane_map.lane_controls == [frozenset({"face-1"})]
    np.testing.assert_allclose(lane_map.lane_bounds[0], [[-20.0, -2.0], [80.0, 2.0]], atol=1e-6)


def test_lane_map_draws_where_it_should(lane_map):
    image = _render(lane_map)
    assert image.shape == (3, 224, 224) and image.dtype == np.float32
    # lane surface between y = -2 and 2 m: rows 108..116 around the ego's row 112, ahead of the ego (col 56)
    assert _rgb(image, 100, 112).tolist() == list(COLORS["ROAD"])
    assert _rgb(image, 20, 112).tolist() == list(COLORS["ROAD"])  # 18 m behind: still on the lane
    # outside the lane: white (l5kit's background)
    assert _rgb(image, 100, 96).tolist() == [255, 255, 255]  # y = 8 m, beyond the crosswalk too
    assert _rgb(image, 100, 128).tolist() == [255, 255, 255]
    # the left boundary (y = +2 m) is the row 4 px above the ego, drawn in the no-traffic-light lane colour
    line = _rgb(image, 100, 108)
    assert abs(line - np.array(COLORS["LANE_NOTL"])).max() < 60, line
    # the crosswalk's near edge at x = 20 m is column 56 + 40 = 96, outside the lane (y = 5 m: row 102)
    edge = _rgb(image, 96, 102)
    assert abs(edge - np.array(COLORS["CROSSWALK"])).max() < 60, edge
    assert _rgb(image, 92, 102).tolist() == [255, 255, 255]


def test_rotated_ego_sees_the_lane_vertical(lane_map):
    image = _render(lane_map, yaw=np.pi / 2)  # the ego faces world +y: the lane along world x crosses the raster
    assert _rgb(image, 56, 150).tolist() == list(COLORS["ROAD"])  # world (19, 0): 19 m to the ego's right
    assert _rgb(image, 100, 112).tolist() == [255, 255, 255]


def test_active_traffic_light_face_colours_its_lane(lane_map):
    green = _rgb(_render(lane_map, _faces("face-1")), 100, 108)
    assert green[1] > 200 and green[0] < 60 and green[2] < 60, green
    # inactive, or an active face that does not control the lane: the default colour
    for faces in (_faces(inactive=["face-1"]), _faces("face-2")):
        default = _rgb(_render(lane_map, faces), 100, 108)
        assert abs(default - np.array(COLORS["LANE_NOTL"])).max() < 60, default


def test_map_of_another_world_frame_is_refused(tmp_path):
    path = write_semantic_map(tmp_path / "semantic_map.pb", ORIGIN, lanes=[LANE])
    with pytest.raises(MapFrameError, match=r"semantic_map.pb: element 'lane0' lies 1.. km from the origin"):
        load_semantic_map(path, world_to_ecef_at(ORIGIN[0] + 1.0, ORIGIN[1]))  # 111 km away
    with pytest.raises(MapFrameError, match="meta.json"):
        load_semantic_map(path, np.eye(4))  # the fixture recipe's identity world_to_ecef: the map is in space


def test_bad_files_name_themselves(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.pb"):
        load_semantic_map(tmp_path / "missing.pb", np.eye(4))
    garbage = tmp_path / "garbage.pb"
    garbage.write_bytes(b"\x12\xff\xff")
    with pytest.raises(ValueError, match="garbage.pb: not a road_network.proto MapFragment"):
        load_semantic_map(garbage, np.eye(4))
    no_boundary = write_semantic_map(tmp_path / "lane.pb", ORIGIN, lanes=[(LANE[0], np.zeros((0, 2)))])
    with pytest.raises(ValueError, match=r"lane.pb: lane 'lane0' has boundaries of 3 and 0 vertices"):
        load_semantic_map(no_boundary, world_to_ecef_at(*ORIGIN))
    meta = tmp_path / "meta.json"
    meta.write_text('{"ecef_to_aerial": []}')
    with pytest.raises(ValueError, match="meta.json: cannot read 'world_to_ecef'"):
        load_semantic_map(garbage, meta)


def test_on_road_is_inside_a_lane_polygon(lane_map):
    assert lane_map.on_road(np.array([[0.0, 0.0], [79.0, 1.9], [0.0, 2.5], [81.0, 0.0]])).tolist() == [
        True,
        True,
        False,
        False,
    ]


def test_dataset_semantic_channels_are_the_rasterizers(tmp_path, lane_map):
    xy = np.stack([np.arange(20.0), np.zeros(20)], axis=1)
    zarr_path = write_zarr(tmp_path / "drive.zarr", xy, np.zeros(20), [20])
    rasterizer = SemanticRasterizer(lane_map)
    item = L5RasterDataset(zarr_path, semantic_renderer=rasterizer)[5]
    to_raster = raster_from_world(np.array([5.0, 0.0]), 0.0)
    np.testing.assert_array_equal(item["image"][2:].numpy(), rasterizer(to_raster, (224, 224), tl_faces=_faces()))
    assert item["image"][2:, 112, 100].tolist() == pytest.approx([c / 255 for c in COLORS["ROAD"]])


@pytest.mark.real_data
def test_l5kit_mock_map_decodes_and_its_missing_geo_frame_is_refused(data_root):
    folder = data_root / "l5"
    if not (folder / "semantic_map.pb").is_file():
        pytest.skip(f"l5kit's test semantic_map.pb not found in {folder} (set PEFT_MOTION_DATA_ROOT)")
    # the 40-byte mock: one lane, boundary deltas x (1, 2, 3) cm, y (10, 10, 10) / (30, 30, 30) cm, no geo_frame
    raw = load_semantic_map(folder / "semantic_map.pb", world_to_ecef_at(0.0, 0.0), check_frame=False)
    np.testing.assert_allclose(raw.lane_polygons[0][:3], [[0.01, 0.1], [0.03, 0.2], [0.06, 0.3]], atol=1e-6)
    np.testing.assert_allclose(raw.lane_polygons[0][3:], [[0.06, 0.9], [0.03, 0.6], [0.01, 0.3]], atol=1e-6)
    with pytest.raises(MapFrameError, match="semantic_map.pb: element '#0'"):
        load_semantic_map(folder / "semantic_map.pb", folder / "meta.json")
