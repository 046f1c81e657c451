"""Forecasts that need no training, the floor every table is read against.

``constant_velocity`` extrapolates the last observed step (one guess, ``num_samples=1``), or fans ``num_samples``
guesses over headings within ``±angle_spread`` degrees of it and speeds within ``±speed_spread`` of it (a
deterministic grid: the K-guess convention of the top-K tables). ``constant_velocity_errors`` scores it on windows
in original pixels with the same metric functions as the models.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from .metrics import topk_displacement_errors


__all__ = ["CV_FAN", "constant_velocity", "constant_velocity_baselines", "constant_velocity_errors"]

CV_FAN = {"angle_spread": 30.0, "speed_spread": 0.5}
"""The spread of the K-guess constant velocity in the tables: headings within ±30°, speeds within ±50 %."""


def constant_velocity(
    observed, pred_len: int, num_samples: int = 1, angle_spread: float = 0.0, speed_spread: float = 0.0
) -> torch.Tensor:
    """``observed (B, T_obs, 2)`` → ``(B, K, pred_len, 2)``: the last step's velocity, repeated.

    With ``num_samples > 1`` the K guesses are the velocity rotated by angles on an even grid over
    ``[-angle_spread, angle_spread]`` degrees, crossed with speed factors over ``[1 - speed_spread, 1 + speed_spread]``
    (odd counts, as square a grid as K allows, the K guesses nearest the centre; the plain guess is one of them).
    """
    observed = torch.as_tensor(observed, dtype=torch.float32)
    if observed.ndim != 3 or observed.shape[-1] != 2 or observed.shape[1] < 2:
        raise ValueError(f"constant_velocity: observed must be (B, T_obs >= 2, 2), got {tuple(observed.shape)}")
    if num_samples < 1 or pred_len < 1:
        raise ValueError(f"constant_velocity: num_samples and pred_len must be >= 1, got {num_samples}, {pred_len}")
    last, velocity = observed[:, -1], observed[:, -1] - observed[:, -2]
    speeds = max(1, round(math.sqrt(num_samples))) if speed_spread else 1
    speeds -= 1 - speeds % 2  # odd counts: the grids hold the unrotated, unscaled guess
    angles = math.ceil(num_samples / speeds)
    angles += 1 - angles % 2
    grid = [(a, s) for s in _symmetric(speed_spread, speeds) for a in _symmetric(math.radians(angle_spread), angles)]
    grid = sorted(grid, key=lambda pair: (abs(pair[0]) + abs(pair[1]), pair))[:num_samples]
    angle = torch.tensor([a for a, _ in grid])
    factor = torch.tensor([1.0 + s for _, s in grid])
    cos, sin = torch.cos(angle), torch.sin(angle)
    vx, vy = velocity[:, None, 0], velocity[:, None, 1]
    rotated = torch.stack([cos * vx - sin * vy, sin * vx + cos * vy], dim=-1) * factor[:, None]  # (B, K, 2)
    steps = torch.arange(1, pred_len + 1, dtype=torch.float32)
    return last[:, None, None] + rotated[:, :, None] * steps[None, None, :, None]


def _symmetric(spread: float, count: int) -> list[float]:
    return [0.0] if count == 1 or not spread else np.linspace(-spread, spread, count).tolist()


def constant_velocity_errors(windows, indices=None, num_samples: int = 1, **spread) -> dict[str, float]:
    """Mean top-K errors (``min_ade_K``, ``min_fde_K``, original pixels) of :func:`constant_velocity` on ``windows``."""
    xy = windows.xy if indices is None else windows.xy[np.asarray(indices)]
    xy = torch.from_numpy(np.asarray(xy, dtype=np.float32))
    obs_len = windows.obs_len
    future = xy[:, obs_len:]
    forecast = constant_velocity(xy[:, :obs_len], future.shape[1], num_samples, **spread)
    errors = topk_displacement_errors(forecast, forecast[:, :, -1], future)
    return {name: float(value.double().mean()) for name, value in errors.items()}


def constant_velocity_baselines(windows, indices, num_samples: int) -> dict[str, dict[str, float]]:
    """The two reference rows of the tables on ``windows[indices]``: ``constant_velocity`` (one guess) and
    ``constant_velocity_fan_K`` (``num_samples`` guesses spread by :data:`CV_FAN`), each as its
    :func:`constant_velocity_errors`."""
    return {
        "constant_velocity": constant_velocity_errors(windows, indices),
        f"constant_velocity_fan_{num_samples}": constant_velocity_errors(windows, indices, num_samples, **CV_FAN),
    }
