"""The bench/ scripts run end to end at their smallest sizes and print every row they promise."""

import re
import subprocess
import sys
from pathlib import Path

import pytest


BENCH = Path(__file__).resolve().parents[1] / "bench"
RATIO = re.compile(r"ratio best (\d+\.\d+)\s+median (\d+\.\d+)")


def run_bench(script: str, *args: str) -> str:
    result = subprocess.run(
        [sys.executable, str(BENCH / script), *args], capture_output=True, text=True, timeout=600, check=False
    )
    assert result.returncode == 0, result.stderr[-2000:]
    return result.stdout


def test_bench_adapters_reports_step_floor_and_inference_ratios_in_both_layouts_and_precisions():
    out = run_bench(
        "bench_adapters.py", "--size", "32x64", "--batch", "2", "--repeats", "1", "--infer-repeats", "1",
        "--threads", "1", "--malloc", "glibc",
    )  # fmt: skip
    assert "size=32x64" in out and "malloc=glibc" in out
    for layout in ("contiguous", "channels_last"):
        for precision in ("fp32", "bf16"):
            section = out.split(f"-- layout {layout}, {precision}:")[1].split("--")[0]
            for label in (
                "MoSA step vs full FT",
                "floor step vs full FT",
                "merged MoSA vs base",
                "unmerged MoSA vs base",
            ):
                line = next(row for row in section.splitlines() if row.startswith(label))
                best, median = (float(v) for v in RATIO.search(line).groups())
                assert 0 < best and 0 < median
            above = next(row for row in section.splitlines() if row.startswith("MoSA above floor"))
            assert re.search(r"best [+-]\d+\.\d{3}\s+median [+-]\d+\.\d{3}\s+\(target <= \+0\.03\)", above), above
    assert "(8,190 trainable)" in out  # r=1 on the nine encoder convs, the count


def test_bench_ynet_times_both_modes_in_both_layouts():
    out = run_bench(
        "bench_ynet.py", "--sizes", "32x32", "--batch", "1", "--repeats", "1", "--models", "ynet", "--threads", "1"
    )
    rows = [row.split() for row in out.splitlines() if row.startswith("ynet ")]
    assert [(row[2], row[3]) for row in rows] == [
        ("forward", "contiguous"),
        ("forward", "channels_last"),
        ("forward+backward", "contiguous"),
        ("forward+backward", "channels_last"),
    ]
    assert all(float(row[4]) > 0 for row in rows) and {row[-1] for row in rows[::2]} == {"1.00"}


def test_bench_inference_times_predict_against_per_goal_fp32_decoding():
    out = run_bench(
        "bench_inference.py", "--size", "32x64", "--batch", "2", "--goals", "3", "--repeats", "1", "--threads", "1"
    )
    assert "canvas 32x64, batch 2, 3 goals, 1 repeats, malloc kept" in out
    row = re.compile(r"^(per-goal fp32|predict \w+(?: plain ops)?) +([\d.]+) +([\d.]+) +([\d.]+)x$")
    rows = {m[1]: m.groups()[1:] for m in map(row.match, out.splitlines()) if m}
    assert list(rows) == [
        "per-goal fp32",
        "predict fp32 plain ops",
        "predict fp32",
        "predict bf16 plain ops",
        "predict bf16",
    ]
    assert rows["per-goal fp32"][-1] == "1.00" and all(float(seconds) > 0 for seconds, _, _ in rows.values())
    assert re.search(r"bf16 predict vs per-goal fp32: \d+\.\d\dx \(target >= 2\.5x\)", out), out


@pytest.fixture(scope="module")
def generated_sdd(tmp_path_factory):
    from peft_motion.data.synthetic import write_world

    return write_world(tmp_path_factory.mktemp("world"), seed=0)["sdd"]


def test_bench_data_reads_a_generated_sdd_tree_cold_and_cached(generated_sdd):
    out = run_bench("bench_data.py", "--root", str(generated_sdd), "--repeats", "1", "--batches", "2")
    for horizon in ("short term 8+12", "long term 5+30"):
        assert re.search(
            rf"^{re.escape(horizon)}: \d+ windows \| cold .* cached/cold speed-up x\d", out, re.MULTILINE
        ), out
    assert re.search(r"^whole-scene batches of 8 .*samples/s", out, re.MULTILINE), out


def test_bench_precision_reports_fp32_and_bf16_with_the_matmul_peak_and_where_the_bf16_step_goes():
    out = run_bench(
        "bench_precision.py", "--sizes", "32x32", "--batch", "1", "--repeats", "1", "--gemm", "128", "--threads", "1"
    )
    peak = r"fp32 \d+ GFLOP/s, bf16 \d+ GFLOP/s; copy \d+\.\d GB/s"
    assert re.search(rf"matmul peak at the start \(128\^2\): {peak}", out), out
    assert re.search(rf"matmul peak, best over the run: {peak}", out), out
    speed, split = out.split("where the bf16 step's time goes (one clocked step):")
    cases = [("ynet", "full"), ("ynet", "mosa"), ("ynet_mod", "full"), ("ynet_mod", "mosa")]
    rows = [row.split() for row in speed.splitlines() if row.startswith(("ynet ", "ynet_mod "))]
    assert [(row[0], row[1]) for row in rows] == cases
    assert all(float(row[5]) > 0 and float(row[6]) > 0 and row[-5].endswith("%") for row in rows)  # bf16 %pk
    assert all(float(value) > 0 for row in rows for value in row[-4:])  # bf16 plain ops, glibc malloc: s and ratio
    splits = [row.split() for row in split.splitlines() if row.startswith(("ynet ", "ynet_mod "))]
    assert [(row[0], row[1]) for row in splits] == cases
    for row, speed_row in zip(splits, rows):
        bf16, conv, ceiling, rest, rest_gb, rest_rate, copy_rate, budget = row[4:]
        assert bf16 == speed_row[6] and 0 < float(conv) and 0 < float(ceiling.rstrip("%"))  # one step: noisy
        assert 0 < float(rest) and 0 < float(rest_gb) and 0 < float(rest_rate) and 0 < float(copy_rate)
        float(budget)  # its sign is the machine's: a CPU without native bf16 has an emulated peak the step may reach


def test_bench_protocol_splits_an_adaptation_run_into_phases_for_each_validation_metric(tiny_experiment, monkeypatch):
    from peft_motion.cli import main

    monkeypatch.setenv("PEFT_MOTION_CACHE", str(tiny_experiment.parent / "cache"))
    assert main(["pretrain", str(tiny_experiment)]) == 0
    out = run_bench("bench_protocol.py", str(tiny_experiment), "--n-target", "4", "--threads", "1")
    rows = [row.split() for row in out.splitlines() if row.startswith(("ade ", "fde "))]
    assert [row[0] for row in rows] == ["ade", "fde"]
    for row in rows:
        seconds = [float(value) for value in row[2:-2:2]]  # each phase: seconds, then its share
        assert len(seconds) == 6 and all(s >= 0 for s in seconds) and seconds[0] > 0
        assert sum(seconds) == pytest.approx(float(row[-2]), abs=0.1 * len(seconds))
        assert row[-1] in ("training", "validation", "test", "data", "I/O", "other")
    assert out.count("selected on min_ade_5") == 1 and out.count("selected on min_fde_5") == 1
