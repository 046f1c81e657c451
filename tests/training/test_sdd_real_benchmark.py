"""A scaled-down copy of ``experiments/sdd_ped_to_biker_real.yaml`` (the real ped -> cyclist benchmark on the zoo's
TrajNet base) runs end to end: the shipped config, with one seed, two epochs, MoSA and FT at N = 10 and a few
test windows. Skipped without the real SDD videos."""

import json
import os
from pathlib import Path

import pytest
import yaml

from peft_motion.cli import main


REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "experiments" / "sdd_ped_to_biker_real.yaml"
SDD = Path(os.environ.get("PEFT_MOTION_DATA_ROOT", REPO.parent / "shared" / "data")) / "sdd"


@pytest.fixture
def scaled_down(tmp_path, monkeypatch):
    if not (SDD / "annotations").is_dir():
        pytest.skip(f"real SDD data not found at {SDD} (set PEFT_MOTION_DATA_ROOT)")
    monkeypatch.setenv("PEFT_MOTION_CACHE", str(tmp_path / "cache"))
    config = yaml.safe_load(CONFIG.read_text())
    config.update(output_dir=str(tmp_path / "out"), show_progress=False, workers=1, torch_threads=2)
    config["precision"] = "auto"  # the shipped bf16 where the CPU has it; emulated bf16 would be ~10x slower
    config["data"]["root"] = str(SDD)
    config["data"].pop("split_seeds", None)  # one target split (the shipped benchmark repeats three)
    config["data"]["source"]["scenes"] = ["quad_3"]  # the own-domain row on one video's pedestrians
    config["pretrain"]["checkpoint"] = str(REPO / config["pretrain"]["checkpoint"])  # the zoo's 192-px base
    config["adapt"].update(epochs=2, n_target=[10], seeds=[1])
    config["adapt"]["methods"] = {name: config["adapt"]["methods"][name] for name in ("full", "mosa")}
    config["evaluation"].update(num_rounds=1, max_test_windows=6, plot_scenes=2)
    path = tmp_path / "real.yaml"
    path.write_text(yaml.safe_dump(config))
    return path, tmp_path / "out"


def test_scaled_down_real_benchmark_runs_with_reference_rows_and_plots(scaled_down, capsys):
    path, out = scaled_down
    assert main(["benchmark", str(path)]) == 0
    printed = capsys.readouterr().out
    rows = {json.loads(line)["method"] for line in (out / "results.jsonl").read_text().splitlines()}
    assert rows == {"base_own_domain", "generalization", "full", "mosa"}
    table = (out / "table.md").read_text()
    for label in ("constant velocity (1 guess)", "constant velocity, 20-guess fan", "base on its own domain"):
        assert label in table
    assert {p.name for p in (out / "plots").iterdir()} == {
        "curve_full_n10.png",
        "curve_mosa_n10.png",
        "full_n10.png",
        "full_n10_goal_change.png",
        "mosa_n10.png",
        "mosa_n10_goal_change.png",
    }
    assert "Plots: " in printed
