"""Helpers shared by the protocol tests: write a tiny experiment YAML from a template, load it with its data."""

from pathlib import Path

from peft_motion.training.benchmark.experiment import model_config
from peft_motion.training.datasets.windows import build_experiment_data
from peft_motion.training.schema.config import load_experiment_config


def write_config(template: str, tmp_path: Path, root, name: str, **replacements: str) -> Path:
    """``template`` formatted with ``out``/``root``, each ``old=new`` replacement applied (and required to match)."""
    text = template.format(out=tmp_path / "out", root=root)
    for old, new in replacements.items():
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    return path


def load_with_data(path):
    """(config, data) of an experiment YAML."""
    config = load_experiment_config(path)
    return config, build_experiment_data(config, model_config(config))
