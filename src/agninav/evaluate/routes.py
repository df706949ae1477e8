"""Held-out scenes and the routes of the closed-loop trials.

Scenes: :func:`agninav.sim.generate.generate_scene` with seeds from :data:`HELD_OUT_SEED_BASE` up. The
synthetic-data generator draws its scene seeds below 2**31 (:func:`agninav.sim.synth.plan`), so no trial
scene is ever a training scene. Layouts cycle through room, office, lab, corridor and junction.

A route is a start pose and a goal for one robot in one scene: 4-10 m apart (straight line), both with
room for the robot, and connected by a path the robot can drive at the safety shield's clearance, so no
trial is unsolvable by construction. The rule (:func:`passable`): every 5 cm cell centre of the path keeps
W/2 + :data:`PASSAGE_MARGIN_M` from every obstacle that reaches into [0, H_max], distances exact (shapely,
to the obstacles' outlines and the scene's bounds); the margin is the shield's own 3 cm plus half a cell's
diagonal, the most a straight move between two neighbouring centres comes nearer to an obstacle than its
ends (distance is 1-Lipschitz). A disc of radius W/2 + 3 cm then fits all along the path, and so does the
footprint driven straight along it (the rectangle is 2 W/2 wide). Turning is not checked: in place, the
corners sweep a circle of radius sqrt(max(L1, L2)^2 + (W/2)^2), 0.435 m for DMR3 against its W/2 of 0.40 m.

A tall and a short robot get different routes in the same scene: what blocks one may not block the other.
Among candidate routes the one passing most overhanging and low-lying objects is kept, so the trials test
what column-min labels are for. The start has 0.5 m of room beyond the footprint's reach, faces the goal
within +-30 deg, and has at least 1 m free straight ahead (the robot does not start beside an obstacle its
camera never saw, nor with its camera against a chair). With the camera's floor blind range given
(``blind_m``), the strip ahead of the start as wide as the footprint (5 cm more each side) is free to 5 cm
beyond it: a camera does not see a cable nearer than that range, so one lying there at the start would be
driven over unseen (a tall robot's camera, DMR5's at 0.90 m, is blind to 1.43 m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import shapely
from shapely.strtree import STRtree

from agninav.config import Embodiment
from agninav.errors import ConfigError
from agninav.planner.shield import ShieldConfig
from agninav.sim.collision import CollisionWorld, Pose2D
from agninav.sim.generate import generate_scene
from agninav.sim.scene import Scene

HELD_OUT_SEED_BASE = 2**31
"""Trial scenes use seeds from here up; training scenes use seeds below it."""
TRIAL_LAYOUTS = ("room", "office", "lab", "corridor", "junction")
GRID_M = 0.05
PASSAGE_MARGIN_M = ShieldConfig.margin_m + GRID_M * math.sqrt(0.5)
"""Clearance beyond W/2 that every cell centre of a route's path keeps, metres (the module docstring)."""
ROUTE_LENGTH_M = (4.0, 10.0)
START_VIEW_M = 1.0
START_ROOM_M = 0.5
"""Extra clearance around the start: a camera does not see the floor within ~1 m of the robot, so a robot
started beside an obstacle it never saw would test the start, not perception."""
_CANDIDATES = 24
_HAZARD_NEAR_M = 0.5


@dataclass(frozen=True)
class Route:
    """One trial's task: a start pose and a goal (world frame, metres) in a held-out scene."""

    scene_index: int
    start: Pose2D
    goal: tuple[float, float]
    hazards_near: int
    """Overhanging and low-lying objects within 0.5 m of the straight start-goal line."""

    @property
    def length_m(self) -> float:
        """Straight-line start-goal distance, metres."""
        return math.hypot(self.goal[0] - self.start.x, self.goal[1] - self.start.y)


def held_out_scene(index: int, seed: int = 0) -> Scene:
    """Trial scene ``index`` of a benchmark seeded ``seed`` (the same for every robot and method)."""
    layout = TRIAL_LAYOUTS[index % len(TRIAL_LAYOUTS)]
    scene_seed = HELD_OUT_SEED_BASE + seed * 100_003 + index
    return generate_scene(scene_seed, layout, scene_id=f"trial{index:03d}-{layout}")


def passable(world: CollisionWorld, scene: Scene, embodiment: Embodiment) -> tuple[np.ndarray, np.ndarray]:
    """(clearance in metres of each 5 cm cell, connected-component label of the passable cells).

    Rows run along y from the scene's lower bound, columns along x; a cell's clearance is the exact distance
    of its centre to the nearest obstacle reaching into [0, H_max] or to the scene's bounds (0 inside an
    obstacle); it is passable when that is at least W/2 + :data:`PASSAGE_MARGIN_M`.
    """
    x0, y0, x1, y1 = scene.bounds
    shape = (math.ceil((y1 - y0) / GRID_M), math.ceil((x1 - x0) / GRID_M))
    x, y = np.meshgrid(x0 + (np.arange(shape[1]) + 0.5) * GRID_M, y0 + (np.arange(shape[0]) + 0.5) * GRID_M)
    clearance = np.minimum.reduce([x - x0, x1 - x, y - y0, y1 - y])  # the scene's bounds are walls
    blocking = world.polygons[world.z_min <= embodiment.h_max]
    if len(blocking):
        centres = shapely.points(x.ravel(), y.ravel())
        _, distance = STRtree(blocking).query_nearest(centres, return_distance=True, all_matches=False)
        clearance = np.minimum(clearance, distance.reshape(shape))
    passable_cells = (clearance >= embodiment.half_width + PASSAGE_MARGIN_M).astype(np.uint8)
    _, labels = cv2.connectedComponents(passable_cells, connectivity=8)
    return clearance, labels


def plan_route(
    scene: Scene,
    world: CollisionWorld,
    embodiment: Embodiment,
    rng: np.random.Generator,
    index: int,
    blind_m: float = 0.0,
) -> Route | None:
    """A route for ``embodiment`` in ``scene`` (see the module docstring; ``blind_m``: the camera's floor blind
    range, metres), or None when the scene has none."""
    x0, y0, _, _ = scene.bounds
    clearance, labels = passable(world, scene, embodiment)
    reach = max(embodiment.l1, embodiment.l2, embodiment.half_width) + 0.1
    rows, cols = np.nonzero((labels > 0) & (clearance >= reach))
    if len(rows) < 2:
        return None
    points = np.stack([x0 + (cols + 0.5) * GRID_M, y0 + (rows + 0.5) * GRID_M], 1)
    component = labels[rows, cols]
    roomy = clearance[rows, cols] >= reach + START_ROOM_M
    hazards = [
        polygon
        for polygon, p in zip(world.polygons, scene.primitives, strict=True)
        if p.hazard in ("overhanging", "low-lying") and p.semantic != "ceiling"
    ]
    tree = shapely.STRtree(hazards) if hazards else None
    best, candidates = None, 0
    for _ in range(_CANDIDATES * 20):
        i, j = rng.integers(len(points), size=2)
        start, goal = points[i], points[j]
        length = np.linalg.norm(goal - start)
        if not roomy[i] or component[i] != component[j] or not ROUTE_LENGTH_M[0] <= length <= ROUTE_LENGTH_M[1]:
            continue
        heading = math.atan2(goal[1] - start[1], goal[0] - start[0]) + rng.uniform(-math.pi / 6, math.pi / 6)
        pose = Pose2D(float(start[0]), float(start[1]), float(heading))
        ahead_m = max(embodiment.l1, blind_m) + 0.05
        padded = Embodiment(embodiment.h_max, ahead_m, embodiment.l2 + 0.05, embodiment.half_width + 0.05)
        if world.collides(pose, padded):
            continue
        ahead, _ = world.ray_cast((pose.x, pose.y), np.array([pose.yaw]), (0.0, embodiment.h_max))
        if ahead[0] < START_VIEW_M:  # a route starts with the way ahead in view, not facing a chair back
            continue
        near = 0
        if tree is not None:
            line = shapely.LineString([start, goal]).buffer(_HAZARD_NEAR_M)
            near = len(tree.query(line, predicate="intersects"))
        if best is None or near > best.hazards_near:
            best = Route(index, pose, (float(goal[0]), float(goal[1])), near)
        candidates += 1
        if candidates == _CANDIDATES:
            break
    return best


def trial_routes(embodiment: Embodiment, n: int, seed: int = 0, robot: str = "", blind_m: float = 0.0) -> list[Route]:
    """The first ``n`` routes of a benchmark for one robot: route i in held-out scene i, or the next scene
    that has a route for this robot (``blind_m``: its camera's floor blind range, metres; 0 for none).

    Raises:
        ConfigError: when 5 n scenes in a row give no route (a robot too wide for indoor scenes).
    """
    routes, index = [], 0
    while len(routes) < n:
        if index >= 5 * n + 10:
            raise ConfigError(f"robot {robot or embodiment}: found {len(routes)} of {n} routes in {index} scenes")
        scene = held_out_scene(index, seed)
        rng = np.random.default_rng([seed, index, *robot.encode()])
        route = plan_route(scene, CollisionWorld(scene), embodiment, rng, index, blind_m)
        if route is not None:
            routes.append(route)
        index += 1
    return routes
