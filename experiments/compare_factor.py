"""One ablation factor against its reference: each run of one benchmark folder paired with the run of the same
method, N_target, split and seed in another folder (same windows, same goal draws), on the test windows and on the
validation re-read.

    python experiments/compare_factor.py FACTOR_FOLDER REFERENCE_FOLDER [--methods ...] [--metric min_fde_20]

Reads each folder's run logs (``results.jsonl`` and any shard's ``results.shard-K-of-N.jsonl``, the last row of each
run) and, where both folders have one, its ``revalidation.jsonl`` (``peft-motion benchmark ... --revalidate``); trains
and evaluates nothing. Prints a markdown
table, one line per method and N_target present in both folders (the generalization row included: a factor that
changes the evaluation, such as the crop or the precision, changes it too): the number of runs paired, the mean
error of those runs without and with the factor, and ``factor − reference`` with its 95 % BCa interval over windows
(``paired_difference``: the same statistics as the benchmark's tables; ``*`` where it excludes 0).
"""

import argparse
from collections import defaultdict
from pathlib import Path

import numpy as np

from peft_motion.training.benchmark.protocol import results_logs
from peft_motion.training.benchmark.results import OWN_DOMAIN, ResultsLog
from peft_motion.training.benchmark.revalidation import LOG_NAME as REVALIDATION_LOG
from peft_motion.training.benchmark.statistics import paired_difference


def _cells(logs: list[ResultsLog]) -> dict[tuple[str, int], list[dict]]:
    """(method, N_target) -> the runs of ``logs`` (none from a log that is absent)."""
    cells = defaultdict(list)
    for log in logs:
        for record in log.load().values():
            if record["method"] != OWN_DOMAIN:
                cells[(record["method"], int(record["n_target"]))].append(record)
    return cells


def _paired(runs: list[dict], references: list[dict]) -> tuple[list[dict], list[dict]]:
    """The runs and references of the (split, seed) pairs present on both sides, in the same order."""
    by_key = {(r.get("split"), r["seed"]): r for r in references}
    kept = [run for run in runs if (run.get("split"), run["seed"]) in by_key]
    return kept, [by_key[(run.get("split"), run["seed"])] for run in kept]


def comparison(factor: Path, reference: Path, metric: str, methods: list[str] | None = None) -> list[str]:
    """The markdown lines of the table: header, rule, and one line per (method, N_target) in both folders."""
    test, test_reference = _cells(results_logs(factor)), _cells(results_logs(reference))
    validation = _cells([ResultsLog(factor / REVALIDATION_LOG)])
    validation_reference = _cells([ResultsLog(reference / REVALIDATION_LOG)])
    lines = [
        "| method | N | runs paired | test: without | with | with − without | validation re-read: with − without |",
        "|---|---|---|---|---|---|---|",
    ]
    for method, n in sorted(test.keys() & test_reference.keys(), key=lambda cell: (cell[1], cell[0])):
        if methods and method not in methods:
            continue
        runs, references = _paired(test[(method, n)], test_reference[(method, n)])
        if not runs:
            continue
        difference = paired_difference(runs, references, metric)
        revalidated = _paired(validation.get((method, n), []), validation_reference.get((method, n), []))
        reread = paired_difference(*revalidated, metric) if revalidated[0] else None
        without = np.mean([r["metrics"][metric] for r in references])
        with_factor = np.mean([r["metrics"][metric] for r in runs])
        lines.append(
            f"| {method} | {n} | {len(runs)} | {without:.2f} | {with_factor:.2f} | "
            f"{difference if difference else 'no per-window errors'} | {reread if reread else '—'} |"
        )
    return lines


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("factor", type=Path, help="the factor's benchmark folder")
    parser.add_argument("reference", type=Path, help="the reference's benchmark folder (the same config without it)")
    parser.add_argument("--methods", nargs="+", default=None, help="only these methods (default: all in both)")
    parser.add_argument("--metric", default="min_fde_20", help="a per-window metric of the logs (default min_fde_20)")
    args = parser.parse_args(argv)
    for folder in (args.factor, args.reference):
        if not any(log.path.is_file() for log in results_logs(folder)):
            raise SystemExit(f"{folder}: no results.jsonl or shard log (expected a benchmark's output folder)")
    print(f"{args.metric}, {args.factor} − {args.reference}, paired (95 % BCa over windows)")
    print("\n".join(comparison(args.factor, args.reference, args.metric, args.methods)))


if __name__ == "__main__":
    main()
