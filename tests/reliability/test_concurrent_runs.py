"""Issue 27, item 1: one benchmark per output folder (an exclusive lock naming the holder's PID, a dead holder's
lock taken over) and never a duplicate row in ``results.jsonl``. With real processes, bounded by timeouts."""

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter

import pytest

from peft_motion.errors import OutputDirError
from peft_motion.training.benchmark.lock import LOCK_FILE, OutputDirLock
from peft_motion.training.benchmark.results import ResultsLog


HOLD = "import sys, time; from peft_motion.training.benchmark.lock import OutputDirLock\nwith OutputDirLock(sys.argv[1]):\n    print('held', flush=True); time.sleep(120)\n"


def _holder(folder):
    process = subprocess.Popen([sys.executable, "-c", HOLD, str(folder)], stdout=subprocess.PIPE, text=True)
    assert process.stdout.readline().strip() == "held"
    return process


def test_a_held_folder_is_refused_at_once_naming_the_holder_pid(tmp_path):
    holder = _holder(tmp_path / "out")
    try:
        start = time.monotonic()
        pattern = rf"another run holds this output folder \(PID {holder.pid} "
        with pytest.raises(OutputDirError, match=pattern), OutputDirLock(tmp_path / "out"):
            pass
        assert time.monotonic() - start < 5
    finally:
        holder.kill()
        holder.wait(timeout=30)


def test_the_lock_of_a_killed_holder_is_taken_over(tmp_path):
    holder = _holder(tmp_path / "out")
    holder.send_signal(signal.SIGKILL)
    holder.wait(timeout=30)
    assert str(holder.pid) in (tmp_path / "out" / LOCK_FILE).read_text()  # the dead holder's record is still there
    with OutputDirLock(tmp_path / "out") as lock:
        assert json.loads(lock.path.read_text())["pid"] == os.getpid()
    with OutputDirLock(tmp_path / "out"):  # released on leaving
        pass


def test_a_row_already_logged_with_the_same_settings_is_not_appended_again(tmp_path):
    log = ResultsLog(tmp_path / "results.jsonl")
    row = {"method": "full", "n_target": 4, "seed": 1, "metrics": {"min_ade_5": 1.0}, "settings": "abc"}
    log.append(row)
    with pytest.warns(UserWarning, match="full/n4/seed1 with settings abc is already logged"):
        log.append(row)
    log.append({**row, "settings": "other"})  # other settings: a new row
    assert len(log.path.read_text().splitlines()) == 2


@pytest.mark.slow
def test_two_benchmarks_on_one_output_dir_started_together(tiny_experiment, tmp_path):
    env = {**os.environ, "PEFT_MOTION_CACHE": str(tmp_path / "cache")}
    command = [sys.executable, "-m", "peft_motion.cli", "benchmark", str(tiny_experiment)]
    first, second = (
        subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        for _ in range(2)
    )
    try:
        outcomes = {process.pid: (process.wait(timeout=600), process.stderr.read()) for process in (first, second)}
    finally:
        for process in (first, second):
            process.kill()
    codes = sorted(code for code, _ in outcomes.values())
    assert codes == [0, 2], outcomes
    winner = next(pid for pid, (code, _) in outcomes.items() if code == 0)
    refused = next(err for code, err in outcomes.values() if code == 2)
    line = [line for line in refused.splitlines() if line.startswith("peft-motion benchmark: error: ")]
    assert line and f"PID {winner}" in line[0] and "Traceback" not in refused
    rows = [json.loads(line) for line in (tmp_path / "out" / "results.jsonl").read_text().splitlines() if line]
    counts = Counter((row["method"], row["n_target"], row["seed"], row["settings"]) for row in rows)
    assert len(rows) == 4 and max(counts.values()) == 1
