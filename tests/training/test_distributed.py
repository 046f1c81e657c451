"""Two CPU processes under torchrun (gloo): training stays in sync and evaluation covers each window once."""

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
