"""Closed-loop Level 5 evaluation, as l5kit's ``ClosedLoopSimulator`` with ``use_ego_gt=False, use_agents_gt=True``.

From a start frame of each scene, every step rasterizes the current frame around the *simulated* ego pose (the
ego box and history drawn where the simulation put it, the other agents and traffic lights as logged), runs the
planner, and moves the ego of the next frame to the planner's first predicted pose (position through the current
``world_from_agent``, yaw added), as l5kit's ``ClosedLoopSimulator.update_ego``; agents replay the log. Rasters come
from the experiment's own ``L5RasterDataset`` (same channels, map and geometry as the open-loop data) over an
in-memory copy of the scenes' frames, agents and faces, read once per batch of scenes; scenes are unrolled together,
one planner forward per step for the whole batch. Each frame's collision type (`detect_collision`) and, with a
semantic map, whether the ego centroid is on a lane are recorded on the way, so `peft_motion.training.datasets.closed_loop_metrics`
scores a `SceneRollout` without the zarr. A non-finite prediction ends that scene's unroll and marks it failed.
"""

from __future__ import annotations

import bisect
import copy
import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from peft_motion.data.l5 import EGO_EXTENT, L5RasterDataset, rotation_yaw


__all__ = ["COLLISION_TYPES", "SceneRollout", "closed_loop_unroll", "detect_collision", "raster_shapes"]

# l5kit CollisionType: FRONT = 0, REAR = 1, SIDE = 2 (left and right sides both count as SIDE); -1 here is none.
COLLISION_TYPES = ("front", "rear", "side")
_BATCH_KEYS = ("image", "target_positions", "target_yaws", "target_availabilities", "centroid", "yaw")


@dataclass
class SceneRollout:
    """One scene's unroll: poses of frames ``start_frame .. start_frame + steps`` (scene-relative indices).

    ``simulated_xy`` / ``simulated_yaw`` (S,) and ``logged_xy`` / ``logged_yaw`` are world metres and radians; the
    first pose is the logged one. ``collision`` (S,) holds an index into ``COLLISION_TYPES`` or -1, ``on_road`` (S,)
    is ``None`` without a map. ``failure`` says why and where a scene stopped early (then S is shorter than asked).
    """

    scene_index: int
    start_frame: int
    simulated_xy: np.ndarray
    simulated_yaw: np.ndarray
    logged_xy: np.ndarray
    logged_yaw: np.ndarray
    collision: np.ndarray
    on_road: np.ndarray | None = None
    failure: str | None = None

    @property
    def steps(self) -> int:
        return len(self.simulated_xy) - 1


def _box(centroid: np.ndarray, yaw: float, extent: np.ndarray) -> np.ndarray:
    """Corners front-left, front-right, rear-right, rear-left of a (length, width) box (l5kit ``_get_bounding_box``)."""
    half = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, -1.0], [-1.0, 1.0]]) * (np.asarray(extent[:2]) / 2)
    cos, sin = np.cos(yaw), np.sin(yaw)
    return half @ np.array([[cos, sin], [-sin, cos]]) + np.asarray(centroid[:2])


def _overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two convex quadrilaterals share interior (separating axis test)."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        for normal in np.stack([-edges[:, 1], edges[:, 0]], axis=1):
            pa, pb = a @ normal, b @ normal
            if pa.max() <= pb.min() + 1e-9 or pb.max() <= pa.min() + 1e-9:
                return False
    return True


def _clipped_length(p: np.ndarray, q: np.ndarray, box: np.ndarray) -> float:
    """Length of segment pq inside a convex box (Cyrus-Beck clipping); shapely's ``intersection(...).length``."""
    direction = q - p
    low, high = 0.0, 1.0
    centre = box.mean(axis=0)
    for start, end in zip(box, np.roll(box, -1, axis=0)):
        edge = end - start
        normal = np.array([-edge[1], edge[0]])
        if normal @ (centre - start) < 0:
            normal = -normal  # inward
        denominator, numerator = normal @ direction, normal @ (p - start)
        if abs(denominator) < 1e-12:
            if numerator < 0:
                return 0.0
            continue
        t = -numerator / denominator
        if denominator > 0:
            low = max(low, t)
        else:
            high = min(high, t)
        if low >= high:
            return 0.0
    return float((high - low) * np.linalg.norm(direction))


def detect_collision(ego_xy, ego_yaw: float, ego_extent, agents: np.ndarray) -> tuple[int, int] | None:
    """``(collision type, track_id)`` of the first agent whose box overlaps the ego's, else ``None``.

    l5kit's ``detect_collision``: the type is the ego side (front, rear, left, right) with the longest intersection
    with the agent's box; left and right are both ``side``. ``agents`` are zarr rows (``centroid``, ``yaw``,
    ``extent``, ``track_id``); agents whose bounding circles do not meet the ego's are skipped first (they cannot
    overlap).
    """
    if not len(agents):
        return None
    ego_extent = np.asarray(ego_extent, dtype=np.float64)
    reach = 0.5 * (np.linalg.norm(ego_extent[:2]) + np.linalg.norm(agents["extent"][:, :2], axis=1))
    near = np.flatnonzero(np.linalg.norm(agents["centroid"] - np.asarray(ego_xy), axis=1) < reach)
    if not len(near):
        return None
    ego = _box(np.asarray(ego_xy, dtype=np.float64), ego_yaw, ego_extent)
    sides = ((ego[0], ego[1]), (ego[2], ego[3]), (ego[0], ego[3]), (ego[1], ego[2]))  # front, rear, left, right
    for index in near:
        agent = agents[index]
        box = _box(agent["centroid"], float(agent["yaw"]), agent["extent"].astype(np.float64))
        if _overlap(ego, box):
            lengths = [_clipped_length(p, q, box) for p, q in sides]
            return min(int(np.argmax(lengths)), 2), int(agent["track_id"])
    return None


class _Blocks:
    """Rows ``[start, end)`` of a zarr array for several scenes, in memory, sliced with the zarr's global indices."""

    def __init__(self, array, ranges: Sequence[tuple[int, int]], what: str):
        self.starts = [int(s) for s, _ in ranges]
        self.ends = [int(e) for _, e in ranges]
        self.blocks = [np.array(array[s:e]) for s, e in ranges]
        self.dtype, self.what = array.dtype, what

    def block(self, index: int) -> tuple[int, np.ndarray]:
        position = bisect.bisect_right(self.starts, index) - 1
        if position < 0 or index >= self.ends[position]:
            raise IndexError(f"closed loop: {self.what} row {index} is outside the unrolled scenes")
        return self.starts[position], self.blocks[position]

    def __getitem__(self, selection):
        if not isinstance(selection, slice):
            raise TypeError(f"closed loop: {self.what} supports slices only, got {selection!r}")
        start, stop = selection.start or 0, selection.stop
        if stop is not None and stop <= start:
            return np.zeros(0, dtype=self.dtype)
        first, block = self.block(start)
        stop = first + len(block) if stop is None else stop
        if stop > first + len(block):
            raise IndexError(f"closed loop: {self.what} rows [{start}, {stop}) cross a scene boundary")
        return block[start - first : stop - first]

    def __len__(self) -> int:
        return sum(len(b) for b in self.blocks)


def _check_extents(scene: int, frames: np.ndarray, agents: np.ndarray, agent_start: int, path) -> None:
    extents = agents["extent"][:, :2]
    bad = np.flatnonzero(~np.all(np.isfinite(extents) & (extents > 0), axis=1))
    if len(bad):
        row = agent_start + int(bad[0])
        frame = int(np.searchsorted(frames["agent_index_interval"][:, 1], row, side="right"))
        raise ValueError(
            f"{path}: scene {scene}, frame {frame} (scene-relative): agent row {row} has extent "
            f"{agents['extent'][bad[0]].tolist()}; positive (length, width) expected for collisions "
            f"({len(bad)} such agents in the scene)"
        )


def _policy(planner, precision: str | None) -> Callable[[dict], tuple[torch.Tensor, torch.Tensor]]:
    """``batch -> (positions (B, T, 2), yaws (B, T, 1))``: a planner module (``planner(image=...)``, under
    ``peft_motion.precision.autocast(precision)``) or a callable."""
    if isinstance(planner, torch.nn.Module):
        from peft_motion.precision import autocast

        parameter = next(planner.parameters(), None)
        device = parameter.device if parameter is not None else torch.device("cpu")

        def run(batch):
            with autocast(precision, device.type):
                output = planner(image=batch["image"].to(device))
            return output.positions.float(), output.yaws.float()

        return run
    return planner


def raster_shapes(planner_config, rasters: L5RasterDataset) -> tuple[tuple, tuple]:
    """(channels, height, width) the planner config expects and the one ``rasters`` draws."""
    expected = (planner_config.in_channels, planner_config.image_size, planner_config.image_size)
    return expected, (rasters.num_channels, rasters.raster_size[1], rasters.raster_size[0])


def _check_channels(planner, rasters: L5RasterDataset) -> None:
    config = getattr(getattr(planner, "get_base_model", lambda: planner)(), "config", None)
    if config is None or not hasattr(config, "in_channels"):
        return
    expected, drawn = raster_shapes(config, rasters)
    if expected != drawn:
        raise ValueError(
            f"closed loop: the planner expects rasters of {expected} (channels, height, width) but the rasterizer "
            f"of {rasters.data.path} draws {drawn}"
        )


def _yaw_rotation(yaw: float) -> np.ndarray:
    """l5kit ``yaw_as_rotation33``."""
    cos, sin = np.cos(yaw), np.sin(yaw)
    return np.array([[cos, -sin, 0.0], [sin, cos, 0.0], [0.0, 0.0, 1.0]])


def closed_loop_unroll(
    planner,
    rasters: L5RasterDataset,
    scene_indices: Sequence[int] | None = None,
    start_frame: int = 0,
    num_steps: int | None = None,
    batch_size: int = 8,
    semantic_map=None,
    ego_extent: tuple[float, float] = EGO_EXTENT,
    precision: str | None = None,
) -> list[SceneRollout]:
    """Unroll ``planner`` on scenes of ``rasters``'s zarr; one `SceneRollout` per scene, in the given order.

    Args:
        planner: a ``ViTPlanner`` (or PEFT model over one), called as ``planner(image=...)`` in eval mode, or any
            callable ``batch -> (positions (B, T, 2), yaws (B, T, 1))`` in the current ego frame; the batch holds
            ``image``, ``target_positions``, ``target_yaws`` (the logged future seen from the simulated pose),
            ``target_availabilities``, ``centroid``, ``yaw``; its ``image`` is one buffer refilled every step
            (clone it to keep it).
        rasters: the raster dataset whose settings (channels, semantic renderer, geometry) the unroll draws with.
        scene_indices: scenes of the zarr (default: all).
        start_frame: scene-relative first frame (l5kit's ``start_frame_index``).
        num_steps: planner steps; the default runs to the scene's last frame (l5kit's ``num_simulation_steps``
            counts frames: ours + 1).
        batch_size: scenes unrolled together (one planner forward per step for all of them).
        semantic_map: a ``SemanticMap`` for the off-road record (default: the rasterizer's map, if any).
        ego_extent: ego (length, width) for collisions, l5kit's ``EGO_EXTENT_LENGTH`` / ``EGO_EXTENT_WIDTH``.
        precision: ``fp32`` / ``bf16`` / ``auto`` for a planner module's forward (None: as it is, fp32).
    """
    if batch_size < 1 or start_frame < 0 or (num_steps is not None and num_steps < 1):
        raise ValueError(f"batch_size >= 1, start_frame >= 0, num_steps >= 1 expected, got {batch_size}, "
                         f"{start_frame}, {num_steps}")  # fmt: skip
    _check_channels(planner, rasters)
    intervals = rasters.data.frame_intervals()
    scenes = list(range(len(intervals))) if scene_indices is None else [int(s) for s in scene_indices]
    if len(set(scenes)) != len(scenes):
        raise ValueError(f"{rasters.data.path}: scene_indices repeat a scene ({scenes}); each scene unrolls once")
    for scene in scenes:
        if not 0 <= scene < len(intervals):
            raise IndexError(f"{rasters.data.path}: scene {scene} not in [0, {len(intervals)})")
        length = int(intervals[scene, 1] - intervals[scene, 0])
        if start_frame + 1 >= length:
            raise ValueError(
                f"{rasters.data.path}: scene {scene} has {length} frames; start frame {start_frame} leaves no step "
                f"(frames 0..{length - 2} can start an unroll)"
            )
    if semantic_map is None:
        semantic_map = getattr(rasters.semantic_renderer, "map", None)
    policy = _policy(planner, precision)
    was_training = isinstance(planner, torch.nn.Module) and planner.training
    if isinstance(planner, torch.nn.Module):
        planner.eval()
    try:
        rollouts = {}
        for first in range(0, len(scenes), batch_size):
            batch = scenes[first : first + batch_size]
            for rollout in _unroll_batch(policy, rasters, batch, start_frame, num_steps, semantic_map, ego_extent):
                rollouts[rollout.scene_index] = rollout
    finally:
        if was_training:
            planner.train()
    return [rollouts[scene] for scene in scenes]


def _unroll_batch(policy, rasters, scenes, start_frame, num_steps, semantic_map, ego_extent) -> list[SceneRollout]:
    data = rasters.data
    intervals = data.frame_intervals()[scenes]
    frames = _Blocks(data.frames, intervals, "frames")
    agent_ranges = [(b["agent_index_interval"][0, 0], b["agent_index_interval"][-1, 1]) for b in frames.blocks]
    face_ranges = [
        (b["traffic_light_faces_index_interval"][0, 0], b["traffic_light_faces_index_interval"][-1, 1])
        for b in frames.blocks
    ]
    agents = _Blocks(data.agents, agent_ranges, "agents")
    faces = _Blocks(data.traffic_light_faces, face_ranges, "traffic_light_faces")
    for scene, block, agent_block, (agent_start, _) in zip(scenes, frames.blocks, agents.blocks, agent_ranges):
        _check_extents(scene, block, agent_block, agent_start, data.path)
    logged = [block.copy() for block in frames.blocks]
    simulation = copy.copy(rasters)
    simulation.data = dataclasses.replace(data, frames=frames, agents=agents, traffic_light_faces=faces)
    lengths = intervals[:, 1] - intervals[:, 0]
    simulation.frame_index = np.concatenate([np.arange(s, e) for s, e in intervals])
    simulation.scene_index = np.repeat(scenes, lengths)
    offsets = np.r_[0, np.cumsum(lengths)[:-1]]
    steps = [
        int(n) - 1 - start_frame if num_steps is None else min(num_steps, int(n) - 1 - start_frame) for n in lengths
    ]
    failures: list[str | None] = [None] * len(scenes)
    done = [0] * len(scenes)  # steps completed per scene
    image = None
    for step in range(max(steps)):
        active = [i for i in range(len(scenes)) if step < steps[i] and failures[i] is None]
        if not active:
            break
        items = [simulation[int(offsets[i]) + start_frame + step] for i in active]
        if image is None or image.shape[0] != len(active):
            image = torch.empty((len(active), *items[0]["image"].shape))
        torch.stack([item["image"] for item in items], out=image)
        batch = {key: torch.stack([item[key] for item in items]) for key in _BATCH_KEYS if key != "image"}
        batch["image"] = image
        with torch.no_grad():
            positions, yaws = policy(batch)
        positions = torch.as_tensor(positions).detach().float().cpu().numpy()
        yaws = torch.as_tensor(yaws).detach().float().cpu().numpy()
        if (
            positions.ndim != 3
            or positions.shape[0] != len(active)
            or positions.shape[2] != 2
            or yaws.shape[:2] != positions.shape[:2]
        ):
            raise ValueError(
                f"closed loop: the planner returned positions {positions.shape} and yaws {yaws.shape}; "
                f"({len(active)}, T, 2) and ({len(active)}, T, 1) expected"
            )
        for row, i in enumerate(active):
            frame = start_frame + step
            move, turn = positions[row, 0], float(yaws[row, 0, 0])
            if not (np.isfinite(move).all() and np.isfinite(turn)):
                failures[i] = (
                    f"scene {scenes[i]}, frame {frame}: the planner predicted a non-finite pose "
                    f"({move.tolist()}, {turn}); the unroll of this scene stopped there"
                )
                continue
            world_from_agent = items[row]["world_from_agent"].double().numpy()
            current_yaw = float(items[row]["yaw"])
            block = frames.blocks[i]
            block["ego_translation"][frame + 1, :2] = world_from_agent[:2, :2] @ move + world_from_agent[:2, 2]
            block["ego_rotation"][frame + 1] = _yaw_rotation(current_yaw + turn)
            done[i] = step + 1
    rollouts = []
    for i, scene in enumerate(scenes):
        window = slice(start_frame, start_frame + done[i] + 1)
        simulated, recorded = frames.blocks[i][window], logged[i][window]
        xy = simulated["ego_translation"][:, :2].copy()
        yaw = rotation_yaw(simulated["ego_rotation"])
        collision = np.full(len(xy), -1, dtype=np.int64)
        for k, frame in enumerate(simulated):
            hit = detect_collision(xy[k], float(yaw[k]), ego_extent, agents[slice(*frame["agent_index_interval"])])
            if hit is not None:
                collision[k] = hit[0]
        rollouts.append(
            SceneRollout(
                scene_index=scene,
                start_frame=start_frame,
                simulated_xy=xy,
                simulated_yaw=yaw,
                logged_xy=recorded["ego_translation"][:, :2].copy(),
                logged_yaw=rotation_yaw(recorded["ego_rotation"]),
                collision=collision,
                on_road=None if semantic_map is None else semantic_map.on_road(xy),
                failure=failures[i],
            )
        )
    return rollouts
