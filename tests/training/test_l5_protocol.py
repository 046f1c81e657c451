"""The few-shot protocol on Level 5 data: route split, the authors' subset rule, a tiny ViT benchmark, open-loop metrics."""

import os
from pathlib import Path

import numpy as np
import pytest
import torch
import zarr
from training_configs import load_with_data, write_config

from peft_motion.cli import main
from peft_motion.data.l5 import AGENT_DTYPE, FRAME_DTYPE, SCENE_DTYPE, TL_FACE_DTYPE
from peft_motion.training.benchmark.experiment import model_config
from peft_motion.training.benchmark.results import ResultsLog
from peft_motion.training.datasets.level5 import open_loop_errors
from peft_motion.training.datasets.windows import build_experiment_data
from peft_motion.training.schema.config import DATA_ROOT_ENV, ConfigError, load_experiment_config


SCENE_FRAMES = 20
UPPER_SCENES, LOWER_SCENES = 3, 6

TINY_L5 = """
name: tiny_l5
output_dir: {out}
show_progress: false
torch_threads: 1
data:
  dataset: l5
  root: {root}
  source: {{zarr: drive.zarr, route: upper, step: 2}}
  target: {{zarr: drive.zarr, route: lower, scenes: [0, 6], step: 2}}
  validation: {{zarr: drive.zarr, route: lower, scenes: [6, 7], step: 4}}
  test: {{zarr: drive.zarr, route: lower, scenes: [7, 9], step: 4}}
  raster: {{raster_size: [32, 32], pixel_size: 1.0, semantic: false}}
  source_split: [0.8, 0.2, 0.0]
model:
  type: vit_planner
  overrides: {{in_channels: 2, image_size: 32}}
pretrain:
  epochs: 1
  batch_size: 8
  learning_rate: 5.0e-4
  lr_schedule: one_cycle
adapt:
  epochs: 2
  batch_size: 4
  lr_schedule: constant
  n_target: [4]
  seeds: [1]
  methods:
    full: {{learning_rate: 1.0e-4}}
    head: {{learning_rate: 3.0e-4}}
    norm: {{learning_rate: 1.0e-4, extra_trainable: [model.head]}}
    mosa: {{learning_rate: 3.0e-3, r: 8, groups: [attention_qv], bias: all}}
evaluation:
  num_samples: 1
  num_rounds: 1
"""


def _write_drive(path: Path) -> Path:
    """Scenes 0-2 on the upper route (y near 0), 3-8 on the lower (y near -2000): ego at 5 m/s along +x, no agents."""
    scenes_count = UPPER_SCENES + LOWER_SCENES
    num_frames = scenes_count * SCENE_FRAMES
    bounds = np.arange(scenes_count + 1) * SCENE_FRAMES
    scenes = np.zeros(scenes_count, dtype=SCENE_DTYPE)
    scenes["frame_index_interval"] = np.stack([bounds[:-1], bounds[1:]], axis=1)
    frames = np.zeros(num_frames, dtype=FRAME_DTYPE)
    frames["timestamp"] = np.arange(num_frames) * 100_000_000
    scene_of_frame = np.repeat(np.arange(scenes_count), SCENE_FRAMES)
    frames["ego_translation"][:, 0] = 0.5 * (np.arange(num_frames) % SCENE_FRAMES)
    frames["ego_translation"][:, 1] = np.where(scene_of_frame < UPPER_SCENES, 0.0, -2000.0)
    frames["ego_rotation"] = np.eye(3)
    group = zarr.open_group(str(path), mode="w")
    group.attrs["format_version"] = 2
    arrays = {
        "scenes": scenes,
        "frames": frames,
        "agents": np.zeros(0, dtype=AGENT_DTYPE),
        "traffic_light_faces": np.zeros(0, dtype=TL_FACE_DTYPE),
    }
    for name, array in arrays.items():
        group.create_dataset(name, data=array, chunks=(max(len(array), 1),))
    return path


@pytest.fixture(scope="module")
def l5_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("l5")
    _write_drive(root / "drive.zarr")
    return root


@pytest.fixture(autouse=True)
def _isolated(monkeypatch):
    monkeypatch.delenv(DATA_ROOT_ENV, raising=False)


def _config_file(tmp_path, root, **replacements):
    return write_config(TINY_L5, tmp_path, root, "l5", **replacements)


def test_route_split_and_the_authors_first_frames_subset(l5_root, tmp_path):
    _, data = load_with_data(_config_file(tmp_path, l5_root))
    source = np.concatenate([data.source_train.indices, data.source_val.indices])
    source_scenes = data.source_train.rasters.scene_index[source]
    assert set(source_scenes.tolist()) == {0, 1, 2}  # upper route only
    target = data.target_rasters
    # lower-route scenes among [0, 6): 3, 4, 5; every 2nd frame, the last frame of a scene (no future) left out
    assert set(target.scene_index[data.target_pool].tolist()) == {3, 4, 5}
    assert len(data.target_pool) == 3 * (SCENE_FRAMES // 2)  # frames 0, 2, ..., 18 of 20: each has a future
    subset = data.target_ids(4, seed=2)
    np.testing.assert_array_equal(subset, data.target_pool[:4])  # contiguous block, same for every seed
    np.testing.assert_array_equal(target.frame_index[subset], 3 * SCENE_FRAMES + np.arange(0, 8, 2))
    batch = data.collator([data.target_subset(4, 1)[i] for i in range(2)])
    assert batch["image"].shape == (2, 2, 32, 32) and batch["target_positions"].shape == (2, 12, 2)
    assert set(data.target_test.rasters.scene_index[data.target_test.indices].tolist()) == {7, 8}


def test_ratio_keeps_the_first_frames_of_the_lower_scenes_before_subsampling(l5_root, tmp_path):
    ratio = {"scenes: [0, 6], step: 2}": "scenes: [0, 6], step: 2, ratio: 0.5}"}
    _, data = load_with_data(_config_file(tmp_path, l5_root, **ratio))
    # lower scenes 3-5 hold 60 frames; the first 30 of them (scene 3 and half of scene 4), every 2nd
    expected = UPPER_SCENES * SCENE_FRAMES + np.arange(0, 30, 2)
    np.testing.assert_array_equal(data.target_rasters.frame_index[data.target_pool], expected)


def test_open_loop_errors_use_only_available_steps():
    positions = torch.zeros(2, 3, 2)
    targets = torch.tensor([[[3.0, 4.0], [0.0, 1.0], [9.0, 9.0]], [[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]])
    available = torch.tensor([[1.0, 1.0, 0.0], [1.0, 1.0, 1.0]])
    ade, fde = open_loop_errors(positions, targets, available)
    torch.testing.assert_close(ade, torch.tensor([3.0, 2.0]))  # (5 + 1) / 2 and (1 + 2 + 3) / 3
    torch.testing.assert_close(fde, torch.tensor([1.0, 3.0]))  # the last *available* step
    with pytest.raises(ValueError, match="no available future step"):
        open_loop_errors(positions, targets, torch.zeros(2, 3))


def test_l5_benchmark_with_tiny_vit_writes_the_table(l5_root, tmp_path, capsys):
    path = _config_file(tmp_path, l5_root)
    assert main(["benchmark", str(path)]) == 0
    printed = capsys.readouterr().out
    records = ResultsLog(tmp_path / "out" / "results.jsonl").load()
    assert sorted(records) == ["full/n4/seed1", "generalization/n0/seed1", "head/n4/seed1", "mosa/n4/seed1",
                               "norm/n4/seed1"]  # fmt: skip
    trainable = {name.split("/")[0]: record["trainable"] for name, record in records.items()}
    assert trainable["generalization"] == 0 < trainable["head"] < trainable["norm"] < trainable["full"]
    assert 0 < trainable["mosa"] < trainable["full"]
    for record in records.values():
        assert set(record["metrics"]) >= {"min_ade_1", "min_fde_1"}
        assert np.isfinite(record["metrics"]["min_ade_1"]) and record["metrics"]["min_fde_1"] > 0
    generalization = records["generalization/n0/seed1"]["metrics"]["min_ade_1"]
    assert all(records[f"{m}/n4/seed1"]["metrics"]["min_ade_1"] != generalization for m in ("full", "head", "mosa"))
    assert "Top-1 FDE (metres, open loop)" in printed and "| mosa |" in printed


@pytest.mark.parametrize(
    "old, new, message",
    [
        ("num_samples: 1", "num_samples: 20", "evaluation.num_samples"),
        ("in_channels: 2", "in_channels: 5", r"rasters of \(2, 32, 32\).*expects \(5, 32, 32\)"),
        ("scenes: [7, 9], step: 4}", "scenes: [5, 9], step: 2}", "data.target shares .* frames with data.test"),
        ("drive.zarr, route: upper", "nowhere.zarr, route: upper", r"data.source.*nowhere.zarr"),
        ("route: lower, scenes: [0, 6]", "route: upper, scenes: [0, 6]", "data.source and data.target share frames"),
        ("n_target: [4]", "n_target: [4, 500]", r"\[500\] larger than the target training set"),
        ("  validation: {zarr: drive.zarr, route: lower, scenes: [6, 7], step: 4}\n", "", "data.validation.*missing"),
    ],
)
def test_bad_l5_configs_fail_before_training(l5_root, tmp_path, old, new, message):
    with pytest.raises(ConfigError, match=message):
        load_with_data(_config_file(tmp_path, l5_root, **{old: new}))


def test_l5_data_with_a_heatmap_model_is_refused(l5_root, tmp_path):
    mosa = "    mosa: {learning_rate: 3.0e-3, r: 8, groups: [attention_qv], bias: all}\n"
    path = _config_file(tmp_path, l5_root, **{"type: vit_planner": "type: ynet", mosa: ""})
    with pytest.raises(ConfigError, match="model.type.*Level 5 data goes with vit_planner"):
        load_experiment_config(path)


def _real_l5() -> Path:
    repo = Path(__file__).resolve().parents[2]
    return Path(os.environ.get(DATA_ROOT_ENV, repo.parent / "shared" / "data")) / "l5"


def test_real_single_scene_builds_planner_samples(tmp_path):
    root = _real_l5()
    if not (root / "single_scene.zarr").is_dir():
        pytest.skip(f"real Level 5 sample not found at {root / 'single_scene.zarr'} (set {DATA_ROOT_ENV})")
    from peft_motion.data.l5 import scene_route_labels

    route = str(scene_route_labels(root / "single_scene.zarr")[0])
    path = _config_file(tmp_path, root)
    config = load_experiment_config(path)
    for name, step in (("source", 5), ("target", 7), ("validation", 11), ("test", 13)):
        setattr(config.data, name, {"zarr": "single_scene.zarr", "route": route, "step": step, "ratio": 0.5})
    config.data.raster = {}
    config.model.overrides = {}
    with pytest.raises(ConfigError, match="shares"):  # one scene cannot give disjoint splits: the overlap check fires
        build_experiment_data(config, model_config(config))
    config.data.target = config.data.validation = config.data.test = {}
    from peft_motion.training.datasets.level5 import PlannerSamples, _rasters

    rasters, ids = _rasters(config, "source", 12)
    sample = PlannerSamples(rasters, ids)[0]
    assert sample["image"].shape == (5, 224, 224) and sample["target_availabilities"].sum() > 0
