"""The task contract: what one model family's batches hold and how they are trained, forecast and scored.

A task is the part of training that depends on the kind of model, not on the dataset: the goal-heatmap
forecasters (Y-Net, Y-Net-Mod: :mod:`peft_motion.tasks.heatmap`) and the raster planner (the Level 5 ViT:
:mod:`peft_motion.tasks.planner`). ``MotionTrainer``, the group selection and the protocol ask
:func:`task_for_batch` (or the task a dataset entry names) and never test a batch's keys themselves. A new model
family is one :class:`Task` subclass and one :func:`register_task` call.
"""

from __future__ import annotations

import torch


__all__ = ["TASKS", "Task", "register_task", "task_for_batch", "task_named", "training_forward"]


class Task:
    """One model family's batches, training forward, forecasts and errors.

    Subclasses set the class attributes and implement the four methods. Forecasts are in the model's coordinates;
    ``ground_truth`` says how to bring errors to the task's ``units``.
    """

    name: str = ""
    key: str = ""
    """The batch key that tells this task's batches apart (``scene`` for heatmap forecasters, ``image`` for planners)."""
    training_keys: tuple[str, ...] = ()
    """What the training forward reads."""
    evaluation_keys: tuple[str, ...] = ()
    """What a forecast and its ground truth read."""
    collator: str = ""
    """How to build the batches (named in the error for a batch that lacks keys)."""
    units: str = ""
    """The units of the errors, as the tables print them."""
    samples: int | None = None
    """The number of forecasts per agent the model makes (None: any K, as asked)."""
    forecast_plots: bool = False
    """Whether the protocol draws before/after forecast figures (scene maps with goal heatmaps)."""

    def training_forward(self, model, inputs: dict):
        """The model's output on a batch with its ``loss`` set."""
        raise NotImplementedError

    def forecast_rounds(
        self, model, inputs: dict, *, seed: int, num_samples: int, num_rounds: int, precision, goals_only: bool
    ) -> list[tuple[torch.Tensor, ...]]:
        """One ``(trajectories (B, K, T, 2), goals (B, K, 2))`` per sampling round (``(goals,)`` when
        ``goals_only``), seeded by ``seed`` and the batch's first ``sample_id``."""
        raise NotImplementedError

    def ground_truth(self, inputs: dict) -> tuple[torch.Tensor, ...]:
        """``(future (B, T, 2), scale (B,) to the task's units, availability (B, T), sample_id (B,))``."""
        raise NotImplementedError

    def round_errors(self, trajectories, goals, future, scale, availability, metric_names) -> dict[str, torch.Tensor]:
        """Per-window errors (B,) of one sampling round, keyed by ``metric_names`` (top-K ADE, FDE, joint pair)."""
        raise NotImplementedError

    def unit(self, metric: str) -> str:
        """The units of ``metric`` (a table's column)."""
        return self.units

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


TASKS: dict[str, Task] = {}
"""Task name -> task, in registration order (``heatmap``, ``planner``)."""


def register_task(task: Task) -> Task:
    """Add ``task`` to :data:`TASKS`; a second task with the same name or batch key is refused."""
    if not task.name or not task.key:
        raise ValueError(f"{task!r}: a task needs a name and a distinguishing batch key")
    clash = [t.name for t in TASKS.values() if t.key == task.key and t.name != task.name]
    if task.name in TASKS and TASKS[task.name] is not task or clash:
        raise ValueError(f"task {task.name!r} (batch key {task.key!r}) is already registered: {clash or task.name}")
    TASKS[task.name] = task
    return task


def task_named(name: str) -> Task:
    """The registered task ``name``; a ``KeyError`` naming the known ones otherwise."""
    if name not in TASKS:
        raise KeyError(f"no task {name!r}; registered: {sorted(TASKS)}")
    return TASKS[name]


def task_for_batch(inputs) -> Task:
    """The task whose batches ``inputs`` is (by its distinguishing key); a ``KeyError`` listing each task's keys and
    collator when none matches."""
    for task in TASKS.values():
        if task.key in inputs:
            return task
    expected = "; ".join(f"{t.name}: {list(t.evaluation_keys)} (from {t.collator})" for t in TASKS.values())
    raise KeyError(f"MotionTrainer: the batch lacks the keys of every task (it has {sorted(inputs)}; {expected})")


def training_forward(model, inputs: dict):
    """The model's training forward on a collated batch of any registered task (its ``loss`` set)."""
    return task_for_batch(inputs).training_forward(model, inputs)
