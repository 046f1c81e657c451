"""Issue 10, item 4: SIGTERM to a benchmark with worker processes stops them all and logs every finished run."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest


def _children(pid: int) -> set[int]:
    """Every live descendant of ``pid`` (Linux /proc)."""
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            parents[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _benchmark_with_workers(tiny_experiment, tmp_path, rows: int):
    """A 2-worker benchmark in a subprocess, once ``rows`` runs are logged: ``(process, log, its descendants)``."""
    config = tiny_experiment.with_name("workers.yaml")
    config.write_text(tiny_experiment.read_text().replace("seeds: [1]", "seeds: [1, 2, 3]") + "workers: 2\n")
    log = tmp_path / "out" / "results.jsonl"
    env = {**os.environ, "PEFT_MOTION_CACHE": str(tmp_path / "cache")}
    process = subprocess.Popen(
        [sys.executable, "-m", "peft_motion.cli", "benchmark", str(config)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.time() + 300
    while time.time() < deadline and not (log.is_file() and log.read_text().count("\n") >= rows):
        assert process.poll() is None, process.stderr.read().decode()[-2000:]
        time.sleep(0.2)
    descendants = _children(process.pid)
    assert len(descendants) >= 2, "the benchmark runs its runs in worker processes"
    return process, log, descendants


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs Linux /proc to find the worker processes")
def test_sigterm_stops_every_worker_and_logs_finished_runs(tiny_experiment, tmp_path):
    process, log, descendants = _benchmark_with_workers(tiny_experiment, tmp_path, rows=2)
    process.send_signal(signal.SIGTERM)
    process.wait(timeout=30)
    err = process.stderr.read().decode()
    assert "Traceback" not in err and "peft-motion benchmark: error: interrupted by signal 15 (SIGTERM)" in err
    time.sleep(10)
    assert not [pid for pid in descendants if _alive(pid)]
    rows = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    logged = {(row["method"], row["n_target"], row["seed"]) for row in rows}
    finished = {
        (d.parent.parent.name, int(d.parent.name[1:]), int(d.name[4:]))
        for d in (tmp_path / "out" / "runs").glob("*/n*/seed*")
        if (d / "model").is_dir()
    }
    assert finished <= logged


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs Linux /proc to find the worker processes")
def test_sigkill_of_the_benchmark_leaves_no_worker_behind(tiny_experiment, tmp_path):
    """Issue 27, item 2: SIGKILL runs no cleanup in the parent; its spawn workers (and with them the resource
    tracker) notice it is gone and exit promptly instead of running on re-parented to PID 1."""
    process, _, descendants = _benchmark_with_workers(tiny_experiment, tmp_path, rows=1)
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=30)
    deadline = time.time() + 30
    while time.time() < deadline and [pid for pid in descendants if _alive(pid)]:
        time.sleep(0.5)
    left = [pid for pid in descendants if _alive(pid)]
    for pid in left:  # do not leave them running past the test
        os.kill(pid, signal.SIGKILL)
    assert not left, f"still running 30 s after the parent's SIGKILL: {left}"
