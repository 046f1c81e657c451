"""Where one adaptation run of the paper's protocol spends its time, phase by phase, before and after a change.

Runs ``peft_motion.training.benchmark.experiment.adapt`` (one method, one N_target, one seed: train, validate each epoch,
early stop, test) from an experiment YAML and splits its wall time into exclusive phases:

- ``training``: ``MotionTrainer.training_step`` (forward, backward; the optimizer step is in ``other``),
- ``validation``: the per-epoch ``evaluate`` (its sampling and decoding),
- ``test``: the final evaluation on the target test set,
- ``data``: building samples and batches (``TrajectoryDataset.__getitem__``, the collator), inside any phase,
- ``I/O``: checkpoints and the saved model (``Trainer._save_checkpoint``, ``save_model``, loading the best model),
- ``other``: the rest (Trainer bookkeeping, optimizer step, model loading).

Each ``--val-metric`` given is one run in the same process (``ade``: the authors' validation, whole trajectories;
``fde``: goals only), so the report shows the phase that dominated before and after. ``--mode scene`` uses the
whole-scene canvas instead of the config's crop (slow on a CPU: cap it with ``--epochs``).

    python bench/bench_protocol.py experiments/sdd_ped_to_biker_real.yaml [--method mosa] [--n-target 30]
        [--val-metric ade fde] [--epochs 100] [--mode crop|scene] [--threads 2] [--precision fp32|bf16|auto]
        [--max-test-windows N]

Wall-clock seconds of one run each; run it on a quiet machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
import warnings
from contextlib import ExitStack, contextmanager
from pathlib import Path

import torch

from peft_motion.data.datasets import TrajectoryCollator, TrajectoryDataset
from peft_motion.training.benchmark.experiment import adapt, model_config, pretrained_checkpoint
from peft_motion.training.datasets.windows import build_experiment_data
from peft_motion.training.schema.config import load_experiment_config
from peft_motion.training.trainer import MotionTrainer


PHASES = ("training", "validation", "test", "data", "I/O", "other")


class PhaseClock:
    """Exclusive wall time per phase: time spent in a nested phase is not counted in the enclosing one."""

    def __init__(self):
        self.seconds = dict.fromkeys(PHASES, 0.0)
        self._stack: list[list] = []  # [phase, start, nested seconds]

    @contextmanager
    def phase(self, name: str):
        self._stack.append([name, time.perf_counter(), 0.0])
        try:
            yield
        finally:
            phase, start, nested = self._stack.pop()
            spent = time.perf_counter() - start
            self.seconds[phase] += spent - nested
            if self._stack:
                self._stack[-1][2] += spent

    def wrap(self, owner, attribute: str, name):
        """Patch ``owner.attribute`` so that each call is timed under ``name`` (or ``name(*args, **kwargs)``)."""
        original = getattr(owner, attribute)
        clock = self

        def timed(*args, **kwargs):
            with clock.phase(name(*args, **kwargs) if callable(name) else name):
                return original(*args, **kwargs)

        @contextmanager
        def patched():
            setattr(owner, attribute, timed)
            try:
                yield
            finally:
                setattr(owner, attribute, original)

        return patched()


def _evaluation_phase(trainer, eval_dataset=None, ignore_keys=None, metric_key_prefix="eval"):
    return "validation" if metric_key_prefix == "eval" else "test"


def time_run(config, data, method: str, n_target: int, out: Path) -> tuple[dict, float, object]:
    clock = PhaseClock()
    start = time.perf_counter()
    with ExitStack() as stack:
        stack.enter_context(clock.wrap(MotionTrainer, "training_step", "training"))
        stack.enter_context(clock.wrap(MotionTrainer, "evaluate", _evaluation_phase))
        stack.enter_context(clock.wrap(TrajectoryDataset, "__getitem__", "data"))
        stack.enter_context(clock.wrap(TrajectoryCollator, "__call__", "data"))
        for attribute in ("_save_checkpoint", "save_model", "_load_best_model"):
            stack.enter_context(clock.wrap(MotionTrainer, attribute, "I/O"))
        result = adapt(config, data, config.method(method), n_target, config.adapt.seeds[0], out, resume=False)
    total = time.perf_counter() - start
    clock.seconds["other"] = total - sum(v for k, v in clock.seconds.items() if k != "other")
    return clock.seconds, total, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("config", type=Path)
    parser.add_argument("--method", default="mosa")
    parser.add_argument("--n-target", type=int, default=30)
    parser.add_argument("--val-metric", nargs="+", default=["ade", "fde"], choices=("ade", "fde"))
    parser.add_argument("--epochs", type=float, default=None, help="override adapt.epochs")
    parser.add_argument("--mode", choices=("crop", "scene"), default=None, help="override data.mode")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--precision", choices=("fp32", "bf16", "auto"), default=None, help="override precision")
    parser.add_argument("--max-test-windows", type=int, default=None)
    args = parser.parse_args()

    torch.set_num_threads(args.threads)
    warnings.simplefilter("ignore")
    config = load_experiment_config(args.config)
    config = dataclasses.replace(config, show_progress=False, torch_threads=args.threads, workers=1)
    if args.precision:
        config.precision = args.precision
    if args.mode:
        config.data.mode = args.mode
    if args.epochs is not None:
        config.adapt.epochs = args.epochs
    if args.max_test_windows is not None:
        config.evaluation.max_test_windows = args.max_test_windows
    data = build_experiment_data(config, model_config(config))
    print(
        f"{config.name}: {args.method}, N={args.n_target}, seed {config.adapt.seeds[0]}, mode {config.data.mode}"
        f"{'' if config.data.mode == 'scene' else f' {config.data.crop_size} px'}, precision {config.precision}, "
        f"threads {args.threads}, up to {config.adapt.epochs:g} epochs (early stop {config.adapt.early_stop}), "
        f"{len(data.target_val)} validation / {len(data.target_test)} test windows, base {pretrained_checkpoint(config)}"
    )
    header = f"{'val metric':<11}{'epochs':>7}" + "".join(f"{p:>13}" for p in PHASES) + f"{'total s':>10}  largest"
    print(header)
    for metric in args.val_metric:
        config.evaluation.val_metric = metric
        with tempfile.TemporaryDirectory() as out:
            seconds, total, result = time_run(config, data, args.method, args.n_target, Path(out))
        largest = max(seconds, key=seconds.get)
        cells = "".join(f"{seconds[p]:>8.3f} {seconds[p] / total:>4.0%}" for p in PHASES)
        print(f"{metric:<11}{result.epochs:>7.0f}{cells}{total:>10.1f}  {largest}")
        k = config.evaluation.num_samples
        ade, fde = result.metrics[f"min_ade_{k}"], result.metrics[f"min_fde_{k}"]
        print(f"{'':<11}test top-{k} ADE / FDE {ade:.2f} / {fde:.2f}, selected on {result.selection_metric}")


if __name__ == "__main__":
    main()
