"""The paper's few-shot protocol: methods × N_target × seeds from one pretrained model, resumable, tabulated.

``run_benchmark`` pretrains (or loads) the source model, measures its generalization error on the target
test set, adapts it with every configured method to every N_target with every seed, appends one JSON
line per finished run to ``<output_dir>/results.jsonl`` (runs already there are skipped, so an
interrupted benchmark resumes), and writes ``table.md`` / ``table.csv``. ``plot_adaptation`` draws a
few target test scenes before and after one adaptation run. Under ``torchrun`` every process runs the
loop (each Trainer spans all of them); only the main process writes.
"""

from contextlib import contextmanager
from dataclasses import dataclass, replace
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
from peft_motion.training.results import GENERALIZATION, ResultsLog, run_id, write_tables


__all__ = ["BenchmarkResult", "plan_runs", "plot_adaptation", "run_benchmark"]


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


def plan_runs(config: ExperimentConfig) -> list[tuple[str, int, int]]:
    """``(method, n_target, seed)`` of every run, the generalization error (``n_target = 0``) first."""
    seeds = config.adapt.seeds
    runs = [(GENERALIZATION, 0, seed) for seed in seeds]
    runs += [(m.name, n, seed) for m in config.adapt.methods for n in config.adapt.n_target for seed in seeds]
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
    return settings_digest(adaptation_settings(config, config.method(method), n_target, seed, pretrained))


def _run_one(config: ExperimentConfig, data, run: tuple[str, int, int], pretrained: Path, resume: bool = True) -> dict:
    method, n_target, seed = run
    run_dir = config.output_dir / "runs" / method / f"n{n_target}" / f"seed{seed}"
    if method == GENERALIZATION:
        metrics, total = generalization_error(config, data, seed, run_dir, pretrained)
        record = {"method": method, "n_target": 0, "seed": seed, "metrics": metrics, "trainable": 0, "total": total}
    else:
        record = adapt(config, data, config.method(method), n_target, seed, run_dir, pretrained, resume).record()
    return {**record, "settings": run_settings(config, run, pretrained)}


_WORKER = {}


def _worker_setup(config: ExperimentConfig, pretrained: Path, resume: bool = True) -> None:
    from transformers.utils import logging

    from peft_motion.training.data import build_experiment_data

    torch.set_num_threads(config.torch_threads or 1)
    config = replace(config, show_progress=False)  # the main process shows one bar over the runs
    logging.disable_progress_bar()
    data = build_experiment_data(config, model_config(config))
    _WORKER.update(config=config, data=data, pretrained=pretrained, resume=resume)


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


def run_benchmark(config: ExperimentConfig, data=None, resume: bool = True) -> BenchmarkResult:
    """Run (or finish) the benchmark of ``config`` and write its tables.

    With ``config.workers > 1`` (single-process launches only) the runs are spread over that many worker
    processes, each with ``torch_threads`` threads; the main process alone appends to the log.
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
    digests = {run_id(*run): run_settings(config, run, pretrained) for run in plan_runs(config)}
    done = log.load(digests)
    pending = [run for run in plan_runs(config) if run_id(*run) not in done]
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
    paths = (None, None, "")
    if state.is_main_process:
        k = config.evaluation.num_samples
        paths = write_tables(
            records,
            config.output_dir,
            metrics=(f"min_fde_{k}", f"min_ade_{k}"),
            methods=[m.name for m in config.adapt.methods],
            unit=_metric_unit(config),
        )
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
    )


def _metric_unit(config: ExperimentConfig) -> str:
    """Level 5 errors are open-loop metres; the heatmap datasets' are original pixels (the results' default)."""
    return "metres, open loop" if config.data.dataset == "l5" else "original pixels"


def _predict(model, batch, num_samples: int, seed: int) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    model.eval()
    return model.predict(
        batch["scene"], batch["observed_maps"], observed=batch["observed"], num_goals=num_samples, generator=generator
    ).trajectories


def plot_adaptation(
    config: ExperimentConfig, data, adapted_dir: Path, out_path: Path, label: str = "adapted", seed: int = 1
) -> Path:
    """PNG of ``evaluation.plot_scenes`` target test windows: pretrained vs adapted predictions."""
    from peft_motion.viz import plot_before_after, save_figure

    count = min(config.evaluation.plot_scenes, len(data.target_test))
    batch = data.collator([data.target_test[i] for i in range(count)])
    before = _predict(load_model(config, pretrained_checkpoint(config)), batch, config.evaluation.num_samples, seed)
    after = _predict(load_model(config, adapted_dir), batch, config.evaluation.num_samples, seed)
    samples = [
        {
            "scene": batch["scene"][i],
            "observed": batch["observed"][i],
            "future": batch["future"][i],
            "before": before[i],
            "after": after[i],
            "label": f"window {int(batch['sample_id'][i])}",
        }
        for i in range(count)
    ]
    return save_figure(plot_before_after(samples, titles=("pretrained", label)), out_path)
