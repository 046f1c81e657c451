"""Where does adaptation help? A benchmark's paired differences split by the test windows' videos.

For every adapted method and N_target of a finished benchmark folder: the paired difference against the
generalization error (no adaptation; same split, seed, window and draws; 95 % BCa interval over windows, as the
tables), once over the test windows from videos that gave the run's training windows ("seen videos") and once over
the other test windows ("unseen videos"), and the mean per video. The training windows are the experiment's
N_target subset (``data.n_target_rule``) of each split and seed.

    python experiments/where_adaptation_helps.py CONFIG --output-dir FOLDER [--set FIELD=VALUE ...] [--methods ...]

Give the ``--set`` overrides the benchmark ran with (its splits, windows and rule must be the same). Reads
``FOLDER/results.jsonl`` (the last row of each run); trains and evaluates nothing.
"""

import argparse
from collections import defaultdict
from pathlib import Path

import numpy as np

from peft_motion.training.benchmark.protocol import SplitData
from peft_motion.training.benchmark.results import GENERALIZATION, OWN_DOMAIN, ResultsLog
from peft_motion.training.benchmark.statistics import paired_difference, window_means
from peft_motion.training.schema.config import load_experiment_config, parse_setting


def _restricted(record: dict, keep: set[int]) -> dict:
    """``record`` with its per-window errors cut to the windows in ``keep``."""
    errors = record["per_window"]
    rows = [i for i, window in enumerate(errors["ids"]) if int(window) in keep]
    cut = {name: [values[i] for i in rows] for name, values in errors.items() if name != "ids"}
    return {**record, "per_window": {"ids": [errors["ids"][i] for i in rows], **cut}}


def breakdown(config, records: list[dict], methods: list[str] | None, metric: str) -> list[str]:
    """One line per (method, N_target): seen / unseen videos' paired differences and the mean per video."""
    splits = SplitData(config)
    generalization = [r for r in records if r["method"] == GENERALIZATION]
    adapted = [r for r in records if r["method"] not in (GENERALIZATION, OWN_DOMAIN)]
    lines = []
    for method in methods or list(dict.fromkeys(r["method"] for r in adapted)):
        for n in sorted({int(r["n_target"]) for r in adapted if r["method"] == method}):
            seen, unseen, per_video = [], [], defaultdict(list)
            for run in (r for r in adapted if r["method"] == method and int(r["n_target"]) == n):
                data = splits(run.get("split"))
                videos = np.asarray(data.windows.scene_id)
                trained = set(videos[np.asarray(data.target_subset(n, run["seed"]).indices)].tolist())
                test_ids = [int(w) for w in run["per_window"]["ids"]]
                inside = {w for w in test_ids if videos[w] in trained}
                seen.append(_restricted(run, inside))
                unseen.append(_restricted(run, set(test_ids) - inside))
                key = (run.get("split"), run["seed"])
                reference = next((g for g in generalization if (g.get("split"), g["seed"]) == key), None)
                if reference is None:
                    raise SystemExit(f"{config.output_dir}: no generalization row for split {key[0]}, seed {key[1]}")
                a, b = window_means(run["per_window"], metric), window_means(reference["per_window"], metric)
                for window in a.keys() & b.keys():
                    per_video[videos[window]].append(a[window] - b[window])
            cells = []
            for label, runs in (("seen videos", seen), ("unseen videos", unseen)):
                usable = [r for r in runs if len(r["per_window"]["ids"]) >= 2]
                difference = paired_difference(usable, generalization, metric) if usable else None
                count = len({w for r in runs for w in r["per_window"]["ids"]})
                cells.append(f"{label} ({count} windows): {difference if difference else 'too few windows'}")
            videos_text = ", ".join(f"{v} {np.mean(d):+.1f} ({len(d)})" for v, d in sorted(per_video.items()))
            lines.append(
                f"{method} N={n}: " + "; ".join(cells) + f"\n    per video (window x seed pairs): {videos_text}"
            )
    return lines


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("config", type=Path)
    parser.add_argument("--output-dir", type=Path, required=True, help="the benchmark's folder (results.jsonl)")
    parser.add_argument("--set", dest="settings", action="append", default=[], metavar="FIELD=VALUE")
    parser.add_argument("--methods", nargs="+", default=None)
    args = parser.parse_args(argv)
    overrides = {}
    for setting in args.settings:
        overrides = parse_setting(setting, overrides)
    config = load_experiment_config(args.config, overrides=overrides)
    records = list(ResultsLog(args.output_dir / "results.jsonl").load().values())
    metric = f"min_fde_{config.evaluation.num_samples}"
    print(f"{metric}, method − no adaptation, paired (95 % BCa over windows); negative: adaptation helps")
    print("\n".join(breakdown(config, records, args.methods, metric)))


if __name__ == "__main__":
    main()
