"""Fixtures of the training tests: the tiny experiment (``tests/conftest.py``) with its data built."""

import pytest


@pytest.fixture
def tiny_setup(tiny_experiment, monkeypatch):
    """(config, data) of the tiny experiment, windows cached under the test's folder."""
    from peft_motion.training.benchmark.experiment import model_config
    from peft_motion.training.datasets.windows import build_experiment_data
    from peft_motion.training.schema.config import load_experiment_config

    monkeypatch.setenv("PEFT_MOTION_CACHE", str(tiny_experiment.parent / "cache"))
    config = load_experiment_config(tiny_experiment)
    return config, build_experiment_data(config, model_config(config))
