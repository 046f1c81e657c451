"""Plots: figures are returned (no pyplot state), PNGs written atomically, plot_adaptation on real runs."""

import numpy as np
import pytest
import torch

from peft_motion.viz import plot_before_after, save_figure


def _sample(seed):
    rng = np.random.default_rng(seed)
    return {
        "scene": torch.from_numpy(rng.random((6, 32, 32)).astype(np.float32)),
        "observed": rng.random((8, 2)) * 31,
        "future": rng.random((12, 2)) * 31,
        "before": rng.random((5, 12, 2)) * 31,
        "after": torch.rand(5, 12, 2) * 31,
        "label": f"window {seed}",
    }


def test_before_after_figure_has_one_row_per_sample_and_k_lines_per_panel(tmp_path):
    figure = plot_before_after([_sample(0), _sample(1)])
    axes = figure.axes
    assert len(axes) == 4
    assert len(axes[1].lines) == 5 + 2  # K predictions, observed, ground truth
    path = save_figure(figure, tmp_path / "plots" / "f.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in path.parent.iterdir()] == ["f.png"]


def test_plot_needs_samples():
    with pytest.raises(ValueError, match="at least one sample"):
        plot_before_after([])


def test_plot_adaptation_draws_pretrained_and_adapted_predictions(tiny_setup, tmp_path):
    from peft_motion.training.experiment import adapt, pretrain
    from peft_motion.training.protocol import plot_adaptation

    config, data = tiny_setup
    pretrain(config, data)
    result = adapt(config, data, config.method("mosa"), 4, 1, tmp_path / "run")
    png = plot_adaptation(config, data, result.model_dir, tmp_path / "mosa.png", label="mosa")
    assert png.stat().st_size > 1000
