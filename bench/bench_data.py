"""SDD reading speed: windows/s over all shared SDD videos, cold (parsing) and cached, and batch assembly.

    python bench/bench_data.py [--root ../shared/data/sdd] [--repeats 5]

Cold = `load_windows(cache_dir=None)` (parse + window every file); first = cold plus writing the cache;
cached = reading the per-video npz entries. Also times the collator on whole-scene batches of 8.
"""

from __future__ import annotations

import argparse
import functools
import os
import statistics
import tempfile
import time
from pathlib import Path

import torch

from peft_motion.data.datasets import SceneGroupedBatchSampler, TrajectoryDataset
from peft_motion.data.scenes import SceneMaps
from peft_motion.data.sdd import LONG_TERM, SHORT_TERM, find_annotation_files, load_windows


DEFAULT_ROOT = Path(os.environ.get("PEFT_MOTION_DATA_ROOT", Path(__file__).resolve().parents[2] / "shared" / "data"))


def timed(function, repeats: int) -> tuple[float, object]:
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=DEFAULT_ROOT / "sdd")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--batches", type=int, default=20, help="whole-scene batches to collate")
    args = parser.parse_args()
    if not (args.root / "annotations").is_dir():
        raise SystemExit(f"No SDD annotations under {args.root}; pass --root or set PEFT_MOTION_DATA_ROOT.")
    files = find_annotation_files(args.root)
    rows = sum(path.read_bytes().count(b"\n") for path in files.values())
    print(f"{len(files)} SDD videos, {rows} annotation rows, torch threads {torch.get_num_threads()}")
    for name, settings in (("short term 8+12", SHORT_TERM), ("long term 5+30", LONG_TERM)):
        load = functools.partial(load_windows, args.root, **settings)
        cold, windows = timed(functools.partial(load, cache_dir=None), args.repeats)
        with tempfile.TemporaryDirectory() as cache_dir:
            first, _ = timed(functools.partial(load, cache_dir=cache_dir), 1)
            cached, again = timed(functools.partial(load, cache_dir=cache_dir), args.repeats)
        assert again == windows
        n = len(windows)
        print(
            f"{name}: {n} windows | cold {cold * 1e3:.0f} ms ({n / cold:,.0f} windows/s, {rows / cold:,.0f} rows/s)"
            f" | first (cold + cache write) {first * 1e3:.0f} ms | cached {cached * 1e3:.1f} ms"
            f" ({n / cached:,.0f} windows/s) | cached/cold speed-up x{cold / cached:.1f}"
        )

    windows = load_windows(args.root, cache_dir=None)
    with_masks = [sid for sid in sorted(set(windows.scene_id)) if (args.root / "masks" / f"{sid}_mask.png").exists()]
    windows = windows.select(windows.filter(scenes=with_masks))
    dataset = TrajectoryDataset(windows, SceneMaps.sdd(args.root, with_masks))
    collate = dataset.collate_fn
    batches = list(SceneGroupedBatchSampler(dataset.group_ids, 8))[: args.batches]
    for sid in with_masks:  # build the scene maps outside the timing
        dataset.scene_maps[sid]
    start = time.perf_counter()
    for batch in batches:
        collate([dataset[i] for i in batch])
    elapsed = time.perf_counter() - start
    samples = sum(len(b) for b in batches)
    print(
        f"whole-scene batches of 8 ({len(with_masks)} videos with masks): {len(batches)} batches in {elapsed:.2f} s"
        f" ({samples / elapsed:,.0f} samples/s, {elapsed / len(batches) * 1e3:.0f} ms/batch)"
    )


if __name__ == "__main__":
    main()
