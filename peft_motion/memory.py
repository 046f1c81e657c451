"""Keep freed memory in the process heap while a model trains or forecasts (glibc ``malloc`` on Linux).

glibc serves every request above its mmap threshold (32 MiB at most) with a fresh ``mmap`` and unmaps it on
``free``. A Y-Net step allocates and frees dozens of such tensors (one 32-channel map of 10 agents at 256×256 is
42 MB in bf16), so each step pays the kernel for zeroing every 4 KiB page of them again on first touch. On the
2-core AMX machine a bf16 MoSA step at 256×256 took 1.01 s with glibc's defaults and 0.68 s with the heap kept
(``bench/bench_precision.py``, column ``heap x``: 1.05-1.48x in two runs). Inside :func:`keep_freed_memory`
large blocks come from the heap and freed ones stay there for the next step; on leaving the outermost one, glibc's
defaults come back and the heap is trimmed, which returns the memory to the system. glibc's sliding mmap threshold
stays where it was by then.

It is a no-op (the context yields False) elsewhere than glibc, and when the environment already sets glibc's
malloc options (``MALLOC_MMAP_MAX_``, ``MALLOC_TRIM_THRESHOLD_``, ``MALLOC_MMAP_THRESHOLD_``, ``MALLOC_TOP_PAD_``,
or ``glibc.malloc`` tunables in ``GLIBC_TUNABLES``): those are the user's choice. An allocator preloaded in place of
glibc's (jemalloc, tcmalloc) is not affected either way.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import platform
import threading
from functools import cache


__all__ = ["keep_freed_memory", "keeping_freed_memory"]

_M_TRIM_THRESHOLD, _M_MMAP_MAX = -1, -4  # mallopt parameters, <malloc.h>
_KEEP = {_M_MMAP_MAX: 0, _M_TRIM_THRESHOLD: 2**31 - 1}
_GLIBC_DEFAULTS = {_M_MMAP_MAX: 65536, _M_TRIM_THRESHOLD: 128 * 1024}
_USER_SETTINGS = ("MALLOC_MMAP_MAX_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_MMAP_THRESHOLD_", "MALLOC_TOP_PAD_")

_lock = threading.Lock()
_depth = 0


@cache
def _glibc() -> ctypes.CDLL | None:
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return None
    try:
        return ctypes.CDLL("libc.so.6")
    except OSError:
        return None


def _user_configured_malloc() -> bool:
    return any(name in os.environ for name in _USER_SETTINGS) or "glibc.malloc." in os.environ.get(
        "GLIBC_TUNABLES", ""
    )


def _set(options: dict[int, int]) -> None:
    libc = _glibc()
    for parameter, value in options.items():
        if libc.mallopt(parameter, value) != 1:
            raise OSError(f"mallopt({parameter}, {value}) failed")


def keeping_freed_memory() -> bool:
    """Whether a :func:`keep_freed_memory` context is active in this process."""
    return _depth > 0


@contextlib.contextmanager
def keep_freed_memory(enabled: bool = True):
    """Within the context, large allocations reuse the heap instead of fresh ``mmap`` pages; nests, and yields
    whether it is active (False when disabled, off glibc, or when the environment configures glibc's malloc)."""
    global _depth
    if not enabled or _glibc() is None or _user_configured_malloc():
        yield keeping_freed_memory()
        return
    with _lock:
        if _depth == 0:
            _set(_KEEP)
        _depth += 1
    try:
        yield True
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                _set(_GLIBC_DEFAULTS)
                _glibc().malloc_trim(0)
