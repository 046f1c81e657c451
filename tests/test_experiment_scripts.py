"""The experiment scripts (``experiments/*.sh``) issue only commands the CLI accepts, on configs that load with their
``--set`` overrides, and a step that reads a model reads one an earlier step of the same script writes."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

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
