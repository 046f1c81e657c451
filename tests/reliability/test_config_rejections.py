"""Issue 10, item 5: every bad config value is rejected when the file is loaded (before any pretraining), and the
message names the field."""

import pytest

from peft_motion.training.schema.config import ConfigError, load_experiment_config


BASE = """
name: t
show_progress: false
data: {dataset: synthetic, root: world, mode: crop, crop_size: 64}
model: {type: ynet, preset: sdd_shortterm}
pretrain: {epochs: 2, learning_rate: 1.0e-3}
adapt:
  epochs: 3
  batch_size: 10
  n_target: [5]
  seeds: [1, 2]
  methods:
    full: {learning_rate: 5.0e-5}
    mosa: {learning_rate: 3.0e-3, r: 3}
evaluation: {num_samples: 20}
"""


@pytest.mark.parametrize(
    "old, new, field",
    [
        ("mosa: {learning_rate: 3.0e-3, r: 3}", "mosa: {learning_rate: 3.0e-3, rank: 3}", r"adapt.methods.mosa.*rank"),
        ("mosa: {learning_rate: 3.0e-3, r: 3}", "mosa: {learning_rate: 3.0e-3, r: 0}", r"adapt.methods.mosa.*`r`"),
        ("full: {learning_rate: 5.0e-5}", "full: {learning_rate: 5.0e-5, r: 2}", r"adapt.methods.full.*no options"),
        ("crop_size: 64", "crop_size: 50", r"data.crop_size.*multiple of 32"),
        ("seeds: [1, 2]", "seeds: 1", r"adapt.seeds.*non-empty list"),
        ("seeds: [1, 2]", "seeds: []", r"adapt.seeds.*non-empty list"),
        ("batch_size: 10", "batch_size: 2.5", r"adapt.batch_size.*integer"),
        ("epochs: 3", 'epochs: "ten"', r"adapt.epochs.*number.*'ten'"),
        ("learning_rate: 1.0e-3", 'learning_rate: "fast"', r"pretrain.learning_rate.*number.*'fast'"),
        ("name: t", 'name: t\ntorch_threads: "x"', r"torch_threads.*integer"),
        ("mode: crop", "mode: crop, source_split: [0.9, 0.9, 0.9]", r"data.source_split.*sum to 1"),
        (
            "preset: sdd_shortterm}",
            "preset: sdd_shortterm, overrides: {encoder_chanels: [8]}}",
            r"model.overrides.*encoder_chanels",
        ),
        ("show_progress: false", 'show_progress: "false"', r"show_progress.*true or false"),
        ("mode: crop", "mode: crop, n_target_rule: seed", r"data.n_target_rule.*'first' or 'random'"),
        ("evaluation: {num_samples: 20}", "evaluation: {num_samples: 0}", r"evaluation.num_samples.*>= 1"),
        ("n_target: [5]", "n_target: [5]\n  lr_milestones: [twenty]", r"adapt.lr_milestones.*number"),
        # issue 27, item 4: non-finite and mistyped numbers, model overrides and method options included
        (
            "full: {learning_rate: 5.0e-5}",
            "full: {learning_rate: .nan}",
            r"'adapt.methods.full.learning_rate'.*finite",
        ),
        (
            "full: {learning_rate: 5.0e-5}",
            "full: {learning_rate: .inf}",
            r"'adapt.methods.full.learning_rate'.*finite",
        ),
        (
            "full: {learning_rate: 5.0e-5}",
            "full: {learning_rate: fast}",
            r"'adapt.methods.full.learning_rate'.*'fast'",
        ),
        ("learning_rate: 1.0e-3", "learning_rate: .nan", r"'pretrain.learning_rate'.*finite"),
        ("epochs: 3", "epochs: .inf", r"'adapt.epochs'.*finite"),
        ("n_target: [5]", "n_target: [5]\n  max_grad_norm: .inf", r"'adapt.max_grad_norm'.*finite"),
        (
            "preset: sdd_shortterm}",
            "preset: sdd_shortterm, overrides: {resize_factor: big}}",
            r"'model.overrides.resize_factor'.*finite number, got 'big'",
        ),
        (
            "preset: sdd_shortterm}",
            "preset: sdd_shortterm, overrides: {resize_factor: .nan}}",
            r"'model.overrides.resize_factor'.*finite",
        ),
        (
            "preset: sdd_shortterm}",
            "preset: sdd_shortterm, overrides: {encoder_channels: [8, 8.5]}}",
            r"'model.overrides.encoder_channels'.*list\[int\].*got \[8, 8.5\]",
        ),
        (
            "preset: sdd_shortterm}",
            "preset: sdd_shortterm, overrides: {use_ttst: 'yes'}}",
            r"'model.overrides.use_ttst'.*true or false",
        ),
        (
            "mosa: {learning_rate: 3.0e-3, r: 3}",
            "mosa: {learning_rate: 3.0e-3, r: 2.5}",
            r"'adapt.methods.mosa.r'.*int",
        ),
        (
            "mosa: {learning_rate: 3.0e-3, r: 3}",
            "mosa: {learning_rate: 3.0e-3, r: 3, mosa_dropout: .nan}",
            r"'adapt.methods.mosa.mosa_dropout'.*finite",
        ),
        (
            "mosa: {learning_rate: 3.0e-3, r: 3}",
            "mosa: {learning_rate: 3.0e-3, r: 3, mosa_alpha: high}",
            r"'adapt.methods.mosa.mosa_alpha'.*'high'",
        ),
        ("mode: crop", "mode: crop, source: {min_speed: .inf}", r"'data.source.min_speed'.*finite"),
        ("mode: crop", "mode: crop, target_test: many", r"'data.target_test'.*number"),
        ("evaluation: {num_samples: 20}", "evaluation: {num_samples: 20, max_test_windows: 2.5}", r"max_test_windows"),
    ],
)
def test_bad_value_is_rejected_at_load_time_naming_the_field(tmp_path, old, new, field):
    assert old in BASE
    path = tmp_path / "exp.yaml"
    path.write_text(BASE.replace(old, new))
    with pytest.raises(ConfigError, match=field) as error:
        load_experiment_config(path)
    assert str(path) in str(error.value)


def test_the_base_config_itself_loads(tmp_path):
    path = tmp_path / "exp.yaml"
    path.write_text(BASE)
    config = load_experiment_config(path)
    assert config.adapt.seeds == (1, 2) and config.pretrain.learning_rate == 1e-3


@pytest.mark.parametrize("text", ["", "\n\n", "# only a comment\n"])
def test_an_empty_file_is_refused_saying_so(tmp_path, text):
    """Issue 27, item 7: an empty YAML is not an experiment of all defaults."""
    path = tmp_path / "empty.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=rf"{path}: the file is empty"):
        load_experiment_config(path)


def test_a_generated_synthetic_world_is_said_in_one_line(tiny_experiment, tmp_path, capfd):
    """Issue 27, item 7: ``dataset: synthetic`` over a (mistyped) root without a world generates one, and says so."""
    from peft_motion.training.datasets.windows import ensure_synthetic_world

    config = load_experiment_config(tiny_experiment)
    config.data.root = str(tmp_path / "wrold")
    ensure_synthetic_world(config)
    lines = [line for line in capfd.readouterr().err.splitlines() if "generated" in line]
    assert lines == [
        f"peft-motion: data.root {tmp_path / 'wrold'} held no synthetic world: generated a new one there ('demo', seed 0)"
    ]
    ensure_synthetic_world(config)  # already there: silent
    assert "generated" not in capfd.readouterr().err


def test_an_unknown_synthetic_world_is_refused_naming_the_worlds(tiny_experiment):
    with pytest.raises(ConfigError, match=r"data.synthetic_world.*expected one of \['demo', 'shared_street'\]"):
        load_experiment_config(tiny_experiment, {"data": {"synthetic_world": "atlantis"}})


def test_a_world_other_than_the_named_one_is_refused(tiny_experiment):
    """The tiny world is not the demo world: naming ``demo`` over it must not silently use it."""
    from peft_motion.training.datasets.windows import ensure_synthetic_world

    config = load_experiment_config(tiny_experiment)
    ensure_synthetic_world(config)  # unnamed: the world there is used as it is
    config = load_experiment_config(tiny_experiment, {"data": {"synthetic_world": "demo"}})
    with pytest.raises(ConfigError, match=r"holds another synthetic world than 'demo' with seed 0"):
        ensure_synthetic_world(config)
