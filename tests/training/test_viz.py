"""Plots: figures are returned (no pyplot state), PNGs written atomically, plot_adaptation on real runs."""

import numpy as np
import pytest
import torch

from peft_motion.viz import goal_probability_map, plot_before_after, plot_goal_change, save_figure


_plain = plot_before_after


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


def _red_and_blue_pixels(path) -> tuple[int, int]:
    from PIL import Image

    rgb = np.asarray(Image.open(path).convert("RGB")).astype(int)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    return int(((r > g + 60) & (r > b + 40)).sum()), int(((b > r + 60) & (b > g + 10)).sum())


def test_goal_probability_map_is_the_normalised_sigmoid_of_the_last_step():
    logits = torch.randn(2, 3, 8, 8)
    probabilities = goal_probability_map(logits, temperature=2.0)
    assert probabilities.shape == (2, 8, 8)
    assert torch.allclose(probabilities.sum(dim=(-2, -1)), torch.ones(2))
    expected = torch.sigmoid(logits[:, -1] / 2)
    assert torch.allclose(probabilities, expected / expected.sum(dim=(-2, -1), keepdim=True))
    with pytest.raises(ValueError, match=r"\(B, T, H, W\)"):
        goal_probability_map(torch.zeros(8, 8))


def test_goal_change_figure_is_red_where_the_goal_gained_and_blue_where_it_lost(tmp_path):
    before, after = torch.zeros(32, 32), torch.zeros(32, 32)
    before[4:12, 4:12], after[20:28, 20:28] = 1 / 64, 1 / 64
    sample = {**_sample(0), "predictions": torch.rand(5, 12, 2) * 31, "before": before, "after": after}
    figure = plot_goal_change([sample, sample])
    assert len(figure.axes) == 3  # two panels and the colour bar
    red, blue = _red_and_blue_pixels(save_figure(figure, tmp_path / "change.png"))
    unchanged = {**sample, "after": before}
    same_red, same_blue = _red_and_blue_pixels(save_figure(plot_goal_change([unchanged] * 2), tmp_path / "same.png"))
    assert red - same_red > 2000 and blue - same_blue > 2000  # both have the colour bar; only one has the change


def test_plot_adaptation_draws_predictions_and_the_goal_heatmap_difference(tiny_setup, tmp_path, monkeypatch):
    from PIL import Image

    from peft_motion import viz
    from peft_motion.training.benchmark.experiment import adapt, pretrain
    from peft_motion.training.benchmark.protocol import plot_adaptation

    config, data = tiny_setup
    pretrain(config, data)
    result = adapt(config, data, config.method("full"), 4, 1, tmp_path / "run")
    figures = []
    monkeypatch.setattr(viz, "plot_before_after", lambda *a, **k: figures.append(_plain(*a, **k)) or figures[-1])
    before_after, change = plot_adaptation(config, data, result.model_dir, tmp_path / "full.png", label="full")
    titles = [ax.get_title() for ax in figures[0].axes]
    window = int(data.target_test.indices[0])
    # each panel names its scene and window, and its own top-K FDE (the tables' convention, original px)
    assert titles[0].startswith(f"pretrained — {data.windows.scene_id[window]} #{window}, FDE ")
    assert titles[1].startswith(f"full — {data.windows.scene_id[window]} #{window}, FDE ") and titles[1].endswith(
        " px"
    )
    assert before_after.name == "full.png" and change.name == "full_goal_change.png"
    pixels = np.asarray(Image.open(change).convert("L"))
    assert pixels.std() > 10  # a picture, not a blank canvas
    red, blue = _red_and_blue_pixels(change)
    assert red > 2000 and blue > 2000  # the colour bar alone has ~1,000 of each
