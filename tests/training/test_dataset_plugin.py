"""A dataset plugged in from outside the package: a toy corridor world registered by this test module (its reader
is this module), benchmarked end to end, with no file of ``peft_motion`` touched. The proof that ``training/``
asks the dataset registry and never names a dataset."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from PIL import Image

from peft_motion.cli import main
from peft_motion.data.sdd import Windows
from peft_motion.training.benchmark.results import ResultsLog
from peft_motion.training.datasets.windows import WindowReader, register_window_dataset
from peft_motion.training.schema.config import ConfigError, load_experiment_config
from peft_motion.training.schema.registry import DATASETS


SHORT_TERM = {"step": 1, "window": 20, "stride": 20, "obs_len": 8}
"""The toy's only horizon: 8 observed + 12 future positions, one frame apart."""
SCENES = ("corridor_0", "corridor_1")
SPEEDS = {"Walker": 2.0, "Runner": 6.0}  # px per frame: the runners are the target style
SIZE = 320


def load_windows(root, step: int, window: int, stride: int) -> Windows:
    """Agents walking straight along a corridor, one window each: walkers slow, runners fast, every 8 px of height."""
    rows = [(scene, label, y) for scene in SCENES for label in SPEEDS for y in np.arange(40.0, SIZE - 40.0, 8.0)]
    steps = np.arange(window, dtype=np.float32)
    xy = np.stack(
        [np.stack([20.0 + SPEEDS[label] * step * steps, np.full(window, y)], axis=-1) for _, label, y in rows]
    ).astype(np.float32)
    return Windows(
        scene_id=np.array([scene for scene, _, _ in rows]),
        label=np.array([label for _, label, _ in rows]),
        track_id=np.arange(len(rows), dtype=np.int64),
        frames=np.tile(np.arange(window, dtype=np.int64) * step, (len(rows), 1)),
        xy=xy,
        avg_speed=np.array([SPEEDS[label] for _, label, _ in rows], dtype=np.float32),
        obs_len=SHORT_TERM["obs_len"],
        step=step,
    )


def _root(config):
    root = config.data_root
    if not root.is_dir():
        raise ConfigError(f"{config.path}: field 'data.root': no toy corridor world at {root}")
    return root


def _mask(config, root, scene_id: str, kind: str):
    return root / f"{scene_id}_mask.png"


TOY = register_window_dataset(
    "toy_corridor", WindowReader(__name__, _root, _mask), "the toy corridor", environment_root=False
)


@pytest.fixture
def toy_experiment(tiny_experiment, tiny_world, tmp_path):
    root = tmp_path / "corridor"
    root.mkdir()
    mask = np.zeros((SIZE, SIZE), dtype=np.uint8)
    mask[32 : SIZE - 32] = 2  # the corridor's floor, one semantic class
    for scene in SCENES:
        Image.fromarray(mask).save(root / f"{scene}_mask.png")
    text = tiny_experiment.read_text()  # the tiny experiment of tests/conftest.py, on the toy's data
    for old, new in {
        str(tiny_world): str(root),
        "dataset: synthetic": "dataset: toy_corridor",
        "labels: [Pedestrian]": "labels: [Walker]",
        "labels: [Biker]": "labels: [Runner]",
        "    full: {learning_rate: 5.0e-5}\n": "",
        "  epochs: 2\n": "  epochs: 1\n",
        "plot_scenes: 2": "plot_scenes: 1",
    }.items():
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / "toy.yaml"
    path.write_text(text)
    return path


def test_the_toy_dataset_is_registered_from_outside_the_package():
    assert DATASETS["toy_corridor"] is TOY
    assert TOY.task == "heatmap" and WindowReader(__name__, _root, _mask).reader is sys.modules[__name__]


def test_a_benchmark_runs_on_the_plugged_in_dataset(toy_experiment, capsys):
    assert main(["benchmark", str(toy_experiment)]) == 0
    config = load_experiment_config(toy_experiment)
    records = ResultsLog(config.output_dir / "results.jsonl").load()
    assert sorted(records) == ["base_own_domain/n0/seed1", "generalization/n0/seed1", "mosa/n4/seed1"]
    assert len(records["mosa/n4/seed1"]["per_window"]["ids"]) == 8
    windows = load_windows(None, **{k: SHORT_TERM[k] for k in ("step", "window", "stride")})
    assert set(windows.label[records["mosa/n4/seed1"]["per_window"]["ids"]]) == {"Runner"}
    table = (config.output_dir / "table.md").read_text()
    assert "original pixels" in table and "mosa" in table
    assert list(config.output_dir.glob("plots/mosa_n4*.png"))  # a heatmap-task dataset gets forecast plots


def test_a_selection_key_the_toy_does_not_have_is_refused(toy_experiment):
    from peft_motion.training.benchmark.experiment import model_config
    from peft_motion.training.datasets.windows import build_experiment_data

    path = toy_experiment.with_name("recordings.yaml")
    path.write_text(toy_experiment.read_text().replace("{labels: [Runner]}", "{labels: [Runner], recordings: ['00']}"))
    config = load_experiment_config(path)
    with pytest.raises(ConfigError, match=r"data.target.*unknown keys \['recordings'\] for toy_corridor"):
        build_experiment_data(config, model_config(config))
