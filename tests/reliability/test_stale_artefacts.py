"""Issue 10, item 2: changed settings never reuse a stale artefact; --no-resume means fresh; nothing is deleted."""

import hashlib
import json

import pytest

from peft_motion.cli import main
from peft_motion.training.benchmark.results import ResultsLog
from peft_motion.training.schema.config import load_experiment_config


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("PEFT_MOTION_CACHE", str(tmp_path / "cache"))


def _md5(path):
    return hashlib.md5(path.read_bytes()).hexdigest()


def _variant(tiny_experiment, name, old, new):
    text = tiny_experiment.read_text()
    assert old in text
    path = tiny_experiment.with_name(f"{name}.yaml")
    path.write_text(text.replace(old, new))
    return path


def test_changed_pretraining_settings_pretrain_again_and_keep_the_old_model(tiny_experiment):
    out = tiny_experiment.parent / "out"
    assert main(["pretrain", str(tiny_experiment)]) == 0
    first = _md5(out / "pretrained" / "model" / "model.safetensors")
    assert main(["pretrain", str(tiny_experiment)]) == 0  # same settings: reused as it is
    assert _md5(out / "pretrained" / "model" / "model.safetensors") == first
    changed = _variant(
        tiny_experiment,
        "lr",
        "learning_rate: 1.0e-3\n  max_train_windows: 20",
        "learning_rate: 3.0e-4\n  max_train_windows: 20",
    )
    with pytest.warns(UserWarning, match="made with other settings"):
        assert main(["pretrain", str(changed)]) == 0
    assert _md5(out / "pretrained" / "model" / "model.safetensors") != first
    assert _md5(out / "pretrained.stale-1" / "model" / "model.safetensors") == first


def test_a_model_folder_without_weights_is_not_taken_for_done(tiny_experiment):
    out = tiny_experiment.parent / "out"
    assert main(["pretrain", str(tiny_experiment)]) == 0
    (out / "pretrained" / "model" / "model.safetensors").unlink()
    assert main(["pretrain", str(tiny_experiment)]) == 0
    assert (out / "pretrained" / "model" / "model.safetensors").is_file()


def test_changed_adaptation_settings_do_not_resume_a_stale_run(tiny_experiment, monkeypatch):
    from peft_motion.training.trainer import MotionTrainer

    out = tiny_experiment.parent / "out"
    assert main(["pretrain", str(tiny_experiment)]) == 0
    original, calls = MotionTrainer.training_step, {"n": 0}

    def killed_after_one_epoch(self, *args, **kwargs):  # 4 windows, batch 4: one step per epoch
        calls["n"] += 1
        if calls["n"] > 1:
            raise KeyboardInterrupt
        return original(self, *args, **kwargs)

    monkeypatch.setattr(MotionTrainer, "training_step", killed_after_one_epoch)
    with pytest.raises(KeyboardInterrupt):
        main(["adapt", str(tiny_experiment), "--method", "full", "--n-target", "4"])
    monkeypatch.setattr(MotionTrainer, "training_step", original)
    run_dir = out / "adapt" / "full" / "n4" / "seed1"
    assert list(run_dir.glob("checkpoint-*"))
    changed = _variant(tiny_experiment, "epochs", "  epochs: 2\n  batch_size: 4", "  epochs: 3\n  batch_size: 4")
    with pytest.warns(UserWarning, match="made with other settings"):
        assert main(["adapt", str(changed), "--method", "full", "--n-target", "4"]) == 0
    record = json.loads((run_dir / "results.json").read_text())
    assert record["epochs"] == 3.0
    assert list((run_dir.parent / "seed1.stale-1").glob("checkpoint-*"))  # the interrupted run, kept


def test_benchmark_rows_are_keyed_and_no_resume_is_fresh(tiny_experiment, capsys):
    config = load_experiment_config(tiny_experiment)
    log = ResultsLog(config.output_dir / "results.jsonl")
    assert main(["benchmark", str(tiny_experiment)]) == 0
    first = log.load()
    assert len(first) == 4 and all(len(r["settings"]) == 16 for r in first.values())  # own domain, gen., 2 methods
    changed = _variant(tiny_experiment, "adapt_lr", "full: {learning_rate: 5.0e-5}", "full: {learning_rate: 1.0e-4}")
    with pytest.warns(UserWarning):
        assert main(["benchmark", str(changed)]) == 0
    assert "Runs: 1 ran, 3 already done" in capsys.readouterr().out  # only the changed method's run
    with pytest.warns(UserWarning, match="fresh run was asked for"):
        assert main(["benchmark", str(tiny_experiment), "--no-resume"]) == 0
    assert "Runs: 4 ran, 0 already done" in capsys.readouterr().out
    lines = log.path.read_text().splitlines()
    assert len(lines) == 4  # a fresh log: no second row per run id
    assert (log.path.parent / "results.jsonl.stale-1").is_file()
