"""The goal-heatmap forecasting task: Y-Net and Y-Net-Mod on scene maps and observed-position heatmaps.

Batches are those of ``peft_motion.data.TrajectoryCollator`` (``peft_motion.data.datasets.BATCH_KEYS``); the
forecast is K sampled goals and their trajectories per agent, scored by top-K ADE / FDE in original pixels (the
authors' convention: the FDE of the sampled goals).
"""

from __future__ import annotations

import torch

from peft_motion.data.datasets import BATCH_KEYS
from peft_motion.metrics import topk_displacement_errors
from peft_motion.tasks.base import Task, register_task


__all__ = ["HEATMAP", "HeatmapTask"]

_MODEL_INPUTS = ("scene", "observed_maps")


class HeatmapTask(Task):
    name = "heatmap"
    key = "scene"
    training_keys = ("scene", "observed_maps", "future")
    evaluation_keys = BATCH_KEYS
    collator = "peft_motion.data.TrajectoryCollator: data_collator=dataset.collate_fn"
    units = "original pixels"
    forecast_plots = True

    def training_forward(self, model, inputs: dict):
        return model(scene=inputs["scene"], observed_maps=inputs["observed_maps"], future=inputs["future"])

    def forecast_rounds(self, model, inputs, *, seed, num_samples, num_rounds, precision, goals_only):
        # Seeded by (seed, round, first window id): the same draws whatever the batch order or process count.
        first_seed = seed * 1_000_003 + int(inputs["sample_id"][0])
        generators = [
            torch.Generator(device=inputs["scene"].device).manual_seed(first_seed + round_index * 10_007)
            for round_index in range(num_rounds)
        ]
        predictions = model.predict_rounds(
            **{key: inputs[key] for key in _MODEL_INPUTS},
            generators=generators,
            observed=inputs["observed"],
            num_goals=num_samples,
            precision=precision,
            with_trajectories=not goals_only,
        )
        if goals_only:
            return [(prediction.goals,) for prediction in predictions]
        return [(prediction.trajectories, prediction.goals) for prediction in predictions]

    def ground_truth(self, inputs: dict):
        future = inputs["future"]
        return future, inputs["pixel_scale"], torch.ones(future.shape[:2], device=future.device), inputs["sample_id"]

    def round_errors(self, trajectories, goals, future, scale, availability, metric_names):
        return topk_displacement_errors(trajectories, goals, future, pixel_scale=scale)


HEATMAP = register_task(HeatmapTask())
