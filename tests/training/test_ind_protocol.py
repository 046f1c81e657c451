"""The few-shot protocol on inD-format data: the synthetic world's recordings end to end, and config errors."""

import numpy as np
import pytest
import torch
from training_configs import load_with_data, write_config

from peft_motion.cli import main
from peft_motion.training.benchmark.experiment import model_config
from peft_motion.training.benchmark.results import ResultsLog
from peft_motion.training.datasets.windows import build_experiment_data
from peft_motion.training.schema.config import DATA_ROOT_ENV, ConfigError, load_experiment_config


TINY_IND = """
name: tiny_ind
output_dir: {out}
show_progress: false
torch_threads: 1
data:
  dataset: ind
  root: {root}
  horizon: shortterm
  mode: scene
  source: {{labels: [pedestrian], scenes: [scene1], min_avg_speed: 0.2}}
  target: {{labels: [bicycle], scenes: [scene1], min_avg_speed: 0.2}}
  target_val: 6
  target_test: 8
model:
  type: ynet_mod
  preset: ind_shortterm
  overrides:
    encoder_channels: [4, 4, 8, 8, 8]
    decoder_channels: [8, 8, 8, 4, 4]
pretrain:
  epochs: 1
  learning_rate: 1.0e-3
  max_train_windows: 20
adapt:
  epochs: 1
  batch_size: 4
  n_target: [4]
  seeds: [1]
  methods:
    full: {{learning_rate: 5.0e-5}}
    mosa_S: {{method: mosa, learning_rate: 1.0e-3, r: 1, groups: S}}
    mosa_A+F: {{method: mosa, learning_rate: 1.0e-3, r: 1, groups: A+F}}
evaluation:
  num_samples: 5
  num_rounds: 1
"""


@pytest.fixture(scope="module")
def ind_world(tmp_path_factory):
    """inD recordings of scenes 1 and 2 (with their masks) from the synthetic world, no SDD part."""
    from peft_motion.data.synthetic import WorldConfig, write_world

    root = tmp_path_factory.mktemp("ind_world")
    return write_world(root, seed=0, config=WorldConfig(sdd_scenes={}, ind_recordings=("00", "07")))["ind"]


@pytest.fixture(autouse=True)
def _isolated(tmp_path, monkeypatch):
    monkeypatch.setenv("PEFT_MOTION_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv(DATA_ROOT_ENV, raising=False)


def _config_file(tmp_path, root, **replacements):
    return write_config(TINY_IND, tmp_path, root, "ind", **replacements)


def test_ind_benchmark_on_synthetic_recordings_writes_the_table(ind_world, tmp_path, capsys):
    path = _config_file(tmp_path, ind_world)
    assert main(["benchmark", str(path)]) == 0
    printed = capsys.readouterr().out
    records = ResultsLog(tmp_path / "out" / "results.jsonl").load()
    assert sorted(records) == [
        "base_own_domain/n0/seed1",
        "full/n4/seed1",
        "generalization/n0/seed1",
        "mosa_A+F/n4/seed1",
        "mosa_S/n4/seed1",
    ]
    for record in records.values():
        assert np.isfinite(record["metrics"]["min_ade_5"]) and record["metrics"]["min_ade_5"] > 0
    # S (scene encoder) and A+F (motion + fusion encoders) adapt disjoint, differently sized parts
    assert 0 < records["mosa_S/n4/seed1"]["trainable"] != records["mosa_A+F/n4/seed1"]["trainable"]
    table = (tmp_path / "out" / "table.md").read_text()
    assert "| mosa_A+F |" in table and "generalization error" in table and "| mosa_A+F |" in printed


def test_ind_windows_follow_horizon_classes_scenes_and_speed_filter(ind_world, tmp_path):
    from peft_motion.data import ind

    path = _config_file(
        tmp_path,
        ind_world,
        **{
            "horizon: shortterm": "horizon: longterm",
            "preset: ind_shortterm": "preset: ind_longterm",
            "{labels: [pedestrian], scenes: [scene1], min_avg_speed: 0.2}": "{labels: [pedestrian], scenes: [scene2]}",
            "{labels: [bicycle], scenes: [scene1], min_avg_speed: 0.2}": "{labels: [pedestrian], recordings: ['00']}",
            "target_val: 6": "target_val: 2",
            "target_test: 8": "target_test: 3",
            "max_train_windows: 20": "max_train_windows: null",
        },
    )
    _, data = load_with_data(path)
    windows = data.windows
    assert windows.window == 35 and windows.obs_len == 5  # long term: 5 + 30 at 1 fps
    assert set(np.diff(windows.frames, axis=1).ravel().tolist()) == {ind.LONG_TERM["step"]}
    source = data.source_train.indices.tolist() + data.source_val.indices.tolist() + data.source_test.indices.tolist()
    assert set(windows.scene_id[source]) == {"scene2"} and set(windows.label[source]) == {"pedestrian"}
    assert len(source) == int(((windows.scene_id == "scene2") & (windows.label == "pedestrian")).sum())
    target = np.concatenate([data.target_pool, data.target_val.indices, data.target_test.indices])
    assert set(ind.split_track_id(windows.track_id[target])[0].tolist()) == {0}
    # scene maps: the one-hot masks at the inD resize factor, padded to multiples of 32
    scene = data.scene_maps["scene1"].tensor
    assert data.scene_maps.resize_factor == pytest.approx(0.33)
    assert scene.shape[0] == 6 and scene.shape[1] % 32 == 0 and scene.shape[2] % 32 == 0
    assert torch.allclose(scene.sum(0)[:100, :100], torch.ones(100, 100))
    sample = data.target_test[0]
    assert sample["scene"].shape == scene.shape and sample["future"].shape == (30, 2)

    slow = windows.avg_speed < 0.2
    assert slow.any()  # the filter below has something to remove
    filtered = load_experiment_config(
        path, overrides={"data": {"source": {"labels": ["pedestrian"], "scenes": ["scene2"], "min_avg_speed": 0.2}}}
    )
    kept = build_experiment_data(filtered, model_config(filtered))
    kept_source = np.concatenate([kept.source_train.indices, kept.source_val.indices, kept.source_test.indices])
    assert (kept.windows.avg_speed[kept_source] >= 0.2).all()
    assert len(kept_source) == len(source) - int(slow[source].sum())


def test_data_root_variable_selects_its_ind_subfolder(ind_world, tmp_path, monkeypatch):
    path = _config_file(tmp_path, tmp_path / "elsewhere")
    monkeypatch.setenv(DATA_ROOT_ENV, str(ind_world.parent))  # the folder holding ind/ (and sdd/, l5/)
    assert load_experiment_config(path).data_root == ind_world.resolve()


def test_missing_masks_without_segmentation_is_a_config_error_naming_the_fix(ind_world, tmp_path):
    import shutil

    root = tmp_path / "no_masks"
    shutil.copytree(ind_world / "data", root / "data")
    with pytest.raises(ConfigError, match=r"no scene mask for \['scene1'\].*set data.segmentation"):
        load_with_data(_config_file(tmp_path, root))


def test_segmentation_checkpoint_that_is_missing_or_unloadable_is_a_config_error(ind_world, tmp_path):
    missing = _config_file(tmp_path, ind_world, **{"mode: scene": "mode: scene\n  segmentation: nope.pth"})
    with pytest.raises(ConfigError, match=r"data.segmentation.*nope.pth not found"):
        load_experiment_config(missing)
    checkpoint = tmp_path / "segmentation.pth"
    checkpoint.write_bytes(b"not a checkpoint")
    broken = _config_file(tmp_path, ind_world, **{"mode: scene": f"mode: scene\n  segmentation: {checkpoint}"})
    with pytest.raises(ConfigError, match=r"data.segmentation.*cannot load"):
        load_with_data(broken)


def test_segmentation_network_turns_backgrounds_into_scene_maps(ind_world, tmp_path, monkeypatch):
    from peft_motion.data import scenes

    network = torch.nn.Conv2d(3, 6, 1)
    loaded = []
    monkeypatch.setattr(scenes, "load_smp_segmentation", lambda path, **kwargs: loaded.append(path) or network)
    checkpoint = tmp_path / "segmentation.pth"
    checkpoint.write_bytes(b"weights")
    path = _config_file(tmp_path, ind_world, **{"mode: scene": f"mode: scene\n  segmentation: {checkpoint}"})
    _, data = load_with_data(path)
    assert loaded == [checkpoint]
    assert data.scene_maps.kind == "image" and data.scene_maps.sources["scene1"].name == "00_background.png"
    scene = data.scene_maps["scene1"].tensor
    assert scene.shape[0] == 6 and not torch.equal(scene, scene.round())  # network scores, not a one-hot mask


@pytest.mark.parametrize(
    "old, new, message",
    [
        ("labels: [bicycle]", "labels: [Biker]", r"data.target.labels.*\['Biker'\] not in the data"),
        ("horizon: shortterm", "horizon: longterm", "expects 8 \\+ 12"),
        (
            "scenes: [scene1], min_avg_speed: 0.2}\n  target",
            "scenes: [scene4]}\n  target",
            "data.source.*no windows match",
        ),
    ],
)
def test_bad_ind_selections_fail_before_training(ind_world, tmp_path, old, new, message):
    with pytest.raises(ConfigError, match=message):
        load_with_data(_config_file(tmp_path, ind_world, **{old: new}))


def test_root_without_ind_recordings_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match=r"data.root.*No inD recordings"):
        load_with_data(_config_file(tmp_path, tmp_path / "empty"))


def test_shipped_scenes234_to_1_config_runs_on_a_four_scene_world(tmp_path_factory, tmp_path):
    from pathlib import Path

    from peft_motion.data.synthetic import WorldConfig, write_world
    from peft_motion.training.benchmark.protocol import run_benchmark

    world = tmp_path_factory.mktemp("ind_four_scenes")
    root = write_world(world, seed=1, config=WorldConfig(sdd_scenes={}, ind_recordings=("00", "07", "18", "30")))[
        "ind"
    ]
    shipped = Path(__file__).resolve().parents[2] / "experiments" / "ind_scenes234_to_1.yaml"
    config = load_experiment_config(
        shipped,
        overrides={  # only the sizes change: the paper's data selection, methods, rates and schedule stay
            "output_dir": str(tmp_path / "out"),
            "show_progress": False,
            "data": {"root": str(root), "target_val": 3, "target_test": 4},
            "model": {"overrides": {"encoder_channels": [4, 4, 8, 8, 8], "decoder_channels": [8, 8, 8, 4, 4]}},
            "pretrain": {"epochs": 1, "augment": False},
            "adapt": {"epochs": 1, "n_target": [4], "seeds": [1]},
            "evaluation": {"num_samples": 5, "num_rounds": 1},
        },
    )
    assert {m.name: m.learning_rate for m in config.adapt.methods} == {
        "full": 5e-5, "encoder": 5e-4, "parallel": 5e-5, "mosa": 5e-3
    }  # fmt: skip
    data = build_experiment_data(config, model_config(config))
    source = np.concatenate([data.source_train.indices, data.source_val.indices, data.source_test.indices])
    assert set(data.windows.scene_id[source]) == {"scene2", "scene3", "scene4"}
    assert set(data.windows.scene_id[data.target_pool]) == {"scene1"}
    result = run_benchmark(config, data)
    records = ResultsLog(result.results).load()
    assert sorted(records) == [f"{m}/n{n}/seed1" for m, n in (("base_own_domain", 0), ("encoder", 4), ("full", 4),
                               ("generalization", 0), ("mosa", 4), ("parallel", 4))]  # fmt: skip
    assert "| parallel |" in result.markdown and "generalization error" in result.markdown
