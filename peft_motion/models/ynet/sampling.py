"""The one sampler of Y-Net's inference: softargmax, multinomial goal and waypoint sampling, TTST and CWS.

Conventions are the authors' (``utils/image_utils.py::sampling``, ``utils/softargmax.py``, ``utils/kmeans.py``,
``test.py``): positions are ``(x, y)`` with ``x = index % W`` and ``y = index // W``; every function is batched
over agents (no Python loop per agent or per pixel) and draws its randomness from an optional ``torch.Generator``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import Tensor


if TYPE_CHECKING:
    from .configuration_ynet import YNetConfig

_SOFTARGMAX_EPS = 1e-6
_CWS_SAMPLE_REL_THRESHOLD = 0.05


def _pixel_grid(height: int, width: int, like: Tensor) -> tuple[Tensor, Tensor]:
    xs = torch.arange(width, device=like.device, dtype=like.dtype)
    ys = torch.arange(height, device=like.device, dtype=like.dtype)
    return xs, ys


def expected_position(probabilities: Tensor) -> Tensor:
    """Expectation of the pixel coordinates under maps ``(..., H, W)`` that are already distributions -> ``(..., 2)``."""
    xs, ys = _pixel_grid(*probabilities.shape[-2:], probabilities)
    x = (probabilities.sum(-2) * xs).sum(-1)
    y = (probabilities.sum(-1) * ys).sum(-1)
    return torch.stack([x, y], dim=-1)


def softargmax(logits: Tensor) -> Tensor:
    """Spatial soft-argmax (kornia-style, as the authors'): softmax over H*W with the max subtracted and ``+1e-6`` in
    the denominator, then the expected pixel coordinates. ``(..., H, W)`` -> float32 ``(..., 2)`` in ``(x, y)`` order.

    Computed in float32 whatever the input dtype or memory layout, in one converting copy and in place after it:
    the expectation divides the coordinate-weighted sums of ``exp`` by its total (the same quantity as normalising
    each map first), so no other map-sized tensor is written."""
    height, width = logits.shape[-2:]
    weights = logits.to(torch.float32, memory_format=torch.contiguous_format, copy=True).view(-1, height, width)
    flat = weights.view(-1, height * width)
    flat.sub_(flat.max(dim=-1, keepdim=True).values).exp_()
    total = flat.sum(dim=-1, keepdim=True) + _SOFTARGMAX_EPS
    return (expected_position(weights) / total).view(*logits.shape[:-2], 2)


def sample_positions(
    probabilities: Tensor,
    num_samples: int,
    *,
    replacement: bool = False,
    rel_threshold: float | None = None,
    generator: torch.Generator | None = None,
) -> Tensor:
    """Multinomial samples of pixel positions from unnormalised maps ``(..., H, W)`` -> ``(..., num_samples, 2)``.

    With ``rel_threshold``, pixels below ``rel_threshold * max`` of their map are zeroed first (TTST, CWS).
    """
    height, width = probabilities.shape[-2:]
    flat = probabilities.reshape(-1, height * width)
    if rel_threshold is not None:
        flat = flat * (flat >= flat.max(dim=-1, keepdim=True).values * rel_threshold)
    index = torch.multinomial(flat, num_samples, replacement=replacement, generator=generator)
    xy = torch.stack([index % width, torch.div(index, width, rounding_mode="floor")], dim=-1)
    return xy.to(probabilities.dtype).view(*probabilities.shape[:-2], num_samples, 2)


def kmeans(
    points: Tensor,
    num_clusters: int,
    *,
    tol: float = 1e-3,
    iter_limit: int = 1000,
    generator: torch.Generator | None = None,
) -> Tensor:
    """Batched euclidean k-means (the authors' ``kmeans_pytorch`` variant): ``points (B, N, D)`` -> centres ``(B, k, D)``.

    Centres start at ``k`` distinct random points; an empty cluster is re-seeded with a random point; a batch row
    stops updating once its summed centre shift squared is below ``tol`` (or after ``iter_limit`` iterations).
    """
    batch, num_points, _ = points.shape
    if num_clusters > num_points:
        raise ValueError(f"kmeans: num_clusters={num_clusters} exceeds the {num_points} points")
    points = points.float()
    start = torch.rand(batch, num_points, generator=generator, device=points.device).argsort(dim=-1)[:, :num_clusters]
    centres = torch.gather(points, 1, start[..., None].expand(-1, -1, points.shape[-1]))
    active = torch.ones(batch, dtype=torch.bool, device=points.device)
    for _ in range(iter_limit):
        assignment = torch.cdist(points, centres).argmin(dim=-1)  # (B, N)
        one_hot = torch.nn.functional.one_hot(assignment, num_clusters).to(points.dtype)  # (B, N, k)
        counts = one_hot.sum(dim=1)  # (B, k)
        means = one_hot.transpose(1, 2) @ points / counts.clamp_min(1)[..., None]
        reseed_index = torch.randint(num_points, (batch, num_clusters), generator=generator, device=points.device)
        reseed = torch.gather(points, 1, reseed_index[..., None].expand(-1, -1, points.shape[-1]))
        new_centres = torch.where((counts > 0)[..., None], means, reseed)
        new_centres = torch.where(active[:, None, None], new_centres, centres)
        shift = (new_centres - centres).norm(dim=-1).sum(dim=-1)
        centres = new_centres
        active = active & (shift**2 >= tol)
        if not active.any():
            break
    return centres


def ttst_goals(
    goal_logits: Tensor,
    goal_probabilities: Tensor,
    num_goals: int,
    *,
    rel_threshold: float,
    num_samples: int = 10000,
    tol: float = 1e-3,
    iter_limit: int = 1000,
    generator: torch.Generator | None = None,
) -> Tensor:
    """Y-Net's test-time sampling trick: the softargmax of the goal logits followed by ``num_goals - 1`` k-means
    centres of ``num_samples`` thresholded samples (with replacement). ``(B, H, W)`` maps -> ``(B, num_goals, 2)``."""
    samples = sample_positions(
        goal_probabilities, num_samples, replacement=True, rel_threshold=rel_threshold, generator=generator
    )
    centres = kmeans(samples, num_goals - 1, tol=tol, iter_limit=iter_limit, generator=generator)
    return torch.cat([softargmax(goal_logits)[:, None], centres.to(goal_logits.dtype)], dim=1)


def cws_gaussian(
    mean: Tensor, direction: Tensor, sigma_factor: Tensor, ratio: float, rot: bool, height: int, width: int
) -> Tensor:
    """The authors' CWS kernel: anisotropic Gaussians ``(..., H, W)`` summing to 1, centred at ``mean (..., 2)``, with
    stds ``s / ratio`` and ``s`` (``s = (|direction| + 5) / sigma_factor``) rotated by ``atan2(d_x, d_y)``."""
    # the authors' grid is linspace(0, H, H) / linspace(0, W, W), not arange: kept for identical kernels
    dy = torch.linspace(0, height, height, device=mean.device, dtype=mean.dtype) - mean[..., 1:2]  # (..., H)
    dx = torch.linspace(0, width, width, device=mean.device, dtype=mean.dtype) - mean[..., 0:1]  # (..., W)
    angle = torch.atan2(direction[..., 0], direction[..., 1])
    cos, sin = torch.cos(angle), torch.sin(angle)
    rotation = torch.stack([torch.stack([cos, sin], -1), torch.stack([-sin, cos], -1)], -2)  # (..., 2, 2)
    if rot:
        quarter = torch.tensor([[0.0, -1.0], [1.0, 0.0]], device=mean.device, dtype=mean.dtype)
        rotation = quarter @ rotation
    spread = (direction.norm(dim=-1) + 5) / sigma_factor
    variances = torch.stack([spread / ratio, spread], dim=-1) ** 2
    covariance = rotation @ torch.diag_embed(variances) @ rotation.transpose(-1, -2)
    precision = torch.linalg.inv(covariance)
    a, b = precision[..., 0, 0, None, None], precision[..., 0, 1, None, None] + precision[..., 1, 0, None, None]
    d = precision[..., 1, 1, None, None]
    x, y = dx[..., None, :], dy[..., :, None]
    kernel = torch.exp(-0.5 * (a * x**2 + b * x * y + d * y**2))
    return kernel / kernel.sum(dim=(-2, -1), keepdim=True)


def cws_waypoints(
    goals: Tensor,
    last_observed: Tensor,
    waypoint_probabilities: Tensor,
    num_goals: int,
    *,
    sigma_factor: float,
    ratio: float,
    rot: bool,
    generator: torch.Generator | None = None,
) -> Tensor:
    """Y-Net's conditional waypoint sampling, backwards from each goal.

    Args:
        goals: (B, K, 2) goal samples, K = num_goals * K_a, ordered ``k = trajectory_index * num_goals + goal``.
        last_observed: (B, 2) last observed position.
        waypoint_probabilities: (B, n_wp - 1, H, W) sigmoid maps of the intermediate waypoints.

    Returns:
        (B, K, n_wp, 2): the intermediate waypoints followed by the goal. The first trajectory per goal takes the
        expectation of the conditioned map, the others a sample (pixels below 5% of the max dropped).
    """
    _batch, num_samples, _ = goals.shape
    height, width = waypoint_probabilities.shape[-2:]
    trajectory_index = torch.arange(num_samples, device=goals.device) // num_goals
    first = (trajectory_index == 0)[None, :, None]
    factor = (sigma_factor - trajectory_index).to(goals.dtype)[None, :]  # (1, K)
    current, chain = goals, [goals]
    for step in reversed(range(waypoint_probabilities.shape[1])):
        direction = last_observed[:, None] - current  # (B, K, 2)
        mean = current + direction / (step + 2)
        kernel = cws_gaussian(mean, direction, factor, ratio, rot, height, width)
        conditioned = waypoint_probabilities[:, step, None] * kernel
        conditioned = conditioned / conditioned.sum(dim=(-2, -1), keepdim=True).clamp_min(
            torch.finfo(goals.dtype).tiny
        )
        expected = expected_position(conditioned)
        sampled = sample_positions(
            conditioned, 1, rel_threshold=_CWS_SAMPLE_REL_THRESHOLD, generator=generator
        ).squeeze(-2)
        current = torch.where(first, expected, sampled)
        chain.append(current)
    return torch.stack(chain[::-1], dim=2)


def sample_waypoints(
    waypoint_logits: Tensor,
    config: YNetConfig,
    num_goals: int,
    last_observed: Tensor | None = None,
    generator: torch.Generator | None = None,
) -> Tensor:
    """Goal and waypoint samples ``(B, K, n_wp, 2)`` from the goal decoder's logits at the waypoint steps.

    Goals: ``num_goals`` multinomial samples without replacement from ``sigmoid(logits / temperature)`` (the MoSA
    setting), or TTST with ``config.use_ttst``. With more than one waypoint, K = num_goals * num_trajectories and the
    earlier waypoints are sampled independently, or by CWS with ``config.use_cws`` (needs ``last_observed``).
    """
    probabilities = torch.sigmoid(waypoint_logits / config.temperature)  # (B, n_wp, H, W)
    if config.use_ttst:
        goals = ttst_goals(
            waypoint_logits[:, -1],
            probabilities[:, -1],
            num_goals,
            rel_threshold=config.rel_threshold,
            num_samples=config.ttst_num_samples,
            tol=config.ttst_kmeans_tol,
            iter_limit=config.ttst_kmeans_iter_limit,
            generator=generator,
        )
    else:
        goals = sample_positions(probabilities[:, -1], num_goals, generator=generator)  # (B, K_e, 2)
    if probabilities.shape[1] == 1:
        return goals[:, :, None]
    goals = goals.repeat(1, config.num_trajectories, 1)
    if config.use_cws:
        return cws_waypoints(
            goals,
            last_observed,
            probabilities[:, :-1],
            num_goals,
            sigma_factor=config.cws_sigma_factor,
            ratio=config.cws_ratio,
            rot=config.cws_rot,
            generator=generator,
        )
    earlier = sample_positions(probabilities[:, :-1], goals.shape[1], generator=generator)  # (B, n_wp-1, K, 2)
    return torch.cat([earlier.transpose(1, 2), goals[:, :, None]], dim=2)
