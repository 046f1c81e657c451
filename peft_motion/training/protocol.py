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

import torch
from accelerate import PartialState
from tqdm.auto import tqdm

from peft_motion.training.config import ExperimentConfig
from peft_motion.training.experiment import (
    adapt,
    generalization_error,
    load_model,
    model_config,
    pretrain,
    pretrained_checkpoint,
)
from peft_motion.training.lock import holding_output_dir
from peft_motion.training.results import GENERALIZATION, OWN_DOMAIN, ResultsLog, run_id, write_tables


__all__ = ["BenchmarkResult", "plan_runs", "plot_adaptation", "run_benchmark", "write_plots"]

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


def plan_runs(config: ExperimentConfig, own_domain: bool = False) -> list[tuple[str, int, int]]:
    """``(method, n_target, seed)`` of every run: first the base's error on its own domain (with ``own_domain``: the
    data has a source test set; one run, the first seed) and its generalization error (``n_target = 0``, every
    seed), then seed by seed each method at its N_target, so that an interrupted benchmark has whole seeds."""
    seeds = config.adapt.seeds
    runs = [(OWN_DOMAIN, 0, seeds[0])] if own_domain and seeds else []
    runs += [(GENERALIZATION, 0, seed) for seed in seeds]
    runs += [
        (m.name, n, seed) for seed in seeds for m in config.adapt.methods for n in m.n_target or config.adapt.n_target
    ]
    return runs


def _ensure_pretrained(config: ExperimentConfig, data, resume: bool = True) -> Path:
    if config.pretrain.checkpoint:
        return pretrained_checkpoint(config)
    return pretrain(config, data, resume=resume)


def run_settings(config: ExperimentConfig, run: tuple[str, int, int], pretrained: Path) -> str:
    """The digest of the settings a run's result depends on (stored with its row of ``results.jsonl``)."""
    from peft_motion.training.provenance import adaptation_settings, generalization_settings, settings_digest

    method, n_target, seed = run
    if method == GENERALIZATION:
        return settings_digest({**generalization_settings(config, pretrained), "seed": seed})
    if method == OWN_DOMAIN:
        split = _REFERENCE_SPLITS[OWN_DOMAIN]
        return settings_digest({**generalization_settings(config, pretrained), "seed": seed, "split": split})
    return settings_digest(adaptation_settings(config, config.method(method), n_target, seed, pretrained))


def _run_one(config: ExperimentConfig, data, run: tuple[str, int, int], pretrained: Path, resume: bool = True) -> dict:
    method, n_target, seed = run
    run_dir = config.output_dir / "runs" / method / f"n{n_target}" / f"seed{seed}"
    if method in _REFERENCE_SPLITS:
        metrics, total = generalization_error(config, data, seed, run_dir, pretrained, split=_REFERENCE_SPLITS[method])
        record = {"method": method, "n_target": 0, "seed": seed, "metrics": metrics, "trainable": 0, "total": total}
    else:
        record = adapt(config, data, config.method(method), n_target, seed, run_dir, pretrained, resume).record()
    return {**record, "settings": run_settings(config, run, pretrained)}


_WORKER = {}


def _worker_setup(config: ExperimentConfig, pretrained: Path, resume: bool = True) -> None:
    from transformers.utils import logging

    from peft_motion.training.data import build_experiment_data

    _exit_with_parent()
    torch.set_num_threads(config.torch_threads or 1)
    config = replace(config, show_progress=False)  # the main process shows one bar over the runs
    logging.disable_progress_bar()
    data = build_experiment_data(config, model_config(config))
    _WORKER.update(config=config, data=data, pretrained=pretrained, resume=resume)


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


def _worker_run(run: tuple[str, int, int]) -> dict:
    return _run_one(_WORKER["config"], _WORKER["data"], run, _WORKER["pretrained"], _WORKER["resume"])


def _run_all(
    config: ExperimentConfig, data, pending: list, pretrained: Path, workers: int, resume: bool, sink
) -> None:
    """Run the pending runs, in this process or in ``workers`` worker processes, handing each record to ``sink`` as
    it finishes. On an interrupt (Ctrl-C, or SIGTERM: see :func:`_terminate_as_interrupt`) the records of runs that
    finished in a worker are still handed over, the workers are stopped, and the interrupt goes on."""
    if workers <= 1:
        for run in pending:
            sink(_run_one(config, data, run, pretrained, resume))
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


@holding_output_dir
def run_benchmark(config: ExperimentConfig, data=None, resume: bool = True) -> BenchmarkResult:
    """Run (or finish) the benchmark of ``config`` and write its tables.

    With ``config.workers > 1`` (single-process launches only) the runs are spread over that many worker
    processes, each with ``torch_threads`` threads; the main process alone appends to the log. The output folder is
    locked for the run: a second benchmark on it stops at once, naming the holder's PID.
    """
    from peft_motion.training.data import build_experiment_data
    from peft_motion.training.provenance import move_aside

    state = PartialState()
    data = data or build_experiment_data(config, model_config(config))
    log = ResultsLog(config.output_dir / "results.jsonl")
    if not resume and state.is_main_process and log.path.is_file():
        move_aside(log.path, "a fresh run was asked for (--no-resume)")
    state.wait_for_everyone()
    pretrained = _ensure_pretrained(config, data, resume).resolve()
    source_test = getattr(data, "source_test", None)
    planned = plan_runs(config, own_domain=source_test is not None and len(source_test) > 0)
    digests = {run_id(*run): run_settings(config, run, pretrained) for run in planned}
    done = log.load(digests)
    pending = [run for run in planned if run_id(*run) not in done]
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
        progress.set_postfix_str(run_id(record["method"], record["n_target"], record["seed"]))
        progress.update()
        state.wait_for_everyone()

    with _terminate_as_interrupt():
        _run_all(config, data, pending, pretrained, workers, resume, sink)
    progress.close()
    records = list(log.load(digests).values())
    paths, plots = (None, None, ""), []
    if state.is_main_process:
        k = config.evaluation.num_samples
        paths = write_tables(
            records,
            config.output_dir,
            metrics=(f"min_fde_{k}", f"min_ade_{k}"),
            methods=[m.name for m in config.adapt.methods],
            unit=_metric_unit(config),
            references=constant_velocity_rows(data, k),
        )
        plots = write_plots(config, data)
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


def constant_velocity_rows(data, k: int) -> dict[str, dict[str, float]]:
    """Constant velocity on the target test set, as table rows: one guess, and the ``k``-guess fan (each scored
    with the table's top-``k`` metric names). Empty for data without trajectories in pixels (Level 5)."""
    from peft_motion.baselines import CV_FAN, constant_velocity_baselines

    windows = getattr(data, "windows", None)
    if windows is None or not hasattr(windows, "xy"):
        return {}
    baselines = constant_velocity_baselines(windows, data.target_test.indices, k)
    one, fan = baselines["constant_velocity"], baselines[f"constant_velocity_fan_{k}"]
    spread = f"±{CV_FAN['angle_spread']:g}°, ±{CV_FAN['speed_spread']:.0%} speed"
    return {
        "constant velocity (1 guess)": {f"min_{e}_{k}": one[f"min_{e}_1"] for e in ("ade", "fde")},
        f"constant velocity, {k}-guess fan ({spread})": {f"min_{e}_{k}": fan[f"min_{e}_{k}"] for e in ("ade", "fde")},
    }


def _metric_unit(config: ExperimentConfig) -> str:
    """Level 5 errors are open-loop metres; the heatmap datasets' are original pixels (the results' default)."""
    return "metres, open loop" if config.data.dataset == "l5" else "original pixels"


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
    from peft_motion.viz import goal_probability_map, plot_before_after, plot_goal_change, save_figure

    batch = _plot_batch(config, data, split, count)
    base = load_model(config, base_dir or pretrained_checkpoint(config))
    adapted = load_model(config, adapted_dir)
    before, after = (_forecasts(model, batch, config.evaluation.num_samples, seed) for model in (base, adapted))
    temperature = getattr(getattr(base, "config", None), "temperature", 1.0)
    goal_before, goal_after = (goal_probability_map(p.goal_logits, temperature) for p in (before, after))
    samples = [
        {
            "scene": batch["scene"][i],
            "observed": batch["observed"][i],
            "future": batch["future"][i],
            "before": before.trajectories[i],
            "after": after.trajectories[i],
            "label": f"window {int(batch['sample_id'][i])}",
        }
        for i in range(len(batch["scene"]))
    ]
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


def write_plots(config: ExperimentConfig, data) -> list[Path]:
    """The benchmark's figures (``<output_dir>/plots``): :func:`plot_adaptation` of each method's run at the largest
    N_target with the first seed, where that run's model exists. None for data without scene maps (Level 5) or with
    ``evaluation.plot_scenes: 0``."""
    if config.data.dataset == "l5" or not config.evaluation.plot_scenes or not config.adapt.seeds:
        return []
    paths, seed = [], config.adapt.seeds[0]
    for spec in config.adapt.methods:
        n_target = max(spec.n_target or config.adapt.n_target)
        model_dir = config.output_dir / "runs" / spec.name / f"n{n_target}" / f"seed{seed}" / "model"
        if (model_dir / "config.json").is_file() or (model_dir / "adapter_config.json").is_file():
            out = config.output_dir / "plots" / f"{spec.name}_n{n_target}.png"
            paths += plot_adaptation(config, data, model_dir, out, label=f"{spec.name}, N={n_target}", seed=seed)
    return paths
