"""One experiment's building blocks: its model, pretraining, one adaptation run, evaluation on a test set.

These are the steps the commands and the benchmark protocol compose; each takes the validated
``ExperimentConfig`` and the experiment's datasets (``peft_motion.training.datasets.windows.ExperimentData``).
Models are saved with ``save_pretrained`` (a whole model, or only the adapter for PEFT methods) and
loaded back with ``load_model``, which checks that a checkpoint fits the configured model first.
"""

import json
import shutil
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from transformers import set_seed
from transformers.trainer_utils import get_last_checkpoint

from peft_motion.output import progress_bars
from peft_motion.training.schema.config import (
    ConfigError,
    ExperimentConfig,
    MethodSpec,
    TrainConfig,
    check_checkpoint_fits,
)
from peft_motion.training.schema.registry import MODEL_TYPES, model_entry
from peft_motion.training.trainer import LearningCurve, MotionTrainer, motion_training_arguments, selection_callbacks


__all__ = [
    "AdaptationResult",
    "adapt",
    "evaluate",
    "evaluate_windows",
    "load_model",
    "model_config",
    "new_model",
    "pretrain",
    "resolve_checkpoint",
    "train",
    "with_ttst",
]


def model_config(config: ExperimentConfig):
    """The model config of the experiment, built by its model type's registry entry (``training.schema.registry``): a
    preset plus overrides (``YNetConfig`` / ``YNetModConfig``) or the overrides alone (``ViTPlannerConfig``)."""
    try:
        return model_entry(config.model.type).build_config(config.model.preset, config.model.overrides)
    except (TypeError, ValueError) as error:
        raise ConfigError(f"{config.path}: field 'model': {error}") from None


def _model_class(config: ExperimentConfig):
    return model_entry(config.model.type).model_class


def new_model(config: ExperimentConfig, seed: int = 1):
    """A freshly initialised forecaster (seeded)."""
    set_seed(seed)
    return _model_class(config)(model_config(config))


def resolve_checkpoint(value: str | Path) -> Path:
    """A checkpoint given by the user as a path: an existing folder or file as it is, else the model-zoo entry of
    that name (:mod:`peft_motion.zoo`); a ``ConfigError`` when it is none of these."""
    from peft_motion import zoo

    if Path(value).exists():
        return Path(value)
    try:
        return zoo.path(str(value))
    except KeyError as error:
        raise ConfigError(
            f"{value}: not a saved model or adapter folder, an authors' checkpoint file, or a model-zoo entry "
            f"({error.args[0]})"
        ) from None


def _authors_model(config: ExperimentConfig, checkpoint: Path):
    """The forecaster of an authors' checkpoint file, with the experiment's model config."""
    if not model_entry(config.model.type).authors_checkpoint:
        loadable = [name for name, entry in MODEL_TYPES.items() if entry.authors_checkpoint]
        raise ConfigError(f"{checkpoint}: a checkpoint file loads as the authors' model types {loadable} only")
    try:
        model = _model_class(config).from_official_checkpoint(checkpoint, config=model_config(config))
    except (RuntimeError, ValueError, OSError, TypeError) as error:
        raise ConfigError(
            f"{checkpoint}: cannot load as an authors' {config.model.type} checkpoint: {error}"
        ) from None
    model.name_or_path = str(checkpoint.resolve())  # what an adapter trained on it names as its base
    return model


def load_model(config: ExperimentConfig, checkpoint: str | Path):
    """A saved forecaster: a whole model folder, a PEFT adapter folder on top of its base model, or an authors'
    checkpoint file (``from_official_checkpoint`` with the experiment's model config)."""
    checkpoint = Path(checkpoint)
    if checkpoint.is_file():
        return _authors_model(config, checkpoint)
    adapter_config = checkpoint / "adapter_config.json"
    if adapter_config.is_file():
        from peft import PeftModel

        from peft_motion import zoo  # importing peft_motion registered the MoSA / parallel PEFT methods

        base_path = json.loads(adapter_config.read_text()).get("base_model_name_or_path")
        if base_path and not Path(base_path).exists() and base_path in zoo.list():
            base_path = zoo.path(base_path)  # an adapter of a zoo base records the entry's name
        if not base_path or not (Path(base_path).is_file() or (Path(base_path) / "config.json").is_file()):
            raise ConfigError(
                f"{checkpoint}: adapter's base model {base_path!r} is not a saved model folder or checkpoint file"
            )
        with _refusing_pickles(checkpoint), progress_bars(config.show_progress):
            return PeftModel.from_pretrained(load_model(config, base_path), checkpoint)
    if not checkpoint.is_dir():
        raise ConfigError(f"{checkpoint}: checkpoint folder not found")
    check_checkpoint_fits(checkpoint, model_config(config))
    with _refusing_pickles(checkpoint), progress_bars(config.show_progress):
        try:
            return _model_class(config).from_pretrained(checkpoint.resolve())
        except (RuntimeError, ValueError, OSError) as error:
            raise ConfigError(f"{checkpoint}: cannot load into {config.model.type}: {error}") from None


@contextmanager
def _refusing_pickles(folder: Path):
    """torch's safe loader refusing a pickled weights file becomes an ``UnsafeFileError`` naming the file."""
    import pickle

    from peft_motion.errors import UnsafeFileError

    try:
        yield
    except pickle.UnpicklingError:
        files = sorted(str(p) for p in folder.glob("*.bin")) or [str(folder)]
        raise UnsafeFileError(
            f"{', '.join(files)}: refused: the weights file pickles Python objects, and unpickling it could run "
            "code; only safetensors or plain tensor state dicts are loaded (re-save a trusted copy with "
            "save_pretrained)"
        ) from None


def train(
    model,
    data_train,
    data_val,
    collator,
    output_dir: Path,
    settings: TrainConfig,
    learning_rate: float,
    config: ExperimentConfig,
    seed: int,
    resume: bool = True,
    selection_window: int = 1,
) -> MotionTrainer:
    """Train with selection on validation ADE (smoothed over ``selection_window`` evaluations) and the configured
    schedule/early stop; resumes from its checkpoints."""
    evaluation = config.evaluation
    metric, callbacks = selection_callbacks(
        f"min_{evaluation.val_metric}_{evaluation.num_samples}", selection_window, settings.early_stop
    )
    evaluate_each_epoch = data_val is not None
    last = get_last_checkpoint(str(output_dir)) if resume and output_dir.is_dir() else None
    per_steps = {}
    if settings.eval_steps:
        per_steps = {
            "eval_strategy": "steps" if evaluate_each_epoch else "no",
            "save_strategy": "steps",
            "logging_strategy": "steps",
            "eval_steps": settings.eval_steps,
            "save_steps": settings.eval_steps,
            "logging_steps": min(settings.eval_steps, 200),
        }
    args = motion_training_arguments(
        str(output_dir),
        learning_rate=learning_rate,
        num_train_epochs=settings.epochs,
        max_steps=settings.max_steps,
        batch_size=settings.batch_size,
        seed=seed,
        num_samples=evaluation.num_samples,
        evaluate=evaluate_each_epoch,
        show_progress=config.show_progress,
        max_grad_norm=settings.max_grad_norm or 0.0,  # 0: no clipping
        dataloader_num_workers=settings.dataloader_workers,
        # The learning curve starts at the base (step 0); a resumed run has that point in its restored log.
        eval_on_start=evaluate_each_epoch and last is None,
        **per_steps,
        **({"metric_for_best_model": metric} if evaluate_each_epoch else {}),
    )
    trainer = MotionTrainer(
        model=model,
        args=args,
        train_dataset=data_train,
        eval_dataset=data_val,
        data_collator=collator,
        num_samples=evaluation.num_samples,
        num_rounds=evaluation.val_rounds,
        lr_schedule=settings.lr_schedule,
        lr_milestones=settings.lr_milestones,
        lr_gamma=settings.lr_gamma,
        channels_last=config.channels_last,
        precision=config.precision,
        batching=settings.batching,
        validation_metric=evaluation.val_metric,
        validation_loss=evaluation.val_loss,
        callbacks=[*callbacks, LearningCurve()] if evaluate_each_epoch else [],
    )
    trainer.train(resume_from_checkpoint=last)
    return trainer


def with_ttst(model, enabled: bool = True):
    """Turn Y-Net's test-time sampling trick on or off for ``model`` (a Y-Net or a PEFT model over one)."""
    base = getattr(model, "get_base_model", lambda: model)()
    if not hasattr(base.config, "use_ttst"):
        raise ConfigError(f"{type(base).__name__} has no TTST (a Y-Net / Y-Net-Mod setting)")
    base.config.use_ttst = bool(enabled)
    return model


def evaluate(trainer: MotionTrainer, dataset, num_rounds: int, prefix: str = "test") -> dict[str, float]:
    """Top-K metrics on ``dataset`` averaged over ``num_rounds`` sampling rounds (keys without the prefix)."""
    return evaluate_windows(trainer, dataset, num_rounds, prefix)[0]


def evaluate_windows(
    trainer: MotionTrainer, dataset, num_rounds: int, prefix: str = "test", goals_only: bool = False
) -> tuple[dict[str, float], dict[str, list]]:
    """:func:`evaluate`'s metrics and every window's errors: ``{"ids": [sample_id, ...], "min_ade_K": [[round
    errors], ...], "min_fde_K": ...}`` (original units, 3 decimals; one row per window, one column per round; the
    joint variants are left out; ``goals_only``: the FDE of the sampled goals alone, no trajectory decoding). The
    sampling draws depend on the trainer's seed, the round and the batch's first window only, so every model
    evaluated with one seed on one dataset gets the same random numbers."""
    from transformers import EvalPrediction

    trainer.num_rounds = num_rounds
    output = trainer.predict(dataset, metric_key_prefix=prefix, goals_only=goals_only)
    metrics = {
        key.removeprefix(f"{prefix}_"): value
        for key, value in output.metrics.items()
        if key.startswith(f"{prefix}_min_")
    }
    errors = trainer.window_errors(EvalPrediction(predictions=output.predictions, label_ids=output.label_ids))
    windows = {"ids": np.asarray(output.label_ids[3]).astype(np.int64).tolist()}
    windows.update({name: np.round(v, 3).tolist() for name, v in errors.items() if "joint" not in name})
    return metrics, windows


def evaluation_trainer(model, config: ExperimentConfig, collator, output_dir: Path, seed: int = 1) -> MotionTrainer:
    """A trainer used only to evaluate ``model`` (same sampling, batching and devices as training)."""
    args = motion_training_arguments(
        str(output_dir),
        learning_rate=0.0,
        num_train_epochs=1,
        batch_size=config.adapt.batch_size,
        seed=seed,
        num_samples=config.evaluation.num_samples,
        evaluate=False,
        show_progress=config.show_progress,
    )
    return MotionTrainer(
        model=model,
        args=args,
        data_collator=collator,
        num_samples=config.evaluation.num_samples,
        channels_last=config.channels_last,
        precision=config.precision,
    )


def pretrain(config: ExperimentConfig, data, output_dir: Path | None = None, resume: bool = True) -> Path:
    """Pretrain on the source domain and save the selected model; returns its folder.

    The folder is keyed by the pretraining settings (``settings.json``): a finished model of the same settings is
    returned as it is, an interrupted run of the same settings resumes from its last checkpoint, and a folder of
    other settings (or any, with ``resume=False``) is moved aside first (see ``peft_motion.training.benchmark.provenance``).
    """
    from accelerate import PartialState

    from peft_motion.training.benchmark.provenance import claim_folder, pretrain_settings

    output_dir = Path(output_dir or config.output_dir / "pretrained")
    final = output_dir / "model"
    state = PartialState()
    if state.is_main_process:
        claim_folder(output_dir, pretrain_settings(config), fresh=not resume)
    state.wait_for_everyone()
    if (final / "config.json").is_file() and (final / "model.safetensors").is_file():
        return final
    settings = config.pretrain
    if settings.init_from:
        check_checkpoint_fits(settings.init_from, model_config(config))
        set_seed(config.data.split_seed)
        with progress_bars(config.show_progress):
            model = _model_class(config).from_pretrained(settings.init_from)
    else:
        model = new_model(config, seed=config.data.split_seed)
    trainer = train(
        model,
        data.source_train,
        data.source_val,
        data.collator,
        output_dir,
        settings,
        settings.learning_rate,
        config,
        seed=config.data.split_seed,
        resume=True,
        selection_window=settings.selection_window,
    )
    trainer.save_model(str(final))
    LearningCurve.copy_to(output_dir, final)
    return final


def pretrained_checkpoint(config: ExperimentConfig) -> Path:
    """The configured pretrained model, or the one ``pretrain`` writes."""
    return (
        Path(config.pretrain.checkpoint) if config.pretrain.checkpoint else config.output_dir / "pretrained" / "model"
    )


@dataclass
class AdaptationResult:
    """What one adaptation run leaves: its metrics on the target test set and where the model went."""

    method: str
    n_target: int
    seed: int
    metrics: dict
    trainable: int
    total: int
    epochs: float
    selection_metric: str | None  # what model selection read (e.g. smoothed_min_fde_20)
    best_validation: float | None  # its best value
    wall_s: float
    model_dir: str
    selected_step: int | None = None  # the optimiser step of the kept weights (None: the last)
    selected_epoch: float | None = None
    per_window: dict = field(default_factory=dict)  # the test errors of every window and round (evaluate_windows)
    selection: dict | None = None  # groups: auto: what peft_motion.select_groups chose, and why (GroupSelection)

    def record(self) -> dict:
        return dict(vars(self))


def _selected(trainer: MotionTrainer) -> tuple[int | None, float | None]:
    """The step and epoch of the checkpoint that model selection kept."""
    checkpoint = trainer.state.best_model_checkpoint
    if not checkpoint:
        return None, None
    step = int(Path(checkpoint).name.rsplit("-", 1)[-1])
    epoch = next((entry.get("epoch") for entry in trainer.state.log_history if entry.get("step") == step), None)
    return step, epoch


def adapt(
    config: ExperimentConfig,
    data,
    method: MethodSpec,
    n_target: int,
    seed: int,
    run_dir: Path,
    pretrained: Path | None = None,
    resume: bool = True,
) -> AdaptationResult:
    """Adapt the pretrained model to ``n_target`` target windows with ``method``, select on target
    validation (evaluation.val_metric), evaluate on the target test set, save the model, and remove the Trainer
    checkpoints.

    ``run_dir`` is keyed by the run's settings: an interrupted run of the same settings resumes, one of other
    settings (or any, with ``resume=False``) is moved aside first."""
    from accelerate import PartialState

    from peft_motion.adaptation import prepare_for_adaptation
    from peft_motion.training.benchmark.provenance import adaptation_settings, claim_folder

    pretrained = Path(pretrained or pretrained_checkpoint(config))
    if PartialState().is_main_process:
        claim_folder(run_dir, adaptation_settings(config, method, n_target, seed, pretrained), fresh=not resume)
    PartialState().wait_for_everyone()
    start = time.perf_counter()
    set_seed(seed)
    model = load_model(config, pretrained)
    train_windows = data.target_subset(n_target, seed, augment=config.adapt.augment)
    options, selection = dict(method.options), None
    if method.groups == "auto":  # chosen from this run's training and validation windows; its time is the run's
        selection = _select_groups(config, data, model, train_windows, options, seed)
        options["groups"] = list(selection.groups)
    model, summary = prepare_for_adaptation(model, method.method, verbose=config.show_progress, **options)
    trainer = train(
        model,
        train_windows,
        data.target_val,
        data.collator,
        run_dir,
        config.adapt,
        method.learning_rate,
        config,
        seed=seed,
        selection_window=method.selection_window or config.adapt.selection_window,
    )
    metrics, per_window = evaluate_windows(trainer, data.target_test, config.evaluation.num_rounds)
    if hasattr(
        data, "closed_loop_metrics"
    ):  # Level 5 with data.test.closed_loop (peft_motion.training.datasets.level5)
        metrics.update(data.closed_loop_metrics(trainer.model))
    selected_step, selected_epoch = _selected(trainer)
    model_dir = run_dir / "model"
    trainer.save_model(str(model_dir))
    if trainer.is_world_process_zero():
        from peft_motion.tuners.cards import write_adapter_card

        write_adapter_card(model_dir, metrics=metrics, trainable=int(summary.trainable))  # no-op for whole models
    if trainer.is_world_process_zero():
        for checkpoint in run_dir.glob("checkpoint-*"):
            shutil.rmtree(checkpoint, ignore_errors=True)
    return AdaptationResult(
        method=method.name,
        n_target=n_target,
        seed=seed,
        metrics=metrics,
        trainable=int(summary.trainable),
        total=int(summary.total),
        epochs=float(trainer.state.epoch or 0.0),
        selection_metric=trainer.args.metric_for_best_model,
        best_validation=trainer.state.best_metric,
        wall_s=round(time.perf_counter() - start, 2),
        model_dir=str(model_dir),
        selected_step=selected_step,
        selected_epoch=selected_epoch,
        per_window=per_window,
        selection=None if selection is None else selection.to_dict(),
    )


def _select_groups(config: ExperimentConfig, data, model, train_windows, options: dict, seed: int):
    """``peft_motion.select_groups`` for a method with ``groups: auto``: its ``selection`` options (popped from
    ``options``), its MoSA options as the adapters' template, the run's training and validation windows (never the
    test set), the adapt batch size (at most the N windows) and the run's seed."""
    from peft_motion.tuners import MoSAConfig
    from peft_motion.tuners.mosa.selection import select_groups

    settings = dict(options.pop("selection", None) or {})
    template = {k: v for k, v in options.items() if k not in ("groups", "extra_trainable", "adapter_name")}
    settings.setdefault("batch_size", min(config.adapt.batch_size, len(train_windows)))
    return select_groups(
        model,
        train_windows,
        data.collator,
        val_windows=data.target_val,
        config=MoSAConfig(**template),
        seed=seed,
        **settings,
    )


def generalization_error(
    config: ExperimentConfig,
    data,
    seed: int,
    work_dir: Path,
    pretrained: Path | None = None,
    split: str = "target_test",
) -> dict:
    """The pretrained model, not adapted, on ``split`` (the target test set: the generalization error;
    ``source_test``: the base on its own domain): ``metrics``, ``per_window`` (:func:`evaluate_windows`),
    ``total`` (its parameter count) and, on the target test set, ``validation``: the target validation windows'
    errors over the test's ``num_rounds`` rounds (goals only when the validation is, ``evaluation.val_metric:
    fde``), from which the validation's own sampling noise is measured."""
    model = load_model(config, pretrained or pretrained_checkpoint(config))
    trainer = evaluation_trainer(model, config, data.collator, work_dir, seed=seed)
    rounds = config.evaluation.num_rounds
    metrics, per_window = evaluate_windows(trainer, getattr(data, split), rounds)
    if split == "target_test" and hasattr(data, "closed_loop_metrics"):  # Level 5 closed loop, as in adapt()
        metrics.update(data.closed_loop_metrics(model))
    result = {"metrics": metrics, "per_window": per_window, "total": sum(p.numel() for p in model.parameters())}
    if split == "target_test" and data.target_val is not None and len(data.target_val):
        goals_only = config.evaluation.goals_only
        result["validation"] = evaluate_windows(trainer, data.target_val, rounds, "val", goals_only=goals_only)[1]
    return result
