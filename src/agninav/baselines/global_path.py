"""A global path on the scene's 2D occupancy at the robot's H_max, and a carrot to follow it.

The map-based baselines (ORB-SLAM3 + the project's DWA) plan once per trial on the known map, as a ROS
navigation stack plans on a pre-built map: :func:`grid_path` runs A* (8-connected) over the 5 cm grid of
:func:`agninav.evaluate.routes.passable` (clearance of each cell centre to every obstacle reaching into
[0, H_max], exact), the obstacles inflated by W/2 + :data:`~agninav.evaluate.routes.PASSAGE_MARGIN_M` (the
route rule, so every benchmark route has such a path), and each step costs its length times
1 + ``clearance_weight`` (1 - clearance / ``soft_clearance_m``) where the clearance is below ``soft_clearance_m``
(a costmap's inflation decay: the path keeps off walls where it can, so the footprint's corners, which reach
beyond W/2, keep off them too). :func:`carrot` picks the point of that path the local planner steers to.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from agninav.config import Embodiment
from agninav.errors import ConfigError, InputError
from agninav.evaluate.routes import GRID_M, PASSAGE_MARGIN_M, passable
from agninav.sim.collision import CollisionWorld
from agninav.sim.scene import Scene

_NEIGHBOURS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


@dataclass(frozen=True)
class GlobalPathConfig:
    """Costs of the A* global path (:func:`grid_path`)."""

    soft_clearance_m: float = 0.0
    """Clearance below which a cell costs more, metres; 0 = the footprint's circumscribed radius + 0.15 m."""
    clearance_weight: float = 2.0
    """Extra cost per metre of path, at zero clearance (falls linearly to 0 at ``soft_clearance_m``)."""
    spacing_m: float = 0.10
    """Spacing of the returned path's points, metres."""

    def __post_init__(self) -> None:
        for name, ok in (
            ("soft_clearance_m", self.soft_clearance_m >= 0.0),
            ("clearance_weight", self.clearance_weight >= 0.0),
            ("spacing_m", self.spacing_m > 0.0),
        ):
            if not ok:
                raise ConfigError(f"GlobalPathConfig.{name} = {getattr(self, name)!r}: must be >= 0 (spacing > 0)")


def astar(cost: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> list[tuple[int, int]] | None:
    """Cheapest 8-connected path of grid cells from ``start`` to ``goal`` (row, column), or None.

    Args:
        cost: (H, W) cost per unit length of each cell, >= 1 where passable, inf where not; a step between two
            cells costs its length (1 or sqrt 2) times the mean of their costs.
    """
    cost = np.asarray(cost, dtype=np.float64)
    h, w = cost.shape
    for name, cell in (("start", start), ("goal", goal)):
        if not (0 <= cell[0] < h and 0 <= cell[1] < w) or not np.isfinite(cost[cell]):
            raise InputError(f"astar: {name} cell {cell} is outside the grid or not passable")
    if np.nanmin(cost) < 1.0:
        raise InputError("astar: costs must be >= 1 (the straight-line heuristic must not overestimate)")
    gy, gx = goal

    def heuristic(r: int, c: int) -> float:  # octile distance, admissible for costs >= 1
        dr, dc = abs(r - gy), abs(c - gx)
        return max(dr, dc) + (math.sqrt(2) - 1) * min(dr, dc)

    best = np.full(cost.shape, np.inf)
    parent = np.full((*cost.shape, 2), -1, np.int32)
    best[start] = 0.0
    heap = [(heuristic(*start), 0.0, start)]
    while heap:
        _, g, (r, c) = heapq.heappop(heap)
        if (r, c) == goal:
            path = [goal]
            while path[-1] != start:
                path.append(tuple(int(i) for i in parent[path[-1]]))
            return path[::-1]
        if g > best[r, c]:
            continue
        for dr, dc in _NEIGHBOURS:
            rr, cc = r + dr, c + dc
            if not (0 <= rr < h and 0 <= cc < w) or not np.isfinite(cost[rr, cc]):
                continue
            step = (math.sqrt(2) if dr and dc else 1.0) * 0.5 * (cost[r, c] + cost[rr, cc])
            if g + step < best[rr, cc]:
                best[rr, cc] = g + step
                parent[rr, cc] = (r, c)
                heapq.heappush(heap, (g + step + heuristic(rr, cc), g + step, (rr, cc)))
    return None


def _resample(points: np.ndarray, spacing: float) -> np.ndarray:
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    if along[-1] <= 0.0:
        return points[:1]
    s = np.append(np.arange(0.0, along[-1], spacing), along[-1])
    return np.stack([np.interp(s, along, points[:, 0]), np.interp(s, along, points[:, 1])], 1)


def grid_path(
    scene: Scene,
    world: CollisionWorld,
    embodiment: Embodiment,
    start: tuple[float, float],
    goal: tuple[float, float],
    config: GlobalPathConfig | None = None,
) -> np.ndarray:
    """The A* path from ``start`` to ``goal`` (world frame, metres) at the robot's H_max (module docstring).

    Returns:
        (N, 2) float64 world points about ``config.spacing_m`` apart, from ``start`` to ``goal`` through the
        centres of the cells A* chose.

    Raises:
        InputError: when no path exists (start or goal not passable for this footprint, or apart).
    """
    config = config or GlobalPathConfig()
    clearance, _ = passable(world, scene, embodiment)
    needed = embodiment.half_width + PASSAGE_MARGIN_M
    reach = math.hypot(max(embodiment.l1, embodiment.l2), embodiment.half_width)
    soft = config.soft_clearance_m or reach + 0.15
    penalty = config.clearance_weight * np.clip(1.0 - clearance / soft, 0.0, None)
    cost = np.where(clearance >= needed, 1.0 + penalty, np.inf)
    x0, y0, _, _ = scene.bounds
    free = np.argwhere(np.isfinite(cost))
    if not len(free):
        raise InputError(f"grid_path: no cell of the scene has clearance {needed:.2f} m for this footprint")
    centres = np.stack([x0 + (free[:, 1] + 0.5) * GRID_M, y0 + (free[:, 0] + 0.5) * GRID_M], 1)

    def cell(xy) -> tuple[int, int]:  # the nearest passable cell (a start beside the inflated wall snaps off it)
        i = int(np.argmin(np.linalg.norm(centres - np.asarray(xy, np.float64), axis=1)))
        return int(free[i, 0]), int(free[i, 1])

    cells = astar(cost, cell(start), cell(goal))
    if cells is None:
        raise InputError(f"grid_path: no path from {tuple(start)} to {tuple(goal)} at clearance {needed:.2f} m")
    rc = np.array(cells, np.float64)
    points = np.stack([x0 + (rc[:, 1] + 0.5) * GRID_M, y0 + (rc[:, 0] + 0.5) * GRID_M], 1)
    points = np.concatenate([[start], points, [goal]]).astype(np.float64)
    return _resample(points, config.spacing_m)


def carrot(
    path: np.ndarray, xy: tuple[float, float], lookahead_m: float, after: int = 0, window_m: float = 2.0
) -> tuple[int, np.ndarray]:
    """The point of ``path`` to steer to from ``xy``: ``lookahead_m`` along the path past the path point nearest
    to ``xy``, searched from index ``after`` to ``window_m`` of path beyond it (so that a path passing near
    itself is not short-cut, and the carrot never moves back).

    Returns:
        (index of the nearest point, to pass as ``after`` next time; (2,) the carrot, world metres; the
        path's end when it is nearer than the lookahead).
    """
    path = np.asarray(path, dtype=np.float64)
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    end = int(np.searchsorted(along, along[after] + window_m, side="right"))
    rest = path[after : max(end, after + 1)]
    nearest = after + int(np.argmin(np.linalg.norm(rest - np.asarray(xy, np.float64), axis=1)))
    along = along[nearest:] - along[nearest]
    target = int(np.searchsorted(along, lookahead_m))
    return nearest, path[min(nearest + target, len(path) - 1)].copy()
