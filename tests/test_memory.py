"""keep_freed_memory: large allocations reuse the heap inside the context, and the memory goes back after it."""

import resource

import pytest
import torch

from peft_motion import memory


glibc_only = pytest.mark.skipif(memory._glibc() is None, reason="keep_freed_memory acts on glibc's malloc only")

# Larger than glibc's largest mmap threshold (32 MiB) and than any free block other tests leave in the heap, so
# that with glibc's defaults each allocation is a fresh mmap whose every page faults.
MAP_BYTES = 192 * 2**20
PAGES = MAP_BYTES // 4096


@pytest.fixture(autouse=True)
def _no_user_malloc_settings(monkeypatch):
    for name in (*memory._USER_SETTINGS, "GLIBC_TUNABLES"):
        monkeypatch.delenv(name, raising=False)


def _page_faults_per_allocation(warmup: int = 3, counted: int = 16) -> float:
    """Minor page faults of filling a fresh MAP_BYTES tensor, per allocation, once ``warmup`` of them have been made
    and freed (the allocator's steady state)."""
    for _ in range(warmup):
        torch.ones(MAP_BYTES // 4)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(counted):
        torch.ones(MAP_BYTES // 4)
    return (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / counted


def _resident_bytes() -> int:
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * resource.getpagesize()


@glibc_only
def test_inside_the_context_freed_pages_are_reused():
    with memory.keep_freed_memory() as active:
        assert active and memory.keeping_freed_memory()
        assert _page_faults_per_allocation() < PAGES / 2  # glibc by default: PAGES, a fresh mmap each time
    assert not memory.keeping_freed_memory()


@glibc_only
def test_leaving_the_context_returns_the_kept_memory_to_the_system():
    with memory.keep_freed_memory():
        blocks = [torch.ones(MAP_BYTES // 4) for _ in range(2)]
        del blocks
        kept = _resident_bytes()
    assert _resident_bytes() < kept - MAP_BYTES  # malloc_trim gave the free heap back


@glibc_only
def test_contexts_nest_and_only_the_outermost_restores_the_defaults(monkeypatch):
    calls = []
    monkeypatch.setattr(memory, "_set", calls.append)
    with memory.keep_freed_memory():
        with memory.keep_freed_memory() as inner:
            assert inner
        assert memory.keeping_freed_memory() and calls == [memory._KEEP]
        with memory.keep_freed_memory(enabled=False) as disabled_inside:
            assert disabled_inside  # the outer context still is
    assert not memory.keeping_freed_memory() and calls == [memory._KEEP, memory._GLIBC_DEFAULTS]


@glibc_only
def test_defaults_come_back_when_the_body_raises(monkeypatch):
    calls = []
    monkeypatch.setattr(memory, "_set", calls.append)
    with pytest.raises(RuntimeError, match="boom"), memory.keep_freed_memory():
        raise RuntimeError("boom")
    assert not memory.keeping_freed_memory() and calls == [memory._KEEP, memory._GLIBC_DEFAULTS]


@pytest.mark.parametrize(
    "name, value",
    [("MALLOC_MMAP_MAX_", "65536"), ("MALLOC_TRIM_THRESHOLD_", "0"), ("GLIBC_TUNABLES", "glibc.malloc.mmap_max=0")],
)
def test_the_users_own_malloc_settings_are_left_alone(monkeypatch, name, value):
    monkeypatch.setenv(name, value)
    calls = []
    monkeypatch.setattr(memory, "_set", calls.append)
    with memory.keep_freed_memory() as active:
        assert not active and not memory.keeping_freed_memory()
    assert calls == []


def test_disabled_or_off_glibc_it_does_nothing(monkeypatch):
    calls = []
    monkeypatch.setattr(memory, "_set", calls.append)
    with memory.keep_freed_memory(enabled=False) as active:
        assert not active
    monkeypatch.setattr(memory, "_glibc", lambda: None)
    with memory.keep_freed_memory() as active:
        assert not active
    assert calls == []
