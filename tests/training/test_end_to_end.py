"""The commands end to end on a tiny generated world: pretrain -> adapt -> evaluate, benchmark and its resume."""

import json
from pathlib import Path

import pytest

from peft_motion.cli import main
from peft_motion.precision import resolve_precision
from peft_motion.training.benchmark.results import GENERALIZATION, ResultsLog
from peft_motion.training.schema.config import load_experiment_config


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("PEFT_MOTION_CACHE", str(tmp_path / "cache"))


def test_pretrain_adapt_evaluate_commands_chain_and_agree(tiny_experiment, capsys):
    out = tiny_experiment.parent / "out"
    assert main(["pretrain", str(tiny_experiment)]) == 0
    assert f"Pretrained model: {out / 'pretrained' / 'model'}" in capsys.readouterr().out
    assert main(["adapt", str(tiny_experiment), "--method", "mosa", "--r", "1", "--n-target", "4"]) == 0
    run_dir = out / "adapt" / "mosa" / "n4" / "seed1"
    adapted = json.loads((run_dir / "results.json").read_text())
    assert (run_dir / "model" / "adapter_config.json").is_file()
    assert not list(run_dir.glob("checkpoint-*"))  # Trainer checkpoints removed once the run is recorded
    assert 0 < adapted["trainable"] < adapted["total"]
    capsys.readouterr()
    assert main(["evaluate", str(tiny_experiment), "--checkpoint", str(run_dir / "model")]) == 0
    printed = capsys.readouterr().out
    adapter_results = Path(printed.rsplit("Results: ", 1)[1].strip())
    precision = resolve_precision("auto")  # the config's default: bf16 where the CPU has it
    assert adapter_results.parent.parent == out / "evaluate"
    assert adapter_results.name == f"target_test_{precision}_r1.json"
    evaluated = json.loads(adapter_results.read_text())
    # same model, same test windows, same sampling seed: the evaluate command reproduces the adapt run's numbers
    assert evaluated["min_ade_5"] == pytest.approx(adapted["metrics"]["min_ade_5"])
    assert evaluated["min_fde_5"] == pytest.approx(adapted["metrics"]["min_fde_5"])
    # the base model's result goes to its own file (both folders are called "model"), and --out is honoured
    assert main(["evaluate", str(tiny_experiment), "--checkpoint", str(out / "pretrained" / "model")]) == 0
    base_results = Path(capsys.readouterr().out.rsplit("Results: ", 1)[1].strip())
    assert base_results != adapter_results and json.loads(adapter_results.read_text()) == evaluated
    assert json.loads(base_results.read_text())["checkpoint"] == str(out / "pretrained" / "model")
    chosen = out / "chosen.json"
    assert main(["evaluate", str(tiny_experiment), "--checkpoint", str(run_dir / "model"), "--out", str(chosen)]) == 0
    assert json.loads(chosen.read_text())["min_ade_5"] == evaluated["min_ade_5"]
    assert main(["visualize", str(tiny_experiment), "--checkpoint", str(run_dir / "model"), "--windows", "2"]) == 0
    plots = [Path(p) for p in capsys.readouterr().out.rsplit("Plots: ", 1)[1].strip().split(", ")]
    assert [p.name for p in plots] == ["target_test.png", "target_test_goal_change.png"]
    assert all(p.parent.parent == out / "plots" and p.stat().st_size > 5000 for p in plots)
    assert main(["visualize", str(tiny_experiment), "--checkpoint", str(out / "nowhere")]) == 2
    assert "nowhere: not a saved model or adapter folder, an authors' checkpoint file, or a model-zoo entry" in (
        capsys.readouterr().err
    )


def test_evaluate_takes_a_model_zoo_name_or_an_authors_checkpoint_file(tiny_experiment, tmp_path, monkeypatch, capsys):
    import torch

    from peft_motion import zoo
    from peft_motion.training.benchmark.experiment import new_model

    model = new_model(load_experiment_config(tiny_experiment))
    model.save_pretrained(tmp_path / "zoo" / "tiny_base")
    torch.save(model.state_dict(), tmp_path / "authors.pt")  # the authors' layout: the same keys
    monkeypatch.setenv(zoo.ZOO_ENV, str(tmp_path / "zoo"))
    results = []
    for checkpoint in ("tiny_base", str(tmp_path / "authors.pt"), str(tmp_path / "zoo" / "tiny_base")):
        out = tmp_path / f"{len(results)}.json"
        command = [
            "evaluate",
            str(tiny_experiment),
            "--checkpoint",
            checkpoint,
            "--max-windows",
            "2",
            "--out",
            str(out),
        ]
        assert main(command) == 0
        results.append(json.loads(out.read_text()))
    assert results[0]["checkpoint"] == str(tmp_path / "zoo" / "tiny_base")
    assert results[0]["min_ade_5"] == results[1]["min_ade_5"] == results[2]["min_ade_5"]
    capsys.readouterr()
    assert main(["evaluate", str(tiny_experiment), "--checkpoint", "tiny_bse"]) == 2
    assert "did you mean 'tiny_base'" in capsys.readouterr().err


def test_benchmark_writes_table_and_resumes_without_losing_or_duplicating_runs(tiny_experiment, capsys):
    config = load_experiment_config(tiny_experiment)
    two_workers = tiny_experiment.with_name("two_workers.yaml")
    two_workers.write_text(tiny_experiment.read_text() + "workers: 2\n")
    assert main(["benchmark", str(two_workers)]) == 0
    printed = capsys.readouterr().out
    log = ResultsLog(config.output_dir / "results.jsonl")
    first = log.load()
    assert sorted(first) == ["base_own_domain/n0/seed1", "full/n4/seed1", "generalization/n0/seed1", "mosa/n4/seed1"]
    assert "generalization error" in printed and "| mosa |" in printed and "Runs: 4 ran, 0 already done" in printed
    assert "constant velocity (1 guess)" in printed and "base on its own domain" in printed
    table = (config.output_dir / "table.md").read_text()
    assert table.count("± 0.00") >= 3  # one seed: std 0
    # Interrupt: drop the last finished run and leave a torn line behind, as a crash mid-write would.
    lines = log.path.read_text().splitlines()
    log.path.write_text("\n".join(lines[:-1]) + "\n" + lines[-1][:25])
    with pytest.warns(UserWarning, match="skipping"):
        assert main(["benchmark", str(tiny_experiment)]) == 0
    assert "Runs: 1 ran, 3 already done" in capsys.readouterr().out
    with pytest.warns(UserWarning):
        second = log.load()
    assert sorted(second) == sorted(first)
    kept = [json.loads(line) for line in log.path.read_text().splitlines() if line.endswith("}")]
    assert len(kept) == 4 and len({(r["method"], r["n_target"], r["seed"]) for r in kept}) == 4
    assert second[f"{GENERALIZATION}/n0/seed1"] == first[f"{GENERALIZATION}/n0/seed1"]


def test_n_target_larger_than_target_pool_fails_before_training(tiny_experiment, capsys):
    text = tiny_experiment.read_text().replace("n_target: [4]", "n_target: [4, 1000]")
    tiny_experiment.write_text(text)
    assert main(["benchmark", str(tiny_experiment)]) == 2
    assert "[1000] larger than the target training set" in capsys.readouterr().err
    assert not (tiny_experiment.parent / "out" / "pretrained").exists()


def test_checkpoint_that_does_not_fit_the_model_fails_before_training(tiny_experiment, tmp_path, capsys):
    from peft_motion.models.ynet import YNet, YNetConfig

    YNet(YNetConfig.from_preset("sdd_shortterm", encoder_channels=[8, 8, 8, 8, 8])).save_pretrained(tmp_path / "other")
    code = main(
        ["adapt", str(tiny_experiment), "--method", "full", "--n-target", "4", "--checkpoint", str(tmp_path / "other")]
    )
    assert code == 2
    assert "does not fit the experiment's model" in capsys.readouterr().err
    assert not (tiny_experiment.parent / "out" / "adapt").exists()


def test_unknown_method_on_the_command_line_is_a_clear_error(tiny_experiment, capsys):
    assert main(["adapt", str(tiny_experiment), "--method", "lora", "--n-target", "4"]) == 2
    assert "adapt.methods has no method 'lora'" in capsys.readouterr().err


def test_pretrain_augment_option_gives_eight_rotated_and_flipped_copies(tiny_experiment):
    from peft_motion.training.benchmark.experiment import model_config
    from peft_motion.training.datasets.windows import build_experiment_data

    plain = load_experiment_config(tiny_experiment)
    augmented = load_experiment_config(tiny_experiment, overrides={"pretrain": {"augment": True}})
    plain_data = build_experiment_data(plain, model_config(plain))
    augmented_data = build_experiment_data(augmented, model_config(augmented))
    assert len(augmented_data.source_train) == 8 * len(plain_data.source_train)
    assert len(augmented_data.source_val) == len(plain_data.source_val)  # validation is never augmented
    assert len(augmented_data.target_subset(4, 1)) == 4  # nor is adaptation


def test_cli_adapter_card_is_portable_and_carries_metrics(tiny_experiment, capsys):
    out = tiny_experiment.parent / "out"
    assert main(["pretrain", str(tiny_experiment)]) == 0
    assert main(["adapt", str(tiny_experiment), "--method", "mosa", "--r", "1", "--n-target", "4"]) == 0
    card = (out / "adapt" / "mosa" / "n4" / "seed1" / "model" / "README.md").read_text()
    front = card.split("---")[1]
    assert "library_name: peft" in front and "- mosa" in front and "- peft_motion" in front
    assert "- trajectory-forecasting" in front and "base_model" not in front  # a local base: no path recorded
    assert str(tiny_experiment.parent) not in card and "/tmp" not in card and "More Information Needed" not in card
    assert "import peft_motion" in card and "import_allowlist" in card and "| min_ade_5 |" in card


def test_pretraining_can_start_from_a_saved_model(tiny_experiment, tmp_path):
    import torch

    from peft_motion import YNet
    from peft_motion.training.schema.config import ConfigError

    out = tiny_experiment.parent / "out"
    assert main(["pretrain", str(tiny_experiment)]) == 0
    start = out / "pretrained" / "model"
    text = tiny_experiment.read_text().replace(
        "learning_rate: 1.0e-3\n  max_train_windows", "learning_rate: 1.0e-12\n  max_train_windows"
    )
    continued = tiny_experiment.with_name("continued.yaml")
    continued.write_text(text.replace("pretrain:\n", f"pretrain:\n  init_from: {start}\n", 1))
    assert main(["pretrain", str(continued), "--output-dir", str(tmp_path / "continued")]) == 0
    before, after = YNet.from_pretrained(start), YNet.from_pretrained(tmp_path / "continued" / "pretrained" / "model")
    for (name, a), b in zip(before.state_dict().items(), after.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-6, msg=name)  # a rate of 1e-12 leaves the start weights
    both = tiny_experiment.with_name("both.yaml")
    both.write_text(text.replace("pretrain:\n", f"pretrain:\n  init_from: {start}\n  checkpoint: {start}\n", 1))
    with pytest.raises(ConfigError, match="pretrain.init_from.*not both"):
        load_experiment_config(both)


def test_adapt_takes_epochs_and_max_steps_overrides(tiny_experiment, tmp_path, capsys):
    from peft_motion.training.benchmark.experiment import new_model

    new_model(load_experiment_config(tiny_experiment)).save_pretrained(tmp_path / "base")
    adapt = [
        "adapt",
        str(tiny_experiment),
        "--method",
        "mosa",
        "--n-target",
        "4",
        "--checkpoint",
        str(tmp_path / "base"),
    ]
    out = tiny_experiment.parent / "out" / "adapt" / "mosa" / "n4"
    for seed, override in ((1, ["--epochs", "1"]), (2, ["--max-steps", "1"])):  # the YAML says 2 epochs of 1 step
        assert main([*adapt, "--seed", str(seed), *override]) == 0
        data_root = load_experiment_config(tiny_experiment).data_root
        assert capsys.readouterr().err.count(f"peft-motion adapt: data root {data_root}\n") == 1
        assert json.loads((out / f"seed{seed}" / "results.json").read_text())["epochs"] == 1.0
    capsys.readouterr()
    assert main([*adapt, "--epochs", "0"]) == 2
    assert "adapt.epochs" in capsys.readouterr().err
