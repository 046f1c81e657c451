"""A benchmark over several target splits: disjoint splits, per-window errors, learning curves from epoch 0."""

import json

import numpy as np
import pytest

from peft_motion.cli import main
from peft_motion.training.benchmark.protocol import SplitData, plan_runs
from peft_motion.training.benchmark.results import ResultsLog
from peft_motion.training.schema.config import ConfigError, load_experiment_config, parse_setting


@pytest.fixture
def two_split_experiment(tiny_experiment):
    path = tiny_experiment.with_name("two_splits.yaml")
    path.write_text(
        tiny_experiment.read_text().replace("  target_test: 8\n", "  target_test: 8\n  split_seeds: [1, 2]\n")
    )
    return path


def test_splits_are_disjoint_within_and_differ_between(two_split_experiment):
    config = load_experiment_config(two_split_experiment)
    splits = SplitData(config)
    first, second = splits(1), splits(2)
    for data in (first, second):
        parts = [data.target_val.indices, data.target_test.indices, data.target_pool]
        assert sum(map(len, parts)) == len(np.unique(np.concatenate(parts)))
    assert set(first.target_test.indices) != set(second.target_test.indices)
    assert np.array_equal(first.source_train.indices, second.source_train.indices)  # one base, one source split
    assert np.array_equal(first.source_test.indices, second.source_test.indices)
    runs = plan_runs(config, own_domain=True)
    assert [r.id for r in runs[:3]] == [
        "split1/base_own_domain/n0/seed1",
        "split1/generalization/n0/seed1",
        "split2/generalization/n0/seed1",
    ]


def test_benchmark_stores_per_window_errors_and_learning_curves_from_epoch_0(two_split_experiment, capsys):
    argv = ["benchmark", str(two_split_experiment), "--methods", "mosa", "--set", "evaluation.num_rounds=2"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    config = load_experiment_config(two_split_experiment)
    records = ResultsLog(config.output_dir / "results.jsonl").load()
    assert sorted(records) == [
        "split1/base_own_domain/n0/seed1",
        "split1/generalization/n0/seed1",
        "split1/mosa/n4/seed1",
        "split2/generalization/n0/seed1",
        "split2/mosa/n4/seed1",
    ]
    splits = SplitData(config)
    for split in (1, 2):
        record = records[f"split{split}/mosa/n4/seed{1}"]
        assert record["split"] == split
        assert record["per_window"]["ids"] == splits(split).target_test.indices.tolist()
        fde = np.asarray(record["per_window"]["min_fde_5"])
        assert fde.shape == (8, 2)
        assert fde.mean() == pytest.approx(record["metrics"]["min_fde_5"], abs=1e-3)  # stored to 3 decimals
        assert "validation" in records[f"split{split}/generalization/n0/seed1"]
        curve = json.loads(
            (config.output_dir / "runs" / f"split{split}/mosa/n4/seed1/learning_curve.json").read_text()
        )
        assert curve[0]["step"] == 0 and curve[0]["epoch"] == 0 and "loss" not in curve[0]
        assert "eval_min_ade_5" in curve[0] and all("loss" in point for point in curve[1:])
        assert record["selected_epoch"] in [point["epoch"] for point in curve[1:]]  # the base is never selected
    assert (config.output_dir / "plots" / "curve_mosa_n4.png").stat().st_size > 0
    assert "mean ± std over 2 splits × 1 seeds" in printed and "paired differences" in printed


@pytest.mark.parametrize(
    ("value", "message"),
    [("[]", "non-empty list"), ("[1, 1]", "distinct seeds"), ("[1, x]", "expected an integer")],
)
def test_bad_split_seeds_are_refused_at_load(tiny_experiment, value, message):
    with pytest.raises(ConfigError, match=f"data.split_seeds.*{message}"):
        load_experiment_config(tiny_experiment, overrides=parse_setting(f"data.split_seeds={value}"))


def test_settings_from_the_command_line_merge_at_any_depth(tiny_experiment):
    overrides = parse_setting("adapt.methods.mosa.learning_rate=1e-2", parse_setting("precision=fp32"))
    config = load_experiment_config(tiny_experiment, overrides=overrides)
    assert config.method("mosa").learning_rate == 1e-2 and config.method("mosa").options == {"r": 2}
    assert config.precision == "fp32" and config.method("full").learning_rate == 5e-5
    with pytest.raises(ConfigError, match="expected FIELD=VALUE"):
        parse_setting("precision")
    with pytest.raises(ConfigError, match="expected FIELD=VALUE"):
        parse_setting("data..root=x")


def test_adapting_with_augmentation_trains_on_eight_copies(tiny_setup):
    _, data = tiny_setup
    assert len(data.target_subset(4, 1, augment=True)) == 8 * len(data.target_subset(4, 1))


def test_paired_against_names_the_reference_method_and_reruns_nothing(tiny_experiment, capsys):
    import csv

    assert main(["benchmark", str(tiny_experiment)]) == 0
    capsys.readouterr()
    assert main(["benchmark", str(tiny_experiment), "--set", "evaluation.paired_against=mosa"]) == 0
    assert "Runs: 0 ran" in capsys.readouterr().out  # a table setting: the runs' digests do not change
    config = load_experiment_config(tiny_experiment)
    table = (config.output_dir / "table.md").read_text()
    assert "| method | N=4 − no adaptation | N=4 − mosa |" in table and "N=4 − full" not in table
    rows = [r for r in csv.DictReader((config.output_dir / "table.csv").open()) if r["method"] == "full"]
    assert rows and all(r["reference"] == "mosa" and r["vs_reference_mean"] != "" for r in rows)


def test_paired_against_must_name_a_method(tiny_experiment):
    with pytest.raises(ConfigError, match=r"evaluation.paired_against.*\['full', 'mosa'\], got 'ft'"):
        load_experiment_config(tiny_experiment, overrides=parse_setting("evaluation.paired_against=ft"))


def test_validation_loss_joins_the_curve_and_changes_no_error_selection_or_digest(tiny_experiment, tmp_path):
    """``evaluation.val_loss``: every epoch's validation also has ``eval_loss``; the top-K curve, the selected epoch
    and the test errors are those of the run without it, and so is the run's settings digest."""
    from peft_motion.training.benchmark.provenance import adaptation_settings, settings_digest

    runs = {}
    for name, extra in (("plain", []), ("with_loss", ["--set", "evaluation.val_loss=true"])):
        out = tmp_path / name
        argv = ["benchmark", str(tiny_experiment), "--methods", "mosa", "--output-dir", str(out), *extra]
        assert main(argv) == 0
        config = load_experiment_config(tiny_experiment)
        record = ResultsLog(out / "results.jsonl").load()["mosa/n4/seed1"]
        curve = json.loads((out / "runs" / "mosa/n4/seed1/learning_curve.json").read_text())
        runs[name] = record, curve
    (plain, plain_curve), (with_loss, loss_curve) = runs["plain"], runs["with_loss"]
    assert all("eval_loss" not in point for point in plain_curve)
    assert all(np.isfinite(point["eval_loss"]) and point["eval_loss"] > 0 for point in loss_curve)
    assert len({point["eval_loss"] for point in loss_curve}) > 1  # it moves with training
    drop = ("eval_loss",)
    assert [{k: v for k, v in p.items() if k not in drop} for p in loss_curve] == plain_curve
    assert with_loss["selected_epoch"] == plain["selected_epoch"] and with_loss["metrics"] == plain["metrics"]
    config = load_experiment_config(tiny_experiment)
    method = config.method("mosa")
    loss_config = load_experiment_config(tiny_experiment, overrides=parse_setting("evaluation.val_loss=true"))
    digests = [settings_digest(adaptation_settings(c, method, 4, 1, tmp_path)) for c in (config, loss_config)]
    assert (
        digests[0] == digests[1]
        and "synthetic_world" not in adaptation_settings(config, method, 4, 1, tmp_path)["data"]
    )


def test_a_count_of_test_windows_keeps_its_type_in_the_digests(tiny_experiment):
    """``data.target_test: 8`` is digested as 8, not 8.0: the runs logged before the load-time checks (issue 27)
    keep their digests, and an ablation resumed on a later commit reruns nothing."""
    from peft_motion.training.benchmark.provenance import pretrain_settings

    config = load_experiment_config(tiny_experiment)
    assert type(config.data.target_test) is int and json.dumps(pretrain_settings(config)["data"]["target_test"]) == "8"
    fraction = load_experiment_config(tiny_experiment, overrides=parse_setting("data.target_test=0.25"))
    assert fraction.data.target_test == 0.25


def test_revalidation_rereads_each_kept_model_on_validation_with_fresh_draws(tiny_experiment, tmp_path, capsys):
    """``--revalidate``: one row per run (the base as the generalization row), on the validation windows, with the
    draws of ``peft-motion evaluate --seed <run seed + 1000>`` on the kept model; tabulated; resumed, not rerun."""
    from peft_motion.training.benchmark.revalidation import REVALIDATION_SEED_OFFSET

    argv = ["benchmark", str(tiny_experiment), "--set", "evaluation.num_rounds=2"]
    assert main(argv) == 0
    assert main([*argv, "--revalidate"]) == 0
    printed = capsys.readouterr().out
    config = load_experiment_config(tiny_experiment)
    log = config.output_dir / "revalidation.jsonl"
    rows = ResultsLog(log).load()
    assert sorted(rows) == ["full/n4/seed1", "generalization/n0/seed1", "mosa/n4/seed1"]
    validation_ids = SplitData(config)(None).target_val.indices.tolist()
    for row in rows.values():
        assert row["per_window"]["ids"] == validation_ids
        assert np.asarray(row["per_window"]["min_fde_5"]).shape == (len(validation_ids), 2)
    test_run = ResultsLog(config.output_dir / "results.jsonl").load()["generalization/n0/seed1"]
    assert rows["generalization/n0/seed1"]["per_window"] != test_run["validation"]  # not the selection's draws
    assert rows["mosa/n4/seed1"]["metrics"] != rows["generalization/n0/seed1"]["metrics"]  # the adapted model
    out = tmp_path / "mosa_val.json"
    seed = 1 + REVALIDATION_SEED_OFFSET
    model = config.output_dir / "runs" / "mosa/n4/seed1" / "model"
    evaluate = ["evaluate", str(tiny_experiment), "--checkpoint", str(model), "--split", "target_val"]
    assert main([*evaluate, "--seed", str(seed), "--rounds", "2", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["min_fde_5"] == pytest.approx(rows["mosa/n4/seed1"]["metrics"]["min_fde_5"])
    table = (config.output_dir / "validation_table.md").read_text()
    assert table.startswith("**Target validation windows, re-read**") and "paired differences" in table
    assert "constant velocity" in table and table in printed and "same validation windows" in table
    assert "Validation sampling noise: ±" in table and "test windows" not in table
    lines = log.read_text().splitlines()
    assert main([*argv, "--revalidate"]) == 0
    assert log.read_text().splitlines() == lines  # logged rows are reused
    capsys.readouterr()
    assert main([*argv, "--revalidate", "--shard", "1/2"]) == 2
    assert "--revalidate reads the logged runs" in capsys.readouterr().err


def test_revalidation_refuses_several_processes(tiny_experiment, monkeypatch, capsys):
    from types import SimpleNamespace

    from peft_motion.training.benchmark import protocol

    monkeypatch.setattr(protocol, "PartialState", lambda: SimpleNamespace(num_processes=2))
    assert main(["benchmark", str(tiny_experiment), "--revalidate"]) == 2
    assert "--revalidate runs in one process" in capsys.readouterr().err
