"""An exclusive lock on an output folder, so that two runs never write into the same one.

The lock is ``fcntl.flock`` on ``<folder>/.peft-motion.lock``, which also records the holder's PID, host and start
time for the message the second run gets. The kernel drops the lock when its holder exits, however it exits, so a
lock file left by a dead (even SIGKILLed) process is simply taken over.
"""

from __future__ import annotations

import fcntl
import functools
import json
import os
import socket
import time
from contextlib import nullcontext
from pathlib import Path
from typing import Self

from peft_motion.errors import OutputDirError


__all__ = ["LOCK_FILE", "OutputDirLock", "holding_output_dir"]

LOCK_FILE = ".peft-motion.lock"


class OutputDirLock:
    """``with OutputDirLock(folder):`` holds ``folder`` for this process, or raises ``OutputDirError`` naming the
    holder's PID at once (no waiting)."""

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder)
        self.path = self.folder / LOCK_FILE
        self._descriptor: int | None = None

    def __enter__(self) -> Self:
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            descriptor = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as error:
            raise OutputDirError(f"{self.folder}: cannot use it as the output folder: {error}") from None
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_holder(descriptor)
            os.close(descriptor)
            raise OutputDirError(
                f"{self.folder}: another run holds this output folder (PID {holder.get('pid', '?')} on "
                f"{holder.get('host', '?')}, since {holder.get('since', '?')}; lock file {self.path}); wait for it "
                "to finish or choose another output_dir"
            ) from None
        holder = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.strftime("%Y-%m-%d %H:%M:%S")}
        os.ftruncate(descriptor, 0)
        os.pwrite(descriptor, (json.dumps(holder) + "\n").encode(), 0)
        self._descriptor = descriptor
        return self

    def __exit__(self, *exc_info) -> None:
        if self._descriptor is not None:
            os.ftruncate(self._descriptor, 0)
            os.close(self._descriptor)  # closing releases the flock
            self._descriptor = None


def _read_holder(descriptor: int) -> dict:
    try:
        holder = json.loads(os.pread(descriptor, 4096, 0).decode() or "{}")
    except ValueError:
        return {}
    return holder if isinstance(holder, dict) else {}


def holding_output_dir(function):
    """Decorate ``function(config, ...)`` to run holding ``config.output_dir``'s lock (by the launch's main process
    only: the other processes of a ``torchrun`` launch share its folder)."""

    @functools.wraps(function)
    def run(config, *args, **kwargs):
        from accelerate import PartialState

        with OutputDirLock(config.output_dir) if PartialState().is_main_process else nullcontext():
            return function(config, *args, **kwargs)

    return run
