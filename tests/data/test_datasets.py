"""Torch dataset, collator and sampler: the batch contract, heatmaps, padding, crops, augmentation."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from peft_motion.data.datasets import BATCH_KEYS, SceneGroupedBatchSampler, TrajectoryCollator, TrajectoryDataset
from peft_motion.data.scenes import SceneMap, SceneMaps
from peft_motion.data.sdd import load_windows


@pytest.fixture
def world(sdd_world):
    windows = load_windows(sdd_world, cache_dir=None)
    return windows, SceneMaps.sdd(sdd_world, windows.scene_id)


def test_samples_are_in_model_pixels_with_pixel_scale_back_to_original(world):
    windows, maps = world
    dataset = TrajectoryDataset(windows, maps, indices=[4, 2])
    sample = dataset[1]
    assert sample["sample_id"] == 2
    torch.testing.assert_close(sample["observed"], torch.from_numpy(windows.xy[2, :8] * 0.25))
    torch.testing.assert_close(sample["future"], torch.from_numpy(windows.xy[2, 8:] * 0.25))
    assert sample["pixel_scale"] == 4.0
    assert sample["scene"] is maps[windows.scene_id[2]].tensor


def test_collator_builds_exactly_the_documented_batch(world):
    windows, maps = world
    dataset = TrajectoryDataset(windows, maps)
    batch = dataset.collate_fn([dataset[i] for i in range(5)])
    assert tuple(batch) == BATCH_KEYS
    height, width = batch["scene"].shape[-2:]
    assert height % 32 == 0 and width % 32 == 0
    expected = {
        "scene": ((5, 6, height, width), torch.float32),
        "observed_maps": ((5, 8, height, width), torch.float32),
        "observed": ((5, 8, 2), torch.float32),
        "future": ((5, 12, 2), torch.float32),
        "pixel_scale": ((5,), torch.float32),
        "sample_id": ((5,), torch.int64),
    }
    assert {k: (tuple(v.shape), v.dtype) for k, v in batch.items()} == expected


def test_observed_maps_are_the_authors_distance_maps(world):
    windows, maps = world
    dataset = TrajectoryDataset(windows, maps)
    batch = dataset.collate_fn([dataset[0], dataset[7]])
    size = int(4200 * 0.25)
    half_diagonal = np.hypot(size // 2, size // 2)  # the template's largest distance (its corner)
    height, width = batch["scene"].shape[-2:]
    rows, cols = np.mgrid[:height, :width]
    for b in range(2):
        for t in (0, 7):
            px, py = np.round(batch["observed"][b, t].numpy()).astype(int)
            expected = np.hypot(cols - px, rows - py) / half_diagonal * 2
            np.testing.assert_allclose(batch["observed_maps"][b, t].numpy(), expected, atol=1e-5)
            assert batch["observed_maps"][b, t, py, px] == 0


def test_scenes_of_different_sizes_are_zero_padded_bottom_right():
    small, large = torch.ones(6, 32, 64), torch.full((6, 96, 32), 2.0)
    samples = [
        {"scene": s, "observed": torch.zeros(3, 2), "future": torch.zeros(2, 2), "pixel_scale": 4.0}
        | {"sample_id": i, "resize_factor": 0.25}
        for i, s in enumerate((small, large))
    ]
    batch = TrajectoryCollator(template_size=256)(samples)
    assert tuple(batch["scene"].shape) == (2, 6, 96, 64)
    assert batch["scene"][0, :, :32, :64].eq(1).all() and batch["scene"][0, :, 32:].eq(0).all()
    assert batch["scene"][1, :, :, :32].eq(2).all() and batch["scene"][1, :, :, 32:].eq(0).all()
    assert tuple(batch["observed_maps"].shape) == (2, 3, 96, 64)


def test_crop_mode_centres_the_last_observed_position(world):
    windows, maps = world
    dataset = TrajectoryDataset(windows, maps, crop_size=64)
    whole = TrajectoryDataset(windows, maps)
    for index in (0, 3, 11):
        cropped, full = dataset[index], whole[index]
        assert tuple(cropped["scene"].shape) == (6, 64, 64)
        origin = torch.round(full["observed"][-1]) - 32
        torch.testing.assert_close(cropped["observed"], full["observed"] - origin)
        torch.testing.assert_close(cropped["future"], full["future"] - origin)
        x, y = torch.round(cropped["observed"][-1]).long().tolist()
        assert (x, y) == (32, 32)
        fx, fy = torch.round(full["observed"][-1]).long().tolist()
        torch.testing.assert_close(cropped["scene"][:, y, x], full["scene"][:, fy, fx])
    batch = dataset.collate_fn([dataset[i] for i in range(4)])
    assert tuple(batch["observed_maps"].shape) == (4, 8, 64, 64)


@pytest.mark.parametrize("crop_size", [None, 64], ids=["whole-scene", "crop"])
def test_augmentation_gives_eight_views_each_on_its_own_scene(world, crop_size):
    windows, maps = world
    # two scenes whose class layouts differ: each augmented sample must still see its own scene's classes
    ids = [int(np.flatnonzero(windows.scene_id == s)[0]) for s in ("alpha_0", "beta_1")]
    maps._maps["beta_1"] = SceneMap(torch.flip(maps["beta_1"].tensor, dims=(0,)), 0.25, (300, 420))
    plain = TrajectoryDataset(windows, maps, indices=ids, crop_size=crop_size)
    augmented = TrajectoryDataset(windows, maps, indices=ids, augment=True, crop_size=crop_size)
    assert len(augmented) == 16
    for i, window_id in enumerate(ids):
        base = plain[i]
        bx, by = torch.round(base["future"][-1]).long().tolist()
        for t in range(8):
            sample = augmented[8 * i + t]
            assert sample["sample_id"] == window_id
            x, y = torch.round(sample["future"][-1]).long().tolist()
            torch.testing.assert_close(sample["scene"][:, y, x], base["scene"][:, by, bx])
            step = (sample["future"][1:] - sample["future"][:-1]).norm(dim=-1)
            torch.testing.assert_close(step, (base["future"][1:] - base["future"][:-1]).norm(dim=-1))
    assert len(set(augmented.group_ids.tolist())) == 16


def test_scene_grouped_batches_stay_in_one_scene_and_cover_every_sample(world):
    windows, maps = world
    dataset = TrajectoryDataset(windows, maps)
    sampler = SceneGroupedBatchSampler(dataset.group_ids, batch_size=4, shuffle=True, seed=0)
    batches = list(sampler)
    assert len(batches) == len(sampler)
    assert sorted(i for b in batches for i in b) == list(range(len(dataset)))
    assert all(len({windows.scene_id[i] for i in b}) == 1 and len(b) <= 4 for b in batches)
    assert list(SceneGroupedBatchSampler(dataset.group_ids, 4, shuffle=True, seed=0)) == batches
    sampler.set_epoch(1)
    assert list(sampler) != batches
    ordered = list(SceneGroupedBatchSampler(dataset.group_ids, 4))
    assert [i for b in ordered for i in b] == list(range(len(dataset)))  # windows are sorted by scene
    dropped = SceneGroupedBatchSampler(dataset.group_ids, 4, drop_last=True)
    assert all(len(b) == 4 for b in dropped) and len(list(dropped)) == len(dropped)


def test_a_data_loader_runs_whole_scene_batches_end_to_end(world):
    windows, maps = world
    dataset = TrajectoryDataset(windows, maps)
    loader = DataLoader(
        dataset, batch_sampler=SceneGroupedBatchSampler(dataset.group_ids, 8), collate_fn=dataset.collate_fn
    )
    seen = torch.cat([batch["sample_id"] for batch in loader])
    np.testing.assert_array_equal(seen.numpy(), np.arange(len(dataset)))


def test_bad_dataset_arguments_are_clear_errors(world):
    windows, maps = world
    with pytest.raises(KeyError, match="No scene map for scene"):
        TrajectoryDataset(windows, {"alpha_0": maps["alpha_0"]})
    with pytest.raises(IndexError, match="indices must lie in"):
        TrajectoryDataset(windows, maps, indices=[len(windows)])
    with pytest.raises(IndexError, match="out of range"):
        TrajectoryDataset(windows, maps, indices=[0])[1]


@pytest.mark.real_data
def test_real_sdd_batches_put_every_observed_point_on_the_scene(real_sdd_root):
    windows = load_windows(real_sdd_root, scenes=["deathCircle_2", "quad_0"], cache_dir=None)
    dataset = TrajectoryDataset(windows, SceneMaps.sdd(real_sdd_root, windows.scene_id))
    batch = dataset.collate_fn([dataset[i] for i in range(0, len(dataset), 5)])
    height, width = batch["scene"].shape[-2:]
    points = torch.cat([batch["observed"], batch["future"]], dim=1).round().long()
    assert (points >= 0).all() and (points[..., 0] < width).all() and (points[..., 1] < height).all()
    rows = torch.arange(len(points))[:, None]
    classes = batch["scene"][rows, :, points[..., 1], points[..., 0]]  # (B, T, C)
    torch.testing.assert_close(classes.sum(-1), torch.ones(classes.shape[:2]))  # inside the mask, one class each
    assert batch["observed_maps"][rows, torch.arange(8), points[:, :8, 1], points[:, :8, 0]].abs().max() == 0
