"""An exclusive lock on an output folder, so that two runs never write into the same one.

The lock is ``fcntl.flock`` on ``<folder>/.peft-motion.lock``, which also records the holder's PID, host and start
time for the message the second run gets. The kernel drops the lock when its holder exits, however it exits, so a
lock file left by a dead (even SIGKILLed) process is simply taken over. Benchmark shards take that file's lock
*shared* (``LOCK_SH``): any number of shards hold it together, and a whole run (``LOCK_EX``) refuses while one does.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import json
import os
import socket
import time
from pathlib import Path
from typing import Self

from peft_motion.errors import OutputDirError


__all__ = ["LOCK_FILE", "OutputDirLock", "holding_output_dir", "shard_lock_name"]

LOCK_FILE = ".peft-motion.lock"


class OutputDirLock:
    """``with OutputDirLock(folder):`` holds ``folder`` for this process, or raises ``OutputDirError`` naming the
    holder's PID without waiting for it (at most 2 s for a holder that has not written its record yet; with
    ``wait``, blocks until the holder is done). ``name`` picks the lock file: a benchmark shard holds its own
    (``shard_lock_name``), beside the whole folder's ``LOCK_FILE``. ``shared`` holds it beside other shared holders,
    excluding only an exclusive one; a shared holder records nothing in the file (the file names the exclusive
    holder, for the message)."""

    def __init__(self, folder: str | os.PathLike, name: str = LOCK_FILE, wait: bool = False, shared: bool = False):
        self.folder = Path(folder)
        self.path = self.folder / name
        self.wait = wait
        self.shared = shared
        self._descriptor: int | None = None

    def __enter__(self) -> Self:
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            descriptor = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as error:
            raise OutputDirError(f"{self.folder}: cannot use it as the output folder: {error}") from None
        mode = fcntl.LOCK_SH if self.shared else fcntl.LOCK_EX
        try:
            fcntl.flock(descriptor, mode if self.wait else mode | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _wait_for_holder_record(descriptor, mode)
            if holder is not None:
                os.close(descriptor)
                raise OutputDirError(self._refusal(holder)) from None
        self._descriptor = descriptor
        if self.shared:  # no exclusive holder is alive: a record left in the file is a dead one's
            if _read_holder(descriptor):
                os.ftruncate(descriptor, 0)
            return self
        holder = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.strftime("%Y-%m-%d %H:%M:%S")}
        os.ftruncate(descriptor, 0)
        os.pwrite(descriptor, (json.dumps(holder) + "\n").encode(), 0)
        return self

    def _refusal(self, holder: dict) -> str:
        who = (
            f"PID {holder['pid']} on {holder.get('host', '?')}, since {holder.get('since', '?')}"
            if "pid" in holder
            else f"benchmark shards hold it shared: see their {self.folder}/.peft-motion.shard-*.lock"
        )
        return (
            f"{self.folder}: another run holds this output folder ({who}; lock file {self.path}); wait for it "
            "to finish or choose another output_dir"
        )

    def __exit__(self, *exc_info) -> None:
        if self._descriptor is not None:
            if not self.shared:
                os.ftruncate(self._descriptor, 0)
            os.close(self._descriptor)  # closing releases the flock
            self._descriptor = None


def _wait_for_holder_record(descriptor: int, mode: int, patience_s: float = 2.0) -> dict | None:
    """The record of the run that holds the lock, or ``None`` once this process got the lock after all. An exclusive
    holder writes its record just after taking the lock, so an empty file (or a dead process's record, left by a
    killed run) is read again for ``patience_s`` (and the lock tried again, in case the holder has left) before it is
    taken for shards, which record nothing."""
    deadline = time.monotonic() + patience_s
    while True:
        holder = _read_holder(descriptor)
        if _names_a_live_run(holder) or time.monotonic() > deadline:
            return holder
        time.sleep(0.02)
        try:
            fcntl.flock(descriptor, mode | fcntl.LOCK_NB)
        except BlockingIOError:
            continue
        return None


def _names_a_live_run(holder: dict) -> bool:
    """Whether ``holder`` names a process that may be running (one on another host cannot be checked)."""
    if "pid" not in holder:
        return False
    if holder.get("host") != socket.gethostname():
        return True
    try:
        os.kill(int(holder["pid"]), 0)
    except (ProcessLookupError, ValueError, OverflowError):
        return False
    except PermissionError:  # alive, another user's
        pass
    return True


def _read_holder(descriptor: int) -> dict:
    try:
        holder = json.loads(os.pread(descriptor, 4096, 0).decode() or "{}")
    except ValueError:
        return {}
    return holder if isinstance(holder, dict) else {}


def shard_lock_name(shard: tuple[int, int]) -> str:
    """The lock file of shard ``(k, n)`` of a benchmark."""
    return f".peft-motion.shard-{shard[0]}-of-{shard[1]}.lock"


def holding_output_dir(function):
    """Decorate ``function(config, ..., shard=None)`` to run holding ``config.output_dir``'s lock (by the launch's
    main process only: the other processes of a ``torchrun`` launch share its folder). A shard (``shard=(k, n)``)
    holds its own lock and the folder's shared, so it refuses while a whole run holds the folder (or while the same
    shard runs) but not beside other shards; a whole run refuses while any shard runs."""

    @functools.wraps(function)
    def run(config, *args, shard: tuple[int, int] | None = None, **kwargs):
        from accelerate import PartialState

        if not PartialState().is_main_process:
            return function(config, *args, shard=shard, **kwargs)
        folder = Path(config.output_dir)
        with contextlib.ExitStack() as held:
            if shard:
                held.enter_context(OutputDirLock(folder, shard_lock_name(shard)))
            held.enter_context(OutputDirLock(folder, LOCK_FILE, shared=shard is not None))
            return function(config, *args, shard=shard, **kwargs)

    return run
