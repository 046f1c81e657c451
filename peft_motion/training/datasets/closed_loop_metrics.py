"""Closed-loop metrics and validators of Level 5 unrolls, as l5kit's ``ClosedLoopEvaluator`` with its default set.

Per frame of a `SceneRollout`: ``displacement_error_l2`` (l5kit ``DisplacementErrorL2Metric``: the simulated ego
centroid's distance to the logged one), ``distance_ref_trajectory`` (``DistanceToRefTrajectoryMetric``: over the
first ``scene_fraction = 0.8`` of the frames, the distance to the closest logged ego centroid of the unroll),
``collision_front`` / ``collision_rear`` / ``collision_side`` (``CollisionFrontMetric`` etc.: 1 on a frame whose
first overlapping agent meets that side, see `detect_collision`) and, with a map, ``off_road`` (the package's own: 1
where the ego centroid is inside no lane polygon; l5kit's default set has no such metric). Validators are l5kit's
``RangeValidator`` with ``violation_duration_s = 0``: a scene fails one when any frame exceeds ``max_value``.
The defaults are those of l5kit's closed-loop examples (``displacement_error_l2`` 30 m, ``distance_ref_trajectory``
4 m, collisions 0), plus ``off_road`` 0. A scene whose unroll stopped on a non-finite prediction fails ``unroll``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from peft_motion.training.datasets.closed_loop import COLLISION_TYPES, SceneRollout


__all__ = [
    "DEFAULT_VALIDATORS",
    "SCENE_FRACTION",
    "aggregate_closed_loop",
    "closed_loop_table",
    "frame_metrics",
    "scene_metrics",
]

SCENE_FRACTION = 0.8  # l5kit DistanceToRefTrajectoryMetric(scene_fraction=0.8)
DEFAULT_VALIDATORS = {
    "displacement_error_l2": 30.0,
    "distance_ref_trajectory": 4.0,
    "collision_front": 0.0,
    "collision_rear": 0.0,
    "collision_side": 0.0,
    "off_road": 0.0,
}


def frame_metrics(rollout: SceneRollout, scene_fraction: float = SCENE_FRACTION) -> dict[str, np.ndarray]:
    """Per-frame metric arrays of one rollout (``off_road`` only when the rollout has a map record)."""
    if not 0.0 <= scene_fraction <= 1.0:
        raise ValueError(f"scene_fraction must be in [0, 1], got {scene_fraction}")
    simulated, logged = rollout.simulated_xy, rollout.logged_xy
    metrics = {"displacement_error_l2": np.linalg.norm(simulated - logged, axis=1)}
    evaluated = simulated[: int(len(simulated) * scene_fraction)]
    metrics["distance_ref_trajectory"] = np.linalg.norm(evaluated[:, None] - logged[None], axis=2).min(axis=1)
    for code, name in enumerate(COLLISION_TYPES):
        metrics[f"collision_{name}"] = (rollout.collision == code).astype(np.float64)
    if rollout.on_road is not None:
        metrics["off_road"] = (~rollout.on_road).astype(np.float64)
    return metrics


def scene_metrics(
    rollout: SceneRollout, validators: dict[str, float] | None = None, scene_fraction: float = SCENE_FRACTION
) -> dict:
    """One row of the per-scene table: ADE / FDE (mean and final displacement), per-metric maxima or counts,
    and the validators this scene fails (``failed``: names; ``unroll`` for a stopped unroll)."""
    validators = DEFAULT_VALIDATORS if validators is None else validators
    metrics = frame_metrics(rollout, scene_fraction)
    displacement = metrics["displacement_error_l2"]
    row = {
        "scene": rollout.scene_index,
        "start_frame": rollout.start_frame,
        "steps": rollout.steps,
        "ade": float(displacement.mean()),
        "fde": float(displacement[-1]),
        "max_distance_ref_trajectory": float(metrics["distance_ref_trajectory"].max(initial=0.0)),
    }
    for name in metrics:
        if name.startswith("collision_") or name == "off_road":
            row[name] = int(metrics[name].sum())
    failed = [
        name
        for name, max_value in validators.items()
        if name in metrics and len(metrics[name]) and metrics[name].max() > max_value
    ]
    if rollout.failure is not None:
        failed.append("unroll")
    row["failed"] = failed
    row["failure"] = rollout.failure
    return row


def aggregate_closed_loop(rows: Sequence[dict], validators: dict[str, float] | None = None) -> dict:
    """Means of ADE / FDE over scenes, the count of scenes failing each validator (l5kit's
    ``ValidationCountingAggregator``) and any of them, and the scene count."""
    validators = DEFAULT_VALIDATORS if validators is None else validators
    if not rows:
        raise ValueError("aggregate_closed_loop: no scenes")
    # off_road is reported only where a map was loaded (rows without the column could not fail it)
    names = [name for name in (*validators, "unroll") if name != "off_road" or any("off_road" in r for r in rows)]
    return {
        "scenes": len(rows),
        "ade": float(np.mean([r["ade"] for r in rows])),
        "fde": float(np.mean([r["fde"] for r in rows])),
        "failed_scenes": sum(bool(r["failed"]) for r in rows),
        **{f"failed_{name}": sum(name in r["failed"] for r in rows) for name in names},
    }


def closed_loop_table(rows: Sequence[dict]) -> str:
    """The per-scene rows as a Markdown table."""
    collisions = [f"collision_{name}" for name in COLLISION_TYPES]
    extra = ["off_road"] if any("off_road" in r for r in rows) else []
    header = ["scene", "steps", "ADE (m)", "FDE (m)", "max dist. ref (m)", "front", "rear", "side", *extra, "failed"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        cells = [
            r["scene"],
            r["steps"],
            f"{r['ade']:.2f}",
            f"{r['fde']:.2f}",
            f"{r['max_distance_ref_trajectory']:.2f}",
        ]
        cells += [r[name] for name in collisions] + [r.get(name, "") for name in extra]
        cells.append(", ".join(r["failed"]) or "-")
        lines.append("| " + " | ".join(map(str, cells)) + " |")
    return "\n".join(lines)
