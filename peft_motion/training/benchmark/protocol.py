"""The paper's few-shot protocol: methods × N_target × seeds from one pretrained model, resumable, tabulated.

``run_benchmark`` pretrains (or loads) the source model, measures its error on its own domain (the source test
set, when there is one) and its generalization error on the target test set, adapts it with every configured
method to every N_target with every seed, appends one JSON line per finished run to
``<output_dir>/results.jsonl`` (runs already there are skipped, so an interrupted benchmark resumes), and writes
``table.md`` / ``table.csv``, with constant velocity on the target test set as reference rows (one guess, and the
K-guess fan of ``peft_motion.baselines.CV_FAN``), and its plots (``write_plots``: for each method, a few target
test scenes before and after adaptation and the goal-heatmap difference). Under ``torchrun`` every process runs
the loop (each Trainer spans all of them); only the main process writes.
"""

import os
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from accelerate import PartialState
from tqdm.auto import tqdm

from peft_motion.tasks import task_named
from peft_motion.training.benchmark.experiment import (
    adapt,
    generalization_error,
    load_model,
    model_config,
    pretrain,
    pretrained_checkpoint,
)
from peft_motion.training.benchmark.lock import holding_output_dir
from peft_motion.training.benchmark.results import GENERALIZATION, OWN_DOMAIN, ResultsLog, run_id, write_tables
from peft_motion.training.schema.config import ConfigError, ExperimentConfig
from peft_motion.training.schema.registry import dataset_entry


__all__ = [
    "BenchmarkResult",
    "Run",
    "SplitData",
    "plan_runs",
    "plot_adaptation",
    "run_benchmark",
    "split_seeds",
    "write_plots",
]

_REFERENCE_SPLITS = {GENERALIZATION: "target_test", OWN_DOMAIN: "source_test"}
"""The runs of the unadapted base, and the split each is evaluated on."""


@dataclass
class BenchmarkResult:
    """Where a benchmark's outputs went, and its table as markdown."""

    results: Path
    table_md: Path
    table_csv: Path
    markdown: str
    pretrained: Path
    ran: int
    skipped: int
    plots: list[Path] = field(default_factory=list)


class Run(NamedTuple):
    """One run of a benchmark. ``split`` is the target split's seed when ``data.split_seeds`` is set, else None
    (the one split of ``data.split_seed``)."""

    method: str
    n_target: int
    seed: int
    split: int | None = None

    @property
    def id(self) -> str:
        return run_id(self.method, self.n_target, self.seed, self.split)

    @property
    def folder(self) -> str:
        return self.id


def split_seeds(config: ExperimentConfig) -> tuple[int | None, ...]:
    """The target splits a benchmark repeats: ``data.split_seeds``, or ``(None,)`` for the one split of
    ``data.split_seed``."""
    return tuple(config.data.split_seeds) if config.data.split_seeds else (None,)


def plan_runs(config: ExperimentConfig, own_domain: bool = False) -> list[Run]:
    """Every :class:`Run`: first the base's error on its own domain (with ``own_domain``: the data has a source test
    set; one run, the first seed of the first split: the source split does not depend on the target's) and its
    generalization error (``n_target = 0``, every seed of every split), then split by split and seed by seed each
    method at its N_target, so that an interrupted benchmark has whole seeds."""
    seeds, splits = config.adapt.seeds, split_seeds(config)
    runs = [Run(OWN_DOMAIN, 0, seeds[0], splits[0])] if own_domain and seeds else []
    runs += [Run(GENERALIZATION, 0, seed, split) for split in splits for seed in seeds]
    runs += [
        Run(m.name, n, seed, split)
        for split in splits
        for seed in seeds
        for m in config.adapt.methods
        for n in m.n_target or config.adapt.n_target
    ]
    return runs


def _ensure_pretrained(config: ExperimentConfig, data, resume: bool = True) -> Path:
    if config.pretrain.checkpoint:
        return pretrained_checkpoint(config)
    return pretrain(config, data, resume=resume)


def run_settings(config: ExperimentConfig, run: Run, pretrained: Path, by_location: bool = False) -> str:
    """The digest of the settings a run's result depends on (stored with its row of ``results.jsonl``); a shipped
    checkpoint (``pretrain.checkpoint``) counts by its weights' content, or ``by_location`` by the older key."""
    from peft_motion.training.benchmark.provenance import adaptation_settings, generalization_settings, settings_digest

    split = {} if run.split is None else {"target_split": run.split}
    if run.method in _REFERENCE_SPLITS:
        where = {"split": _REFERENCE_SPLITS[OWN_DOMAIN]} if run.method == OWN_DOMAIN else split
        return settings_digest({**generalization_settings(config, pretrained, by_location), "seed": run.seed, **where})
    method = config.method(run.method)
    settings = adaptation_settings(config, method, run.n_target, run.seed, pretrained, by_location)
    return settings_digest({**settings, **split})


def accepted_settings(config: ExperimentConfig, run: Run, pretrained: Path) -> set[str]:
    """The digests under which a logged row of ``run`` counts: :func:`run_settings`, and for a shipped checkpoint
    also its key by location, under which the rows logged before the content key were written."""
    current = run_settings(config, run, pretrained)
    if not config.pretrain.checkpoint:  # a base the experiment trains is keyed by its settings alone
        return {current}
    return {current, run_settings(config, run, pretrained, by_location=True)}


def _run_one(config: ExperimentConfig, data, run: Run, pretrained: Path, resume: bool = True) -> dict:
    from peft_motion.training.benchmark.provenance import machine

    run_dir = config.output_dir / "runs" / run.folder
    if run.method in _REFERENCE_SPLITS:
        result = generalization_error(config, data, run.seed, run_dir, pretrained, split=_REFERENCE_SPLITS[run.method])
        record = {"method": run.method, "n_target": 0, "seed": run.seed, "trainable": 0, **result}
    else:
        method = config.method(run.method)
        record = adapt(config, data, method, run.n_target, run.seed, run_dir, pretrained, resume).record()
    if run.split is not None:
        record["split"] = run.split
    return {**record, "settings": run_settings(config, run, pretrained), "machine": machine()}


class SplitData:
    """The experiment's datasets of each target split, built on first use (the windows are read once per split).
    ``data``, when given, is the datasets of ``data.split_seed``'s split."""

    def __init__(self, config: ExperimentConfig, data=None):
        self.config = config
        key = config.data.split_seed if config.data.split_seeds else None
        self.built = {key: data} if data is not None else {}

    def __call__(self, split: int | None):
        if split not in self.built:
            from peft_motion.training.datasets.windows import build_experiment_data

            self.built[split] = build_experiment_data(self.config, model_config(self.config), target_split_seed=split)
        return self.built[split]


_WORKER = {}


def _worker_setup(config: ExperimentConfig, pretrained: Path, resume: bool = True) -> None:
    from transformers.utils import logging

    _exit_with_parent()
    torch.set_num_threads(config.torch_threads or 1)
    config = replace(config, show_progress=False)  # the main process shows one bar over the runs
    logging.disable_progress_bar()
    _WORKER.update(config=config, data=SplitData(config), pretrained=pretrained, resume=resume)


def _exit_with_parent() -> None:
    """A worker exits at once when the benchmark's process dies (even by SIGKILL, which runs no cleanup): a daemon
    thread waits on multiprocessing's parent sentinel, a pipe that closes with the parent."""
    import multiprocessing
    import threading

    parent = multiprocessing.parent_process()
    if parent is None:
        return

    def watch() -> None:
        parent.join()
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _worker_run(run: Run) -> dict:
    return _run_one(_WORKER["config"], _WORKER["data"](run.split), run, _WORKER["pretrained"], _WORKER["resume"])


def _run_all(
    config: ExperimentConfig, data: SplitData, pending: list, pretrained: Path, workers: int, resume: bool, sink
) -> None:
    """Run the pending runs, in this process or in ``workers`` worker processes, handing each record to ``sink`` as
    it finishes. On an interrupt (Ctrl-C, or SIGTERM: see :func:`_terminate_as_interrupt`) the records of runs that
    finished in a worker are still handed over, the workers are stopped, and the interrupt goes on."""
    if workers <= 1:
        for run in pending:
            sink(_run_one(config, data(run.split), run, pretrained, resume))
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(
        workers, mp_context=context, initializer=_worker_setup, initargs=(config, pretrained, resume)
    )
    futures = [pool.submit(_worker_run, run) for run in pending]
    handed = set()
    try:
        for future in as_completed(futures):
            handed.add(future)
            sink(future.result())
    except BaseException:
        for future in futures:
            if future not in handed and future.done() and not future.cancelled() and future.exception() is None:
                sink(future.result())
        processes = list((pool._processes or {}).values())  # the executor has no public way to stop a running task
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            process.terminate()
        for process in processes:
            process.join(timeout=5)
        raise
    pool.shutdown(wait=True)


@contextmanager
def _terminate_as_interrupt():
    """Within the block, SIGTERM raises ``KeyboardInterrupt`` in the main thread (as Ctrl-C does), so that cleanup
    runs: finished runs are logged and worker processes are stopped instead of left orphaned."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def results_logs(output_dir: Path) -> list[ResultsLog]:
    """The benchmark's logs: ``results.jsonl`` and every shard's ``results.shard-K-of-N.jsonl``."""
    shards = sorted(Path(output_dir).glob("results.shard-*-of-*.jsonl"))
    return [ResultsLog(Path(output_dir) / "results.jsonl"), *(ResultsLog(path) for path in shards)]


def _load_all(logs: list[ResultsLog], digests: dict[str, str]) -> dict[str, dict]:
    return {key: record for log in logs for key, record in log.load(digests).items()}


@holding_output_dir
def run_benchmark(
    config: ExperimentConfig,
    data=None,
    resume: bool = True,
    shard: tuple[int, int] | None = None,
    tabulate_only: bool = False,
    revalidate: bool = False,
) -> BenchmarkResult:
    """Run (or finish) the benchmark of ``config`` and write its tables.

    With ``config.workers > 1`` (single-process launches only) the runs are spread over that many worker
    processes, each with ``torch_threads`` threads; the main process alone appends to the log. The output folder is
    locked for the run: a second benchmark on it stops at once, naming the holder's PID.

    ``shard=(k, n)`` runs only the k-th of n fixed parts of the plan (every n-th run, from the k-th), logging to its
    own ``results.shard-k-of-n.jsonl`` and writing no tables; shards run side by side (on one machine or a cluster's
    job array over a shared folder), the first to need the pretrained model trains it while the others wait. A whole
    run afterwards (or ``tabulate_only``, which runs nothing) reads every shard's log, runs what is still missing and
    writes the one table.

    ``revalidate`` trains nothing either: it re-reads the validation error of every logged run's kept model with
    fresh draws (``peft_motion.training.benchmark.revalidation``) and writes ``validation_table.md`` / ``.csv``, on
    which settings are compared; the returned result names those files.
    """
    from peft_motion.training.benchmark.lock import OutputDirLock
    from peft_motion.training.benchmark.provenance import move_aside

    if shard is not None and not (len(shard) == 2 and 1 <= shard[0] <= shard[1]):
        raise ConfigError(f"--shard: expected K/N with 1 <= K <= N, got {shard}")
    if revalidate and (shard or not resume):
        raise ConfigError("--revalidate reads the logged runs: run it without --shard / --no-resume")
    state = PartialState()
    if revalidate and state.num_processes > 1:
        raise ConfigError("--revalidate runs in one process: launch it without torchrun / accelerate launch")
    tabulate_only = tabulate_only or revalidate
    splits = SplitData(config, data)
    data = splits(split_seeds(config)[0])
    logs = results_logs(config.output_dir)
    log = ResultsLog(config.output_dir / f"results.shard-{shard[0]}-of-{shard[1]}.jsonl") if shard else logs[0]
    if not resume and state.is_main_process:
        if shard or tabulate_only:
            raise ConfigError(
                "--no-resume starts the whole benchmark afresh: run it without --shard / --tabulate-only"
            )
        for old in logs:
            if old.path.is_file():
                move_aside(old.path, "a fresh run was asked for (--no-resume)")
        logs = logs[:1]
    state.wait_for_everyone()
    if tabulate_only:
        pretrained = pretrained_checkpoint(config).resolve()
    else:
        with OutputDirLock(config.output_dir, ".peft-motion.pretrain.lock", wait=True):
            pretrained = _ensure_pretrained(config, data, resume).resolve()
    source_test = getattr(data, "source_test", None)
    planned = plan_runs(config, own_domain=source_test is not None and len(source_test) > 0)
    digests = {run.id: accepted_settings(config, run, pretrained) for run in planned}
    done = _load_all(logs, digests)
    mine = planned[shard[0] - 1 :: shard[1]] if shard else planned
    pending = [] if tabulate_only else [run for run in mine if run.id not in done]
    workers = min(config.workers, len(pending)) if state.num_processes == 1 else 1
    progress = tqdm(
        total=len(pending),
        desc=f"benchmark {config.name}",
        unit="run",
        disable=not config.show_progress or not state.is_main_process,
    )

    def sink(record: dict) -> None:
        if state.is_main_process:
            log.append(record)
        progress.set_postfix_str(run_id(record["method"], record["n_target"], record["seed"], record.get("split")))
        progress.update()
        state.wait_for_everyone()

    with _terminate_as_interrupt():
        _run_all(config, splits, pending, pretrained, workers, resume, sink)
    progress.close()
    records = list(_load_all(results_logs(config.output_dir), digests).values())
    paths, plots = (None, None, ""), []
    if revalidate:
        return _revalidate(config, records, splits, pretrained)
    if state.is_main_process and not shard:
        paths = _write_tables(config, records, splits, _table_metrics(records, config.evaluation.num_samples))
        plots = write_plots(config, data, records)
    state.wait_for_everyone()
    table_md, table_csv, markdown = paths
    return BenchmarkResult(
        results=log.path,
        table_md=table_md or config.output_dir / "table.md",
        table_csv=table_csv or config.output_dir / "table.csv",
        markdown=markdown,
        pretrained=pretrained,
        ran=len(pending),
        skipped=len(done),
        plots=plots,
    )


def _write_tables(
    config: ExperimentConfig, records: list[dict], splits: SplitData, metrics, split="target_test", **options
):
    """The benchmark's tables of ``records`` (evaluated on ``split``, with constant velocity on the same windows) in
    its output folder: :func:`write_tables` with the config's methods, units and references."""
    k = config.evaluation.num_samples
    return write_tables(
        records,
        config.output_dir,
        metrics=metrics,
        methods=[m.name for m in config.adapt.methods],
        unit=_metric_unit(config, metrics),
        references=constant_velocity_rows([splits(s) for s in split_seeds(config)], k, split),
        paired_against=config.evaluation.paired_against or _full_fine_tuning(config),
        val_rounds=config.evaluation.val_rounds,
        **options,
    )


def _revalidate(config: ExperimentConfig, records: list[dict], splits: SplitData, pretrained: Path):
    """``run_benchmark(..., revalidate=True)``: the validation re-read of the logged runs, tabulated; the result's
    ``ran`` / ``skipped`` count the re-reads evaluated now / reused from the log."""
    from peft_motion.training.benchmark.revalidation import LOG_NAME, REVALIDATION_SEED_OFFSET, revalidate

    rows, evaluated = revalidate(config, records, splits, pretrained)
    k, goals_only = config.evaluation.num_samples, config.evaluation.goals_only
    caption = (
        f"**Target validation windows, re-read** with fresh goal draws (each run's seed + {REVALIDATION_SEED_OFFSET}, "
        f"{config.evaluation.num_rounds} rounds{', goals only' if goals_only else ''}) for the model each run kept: "
        "compare settings here, not on the test tables."
    )
    metrics = (f"min_fde_{k}",) if goals_only else _table_metrics(rows, k)
    paths = _write_tables(
        config, rows, splits, metrics, "target_val", stem="validation_table", windows="validation", caption=caption
    )
    return BenchmarkResult(config.output_dir / LOG_NAME, *paths, pretrained, evaluated, len(rows) - evaluated)


def _full_fine_tuning(config: ExperimentConfig) -> str | None:
    """The name of the benchmark's first full fine-tuning method: the second reference of the paired comparisons."""
    return next((m.name for m in config.adapt.methods if m.method == "full"), None)


def constant_velocity_rows(splits: list, k: int, split: str = "target_test") -> dict[str, dict[str, float]]:
    """Constant velocity on the ``split`` windows (the target test set) of each split's data, averaged over the
    splits, as table rows: one guess, and the ``k``-guess fan (each scored with the table's top-``k`` metric names).
    Empty for data without trajectories in pixels (Level 5)."""
    from peft_motion.baselines import CV_FAN, constant_velocity_baselines

    if not splits or any(not hasattr(getattr(data, "windows", None), "xy") for data in splits):
        return {}
    scores = [constant_velocity_baselines(d.windows, getattr(d, split).indices, k) for d in splits]
    spread = f"±{CV_FAN['angle_spread']:g}°, ±{CV_FAN['speed_spread']:.0%} speed"
    rows = {
        "constant velocity (1 guess)": ("constant_velocity", 1),
        f"constant velocity, {k}-guess fan ({spread})": (f"constant_velocity_fan_{k}", k),
    }
    return {
        label: {
            f"min_{e}_{k}": float(np.mean([score[name][f"min_{e}_{guesses}"] for score in scores]))
            for e in ("ade", "fde")
        }
        for label, (name, guesses) in rows.items()
    }


def _table_metrics(records: list[dict], k: int) -> tuple[str, ...]:
    """Top-K FDE and ADE, then the closed-loop ADE and FDE where the runs measured them (Level 5)."""
    closed_loop = tuple(m for m in ("closed_loop_ade", "closed_loop_fde") if any(m in r["metrics"] for r in records))
    return (f"min_fde_{k}", f"min_ade_{k}", *closed_loop)


def _metric_unit(config: ExperimentConfig, metrics: tuple[str, ...]) -> dict[str, str]:
    """Each column's units, as the dataset's task states them (original pixels; Level 5: metres, open or closed
    loop)."""
    task = _task(config)
    return {metric: task.unit(metric) for metric in metrics}


def _task(config: ExperimentConfig):
    """The task (``peft_motion.tasks``) the experiment's dataset makes batches for."""
    return task_named(dataset_entry(config.data.dataset).task)


def _forecasts(model, batch, num_samples: int, seed: int):
    generator = torch.Generator().manual_seed(seed)
    model.eval()
    return model.predict(
        batch["scene"], batch["observed_maps"], observed=batch["observed"], num_goals=num_samples, generator=generator
    )


def _plot_batch(config: ExperimentConfig, data, split: str, count: int | None = None):
    dataset = getattr(data, split)
    count = min(config.evaluation.plot_scenes if count is None else count, len(dataset))
    if count < 1:
        raise ValueError(f"nothing to plot: {split} has {len(dataset)} windows and {count} were asked for")
    return data.collator([dataset[i] for i in range(count)])


def plot_adaptation(
    config: ExperimentConfig,
    data,
    adapted_dir: Path,
    out_path: Path,
    label: str = "adapted",
    seed: int = 1,
    base_dir: Path | None = None,
    split: str = "target_test",
    count: int | None = None,
) -> list[Path]:
    """Two PNGs of the first ``count`` (default ``evaluation.plot_scenes``) windows of ``split``, for the model or
    adapter in ``adapted_dir`` against the base (``base_dir``, default the experiment's pretrained model):
    ``out_path``, the pretrained and the adapted predictions side by side, and ``<stem>_goal_change.png``, the
    paper's goal-heatmap difference (adapted − pretrained goal probability, with the adapted predictions)."""
    from peft_motion.metrics import min_fde_k
    from peft_motion.viz import goal_probability_map, plot_before_after, plot_goal_change, save_figure

    batch = _plot_batch(config, data, split, count)
    base = load_model(config, base_dir or pretrained_checkpoint(config))
    adapted = load_model(config, adapted_dir)
    before, after = (_forecasts(model, batch, config.evaluation.num_samples, seed) for model in (base, adapted))
    temperature = getattr(getattr(base, "config", None), "temperature", 1.0)
    goal_before, goal_after = (goal_probability_map(p.goal_logits, temperature) for p in (before, after))
    fde_before, fde_after = (min_fde_k(p.goals, batch["future"][:, -1], batch["pixel_scale"]) for p in (before, after))
    scene_ids = getattr(getattr(data, "windows", None), "scene_id", None)
    samples = []
    for i in range(len(batch["scene"])):
        window = int(batch["sample_id"][i])
        scene = f"{scene_ids[window]} " if scene_ids is not None else ""
        samples.append(
            {
                "scene": batch["scene"][i],
                "observed": batch["observed"][i],
                "future": batch["future"][i],
                "before": before.trajectories[i],
                "after": after.trajectories[i],
                "label": f"{scene}#{window}",
                "before_fde": float(fde_before[i]),
                "after_fde": float(fde_after[i]),
            }
        )
    out_path = Path(out_path)
    paths = [save_figure(plot_before_after(samples, titles=("pretrained", label)), out_path)]
    changes = [
        {**sample, "predictions": sample["after"], "before": goal_before[i], "after": goal_after[i]}
        for i, sample in enumerate(samples)
    ]
    title = f"{label}: adapted − pretrained goal probability"
    paths.append(
        save_figure(plot_goal_change(changes, title=title), out_path.with_name(f"{out_path.stem}_goal_change.png"))
    )
    return paths


def write_plots(config: ExperimentConfig, data, records: list[dict] = ()) -> list[Path]:
    """The benchmark's figures (``<output_dir>/plots``): :func:`plot_adaptation` of each method's run at the largest
    N_target with the first seed (of the first split), where that run's model exists, and :func:`plot_curves` of
    every method and N_target. No forecast plots for a task without them (the Level 5 planner's rasters) or with
    ``evaluation.plot_scenes: 0``."""
    paths = plot_curves(config, records)
    if not _task(config).forecast_plots or not config.evaluation.plot_scenes or not config.adapt.seeds:
        return paths
    seed, split = config.adapt.seeds[0], split_seeds(config)[0]
    for spec in config.adapt.methods:
        n_target = max(spec.n_target or config.adapt.n_target)
        model_dir = config.output_dir / "runs" / Run(spec.name, n_target, seed, split).folder / "model"
        if (model_dir / "config.json").is_file() or (model_dir / "adapter_config.json").is_file():
            out = config.output_dir / "plots" / f"{spec.name}_n{n_target}.png"
            paths += plot_adaptation(config, data, model_dir, out, label=f"{spec.name}, N={n_target}", seed=seed)
    return paths


def plot_curves(config: ExperimentConfig, records: list[dict]) -> list[Path]:
    """``<output_dir>/plots/curve_<method>_n<N>.png``: the learning curves of a method at one N_target over its
    seeds and splits (``peft_motion.viz.plot_learning_curves``: validation metric from epoch 0, training loss,
    the selected epochs), from each run's ``learning_curve.json``."""
    import json

    from peft_motion.viz import plot_learning_curves, save_figure

    metric = f"eval_min_{config.evaluation.val_metric}_{config.evaluation.num_samples}"
    paths, cells = [], {}
    for record in records:
        if record["method"] in _REFERENCE_SPLITS:
            continue
        run = Run(record["method"], int(record["n_target"]), record["seed"], record.get("split"))
        curve = config.output_dir / "runs" / run.folder / "learning_curve.json"
        if curve.is_file():
            cell = cells.setdefault((run.method, run.n_target), ([], []))
            cell[0].append(json.loads(curve.read_text()))
            cell[1].append(record.get("selected_epoch"))
    for (method, n_target), (curves, selected) in sorted(cells.items()):
        title = f"{config.name}: {method}, N={n_target}, {len(curves)} runs (mean ± std)"
        out = config.output_dir / "plots" / f"curve_{method}_n{n_target}.png"
        paths.append(save_figure(plot_learning_curves(curves, metric, selected, title), out))
    return paths
