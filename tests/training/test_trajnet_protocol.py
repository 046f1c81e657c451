"""The TrajNet dataset in the protocol: one registry entry, its predefined split, skipped mask-less videos, the
pretraining options (crop ahead, batching, clipping, step-wise validation, learning curve) and TTST evaluation."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from training_configs import load_with_data, write_config

from peft_motion.cli import main
from peft_motion.training.schema.config import ConfigError


TRAJNET_EXPERIMENT = """
name: trajnet_tiny
output_dir: {out}
show_progress: false
torch_threads: 1
precision: bf16
data:
  dataset: sdd_trajnet
  root: {root}
  mode: crop
  crop_size: 32
  crop_ahead: 6
  source: {{split: train}}
  source_test: {{split: test}}
  source_split: [0.8, 0.2, 0.0]
  missing_scene_maps: skip
model:
  type: ynet
  preset: sdd_shortterm
  overrides:
    resize_factor: 0.125
    encoder_channels: [4, 4, 8, 8, 8]
    decoder_channels: [8, 8, 8, 4, 4]
pretrain:
  epochs: 1.5
  learning_rate: 1.0e-3
  batch_size: 4
  augment: true
  lr_schedule: step
  lr_milestones: [1.0]
  max_grad_norm: null
  batching: scene
  eval_steps: 8
evaluation:
  num_samples: 5
  num_rounds: 1
"""


def _tracks(rng, count, first_id, size=400):
    rows = []
    for track in range(first_id, first_id + count):
        start = rng.uniform(120, size - 120, 2)
        step = rng.normal(0, 3, 2) + 4
        for i in range(20):
            x, y = start + step * i
            rows.append(f"{(track * 3 + i) * 12} {track} {x:.2f} {y:.2f}\n")
    return rows


@pytest.fixture
def trajnet_root(tmp_path):
    """A TrajNet tree (two train videos, one without a mask; one test video) with masks at ../sdd/masks."""
    rng = np.random.default_rng(0)
    root = tmp_path / "data" / "sdd_trajnet"
    for split, scene, count, first in (
        ("train", "gates_0", 30, 0),
        ("train", "nexus_2", 5, 100),
        ("test", "coupa_0", 6, 0),
    ):
        (root / split).mkdir(parents=True, exist_ok=True)
        (root / split / f"{scene}.txt").write_text("".join(_tracks(rng, count, first)))
    masks = tmp_path / "data" / "sdd" / "masks"
    masks.mkdir(parents=True)
    for scene in ("gates_0", "coupa_0"):
        cv2.imwrite(str(masks / f"{scene}_mask.png"), rng.integers(1, 6, (400, 400), dtype=np.uint8))
    return root


def test_trajnet_experiment_uses_the_predefined_split_and_skips_maskless_videos(trajnet_root, tmp_path):
    path = write_config(TRAJNET_EXPERIMENT, tmp_path, trajnet_root, "trajnet")
    with pytest.warns(UserWarning, match=r"no scene mask for \['nexus_2'\]: left out their 5 of 41 windows"):
        config, data = load_with_data(path)
    windows = data.windows
    assert set(windows.scene_id[data.source_test.indices]) == {"coupa_0"} and len(data.source_test) == 6
    train_val = np.concatenate([data.source_train.indices, data.source_val.indices])
    assert set(windows.scene_id[train_val]) == {"gates_0"} and len(train_val) == 30 and len(data.source_val) == 6
    assert data.target_val is None and data.target_test is None and config.adapt.methods == []
    # the crop is centred 6 velocity steps ahead of the last observed position
    sample = data.source_test[0]
    xy = torch.from_numpy(windows.xy[data.source_test.indices[0]] * 0.125)
    centre = xy[7] + 6 * (xy[7] - xy[5]) / 2
    origin = torch.round(centre) - 16
    torch.testing.assert_close(sample["observed"], xy[:8] - origin)


def test_missing_mask_is_an_error_naming_the_video_unless_skipped(trajnet_root, tmp_path):
    path = write_config(TRAJNET_EXPERIMENT, tmp_path, trajnet_root, "strict", **{"missing_scene_maps: skip": ""})
    with pytest.raises(ConfigError, match=r"no scene mask for \['nexus_2'\].*missing_scene_maps: skip"):
        load_with_data(path)


@pytest.mark.parametrize(
    "old, new, message",
    [
        ("batching: scene", "batching: video", r"pretrain.batching.*random.*scene"),
        ("max_grad_norm: null", "max_grad_norm: -1", r"pretrain.max_grad_norm"),
        ("eval_steps: 8", "eval_steps: 0", r"pretrain.eval_steps.*>= 1"),
        ("crop_ahead: 6", "crop_ahead: -2", r"data.crop_ahead"),
        ("missing_scene_maps: skip", "missing_scene_maps: maybe", r"data.missing_scene_maps"),
        ("source: {split: train}", "source: {split: dev}", r"data.source.split.*\['test', 'train'\]"),
    ],
)
def test_pretraining_options_are_validated(trajnet_root, tmp_path, old, new, message):
    path = write_config(TRAJNET_EXPERIMENT, tmp_path, trajnet_root, "bad", **{old: new})
    with pytest.raises(ConfigError, match=message):
        load_with_data(path)


def _pretrain(path, tmp_path, name):
    with pytest.warns(UserWarning, match="nexus_2"):
        assert main(["pretrain", str(path), "--output-dir", str(tmp_path / name)]) == 0
    return tmp_path / name / "pretrained" / "model"


def test_pretrain_writes_learning_curve_and_an_interrupted_run_resumes_to_the_same_model(
    trajnet_root, tmp_path, monkeypatch
):
    from peft_motion import YNet
    from peft_motion.training.trainer import MotionTrainer

    path = write_config(TRAJNET_EXPERIMENT, tmp_path, trajnet_root, "trajnet")
    model_dir = _pretrain(path, tmp_path, "straight")
    curve = json.loads((model_dir / "learning_curve.json").read_text())
    # 24 train windows x 8 augmentations in one-scene batches of 4: 48 steps an epoch, 72 in 1.5 epochs; step 0 is
    # the initial model, before any step
    assert [point["step"] for point in curve] == [0, *range(8, 73, 8)]
    assert {"eval_min_ade_5", "eval_min_fde_5"} <= set(curve[0])
    assert cv2.imread(str(model_dir / "learning_curve.png")).std() > 0

    calls = {"n": 0}
    original = MotionTrainer.training_step

    def killed_at_step_20(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] > 20:
            raise KeyboardInterrupt
        return original(self, *args, **kwargs)

    monkeypatch.setattr(MotionTrainer, "training_step", killed_at_step_20)
    with pytest.raises(KeyboardInterrupt), pytest.warns(UserWarning, match="nexus_2"):  # a kill at step 20
        main(["pretrain", str(path), "--output-dir", str(tmp_path / "resumed")])
    assert not (tmp_path / "resumed" / "pretrained" / "model").exists()
    steps_after_resume = []

    def counted(self, *args, **kwargs):
        steps_after_resume.append(self.state.global_step)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(MotionTrainer, "training_step", counted)
    resumed_dir = _pretrain(path, tmp_path, "resumed")
    assert steps_after_resume[0] == 16 and len(steps_after_resume) == 72 - 16  # from the last checkpoint on
    assert json.loads((resumed_dir / "learning_curve.json").read_text())[-1]["step"] == 72
    straight, resumed = YNet.from_pretrained(model_dir), YNet.from_pretrained(resumed_dir)
    for (name, a), b in zip(straight.state_dict().items(), resumed.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6, msg=name)


def test_evaluate_source_test_with_and_without_ttst(trajnet_root, tmp_path, capsys):
    path = write_config(TRAJNET_EXPERIMENT, tmp_path, trajnet_root, "trajnet", **{"epochs: 1.5": "epochs: 0.2"})
    model_dir = _pretrain(path, tmp_path, "out")
    results = {}
    for flag in ("--no-ttst", "--ttst"):
        capsys.readouterr()
        with pytest.warns(UserWarning, match="nexus_2"):
            assert main(["evaluate", str(path), "--checkpoint", str(model_dir), "--split", "source_test", flag]) == 0
        out = capsys.readouterr().out.rsplit("Results: ", 1)[1].strip()
        results[flag] = json.loads(Path(out).read_text())
        assert results[flag]["windows"] == 6 and results[flag]["precision"] == "bf16"
    assert results["--ttst"]["ttst"] and not results["--no-ttst"]["ttst"]
    assert all(np.isfinite(r["min_fde_5"]) for r in results.values())


def test_evaluate_subset_rounds_and_precision_name_their_own_result(trajnet_root, tmp_path, capsys):
    path = write_config(TRAJNET_EXPERIMENT, tmp_path, trajnet_root, "trajnet", **{"epochs: 1.5": "epochs: 0.2"})
    model_dir = _pretrain(path, tmp_path, "out")
    capsys.readouterr()
    flags = ["--split", "source_test", "--max-windows", "3", "--rounds", "2", "--precision", "fp32"]
    with pytest.warns(UserWarning, match="nexus_2"):
        assert main(["evaluate", str(path), "--checkpoint", str(model_dir), *flags]) == 0
    out = Path(capsys.readouterr().out.rsplit("Results: ", 1)[1].strip())
    record = json.loads(out.read_text())
    assert out.name == "source_test_fp32_r2_first3.json"
    assert (record["windows"], record["num_rounds"], record["precision"]) == (3, 2, "fp32")
    assert set(record["baselines"]) == {"constant_velocity", "constant_velocity_fan_5"}
    assert 0 <= record["goal_inside_input"] <= 1
