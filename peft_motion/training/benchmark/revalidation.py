"""Compare settings on validation without the selection's optimism: re-read every kept model's validation error.

A run keeps the epoch whose validation error was lowest on the validation's own goal draws, so the error it logs
(``best_validation``) is optimistic by that sampling noise, and more so for a selection that looks at more epochs
(the raw selection against the smoothed one): two settings cannot be compared on it. ``revalidate`` evaluates
each kept model of a benchmark (and the base, as the generalization row) once more on the target validation
windows of its split, with goal draws the selection never saw (the run's seed plus ``REVALIDATION_SEED_OFFSET``: the
same draws for every model of a seed and split, so that the comparisons are paired), ``evaluation.num_rounds``
rounds, goals only when the validation is (``evaluation.val_metric: fde``). The rows go to
``revalidation.jsonl`` (one per run, keyed by the run's settings digest: resumable, and rows of changed runs are
ignored) and tabulate as the benchmark's tables do, to ``validation_table.md`` / ``.csv``. The test split is not
read.
"""

import warnings
from pathlib import Path

from tqdm.auto import tqdm

from peft_motion.training.benchmark.experiment import evaluate_windows, evaluation_trainer, load_model
from peft_motion.training.benchmark.results import GENERALIZATION, OWN_DOMAIN, ResultsLog, run_id
from peft_motion.training.schema.config import ConfigError, ExperimentConfig


__all__ = ["REVALIDATION_SEED_OFFSET", "revalidate"]

REVALIDATION_SEED_OFFSET = 1000
"""Added to a run's seed for its validation re-read: the selection drew with the run's seed."""

LOG_NAME = "revalidation.jsonl"


def _digest(record: dict) -> str:
    from peft_motion.training.benchmark.provenance import settings_digest

    return settings_digest({"run": record.get("settings"), "seed_offset": REVALIDATION_SEED_OFFSET})


def _key(record: dict) -> str:
    return run_id(record["method"], record["n_target"], record["seed"], record.get("split"))


def revalidate(config: ExperimentConfig, records: list[dict], splits, pretrained: Path) -> tuple[list[dict], int]:
    """The validation re-read of every run in ``records`` but the own-domain row, and how many of them were
    evaluated now: logged rows are reused, the others evaluated and appended to ``<output_dir>/revalidation.jsonl``.
    ``splits`` maps a record's ``split`` to its datasets (``protocol.SplitData``). An adapted run whose model folder
    is gone is left out with a warning."""
    log = ResultsLog(config.output_dir / LOG_NAME)
    wanted = [r for r in records if r["method"] != OWN_DOMAIN]
    digests = {_key(r): _digest(r) for r in wanted}
    done = log.load(digests)
    rows, evaluated = [], 0
    for record in tqdm(wanted, desc=f"revalidate {config.name}", unit="run", disable=not config.show_progress):
        key = _key(record)
        if key in done:
            rows.append(done[key])
            continue
        run_dir = config.output_dir / "runs" / key
        checkpoint = pretrained if record["method"] == GENERALIZATION else run_dir / "model"
        if not Path(checkpoint).exists():
            warnings.warn(f"{run_dir}: no kept model (model/): left out of the validation re-read")
            continue
        data = splits(record.get("split"))
        if data.target_val is None or not len(data.target_val):
            raise ConfigError(
                f"{config.path}: the validation re-read needs target validation windows (data.target_val)"
            )
        seed = int(record["seed"]) + REVALIDATION_SEED_OFFSET
        trainer = evaluation_trainer(load_model(config, checkpoint), config, data.collator, run_dir, seed=seed)
        metrics, per_window = evaluate_windows(
            trainer, data.target_val, config.evaluation.num_rounds, "val", goals_only=config.evaluation.goals_only
        )
        row = {name: record[name] for name in ("method", "n_target", "seed", "split", "trainable") if name in record}
        row.update(metrics=metrics, per_window=per_window, settings=digests[key])
        log.append(row)
        rows.append(row)
        evaluated += 1
    return rows, evaluated
