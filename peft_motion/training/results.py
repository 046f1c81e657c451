"""The benchmark's results: one JSON line per finished run (append-only, resumable) and the paper-style tables.

A run is identified by ``(method, n_target, seed)``; the generalization error (the pretrained model on the
target test set, no adaptation) is stored under ``GENERALIZATION`` and the base's error on its own domain (the
source test set) under ``OWN_DOMAIN``, both with ``n_target = 0``. Tables give the mean ± std over seeds per
method and N_target, reference rows first (constant velocity and any other fixed baseline, the base on its own
domain, the generalization error) and the trainable-parameter count per method, as markdown and as CSV (long
format).
"""

import csv
import io
import json
import os
import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np

from peft_motion.data.cache import atomic_write


__all__ = ["GENERALIZATION", "OWN_DOMAIN", "ResultsLog", "run_id", "summarize", "write_tables"]

GENERALIZATION = "generalization"
OWN_DOMAIN = "base_own_domain"
_REFERENCE_RUNS = {
    OWN_DOMAIN: "base on its own domain (source test)",
    GENERALIZATION: "generalization error (no adaptation)",
}


def run_id(method: str, n_target: int, seed: int) -> str:
    return f"{method}/n{n_target}/seed{seed}"


def _atomic_write_text(path: Path, text: str) -> None:
    atomic_write(path, lambda handle: handle.write(text.encode()))


class ResultsLog:
    """Append-only JSONL of finished runs; a run is appended in a single ``write`` so it is never half there."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)

    def load(self, digests: dict[str, str] | None = None) -> dict[str, dict]:
        """Finished runs by ``run_id`` (the last row of each). A line that is not JSON (a write torn by a crash) is
        skipped with a warning: its run counts as not done and is run again. With ``digests`` (run id -> settings
        digest) only rows made with those settings count: rows of other settings, or of runs not planned, are
        ignored (they stay in the file)."""
        if not self.path.is_file():
            return {}
        records = {}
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
            key = run_id(record["method"], record["n_target"], record["seed"])
            if digests is None or (key in digests and record.get("settings") == digests[key]):
                records[key] = record
        return records

    def append(self, record: dict) -> None:
        """Append ``record`` as one line, unless a row of the same run and settings digest is already there (a
        resumed or concurrent run must not log a run twice: skipped with a warning)."""
        for key in ("method", "n_target", "seed", "metrics"):
            if key not in record:
                raise ValueError(f"ResultsLog.append: record needs {key!r}, got keys {sorted(record)}")
        if self._has_row(record):
            key = run_id(record["method"], record["n_target"], record["seed"])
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
        wanted = (record["method"], record["n_target"], record["seed"], record.get("settings"))
        for line in self.path.read_text().splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue
            if (
                isinstance(row, dict)
                and (row.get("method"), row.get("n_target"), row.get("seed"), row.get("settings")) == wanted
            ):
                return True
        return False


def summarize(records, metric: str) -> dict[tuple[str, int], dict]:
    """``(method, n_target) -> {mean, std, runs, trainable}`` of ``metric`` over seeds (std with ddof=0)."""
    values = defaultdict(list)
    trainable = {}
    for record in records:
        key = (record["method"], int(record["n_target"]))
        values[key].append(float(record["metrics"][metric]))
        trainable[record["method"]] = int(record.get("trainable", 0))
    return {
        key: {"mean": float(np.mean(v)), "std": float(np.std(v)), "runs": len(v), "trainable": trainable[key[0]]}
        for key, v in values.items()
    }


def _markdown_table(
    summary: dict, metric: str, methods: list[str], n_targets: list[int], unit: str, references: dict
) -> str:
    header = ["method", "trainable params", *[f"N={n}" for n in n_targets]]
    lines = [
        f"Top-{metric.rsplit('_', 1)[-1]} {metric.split('_')[1].upper()} ({unit}), mean ± std over seeds",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]

    def cell(stats):
        return "—" if stats is None else f"{stats['mean']:.2f} ± {stats['std']:.2f}"

    for label, values in references.items():
        if metric in values:
            lines.append(f"| {label} | 0 | {' | '.join([f'{values[metric]:.2f}'] * len(n_targets))} |")
    for name, label in _REFERENCE_RUNS.items():
        stats = summary.get((name, 0))
        if stats is not None:
            lines.append(f"| {label} | 0 | {' | '.join([cell(stats)] * len(n_targets))} |")
    for method in methods:
        trainable = next((s["trainable"] for (m, _), s in summary.items() if m == method), None)
        cells = [cell(summary.get((method, n))) for n in n_targets]
        lines.append(f"| {method} | {'—' if trainable is None else f'{trainable:,}'} | {' | '.join(cells)} |")
    return "\n".join(lines)


def write_tables(
    records,
    out_dir: str | os.PathLike,
    metrics=("min_fde_20", "min_ade_20"),
    unit: str = "original pixels",
    methods: list[str] | None = None,
    references: dict[str, dict[str, float]] | None = None,
) -> tuple[Path, Path, str]:
    """Write ``table.md`` and ``table.csv`` under ``out_dir``; returns both paths and the markdown text.

    ``references`` maps a row label to fixed metric values (no seeds), such as constant velocity on the test set.
    """
    records = list(records)
    references = references or {}
    adapted = [r for r in records if r["method"] not in _REFERENCE_RUNS]
    methods = methods or list(dict.fromkeys(r["method"] for r in adapted))
    n_targets = sorted({int(r["n_target"]) for r in adapted})
    sections, rows = [], []
    for metric in metrics:
        summary = summarize(records, metric)
        sections.append(_markdown_table(summary, metric, methods, n_targets, unit, references))
        rows += [
            [label, 0, 0, metric, values[metric], 0.0, 1] for label, values in references.items() if metric in values
        ]
        for (method, n_target), stats in sorted(summary.items()):
            rows.append([method, n_target, stats["trainable"], metric, stats["mean"], stats["std"], stats["runs"]])
    markdown = "\n\n".join(sections) + "\n"
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(["method", "n_target", "trainable_params", "metric", "mean", "std", "runs"])
    writer.writerows(rows)
    out_dir = Path(out_dir)
    md_path, csv_path = out_dir / "table.md", out_dir / "table.csv"
    _atomic_write_text(md_path, markdown)
    _atomic_write_text(csv_path, buffer.getvalue())
    return md_path, csv_path, markdown
