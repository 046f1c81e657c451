"""Synthetic style-shift world: seeded campus scenes (a semantic layout with the SDD mask class ids, a rendered
reference image) crossed by agents of distinct motion styles, written in the real SDD and inD on-disk formats so that
`peft_motion.data.sdd` and `peft_motion.data.ind` load them like real data.

Agents follow a social-force model (Helbing & Molnar 1995), vectorised over agents per time step: a driving force
towards the next waypoint of a route on the scene's road graph (pedestrians on the pavements, cyclists and vehicles
in the right-hand lane), anisotropic exponential repulsion between agents, repulsion from the areas their style may
not enter, a little noise, and a hard constraint that keeps every position inside the style's valid classes. The
simulation runs at ``sim_dt`` and is interpolated to the recording frame rate (SDD rows between simulation steps are
marked ``generated = 1``, as SDD marks interpolated boxes).
"""

from __future__ import annotations

import itertools
import json
import os
import zlib
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from enum import IntEnum
from pathlib import Path

import cv2
import numpy as np

from ..errors import DataError
from .cache import atomic_write, save_json


__all__ = [
    "BIKER",
    "BUS",
    "CAR",
    "DEFAULT_STYLES",
    "PEDESTRIAN",
    "SKATER",
    "WORLDS",
    "Layout",
    "LayoutConfig",
    "MotionStyle",
    "SemanticClass",
    "Simulation",
    "WorldConfig",
    "generate_layout",
    "render_reference",
    "simulate",
    "world_matches",
    "write_world",
]


class SemanticClass(IntEnum):
    """Class ids of SDD's hand-labelled masks (``<scene>_<N>_mask.png``), read off the real masks: id 0 is unused."""

    PAVEMENT = 1
    ROAD = 2
    BUILDING = 3
    VEGETATION = 4  # trees, hedges, planters
    GRASS = 5


@dataclass(frozen=True)
class MotionStyle:
    """How one agent class moves.

    Args:
        label (`str`): SDD label written to ``annotations.txt`` (one of the SDD labels).
        ind_class (`str`, *optional*): inD ``class`` in ``tracksMeta.csv``; `None` keeps the style out of inD.
        network (`str`): ``"pavement"`` (walks beside the roads, either side) or ``"road"`` (right-hand lane).
        speed (`float`): mean preferred speed, m/s; each agent draws its own from N(speed, speed_std).
        speed_std (`float`): spread of the preferred speed, m/s.
        valid_classes (`tuple[int]`): semantic classes the agent may stand on (a hard constraint).
        radius (`float`): body radius, m; separation between two agents is driven by the sum of their radii.
        box (`tuple[float, float]`): SDD bounding box (width, height), m.
        vehicle_size (`tuple[float, float]`): inD (width, length), m; zeros for vulnerable road users, as inD.
        spawn_rate (`float`): new agents per second per scene.
        min_edges (`int`): shortest route, in road-graph edges, before the agent may leave the scene.
        relaxation_time (`float`): seconds to reach the preferred velocity.
        repulsion (`float`), repulsion_range (`float`): social force strength (m/s²) and range (m).
        anisotropy (`float`): weight of agents behind (1 = isotropic).
        wall_repulsion (`float`), wall_range (`float`): repulsion from invalid areas (m/s², m).
        noise (`float`): std of a random force, m/s².
        lane_jitter (`float`): std of the agent's lateral offset from its lane, m.
        reach (`float`): distance at which a waypoint counts as reached, m.
    """

    label: str
    ind_class: str | None
    network: str
    speed: float
    speed_std: float
    valid_classes: tuple[int, ...]
    radius: float
    box: tuple[float, float]
    vehicle_size: tuple[float, float] = (0.0, 0.0)
    spawn_rate: float = 0.1
    min_edges: int = 2
    relaxation_time: float = 0.5
    repulsion: float = 2.0
    repulsion_range: float = 0.3
    anisotropy: float = 0.35
    wall_repulsion: float = 3.0
    wall_range: float = 0.2
    noise: float = 0.2
    lane_jitter: float = 0.3
    reach: float = 1.0

    def __post_init__(self):
        if self.network not in ("pavement", "road"):
            raise DataError(f"MotionStyle {self.label}: network must be 'pavement' or 'road', got {self.network!r}")
        if self.speed <= 0 or self.radius <= 0 or self.spawn_rate < 0:
            raise DataError(f"MotionStyle {self.label}: speed and radius must be > 0 and spawn_rate >= 0")


_WALKABLE = (SemanticClass.PAVEMENT, SemanticClass.GRASS)
_RIDEABLE = (SemanticClass.ROAD, SemanticClass.PAVEMENT)
PEDESTRIAN = MotionStyle(
    "Pedestrian",
    "pedestrian",
    "pavement",
    speed=1.25,
    speed_std=0.25,
    valid_classes=_WALKABLE,
    radius=0.3,
    box=(0.7, 0.7),
    spawn_rate=0.3,
    min_edges=2,
)
BIKER = MotionStyle(
    "Biker",
    "bicycle",
    "road",
    speed=4.0,
    speed_std=0.8,
    valid_classes=_RIDEABLE,
    radius=0.5,
    box=(1.0, 1.0),
    spawn_rate=0.3,
    min_edges=4,
    relaxation_time=1.0,
    repulsion=3.0,
    repulsion_range=0.5,
    anisotropy=0.2,
    noise=0.1,
    reach=2.0,
)
SKATER = MotionStyle(
    "Skater",
    None,
    "pavement",
    speed=2.5,
    speed_std=0.5,
    valid_classes=_RIDEABLE,
    radius=0.4,
    box=(0.8, 0.8),
    spawn_rate=0.02,
    min_edges=3,
    relaxation_time=0.8,
    noise=0.15,
    reach=1.5,
)
CAR = MotionStyle(
    "Car",
    "car",
    "road",
    speed=6.0,
    speed_std=1.0,
    valid_classes=_RIDEABLE,
    radius=1.2,
    box=(2.2, 2.2),
    vehicle_size=(1.8, 4.4),
    spawn_rate=0.02,
    min_edges=2,
    relaxation_time=1.5,
    repulsion=4.0,
    repulsion_range=1.0,
    anisotropy=0.1,
    noise=0.05,
    lane_jitter=0.1,
    reach=3.0,
)
BUS = replace(
    CAR,
    label="Bus",
    ind_class="truck_bus",
    speed=5.0,
    radius=1.6,
    box=(3.0, 3.0),
    vehicle_size=(2.5, 11.0),
    spawn_rate=0.005,
)
DEFAULT_STYLES = (PEDESTRIAN, BIKER, SKATER, CAR, BUS)


@dataclass(frozen=True)
class LayoutConfig:
    """Scene geometry: a grid of roads with pavements and crossings, blocks with buildings, trees and grass.

    Args:
        size (`tuple[int, int]`): image (width, height), pixels.
        meters_per_pixel (`float`): ground resolution.
        roads_per_axis (`int`): horizontal and vertical roads (2 gives the road graph a loop).
        road_width (`float`), pavement_width (`float`): metres.
        building_probability (`float`): chance that a block holds a building.
        trees_per_100m2 (`float`): tree density on grass.
    """

    size: tuple[int, int] = (1024, 1024)
    meters_per_pixel: float = 0.05
    roads_per_axis: int = 2
    road_width: float = 6.0
    pavement_width: float = 3.0
    building_probability: float = 0.7
    trees_per_100m2: float = 1.0


@dataclass
class Layout:
    """A generated scene: the class mask and the road graph the routes follow (metres, image axes: y down)."""

    mask: np.ndarray  # (H, W) uint8 SemanticClass ids
    meters_per_pixel: float
    road_width: float
    pavement_width: float
    road_x: np.ndarray  # centre lines of the vertical roads, m
    road_y: np.ndarray  # centre lines of the horizontal roads, m
    nodes: np.ndarray  # (K, 2) node positions, m
    neighbours: list[list[int]]
    on_border: np.ndarray  # (K,) bool

    @property
    def extent(self) -> np.ndarray:
        """(width, height) in metres."""
        return np.array(self.mask.shape[::-1], dtype=np.float64) * self.meters_per_pixel


def _road_positions(length: float, count: int, corridor: float, rng: np.random.Generator) -> np.ndarray:
    """``count`` sorted road centre lines in (0, length), at least one corridor plus 6 m apart and from the edges."""
    gap = corridor + 6.0
    free = length - 2 * (corridor / 2 + 4.0) - (count - 1) * gap
    if free < 0:
        raise DataError(f"Scene of {length:.1f} m is too small for {count} roads of corridor {corridor:.1f} m")
    offsets = np.sort(rng.uniform(0, free, count))
    return corridor / 2 + 4.0 + offsets + np.arange(count) * gap


def generate_layout(config: LayoutConfig, rng: np.random.Generator) -> Layout:
    """Paint a seeded layout and build its road graph."""
    width, height = config.size
    mpp = config.meters_per_pixel
    corridor = config.road_width + 2 * config.pavement_width
    xs = _road_positions(width * mpp, config.roads_per_axis, corridor, rng)
    ys = _road_positions(height * mpp, config.roads_per_axis, corridor, rng)
    col_m = (np.arange(width) + 0.5) * mpp
    row_m = (np.arange(height) + 0.5) * mpp

    def near(coords: np.ndarray, centres: np.ndarray, half: float) -> np.ndarray:
        return (np.abs(coords[:, None] - centres[None]) <= half).any(axis=1)

    half_road, half_corridor = config.road_width / 2, corridor / 2
    road = near(row_m, ys, half_road)[:, None] | near(col_m, xs, half_road)[None, :]
    # Pavements painted after the roads: where one road's pavement strip crosses another road it becomes a crossing.
    pavement = (near(row_m, ys, half_corridor)[:, None] & ~near(row_m, ys, half_road)[:, None]) | (
        near(col_m, xs, half_corridor)[None, :] & ~near(col_m, xs, half_road)[None, :]
    )
    mask = np.full((height, width), SemanticClass.GRASS, dtype=np.uint8)
    mask[road] = SemanticClass.ROAD
    mask[pavement] = SemanticClass.PAVEMENT

    # Blocks between corridors: a building in some, trees on the remaining grass.
    bounds_x = np.concatenate(
        [[0.0], np.repeat(xs, 2) + np.tile([-half_corridor, half_corridor], len(xs)), [width * mpp]]
    )
    bounds_y = np.concatenate(
        [[0.0], np.repeat(ys, 2) + np.tile([-half_corridor, half_corridor], len(ys)), [height * mpp]]
    )
    for x0, x1 in bounds_x.reshape(-1, 2):
        for y0, y1 in bounds_y.reshape(-1, 2):
            margin = 1.5
            if x1 - x0 < 2 * margin + 3 or y1 - y0 < 2 * margin + 3 or rng.random() > config.building_probability:
                continue
            bw = rng.uniform(0.4, 0.8) * (x1 - x0 - 2 * margin)
            bh = rng.uniform(0.4, 0.8) * (y1 - y0 - 2 * margin)
            bx = rng.uniform(x0 + margin, x1 - margin - bw)
            by = rng.uniform(y0 + margin, y1 - margin - bh)
            cols = (col_m >= bx) & (col_m <= bx + bw)
            rows = (row_m >= by) & (row_m <= by + bh)
            mask[np.ix_(rows, cols)] = SemanticClass.BUILDING
    grass_rows, grass_cols = np.nonzero(mask == SemanticClass.GRASS)
    num_trees = rng.poisson(grass_rows.size * mpp**2 / 100.0 * config.trees_per_100m2) if grass_rows.size else 0
    tree_layer = np.zeros_like(mask)
    for centre, radius_m in zip(rng.integers(0, max(grass_rows.size, 1), num_trees), rng.uniform(1.0, 2.5, num_trees)):
        cv2.circle(tree_layer, (int(grass_cols[centre]), int(grass_rows[centre])), int(radius_m / mpp), 1, -1)
    mask[(tree_layer > 0) & (mask == SemanticClass.GRASS)] = SemanticClass.VEGETATION

    nodes, neighbours, on_border = _road_graph(xs, ys, width * mpp, height * mpp)
    return Layout(mask, mpp, config.road_width, config.pavement_width, xs, ys, nodes, neighbours, on_border)


def _road_graph(xs: np.ndarray, ys: np.ndarray, width: float, height: float):
    """Intersections and road ends on the border, linked along each road."""
    nodes: list[tuple[float, float]] = []
    index: dict[tuple[float, float], int] = {}

    def node(point):
        if point not in index:
            index[point] = len(nodes)
            nodes.append(point)
        return index[point]

    edges = set()
    for y in ys:
        line = [node((x, y)) for x in [0.0, *xs, width]]
        edges |= set(itertools.pairwise(line))
    for x in xs:
        line = [node((x, y)) for y in [0.0, *ys, height]]
        edges |= set(itertools.pairwise(line))
    neighbours: list[list[int]] = [[] for _ in nodes]
    for a, b in sorted(edges):
        neighbours[a].append(b)
        neighbours[b].append(a)
    points = np.array(nodes)
    on_border = (points[:, 0] <= 0) | (points[:, 1] <= 0) | (points[:, 0] >= width) | (points[:, 1] >= height)
    return points, neighbours, on_border


def _route(layout: Layout, min_edges: int, rng: np.random.Generator) -> list[int]:
    """A random walk without U-turns from a border node until it reaches the border after ``min_edges`` edges."""
    border = np.flatnonzero(layout.on_border)
    route = [int(rng.choice(border))]
    while True:
        previous = route[-2] if len(route) > 1 else None
        options = [n for n in layout.neighbours[route[-1]] if n != previous]
        if len(route) - 1 < min_edges:
            inner = [n for n in options if not layout.on_border[n]]
            options = inner or options
        route.append(int(rng.choice(options)))
        if layout.on_border[route[-1]]:
            return route


def _waypoints(layout: Layout, route: list[int], offset: float) -> np.ndarray:
    """Waypoints of a route offset ``offset`` m to the right of the travel direction (negative: to the left)."""
    points = layout.nodes[route]
    direction = np.diff(points, axis=0)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    normal = np.stack([-direction[:, 1], direction[:, 0]], axis=1)  # right of travel, image axes (y down)
    cross = direction[:-1, 0] * direction[1:, 1] - direction[:-1, 1] * direction[1:, 0]
    turns = np.flatnonzero(np.abs(cross) > 0.5) + 1
    corners = points[turns] + offset * (normal[turns - 1] + normal[turns])
    start = points[0] + offset * normal[0]
    end = points[-1] + offset * normal[-1]
    inside = np.clip(np.concatenate([start[None], corners, end[None]]), 0.3, layout.extent - 0.3)
    return inside


@dataclass
class Simulation:
    """Trajectories of one simulated recording: ``positions`` (steps, agents, 2) in metres (NaN while absent)."""

    positions: np.ndarray
    style_index: np.ndarray  # (agents,) index into the styles
    dt: float
    start_step: int  # first step of the recording (after the warm-up)


def _class_fields(layout: Layout, valid_classes: tuple[int, ...], margin_px: int = 3):
    """Where a style may stand (eroded by ``margin_px`` so rounding never leaves it), distance to the rest (m) and
    the unit gradient of that distance."""
    valid = np.isin(layout.mask, valid_classes).astype(np.uint8)
    kernel = np.ones((2 * margin_px + 1, 2 * margin_px + 1), np.uint8)
    allowed = cv2.erode(valid, kernel, borderType=cv2.BORDER_REPLICATE) > 0
    distance = cv2.distanceTransform(valid, cv2.DIST_L2, 5).astype(np.float32) * layout.meters_per_pixel
    gy, gx = np.gradient(distance)
    norm = np.sqrt(gx**2 + gy**2) + 1e-6
    return allowed, distance, np.stack([gx / norm, gy / norm], axis=-1)


def simulate(
    layout: Layout,
    styles: Sequence[MotionStyle],
    duration: float,
    rng: np.random.Generator,
    dt: float = 0.1,
    warmup: float = 30.0,
) -> Simulation:
    """Run the social-force world for ``warmup + duration`` seconds; agents spawn at road ends and leave at others."""
    total_steps = round((warmup + duration) / dt) + 1
    agents = []  # (spawn step, style index, preferred speed, waypoints)
    for s, style in enumerate(styles):
        count = rng.poisson(style.spawn_rate * (warmup + duration))
        for step in rng.integers(0, total_steps - 1, count):
            side = 1.0 if style.network == "road" or rng.random() < 0.5 else -1.0
            lane = (
                layout.road_width / 4 if style.network == "road" else (layout.road_width + layout.pavement_width) / 2
            )
            offset = side * (lane + rng.normal(0, style.lane_jitter))
            waypoints = _waypoints(layout, _route(layout, style.min_edges, rng), offset)
            speed = max(0.3 * style.speed, rng.normal(style.speed, style.speed_std))
            agents.append((int(step), s, speed, waypoints))
    agents.sort(key=lambda agent: agent[0])
    n = len(agents)
    spawn = np.array([a[0] for a in agents], dtype=np.int64)
    style_index = np.array([a[1] for a in agents], dtype=np.int64)
    preferred = np.array([a[2] for a in agents])
    num_waypoints = np.array([len(a[3]) for a in agents], dtype=np.int64)
    waypoints = np.full((n, max(num_waypoints, default=1), 2), np.nan)
    for i, agent in enumerate(agents):
        waypoints[i, : len(agent[3])] = agent[3]

    def per_agent(name):
        return np.array([getattr(styles[s], name) for s in style_index], dtype=np.float64)

    radius, tau, reach = per_agent("radius"), per_agent("relaxation_time"), per_agent("reach")
    strength, reach_social, anisotropy = per_agent("repulsion"), per_agent("repulsion_range"), per_agent("anisotropy")
    wall_strength, wall_range, noise = per_agent("wall_repulsion"), per_agent("wall_range"), per_agent("noise")
    class_sets = sorted({tuple(sorted(style.valid_classes)) for style in styles})
    fields = [_class_fields(layout, classes) for classes in class_sets]
    allowed = np.stack([f[0] for f in fields])
    wall_distance = np.stack([f[1] for f in fields])
    wall_normal = np.stack([f[2] for f in fields])
    field_index = np.array([class_sets.index(tuple(sorted(styles[s].valid_classes))) for s in style_index])
    height, width = layout.mask.shape
    mpp = layout.meters_per_pixel

    plane = height * width
    allowed_flat, distance_flat = allowed.reshape(-1), wall_distance.reshape(-1)
    normal_flat = wall_normal.reshape(-1, 2)

    def cells(points, agent_ids):
        """Flat index into the per-class-set fields, and whether the point lies inside the image."""
        col = (points[:, 0] / mpp).astype(np.int64)
        row = (points[:, 1] / mpp).astype(np.int64)
        inside = (points[:, 0] >= 0) & (points[:, 1] >= 0) & (col < width) & (row < height)
        flat = field_index[agent_ids] * plane + np.minimum(np.maximum(row, 0), height - 1) * width
        return flat + np.minimum(np.maximum(col, 0), width - 1), inside

    def can_stand(points, agent_ids):
        flat, inside = cells(points, agent_ids)
        return inside & allowed_flat[flat]

    positions = np.full((total_steps, n, 2), np.nan, dtype=np.float32)
    pos = np.zeros((n, 2))
    vel = np.zeros((n, 2))
    target = np.ones(n, dtype=np.int64)
    active = np.zeros(n, dtype=bool)
    deadline = np.zeros(n, dtype=np.int64)
    route_length = np.nansum(np.linalg.norm(np.diff(waypoints, axis=1), axis=2), axis=1)
    for step in range(total_steps):
        born = np.flatnonzero(spawn == step)
        if born.size:
            pos[born] = waypoints[born, 0]
            heading = waypoints[born, 1] - pos[born]
            vel[born] = preferred[born, None] * heading / np.linalg.norm(heading, axis=1, keepdims=True)
            target[born] = 1
            active[born] = True
            deadline[born] = step + (3 * route_length[born] / preferred[born] / dt).astype(np.int64) + int(20 / dt)
        ids = np.flatnonzero(active)
        if ids.size:
            p, v = pos[ids], vel[ids]
            goal = waypoints[ids, target[ids]]
            to_goal = goal - p
            goal_distance = np.linalg.norm(to_goal, axis=1, keepdims=True) + 1e-9
            e = to_goal / goal_distance
            force = (preferred[ids, None] * e - v) / tau[ids, None]

            diff = p[:, None, :] - p[None, :, :]
            dist = np.linalg.norm(diff, axis=2) + 1e-9
            away = diff / dist[..., None]
            cos_phi = -(away * e[:, None, :]).sum(axis=2)
            weight = anisotropy[ids, None] + (1 - anisotropy[ids, None]) * (1 + cos_phi) / 2
            magnitude = (
                strength[ids, None]
                * np.exp((radius[ids, None] + radius[None, ids] - dist) / reach_social[ids, None])
                * weight
            )
            magnitude[dist > 8.0] = 0.0
            np.fill_diagonal(magnitude, 0.0)
            force += (magnitude[..., None] * away).sum(axis=1)

            flat, _ = cells(p, ids)
            clearance = distance_flat[flat]
            force += (
                wall_strength[ids, None]
                * np.exp((radius[ids] - clearance) / wall_range[ids])[:, None]
                * normal_flat[flat]
            )
            force += rng.normal(0.0, 1.0, (ids.size, 2)) * noise[ids, None]
            force_norm = np.linalg.norm(force, axis=1, keepdims=True)
            force *= np.minimum(1.0, 10.0 / (force_norm + 1e-9))

            v = v + force * dt
            speed = np.linalg.norm(v, axis=1, keepdims=True)
            v *= np.minimum(1.0, 1.3 * preferred[ids, None] / (speed + 1e-9))
            new = p + v * dt
            blocked = np.flatnonzero(~can_stand(new, ids))
            if blocked.size:  # slide along the obstacle, else stay
                old_p, wanted, who = p[blocked], new[blocked], ids[blocked]
                slide_x = np.stack([wanted[:, 0], old_p[:, 1]], axis=1)
                slide_y = np.stack([old_p[:, 0], wanted[:, 1]], axis=1)
                ok_x, ok_y = can_stand(slide_x, who)[:, None], can_stand(slide_y, who)[:, None]
                new[blocked] = np.where(ok_x, slide_x, np.where(ok_y, slide_y, old_p))
                v[blocked] = (new[blocked] - old_p) / dt
            pos[ids], vel[ids] = new, v
            positions[step, ids] = new

            reached = np.linalg.norm(waypoints[ids, target[ids]] - new, axis=1) < reach[ids]
            target[ids] += reached
            done = (target[ids] >= num_waypoints[ids]) | (step >= deadline[ids])
            active[ids[done]] = False
            target[ids[done]] = 0
    return Simulation(positions, style_index, dt, round(warmup / dt))


def _resample(simulation: Simulation, fps: float, num_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Positions at the recording's frames (frames, agents, 2) and whether each frame lies between simulation steps."""
    sim_index = simulation.start_step + np.arange(num_frames) / fps / simulation.dt
    lower = np.floor(sim_index + 1e-9).astype(np.int64)
    upper = np.minimum(lower + 1, len(simulation.positions) - 1)
    w = (sim_index - lower)[:, None, None]
    resampled = (1 - w) * simulation.positions[lower] + w * simulation.positions[upper]
    exact = w[:, 0, 0] < 1e-6
    resampled[exact] = simulation.positions[lower[exact]]
    return resampled, ~exact


def _track_rows(positions: np.ndarray):
    """Track (agents renumbered from 0), agent and frame of every present position, sorted by agent then frame."""
    present = np.isfinite(positions[..., 0]).T  # (agents, frames)
    agent, frame = np.nonzero(present)
    track = np.unique(agent, return_inverse=True)[1]
    return track, agent, frame


def _bgr(color: tuple[int, int, int]) -> np.ndarray:
    return np.array(color, dtype=np.float32)


_CLASS_COLOURS = {
    SemanticClass.PAVEMENT: _bgr((178, 182, 186)),
    SemanticClass.ROAD: _bgr((78, 76, 74)),
    SemanticClass.BUILDING: _bgr((96, 110, 168)),
    SemanticClass.VEGETATION: _bgr((38, 96, 44)),
    SemanticClass.GRASS: _bgr((70, 150, 86)),
}


def render_reference(layout: Layout, rng: np.random.Generator) -> np.ndarray:
    """An aerial-looking BGR image of the layout: class colours, texture, dashed centre lines, striped crossings."""
    height, width = layout.mask.shape
    palette = np.zeros((len(SemanticClass) + 1, 3), dtype=np.float32)
    for cls, colour in _CLASS_COLOURS.items():
        palette[cls] = colour
    image = palette[layout.mask]
    texture = cv2.GaussianBlur(rng.normal(0, 1, (height, width)).astype(np.float32), (0, 0), 6) * 40
    image += texture[..., None] + rng.normal(0, 6, image.shape).astype(np.float32)

    mpp = layout.meters_per_pixel
    col_m = (np.arange(width) + 0.5) * mpp
    row_m = (np.arange(height) + 0.5) * mpp
    in_vertical_road = (np.abs(col_m[:, None] - layout.road_x[None]) <= layout.road_width / 2).any(axis=1)
    in_horizontal_road = (np.abs(row_m[:, None] - layout.road_y[None]) <= layout.road_width / 2).any(axis=1)
    on_vertical_line = (np.abs(col_m[:, None] - layout.road_x[None]) <= 0.1).any(axis=1)
    on_horizontal_line = (np.abs(row_m[:, None] - layout.road_y[None]) <= 0.1).any(axis=1)
    road = layout.mask == SemanticClass.ROAD
    dashes_rows = (row_m % 3.0 < 1.5)[:, None] & on_vertical_line[None, :]
    dashes_cols = (col_m % 3.0 < 1.5)[None, :] & on_horizontal_line[:, None]
    image[road & ~(in_vertical_road[None, :] & in_horizontal_road[:, None]) & (dashes_rows | dashes_cols)] = 225.0
    crossing = (layout.mask == SemanticClass.PAVEMENT) & (in_vertical_road[None, :] | in_horizontal_road[:, None])
    stripes = ((row_m[:, None] + col_m[None, :]) % 1.0) < 0.5
    image[crossing & stripes] = 235.0
    building = (layout.mask == SemanticClass.BUILDING).astype(np.uint8)
    edges = cv2.morphologyEx(building, cv2.MORPH_GRADIENT, np.ones((5, 5), np.uint8)) > 0
    image[edges] *= 0.6
    image = cv2.GaussianBlur(image, (3, 3), 0)
    return np.clip(image, 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class WorldConfig:
    """What `write_world` generates.

    Args:
        sdd_scenes (`dict[str, int]`): SDD scene name → number of videos (videos of a scene share its layout).
        sdd_layout (`LayoutConfig`): geometry of the SDD scenes.
        sdd_duration (`float`), sdd_fps (`float`): seconds and frame rate of each SDD video.
        ind_recordings (`tuple[str]`): inD recording ids; each gets its location's scene and `orthoPxToMeter`.
        ind_layout (`LayoutConfig`): geometry of the inD scenes (``meters_per_pixel`` is replaced by the location's
            background scale, ``orthoPxToMeter * 12``).
        ind_duration (`float`), ind_fps (`float`): seconds and frame rate of each inD recording.
        styles (`tuple[MotionStyle]`): the agent classes (inD gets those with an ``ind_class``).
        sim_dt (`float`), warmup (`float`): simulation step and the seconds simulated before a recording starts.
        scene_networks (`dict[str, dict[str, str]]`): per SDD scene, the labels that move on another network there
            (label → ``"pavement"`` or ``"road"``; the style may then also stand on that network's class). E.g.
            ``{"street": {"Pedestrian": "road"}}``: a shared street where pedestrians walk in the lanes. A scene's
            layout, videos and agents do not depend on the other scenes, so adding one leaves the rest unchanged.
    """

    sdd_scenes: dict[str, int] = field(default_factory=lambda: {"plaza": 2, "junction": 1})
    sdd_layout: LayoutConfig = LayoutConfig()
    sdd_duration: float = 120.0
    sdd_fps: float = 30.0
    ind_recordings: tuple[str, ...] = ("00", "07")
    ind_layout: LayoutConfig = LayoutConfig(size=(640, 480), road_width=7.0)
    ind_duration: float = 60.0
    ind_fps: float = 25.0
    styles: tuple[MotionStyle, ...] = DEFAULT_STYLES
    sim_dt: float = 0.1
    warmup: float = 30.0
    scene_networks: dict[str, dict[str, str]] = field(default_factory=dict)

    def __post_init__(self):
        labels = {style.label for style in self.styles}
        for scene, networks in self.scene_networks.items():
            if scene not in self.sdd_scenes:
                raise DataError(
                    f"WorldConfig.scene_networks: scene {scene!r} is not one of sdd_scenes {sorted(self.sdd_scenes)}"
                )
            for label, network in networks.items():
                if label not in labels:
                    raise DataError(
                        f"WorldConfig.scene_networks[{scene!r}]: label {label!r} is not a style; "
                        f"expected one of {sorted(labels)}"
                    )
                if network not in _NETWORK_CLASS:
                    raise DataError(
                        f"WorldConfig.scene_networks[{scene!r}][{label!r}]: expected one of {sorted(_NETWORK_CLASS)}, "
                        f"got {network!r}"
                    )

    def styles_in(self, scene: str) -> tuple[MotionStyle, ...]:
        """The styles as they move in SDD scene ``scene`` (same order as ``styles``)."""
        networks = self.scene_networks.get(scene, {})
        return tuple(
            replace(
                style,
                network=networks[style.label],
                valid_classes=tuple(sorted({*style.valid_classes, _NETWORK_CLASS[networks[style.label]]})),
            )
            if style.label in networks
            else style
            for style in self.styles
        )


_NETWORK_CLASS = {"pavement": SemanticClass.PAVEMENT, "road": SemanticClass.ROAD}

WORLDS = {
    "demo": WorldConfig(),
    "shared_street": WorldConfig(
        sdd_scenes={"plaza": 2, "junction": 1, "street": 1}, scene_networks={"street": {"Pedestrian": "road"}}
    ),
}
"""Named worlds (``data.synthetic_world``): ``demo`` is `make demo`'s; ``shared_street`` adds to it one scene,
``street``, a layout of its own where pedestrians walk in the right-hand lane of the roads (a scene-style shift:
the same walkers, another use of the same classes). Its plaza and junction files are the demo world's, byte for
byte."""


def _rng(seed: int, *names) -> np.random.Generator:
    """A generator for one named part of the world, independent of the other parts."""
    return np.random.default_rng([seed, *(zlib.crc32(str(name).encode()) for name in names)])


def _write_rows(path: Path, header: str | None, columns: list[np.ndarray], row_format: str) -> None:
    """Atomically write one ``row_format % row`` line per row of ``columns`` (after an optional header line)."""
    table = np.empty((len(columns[0]), len(columns)), dtype=object)
    for j, column in enumerate(columns):
        table[:, j] = column
    lines = [row_format % tuple(row) for row in table.tolist()]
    text = "\n".join(([header] if header is not None else []) + lines) + "\n"
    atomic_write(path, lambda handle: handle.write(text.encode()))


def _write_image(path: Path, image: np.ndarray) -> None:
    ok, encoded = cv2.imencode(path.suffix, image)
    if not ok:
        raise RuntimeError(f"could not encode {path}")
    atomic_write(path, lambda handle: handle.write(encoded.tobytes()))


def _write_sdd_video(video_dir: Path, layout: Layout, simulation: Simulation, styles, fps: float, duration: float):
    positions, generated = _resample(simulation, fps, round(duration * fps))
    track, agent, frame = _track_rows(positions)
    mpp = layout.meters_per_pixel
    centre = positions[frame, agent] / mpp
    style = simulation.style_index[agent]
    size = np.round(np.array([s.box for s in styles])[style] / mpp).astype(np.int64)
    height, width = layout.mask.shape
    top_left = np.round(centre - size / 2).astype(np.int64)
    top_left = np.clip(top_left, 0, np.array([width, height]) - 1 - size)
    bottom_right = top_left + size
    zeros = np.zeros_like(track)
    numbers = np.stack([track, *top_left.T, *bottom_right.T, frame, zeros, zeros, generated[frame]], axis=1)
    labels = np.array([f'"{s.label}"' for s in styles], dtype=object)[style]
    _write_rows(video_dir / "annotations.txt", None, [*numbers.T, labels], "%d %d %d %d %d %d %d %d %d %s")
    return np.bincount(style, minlength=len(styles))


_IND_TRACK_COLUMNS = (
    "recordingId,trackId,frame,trackLifetime,xCenter,yCenter,heading,width,length,xVelocity,yVelocity,"
    "xAcceleration,yAcceleration,lonVelocity,latVelocity,lonAcceleration,latAcceleration"
)
_IND_META_COLUMNS = "recordingId,trackId,initialFrame,finalFrame,numFrames,width,length,class"
_IND_RECORDING_COLUMNS = (
    "recordingId,locationId,frameRate,speedLimit,weekday,startTime,duration,numTracks,numVehicles,numVRUs,"
    "latLocation,lonLocation,xUtmOrigin,yUtmOrigin,orthoPxToMeter"
)


def _row_derivative(values: np.ndarray, track: np.ndarray, fps: float) -> np.ndarray:
    """Per-row time derivative within each track (forward difference, backward at a track's last row)."""
    forward = np.zeros_like(values)
    forward[:-1] = (values[1:] - values[:-1]) * fps
    same_next = np.zeros(len(track), dtype=bool)
    same_next[:-1] = track[1:] == track[:-1]
    same_previous = np.zeros(len(track), dtype=bool)
    same_previous[1:] = same_next[:-1]
    backward = np.zeros_like(values)
    backward[1:] = forward[:-1]
    return np.where(same_next[:, None], forward, np.where(same_previous[:, None], backward, 0.0))


def _write_ind_recording(
    data_dir: Path,
    recording: str,
    location,
    background: np.ndarray,
    layout: Layout,
    simulation: Simulation,
    styles,
    fps: float,
    duration: float,
):
    num_frames = round(duration * fps)
    in_ind = np.array([s.ind_class is not None for s in styles])[simulation.style_index]
    positions, _ = _resample(simulation, fps, num_frames)
    positions = positions[:, in_ind]
    style_of_agent = simulation.style_index[in_ind]
    track, agent, frame = _track_rows(positions)
    style = style_of_agent[agent]
    xy = positions[frame, agent].astype(np.float64) * np.array([1.0, -1.0])  # inD: y up, image top-left origin
    velocity = _row_derivative(xy, track, fps)
    acceleration = _row_derivative(velocity, track, fps)
    heading = np.arctan2(velocity[:, 1], velocity[:, 0])
    cos, sin = np.cos(heading), np.sin(heading)

    def lon_lat(vector):
        return vector[:, 0] * cos + vector[:, 1] * sin, -vector[:, 0] * sin + vector[:, 1] * cos

    vehicle = np.array([s.vehicle_size for s in styles])[style]
    first_row = np.r_[0, np.flatnonzero(np.diff(track)) + 1]
    lifetime = frame - np.repeat(frame[first_row], np.diff(np.r_[first_row, len(track)]))
    rec = int(recording)
    tracks = [
        np.full(len(track), rec),
        track,
        frame,
        lifetime,
        *xy.T,
        np.degrees(heading) % 360.0,
        *vehicle.T,
        *velocity.T,
        *acceleration.T,
        *lon_lat(velocity),
        *lon_lat(acceleration),
    ]
    _write_rows(data_dir / f"{recording}_tracks.csv", _IND_TRACK_COLUMNS, tracks, ",".join(["%d"] * 4 + ["%.5f"] * 13))

    last_row = np.r_[first_row[1:] - 1, len(track) - 1]
    classes = np.array([str(s.ind_class) for s in styles], dtype=object)[style[first_row]]
    meta = [
        np.full(len(first_row), rec),
        track[first_row],
        frame[first_row],
        frame[last_row],
        last_row - first_row + 1,
        *vehicle[first_row].T,
        classes,
    ]
    _write_rows(data_dir / f"{recording}_tracksMeta.csv", _IND_META_COLUMNS, meta, "%d,%d,%d,%d,%d,%.5f,%.5f,%s")

    num_vru = int(np.isin(classes.astype(str), ["pedestrian", "bicycle"]).sum())
    recording_meta = (
        f"{rec},{location.location_id},{fps:.5f},13.88889,monday,8,{num_frames / fps:.5f},{len(classes)},"
        f"{len(classes) - num_vru},{num_vru},0.0,0.0,0.0,0.0,{location.ortho_px_to_meter!r}"
    )
    text = f"{_IND_RECORDING_COLUMNS}\n{recording_meta}\n"
    atomic_write(data_dir / f"{recording}_recordingMeta.csv", lambda handle: handle.write(text.encode()))
    _write_image(data_dir / f"{recording}_background.png", background)
    return np.bincount(style, minlength=len(styles))


def write_world(out: str | os.PathLike, seed: int = 0, config: WorldConfig | None = None) -> dict[str, Path]:
    """Generate the world and write it under ``out`` in the real formats.

    Writes ``out/sdd/annotations/<scene>/video<N>/{annotations.txt,reference.jpg}``, ``out/sdd/masks/
    <scene>_<N>_mask.png`` and ``out/sdd/estimated_scales.yaml`` (SDD layout), ``out/ind/data/XX_{tracks,
    tracksMeta,recordingMeta}.csv`` and ``XX_background.png`` (inD layout) with ``out/ind/masks/<scene>_mask.png``
    (Y-Net's ``{scene}_mask.png`` naming; real inD has no masks), and ``out/world.json`` (seed, config
    and the number of tracks per style). The same ``seed`` and ``config`` give byte-identical files.
    Returns the SDD and inD roots, for ``sdd.load_windows`` and ``ind.load_windows``.
    """
    from .ind import location_of_recording  # the inD reader owns the recording → location table

    config = config or WorldConfig()
    out = Path(out)
    check_world_folder(out)
    styles = config.styles
    sdd_root, ind_root = out / "sdd", out / "ind"
    summary: dict[str, dict[str, int]] = {}
    scales: dict[str, dict[str, dict[str, float]]] = {}

    def counts(per_style):
        return {s.label: int(c) for s, c in zip(styles, per_style)}

    for scene, num_videos in config.sdd_scenes.items():
        layout = generate_layout(config.sdd_layout, _rng(seed, "sdd", scene, "layout"))
        for video in range(num_videos):
            rng = _rng(seed, "sdd", scene, video)
            video_dir = sdd_root / "annotations" / scene / f"video{video}"
            _write_image(video_dir / "reference.jpg", render_reference(layout, rng))
            _write_image(sdd_root / "masks" / f"{scene}_{video}_mask.png", layout.mask)
            scene_styles = config.styles_in(scene)
            simulation = simulate(layout, scene_styles, config.sdd_duration, rng, config.sim_dt, config.warmup)
            per_style = _write_sdd_video(
                video_dir, layout, simulation, scene_styles, config.sdd_fps, config.sdd_duration
            )
            summary[f"sdd/{scene}_{video}"] = counts(per_style)
            scales.setdefault(scene, {})[f"video{video}"] = {"scale": layout.meters_per_pixel, "certainty": 1.0}
    scales_text = "".join(
        f"{scene}:\n"
        + "".join(
            f"   {v}:\n      scale: {s['scale']}\n      certainty: {s['certainty']}\n" for v, s in videos.items()
        )
        for scene, videos in scales.items()
    )
    atomic_write(sdd_root / "estimated_scales.yaml", lambda handle: handle.write(scales_text.encode()))

    ind_layouts: dict[str, tuple[Layout, np.ndarray]] = {}
    for recording in config.ind_recordings:
        location = location_of_recording(int(recording))
        if location.scene not in ind_layouts:
            layout_config = replace(config.ind_layout, meters_per_pixel=location.ortho_px_to_meter * 12)
            layout = generate_layout(layout_config, _rng(seed, "ind", location.scene, "layout"))
            ind_layouts[location.scene] = (layout, render_reference(layout, _rng(seed, "ind", location.scene)))
            _write_image(ind_root / "masks" / f"{location.scene}_mask.png", layout.mask)
        layout, background = ind_layouts[location.scene]
        rng = _rng(seed, "ind", recording)
        simulation = simulate(layout, styles, config.ind_duration, rng, config.sim_dt, config.warmup)
        per_style = _write_ind_recording(
            ind_root / "data",
            recording,
            location,
            background,
            layout,
            simulation,
            styles,
            config.ind_fps,
            config.ind_duration,
        )
        summary[f"ind/{recording}"] = counts(per_style)
    written = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()) + [WORLD_MARKER]
    record = {"seed": seed, "config": asdict(config), "tracks_per_style": summary, "files": sorted(set(written))}
    save_json(out / WORLD_MARKER, record)
    return {"sdd": sdd_root, "ind": ind_root}


WORLD_MARKER = "world.json"


def world_matches(out: str | os.PathLike, seed: int, config: WorldConfig) -> bool:
    """Whether the world in ``out`` (its ``world.json``) was written by ``write_world(out, seed, config)``. A field
    the record lacks (a world written before the field existed) counts as that field's default."""
    record = json.loads((Path(out) / WORLD_MARKER).read_text())
    as_json = json.loads(json.dumps(asdict(config)))
    defaults = json.loads(json.dumps(asdict(WorldConfig())))
    return record.get("seed") == seed and {**defaults, **record.get("config", {})} == as_json


def check_world_folder(out: Path) -> None:
    """Refuse to write a world into a folder holding anything a world writer did not create (real data, say).

    ``out`` may be absent, empty, or a world written before (its ``world.json`` lists every file, and nothing else
    is there). Raises ``FileExistsError`` naming the folder and a file that is not the world's.
    """
    if not out.exists():
        return
    if not out.is_dir():
        raise FileExistsError(f"{out} is a file; the synthetic world needs a new or empty folder")
    present = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    if not present:
        return
    marker = out / WORLD_MARKER
    try:
        owned = set(json.loads(marker.read_text()).get("files", ())) if marker.is_file() else set()
    except (OSError, ValueError):
        owned = set()
    foreign = [name for name in present if name not in owned]
    if foreign:
        raise FileExistsError(
            f"{out} holds files the synthetic world did not write (e.g. {out / foreign[0]}, {len(foreign)} in all); "
            "refusing to write into it. Choose a new or empty folder (data.root of a 'synthetic' experiment)."
        )
