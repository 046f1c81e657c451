"""Top-K displacement errors for multimodal trajectory forecasts (the one metrics module).

Two conventions are provided and named for what they are:

* the authors' convention (``min_ade_k`` and ``min_fde_k``, used by Y-Net and MoSA): the best of the K
  samples is chosen **separately** for ADE and for FDE, and the FDE is measured on the *sampled goals*,
  not on the decoder's last point;
* the joint best-of-K (``min_joint_ade_fde_k``): one sample per agent, the one with the lowest ADE, gives
  both its ADE and the FDE of its own last point.

All functions are pure, accept torch tensors or numpy arrays (the result has the input's kind), check
shapes, and work in whatever unit the coordinates are in; pass ``pixel_scale`` to convert model pixels to
original units (``1 / resize_factor``, see ARCHITECTURE.md). ``average_rounds`` averages repeated
sampling rounds, as the authors' ``test(n_round=3)`` does.
"""

from collections.abc import Mapping, Sequence

import numpy as np
import torch


__all__ = ["average_rounds", "min_ade_k", "min_fde_k", "min_joint_ade_fde_k", "topk_displacement_errors"]


def _to_tensor(value, name: str) -> tuple[torch.Tensor, bool]:
    """Return ``value`` as a floating tensor and whether it came as numpy."""
    if isinstance(value, torch.Tensor):
        return (value if value.is_floating_point() else value.float()), False
    if isinstance(value, np.ndarray):
        array = value if np.issubdtype(value.dtype, np.floating) else value.astype(np.float32)
        return torch.from_numpy(np.ascontiguousarray(array)), True
    raise TypeError(f"{name}: expected a torch.Tensor or numpy.ndarray, got {type(value).__name__}")


def _check_shape(tensor: torch.Tensor, name: str, expected: str, ndim: int) -> None:
    if tensor.ndim != ndim or tensor.shape[-1] != 2:
        raise ValueError(f"{name}: expected shape {expected}, got {tuple(tensor.shape)}")


def _scaled(errors: torch.Tensor, pixel_scale, batch: int) -> torch.Tensor:
    if pixel_scale is None:
        return errors
    if isinstance(pixel_scale, np.ndarray):
        pixel_scale = torch.from_numpy(pixel_scale)
    scale = torch.as_tensor(pixel_scale).to(errors.device, errors.dtype)
    if scale.ndim > 1 or (scale.ndim == 1 and scale.shape[0] not in (1, batch)):
        raise ValueError(f"pixel_scale: expected a scalar or shape ({batch},), got {tuple(scale.shape)}")
    return errors * scale


def _output(tensor: torch.Tensor, as_numpy: bool):
    return tensor.cpu().numpy() if as_numpy else tensor


def _ade_per_sample(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """(B, K, T, 2), (B, T, 2) -> (B, K) mean over time of the L2 error."""
    return torch.linalg.vector_norm(pred - gt[:, None], dim=-1).mean(dim=-1)


def _checked_pred_gt(pred, gt) -> tuple[torch.Tensor, torch.Tensor, bool]:
    pred_t, as_numpy = _to_tensor(pred, "pred")
    gt_t, _ = _to_tensor(gt, "gt")
    _check_shape(pred_t, "pred", "(B, K, T, 2)", 4)
    _check_shape(gt_t, "gt", "(B, T, 2)", 3)
    if pred_t.shape[0] != gt_t.shape[0] or pred_t.shape[2] != gt_t.shape[1]:
        raise ValueError(
            f"pred {tuple(pred_t.shape)} and gt {tuple(gt_t.shape)} disagree on batch size or prediction length"
        )
    return pred_t, gt_t.to(pred_t.device, pred_t.dtype), as_numpy


def min_ade_k(pred, gt, pixel_scale=None):
    """Lowest average displacement error over K samples, per agent.

    Args:
        pred: (B, K, T, 2) predicted trajectories.
        gt: (B, T, 2) ground-truth future.
        pixel_scale: optional scalar or (B,) factor applied to the errors (model pixels -> original units).

    Returns:
        (B,) ``min_k mean_t ||pred[b, k, t] - gt[b, t]||``.
    """
    pred_t, gt_t, as_numpy = _checked_pred_gt(pred, gt)
    errors = _ade_per_sample(pred_t, gt_t).min(dim=1).values
    return _output(_scaled(errors, pixel_scale, pred_t.shape[0]), as_numpy)


def min_fde_k(goals, gt_final, pixel_scale=None):
    """Lowest final displacement error over K sampled goals, per agent (the authors' FDE).

    Takes min_ade_k's arguments too: given whole trajectories ``(B, K, T, 2)`` and ``(B, T, 2)``, their final
    steps are compared (the FDE of the decoded trajectories' last points, not of the sampled goals).

    Args:
        goals: (B, K, 2) sampled final goals (``YNetPrediction.goals``), or (B, K, T, 2) trajectories.
        gt_final: (B, 2) ground-truth final position, or the (B, T, 2) ground-truth future.
        pixel_scale: optional scalar or (B,) factor applied to the errors.

    Returns:
        (B,) ``min_k ||goals[b, k] - gt_final[b]||``.
    """
    goals_t, as_numpy = _to_tensor(goals, "goals")
    if goals_t.ndim == 4:
        goals_t, final_t, _ = _checked_pred_gt(goals, gt_final)
        goals_t, final_t = goals_t[:, :, -1], final_t[:, -1]
    else:
        final_t, _ = _to_tensor(gt_final, "gt_final")
        _check_shape(goals_t, "goals", "(B, K, 2) or (B, K, T, 2)", 3)
        _check_shape(final_t, "gt_final", "(B, 2)", 2)
    if goals_t.shape[0] != final_t.shape[0]:
        raise ValueError(f"goals {tuple(goals_t.shape)} and gt_final {tuple(final_t.shape)} disagree on batch size")
    final_t = final_t.to(goals_t.device, goals_t.dtype)
    errors = torch.linalg.vector_norm(goals_t - final_t[:, None], dim=-1).min(dim=1).values
    return _output(_scaled(errors, pixel_scale, goals_t.shape[0]), as_numpy)


def min_joint_ade_fde_k(pred, gt, pixel_scale=None):
    """Joint best-of-K: the sample with the lowest ADE gives both errors, FDE on its own last point.

    Args:
        pred: (B, K, T, 2) predicted trajectories.
        gt: (B, T, 2) ground-truth future.
        pixel_scale: optional scalar or (B,) factor applied to the errors.

    Returns:
        ``(ade, fde)``, each (B,).
    """
    pred_t, gt_t, as_numpy = _checked_pred_gt(pred, gt)
    ade_per_sample = _ade_per_sample(pred_t, gt_t)
    best = ade_per_sample.argmin(dim=1)
    rows = torch.arange(pred_t.shape[0], device=pred_t.device)
    ade = ade_per_sample[rows, best]
    fde = torch.linalg.vector_norm(pred_t[rows, best, -1] - gt_t[:, -1], dim=-1)
    batch = pred_t.shape[0]
    return _output(_scaled(ade, pixel_scale, batch), as_numpy), _output(_scaled(fde, pixel_scale, batch), as_numpy)


def topk_displacement_errors(trajectories, goals, future, pixel_scale=None) -> dict:
    """All per-agent errors of one sampling round, keyed by metric name (K taken from the inputs).

    Returns a dict of (B,) arrays/tensors: ``min_ade_{K}``, ``min_fde_{K}`` (authors' convention) and
    ``min_joint_ade_{K}``, ``min_joint_fde_{K}`` (joint best-of-K).
    """
    pred_t, _, _ = _checked_pred_gt(trajectories, future)
    num_samples = pred_t.shape[1]
    goals_t, _ = _to_tensor(goals, "goals")
    if goals_t.shape[:2] != pred_t.shape[:2]:
        raise ValueError(
            f"goals {tuple(goals_t.shape)} must be (B, K, 2) with B, K of trajectories {tuple(pred_t.shape)}"
        )
    joint_ade, joint_fde = min_joint_ade_fde_k(trajectories, future, pixel_scale)
    return {
        f"min_ade_{num_samples}": min_ade_k(trajectories, future, pixel_scale),
        f"min_fde_{num_samples}": min_fde_k(goals, future[:, -1], pixel_scale),
        f"min_joint_ade_{num_samples}": joint_ade,
        f"min_joint_fde_{num_samples}": joint_fde,
    }


def average_rounds(rounds: Sequence[Mapping]) -> dict[str, float]:
    """Average per-agent errors over agents, then over sampling rounds.

    Args:
        rounds: one mapping per round, metric name -> (B,) errors (all rounds over the same agents).

    Returns:
        metric name -> float, ``mean_rounds(mean_agents(errors))``.
    """
    if not rounds:
        raise ValueError("average_rounds: need at least one round")
    names = set(rounds[0])
    if any(set(r) != names for r in rounds):
        raise ValueError("average_rounds: every round must report the same metrics")
    return {
        name: float(np.mean([np.asarray(torch.as_tensor(r[name]).double().mean()) for r in rounds]))
        for name in sorted(names)
    }
