"""Plots of forecasts on their scene: observed past, ground-truth future and the K predicted futures.

Matplotlib is imported only when a plot is made, and only its object API (``matplotlib.figure.Figure``),
so nothing here opens a window or touches the global pyplot state; functions return the Figure/Axes
and ``save_figure`` writes the PNG atomically.
"""

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch


__all__ = [
    "goal_probability_map",
    "plot_before_after",
    "plot_forecast",
    "plot_goal_change",
    "plot_learning_curve",
    "plot_learning_curves",
    "save_figure",
]


def _numpy(value) -> np.ndarray:
    return value.detach().cpu().numpy() if isinstance(value, torch.Tensor) else np.asarray(value)


def _scene_image(scene) -> np.ndarray:
    """(C, H, W) semantic map -> (H, W) class index; (H, W, 3) images pass through."""
    scene = _numpy(scene)
    if scene.ndim == 3 and scene.shape[-1] not in (3, 4):
        return scene.argmax(axis=0)
    return scene


FORECAST_COLOURS = {"predictions": "tab:orange", "observed": "tab:blue", "truth": "tab:green"}


def plot_forecast(ax, scene, observed, future, predictions, title: str | None = None, colours: dict | None = None):
    """Draw one agent on ``ax``: scene (``None``: already drawn), observed (T_obs, 2), future (T, 2), predictions
    (K, T, 2), all (x, y); ``colours`` overrides :data:`FORECAST_COLOURS`."""
    colours = {**FORECAST_COLOURS, **(colours or {})}
    if scene is not None:
        image = _scene_image(scene)
        ax.imshow(image, cmap="tab10" if image.ndim == 2 else None, interpolation="nearest", alpha=0.6)
    observed, future, predictions = _numpy(observed), _numpy(future), _numpy(predictions)
    for k, trajectory in enumerate(predictions):
        path = np.concatenate([observed[-1:], trajectory])
        label = "predictions" if k == 0 else None
        ax.plot(path[:, 0], path[:, 1], color=colours["predictions"], lw=0.8, alpha=0.6, label=label)
    ax.plot(observed[:, 0], observed[:, 1], "o-", color=colours["observed"], ms=2, lw=1.5, label="observed")
    truth = np.concatenate([observed[-1:], future])
    ax.plot(truth[:, 0], truth[:, 1], "o-", color=colours["truth"], ms=2, lw=1.5, label="ground truth")
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=8)
    return ax


def plot_before_after(samples: Sequence[dict], titles: tuple[str, str] = ("pretrained", "adapted")):
    """One row per sample, columns before/after adaptation.

    Args:
        samples: dicts with ``scene``, ``observed``, ``future``, ``before`` and ``after`` (K, T, 2) predictions,
            optionally ``label`` (shown in the titles: the scene and window) and ``before_fde`` / ``after_fde``
            (each column's top-K FDE of the window, original px, shown in its title).
        titles: column titles.

    Returns:
        ``matplotlib.figure.Figure``.
    """
    from matplotlib.figure import Figure

    if not samples:
        raise ValueError("plot_before_after: need at least one sample")
    figure = Figure(figsize=(6, 3 * len(samples)), dpi=100)
    axes = figure.subplots(len(samples), 2, squeeze=False)
    for row, sample in enumerate(samples):
        for column, key in enumerate(("before", "after")):
            label = f" — {sample['label']}" if sample.get("label") else ""
            fde = f", FDE {sample[f'{key}_fde']:.1f} px" if sample.get(f"{key}_fde") is not None else ""
            plot_forecast(
                axes[row, column],
                sample["scene"],
                sample["observed"],
                sample["future"],
                sample[key],
                title=f"{titles[column]}{label}{fde}",
            )
    axes[0, 0].legend(loc="lower left", fontsize=6)
    figure.tight_layout()
    return figure


def goal_probability_map(goal_logits, temperature: float = 1.0) -> torch.Tensor:
    """The goal distribution the sampler draws from: ``sigmoid(logits / temperature)`` of the last predicted step,
    normalised to sum to 1 over the map. ``(B, T, H, W)`` logits -> ``(B, H, W)``."""
    logits = torch.as_tensor(goal_logits).float()
    if logits.ndim != 4:
        raise ValueError(f"goal_probability_map: expected (B, T, H, W) goal logits, got shape {tuple(logits.shape)}")
    probabilities = torch.sigmoid(logits[:, -1] / temperature)
    return probabilities / probabilities.sum(dim=(-2, -1), keepdim=True).clamp_min(1e-12)


# Red and blue mean more and less goal probability there: the tracks take colours that are neither.
_CHANGE_COLOURS = {"predictions": "gold", "observed": "black", "truth": "limegreen"}


def plot_goal_change(samples: Sequence[dict], title: str = "adapted − pretrained goal probability"):
    """The paper's goal-heatmap difference: per sample, the adapted minus the pretrained goal probability over the
    scene (red: more likely after adaptation, blue: less), with the observed track (black), the truth (green) and the
    adapted predictions (gold).

    Args:
        samples: dicts with ``scene``, ``observed``, ``future``, ``predictions`` (K, T, 2, the adapted model's),
            ``before`` and ``after`` goal probability maps (H, W) (see :func:`goal_probability_map`), optionally
            ``label``.

    Returns:
        ``matplotlib.figure.Figure`` (one panel per sample, a shared colour bar).
    """
    from matplotlib.figure import Figure

    if not samples:
        raise ValueError("plot_goal_change: need at least one sample")
    figure = Figure(figsize=(3.2 * len(samples) + 0.8, 3.6), dpi=100)
    axes = figure.subplots(1, len(samples), squeeze=False)[0]
    image = None
    for ax, sample in zip(axes, samples, strict=True):
        difference = _numpy(sample["after"]) - _numpy(sample["before"])
        limit = float(np.abs(difference).max()) or 1e-12
        ax.imshow(_scene_image(sample["scene"]), cmap="gray", interpolation="nearest", alpha=0.35)
        image = ax.imshow(difference / limit, cmap="RdBu_r", vmin=-1, vmax=1, alpha=0.75, interpolation="nearest")
        plot_forecast(ax, None, sample["observed"], sample["future"], sample["predictions"], colours=_CHANGE_COLOURS)
        height, width = difference.shape
        ax.set_xlim(-0.5, width - 0.5)
        ax.set_ylim(height - 0.5, -0.5)
        ax.set_title(f"{sample.get('label', '')} (|max| {limit:.1e})", fontsize=7)
    axes[0].legend(loc="lower left", fontsize=6)
    figure.colorbar(image, ax=list(axes), fraction=0.03, label="difference / its max (red: more, blue: less)")
    figure.suptitle(title, fontsize=9)
    return figure


def plot_learning_curve(points: Sequence[dict], prefix: str = "eval_min_"):
    """Validation ADE and FDE (``<prefix>ade_K`` / ``<prefix>fde_K`` of each point) against the optimiser step."""
    from matplotlib.figure import Figure

    figure = Figure(figsize=(6, 3.5), dpi=100)
    ax = figure.add_subplot()
    steps = [point["step"] for point in points]
    names = sorted({key for point in points for key in point if key.startswith(prefix) and "joint" not in key})
    for name in names:
        ax.plot(steps, [point.get(name, np.nan) for point in points], marker="o", label=name.removeprefix("eval_"))
    ax.set_xlabel("optimiser step")
    ax.set_ylabel("validation error (original px)")
    ax.grid(alpha=0.3)
    if names:
        ax.legend(fontsize=8)
    figure.tight_layout()
    return figure


def plot_learning_curves(curves: Sequence[Sequence[dict]], metric: str, selected: Sequence = (), title: str = ""):
    """Several runs' learning curves (one list of :class:`~peft_motion.training.trainer.LearningCurve` points per
    seed) on one axis against the epoch: the validation ``metric`` (e.g. ``eval_min_fde_20``) as the mean over the
    runs that reached each epoch with a band of ± one std, each run thin behind it; the mean training ``loss`` on a
    second axis, with the mean validation ``eval_loss`` (dotted) where the curves carry it; the ``selected`` epochs
    (one per run, None for the last) marked on the mean curve. Epoch 0 is the base before any step."""
    from matplotlib.figure import Figure

    figure = Figure(figsize=(6.5, 3.8), dpi=100)
    ax = figure.add_subplot()
    by_epoch, losses, val_losses = {}, {}, {}
    for points in curves:
        xs = [float(p["epoch"]) for p in points if metric in p]
        ax.plot(xs, [p[metric] for p in points if metric in p], color="tab:blue", alpha=0.25, linewidth=0.8)
        for p in points:
            if metric in p:
                by_epoch.setdefault(round(float(p["epoch"]), 6), []).append(float(p[metric]))
            if "loss" in p:
                losses.setdefault(round(float(p["epoch"]), 6), []).append(float(p["loss"]))
            if "eval_loss" in p:
                val_losses.setdefault(round(float(p["epoch"]), 6), []).append(float(p["eval_loss"]))
    epochs = sorted(by_epoch)
    mean = np.array([np.mean(by_epoch[e]) for e in epochs])
    std = np.array([np.std(by_epoch[e]) for e in epochs])
    ax.plot(epochs, mean, color="tab:blue", linewidth=2, label=f"validation {metric.removeprefix('eval_')}")
    ax.fill_between(epochs, mean - std, mean + std, color="tab:blue", alpha=0.15, linewidth=0)
    marks = [round(float(e), 6) for e in selected if e is not None and round(float(e), 6) in by_epoch]
    ax.plot(marks, [np.mean(by_epoch[e]) for e in marks], "v", color="tab:red", label="selected epochs", zorder=5)
    ax.set_xlabel("epoch (0: the base before any step)")
    ax.set_ylabel("validation error (original px)")
    ax.grid(alpha=0.3)
    if losses or val_losses:
        loss_ax = ax.twinx()
        for values, style, name in ((losses, "--", "training loss"), (val_losses, ":", "validation loss")):
            if not values:
                continue
            loss_epochs = sorted(values)
            loss_ax.plot(
                loss_epochs, [np.mean(values[e]) for e in loss_epochs], color="tab:gray", linestyle=style, label=name
            )
        loss_ax.set_ylabel("loss (mean over runs)", color="tab:gray")
        loss_ax.ticklabel_format(axis="y", useOffset=False)
        if val_losses:
            loss_ax.legend(fontsize=8, loc="upper center")
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title(title or f"{len(curves)} runs", fontsize=10)
    figure.tight_layout()
    return figure


def save_figure(figure, path: str | os.PathLike) -> Path:
    """Write ``figure`` as PNG at ``path`` atomically (:func:`peft_motion.data.cache.atomic_write`)."""
    from peft_motion.data.cache import atomic_write

    return atomic_write(path, lambda handle: figure.savefig(handle, format="png"))
