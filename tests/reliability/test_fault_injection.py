"""Issue 10, fault injection: a benchmark killed (SIGKILL, no cleanup) at points through pretraining, adaptation and
the writing of its table and plots, then rerun each time, ends with the table of an uninterrupted run."""

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest


def _pretraining_checkpoint(out: Path) -> bool:
    return any((out / "pretrained").glob("checkpoint-*"))


def _pretrained_model(out: Path) -> bool:
    return (out / "pretrained" / "model" / "model.safetensors").is_file()


def _logged(count: int):
    def reached(out: Path) -> bool:
        log = out / "results.jsonl"
        return log.is_file() and log.read_text().count("\n") >= count

    reached.__name__ = f"{count}_runs_logged"
    return reached


def _adaptation_checkpoint(out: Path) -> bool:
    return any((out / "runs").glob("*/n*/seed*/checkpoint-*"))


def _table_written(out: Path) -> bool:
    return (out / "table.md").is_file()


# In the order a benchmark reaches them: mid-pretraining, pretraining done, the first runs logged, mid-adaptation,
# more runs logged, the table written (the plots come after it).
KILL_POINTS = [
    _pretraining_checkpoint,
    _pretrained_model,
    _logged(1),
    _adaptation_checkpoint,
    _logged(3),
    _table_written,
]


def _benchmark(config: Path, out: Path, env: dict, kill_when=None, rng=None) -> str:
    """Run the benchmark in a new process group; with ``kill_when``, SIGKILL it once that point is reached (after a
    random pause of up to 0.3 s). Returns 'killed' or 'finished'."""
    command = [sys.executable, "-m", "peft_motion.cli", "benchmark", str(config), "--output-dir", str(out)]
    process = subprocess.Popen(
        command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True
    )
    deadline = time.time() + 600
    while process.poll() is None and time.time() < deadline:
        if kill_when is not None and kill_when(out):
            time.sleep(rng.uniform(0, 0.3))
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
            return "killed"
        time.sleep(0.05)
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGKILL)
        pytest.fail(f"benchmark did not finish in time: {process.stderr.read().decode()[-2000:]}")
    assert process.returncode == 0, process.stderr.read().decode()[-3000:]
    return "finished"


@pytest.mark.slow
def test_benchmark_killed_at_six_points_and_rerun_gives_the_uninterrupted_table(tiny_experiment, tmp_path):
    config = tiny_experiment.with_name("faults.yaml")
    config.write_text(tiny_experiment.read_text().replace("seeds: [1]", "seeds: [1, 2]"))
    env = {**os.environ, "PEFT_MOTION_CACHE": str(tmp_path / "cache")}
    reference = tmp_path / "reference"
    assert _benchmark(config, reference, env) == "finished"

    faulty, rng = tmp_path / "faulty", random.Random(10)
    outcomes = []
    for point in KILL_POINTS:
        outcomes.append((point.__name__, _benchmark(config, faulty, env, kill_when=point, rng=rng)))
    while _benchmark(config, faulty, env) != "finished":
        pass
    killed = [name for name, outcome in outcomes if outcome == "killed"]
    assert len(killed) >= 5, outcomes  # a point the benchmark finished before is not a kill
    assert (faulty / "table.md").read_text() == (reference / "table.md").read_text()
    rows = (faulty / "results.jsonl").read_text().splitlines()
    assert len(rows) == len(set(rows)) == len((reference / "results.jsonl").read_text().splitlines())
    assert sorted(p.name for p in (faulty / "plots").iterdir()) == sorted(
        p.name for p in (reference / "plots").iterdir()
    )
