"""Closed-loop unroll, metrics and validators (l5kit's ClosedLoopSimulator / ClosedLoopEvaluator semantics).

Generated scenes: the logged ego drives along world +x at SPEED metres per frame (yaw 0); test planners read the
batch (``target_positions`` is the logged future seen from the simulated pose) or predict fixed motions.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
from test_l5 import write_zarr
from test_l5_map import ORIGIN

from peft_motion.data.l5 import EGO_EXTENT, L5RasterDataset
from peft_motion.data.l5_map import SemanticRasterizer, load_semantic_map, world_to_ecef_at, write_semantic_map
from peft_motion.training.datasets.closed_loop import closed_loop_unroll, detect_collision
from peft_motion.training.datasets.closed_loop_metrics import aggregate_closed_loop, closed_loop_table, scene_metrics


SPEED = 1.0
EGO_PIXEL = (56, 112)


def _drive(path, lengths=(30,), agents=None, **raster):
    total = sum(lengths)
    starts = np.repeat(np.r_[0, np.cumsum(lengths)[:-1]], lengths)
    xy = np.stack([(np.arange(total) - starts) * SPEED, np.repeat(np.arange(len(lengths)) * 100.0, lengths)], 1)
    zarr_path = write_zarr(path, xy, np.zeros(total), list(lengths), agents_per_frame=agents or ())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return L5RasterDataset(zarr_path, **raster)


def replay(batch):
    return batch["target_positions"], batch["target_yaws"]


def stand_still(batch):
    count = len(batch["image"])
    return torch.zeros(count, 12, 2), torch.zeros(count, 12, 1)


def _constant(move, turn=0.0):
    def planner(batch):
        count = len(batch["image"])
        return torch.tensor(move).expand(count, 12, 2), torch.full((count, 12, 1), turn)

    return planner


def test_replaying_the_log_gives_zero_displacement_and_no_collision(tmp_path):
    rasters = _drive(tmp_path / "two.zarr", lengths=(30, 22))
    rollouts = closed_loop_unroll(replay, rasters, batch_size=2)
    assert [(r.scene_index, r.steps) for r in rollouts] == [(0, 29), (1, 21)]  # to each scene's last frame
    for rollout in rollouts:
        np.testing.assert_allclose(rollout.simulated_xy, rollout.logged_xy, atol=1e-5)
        row = scene_metrics(rollout)
        assert row["ade"] == pytest.approx(0, abs=1e-5) and row["fde"] == pytest.approx(0, abs=1e-5)
        assert row["max_distance_ref_trajectory"] == pytest.approx(0, abs=1e-5)
        assert (row["collision_front"], row["collision_rear"], row["collision_side"], row["failed"]) == (0, 0, 0, [])
    summary = aggregate_closed_loop([scene_metrics(r) for r in rollouts])
    assert summary["scenes"] == 2 and summary["failed_scenes"] == 0 and "failed_off_road" not in summary


def test_standing_still_accumulates_the_logged_distance(tmp_path):
    rasters = _drive(tmp_path / "drive.zarr", lengths=(40,))
    (rollout,) = closed_loop_unroll(stand_still, rasters, start_frame=2, num_steps=35)
    assert rollout.steps == 35 and rollout.start_frame == 2
    np.testing.assert_allclose(rollout.simulated_xy, [[2.0, 0.0]] * 36, atol=1e-6)
    row = scene_metrics(rollout)
    assert row["fde"] == pytest.approx(35 * SPEED) and row["ade"] == pytest.approx(np.mean(np.arange(36)) * SPEED)
    # l5kit's thresholds: displacement 30 m fails; the ego stays on the reference trajectory (its start point)
    assert row["failed"] == ["displacement_error_l2"] and row["max_distance_ref_trajectory"] == pytest.approx(0)


def test_drifting_sideways_fails_the_reference_trajectory_validator(tmp_path):
    (rollout,) = closed_loop_unroll(_constant([SPEED, 0.25]), _drive(tmp_path / "drive.zarr"))
    row = scene_metrics(rollout)
    assert row["max_distance_ref_trajectory"] > 4.0 and "distance_ref_trajectory" in row["failed"]
    assert row["fde"] == pytest.approx(0.25 * 29, rel=1e-4)  # along x it keeps the logged pace


def test_predicted_yaw_turns_the_ego_and_its_next_move(tmp_path):
    (rollout,) = closed_loop_unroll(_constant([1.0, 0.0], turn=0.1), _drive(tmp_path / "drive.zarr"), num_steps=5)
    np.testing.assert_allclose(rollout.simulated_yaw, 0.1 * np.arange(6), atol=1e-6)
    np.testing.assert_allclose(rollout.simulated_xy[2] - rollout.simulated_xy[1], [np.cos(0.1), np.sin(0.1)], 1e-6)


def _agent_at(frame, x, y, yaw, length=4.0, width=1.8, total=30):
    return [[(x, y, yaw, length, width, 1.0)] if f == frame else [] for f in range(total)]


@pytest.mark.parametrize(
    ("agent", "expected"),
    [
        ((10.0 + 4.0, 0.0, np.pi), "collision_front"),  # head-on: 4 m ahead (half lengths 2.435 + 2)
        ((10.0 - 4.0, 0.0, 0.0), "collision_rear"),  # a rear-ender 4 m behind
        ((10.0, 1.3, 0.0, 2.0), "collision_side"),  # alongside on the left, overlapping 0.525 m
    ],
)
def test_generated_agents_collide_on_the_expected_side(tmp_path, agent, expected):
    rasters = _drive(tmp_path / "hit.zarr", agents=_agent_at(10, *agent))
    (rollout,) = closed_loop_unroll(replay, rasters)
    row = scene_metrics(rollout)
    counts = {name: row[name] for name in ("collision_front", "collision_rear", "collision_side")}
    assert counts == {name: int(name == expected) for name in counts}
    assert np.flatnonzero(rollout.collision >= 0).tolist() == [10] and row["failed"] == [expected]
    assert aggregate_closed_loop([row])[f"failed_{expected}"] == 1


def test_detect_collision_keeps_clear_boxes_apart():
    agents = np.zeros(1, dtype=[("centroid", "f8", 2), ("yaw", "f4"), ("extent", "f4", 3), ("track_id", "u8")])
    agents["extent"] = (4.0, 1.8, 1.5)
    agents["centroid"] = (EGO_EXTENT[0] / 2 + 2.0 + 0.05, 0.0)  # 5 cm gap ahead
    assert detect_collision((0.0, 0.0), 0.0, EGO_EXTENT, agents) is None
    agents["centroid"] = (0.0, EGO_EXTENT[0] / 2 + 0.5)  # rotated ego (yaw pi/2): now ahead and overlapping
    assert detect_collision((0.0, 0.0), np.pi / 2, EGO_EXTENT, agents) == (0, 0)


def test_step_zero_rasters_equal_the_open_loop_datasets(tmp_path):
    map_path = write_semantic_map(
        tmp_path / "map.pb",
        ORIGIN,
        lanes=[(np.array([[-20.0, 2.0], [80.0, 2.0]]), np.array([[-20.0, -2.0], [80.0, -2.0]]))],
    )
    renderer = SemanticRasterizer(load_semantic_map(map_path, world_to_ecef_at(*ORIGIN)))
    agents = [[(x + 8.0, 3.0, 0.0, 4.0, 1.8, 1.0)] for x in range(30)]
    rasters = _drive(tmp_path / "drive.zarr", agents=agents, history_num_frames=1, semantic_renderer=renderer)
    seen = []

    def recording(batch):
        seen.append(batch["image"].clone())
        return stand_still(batch)

    rollouts = closed_loop_unroll(recording, rasters, start_frame=3, num_steps=4)
    np.testing.assert_array_equal(seen[0][0].numpy(), rasters[3]["image"].numpy())
    assert seen[0][0][4:].std() > 0  # the semantic channels are drawn
    # later steps draw around the simulated (standing) ego: the agent driving on at the ego's pace stays put
    # in the open-loop raster but recedes 2 px per step in the closed-loop one
    cols = [np.nonzero(image[0, 0].numpy().max(axis=0) > 0.5)[0].mean() for image in seen]
    np.testing.assert_allclose(np.diff(cols), 2.0 * SPEED, atol=0.1)
    assert rasters[4]["image"][0].numpy().max(axis=0).nonzero()[0].mean() == pytest.approx(cols[0], abs=0.1)
    assert rollouts[0].on_road.all()  # the standing ego is on the lane


def test_bad_input_names_scene_and_frame(tmp_path):
    rasters = _drive(tmp_path / "drive.zarr", lengths=(10, 30))
    with pytest.raises(ValueError, match=r"scene 0 has 10 frames; start frame 9 leaves no step"):
        closed_loop_unroll(replay, rasters, start_frame=9)
    with pytest.raises(IndexError, match="scene 5 not in"):
        closed_loop_unroll(replay, rasters, scene_indices=[5])
    with pytest.raises(ValueError, match=r"repeat a scene \(\[1, 1\]\)"):
        closed_loop_unroll(replay, rasters, scene_indices=[1, 1])

    def nan_at_frame_3(batch):
        positions, yaws = replay(batch)
        return torch.where(batch["centroid"][:, :1, None] >= 3.0, torch.nan, positions), yaws

    first, second = closed_loop_unroll(nan_at_frame_3, rasters)
    assert first.steps == 3 and "scene 0, frame 3: the planner predicted a non-finite pose" in first.failure
    assert second.steps == 3 and "scene 1, frame 3" in second.failure
    assert scene_metrics(first)["failed"] == ["unroll"]
    assert aggregate_closed_loop([scene_metrics(first), scene_metrics(second)])["failed_unroll"] == 2
    flat = _drive(tmp_path / "flat.zarr", agents=_agent_at(7, 5.0, 5.0, 0.0, length=0.0, width=0.0))
    with pytest.raises(ValueError, match=r"flat.zarr: scene 0, frame 7 .* positive \(length, width\) expected"):
        closed_loop_unroll(replay, flat)


def test_planner_channels_must_match_the_rasterizer(tmp_path):
    from peft_motion.models.vit_l5 import ViTPlanner, ViTPlannerConfig

    rasters = _drive(tmp_path / "drive.zarr", lengths=(6,))
    with pytest.raises(ValueError, match=r"planner expects rasters of \(7, 224, 224\) .* draws \(5, 224, 224\)"):
        closed_loop_unroll(ViTPlanner(ViTPlannerConfig(in_channels=7)), rasters)
    planner = ViTPlanner(ViTPlannerConfig(in_channels=5)).train()
    (rollout,) = closed_loop_unroll(planner, rasters, num_steps=2)
    assert rollout.steps == 2 and np.isfinite(rollout.simulated_xy).all() and planner.training  # mode restored
    (bf16,) = closed_loop_unroll(planner, rasters, num_steps=2, precision="bf16")
    moved = np.linalg.norm(np.diff(rollout.simulated_xy, axis=0), axis=1)
    np.testing.assert_allclose(np.linalg.norm(np.diff(bf16.simulated_xy, axis=0), axis=1), moved, rtol=0.1, atol=0.05)
    assert not np.array_equal(bf16.simulated_xy, rollout.simulated_xy)  # the forward ran under the bf16 autocast
    table = closed_loop_table([scene_metrics(rollout)])
    assert table.splitlines()[0].startswith("| scene | steps | ADE (m) |") and len(table.splitlines()) == 3


@pytest.mark.real_data
def test_real_scene_replay_stays_on_the_log(data_root):
    path = data_root / "l5" / "single_scene.zarr"
    if not path.is_dir():
        pytest.skip(f"real Level 5 sample not found at {path} (set PEFT_MOTION_DATA_ROOT)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        rasters = L5RasterDataset(path)
    (rollout,) = closed_loop_unroll(replay, rasters, start_frame=100, num_steps=20)
    row = scene_metrics(rollout)
    assert rollout.steps == 20 and row["ade"] < 1e-3 and row["max_distance_ref_trajectory"] < 1e-3
