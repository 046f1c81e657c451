"""MotionTrainer on a tiny real Y-Net: schedules, selection on validation ADE, resume, PEFT, determinism."""

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from transformers import TrainerCallback

from peft_motion import memory
from peft_motion.training.benchmark.experiment import new_model
from peft_motion.training.trainer import (
    MotionTrainer,
    SmoothedSelection,
    motion_training_arguments,
    selection_callbacks,
)


def _trainer(
    config,
    data,
    out,
    model=None,
    epochs=2,
    schedule="constant",
    callbacks=None,
    channels_last=None,
    precision="fp32",
    keep_freed_memory=True,
    **arguments,
):
    args = motion_training_arguments(
        str(out),
        learning_rate=1e-3,
        num_train_epochs=epochs,
        batch_size=4,
        num_samples=5,
        show_progress=False,
        **arguments,
    )
    return MotionTrainer(
        model=model or new_model(config),
        args=args,
        train_dataset=data.target_subset(8, 1),
        eval_dataset=data.target_val,
        data_collator=data.collator,
        num_samples=5,
        lr_schedule=schedule,
        lr_milestones=(1,),
        callbacks=callbacks,
        channels_last=channels_last,
        precision=precision,
        keep_freed_memory=keep_freed_memory,
    )


def _learning_rates(trainer):
    return [entry["learning_rate"] for entry in trainer.state.log_history if "learning_rate" in entry]


def test_metrics_are_top_k_ade_fde_in_original_pixels_and_logged_per_epoch(tiny_setup, tmp_path):
    config, data = tiny_setup
    trainer = _trainer(config, data, tmp_path)
    trainer.train()
    evals = [entry for entry in trainer.state.log_history if "eval_min_ade_5" in entry]
    assert len(evals) == 2
    assert {"eval_min_fde_5", "eval_min_joint_ade_5", "eval_min_joint_fde_5"} <= set(evals[0])
    # authors' ADE and joint ADE pick the same (best-ADE) sample
    assert evals[-1]["eval_min_ade_5"] == pytest.approx(evals[-1]["eval_min_joint_ade_5"])
    assert isinstance(trainer.optimizer.optimizer, torch.optim.Adam)


@pytest.mark.parametrize(
    "schedule, expected",
    [("constant", [1e-3, 1e-3]), ("step", [1e-3, 1e-4])],
)
def test_paper_schedules_per_epoch(tiny_setup, tmp_path, schedule, expected):
    config, data = tiny_setup
    trainer = _trainer(config, data, tmp_path, schedule=schedule, eval_strategy="no", load_best_model_at_end=False)
    trainer.train()
    assert _learning_rates(trainer) == pytest.approx(expected)


def test_one_cycle_schedule_warms_up_then_anneals(tiny_setup, tmp_path):
    config, data = tiny_setup
    trainer = _trainer(
        config,
        data,
        tmp_path,
        epochs=4,
        schedule="one_cycle",
        eval_strategy="no",
        load_best_model_at_end=False,
        logging_strategy="steps",
        logging_steps=1,
    )
    trainer.train()
    rates = _learning_rates(trainer)
    peak = rates.index(max(rates))
    assert 0 < peak < len(rates) - 1 and rates[-1] < rates[0] < max(rates) <= 1e-3


def test_best_validation_ade_checkpoint_is_reloaded_at_the_end(tiny_setup, tmp_path):
    config, data = tiny_setup
    trainer = _trainer(config, data, tmp_path, epochs=3)
    trainer.train()
    best = trainer.state.best_metric
    assert best == min(e["eval_min_ade_5"] for e in trainer.state.log_history if "eval_min_ade_5" in e)
    assert trainer.evaluate()["eval_min_ade_5"] == pytest.approx(best)


def test_smoothed_selection_averages_the_last_window_of_validation_ades_once_it_is_full():
    from types import SimpleNamespace

    callback = SmoothedSelection("min_ade_5", window=2)
    seen = []
    for step, value in enumerate((0.5, 5.0, 1.0, 9.0, 9.0)):  # step 0: the base (eval_on_start), outside the window
        metrics = {"eval_min_ade_5": value}
        callback.on_evaluate(None, SimpleNamespace(global_step=step), None, metrics=metrics)
        seen.append(metrics["eval_smoothed_min_ade_5"])
    assert seen == [float("inf"), float("inf"), 3.0, 5.0, 9.0]  # the first epoch can never be selected
    test_metrics = {"test_min_ade_5": 1.0}
    callback.on_evaluate(None, SimpleNamespace(global_step=5), None, metrics=test_metrics)  # not recorded
    assert test_metrics == {"test_min_ade_5": 1.0} and len(callback.history) == 4
    assert selection_callbacks("min_ade_5", 1, None) == ("min_ade_5", [])


def test_smoothed_selection_keeps_the_checkpoint_with_the_best_smoothed_ade(tiny_setup, tmp_path):
    config, data = tiny_setup
    metric, callbacks = selection_callbacks("min_ade_5", 2, None)
    trainer = _trainer(config, data, tmp_path, epochs=3, callbacks=callbacks, metric_for_best_model=metric)
    trainer.train()
    raw = [e["eval_min_ade_5"] for e in trainer.state.log_history if "eval_min_ade_5" in e]
    assert callbacks[0].history == pytest.approx(raw) and len(raw) == 3
    smoothed = [float("inf"), (raw[0] + raw[1]) / 2, (raw[1] + raw[2]) / 2]  # epoch 1: window not yet full
    assert trainer.state.best_metric == pytest.approx(min(smoothed))
    best_epoch = smoothed.index(min(smoothed)) + 1
    assert best_epoch > 1
    assert trainer.state.best_model_checkpoint.endswith(f"checkpoint-{best_epoch * 2}")  # 8 windows / batch 4


def test_evaluation_sampling_is_seeded_and_repeatable(tiny_setup, tmp_path):
    config, data = tiny_setup
    trainer = _trainer(config, data, tmp_path)
    assert trainer.evaluate()["eval_min_fde_5"] == trainer.evaluate()["eval_min_fde_5"]


class _Interrupt(TrainerCallback):
    def on_save(self, args, state, control, **kwargs):
        if state.epoch >= 1:
            raise KeyboardInterrupt


def test_interrupted_training_resumes_from_checkpoint_to_the_same_weights(tiny_setup, tmp_path):
    config, data = tiny_setup
    plain = {"eval_strategy": "no", "load_best_model_at_end": False}
    reference = _trainer(config, data, tmp_path / "reference", **plain)
    reference.train()
    interrupted = _trainer(config, data, tmp_path / "run", callbacks=[_Interrupt()], **plain)
    with pytest.raises(KeyboardInterrupt):
        interrupted.train()
    resumed = _trainer(config, data, tmp_path / "run", **plain)
    resumed.train(resume_from_checkpoint=True)
    assert resumed.state.global_step == reference.state.global_step
    for (name, a), b in zip(reference.model.state_dict().items(), resumed.model.state_dict().values()):
        torch.testing.assert_close(a, b, msg=name)


def test_two_active_adapters_resume_from_checkpoint_to_the_same_weights(tiny_setup, tmp_path):
    config, data = tiny_setup
    plain = {"eval_strategy": "no", "load_best_model_at_end": False}
    adapters = ("cyclist", "pedestrian")

    def run(out, callbacks=()):
        trainer, _ = _named_adapter_trainer(config, data, out, adapters, callbacks, epochs=2, **plain)
        return trainer

    reference = run(tmp_path / "reference")
    reference.train()
    with pytest.raises(KeyboardInterrupt):
        run(tmp_path / "run", [_Interrupt()]).train()
    resumed = run(tmp_path / "run")
    resumed.train(resume_from_checkpoint=True)
    assert resumed.model.active_adapters == list(adapters)
    for (name, a), b in zip(reference.model.state_dict().items(), resumed.model.state_dict().values()):
        torch.testing.assert_close(a, b, msg=name)


def test_smoothed_selection_resumed_mid_run_selects_as_an_uninterrupted_run(tiny_setup, tmp_path):
    config, data = tiny_setup

    def run(out, interrupt):
        metric, callbacks = selection_callbacks("min_ade_5", 2, None)
        extra = [_Interrupt()] if interrupt else []
        trainer = _trainer(config, data, out, epochs=3, callbacks=callbacks + extra, metric_for_best_model=metric)
        return trainer, callbacks[0]

    reference, reference_selection = run(tmp_path / "reference", False)
    reference.train()
    with pytest.raises(KeyboardInterrupt):
        run(tmp_path / "run", True)[0].train()
    resumed, resumed_selection = run(tmp_path / "run", False)
    resumed.train(resume_from_checkpoint=True)
    assert len(resumed_selection.history) == 3
    assert resumed_selection.history == pytest.approx(reference_selection.history)
    assert resumed.state.best_metric == pytest.approx(reference.state.best_metric)
    assert (
        resumed.state.best_model_checkpoint.rsplit("-", 1)[1]
        == reference.state.best_model_checkpoint.rsplit("-", 1)[1]
    )


def test_peft_wrapped_mosa_model_trains_only_adapters_and_evaluates(tiny_setup, tmp_path):
    from peft_motion import prepare_for_adaptation

    config, data = tiny_setup
    model, summary = prepare_for_adaptation(new_model(config), "mosa", r=2, verbose=False)
    frozen = {n: p.detach().clone() for n, p in model.named_parameters() if not p.requires_grad}
    trainer = _trainer(config, data, tmp_path, model=model)
    trainer.train()
    assert summary.trainable < summary.total
    assert all(torch.equal(p, frozen[n]) for n, p in model.named_parameters() if n in frozen)
    assert (tmp_path / f"checkpoint-{trainer.state.global_step}" / "adapter_model.safetensors").is_file() or any(
        (c / "adapter_model.safetensors").is_file() for c in tmp_path.glob("checkpoint-*")
    )


def test_channels_last_is_the_cpu_default_and_trains_to_the_same_weights_as_nchw(tiny_setup, tmp_path):
    config, data = tiny_setup
    plain = {"eval_strategy": "no", "load_best_model_at_end": False}
    default = _trainer(config, data, tmp_path / "default", **plain)
    nchw = _trainer(config, data, tmp_path / "nchw", channels_last=False, **plain)
    assert default.model.memory_format == torch.channels_last
    assert nchw.model.memory_format == torch.contiguous_format
    default.train()
    nchw.train()
    for (name, a), b in zip(default.model.state_dict().items(), nchw.model.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=1e-3, atol=1e-5, msg=name)
    saved = type(nchw.model).from_pretrained(tmp_path / "default" / f"checkpoint-{default.state.global_step}")
    torch.testing.assert_close(saved.state_dict(), {k: v.contiguous() for k, v in default.model.state_dict().items()})


def test_bf16_training_and_evaluation_stay_close_to_fp32(tiny_setup, tmp_path):
    config, data = tiny_setup
    plain = {"eval_strategy": "no", "load_best_model_at_end": False}
    runs = {}
    for precision in ("fp32", "bf16"):
        trainer = _trainer(config, data, tmp_path / precision, epochs=1, precision=precision, **plain)
        assert trainer.precision == precision
        trainer.train()
        runs[precision] = (trainer.state.log_history[0]["loss"], trainer.evaluate(data.target_val))
    (loss32, eval32), (loss16, eval16) = runs["fp32"], runs["bf16"]
    assert loss16 == pytest.approx(loss32, rel=2e-2)
    assert eval16["eval_min_ade_5"] == pytest.approx(eval32["eval_min_ade_5"], rel=0.1)
    with pytest.raises(ValueError, match="precision"):
        _trainer(config, data, tmp_path / "bad", precision="half", **plain)


def test_plain_training_arguments_work_and_predict_returns_forecasts(tiny_setup, tmp_path):
    from transformers import TrainingArguments

    config, data = tiny_setup
    args = TrainingArguments(str(tmp_path), num_train_epochs=1, per_device_train_batch_size=4, report_to="none")
    with pytest.warns(UserWarning, match="remove_unused_columns=True would drop") as caught:
        trainer = MotionTrainer(
            model=new_model(config),
            args=args,
            train_dataset=data.target_subset(8, 1),
            eval_dataset=data.target_val,
            data_collator=data.collator,
            num_samples=5,
        )
    assert [w.filename for w in caught] == [__file__]
    trainer.train()
    metrics = trainer.evaluate()
    assert {"eval_min_ade_5", "eval_min_fde_5"} <= set(metrics)
    output = trainer.predict(data.target_test)
    trajectories, goals = output.predictions
    future, pixel_scale, availability, sample_id = output.label_ids
    n = len(data.target_test)
    assert trajectories.shape == (n, 5, 12, 2) and goals.shape == (n, 5, 2) and future.shape == (n, 12, 2)
    assert pixel_scale.shape == (n,) and (availability == 1).all()
    assert sample_id.tolist() == data.target_test.indices.tolist()
    # the metrics are those of the returned forecasts
    ade = np.linalg.norm(trajectories - future[:, None], axis=-1).mean(-1).min(-1) * pixel_scale
    assert output.metrics["test_min_ade_5"] == pytest.approx(ade.mean(), rel=1e-5)


def test_compute_metrics_receives_forecasts_and_futures_per_round(tiny_setup, tmp_path):
    config, data = tiny_setup
    seen = {}

    def compute_metrics(eval_prediction):
        seen["predictions"] = [np.asarray(x).shape for x in eval_prediction.predictions]
        seen["labels"] = [np.asarray(x).shape for x in eval_prediction.label_ids]
        return {"custom": 1.0}

    plain = {"eval_strategy": "no", "load_best_model_at_end": False}
    trainer = _trainer(config, data, tmp_path, epochs=1, **plain)
    trainer.compute_metrics = compute_metrics
    trainer.num_rounds = 2
    assert trainer.evaluate(data.target_val)["eval_custom"] == 1.0
    n = len(data.target_val)
    assert seen["predictions"] == [(n, 2, 5, 12, 2), (n, 2, 5, 2)]
    assert seen["labels"] == [(n, 12, 2), (n,), (n, 12), (n,)]


def test_fde_validation_samples_goals_only_and_selects_on_fde(tiny_setup, tmp_path):
    config, data = tiny_setup
    trainer = _trainer(config, data, tmp_path, epochs=2, metric_for_best_model="min_fde_5")
    trainer.validation_metric = "fde"
    trainer.train()
    validations = [e for e in trainer.state.log_history if "eval_min_fde_5" in e]
    assert len(validations) == 2 and not any("eval_min_ade_5" in e for e in validations)
    assert trainer.state.best_metric == pytest.approx(min(e["eval_min_fde_5"] for e in validations))
    full = _trainer(config, data, tmp_path / "full", model=trainer.model).evaluate()
    assert full["eval_min_fde_5"] == pytest.approx(trainer.evaluate()["eval_min_fde_5"])  # the same goal draws
    test = trainer.evaluate(metric_key_prefix="test")
    assert {"test_min_ade_5", "test_min_fde_5"} <= set(test)  # test evaluations forecast whole trajectories


def test_validation_metric_is_checked():
    with pytest.raises(ValueError, match="validation_metric"):
        MotionTrainer(model=torch.nn.Linear(1, 1), validation_metric="mse")


@pytest.mark.skipif(memory._glibc() is None, reason="keep_freed_memory acts on glibc's malloc only")
@pytest.mark.parametrize("keep", [True, False])
def test_train_evaluate_and_predict_keep_freed_memory_unless_told_not_to(tiny_setup, tmp_path, monkeypatch, keep):
    config, data = tiny_setup
    for name in (*memory._USER_SETTINGS, "GLIBC_TUNABLES"):
        monkeypatch.delenv(name, raising=False)
    seen = []

    class Record(TrainerCallback):
        def on_step_end(self, args, state, control, **kwargs):
            seen.append(("step", memory.keeping_freed_memory()))

        def on_evaluate(self, args, state, control, **kwargs):
            seen.append(("evaluate", memory.keeping_freed_memory()))

        def on_predict(self, args, state, control, **kwargs):
            seen.append(("predict", memory.keeping_freed_memory()))

    trainer = _trainer(config, data, tmp_path, epochs=1, callbacks=[Record()], keep_freed_memory=keep)
    trainer.train()
    trainer.evaluate()
    trainer.predict(data.target_test)
    assert {event for event, _ in seen} == {"step", "evaluate", "predict"}
    assert all(active == keep for _, active in seen)
    assert not memory.keeping_freed_memory()  # the heap is given back after each call


class _WeightSnapshots(TrainerCallback):
    """The trainable weights at each evaluation, by global step."""

    def __init__(self):
        self.weights = {}

    def on_evaluate(self, args, state, control, model=None, **kwargs):
        trainable = {n: p.detach().clone() for n, p in model.named_parameters() if p.requires_grad}
        self.weights[state.global_step] = trainable


def _named_adapter_trainer(config, data, out, adapters, callbacks=(), epochs=4, **arguments):
    """A MoSA model with ``adapters`` (all active and trained) whose second of four validations scores best."""
    from peft_motion import MoSAConfig, prepare_for_adaptation

    model, _ = prepare_for_adaptation(new_model(config), "mosa", r=2, adapter_name=adapters[0], verbose=False)
    for name in adapters[1:]:
        model.add_adapter(name, MoSAConfig(r=2))
    model.base_model.set_adapter(list(adapters))
    snapshots = _WeightSnapshots()
    trainer = _trainer(config, data, out, model=model, epochs=epochs, callbacks=[snapshots, *callbacks], **arguments)
    scores = iter([3.0, 1.0, 2.0, 4.0])  # 8 windows / batch 4: evaluations at steps 2, 4, 6, 8; step 4 is best
    trainer.compute_metrics = lambda prediction: {"min_ade_5": next(scores)}
    return trainer, snapshots


@pytest.mark.parametrize("adapters", [("cyclist",), ("cyclist", "pedestrian")])
def test_named_adapters_end_on_the_best_evaluations_weights(tiny_setup, tmp_path, adapters):
    config, data = tiny_setup
    trainer, snapshots = _named_adapter_trainer(config, data, tmp_path, adapters)
    trainer.train()
    assert sorted(snapshots.weights) == [2, 4, 6, 8]
    assert trainer.state.best_model_checkpoint.endswith("checkpoint-4")
    final = {n: p.detach() for n, p in trainer.model.named_parameters() if p.requires_grad}
    assert {n.rsplit(".", 1)[-1] for n in final if ".mosa_" in n} == set(adapters)  # every adapter still trains
    assert final.keys() == snapshots.weights[4].keys()
    best, last = snapshots.weights[4], snapshots.weights[8]
    assert any(not torch.equal(best[n], last[n]) for n in best)  # the last evaluation's weights are others
    for name, value in final.items():
        torch.testing.assert_close(value, best[name], rtol=0, atol=0, msg=name)


class _RemoveFromCheckpoint(TrainerCallback):
    def __init__(self, step, name):
        self.step, self.name = step, name

    def on_save(self, args, state, control, **kwargs):
        if state.global_step == self.step:
            path = Path(args.output_dir) / f"checkpoint-{self.step}" / self.name
            shutil.rmtree(path) if path.is_dir() else path.unlink()


def test_a_best_checkpoint_without_an_adapters_weights_is_an_error(tiny_setup, tmp_path):
    config, data = tiny_setup
    lose = _RemoveFromCheckpoint(4, "pedestrian")
    trainer, _ = _named_adapter_trainer(config, data, tmp_path, ("cyclist", "pedestrian"), [lose])
    with pytest.raises(FileNotFoundError, match=r"checkpoint-4: no weights of adapter\(s\) 'pedestrian'"):
        trainer.train()


def test_a_best_checkpoint_without_the_models_weights_is_an_error(tiny_setup, tmp_path):
    config, data = tiny_setup
    trainer = _trainer(config, data, tmp_path, callbacks=[_RemoveFromCheckpoint(2, "model.safetensors")])
    scores = iter([1.0, 2.0])
    trainer.compute_metrics = lambda prediction: {"min_ade_5": next(scores)}
    with pytest.raises(FileNotFoundError, match=r"best checkpoint .*checkpoint-2: none of"):
        trainer.train()


def _bare_trainer(out, **arguments):
    """A MotionTrainer on a one-weight model: enough to build its optimizer and schedule."""
    args = motion_training_arguments(str(out), learning_rate=0.1, num_train_epochs=1, evaluate=False, **arguments)
    return MotionTrainer(model=torch.nn.Linear(1, 1), args=args, num_samples=5)


def test_adam_is_the_optimizer_only_while_optim_is_transformers_default(tmp_path):
    trainer = _bare_trainer(tmp_path)
    adam = trainer.create_optimizer()
    assert type(adam) is torch.optim.Adam
    assert {(g["lr"], g["betas"], g["eps"], g["weight_decay"]) for g in adam.param_groups} == {
        (0.1, (0.9, 0.999), 1e-8, 0.0)  # torch's Adam defaults: the protocol's numbers are unchanged
    }
    assert type(_bare_trainer(tmp_path, optim="sgd").create_optimizer()) is torch.optim.SGD
    assert type(_bare_trainer(tmp_path, optim="adamw_torch").create_optimizer()) is torch.optim.AdamW


def test_a_transformers_schedule_in_the_arguments_is_used_and_two_schedules_are_refused(tmp_path):
    trainer = _bare_trainer(tmp_path, lr_scheduler_type="cosine")
    assert trainer.lr_schedule is None
    trainer.create_optimizer_and_scheduler(num_training_steps=10)
    for _ in range(5):
        trainer.optimizer.step()
        trainer.lr_scheduler.step()
    assert trainer.lr_scheduler.get_last_lr() == pytest.approx([0.05, 0.05])  # half-way down the cosine
    assert _bare_trainer(tmp_path).lr_schedule == "constant"
    with pytest.raises(ValueError, match=r"lr_schedule='step' and the TrainingArguments' warmup_steps=2"):
        args = motion_training_arguments(
            str(tmp_path), learning_rate=0.1, num_train_epochs=1, evaluate=False, warmup_steps=2
        )
        MotionTrainer(model=torch.nn.Linear(1, 1), args=args, lr_schedule="step")


def test_motion_training_arguments_do_not_clip_unless_told():
    def clipping(**overrides):
        return motion_training_arguments("out", learning_rate=0.1, num_train_epochs=1, **overrides).max_grad_norm

    assert clipping() == 0.0 and clipping(max_grad_norm=1.0) == 1.0


def test_a_selection_metric_the_validation_does_not_report_is_refused(tmp_path):
    from transformers import TrainingArguments

    model, windows = torch.nn.Linear(1, 1), [0]  # evaluating needs an eval_dataset; it is never read here
    args = motion_training_arguments(str(tmp_path), learning_rate=0.1, num_train_epochs=1, num_samples=20)
    with pytest.raises(ValueError, match=r"'min_ade_20'.*num_samples=5.*set metric_for_best_model='min_ade_5'"):
        MotionTrainer(model=model, args=args, eval_dataset=windows, num_samples=5)
    with pytest.raises(ValueError, match=r"validation_metric='fde'.*'min_fde_20'"):
        MotionTrainer(model=model, args=args, eval_dataset=windows, num_samples=20, validation_metric="fde")
    plain = TrainingArguments(str(tmp_path), eval_strategy="epoch", save_strategy="epoch", load_best_model_at_end=True)
    with pytest.raises(ValueError, match=r"metric_for_best_model is 'loss'.*'min_ade_20'"), pytest.warns(UserWarning):
        MotionTrainer(model=model, args=plain, eval_dataset=windows)


def test_scene_batches_follow_data_seed_when_it_is_set(tiny_setup, tmp_path):
    config, data = tiny_setup
    trainer = _trainer(config, data, tmp_path, data_seed=7)
    trainer.batching = "scene"
    assert trainer.get_train_dataloader().batch_sampler.seed == 7
    assert _trainer(config, data, tmp_path).args.seed == 1


def test_a_batch_without_observed_maps_names_the_missing_keys_and_the_collator(tiny_setup, tmp_path):
    config, data = tiny_setup
    args = motion_training_arguments(
        str(tmp_path), learning_rate=1e-3, num_train_epochs=1, batch_size=4, evaluate=False
    )
    trainer = MotionTrainer(model=new_model(config), args=args, train_dataset=data.target_subset(8, 1))
    with pytest.raises(KeyError, match=r"lacks \['observed_maps'\].*data_collator=dataset.collate_fn"):
        trainer.train()
    with pytest.raises(KeyError, match=r"lacks \['observed_maps'\]"):
        trainer.predict(data.target_test)


def test_no_progress_means_no_weight_loading_or_writing_bars(tiny_setup, tmp_path, capfd):
    from dataclasses import replace

    from peft_motion.training.benchmark.experiment import load_model

    config, data = tiny_setup
    trainer = _trainer(config, data, tmp_path, epochs=1, eval_strategy="no", load_best_model_at_end=False)
    capfd.readouterr()
    trainer.train()  # writes a checkpoint
    trainer.save_model(str(tmp_path / "model"))
    assert not config.show_progress  # the tiny experiment's
    load_model(config, tmp_path / "model")
    printed = capfd.readouterr()
    assert "Writing model shards" not in printed.err + printed.out
    assert "Loading weights" not in printed.err + printed.out
    load_model(replace(config, show_progress=True), tmp_path / "model")  # with progress: the bars
    assert "Loading weights" in capfd.readouterr().err
