"""Issue 29, the protocol: a method with ``groups: auto`` chooses its MoSA groups in every run from that run's
N_target and validation windows, logs the choice, counts its time in the run's and shows it in the table."""

import json

import pytest

from peft_motion.cli import main
from peft_motion.training.benchmark.results import ResultsLog
from peft_motion.training.schema.config import ConfigError, load_experiment_config, parse_setting


AUTO = "{method: mosa, learning_rate: 3.0e-3, r: 1, groups: auto, selection: {selector: sensitivity, max_groups: 2}}"


def test_a_benchmark_method_with_auto_groups_logs_its_choice_per_run(tiny_experiment, capsys):
    path = tiny_experiment.with_name("auto.yaml")
    path.write_text(tiny_experiment.read_text().replace("    mosa: {", f"    mosa_auto: {AUTO}\n    mosa: {{"))
    assert main(["benchmark", str(path), "--methods", "mosa_auto"]) == 0
    config = load_experiment_config(path)
    record = ResultsLog(config.output_dir / "results.jsonl").load()["mosa_auto/n4/seed1"]
    selection = record["selection"]
    assert selection["selector"] == "sensitivity" and 1 <= len(selection["groups"]) <= 2
    assert set(selection["groups"]) <= set(selection["candidates"]) == {f"stage{i}" for i in range(5)}
    assert 0 < selection["seconds"] < record["wall_s"]  # the selection's time is inside the run's
    adapter = json.loads((config.output_dir / "runs/mosa_auto/n4/seed1/model/adapter_config.json").read_text())
    assert adapter["groups"] == selection["groups"]  # the adapter trained on the chosen groups
    chosen = "+".join(selection["groups"])
    assert f"- mosa_auto, N=4: {chosen} (1)" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("setting", "message"),
    [
        ("adapt.methods.mosa.selection={selector: sensitivity}", "selection options need groups: auto"),
        ("adapt.methods.full.groups=auto", "'auto' chooses MoSA's groups"),
        ("adapt.methods.mosa={groups: auto, selection: {steps: 2, speed: 3}}", r"unknown keys \['speed'\]"),
    ],
)
def test_bad_auto_group_settings_are_refused_at_load(tiny_experiment, setting, message):
    with pytest.raises(ConfigError, match=message):
        load_experiment_config(tiny_experiment, overrides=parse_setting(setting))
