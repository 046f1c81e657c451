"""bench/bench_l5_closed_loop.py runs on the real scene at its smallest size and prints every row it promises."""

import os
from pathlib import Path

import pytest
from test_bench_scripts import RATIO, run_bench


REAL_ZARR = Path(os.environ.get("PEFT_MOTION_DATA_ROOT", Path(__file__).resolve().parents[2] / "shared" / "data"))
REAL_ZARR = REAL_ZARR / "l5" / "single_scene.zarr"


@pytest.mark.real_data
@pytest.mark.parametrize("lanes", ["0", "8"])
def test_bench_l5_closed_loop_reports_steps_per_second_and_ratios(lanes):
    if not REAL_ZARR.is_dir():
        pytest.skip(f"real Level 5 sample not found at {REAL_ZARR} (set PEFT_MOTION_DATA_ROOT)")
    out = run_bench("bench_l5_closed_loop.py", "--steps", "2", "--repeats", "1", "--lanes", lanes, "--threads", "1")
    assert f"2 steps per unroll, lanes {lanes}" in out and "simulated steps/s)" in out
    for label in ("step vs planner forward", "non-planner part vs forward", "non-planner part vs dataset item"):
        line = next(row for row in out.splitlines() if row.startswith(label))
        best, median = (float(v) for v in RATIO.search(line).groups())
        assert 0 < best <= median
