"""The demo's self-check: its table against the documented numbers (``experiments/demo_reference_bf16.json``
and ``experiments/demo_reference_fp32.json``).

bf16 results repeat to the last digit only on the same CPU kind with the same code: another CPU kind (AMX, or
AVX512-BF16 alone) rounds some sums differently, and 100 epochs of training carry that into the adapted cells. The
rows without training (constant velocity, the base on its own domain, the generalization error) are checked
tightly, each adapted cell within ``max(adapted_floor, adapted_std_multiple × its reference seed std)``
(``experiments/README.md`` gives the measured reasons). The reference applies only to the config it was made
with (the digest of its YAML values, paths left out) at the precision it was made in: one file per precision,
:func:`reference_path`.

``python -m peft_motion.training.benchmark.demo_check OUTPUT_DIR CONFIG REFERENCE [NOTE=TEXT ...]`` writes a reference from a
finished demo's ``table.csv``, with the precision ``auto`` resolves to on this machine.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from peft_motion.data.cache import save_json


__all__ = [
    "DemoCheck",
    "check_cells",
    "config_digest",
    "demo_check",
    "load_reference",
    "make_reference",
    "read_table_cells",
    "reference_path",
]

# YAML values that choose where files go (or how progress shows), not what is computed.
_UNDIGESTED = {("output_dir",), ("data", "root"), ("show_progress",)}
_TOLERANCE_FIELDS = ("reference_rows", "adapted_floor", "adapted_std_multiple")
_CELL_FIELDS = ("method", "n_target", "metric", "mean", "std")
_METRIC_NAMES = {"min_fde_20": "FDE", "min_ade_20": "ADE"}
# Pixels; experiments/README.md (the demo's section) gives the measurements behind these numbers.
DEMO_TOLERANCE = {"reference_rows": 0.05, "adapted_floor": 1.0, "adapted_std_multiple": 1.0}


def reference_path(config_path: str | os.PathLike, precision: str) -> Path:
    """Where the documented numbers of a run in ``precision`` lie: ``demo_reference_<precision>.json`` beside the
    config."""
    return Path(config_path).parent / f"demo_reference_{precision}.json"


def config_digest(config_path: str | os.PathLike) -> str:
    """A digest of the YAML's values without the paths (``output_dir``, ``data.root``) and ``show_progress``."""
    raw = yaml.safe_load(Path(config_path).read_text()) or {}

    def kept(mapping: dict, prefix: tuple = ()) -> dict:
        return {
            key: kept(value, (*prefix, key)) if isinstance(value, dict) else value
            for key, value in mapping.items()
            if (*prefix, key) not in _UNDIGESTED
        }

    text = json.dumps(kept(raw), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def read_table_cells(table_csv: str | os.PathLike) -> dict[tuple[str, int, str], dict]:
    """``(method, n_target, metric) -> {mean, std}`` from a benchmark's ``table.csv``."""
    path = Path(table_csv)
    with path.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    cells = {}
    for number, row in enumerate(rows, start=2):
        try:
            key = (row["method"], int(row["n_target"]), row["metric"])
            cells[key] = {"mean": float(row["mean"]), "std": float(row["std"])}
        except (KeyError, TypeError, ValueError) as error:
            raise ValueError(f"{path}:{number}: expected method, n_target, metric, mean, std: {error}") from None
    return cells


def load_reference(path: str | os.PathLike) -> dict:
    """The reference JSON, checked: ``config_digest``, ``precision``, ``tolerance`` and ``cells``."""
    path = Path(path)
    try:
        reference = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{path}: not JSON: {error}") from None
    for name in ("config_digest", "precision", "tolerance", "cells"):
        if name not in reference:
            raise ValueError(f"{path}: field '{name}' is missing")
    tolerance = reference["tolerance"]
    for name in _TOLERANCE_FIELDS:
        if type(tolerance.get(name)) not in (int, float):
            raise ValueError(f"{path}: field 'tolerance.{name}': expected a number, got {tolerance.get(name)!r}")
    for index, cell in enumerate(reference["cells"]):
        missing = [name for name in _CELL_FIELDS if name not in cell]
        if missing:
            raise ValueError(f"{path}: field 'cells[{index}]': missing {missing}")
    return reference


def cell_tolerance(n_target: int, reference_std: float, tolerance: dict) -> float:
    """Rows without training (``n_target == 0``) get ``reference_rows``; adapted cells the larger of
    ``adapted_floor`` and ``adapted_std_multiple`` × the cell's reference seed std."""
    if n_target == 0:
        return float(tolerance["reference_rows"])
    return max(float(tolerance["adapted_floor"]), float(tolerance["adapted_std_multiple"]) * reference_std)


def _cell_name(method: str, n_target: int, metric: str) -> str:
    where = "" if n_target == 0 else f" N={n_target}"
    return f"{method}{where} {_METRIC_NAMES.get(metric, metric)}"


@dataclass
class DemoCheck:
    """The outcome of comparing a table against the reference: the cells outside tolerance and the missing ones."""

    checked: int
    outside: list[str] = field(default_factory=list)  # one verdict line per cell outside its tolerance
    missing: list[str] = field(default_factory=list)  # cells of the reference the table lacks

    @property
    def passed(self) -> bool:
        return not self.outside and not self.missing

    def summary(self) -> str:
        if self.passed:
            return f"demo check: all {self.checked} cells within tolerance"
        parts = []
        if self.outside:
            parts.append(f"{len(self.outside)} of {self.checked} cells outside tolerance")
        if self.missing:
            parts.append(f"{len(self.missing)} missing ({', '.join(self.missing)})")
        return "demo check: FAILED: " + "; ".join(parts)


def check_cells(cells: dict[tuple[str, int, str], dict], reference: dict) -> DemoCheck:
    """Compare every reference cell's mean with the table's ``cells`` (as :func:`read_table_cells` gives them)."""
    result = DemoCheck(checked=len(reference["cells"]))
    for expected in reference["cells"]:
        key = (expected["method"], int(expected["n_target"]), expected["metric"])
        name = _cell_name(*key)
        if key not in cells:
            result.missing.append(name)
            continue
        allowed = cell_tolerance(key[1], float(expected["std"]), reference["tolerance"])
        difference = cells[key]["mean"] - float(expected["mean"])
        if abs(difference) > allowed:
            result.outside.append(
                f"demo check: {name}: {cells[key]['mean']:.2f}, documented {expected['mean']:.2f} "
                f"(off by {difference:+.2f}, tolerance ± {allowed:.2f})"
            )
    return result


def make_reference(cells: dict[tuple[str, int, str], dict], config_path, precision: str, tolerance: dict, **notes):
    """A reference (JSON-able) from a finished demo's cells; ``notes`` (date, machine, command) are stored as given."""
    return {
        **notes,
        "config": str(config_path),
        "config_digest": config_digest(config_path),
        "precision": precision,
        "tolerance": dict(tolerance),
        "cells": [
            {"method": m, "n_target": n, "metric": metric, "mean": stats["mean"], "std": stats["std"]}
            for (m, n, metric), stats in sorted(cells.items())
        ],
    }


def demo_check(config_path, precision: str, table_csv, reference=None) -> tuple[list[str], bool]:
    """The check's lines to print and whether it passed (True when it does not apply: the lines say why), against
    ``reference`` (default: :func:`reference_path` of the config and ``precision``)."""
    path = Path(reference) if reference is not None else reference_path(config_path, precision)
    if not path.is_file():
        return [f"demo check: does not apply: no reference at {path} (no numbers documented for {precision})"], True
    expected = load_reference(path)
    made_for = expected.get("config", "its config")
    digest = config_digest(config_path)
    if digest != expected["config_digest"]:
        reason = (
            f"{config_path} has other values than {made_for}, which {path} was made with (config digest "
            f"{digest} vs {expected['config_digest']}): the documented numbers are for that config only"
        )
        return [f"demo check: does not apply: {reason}"], True
    if precision != expected["precision"]:
        reason = (
            f"this run computed in {precision}, {path} was made in {expected['precision']} "
            "(precision auto picks bf16 only where the CPU has native bfloat16)"
        )
        return [f"demo check: does not apply: {reason}"], True
    result = check_cells(read_table_cells(table_csv), expected)
    return [*result.outside, f"{result.summary()} (against {path})"], result.passed


def _write_reference(argv: list[str]) -> None:
    """``OUTPUT_DIR CONFIG REFERENCE [NOTE=TEXT ...]``: the reference of a finished demo run on this machine."""
    from peft_motion.precision import resolve_precision
    from peft_motion.training.schema.config import load_experiment_config

    usage = f"usage: python -m {__spec__.name} OUTPUT_DIR CONFIG REFERENCE [NOTE=TEXT ...]"
    if len(argv) < 3 or any("=" not in note for note in argv[3:]):
        raise SystemExit(usage)
    output_dir, config_path, reference_path, *notes = argv
    reference = make_reference(
        read_table_cells(Path(output_dir) / "table.csv"),
        config_path,
        resolve_precision(load_experiment_config(config_path).precision),
        DEMO_TOLERANCE,
        **dict(note.split("=", 1) for note in notes),
    )
    save_json(reference_path, reference)
    print(f"Reference: {reference_path} ({len(reference['cells'])} cells)")


if __name__ == "__main__":
    _write_reference(sys.argv[1:])
