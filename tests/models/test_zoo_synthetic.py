"""The demo's base (``model_zoo/ynet_synthetic_demo``): it forecasts its own domain, the held-out synthetic
pedestrians of the demo world, at least 30 % below constant velocity (issue 9's bar), on every test window."""

from pathlib import Path

import pytest

from peft_motion import YNet, zoo
from peft_motion.baselines import constant_velocity_errors


REPO = Path(__file__).resolve().parents[2]
ENTRY = REPO / "model_zoo" / "ynet_synthetic_demo"


def test_demo_base_beats_constant_velocity_by_30_percent_on_held_out_pedestrians(tmp_path, monkeypatch):
    import yaml

    from peft_motion.training.benchmark.experiment import evaluate, evaluation_trainer, model_config
    from peft_motion.training.datasets.windows import build_experiment_data
    from peft_motion.training.schema.config import load_experiment_config

    monkeypatch.setenv("PEFT_MOTION_CACHE", str(tmp_path / "cache"))
    settings = yaml.safe_load((REPO / "experiments" / "demo.yaml").read_text())
    settings.update(output_dir=str(tmp_path / "out"), show_progress=False)
    settings["data"]["root"] = str(tmp_path / "world")  # the demo world, generated (seed 0) for this test
    settings["pretrain"]["checkpoint"] = str(ENTRY)
    path = tmp_path / "demo.yaml"
    path.write_text(yaml.safe_dump(settings))
    config = load_experiment_config(path)
    data = build_experiment_data(config, model_config(config))
    assert len(data.source_test) == 120 and not len(data.source_test.goals_outside_input())
    model = zoo.load("ynet_synthetic_demo")
    assert isinstance(model, YNet) and "ynet_synthetic_demo" in zoo.list(trained=True)
    metrics = evaluate(evaluation_trainer(model, config, data.collator, tmp_path / "eval"), data.source_test, 1)
    cv = constant_velocity_errors(data.windows, data.source_test.indices)
    assert metrics["min_ade_20"] <= 0.7 * cv["min_ade_1"], (metrics, cv)
    assert metrics["min_fde_20"] <= 0.7 * cv["min_fde_1"], (metrics, cv)


def test_demo_base_is_small():
    assert (ENTRY / "model.safetensors").stat().st_size < 2 * 2**20
    with pytest.raises(KeyError):
        zoo.load("ynet_synthetic")
