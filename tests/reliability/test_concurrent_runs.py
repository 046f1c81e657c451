"""Issue 27, item 1: one benchmark per output folder (an exclusive lock naming the holder's PID, a dead holder's
lock taken over) and never a duplicate row in ``results.jsonl``. With real processes, bounded by timeouts."""

import json
import os
import signal
import socket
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


LATE_RECORD = (
    "import fcntl, json, os, socket, sys, time\n"
    "descriptor = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT)\n"
    "fcntl.flock(descriptor, fcntl.LOCK_EX)\n"
    "print('held', flush=True); time.sleep(0.5)\n"
    "record = json.dumps({'pid': os.getpid(), 'host': socket.gethostname(), 'since': 'now'})\n"
    "os.ftruncate(descriptor, 0); os.pwrite(descriptor, record.encode(), 0); time.sleep(120)\n"
)


@pytest.mark.parametrize("left_in_the_file", ["nothing", "a dead run's record"])
def test_a_holder_caught_before_it_wrote_its_record_is_still_named(tmp_path, left_in_the_file):
    """The holder takes the lock, then writes its PID: a run refused in between waits for the record (the CI failure
    of two benchmarks started together named no PID) instead of reading an empty or a dead run's file."""
    folder = tmp_path / "out"
    folder.mkdir()
    if left_in_the_file != "nothing":
        dead = subprocess.Popen([sys.executable, "-c", "pass"])
        dead.wait(timeout=30)
        (folder / LOCK_FILE).write_text(json.dumps({"pid": dead.pid, "host": socket.gethostname(), "since": "then"}))
    holder = subprocess.Popen([sys.executable, "-c", LATE_RECORD, str(folder / LOCK_FILE)], stdout=subprocess.PIPE)
    try:
        assert holder.stdout.readline().strip() == b"held"
        with pytest.raises(OutputDirError, match=rf"\(PID {holder.pid} on "), OutputDirLock(folder):
            pass
    finally:
        holder.kill()
        holder.wait(timeout=30)


def test_a_shard_clears_a_dead_runs_record(tmp_path):
    (tmp_path / LOCK_FILE).write_text(json.dumps({"pid": 1 << 30, "host": socket.gethostname(), "since": "then"}))
    with OutputDirLock(tmp_path, shared=True):
        assert (tmp_path / LOCK_FILE).read_text() == ""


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
