"""Closed loop and the semantic map in the Level 5 protocol: config keys, the run hook, ``evaluate --closed-loop``."""

import json
import warnings

import numpy as np
import pytest
from test_l5_protocol import SCENE_FRAMES, TINY_L5, _write_drive
from training_configs import load_with_data, write_config

from peft_motion.cli import main
from peft_motion.data.l5_map import world_to_ecef_at, write_semantic_map
from peft_motion.models.vit_l5 import ViTPlanner, ViTPlannerConfig
from peft_motion.training.benchmark.results import ResultsLog
from peft_motion.training.schema.config import DATA_ROOT_ENV, ConfigError


ORIGIN = (37.43, -122.15)
CLOSED_LOOP_TEST = "test: {zarr: drive.zarr, route: lower, scenes: [7, 9], step: 4, closed_loop: {num_steps: 4}}"
TEST = "test: {zarr: drive.zarr, route: lower, scenes: [7, 9], step: 4}"


@pytest.fixture(scope="module")
def l5_root(tmp_path_factory):
    """The protocol tests' drive (ego along +x at y = 0 or -2000 m) with a lane map along each route."""
    root = tmp_path_factory.mktemp("l5")
    _write_drive(root / "drive.zarr")
    lanes = [
        (np.array([[-50.0, y + 2], [50.0, y + 2]]), np.array([[-50.0, y - 2], [50.0, y - 2]])) for y in (0, -2000)
    ]
    write_semantic_map(root / "semantic_map.pb", ORIGIN, lanes=lanes)
    (root / "meta.json").write_text(json.dumps({"world_to_ecef": world_to_ecef_at(*ORIGIN).tolist()}))
    (root / "far_meta.json").write_text(json.dumps({"world_to_ecef": world_to_ecef_at(ORIGIN[0], 0.0).tolist()}))
    return root


@pytest.fixture(autouse=True)
def _isolated(monkeypatch):
    monkeypatch.delenv(DATA_ROOT_ENV, raising=False)


def _config(tmp_path, root, **replacements):
    return write_config(TINY_L5, tmp_path, root, "l5", **{TEST: CLOSED_LOOP_TEST, **replacements})


def _tiny_planner(channels=2):
    return ViTPlanner(ViTPlannerConfig(in_channels=channels, image_size=32))


def test_closed_loop_metrics_of_the_test_scenes(l5_root, tmp_path):
    _, data = load_with_data(_config(tmp_path, l5_root))
    assert data.closed_loop == {"start_frame": 0, "num_steps": 4, "batch_size": 8, "max_scenes": None}
    assert data.closed_loop_scenes().tolist() == [7, 8]
    metrics = data.closed_loop_metrics(_tiny_planner())
    assert metrics["closed_loop_scenes"] == 2 and np.isfinite(metrics["closed_loop_ade"])
    assert metrics["closed_loop_fde"] > 0 and "closed_loop_failed_collision_front" in metrics
    assert "closed_loop_failed_off_road" not in metrics  # no map: no off-road record
    _, plain = load_with_data(_config(tmp_path, l5_root, **{CLOSED_LOOP_TEST: TEST}))
    assert plain.closed_loop is None and plain.closed_loop_metrics(_tiny_planner()) == {}


def test_frames_selects_scene_relative_frames(l5_root, tmp_path):
    frames = {"scenes: [0, 6], step: 2}": "scenes: [0, 6], frames: [10, 20], step: 2}"}
    _, data = load_with_data(_config(tmp_path, l5_root, **frames))
    relative = data.target_rasters.frame_index[data.target_pool] % SCENE_FRAMES
    assert relative.tolist() == [10, 12, 14, 16, 18] * 3


def test_semantic_map_from_the_config_draws_lanes(l5_root, tmp_path):
    raster = {
        "semantic: false}": "semantic: true, semantic_map: semantic_map.pb, dataset_meta: meta.json}",
        "in_channels: 2": "in_channels: 5",
    }
    _, data = load_with_data(_config(tmp_path, l5_root, **raster))
    image = data.target_test[0]["image"].numpy()
    # 32 px at 1 m: the ego at (8, 16) on a lane y in [-2, 2]: road colour around the ego, white 8 m aside
    np.testing.assert_allclose(image[2:, 16, 20], np.array([17, 17, 31]) / 255)
    np.testing.assert_allclose(image[2:, 6, 20], 1.0)
    metrics = data.closed_loop_metrics(_tiny_planner(5))
    assert metrics["closed_loop_scenes"] == 2 and "closed_loop_failed_off_road" in metrics


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("closed_loop: {num_steps: 4}", "closed_loop: {steps: 4}", r"closed_loop.*unknown keys \['steps'\]"),
        ("closed_loop: {num_steps: 4}", "closed_loop: {num_steps: 0}", "num_steps must be an integer >= 1"),
        (
            "scenes: [6, 7], step: 4}",
            "scenes: [6, 7], step: 4, closed_loop: {}}",
            "'closed_loop' belongs to data.test",
        ),
        ("scenes: [0, 6], step: 2}", "scenes: [0, 6], frames: [5, 5], step: 2}", r"'frames' \[5, 5\) is empty"),
        ("semantic: false}", "semantic: true, semantic_map: semantic_map.pb}", "semantic_map and dataset_meta go"),
        (
            "semantic: false}",
            "semantic: true, semantic_map: semantic_map.pb, dataset_meta: far_meta.json}",
            r"data.raster.*semantic_map.pb: element 'lane0' lies .* km from the origin",
        ),
    ],
)
def test_bad_closed_loop_and_map_settings_fail_on_load(l5_root, tmp_path, old, new, message):
    channels = {"in_channels: 2": "in_channels: 5"} if "semantic: true" in new else {}
    with pytest.raises(ConfigError, match=message):
        load_with_data(_config(tmp_path, l5_root, **{old: new, **channels}))


def test_missing_map_file_warns_and_keeps_zero_channels(l5_root, tmp_path):
    raster = {
        "semantic: false}": "semantic: true, semantic_map: nowhere.pb, dataset_meta: meta.json}",
        "in_channels: 2": "in_channels: 5",
    }
    with pytest.warns(UserWarning, match=r"semantic map .*nowhere.pb not found; the 3 semantic channels are zeros"):
        _, data = load_with_data(_config(tmp_path, l5_root, **raster))
    assert data.target_test[0]["image"][2:].abs().sum() == 0


def test_evaluate_closed_loop_writes_results_and_table(l5_root, tmp_path, capsys):
    path = _config(tmp_path, l5_root)
    checkpoint = tmp_path / "planner"
    _tiny_planner().save_pretrained(checkpoint)
    out = tmp_path / "closed.json"
    args = ["evaluate", str(path), "--checkpoint", str(checkpoint), "--closed-loop", "--max-scenes", "1"]
    assert main([*args, "--num-steps", "3", "--out", str(out), "--precision", "fp32"]) == 0
    record = json.loads(out.read_text())
    assert record["scenes"] == 1 and record["settings"]["num_steps"] == 3 and record["precision"] == "fp32"
    assert [row["steps"] for row in record["scenes_table"]] == [3]
    assert out.with_suffix(".md").read_text().startswith("| scene | steps |")
    assert "Table:" in capsys.readouterr().out


def test_benchmark_runs_record_closed_loop_metrics(l5_root, tmp_path):
    path = _config(tmp_path, l5_root)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["benchmark", str(path), "--methods", "head"]) == 0
    records = ResultsLog(tmp_path / "out" / "results.jsonl").load()
    assert sorted(records) == ["generalization/n0/seed1", "head/n4/seed1"]
    for record in records.values():
        assert record["metrics"]["closed_loop_scenes"] == 2 and record["metrics"]["closed_loop_ade"] > 0
    table = (tmp_path / "out" / "table.md").read_text()
    assert "Top-1 FDE (metres, open loop)" in table
    for name in ("ade", "fde"):
        assert f"Closed loop {name.upper()} (metres, closed loop), mean ± std over seeds" in table
        value = records["head/n4/seed1"]["metrics"][f"closed_loop_{name}"]
        assert "| head | " in table.split(f"Closed loop {name.upper()}")[1] and f"{value:.2f} ± 0.00" in table


def test_visualize_attention_writes_base_and_model_panels(l5_root, tmp_path, capsys):
    path = _config(tmp_path, l5_root)
    _tiny_planner().save_pretrained(tmp_path / "base")
    _tiny_planner().save_pretrained(tmp_path / "adapted")
    out = tmp_path / "attention.png"
    args = ["visualize", str(path), "--checkpoint", str(tmp_path / "adapted"), "--base", str(tmp_path / "base")]
    assert main([*args, "--attention", "ego", "--windows", "2", "--out", str(out)]) == 0
    assert out.stat().st_size > 1000 and (tmp_path / "attention_1.png").stat().st_size > 1000
    assert f"Plots: {out}" in capsys.readouterr().out
