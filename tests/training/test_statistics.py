"""The benchmark's paired statistics: bootstrap intervals of per-window differences, sampling noise, tables."""

import csv

import numpy as np
import pytest

from peft_motion.training.benchmark.results import GENERALIZATION, ResultsLog, write_tables
from peft_motion.training.benchmark.statistics import (
    paired_bootstrap,
    paired_difference,
    paired_samples,
    sampling_noise,
    validation_noise,
    window_means,
)


def _run(method, seed, errors, split=None, n_target=10, ids=None, validation=None):
    """A results row whose per-window FDE/ADE are ``errors`` (N, rounds)."""
    errors = np.asarray(errors, dtype=float)
    ids = list(range(len(errors))) if ids is None else ids
    record = {
        "method": method,
        "n_target": 0 if method == GENERALIZATION else n_target,
        "seed": seed,
        "trainable": 0 if method == GENERALIZATION else 5,
        "metrics": {"min_fde_20": float(errors.mean()), "min_ade_20": float(errors.mean() / 2)},
        "per_window": {"ids": ids, "min_fde_20": errors.tolist(), "min_ade_20": (errors / 2).tolist()},
    }
    if validation is not None:
        record["validation"] = {"ids": list(range(len(validation))), "min_fde_20": np.asarray(validation).tolist()}
    if split is not None:
        record["split"] = split
    return record


@pytest.mark.parametrize("shift", [2.0, -1.5])
def test_interval_covers_a_known_shift_and_excludes_zero(shift):
    rng = np.random.default_rng(0)
    samples = [shift + rng.normal(0, 1.0, size=80), shift + rng.normal(0, 1.0, size=60)]
    result = paired_bootstrap(samples)
    assert result.low < shift < result.high
    assert result.excludes_zero and result.splits == 2 and result.windows == 140
    assert result.mean == pytest.approx(np.mean([s.mean() for s in samples]))


def test_interval_excludes_zero_only_when_it_should():
    """With no shift, a 95 % interval excludes 0 in about 5 % of generated benchmarks, a 50 % one in about half of
    them: on the same 100 samples, each count of false alarms must pass a two-sided binomial test at 1 % against its
    nominal rate (measured: 10 at 95 %, 53 at 50 %). Each interval must also be the mean's: on normal errors the
    bootstrap interval holds the sample mean and its width is within 25 % of Student's t interval at the same level
    (measured: 0.84-1.11 times). An interval that ignored its confidence level, was centred elsewhere or never excluded 0, fails."""
    from scipy import stats

    rng = np.random.default_rng(1)
    samples = [rng.normal(0, 3.0, size=30) for _ in range(100)]

    def intervals(confidence):
        return [paired_bootstrap([s], confidence=confidence, n_resamples=499, seed=k) for k, s in enumerate(samples)]

    def width_ratios(confidence, results):
        t = stats.t.ppf(0.5 + confidence / 2, df=29)
        return np.array([(r.high - r.low) / (2 * t * s.std(ddof=1) / np.sqrt(30)) for r, s in zip(results, samples)])

    at_95_intervals, at_50_intervals = intervals(0.95), intervals(0.50)
    at_95 = sum(r.excludes_zero for r in at_95_intervals)
    at_50 = sum(r.excludes_zero for r in at_50_intervals)
    # The false-alarm counts must be those of intervals at their nominal level: a two-sided binomial test of each
    # count against 100 draws at 5 % / 50 % must not reject at 1 % (an interval at another level, e.g. 50 % labelled
    # 95 %, gives ~50 false alarms and fails); an interval that never excludes 0 fails too.
    assert at_95 > 0 and stats.binomtest(at_95, 100, 0.05).pvalue > 0.01, at_95
    assert stats.binomtest(at_50, 100, 0.50).pvalue > 0.01, at_50
    assert at_95 < at_50
    for confidence, results in ((0.95, at_95_intervals), (0.50, at_50_intervals)):
        assert all(r.low < s.mean() < r.high for r, s in zip(results, samples))
        ratios = width_ratios(confidence, results)
        assert 0.75 < ratios.min() and ratios.max() < 1.25, (confidence, ratios.min(), ratios.max())
    assert not paired_bootstrap([np.zeros(10)]).excludes_zero  # identical errors: a zero-width interval at 0


def test_bootstrap_refuses_a_split_it_cannot_resample():
    with pytest.raises(ValueError, match="at least 2 windows"):
        paired_bootstrap([np.ones(5), np.ones(1)])


def test_differences_pair_the_same_split_seed_and_window():
    base = [
        _run(GENERALIZATION, s, [[10.0, 12.0], [20.0, 20.0], [30.0, 30.0]], split=k) for k in (1, 2) for s in (1, 2)
    ]
    # seed 2 of split 2 is 4 px better on window 1 only; windows are listed in another order there
    adapted = [
        _run("mosa", 1, [[9.0, 11.0], [19.0, 19.0], [29.0, 29.0]], split=1),
        _run("mosa", 2, [[9.0, 11.0], [19.0, 19.0], [29.0, 29.0]], split=1),
        _run("mosa", 1, [[11.0, 11.0], [20.0, 20.0], [30.0, 30.0]], split=2),
        _run("mosa", 2, [[30.0, 30.0], [16.0, 16.0], [11.0, 11.0]], split=2, ids=[2, 1, 0]),
    ]
    samples = paired_samples(adapted, base, "min_fde_20")
    assert [s.tolist() for s in samples] == [[-1.0, -1.0, -1.0], [0.0, -2.0, 0.0]]
    assert paired_difference(adapted, base, "min_fde_20").mean == pytest.approx((-1.0 - 2.0 / 3) / 2)


def test_rows_without_per_window_errors_give_no_interval():
    base = [_run(GENERALIZATION, 1, [[1.0], [2.0]])]
    old = _run("mosa", 1, [[1.0], [2.0]])
    del old["per_window"]
    assert paired_samples([old], base, "min_fde_20") is None


def test_sampling_noise_is_the_std_of_the_mean_over_rounds():
    rng = np.random.default_rng(2)
    # 200 windows, 16 rounds; each round's mean moves by a common N(0, 2) draw
    runs = [_run("mosa", s, 50 + rng.normal(0, 5, (200, 1)) + rng.normal(0, 2, (1, 16))) for s in range(30)]
    assert sampling_noise(runs, "min_fde_20") == pytest.approx(2 / np.sqrt(16), rel=0.2)
    assert sampling_noise([_run("mosa", 1, [[1.0], [2.0]])], "min_fde_20") is None  # one round: not measurable
    validation = [_run(GENERALIZATION, s, [[1.0]], validation=rng.normal(0, 3, (1, 40)) + 40) for s in range(20)]
    assert validation_noise(validation, "min_fde_20", val_rounds=1) == pytest.approx(3.0, rel=0.2)
    assert validation_noise(validation, "min_fde_20", val_rounds=4) == pytest.approx(1.5, rel=0.2)


def test_per_window_errors_round_trip_through_the_log(tmp_path):
    log = ResultsLog(tmp_path / "results.jsonl")
    record = _run("mosa", 1, [[1.25, 2.5], [3.0, 4.125]], split=2, ids=[17, 4])
    log.append(record)
    loaded = log.load()["split2/mosa/n10/seed1"]
    assert loaded["per_window"] == record["per_window"] and loaded["split"] == 2
    assert window_means(loaded["per_window"], "min_fde_20") == {17: 1.875, 4: 3.5625}


def test_tables_carry_paired_intervals_noise_and_resolution(tmp_path):
    rng = np.random.default_rng(3)
    truth = 40 + rng.normal(0, 10, (50, 1))
    records = []
    for split in (1, 2):
        for seed in (1, 2):
            records.append(_run(GENERALIZATION, seed, truth + rng.normal(0, 1, (50, 4)), split=split))
            records.append(_run("full", seed, truth - 5 + rng.normal(0, 1, (50, 4)), split=split))
            records.append(_run("mosa", seed, truth + rng.normal(0, 1, (50, 4)), split=split))
    _, csv_path, markdown = write_tables(records, tmp_path, paired_against="full", val_rounds=1)
    assert "mean ± std over 2 splits × 2 seeds" in markdown
    assert "N=10 − no adaptation | N=10 − full" in markdown
    paired_rows = markdown.split("paired differences")[1].splitlines()
    full_row = next(line for line in paired_rows if line.startswith("| full |"))
    assert full_row.startswith(("| full | -5.", "| full | -4.9")), full_row
    assert full_row.count("*") == 1  # 5 px better than no adaptation: excluded from 0; no cell against itself
    assert "Test sampling noise" in markdown and "Resolution: differences below" in markdown
    rows = {(r["method"], r["metric"]): r for r in csv.DictReader(csv_path.open())}
    mosa = rows["mosa", "min_fde_20"]
    assert float(mosa["vs_generalization_low"]) < 0 < float(mosa["vs_generalization_high"])
    assert mosa["reference"] == "full"
    assert float(mosa["vs_reference_mean"]) == pytest.approx(5.0, abs=0.5) and float(mosa["vs_reference_low"]) > 0
    assert mosa["splits"] == "2" and mosa["seeds"] == "2"


def test_old_rows_without_per_window_errors_still_tabulate_and_say_so(tmp_path):
    records = [_run(GENERALIZATION, 1, [[10.0], [12.0]]), _run("mosa", 1, [[9.0], [11.0]])]
    for record in records:
        del record["per_window"]
    _, csv_path, markdown = write_tables(records, tmp_path)
    assert "| mosa | 5 | 10.00 ± 0.00 |" in markdown
    assert "no per-window errors" in markdown and "have no interval" in markdown
    assert next(r for r in csv.DictReader(csv_path.open()) if r["method"] == "mosa")["vs_generalization_mean"] == ""
