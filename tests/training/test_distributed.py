"""Two CPU processes under torchrun (gloo): training stays in sync and evaluation covers each window once; the
command line leaves no process group behind."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.mark.slow
def test_two_process_torchrun_trains_in_sync_and_gathers_every_test_window_once(tiny_setup, tmp_path):
    config, data = tiny_setup  # builds the window cache once, before the workers start
    report = tmp_path / "report.json"
    worker = Path(__file__).with_name("distributed_worker.py")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PEFT_MOTION_CACHE": str(tmp_path / "cache")}
    command = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node",
        "2",
        str(worker),
        str(config.path),
        str(report),
    ]
    result = subprocess.run(command, check=False, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    outcome = json.loads(report.read_text())
    assert outcome["world_size"] == 2
    # 8 windows, 2 per device per step, 2 processes: 2 steps per epoch
    assert outcome["global_step"] == 4
    assert outcome["weights_in_sync"]
    assert outcome["num_predictions"] == outcome["num_test"] == len(data.target_test)
    assert outcome["test_ids"] == sorted(data.target_test.indices.tolist())
    assert outcome["metrics"]["test_min_ade_5"] > 0


@pytest.fixture
def process_group(tmp_path):
    """A one-process gloo group, as ``torchrun`` leaves one to the command it launches."""
    import torch.distributed as dist

    dist.init_process_group("gloo", init_method=f"file://{tmp_path / 'store'}", rank=0, world_size=1)
    yield dist
    if dist.is_initialized():
        dist.destroy_process_group()


@pytest.mark.parametrize("finishes", [True, False], ids=["finished", "error"])
def test_the_command_line_destroys_the_process_group_it_was_launched_in(process_group, tmp_path, finishes):
    from peft_motion.cli import main

    world = tmp_path / "world"
    argv = ["synth", "--out", str(world)] if finishes else ["benchmark", str(tmp_path / "missing.yaml")]
    assert main(argv) == (0 if finishes else 2)
    assert not process_group.is_initialized()
