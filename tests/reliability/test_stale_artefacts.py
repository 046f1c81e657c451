"""Issue 10, item 2: changed settings never reuse a stale artefact; --no-resume means fresh; nothing is deleted."""

import hashlib
import json

import pytest

from peft_motion.cli import main
from peft_motion.training.benchmark.provenance import machine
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
    assert all(r["machine"] == machine() for r in first.values())  # where each row computed, outside its digest
    assert f"Computed on: {machine()['cpu']}" in (config.output_dir / "table.md").read_text()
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


def _from_checkpoint(tiny_experiment, name, checkpoint):
    return _variant(
        tiny_experiment,
        name,
        "pretrain:\n  epochs: 1\n  learning_rate: 1.0e-3\n  max_train_windows: 20",
        f"pretrain:\n  checkpoint: {checkpoint}",
    )


def test_a_shipped_checkpoint_keys_its_runs_by_content_so_a_copy_elsewhere_resumes(tiny_experiment, capsys):
    """A clone, worktree or cluster node that holds the same weights at another path (with other file times) finds
    the runs already done; other weights do not."""
    import os
    import shutil

    from safetensors.torch import load_file, save_file

    out = tiny_experiment.parent / "out"
    assert main(["pretrain", str(tiny_experiment)]) == 0
    here = shutil.copytree(out / "pretrained" / "model", tiny_experiment.parent / "here" / "model")
    assert main(["benchmark", str(_from_checkpoint(tiny_experiment, "here", here))]) == 0
    assert "Runs: 4 ran, 0 already done" in capsys.readouterr().out
    elsewhere = shutil.copytree(here, tiny_experiment.parent / "elsewhere" / "model")
    for weights in elsewhere.glob("*.safetensors"):
        os.utime(weights, ns=(1_000_000_000, 1_000_000_000))
    assert main(["benchmark", str(_from_checkpoint(tiny_experiment, "elsewhere", elsewhere))]) == 0
    assert "Runs: 0 ran, 4 already done" in capsys.readouterr().out
    other = shutil.copytree(here, tiny_experiment.parent / "other" / "model")
    weights = load_file(other / "model.safetensors")
    first = min(weights)
    save_file({**weights, first: weights[first] + 1e-3}, other / "model.safetensors")
    with pytest.warns(UserWarning, match="4 logged run"):
        assert main(["benchmark", str(_from_checkpoint(tiny_experiment, "other_ckpt", other))]) == 0
    assert "Runs: 4 ran, 0 already done" in capsys.readouterr().out


def test_rows_keyed_by_the_checkpoints_location_still_count_and_other_settings_are_counted_aloud(
    tiny_experiment, tmp_path
):
    import torch
    from safetensors.torch import save_file

    from peft_motion.training.benchmark.protocol import Run, accepted_settings, run_settings
    from peft_motion.training.benchmark.provenance import pretrained_identity

    checkpoint = tmp_path / "model"
    checkpoint.mkdir()
    save_file({"w": torch.zeros(3)}, checkpoint / "model.safetensors")
    (checkpoint / "config.json").write_text("{}")  # only the weights are read here
    config = load_experiment_config(_from_checkpoint(tiny_experiment, "ckpt", checkpoint))
    run = Run("full", 4, 1, None)
    by_content, by_location = run_settings(config, run, checkpoint), run_settings(config, run, checkpoint, True)
    assert by_content != by_location and accepted_settings(config, run, checkpoint) == {by_content, by_location}
    before = pretrained_identity(config, checkpoint)
    save_file({"w": torch.ones(3)}, checkpoint / "model.safetensors")  # same size and name, other weights
    assert pretrained_identity(config, checkpoint) != before

    log = ResultsLog(tmp_path / "results.jsonl")
    row = {"method": "full", "n_target": 4, "seed": 1, "metrics": {"min_fde_20": 1.0}}
    log.append({**row, "settings": by_location})
    log.append({**row, "seed": 2, "settings": "0123456789abcdef"})
    wanted = {"full/n4/seed1": {by_content, by_location}, "full/n4/seed2": {"fedcba9876543210"}}
    with pytest.warns(UserWarning, match=r"1 logged run\(s\) .* other settings .*full/n4/seed2"):
        loaded = log.load(wanted)
    assert list(loaded) == ["full/n4/seed1"]


def test_auto_precision_is_keyed_by_what_it_ran_in_so_two_machines_never_mix(tiny_experiment, monkeypatch):
    from peft_motion import precision
    from peft_motion.training.benchmark.provenance import generalization_settings, pretrain_settings

    auto = load_experiment_config(_variant(tiny_experiment, "auto", "name:", "precision: auto\nname:"))
    bf16 = load_experiment_config(_variant(tiny_experiment, "bf16", "name:", "precision: bf16\nname:"))
    fp32 = load_experiment_config(_variant(tiny_experiment, "fp32", "name:", "precision: fp32\nname:"))

    def keys(config):
        return pretrain_settings(config), generalization_settings(config, config.output_dir / "pretrained")

    monkeypatch.setattr(precision, "native_bf16", lambda device_type="cpu": True)  # an AMX / AVX512-BF16 CPU
    with_native = keys(auto)
    assert with_native == keys(bf16)
    monkeypatch.setattr(precision, "native_bf16", lambda device_type="cpu": False)  # an AVX2-only CPU
    assert keys(auto) == keys(fp32) != with_native
