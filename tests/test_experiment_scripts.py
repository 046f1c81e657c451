"""The experiment scripts (``experiments/*.sh``) issue only commands the CLI accepts, on configs that load with their
``--set`` overrides, and a step that reads a model reads one an earlier step of the same script writes."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from peft_motion.cli import build_parser
from peft_motion.training.schema.config import load_experiment_config, parse_setting


REPO = Path(__file__).resolve().parents[1]
SCRIPTS = sorted((REPO / "experiments").glob("*.sh"))
READS_A_MODEL = ("pretrain.checkpoint=", "pretrain.init_from=")


def recorded_commands(script: Path, tmp_path: Path) -> list[list[str]]:
    """Run ``script`` with ``PEFT_MOTION`` replaced by a recorder: the argument lists of its peft-motion calls."""
    record, recorder = tmp_path / "calls.jsonl", tmp_path / "recorder.py"
    recorder.write_text(
        "import json, os, sys\n"
        "with open(os.environ['RECORD'], 'a') as f:\n    f.write(json.dumps(sys.argv[1:]) + '\\n')\n"
    )
    env = {**os.environ, "RECORD": str(record), "OUT": str(tmp_path / "out")}
    env["PEFT_MOTION"] = f"{sys.executable} {recorder}"
    done = subprocess.run(["bash", str(script)], cwd=REPO, env=env, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    return [json.loads(line) for line in record.read_text().splitlines()]


@pytest.mark.skipif(not shutil.which("bash") or not Path("/usr/bin/time").exists(), reason="needs bash, /usr/bin/time")
@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_every_command_of_an_experiment_script_parses_and_its_config_loads(script, tmp_path):
    commands = recorded_commands(script, tmp_path)
    assert commands, f"{script.name} runs no peft-motion command"
    written = []  # the output folders of the steps so far
    for argv in commands:
        args = build_parser().parse_args(argv)
        overrides, settings = {}, list(getattr(args, "settings", None) or ())
        for setting in settings:
            if setting.startswith(READS_A_MODEL):  # made by an earlier step: that step must write it
                model = Path(setting.split("=", 1)[1])
                assert any(model.is_relative_to(folder) for folder in written), f"{script.name}: {setting}"
                continue
            overrides = parse_setting(setting, overrides)
        checkpoint = getattr(args, "checkpoint", None)
        if checkpoint is not None:
            assert any(Path(checkpoint).is_relative_to(folder) for folder in written), f"{script.name}: {checkpoint}"
        config = load_experiment_config(args.config, overrides=overrides)
        written.append(Path(args.output_dir) if args.output_dir is not None else config.output_dir)


def _load_script(name: str):
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, REPO / "experiments" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_where_adaptation_helps_splits_the_paired_difference_by_the_training_windows_videos(tiny_experiment, capsys):
    """The tiny world has one video: every test window is of a seen video, so the seen videos' difference is the
    table's difference against no adaptation, and the unseen videos have no window."""
    from peft_motion.cli import main
    from peft_motion.training.benchmark.results import GENERALIZATION, ResultsLog
    from peft_motion.training.benchmark.statistics import paired_difference

    where = _load_script("where_adaptation_helps")
    assert main(["benchmark", str(tiny_experiment), "--methods", "mosa", "--set", "evaluation.num_rounds=2"]) == 0
    config = load_experiment_config(tiny_experiment)
    records = list(ResultsLog(config.output_dir / "results.jsonl").load().values())
    runs = [r for r in records if r["method"] == "mosa"]
    whole = paired_difference(runs, [r for r in records if r["method"] == GENERALIZATION], "min_fde_5")
    capsys.readouterr()
    where.main([str(tiny_experiment), "--output-dir", str(config.output_dir)])
    printed = capsys.readouterr().out
    assert f"mosa N=4: seen videos (8 windows): {whole}; unseen videos (0 windows): too few windows" in printed
    assert "per video (window x seed pairs): plaza_0 " in printed


def _write_log(path: Path, rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(json.dumps(row) + "\n" for row in rows))


def _row(method: str, n: int, split: int, seed: int, errors) -> dict:
    errors = [[float(e)] * 2 for e in errors]  # two rounds, equal
    mean = float(sum(e[0] for e in errors) / len(errors))
    return {
        "method": method,
        "n_target": n,
        "split": split,
        "seed": seed,
        "metrics": {"min_fde_20": mean},
        "per_window": {"ids": list(range(len(errors))), "min_fde_20": errors},
    }


@pytest.mark.parametrize("factor_log", ["results.jsonl", "results.shard-1-of-2.jsonl"])
def test_compare_factor_pairs_each_run_with_the_same_run_of_the_reference_folder(tmp_path, capsys, factor_log):
    """A factor that adds 3 px to every window of full FT's runs reads +3.00 with a zero-width interval, over the
    (split, seed) pairs both folders have; a method or run only one folder has is not paired. A sharded factor's
    folder reads the same."""
    compare = _load_script("compare_factor")
    rng = np.random.default_rng(0)
    base_errors = {(split, seed): rng.uniform(20, 60, size=12) for split in (1, 2) for seed in (1, 2)}
    reference = [_row("full", 10, split, seed, e) for (split, seed), e in base_errors.items()]
    reference.append(_row("mosa", 10, 1, 1, base_errors[(1, 1)]))
    factor = [_row("full", 10, split, seed, e + 3.0) for (split, seed), e in base_errors.items() if seed == 1]
    factor.append(_row("encoder", 10, 1, 1, base_errors[(1, 1)]))
    _write_log(tmp_path / "reference" / "results.jsonl", reference)
    _write_log(tmp_path / "factor" / factor_log, factor)
    compare.main([str(tmp_path / "factor"), str(tmp_path / "reference")])
    lines = capsys.readouterr().out.splitlines()
    table = [line for line in lines if line.startswith("| ") and not line.startswith("| method")]
    assert len(table) == 1, lines
    without = np.mean([base_errors[(split, 1)].mean() for split in (1, 2)])
    assert table[0] == f"| full | 10 | 2 | {without:.2f} | {without + 3:.2f} | +3.00 [+3.00, +3.00]* | — |"


def test_compare_factor_refuses_a_folder_without_a_log(tmp_path):
    compare = _load_script("compare_factor")
    (tmp_path / "factor").mkdir()
    with pytest.raises(SystemExit, match="factor: no results.jsonl"):
        compare.main([str(tmp_path / "factor"), str(tmp_path)])
