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


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs Linux /proc to find the worker processes")
def test_sigterm_stops_every_worker_and_logs_finished_runs(tiny_experiment, tmp_path):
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
    while time.time() < deadline and not (log.is_file() and log.read_text().count("\n") >= 2):
        assert process.poll() is None, process.stderr.read().decode()[-2000:]
        time.sleep(0.2)
    descendants = _children(process.pid)
    assert descendants, "the benchmark runs its runs in worker processes"
    process.send_signal(signal.SIGTERM)
    process.wait(timeout=30)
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
