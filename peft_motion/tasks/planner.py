"""The raster planning task: the Level 5 ViT planner on bird's-eye-view rasters.

Batches are :func:`collate_planner`'s (:data:`PLANNER_BATCH_KEYS`); the planner predicts one trajectory
(K = 1), scored open loop in metres over the available future steps (:func:`open_loop_errors`). Closed-loop
metrics (``peft_motion.training.datasets.closed_loop``) are columns of their own, also in metres.
"""

from __future__ import annotations

import torch

from peft_motion.errors import DataError
from peft_motion.precision import autocast
from peft_motion.tasks.base import Task, register_task


__all__ = ["PLANNER", "PLANNER_BATCH_KEYS", "PlannerTask", "collate_planner", "open_loop_errors"]

PLANNER_BATCH_KEYS = ("image", "target_positions", "target_yaws", "target_availabilities", "sample_id")


def collate_planner(samples: list[dict]) -> dict[str, torch.Tensor]:
    """Stack planner samples into a batch."""
    return {key: torch.stack([sample[key] for sample in samples]) for key in PLANNER_BATCH_KEYS}


def open_loop_errors(positions: torch.Tensor, targets: torch.Tensor, availabilities: torch.Tensor):
    """Per-sample ADE and FDE (B,) of ``positions`` vs ``targets`` (B, T, 2) over the available steps (B, T).

    ADE is the mean L2 error over available steps, FDE the error at the last available one; a sample with no
    available step is an error (the datasets here keep only frames with a logged future).
    """
    if positions.shape != targets.shape or positions.ndim != 3 or positions.shape[-1] != 2:
        raise DataError(
            f"positions and targets must be (B, T, 2), got {tuple(positions.shape)} and {tuple(targets.shape)}"
        )
    if availabilities.shape != positions.shape[:2]:
        raise DataError(f"availabilities must be {tuple(positions.shape[:2])}, got {tuple(availabilities.shape)}")
    available = availabilities > 0
    counts = available.sum(dim=1)
    if (counts == 0).any():
        raise DataError("open_loop_errors: a sample has no available future step")
    errors = torch.linalg.vector_norm(positions - targets, dim=-1)
    ade = (errors * available).sum(dim=1) / counts
    steps = torch.arange(errors.shape[1], device=errors.device)
    last = torch.where(available, steps, -1).amax(dim=1)
    fde = errors.gather(1, last[:, None])[:, 0]
    return ade, fde


class PlannerTask(Task):
    name = "planner"
    key = "image"
    training_keys = PLANNER_BATCH_KEYS[:-1]
    evaluation_keys = PLANNER_BATCH_KEYS
    collator = "peft_motion.tasks.planner.collate_planner"
    units = "metres, open loop"
    samples = 1

    def training_forward(self, model, inputs: dict):
        return model(**{key: inputs[key] for key in self.training_keys})

    def forecast_rounds(self, model, inputs, *, seed, num_samples, num_rounds, precision, goals_only):
        if num_samples != 1:
            raise ValueError(f"a raster planner predicts one trajectory: num_samples must be 1, got {num_samples}")
        with autocast(precision, inputs["image"].device.type):
            positions = model(image=inputs["image"]).positions.float()[:, None]
        return [(positions, positions[:, :, -1])] * num_rounds  # deterministic: every round is the same

    def ground_truth(self, inputs: dict):
        future = inputs["target_positions"]
        scale = torch.ones(len(future), device=future.device)
        return future, scale, inputs["target_availabilities"].float(), inputs["sample_id"]

    def round_errors(self, trajectories, goals, future, scale, availability, metric_names):
        ade, fde = open_loop_errors(trajectories[:, 0], future, availability)
        return dict(zip(metric_names, (ade, fde, ade, fde)))

    def unit(self, metric: str) -> str:
        return "metres, closed loop" if metric.startswith("closed_loop_") else self.units


PLANNER = register_task(PlannerTask())
