"""Level 5 closed-loop unroll speed: simulated steps per second on the real scene, per step vs one planner forward.

    python bench/bench_l5_closed_loop.py [--zarr ../shared/data/l5/single_scene.zarr] [--steps 60] [--repeats 3]
        [--lanes 40] [--threads 2]

The planner is a randomly initialised ViT-Tiny (5 channels, 224 px, the authors' raster). Baselines measured in the
same run: one planner forward (batch 1, no grad), and one open-loop `L5RasterDataset` item (zarr reads included).
The unroll's step is split into the planner's forward (timed inside the policy) and the rest (rasterization from the
in-memory scene copy, collision checks, bookkeeping). ``--lanes`` draws a generated lane map along the logged ego
path (the shared folder's semantic_map.pb is l5kit's 40-byte mock with no geo-frame, refused by the loader), so
the semantic rasterizer's cost is in the step; 0 leaves the semantic channels empty.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import torch

from peft_motion.data.l5 import L5RasterDataset, open_zarr
from peft_motion.data.l5_map import SemanticRasterizer, load_semantic_map, world_to_ecef_at, write_semantic_map
from peft_motion.models.vit_l5 import ViTPlanner, ViTPlannerConfig
from peft_motion.training.datasets.closed_loop import closed_loop_unroll


DEFAULT_ROOT = Path(os.environ.get("PEFT_MOTION_DATA_ROOT", Path(__file__).resolve().parents[2] / "shared" / "data"))
ORIGIN = (37.43, -122.15)  # any; the generated map's world frame is ENU there and its coordinates are the zarr's


def lane_map(zarr_path: Path, count: int, folder: Path):
    """``count`` lanes of 3.6 m width along the logged ego path, as a `SemanticMap` in the zarr's world frame."""
    xy = open_zarr(zarr_path).ego_translations()[:, :2]
    chunks = np.array_split(np.arange(len(xy)), count)
    lanes = []
    for chunk in chunks:
        path = xy[chunk[0] : chunk[-1] + 2]
        heading = np.diff(path, axis=0, append=path[-1:] + (path[-1:] - path[-2:-1]))
        normal = (
            np.stack([-heading[:, 1], heading[:, 0]], 1) / np.maximum(np.linalg.norm(heading, axis=1), 1e-6)[:, None]
        )
        lanes.append((path + 1.8 * normal, path - 1.8 * normal))
    pb = write_semantic_map(folder / "lanes.pb", ORIGIN, lanes=lanes)
    return load_semantic_map(pb, world_to_ecef_at(*ORIGIN))


def median_time(function, repeats: int) -> tuple[float, float]:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times), statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--zarr", type=Path, default=DEFAULT_ROOT / "l5" / "single_scene.zarr")
    parser.add_argument("--steps", type=int, default=60, help="planner steps per unroll")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--lanes", type=int, default=40, help="generated lanes along the ego path (0: no map)")
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    if not args.zarr.is_dir():
        raise SystemExit(f"No Level 5 zarr at {args.zarr}; pass --zarr or set PEFT_MOTION_DATA_ROOT.")
    if args.threads:
        torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as folder:
        renderer = SemanticRasterizer(lane_map(args.zarr, args.lanes, Path(folder))) if args.lanes else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        rasters = L5RasterDataset(args.zarr, semantic_renderer=renderer)
    planner = ViTPlanner(ViTPlannerConfig(in_channels=rasters.num_channels)).eval()
    image = rasters[0]["image"][None]
    print(f"{args.zarr}: {len(rasters)} frames; {args.steps} steps per unroll, lanes {args.lanes}, "
          f"torch threads {torch.get_num_threads()}")  # fmt: skip

    with torch.no_grad():
        planner(image=image)  # warm-up
        forward = median_time(lambda: planner(image=image), args.repeats * 5)
    item = median_time(lambda: rasters[args.steps // 2], args.repeats * 5)
    spent = []

    def policy(batch):
        start = time.perf_counter()
        with torch.no_grad():
            output = planner(image=batch["image"])
        spent.append(time.perf_counter() - start)
        return output.positions, output.yaws

    unroll_times, planner_times = [], []
    for _ in range(args.repeats):
        spent.clear()
        start = time.perf_counter()
        (rollout,) = closed_loop_unroll(policy, rasters, num_steps=args.steps)
        unroll_times.append(time.perf_counter() - start)
        planner_times.append(sum(spent))
    steps = rollout.steps
    per_step = [t / steps for t in unroll_times]
    rest = [(t - p) / steps for t, p in zip(unroll_times, planner_times)]
    print(f"planner forward (batch 1)         {forward[1] * 1e3:8.1f} ms  (best {forward[0] * 1e3:.1f})")
    print(f"open-loop dataset item            {item[1] * 1e3:8.1f} ms  (best {item[0] * 1e3:.1f})")
    print(f"unroll step                       {statistics.median(per_step) * 1e3:8.1f} ms  "
          f"({steps / statistics.median(unroll_times):.2f} simulated steps/s)")  # fmt: skip
    print(f"  of which not the planner        {statistics.median(rest) * 1e3:8.1f} ms")
    for label, values, base in (
        ("step vs planner forward", per_step, forward[1]),
        ("non-planner part vs forward", rest, forward[1]),
        ("non-planner part vs dataset item", rest, item[1]),
    ):
        ratios = [v / base for v in values]
        print(f"{label:<34}ratio best {min(ratios):.2f}  median {statistics.median(ratios):.2f}")


if __name__ == "__main__":
    main()
