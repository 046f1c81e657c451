"""Experiment configs: the shipped YAMLs load, and bad configs fail with errors naming file and field."""

from pathlib import Path

import pytest

from peft_motion.training.schema.config import (
    ConfigError,
    check_checkpoint_fits,
    check_n_target,
    load_experiment_config,
)


EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"

MINIMAL = """
name: t
data: {dataset: synthetic, root: world}
model: {type: ynet_mod, preset: sdd_shortterm}
adapt:
  n_target: [5]
  methods:
    full: {learning_rate: 5.0e-5}
    mosa_S+F: {method: mosa, learning_rate: 3.0e-3, r: 2, groups: S+F}
"""


def _write(tmp_path, text):
    path = tmp_path / "exp.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("path", sorted(EXPERIMENTS.glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_experiment_config_loads(path):
    config = load_experiment_config(path)
    pretrain_only = path.stem in ("sdd_trajnet", "sdd_trajnet_192", "demo_base")  # base models, no adaptation
    assert (config.adapt.methods or pretrain_only) and config.adapt.batch_size >= 10 or path.stem == "demo"


@pytest.mark.parametrize("name", ["sdd_ped_to_biker.yaml", "sdd_ped_to_biker_real.yaml"])
def test_sdd_ped_to_biker_configs_use_the_authors_scripts_settings(name):
    config = load_experiment_config(EXPERIMENTS / name)
    rates = {m.name: m.learning_rate for m in config.adapt.methods}
    assert {k: rates[k] for k in ("full", "encoder", "parallel", "mosa")} == {
        "full": 5e-5,
        "encoder": 5e-4,
        "parallel": 5e-5,
        "mosa": 3e-3,
    }
    mosa = config.method("mosa")
    assert mosa.options["r"] == 1
    # mosa_1 with --smooth_val; the real-data config selects on the raw validation (chosen on validation, issue 24)
    window = mosa.selection_window or config.adapt.selection_window
    assert window == (1 if name == "sdd_ped_to_biker_real.yaml" else 9)
    assert (config.adapt.epochs, config.adapt.early_stop, config.adapt.lr_milestones) == (100, 30, (20,))
    assert config.data.source.get("labels") == ["Pedestrian"] and "exclude_scenes" not in config.data.source
    assert config.adapt.lr_schedule == "step" and config.adapt.lr_milestones == (20,)
    assert config.adapt.early_stop == 30 and config.adapt.batch_size == 10


def test_group_letters_expand_to_ynet_mod_groups(tmp_path):
    config = load_experiment_config(_write(tmp_path, MINIMAL))
    assert config.method("mosa_S+F").options == {"r": 2, "groups": ["scene", "fusion"]}


def test_missing_config_file_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_experiment_config(tmp_path / "nope.yaml")


@pytest.mark.parametrize(
    "old, new, message",
    [
        (
            "full: {learning_rate: 5.0e-5}",
            "fullish: {learning_rate: 5.0e-5}",
            r"adapt.methods.fullish.*unknown method",
        ),
        ("groups: S+F", "groups: S+Q", r"groups.*unknown groups \['Q'\]"),
        ("full: {learning_rate: 5.0e-5}", "full: {}", "missing learning_rate"),
        ("type: ynet_mod", "type: transformer", "model.type"),
        ("n_target: [5]", "n_target: [5]\n  lr_schedule: cosine", "lr_schedule"),
        ("name: t", "name: t\nbogus: 1", "unknown top-level keys"),
        ("name: t", "name: t\nchannels_last: maybe", r"channels_last.*true, false or null"),
        ("name: t", "name: t\nprecision: fp16", r"'precision'.*fp32.*bf16.*auto"),
        ("n_target: [5]", "n_target: [5]\n  selection_window: 0", r"adapt.selection_window.*integer >= 1"),
        (
            "full: {learning_rate: 5.0e-5}",
            "full: {learning_rate: 5.0e-5, selection_window: -2}",
            r"full.selection_window",
        ),
        ("root: world}", "root: world, colour: red}", r"'data'.*unknown keys \['colour'\]"),
        ("name: t", "name: t\nevaluation: {val_metric: loss}", r"evaluation.val_metric.*'ade' or 'fde'"),
        ("full: {learning_rate: 5.0e-5}", "full: {learning_rate: 5.0e-5, n_target: 30}", r"full.n_target.*list"),
        ("full: {learning_rate: 5.0e-5}", "full: {learning_rate: 5.0e-5, n_target: [0]}", r"full.n_target.*>= 1"),
    ],
)
def test_bad_config_fields_are_named_in_the_error(tmp_path, old, new, message):
    path = _write(tmp_path, MINIMAL.replace(old, new))
    with pytest.raises(ConfigError, match=message) as error:
        load_experiment_config(path)
    assert str(path) in str(error.value)


def test_n_target_larger_than_target_training_set_is_rejected(tmp_path):
    config = load_experiment_config(_write(tmp_path, MINIMAL.replace("n_target: [5]", "n_target: [5, 50]")))
    check_n_target(config, 50)
    with pytest.raises(ConfigError, match=r"\[50\] larger than the target training set \(49"):
        check_n_target(config, 49)


def test_a_method_may_run_its_own_n_target_which_is_checked_and_planned_seed_by_seed(tmp_path):
    from peft_motion.training.benchmark.protocol import plan_runs

    text = MINIMAL.replace("n_target: [5]", "n_target: [5]\n  seeds: [1, 2]").replace(
        "groups: S+F}", "groups: S+F, n_target: [7]}"
    )
    config = load_experiment_config(_write(tmp_path, text))
    with pytest.raises(ConfigError, match=r"\[7\] larger than the target training set \(6"):
        check_n_target(config, 6)
    runs = plan_runs(config, own_domain=True)
    assert all(run.split is None for run in runs)
    assert [tuple(run[:3]) for run in runs] == [
        ("base_own_domain", 0, 1),
        ("generalization", 0, 1),
        ("generalization", 0, 2),
        ("full", 5, 1),
        ("mosa_S+F", 7, 1),
        ("full", 5, 2),
        ("mosa_S+F", 7, 2),
    ]


def test_checkpoint_of_another_architecture_does_not_fit(tmp_path):
    from peft_motion.models.ynet import YNetConfig

    small = YNetConfig.from_preset("sdd_shortterm", encoder_channels=[8, 8, 8, 8, 8])
    small.save_pretrained(tmp_path)
    check_checkpoint_fits(tmp_path, small)
    with pytest.raises(ConfigError, match="encoder_channels: checkpoint"):
        check_checkpoint_fits(tmp_path, YNetConfig.from_preset("sdd_shortterm"))
