"""The benchmark's results: one JSON line per finished run (append-only, resumable) and the paper-style tables.

A run is identified by ``(method, n_target, seed)`` (under ``split<K>/`` when the benchmark repeats its target
split, ``data.split_seeds``); the generalization error (the pretrained model on the target test set, no
adaptation) is stored under ``GENERALIZATION`` and the base's error on its own domain (the source test set) under
``OWN_DOMAIN``, both with ``n_target = 0``. Each row carries the run's test errors per window and sampling round
(``per_window``). Tables give the mean ± std over splits × seeds per method and N_target (a cell with fewer runs
says how many), reference rows first
(constant velocity and any other fixed baseline, the base on its own domain, the generalization error) and the
trainable-parameter count per method; then every adapted cell's paired difference against the generalization error
and against a reference method (full fine-tuning unless ``evaluation.paired_against`` names another) with its
bootstrap interval, the sampling noise of test and validation, and the
smallest difference the benchmark resolves (``peft_motion.training.benchmark.statistics``); as markdown and as CSV (long
format, one row per cell). Rows without per-window errors (written before they were stored) still tabulate, without
intervals, and the table says so.
"""

import csv
import io
import json
import os
import warnings
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from peft_motion.data.cache import atomic_write


__all__ = ["GENERALIZATION", "OWN_DOMAIN", "ResultsLog", "paired_comparisons", "run_id", "summarize", "write_tables"]

GENERALIZATION = "generalization"
OWN_DOMAIN = "base_own_domain"
_REFERENCE_RUNS = {
    OWN_DOMAIN: "base on its own domain (source test)",
    GENERALIZATION: "generalization error (no adaptation)",
}


def run_id(method: str, n_target: int, seed: int, split: int | None = None) -> str:
    """``method/n<N>/seed<S>``, under ``split<K>/`` for the runs of a benchmark with ``data.split_seeds``."""
    return f"{method}/n{n_target}/seed{seed}" if split is None else f"split{split}/{method}/n{n_target}/seed{seed}"


def _atomic_write_text(path: Path, text: str) -> None:
    atomic_write(path, lambda handle: handle.write(text.encode()))


class ResultsLog:
    """Append-only JSONL of finished runs; a run is appended in a single ``write`` so it is never half there."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)

    def load(self, digests: dict[str, str | set[str]] | None = None) -> dict[str, dict]:
        """Finished runs by ``run_id`` (the last row of each). A line that is not JSON (a write torn by a crash) is
        skipped with a warning: its run counts as not done and is run again. With ``digests`` (run id -> settings
        digest, or the set of digests that count) only rows made with those settings count: rows of runs not
        planned are ignored, and rows of planned runs made with other settings are ignored with one warning that
        counts them (all stay in the file)."""
        if not self.path.is_file():
            return {}
        accepted = {key: {d} if isinstance(d, str) else set(d) for key, d in (digests or {}).items()}
        records, other_settings = {}, {}
        for number, line in enumerate(self.path.read_text().splitlines(), start=1):
            if not line.strip():
                continue
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                warnings.warn(
                    f"{self.path}:{number}: skipping a line that is not JSON (interrupted write?): {line[:60]!r}"
                )
                continue
            key = run_id(record["method"], record["n_target"], record["seed"], record.get("split"))
            if digests is None or record.get("settings") in accepted.get(key, ()):
                records[key] = record
            elif key in accepted:
                other_settings[key] = record.get("settings")
        stale = sorted(set(other_settings) - set(records))
        if stale:
            warnings.warn(
                f"{self.path}: {len(stale)} logged run(s) of this benchmark were made with other settings than the "
                f"current config and do not count (e.g. {stale[0]}: settings {other_settings[stale[0]]}, now "
                f"{' or '.join(sorted(accepted[stale[0]]))}); they stay in the file and are run again, or are "
                "missing from a --tabulate-only table"
            )
        return records

    def append(self, record: dict) -> None:
        """Append ``record`` as one line, unless a row of the same run and settings digest is already there (a
        resumed or concurrent run must not log a run twice: skipped with a warning)."""
        for key in ("method", "n_target", "seed", "metrics"):
            if key not in record:
                raise ValueError(f"ResultsLog.append: record needs {key!r}, got keys {sorted(record)}")
        if self._has_row(record):
            key = run_id(record["method"], record["n_target"], record["seed"], record.get("split"))
            warnings.warn(f"{self.path}: {key} with settings {record.get('settings')} is already logged; not appended")
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        line = (json.dumps(record, sort_keys=True) + "\n").encode()
        descriptor = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            # A file torn by an earlier crash must not glue its partial line to this record.
            if os.fstat(descriptor).st_size and not self.path.read_bytes().endswith(b"\n"):
                line = b"\n" + line
            os.write(descriptor, line)
            os.fsync(descriptor)
        finally:
            os.close(descriptor)

    def _has_row(self, record: dict) -> bool:
        """Whether a readable row has ``record``'s run id and settings digest."""
        if not self.path.is_file():
            return False
        fields = ("method", "n_target", "seed", "split", "settings")
        wanted = tuple(record.get(name) for name in fields)
        for line in self.path.read_text().splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(row, dict) and tuple(row.get(name) for name in fields) == wanted:
                return True
        return False


def summarize(records, metric: str) -> dict[tuple[str, int], dict]:
    """``(method, n_target) -> {mean, std, runs, trainable}`` of ``metric`` over splits × seeds (std with ddof=0)."""
    values = defaultdict(list)
    trainable = {}
    for record in records:
        if metric not in record["metrics"]:  # e.g. the closed loop, measured on the target test scenes only
            continue
        key = (record["method"], int(record["n_target"]))
        values[key].append(float(record["metrics"][metric]))
        trainable[record["method"]] = int(record.get("trainable", 0))
    return {
        key: {"mean": float(np.mean(v)), "std": float(np.std(v)), "runs": len(v), "trainable": trainable[key[0]]}
        for key, v in values.items()
    }


def _runs(records, method: str, n_target: int) -> list[dict]:
    return [r for r in records if r["method"] == method and int(r["n_target"]) == n_target]


def paired_comparisons(records, metric: str, methods: list[str], n_targets: list[int], against: str | None) -> dict:
    """``(method, n_target, reference) -> PairedDifference | None`` for every adapted cell against the
    generalization error and, when ``against`` names a method, against that method at the same N_target."""
    from peft_motion.training.benchmark.statistics import paired_difference

    generalization = _runs(records, GENERALIZATION, 0)
    comparisons = {}
    for method in methods:
        for n in n_targets:
            runs = _runs(records, method, n)
            if not runs:
                continue
            comparisons[method, n, GENERALIZATION] = paired_difference(runs, generalization, metric)
            if against and method != against and _runs(records, against, n):
                comparisons[method, n, against] = paired_difference(runs, _runs(records, against, n), metric)
    return comparisons


def _counts(records) -> tuple[int, int]:
    return len({r.get("split") for r in records}), len({r["seed"] for r in records})


def _metric_title(metric: str) -> str:
    """``min_fde_20`` -> ``Top-20 FDE``; other metrics (``closed_loop_ade``) -> ``Closed loop ADE``."""
    if metric.startswith("min_"):
        return f"Top-{metric.rsplit('_', 1)[-1]} {metric.split('_')[1].upper()}"
    *words, last = metric.split("_")
    return " ".join(words).capitalize() + " " + last.upper()


def _markdown_table(
    summary: dict, metric: str, methods: list[str], n_targets: list[int], unit: str, references: dict, records
) -> str:
    """The mean ± std table; a method's cell with fewer runs than the (split, seed) pairs measured on ``metric``
    says so."""
    splits, seeds = _counts(records)
    measured = [r for r in records if r["method"] != OWN_DOMAIN and metric in r["metrics"]]
    runs_per_cell = len({(r.get("split"), r["seed"]) for r in measured})
    spread = f"{splits} splits × {seeds} seeds" if splits > 1 else "seeds"
    header = ["method", "trainable params", *[f"N={n}" for n in n_targets]]
    lines = [
        f"{_metric_title(metric)} ({unit}), mean ± std over {spread}",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]

    def cell(stats):
        return "—" if stats is None else f"{stats['mean']:.2f} ± {stats['std']:.2f}"

    def is_partial(stats):
        return stats is not None and stats["runs"] < runs_per_cell

    def method_cell(stats):
        return f"{cell(stats)} ({stats['runs']} of {runs_per_cell} runs)" if is_partial(stats) else cell(stats)

    for label, values in references.items():
        if metric in values:
            lines.append(f"| {label} | 0 | {' | '.join([f'{values[metric]:.2f}'] * len(n_targets))} |")
    for name, label in _REFERENCE_RUNS.items():
        stats = summary.get((name, 0))
        if stats is not None:
            lines.append(f"| {label} | 0 | {' | '.join([cell(stats)] * len(n_targets))} |")
    for method in methods:
        trainable = next((s["trainable"] for (m, _), s in summary.items() if m == method), None)
        cells = [method_cell(summary.get((method, n))) for n in n_targets]
        lines.append(f"| {method} | {'—' if trainable is None else f'{trainable:,}'} | {' | '.join(cells)} |")
    if any(is_partial(summary.get((method, n))) for method in methods for n in n_targets):
        note = (
            f"A cell marked (k of {runs_per_cell} runs) averages fewer runs than the table's {spread} (a benchmark "
            "not finished, or a method run on fewer seeds): its mean ± std is not comparable with the other rows; its "
            "paired differences are, run by run."
        )
        lines += ["", note]
    return "\n".join(lines)


def _paired_table(
    comparisons: dict, metric: str, methods, n_targets, unit: str, against: str | None, windows: str = "test"
) -> str:
    references = [(GENERALIZATION, "no adaptation"), *([(against, against)] if against else [])]
    header = ["method", *[f"N={n} − {label}" for n in n_targets for _, label in references]]
    lines = [
        (
            f"{_metric_title(metric)}, paired differences ({unit}): the method's error minus the reference's on the "
            f"same {windows} windows, seeds and sampling draws; mean over splits of the mean over windows (each window "
            "averaged over seeds and rounds), with its 95 % bootstrap interval (BCa, 9,999 resamples of the windows "
            "within each split). * the interval excludes 0; negative: the method is better."
        ),
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]
    for method in methods:
        cells = []
        for n in n_targets:
            for name, _ in references:
                key = (method, n, name)
                cells.append("—" if key not in comparisons else str(comparisons[key] or "no per-window errors"))
        if any(cell != "—" for cell in cells):
            lines.append(f"| {method} | {' | '.join(cells)} |")
    return "\n".join(lines)


def _noise_lines(
    records, metric: str, comparisons: dict, unit: str, val_rounds: int, windows: str = "test"
) -> list[str]:
    """What a reader needs to judge the differences: sampling noise of the tabulated windows (``windows``: test) and
    of the validation, the resolution."""
    from peft_motion.training.benchmark.statistics import sampling_noise, validation_noise

    generalization = [r for r in _runs(records, GENERALIZATION, 0) if metric in r["metrics"]]
    lines = []
    if len(generalization) > 1:
        spread = float(np.std([r["metrics"][metric] for r in generalization]))
        lines.append(
            f"- Generalization row: std {spread:.2f} over {len(generalization)} runs of one model (goal sampling "
            "and, across splits, which windows were drawn)."
        )
    test_noise = sampling_noise([r for r in records if r["method"] not in _REFERENCE_RUNS] + generalization, metric)
    if test_noise is not None:
        lines.append(
            f"- {windows.capitalize()} sampling noise: ± {test_noise:.2f} (std of one run's {windows} value from "
            "goal sampling alone)."
        )
    val_noise = validation_noise(generalization, metric, val_rounds)
    if val_noise is not None:
        lines.append(
            f"- Validation sampling noise: ± {val_noise:.2f} (std of one validation of the base, {val_rounds} "
            "round(s), from goal sampling alone): model selection cannot tell apart epochs closer than that."
        )
    widths = [c.half_width for (_, _, name), c in comparisons.items() if c is not None and name == GENERALIZATION]
    if widths:
        lines.append(
            f"- Resolution: differences below ≈ {float(np.median(widths)):.2f} {unit} are not resolved at this size "
            "(median half-width of the 95 % intervals against no adaptation)."
        )
    if any(c is None for c in comparisons.values()):
        lines.append(
            "- Rows without per-window errors (written before they were stored, or a metric measured per scene) have "
            "no interval."
        )
    return lines


def _machines(records) -> str:
    """Which machines computed the rows (CPU kinds round some sums differently); nothing for logs that predate it."""
    kinds = Counter(
        (r["machine"]["cpu"], r["machine"]["native_bf16"], r["machine"]["device"]) for r in records if "machine" in r
    )
    if not kinds:
        return ""

    def count(rows: int) -> str:
        return f"{rows} row{'s' * (rows != 1)}"

    shown = [
        f"{cpu}{'' if device == 'cpu' else f' + {device}'}, {'native' if native else 'no native'} bf16 ({count(rows)})"
        for (cpu, native, device), rows in kinds.most_common()
    ]
    unknown = sum("machine" not in r for r in records)
    return f"Computed on: {'; '.join(shown)}" + (f"; {count(unknown)} logged without it." if unknown else ".")


def _chosen_groups(records) -> str:
    """For methods with ``groups: auto``: how often each group set was chosen, per method and N_target."""
    counts = defaultdict(Counter)
    for record in records:
        if record.get("selection"):
            counts[record["method"], int(record["n_target"])]["+".join(record["selection"]["groups"])] += 1
    if not counts:
        return ""
    title = "Groups chosen per run (`groups: auto`: `peft_motion.select_groups` on the run's N_target and validation"
    lines = [title + " windows; runs per choice):", ""]
    for (method, n_target), choices in sorted(counts.items()):
        shown = ", ".join(f"{groups} ({runs})" for groups, runs in choices.most_common())
        lines.append(f"- {method}, N={n_target}: {shown}")
    return "\n".join(lines)


def write_tables(
    records,
    out_dir: str | os.PathLike,
    metrics=("min_fde_20", "min_ade_20"),
    unit: str | dict[str, str] = "original pixels",
    methods: list[str] | None = None,
    references: dict[str, dict[str, float]] | None = None,
    paired_against: str | None = None,
    val_rounds: int = 1,
    stem: str = "table",
    caption: str = "",
    windows: str = "test",
) -> tuple[Path, Path, str]:
    """Write ``<stem>.md`` and ``<stem>.csv`` (``table``) under ``out_dir``; returns both paths and the markdown
    text, which starts with ``caption`` when one is given; ``windows`` names what the records were evaluated on.

    ``references`` maps a row label to fixed metric values (no seeds), such as constant velocity on the test set.
    Each metric gets the mean ± std table and, for every adapted cell, its paired difference against the
    generalization error and against ``paired_against`` (a method name: the benchmark's
    ``evaluation.paired_against``, by default its first full fine-tuning method) with
    95 % bootstrap intervals (``peft_motion.training.benchmark.statistics``), the sampling noise and the resolution;
    ``val_rounds`` is the validation's rounds, for its noise. The CSV has one row per cell, with the intervals
    (``vs_generalization_*``; ``reference`` names ``paired_against``, ``vs_reference_*`` the difference to it).
    ``unit`` is one unit for every metric, or metric -> unit.
    """
    records = list(records)
    references = references or {}
    adapted = [r for r in records if r["method"] not in _REFERENCE_RUNS]
    methods = methods or list(dict.fromkeys(r["method"] for r in adapted))
    n_targets = sorted({int(r["n_target"]) for r in adapted})
    sections, rows = [caption] if caption else [], []
    units = unit if isinstance(unit, dict) else dict.fromkeys(metrics, unit)
    for metric in metrics:
        unit = units[metric]
        summary = summarize(records, metric)
        comparisons = paired_comparisons(records, metric, methods, n_targets, paired_against)
        sections.append(
            _markdown_table(summary, metric, methods, n_targets, unit, references, records)
            + "\n\n"
            + "\n".join(_noise_lines(records, metric, comparisons, unit, val_rounds, windows))
        )
        if comparisons:
            sections.append(_paired_table(comparisons, metric, methods, n_targets, unit, paired_against, windows))
        rows += [
            [label, 0, 0, metric, values[metric], 0.0, 1, 0, 0, *[""] * 7]
            for label, values in references.items()
            if metric in values
        ]
        for (method, n_target), stats in sorted(summary.items()):
            splits, seeds = _counts(_runs(records, method, n_target))
            paired = []
            for name in (GENERALIZATION, paired_against):
                c = comparisons.get((method, n_target, name))
                paired += ([name or ""] if name != GENERALIZATION else []) + (
                    ["", "", ""] if c is None else [c.mean, c.low, c.high]
                )
            row = [method, n_target, stats["trainable"], metric, stats["mean"], stats["std"], stats["runs"]]
            rows.append([*row, splits, seeds, *paired])
    sections += [extra for extra in (_chosen_groups(records), _machines(records)) if extra]
    markdown = "\n\n".join(sections) + "\n"
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(
        [
            "method",
            "n_target",
            "trainable_params",
            "metric",
            "mean",
            "std",
            "runs",
            "splits",
            "seeds",
            "vs_generalization_mean",
            "vs_generalization_low",
            "vs_generalization_high",
            "reference",
            "vs_reference_mean",
            "vs_reference_low",
            "vs_reference_high",
        ]
    )
    writer.writerows(rows)
    out_dir = Path(out_dir)
    md_path, csv_path = out_dir / f"{stem}.md", out_dir / f"{stem}.csv"
    _atomic_write_text(md_path, markdown)
    _atomic_write_text(csv_path, buffer.getvalue())
    return md_path, csv_path, markdown
