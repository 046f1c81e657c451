"""Paired statistics over a benchmark's per-window errors: is one row of a table different from another?

Every run of a benchmark stores its test errors per window and sampling round (``per_window`` in its row of
``results.jsonl``: window ids, and an ``(N, rounds)`` list per metric). Two runs of the same split and seed were
evaluated on the same windows with the same random numbers (``peft_motion.training.benchmark.experiment.evaluate_windows``),
so their per-window difference is a paired comparison. Here:

- :func:`paired_samples` turns two sets of runs into one sample of per-window differences per split (averaged over
  the seeds both have);
- :func:`paired_bootstrap` gives the mean difference and its bootstrap interval, resampling windows within each
  split (``scipy.stats.bootstrap``);
- :func:`sampling_noise` and :func:`validation_noise` measure what goal sampling alone adds to a reported number.
"""

from collections import defaultdict
from dataclasses import dataclass

import numpy as np


__all__ = [
    "PairedDifference",
    "paired_bootstrap",
    "paired_difference",
    "paired_samples",
    "sampling_noise",
    "validation_noise",
    "window_means",
]

_TOLERANCE = 1e-6
"""Differences closer to 0 than this are float noise: per-window errors are stored to 3 decimals."""


@dataclass(frozen=True)
class PairedDifference:
    """``mean`` difference (a − b) with its ``confidence`` interval ``[low, high]``, over ``windows`` windows of
    ``splits`` splits."""

    mean: float
    low: float
    high: float
    windows: int
    splits: int
    confidence: float = 0.95

    @property
    def excludes_zero(self) -> bool:
        """The interval lies clear of 0 by more than the stored errors' rounding (3 decimals)."""
        return bool(self.low > _TOLERANCE or self.high < -_TOLERANCE)

    @property
    def half_width(self) -> float:
        return (self.high - self.low) / 2

    def __str__(self) -> str:
        mark = "*" if self.excludes_zero else ""
        return f"{self.mean:+.2f} [{self.low:+.2f}, {self.high:+.2f}]{mark}"


def window_means(errors: dict | None, metric: str) -> dict[int, float] | None:
    """Window id -> its error averaged over the sampling rounds, from a ``per_window`` mapping (None if absent)."""
    if not errors or metric not in errors:
        return None
    values = np.asarray(errors[metric], dtype=np.float64)
    if values.ndim != 2 or len(values) != len(errors["ids"]):
        raise ValueError(f"per-window {metric}: expected one row of rounds per window id, got shape {values.shape}")
    return dict(zip((int(i) for i in errors["ids"]), values.mean(axis=1)))


def paired_samples(runs: list[dict], references: list[dict], metric: str) -> list[np.ndarray] | None:
    """One array per split: each window's difference ``run − reference`` (the reference of the same split and
    seed), averaged over the seeds. Only windows and seeds present on both sides count. None when any run lacks
    per-window errors (rows written before they were stored) or no run has a reference."""
    by_run = {(r.get("split"), r["seed"]): r for r in references}
    per_split = defaultdict(list)
    for run in runs:
        reference = by_run.get((run.get("split"), run["seed"]))
        if reference is None:
            continue
        a, b = window_means(run.get("per_window"), metric), window_means(reference.get("per_window"), metric)
        if a is None or b is None:
            return None
        per_split[run.get("split")].append({w: a[w] - b[w] for w in a.keys() & b.keys()})
    samples = []
    for seeds in per_split.values():
        windows = sorted(set.intersection(*(set(d) for d in seeds)))
        samples.append(np.array([np.mean([d[w] for d in seeds]) for w in windows]))
    return samples or None


def paired_bootstrap(
    samples: list[np.ndarray], confidence: float = 0.95, n_resamples: int = 9999, seed: int = 0
) -> PairedDifference:
    """The mean over splits of the mean per-window difference, and its bootstrap interval (BCa).

    Windows are resampled within each split, the splits independently: ``scipy.stats.bootstrap`` with one sample per
    split and ``paired=False``. (``paired=True`` would draw one set of indices for every sample, which needs samples
    of one length; here the pairing of a method and its reference on each window, seed and random number is already
    in the differences, and the splits hold different windows.) A split with one window cannot be resampled and is
    an error; differences that are all equal give a zero-width interval.
    """
    from scipy.stats import bootstrap

    samples = [np.asarray(s, dtype=np.float64) for s in samples]
    if not samples or any(len(s) < 2 for s in samples):
        raise ValueError(f"paired_bootstrap: every split needs at least 2 windows, got {[len(s) for s in samples]}")

    def statistic(*splits, axis=-1):
        return np.mean([split.mean(axis=axis) for split in splits], axis=0)

    mean = float(statistic(*samples))
    if all(np.ptp(s) == 0 for s in samples):
        low = high = mean
    else:
        result = bootstrap(
            tuple(samples),
            statistic,
            n_resamples=n_resamples,
            confidence_level=confidence,
            method="BCa",
            vectorized=True,
            rng=np.random.default_rng(seed),
        )
        low, high = (float(v) for v in result.confidence_interval)
    return PairedDifference(mean, low, high, sum(len(s) for s in samples), len(samples), confidence)


def paired_difference(runs: list[dict], references: list[dict], metric: str) -> PairedDifference | None:
    """:func:`paired_bootstrap` of :func:`paired_samples`; None where per-window errors are missing."""
    samples = paired_samples(runs, references, metric)
    return None if samples is None else paired_bootstrap(samples)


def _round_noise(errors: dict | None, metric: str) -> tuple[float, int] | None:
    """The standard deviation over rounds of the round's mean error (one round's sampling noise) and the number of
    rounds; None with fewer than two rounds."""
    if not errors or metric not in errors:
        return None
    values = np.asarray(errors[metric], dtype=np.float64)
    if values.ndim != 2 or values.shape[1] < 2:
        return None
    return float(values.mean(axis=0).std(ddof=1)), values.shape[1]


def sampling_noise(records: list[dict], metric: str) -> float | None:
    """The standard deviation that goal sampling alone gives a reported test number (the mean over its rounds):
    per run, one round's noise / sqrt(rounds); the root mean square over ``records``. None without two rounds."""
    noises = [n for n in (_round_noise(r.get("per_window"), metric) for r in records) if n is not None]
    if not noises:
        return None
    return float(np.sqrt(np.mean([(std / np.sqrt(rounds)) ** 2 for std, rounds in noises])))


def validation_noise(records: list[dict], metric: str, val_rounds: int) -> float | None:
    """The standard deviation that goal sampling alone gives one validation (``val_rounds`` rounds) of the base,
    from the ``validation`` errors of the generalization runs; None where they were not stored."""
    noises = [n for n in (_round_noise(r.get("validation"), metric) for r in records) if n is not None]
    if not noises:
        return None
    return float(np.sqrt(np.mean([std**2 for std, _ in noises])) / np.sqrt(val_rounds))
