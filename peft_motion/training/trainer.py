"""``MotionTrainer``: ``transformers.Trainer`` for goal-heatmap forecasters (Y-Net, Y-Net-Mod, PEFT-wrapped).

It owns what the stock Trainer cannot know: the heatmap loss (``compute_loss``), K-sample prediction with
top-K metrics in original units (``prediction_step`` + ``compute_metrics``), the paper's optimizer (Adam)
and learning-rate schedules (``create_scheduler``), and ``motion_training_arguments``, the
TrainingArguments the paper's protocol needs (per-epoch evaluation, selection on validation ADE, CPU
when no GPU, batch columns kept). Launch it under ``torchrun`` / ``accelerate launch`` for several
processes; nothing here is specific to one process.
"""

import math
import os

import numpy as np
import torch
from transformers import EarlyStoppingCallback, PrinterCallback, Trainer, TrainerCallback, TrainingArguments

from peft_motion import memory
from peft_motion.deprecation import moved_names
from peft_motion.metrics import min_fde_k
from peft_motion.output import progress_bars, warn
from peft_motion.precision import autocast, resolve_precision
from peft_motion.tasks import HEATMAP, task_for_batch
from peft_motion.training.schema.config import BATCHINGS, LR_SCHEDULES, VALIDATION_METRICS


__all__ = [
    "BATCHINGS",
    "LR_SCHEDULES",
    "LearningCurve",
    "MotionTrainer",
    "early_stopping",
    "motion_training_arguments",
]

_DEFAULT_OPTIM = TrainingArguments.__dataclass_fields__["optim"].default
_DEFAULT_SCHEDULE = {"lr_scheduler_type": TrainingArguments.__dataclass_fields__["lr_scheduler_type"].default}


def motion_training_arguments(
    output_dir: str,
    *,
    learning_rate: float,
    num_train_epochs: float,
    batch_size: int = 10,
    seed: int = 1,
    num_samples: int = 20,
    evaluate: bool = True,
    show_progress: bool = True,
    **overrides,
) -> TrainingArguments:
    """TrainingArguments for the paper's protocol.

    Evaluates and checkpoints once per epoch and, when ``evaluate``, keeps the checkpoint with the lowest
    validation ``min_ade_{num_samples}`` (reloaded at the end). No gradient clipping (``max_grad_norm=0``, the
    authors' training; transformers' default clips at 1) and no weight decay. ``optim`` and ``lr_scheduler_type``
    are left at transformers' defaults, so that :class:`MotionTrainer` trains with Adam and its ``lr_schedule``.
    Runs on CPU when no GPU is visible. ``overrides`` go to ``TrainingArguments`` unchanged and win over all of
    these (e.g. ``max_grad_norm=1.0``, ``optim="sgd"``, ``metric_for_best_model="min_fde_20"``).
    """
    per_epoch = "epoch" if evaluate else "no"
    arguments = {
        "output_dir": output_dir,
        "learning_rate": learning_rate,
        "num_train_epochs": num_train_epochs,
        "per_device_train_batch_size": batch_size,
        "per_device_eval_batch_size": batch_size,
        "weight_decay": 0.0,
        "max_grad_norm": 0.0,
        "seed": seed,
        "eval_strategy": per_epoch,
        "save_strategy": "epoch",
        "logging_strategy": "epoch",
        "save_total_limit": 1,
        "load_best_model_at_end": evaluate,
        "metric_for_best_model": f"min_ade_{num_samples}" if evaluate else None,
        "greater_is_better": False if evaluate else None,
        # Batches carry metric-only keys (future, pixel_scale, sample_id): keep every column.
        "remove_unused_columns": False,
        "label_names": ["future"],
        "use_cpu": not torch.cuda.is_available(),
        "disable_tqdm": not show_progress,
        "report_to": "none",
        "dataloader_num_workers": 0,
    }
    arguments.update(overrides)
    return TrainingArguments(**arguments)


def early_stopping(patience: int | None) -> list:
    """The paper's early stop (no better validation ADE for ``patience`` epochs) as Trainer callbacks."""
    return [] if not patience else [EarlyStoppingCallback(early_stopping_patience=patience)]


class SmoothedSelection(TrainerCallback):
    """Model selection on the mean of the last ``window`` validation values of ``metric`` (the authors' ``--smooth_val``).

    Each evaluation gets ``eval_smoothed_<metric>``: the mean of the last ``window`` values, or ``inf`` while fewer
    than ``window`` exist (as the authors', no epoch before the window is full can be selected), which
    ``metric_for_best_model="smoothed_<metric>"`` and early stopping then read. Unlike the authors' code, the
    checkpoint kept is the one of the epoch that scored best, not the weights of five epochs earlier. The evaluation
    of the base before any step (``eval_on_start``, step 0) is not part of the window.
    Add it before :class:`EarlyStoppingCallback` so that the smoothed value exists when that one reads it.
    """

    def __init__(self, metric: str, window: int):
        if window < 1:
            raise ValueError(f"SmoothedSelection: window must be >= 1, got {window}")
        self.metric, self.window = metric, window
        self.history: list[float] = []

    def on_train_begin(self, args, state, control, **kwargs):
        # A resumed run's earlier validations are in the restored log: the window continues where it stopped.
        key = f"eval_{self.metric}"
        self.history = [float(entry[key]) for entry in state.log_history if key in entry and entry.get("step")]

    def on_evaluate(self, args, state, control, metrics=None, **kwargs):
        value = (metrics or {}).get(f"eval_{self.metric}")
        if value is not None and state.global_step == 0:  # the base before any step (``eval_on_start``)
            metrics[f"eval_smoothed_{self.metric}"] = float("inf")  # a reference point, never in the window
        elif value is not None:  # other evaluations (a test set with another prefix) are left alone
            self.history.append(float(value))
            recent = self.history[-self.window :]
            full = len(recent) == self.window
            metrics[f"eval_smoothed_{self.metric}"] = sum(recent) / len(recent) if full else float("inf")


class LearningCurve(TrainerCallback):
    """Writes the validation curve (``learning_curve.json`` and a ``learning_curve.png`` of ADE / FDE per
    evaluation) into the Trainer's output folder after every evaluation; ``copy_to`` copies them next to a model.

    Each point has ``step``, ``epoch``, the validation metrics, ``eval_loss`` where the validation reports it
    (``MotionTrainer(validation_loss=True)``) and ``loss``, the mean training loss logged at that step (absent at
    step 0, the base before any step, which ``eval_on_start`` evaluates)."""

    NAMES = ("learning_curve.json", "learning_curve.png")

    def __init__(self, metric_prefix: str = "eval_min_"):
        self.metric_prefix = metric_prefix

    def on_evaluate(self, args, state, control, metrics=None, **kwargs):
        if not state.is_world_process_zero:
            return
        from pathlib import Path

        from peft_motion.data.cache import save_json
        from peft_motion.viz import plot_learning_curve, save_figure

        losses = {entry["step"]: entry["loss"] for entry in state.log_history if "loss" in entry}
        points = [
            {
                "step": entry["step"],
                "epoch": entry.get("epoch") or 0.0,
                **{k: v for k, v in entry.items() if k.startswith(self.metric_prefix) or k == "eval_loss"},
                **({"loss": losses[entry["step"]]} if entry["step"] in losses else {}),
            }
            for entry in state.log_history
            if any(key.startswith(self.metric_prefix) for key in entry)
        ]
        out = Path(args.output_dir)
        save_json(out / self.NAMES[0], points)
        save_figure(plot_learning_curve(points), out / self.NAMES[1])

    @classmethod
    def copy_to(cls, source_dir, target_dir) -> None:
        import shutil
        from pathlib import Path

        for name in cls.NAMES:
            if (Path(source_dir) / name).is_file():
                shutil.copyfile(Path(source_dir) / name, Path(target_dir) / name)


def selection_callbacks(metric: str, window: int, patience: int | None) -> tuple[str, list]:
    """``metric_for_best_model`` and the callbacks of the paper's selection: raw (``window=1``) or smoothed."""
    if window == 1:
        return metric, early_stopping(patience)
    return f"smoothed_{metric}", [SmoothedSelection(metric, window), *early_stopping(patience)]


class MotionTrainer(Trainer):
    """Trainer for models with ``model(scene, observed_maps, future) -> loss`` and ``model.predict``, and for raster
    planners (``ViTPlanner``: batches with ``image``), which predict one trajectory (``num_samples=1``) scored open
    loop in metres: what a batch holds and how it is forecast and scored is its task's (``peft_motion.tasks``).

    Args:
        num_samples: K, the goals sampled per agent at evaluation (the paper's top-20).
        num_rounds: sampling rounds averaged per evaluation (the authors test with 3).
        lr_schedule: one of ``LR_SCHEDULES``; ``None`` (the default) means ``constant``, unless the arguments set
            transformers' own schedule (``lr_scheduler_type`` other than its default ``linear``, ``warmup_steps``
            or ``lr_scheduler_kwargs``): then the Trainer's schedule is used (``self.lr_schedule`` is ``None``).
            Setting both is refused.
        lr_milestones: epochs (fractions allowed) after which ``step`` multiplies the rate by ``lr_gamma``.
        lr_gamma: the step-decay factor.
        channels_last: run a Y-Net in the channels_last memory layout (``None``: on CPU, where oneDNN convs are ~25%
            faster per training step in it; same results up to float rounding). Models without a ``memory_format``
            (the raster planner) are left as they are.
        batching: ``random`` (batches drawn from the whole training set, the Trainer's sampler) or ``scene`` (each
            batch from one scene and one augmentation, shuffled per epoch: the authors' whole-scene loader; needs a
            dataset with ``group_ids``, such as ``TrajectoryDataset``).
        validation_metric: ``ade`` (the per-epoch validation forecasts whole trajectories, as the authors') or
            ``fde`` (it samples the goals only and reports ``eval_min_fde_K``: no trajectory decoding, which is most
            of a forecast's cost; select with ``metric_for_best_model="min_fde_K"``). Test evaluations (another
            ``metric_key_prefix``) and ``predict`` always forecast whole trajectories.
        validation_loss: the per-epoch validation also reports ``eval_loss``, the training objective on the
            validation windows (one more forward per batch; it draws no random numbers, so the top-K errors and the
            selection are those without it). It tells a model that fits the target worse (the loss rises) from one
            whose samples cover the truth worse while it fits better (the loss falls, the top-K error rises).
        precision: ``fp32``, ``bf16`` (the forward passes of training, evaluation and ``predict`` under a bfloat16
            autocast; loss, sampling and k-means stay float32) or ``auto``, the default (``bf16`` where the device
            computes it natively, e.g. a CPU with AMX; else ``fp32``). ``self.precision`` holds the resolved value.
        keep_freed_memory: run ``train``, ``evaluate`` and ``predict`` inside
            :func:`peft_motion.memory.keep_freed_memory` (default True): freed tensors stay in the heap for the next
            step instead of going back to the system, and no step pays page faults for its large tensors again
            (bf16 steps 1.05-1.48x faster on the 2-core AMX machine, ``bench/bench_precision.py``). The heap is
            trimmed when the call returns. No effect off glibc or when the environment sets glibc's malloc options.
        *args, **kwargs: as ``transformers.Trainer``. The optimizer is Adam (the paper's, with the arguments'
            ``learning_rate``, ``weight_decay``, ``adam_beta1/2`` and ``adam_epsilon``) while ``args.optim`` is left
            at transformers' default (``adamw_torch_fused``; name ``adamw_torch`` for AdamW); any other ``optim``,
            ``optimizers`` or ``optimizer_cls_and_kwargs`` is used as given. ``max_grad_norm`` (clipping) and
            ``seed`` / ``data_seed`` (the evaluation's draws, the batch order) are the arguments'; the selection
            metric is checked against what the evaluation reports.
    """

    # The loss is a per-batch mean: let the Trainer divide it by the accumulation steps.
    loss_is_scaled_for_ga = False

    def __init__(
        self,
        *args,
        num_samples: int = 20,
        num_rounds: int = 1,
        lr_schedule: str | None = None,
        lr_milestones: tuple[float, ...] = (20,),
        lr_gamma: float = 0.1,
        channels_last: bool | None = None,
        precision: str = "auto",
        keep_freed_memory: bool = True,
        batching: str = "random",
        validation_metric: str = "ade",
        validation_loss: bool = False,
        **kwargs,
    ):
        if validation_metric not in VALIDATION_METRICS:
            raise ValueError(f"validation_metric: expected one of {VALIDATION_METRICS}, got {validation_metric!r}")
        if batching not in BATCHINGS:
            raise ValueError(f"batching: expected one of {BATCHINGS}, got {batching!r}")
        if lr_schedule is not None and lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"lr_schedule: expected one of {LR_SCHEDULES} or None, got {lr_schedule!r}")
        if num_samples < 1 or num_rounds < 1:
            raise ValueError(f"num_samples and num_rounds must be >= 1, got {num_samples} and {num_rounds}")
        super().__init__(*args, **kwargs)
        self.precision = resolve_precision(precision, self.args.device.type)
        self.keep_freed_memory = keep_freed_memory
        self.batching = batching
        self.validation_metric = validation_metric
        self.validation_loss = validation_loss
        self._goals_only = False
        self._with_loss = False
        self._checked_batches: set[tuple[str, ...]] = set()
        self._evaluated_task = HEATMAP  # the task of the last forecast batch: whose errors window_errors computes
        if channels_last is None:
            channels_last = self.args.device.type == "cpu"
        if channels_last and hasattr(self.model, "memory_format"):
            self.model.to(memory_format=torch.channels_last)
        if self.optimizer_cls_and_kwargs is None and self.optimizer is None and self.args.optim == _DEFAULT_OPTIM:
            betas = (self.args.adam_beta1, self.args.adam_beta2)
            adam = {"lr": self.args.learning_rate, "betas": betas, "eps": self.args.adam_epsilon}
            self.optimizer_cls_and_kwargs = (torch.optim.Adam, adam)
        self.num_samples = num_samples
        self.num_rounds = num_rounds
        self.lr_schedule = self._resolve_schedule(lr_schedule)
        self.lr_milestones = tuple(lr_milestones)
        self.lr_gamma = lr_gamma
        self.metric_names = tuple(f"min_{name}_{num_samples}" for name in ("ade", "fde", "joint_ade", "joint_fde"))
        if self.compute_metrics is None:
            self.compute_metrics = self.topk_metrics
        self._check_arguments()
        # Heatmap targets have no token count: never pass num_items_in_batch to the model.
        self.model_accepts_loss_kwargs = False
        if self.args.disable_tqdm:  # quiet means quiet: no per-epoch log dicts either
            self.remove_callback(PrinterCallback)

    def _resolve_schedule(self, lr_schedule: str | None) -> str | None:
        """``lr_schedule``, or ``None`` for the Trainer's own when only the arguments name one."""
        transformers_schedule = [
            f"{name}={getattr(self.args, name)!r}"
            for name in ("lr_scheduler_type", "warmup_steps", "lr_scheduler_kwargs")
            if getattr(self.args, name) and getattr(self.args, name) != _DEFAULT_SCHEDULE.get(name)
        ]
        if transformers_schedule and lr_schedule is not None:
            raise ValueError(
                f"MotionTrainer: lr_schedule={lr_schedule!r} and the TrainingArguments' "
                f"{', '.join(transformers_schedule)} both set the learning-rate schedule; set one of them"
            )
        if transformers_schedule:
            return None
        return lr_schedule or "constant"

    def _check_arguments(self) -> None:
        """Plain ``TrainingArguments`` work: the batch's metric keys are kept and ``future`` is the label; a selection
        metric the evaluation does not report is refused now rather than after the first epoch."""
        import re

        if self.args.remove_unused_columns:
            warn(
                "MotionTrainer: remove_unused_columns=True would drop the batch keys the metrics need (observed, "
                "pixel_scale, sample_id); setting it to False (motion_training_arguments() does this for you)"
            )
            self.args.remove_unused_columns = False
        if not self.args.label_names:
            self.args.label_names = ["future"]
            self.label_names = ["future"]
        metric = (self.args.metric_for_best_model or "").removeprefix("eval_")
        if not metric or not (self.args.load_best_model_at_end or self.args.metric_for_best_model):
            return
        expected = f"min_ade_{self.num_samples}" if self.validation_metric == "ade" else f"min_fde_{self.num_samples}"
        if metric == "loss" and not self.args.prediction_loss_only:
            raise ValueError(
                "MotionTrainer: metric_for_best_model is 'loss' (transformers' default with load_best_model_at_end), "
                f"but the evaluation reports top-K errors, not a loss: set metric_for_best_model={expected!r}"
            )
        known = re.fullmatch(r"(smoothed_)?min_(joint_)?(ade|fde)_(\d+)", metric)
        reported = self.metric_names if self.validation_metric == "ade" else (f"min_fde_{self.num_samples}",)
        if known and self.compute_metrics == self.topk_metrics and metric.removeprefix("smoothed_") not in reported:
            raise ValueError(
                f"MotionTrainer: metric_for_best_model={self.args.metric_for_best_model!r}, but the validation "
                f"(num_samples={self.num_samples}, validation_metric={self.validation_metric!r}) reports "
                f"{list(reported)}: set metric_for_best_model={expected!r} or match num_samples"
            )

    def _load_best_model(self) -> None:
        """The Trainer's reload of the best checkpoint, with two differences: a PEFT model gets every adapter back
        (PEFT saves a non-default adapter in ``checkpoint-N/<name>/``, where the stock Trainer does not look), and a
        checkpoint without the weights is a ``FileNotFoundError``, not a warning that leaves the last weights."""
        from peft import PeftModel

        checkpoint = self.state.best_model_checkpoint
        if self.is_deepspeed_enabled or self.is_fsdp_enabled:
            return super()._load_best_model()
        if isinstance(self.model, PeftModel):
            return load_adapters(self.model, checkpoint)
        if not any(os.path.isfile(os.path.join(checkpoint, name)) for name in _MODEL_WEIGHT_FILES):
            raise FileNotFoundError(
                f"best checkpoint {checkpoint}: none of {list(_MODEL_WEIGHT_FILES)} found; cannot restore the best "
                "model (with several nodes, set save_on_each_node=True)"
            )
        return super()._load_best_model()

    def _load_from_checkpoint(self, resume_from_checkpoint, model=None) -> None:
        """The Trainer's resume, but a PEFT model gets every adapter back and keeps its active adapters (the stock
        Trainer activates the first one alone)."""
        from peft import PeftModel

        model = self.model if model is None else model
        if isinstance(model, PeftModel) and not (self.is_deepspeed_enabled or self.is_fsdp_enabled):
            return load_adapters(model, resume_from_checkpoint)
        return super()._load_from_checkpoint(resume_from_checkpoint, model)

    def get_train_dataloader(self):
        if self.batching == "random":
            return super().get_train_dataloader()
        from torch.utils.data import DataLoader

        from peft_motion.data.datasets import SceneGroupedBatchSampler

        if not hasattr(self.train_dataset, "group_ids"):
            raise ValueError("batching='scene' needs a training dataset with group_ids (e.g. TrajectoryDataset)")
        sampler = SceneGroupedBatchSampler(
            self.train_dataset.group_ids,
            self._train_batch_size,
            shuffle=True,
            seed=self.args.seed if self.args.data_seed is None else self.args.data_seed,
            drop_last=self.args.dataloader_drop_last,
        )
        loader = DataLoader(
            self.train_dataset,
            batch_sampler=sampler,
            collate_fn=self.data_collator,
            num_workers=self.args.dataloader_num_workers,
        )
        return self.accelerator.prepare(loader)

    def _task(self, inputs, evaluation: bool = False):
        """The task of the batch (``peft_motion.tasks``), after checking once per task and stage that the batch holds
        the keys it reads: a ``KeyError`` naming the missing keys and the collator that builds them otherwise."""
        task = task_for_batch(inputs)
        needed = task.evaluation_keys if evaluation else task.training_keys
        if needed not in self._checked_batches:
            missing = [key for key in needed if key not in inputs]
            if missing:
                raise KeyError(
                    f"MotionTrainer: the batch lacks {missing} (it has {sorted(inputs)}; a {task.name} batch needs "
                    f"{list(needed)}); build the batches with {task.collator}"
                )
            self._checked_batches.add(needed)
        return task

    def compute_loss(self, model, inputs, return_outputs=False, num_items_in_batch=None):
        task = self._task(inputs)
        with autocast(self.precision, self.args.device.type):
            outputs = task.training_forward(model, inputs)
        return (outputs.loss, outputs) if return_outputs else outputs.loss

    def train(self, *args, **kwargs):
        """The Trainer's, inside ``keep_freed_memory``; with ``disable_tqdm`` no weight-writing bars either."""
        with memory.keep_freed_memory(self.keep_freed_memory), progress_bars(not self.args.disable_tqdm):
            return super().train(*args, **kwargs)

    def save_model(self, *args, **kwargs):
        """The Trainer's; with ``disable_tqdm`` without transformers' "Writing model shards" bar."""
        with progress_bars(not self.args.disable_tqdm):
            return super().save_model(*args, **kwargs)

    def evaluate(self, eval_dataset=None, ignore_keys=None, metric_key_prefix: str = "eval"):
        """The Trainer's evaluation; with ``validation_metric="fde"`` the per-epoch validation (prefix ``eval``)
        samples goals only (no trajectory decoding) and reports ``min_fde_K`` alone."""
        self._goals_only = self.validation_metric == "fde" and metric_key_prefix == "eval"
        self._with_loss = self.validation_loss and metric_key_prefix == "eval"
        try:
            with memory.keep_freed_memory(self.keep_freed_memory):
                return super().evaluate(eval_dataset, ignore_keys=ignore_keys, metric_key_prefix=metric_key_prefix)
        finally:
            self._goals_only = self._with_loss = False

    def predict(self, *args, goals_only: bool = False, **kwargs):
        """The Trainer's ``predict``; with ``goals_only`` the forecasts are the sampled goals alone (no trajectory
        decoding): predictions ``(goals,)`` and the metrics ``min_fde_K`` only."""
        self._goals_only = goals_only
        try:
            with memory.keep_freed_memory(self.keep_freed_memory):
                return super().predict(*args, **kwargs)
        finally:
            self._goals_only = False

    def prediction_step(self, model, inputs, prediction_loss_only, ignore_keys=None):
        """Loss only, or the sampled forecasts and their ground truth.

        Returns ``(loss, (trajectories, goals), (future, pixel_scale, availability, sample_id))``: ``loss`` the
        training objective in a per-epoch validation with ``validation_loss`` (else ``None``), ``trajectories
        (B, K, T, 2)`` and ``goals (B, K, 2)`` in model pixels (with ``num_rounds > 1`` a rounds axis after B),
        ``future (B, T, 2)`` in model pixels, ``pixel_scale (B,)`` to original units, ``availability (B, T)``
        (all ones but for Level 5 targets) and each window's ``sample_id``. ``compute_metrics`` and ``Trainer.predict``
        receive these. A goals-only validation (``validation_metric="fde"``) returns ``(goals,)`` as predictions.
        """
        inputs = self._prepare_inputs(inputs)
        task = self._task(inputs, evaluation=not prediction_loss_only)
        self._evaluated_task = task
        with torch.no_grad():
            if prediction_loss_only:
                return self.compute_loss(model, inputs).detach(), None, None
            loss = self.compute_loss(model, inputs).detach() if self._with_loss else None
            rounds = self._forecast_rounds(task, model, inputs)
        outputs = tuple(torch.stack([r[i] for r in rounds], dim=1) for i in range(len(rounds[0])))
        if self.num_rounds == 1:
            outputs = tuple(output[:, 0] for output in outputs)
        return loss, outputs, task.ground_truth(inputs)

    def _forecast_rounds(self, task, model, inputs) -> list[tuple[torch.Tensor, ...]]:
        """One ``(trajectories, goals)`` (or ``(goals,)``) per sampling round, from the batch's task; the
        draw-independent part of the forecast (encoder, goal decoder) is computed once for all rounds."""
        return task.forecast_rounds(
            self.accelerator.unwrap_model(model),
            inputs,
            seed=self.args.seed,
            num_samples=self.num_samples,
            num_rounds=self.num_rounds,
            precision=self.precision,
            goals_only=self._goals_only,
        )

    def topk_metrics(self, eval_prediction) -> dict[str, float]:
        """Mean over agents, then rounds, of each top-K error in original units (``compute_metrics`` default).

        Heatmap forecasters: ``min_ade_K``, ``min_fde_K`` (the authors' convention: the FDE of the sampled goals) and
        the joint best-of-K pair; the raster planner (K = 1): open-loop ADE / FDE over the available steps. A
        goals-only validation reports ``min_fde_K`` alone.
        """
        errors = self.window_errors(eval_prediction)
        return {name: float(values.mean(axis=0).mean()) for name, values in errors.items()}

    def window_errors(self, eval_prediction) -> dict[str, np.ndarray]:
        """Every window's top-K errors in every sampling round: metric name -> ``(N, rounds)`` float64 array in
        original units, rows in the order of ``eval_prediction.label_ids[3]`` (the windows' ``sample_id``)."""
        future, pixel_scale, availability = (torch.as_tensor(np.asarray(x)) for x in eval_prediction.label_ids[:3])
        if len(eval_prediction.predictions) == 1:  # a goals-only validation
            goals = torch.as_tensor(np.asarray(eval_prediction.predictions[0]))
            goals = goals[:, None] if goals.ndim == 3 else goals
            rounds = [
                {f"min_fde_{self.num_samples}": min_fde_k(goals[:, r], future[:, -1], pixel_scale)}
                for r in range(goals.shape[1])
            ]
        else:
            trajectories, goals = (torch.as_tensor(np.asarray(x)) for x in eval_prediction.predictions)
            if trajectories.ndim == 4:  # one round
                trajectories, goals = trajectories[:, None], goals[:, None]
            task = self._evaluated_task
            rounds = [
                task.round_errors(
                    trajectories[:, r], goals[:, r], future, pixel_scale, availability, self.metric_names
                )
                for r in range(trajectories.shape[1])
            ]
        return {
            name: np.stack([torch.as_tensor(errors[name]).double().numpy() for errors in rounds], axis=1)
            for name in rounds[0]
        }

    def create_scheduler(self, num_training_steps: int, optimizer: torch.optim.Optimizer | None = None):
        if self.lr_scheduler is None:
            optimizer = self.optimizer if optimizer is None else optimizer
            if self.lr_schedule == "step":
                steps_per_epoch = self.update_steps_per_epoch()
                milestones = [round(epoch * steps_per_epoch) for epoch in self.lr_milestones]
                self.lr_scheduler = torch.optim.lr_scheduler.MultiStepLR(optimizer, milestones, gamma=self.lr_gamma)
            elif self.lr_schedule is None:
                return super().create_scheduler(num_training_steps, optimizer)
            elif self.lr_schedule == "one_cycle":
                self.lr_scheduler = torch.optim.lr_scheduler.OneCycleLR(
                    optimizer, max_lr=[group["lr"] for group in optimizer.param_groups], total_steps=num_training_steps
                )
            else:
                self.lr_scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda _: 1.0)
            self._created_lr_scheduler = True
        return self.lr_scheduler

    def update_steps_per_epoch(self) -> int:
        """Optimizer steps per epoch on this process, as the Trainer's loop counts them."""
        per_step = self.args.per_device_train_batch_size * self.args.world_size
        batches = len(self.train_dataset) / per_step
        batches = math.floor(batches) if self.args.dataloader_drop_last else math.ceil(batches)
        return max(batches // self.args.gradient_accumulation_steps, 1)


_MODEL_WEIGHT_FILES = (
    "model.safetensors",
    "pytorch_model.bin",
    "model.safetensors.index.json",
    "pytorch_model.bin.index.json",
)
_ADAPTER_WEIGHT_FILES = ("adapter_model.safetensors", "adapter_model.bin")


def load_adapters(model, folder) -> None:
    """Load the weights of every adapter of the PEFT ``model`` from ``folder``, as its ``save_pretrained`` wrote it
    (``default`` at the top, any other adapter in ``<name>/``). Active adapters and trainability stay as they are;
    a missing adapter raises ``FileNotFoundError`` before anything is loaded."""
    folders = {name: folder if name == "default" else os.path.join(folder, name) for name in model.peft_config}
    missing = {
        name: path
        for name, path in folders.items()
        if not any(os.path.isfile(os.path.join(path, file)) for file in _ADAPTER_WEIGHT_FILES)
    }
    if missing:
        raise FileNotFoundError(
            f"checkpoint {folder}: no weights of adapter(s) {', '.join(map(repr, missing))} (expected "
            f"{_ADAPTER_WEIGHT_FILES[0]} in {', '.join(missing.values())}); cannot restore the model"
        )
    for name, path in folders.items():
        model.load_adapter(path, adapter_name=name)  # an existing adapter: its weights only


__getattr__ = moved_names(__name__, {"model_outputs": "peft_motion.tasks.training_forward"})
