"""Tasks: one per model family, owning its batch keys, training forward, forecasts, errors and units.

``heatmap`` (Y-Net, Y-Net-Mod) and ``planner`` (the Level 5 ViT) are registered on import; see
:mod:`peft_motion.tasks.base` for the contract a new family implements.
"""

from .base import TASKS, Task, register_task, task_for_batch, task_named, training_forward
from .heatmap import HEATMAP, HeatmapTask
from .planner import PLANNER, PLANNER_BATCH_KEYS, PlannerTask, collate_planner, open_loop_errors


__all__ = [
    "HEATMAP",
    "PLANNER",
    "PLANNER_BATCH_KEYS",
    "TASKS",
    "HeatmapTask",
    "PlannerTask",
    "Task",
    "collate_planner",
    "open_loop_errors",
    "register_task",
    "task_for_batch",
    "task_named",
    "training_forward",
]
