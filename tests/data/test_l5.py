"""Level 5 zarr reader, route split and BEV rasters: on generated zarrs (always) and the real single scene."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import zarr

from peft_motion.data.l5 import (
    AGENT_DTYPE,
    EGO_EXTENT,
    FRAME_DTYPE,
    SCENE_DTYPE,
    TL_FACE_DTYPE,
    L5RasterDataset,
    open_zarr,
    scene_route_labels,
)


EGO_PIXEL = (56.0, 112.0)  # (0.25 * 224, 224 - 0.5 * 224): l5kit's ego centre with set_origin_to_bottom
PIXELS_PER_METRE = 2.0


def _rotation(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def write_zarr(path, ego_xy, ego_yaw, scene_lengths, agents_per_frame=(), skip=()):
    """A format-2 zarr: ``ego_xy`` (F, 2) and ``ego_yaw`` (F,) per frame, ``agents_per_frame[f]`` a list of
    (x, y, yaw, length, width, car_probability) tuples; arrays named in ``skip`` are left out."""
    num_frames = len(ego_xy)
    bounds = np.r_[0, np.cumsum(scene_lengths)]
    scenes = np.zeros(len(scene_lengths), dtype=SCENE_DTYPE)
    scenes["frame_index_interval"] = np.stack([bounds[:-1], bounds[1:]], axis=1)
    scenes["host"] = "host-test"
    per_frame = [list(agents_per_frame[f]) if f < len(agents_per_frame) else [] for f in range(num_frames)]
    counts = np.array([len(a) for a in per_frame])
    agent_bounds = np.r_[0, np.cumsum(counts)]
    frames = np.zeros(num_frames, dtype=FRAME_DTYPE)
    frames["timestamp"] = np.arange(num_frames) * 100_000_000
    frames["agent_index_interval"] = np.stack([agent_bounds[:-1], agent_bounds[1:]], axis=1)
    frames["ego_translation"][:, :2] = ego_xy
    frames["ego_rotation"] = np.stack([_rotation(y) for y in ego_yaw])
    agents = np.zeros(int(counts.sum()), dtype=AGENT_DTYPE)
    rows = [a for frame_agents in per_frame for a in frame_agents]
    for i, (x, y, yaw, length, width, car) in enumerate(rows):
        agents[i]["centroid"] = (x, y)
        agents[i]["yaw"] = yaw
        agents[i]["extent"] = (length, width, 1.5)
        agents[i]["track_id"] = i + 1
        agents[i]["label_probabilities"][3] = car
        agents[i]["label_probabilities"][1] = 1.0 - car
    group = zarr.open_group(str(path), mode="w")
    group.attrs["format_version"] = 2
    for name, array in {
        "scenes": scenes,
        "frames": frames,
        "agents": agents,
        "traffic_light_faces": np.zeros(0, dtype=TL_FACE_DTYPE),
    }.items():
        if name not in skip:
            group.create_dataset(name, data=array, chunks=(max(len(array), 1),))
    return path


def _dataset(path, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return L5RasterDataset(path, **kwargs)


def _centre_of_mass(channel: np.ndarray) -> np.ndarray:
    rows, cols = np.nonzero(channel)
    weights = channel[rows, cols]
    return np.array([np.average(cols, weights=weights), np.average(rows, weights=weights)])


@pytest.fixture
def straight_drive(tmp_path):
    """Ego driving along +45° at 10 m/s for 30 frames; one car 10 m ahead and 5 m to the ego's left at frame 5."""
    yaw = np.pi / 4
    t = np.arange(30) * 0.1
    ego = np.stack([100 + 10 * t * np.cos(yaw), -2000 + 10 * t * np.sin(yaw)], axis=1)
    offset = _rotation(yaw)[:2, :2] @ np.array([10.0, 5.0])
    agents = [[] for _ in range(30)]
    agents[5] = [(*(ego[5] + offset), yaw + np.pi / 2, 4.0, 2.0, 0.9), (*(ego[5] - offset), 0.0, 4.0, 2.0, 0.2)]
    agents[4] = [(*(ego[4] + offset), yaw, 4.0, 2.0, 0.9)]
    return write_zarr(tmp_path / "drive.zarr", ego, np.full(30, yaw), [30], agents)


def test_ego_box_centred_at_documented_pixel_and_oriented_along_x(straight_drive):
    item = _dataset(straight_drive, semantic=False)[5]
    ego = item["image"][1].numpy()
    np.testing.assert_allclose(_centre_of_mass(ego), EGO_PIXEL, atol=0.6)
    rows, cols = np.nonzero(ego > 0.5)
    assert abs((cols.max() - cols.min() + 1) - EGO_EXTENT[0] * PIXELS_PER_METRE) <= 1.5
    assert abs((rows.max() - rows.min() + 1) - EGO_EXTENT[1] * PIXELS_PER_METRE) <= 1.5


def test_agent_ahead_and_left_is_drawn_right_of_and_above_the_ego(straight_drive):
    item = _dataset(straight_drive, semantic=False)[5]
    agents = item["image"][0].numpy()
    expected = np.array([EGO_PIXEL[0] + 10 * PIXELS_PER_METRE, EGO_PIXEL[1] - 5 * PIXELS_PER_METRE])
    np.testing.assert_allclose(_centre_of_mass(agents), expected, atol=0.6)
    rows, cols = np.nonzero(agents > 0.5)  # rotated by +90° relative to the ego: 4 m long along the image's y
    assert (rows.max() - rows.min() + 1) > (cols.max() - cols.min() + 1)


def test_low_probability_agents_are_filtered(straight_drive):
    agents = _dataset(straight_drive, semantic=False)[5]["image"][0].numpy()
    mirror = np.array([EGO_PIXEL[0] - 10 * PIXELS_PER_METRE, EGO_PIXEL[1] + 5 * PIXELS_PER_METRE]).astype(int)
    assert agents[mirror[1] - 3 : mirror[1] + 4, mirror[0] - 3 : mirror[0] + 4].max() == 0
    drawn = _dataset(straight_drive, semantic=False, filter_agents_threshold=0.1)[5]["image"][0].numpy()
    assert drawn[mirror[1] - 3 : mirror[1] + 4, mirror[0] - 3 : mirror[0] + 4].max() == 1


def test_history_channels_hold_past_frames_in_the_current_ego_frame(straight_drive):
    dataset = _dataset(straight_drive, history_num_frames=2, semantic=False)
    image = dataset[5]["image"].numpy()
    assert image.shape == (6, 224, 224)
    # agents: t has the car, t-1 has it 1 m further back (the ego moved 1 m), t-2 has none
    np.testing.assert_allclose(
        _centre_of_mass(image[1]), _centre_of_mass(image[0]) - [1.0 * PIXELS_PER_METRE, 0.0], atol=0.6
    )
    assert image[2].max() == 0
    # ego: t-k is k metres behind
    for k in range(3):
        np.testing.assert_allclose(_centre_of_mass(image[3 + k]), [EGO_PIXEL[0] - 2 * k, EGO_PIXEL[1]], atol=0.6)
    # at the scene's first frame the past ego channels stay empty
    first = dataset[0]["image"].numpy()
    assert first[3].max() == 1 and first[4].max() == 0 and first[5].max() == 0


def test_targets_are_the_future_ego_path_in_the_ego_frame(straight_drive):
    item = _dataset(straight_drive, semantic=False)[3]
    np.testing.assert_allclose(
        item["target_positions"].numpy(), np.stack([np.arange(1, 13), np.zeros(12)], 1), atol=1e-4
    )
    np.testing.assert_allclose(item["target_yaws"].numpy(), 0.0, atol=1e-6)
    assert item["target_availabilities"].tolist() == [1.0] * 12


def test_availabilities_end_with_the_scene(straight_drive):
    item = _dataset(straight_drive, semantic=False)[25]
    assert item["target_availabilities"].tolist() == [1.0] * 4 + [0.0] * 8
    assert item["target_positions"][4:].abs().max() == 0


def test_route_labels_follow_the_minimum_ego_y(tmp_path):
    ego = np.stack([np.zeros(20), np.r_[np.linspace(-1300, -1340, 10), np.linspace(-1345, -1360, 10)]], axis=1)
    path = write_zarr(tmp_path / "routes.zarr", ego, np.zeros(20), [10, 10])
    assert scene_route_labels(path).tolist() == ["upper", "lower"]
    assert scene_route_labels(path, y_threshold=-1320).tolist() == ["lower", "lower"]
    lower = _dataset(path, route="lower", semantic=False)
    assert lower.scene_index.tolist() == [1] * 10 and lower.frame_index.tolist() == list(range(10, 20))


def test_ratio_keeps_a_contiguous_block_then_step_subsamples(tmp_path):
    path = write_zarr(tmp_path / "ratio.zarr", np.zeros((40, 2)), np.zeros(40), [20, 20])
    dataset = _dataset(path, ratio=0.5, step=5, semantic=False)
    assert dataset.frame_index.tolist() == [0, 5, 10, 15]


def test_missing_array_is_a_clear_error(tmp_path):
    path = write_zarr(tmp_path / "broken.zarr", np.zeros((3, 2)), np.zeros(3), [3], skip=("agents",))
    with pytest.raises(ValueError, match=r"broken\.zarr.*missing zarr array\(s\) \['agents'\]"):
        open_zarr(path)
    with pytest.raises(FileNotFoundError, match="nowhere.zarr"):
        open_zarr(tmp_path / "nowhere.zarr")


def test_semantic_channels_are_zeros_with_a_warning_unless_a_renderer_is_given(straight_drive):
    with pytest.warns(UserWarning, match="semantic channels are zeros"):
        dataset = L5RasterDataset(straight_drive)
    image = dataset[5]["image"]
    assert image.shape == (5, 224, 224) and image[2:].abs().max() == 0

    def renderer(raster_from_world, size):
        return np.full((3, *size), 0.5, dtype=np.float32)

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        painted = L5RasterDataset(straight_drive, semantic_renderer=renderer)[5]["image"]
    assert painted[2:].min() == 0.5


@pytest.fixture
def real_zarr(data_root):
    path = data_root / "l5" / "single_scene.zarr"
    if not path.is_dir():
        pytest.skip(f"real Level 5 sample not found at {path} (set PEFT_MOTION_DATA_ROOT)")
    return path


@pytest.mark.real_data
@pytest.mark.parametrize(("history", "semantic", "channels"), [(0, True, 5), (10, True, 25), (10, False, 22)])
def test_real_scene_rasters_have_documented_shape(real_zarr, history, semantic, channels):
    dataset = _dataset(real_zarr, history_num_frames=history, semantic=semantic)
    assert len(dataset) == 248
    item = dataset[120]
    assert item["image"].shape == (channels, 224, 224) and item["image"].dtype.is_floating_point
    assert item["target_positions"].shape == (12, 2) and item["target_yaws"].shape == (12, 1)
    assert item["target_availabilities"].shape == (12,)
    boxes = 2 * (history + 1)
    np.testing.assert_allclose(_centre_of_mass(item["image"][boxes // 2].numpy()), EGO_PIXEL, atol=0.6)
    assert item["image"][0].sum() > 0  # the real scene has agents around the ego


@pytest.mark.real_data
def test_real_targets_match_the_ego_world_trajectory(real_zarr):
    frames = zarr.open_group(str(real_zarr), mode="r")["frames"][:]
    xy = frames["ego_translation"][:, :2]
    heading = np.arctan2(frames["ego_rotation"][:, 1, 0], frames["ego_rotation"][:, 0, 0])
    dataset = _dataset(real_zarr, semantic=False)
    for index in (0, 100, 240):
        item = dataset[index]
        future = np.arange(index + 1, min(index + 13, len(frames)))
        # independent: complex rotation of the world displacement by -heading
        relative = ((xy[future, 0] - xy[index, 0]) + 1j * (xy[future, 1] - xy[index, 1])) * np.exp(
            -1j * heading[index]
        )
        available = len(future)
        np.testing.assert_allclose(item["target_positions"][:available, 0].numpy(), relative.real, atol=1e-3)
        np.testing.assert_allclose(item["target_positions"][:available, 1].numpy(), relative.imag, atol=1e-3)
        yaw = np.angle(np.exp(1j * (heading[future] - heading[index])))
        np.testing.assert_allclose(item["target_yaws"][:available, 0].numpy(), yaw, atol=1e-5)
        assert item["target_availabilities"].sum() == available


@pytest.mark.real_data
def test_real_scene_is_on_the_upper_route(real_zarr):
    frames = zarr.open_group(str(real_zarr), mode="r")["frames"][:]
    expected = "lower" if frames["ego_translation"][:, 1].min() < -1350 else "upper"
    assert scene_route_labels(real_zarr).tolist() == [expected]
