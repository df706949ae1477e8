"""Subgoals over the scan memory: the way around what the robot knows, for a policy that sees the goal as a
straight line.

DRL-DCLP steers toward the goal it is given and around what its scan and memory ring show. When the goal
lies behind a wall or a row of furniture that fills the view, every direction it sees leads away from the
goal, and the policy dithers in front of the obstacle (a local minimum; replays in docs/benchmark.md). A
Nav2-style stack has a global planner for this; a mapless local planner can still plan over what it
remembers. :meth:`SubgoalPlanner.subgoal` rasterises the memory's points (and so the latest scan) into an
egocentric occupancy grid, keeps the cells whose clearance leaves the robot's half width (OpenCV distance
transform), treats never-seen cells as free (optimistic: the robot finds out as it goes), and computes the
geodesic distance of every cell to the goal (SciPy's Dijkstra on the 8-connected grid). When the straight
line to the goal is clear in that grid the goal passes unchanged. Otherwise the policy is given a goal in
the direction of the point ``lookahead_m`` along the shortest path, at the path's length: the way around,
at the distance the robot still has to go. With no known path (the goal walled off in the grid) the goal
passes unchanged.

A perception network's scan memory holds phantom points as well as obstacles, so a plan over it may send
a robot that was doing well on a detour. :meth:`SubgoalPlanner.guide` therefore plans only for a robot
that is stalled: one that has not come ``progress_m`` nearer the goal in the last ``stall_s``, or one the
safety shield has just held (it had to back the robot up: the policy drove into a gap or a corner its body
does not fit, and left to itself drives straight back in). It then follows subgoals until it is
``progress_m`` nearer the goal than when they began, or for at most ``follow_s``, and goes back to the goal
itself. The grid's cells are 5 cm and a path keeps the shield's margin beyond W/2, so a gap the shield
would hold the robot in is no way. Where the body fits only driving straight (nearer an obstacle than the
circle its corners sweep turning in place), a metre of path costs ``turn_cost`` metres, as nav2's costmap
inflates between the inscribed and the circumscribed radius: a long or wide body is led the way round rather
than into a corner it cannot turn out of (the closed loop's DMR2 at the end of a cable, docs/results).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from agninav.errors import ConfigError

_NEIGHBOURS = ((0, 1), (1, 0), (1, 1), (1, -1))
"""Half of the 8-neighbourhood (the graph is undirected)."""


@dataclass(frozen=True)
class SubgoalConfig:
    """Parameters of the grid and the path (base frame: x forward, y left, metres)."""

    cell_m: float = 0.05
    """Grid cell side, metres (fine enough for the gaps the closed-loop routes keep: W/2 + 6.5 cm)."""
    extent_m: float = 5.0
    """The grid spans [-extent, extent] in x and y around the robot (the scan's 5 m range)."""
    clearance_m: float = 0.03
    """Room a path keeps beyond the robot's half width W/2 (and half a cell), metres: the safety shield's
    margin (:attr:`agninav.planner.shield.ShieldConfig.margin_m`), which holds a robot that comes nearer."""
    turn_cost: float = 5.0
    """Cost per metre, relative to open floor, of a passable cell nearer an obstacle than the footprint's
    circumscribed radius (its corners when it turns in place) plus ``clearance_m``: the body fits there driving
    straight but may not turn (nav2's inscribed / circumscribed inflation). A path takes such cells only where
    the way round open floor is this many times longer; 1 plans with the half width alone."""
    lookahead_m: float = 1.0
    """How far along the path the subgoal's direction is taken, metres."""
    stall_s: float = 5.0
    progress_m: float = 0.5
    """A robot that has not come ``progress_m`` nearer the goal in ``stall_s`` seconds is stalled and follows
    subgoals until it is ``progress_m`` nearer than when it began to."""
    follow_s: float = 20.0
    """Longest a robot follows subgoals before it is given the goal itself again, seconds."""
    spin_above_deg: float = 60.0
    """When a stall begins with the (sub)goal more than this off the heading, the planner first turns in place
    toward it (:class:`agninav.planner.local.LocalPlanner`; nav2's Spin recovery), degrees. The policy, given a
    goal beside or behind it next to an obstacle, creeps and turns at a fraction of its yaw rate."""
    spin_until_deg: float = 15.0
    """The turn in place ends when the (sub)goal is within this of the heading, degrees."""
    spin_max_s: float = 8.0
    """Longest turn in place, seconds (it also ends when the safety shield refuses it)."""
    side_switch_m: float = 0.5
    """Hysteresis between the two ways round: while a robot follows subgoals, a way that passes the other side
    of the line to the goal than the last subgoal's must be this much shorter (path metres, turn cost counted) to
    be taken. Without it the subgoal flipped between two ways of near-equal length around a box as the robot
    moved, and the robot chattered in front of it (the closed loop's DMR1 and DMR2 in scene 13, docs/results)."""
    side_radius_m: float = 0.5
    """The way's side is that of the cell this far from the robot through which it leaves, metres."""
    close_gaps: bool = False
    """Show the policy a wall across every gap between two obstacle points nearer each other than the body's
    width plus ``clearance_m`` (:func:`closed_gaps`), within ``gaps_within_m`` of the robot: gaps the body
    cannot pass (the grid treats them as no way); the shield keeps checking the real points only. DRL-DCLP,
    trained in worlds without such layouts, steered a 0.8 m wide body again and again at the 0.72 m between a
    table leg and a pillar (the closed loop's DMR3). Off: in the closed loop it freed such trials and lost as
    many elsewhere, with more collisions (a tie; docs/results/closed-loop-2026-12-24-gaps.md)."""
    gaps_within_m: float = 2.5
    """How far from the robot gaps are closed, metres."""
    replan: Literal["stalled", "always"] = "stalled"
    """When the policy is given the way around rather than the goal: ``stalled`` (a stalled or held robot, for
    ``follow_s`` at most), or ``always`` (every step whose straight line to the goal is blocked in the grid, as
    nav2's planner feeds its controller; the stall still starts the turn in place)."""

    def __post_init__(self) -> None:
        if self.replan not in ("stalled", "always"):
            raise ConfigError(f"replan = {self.replan!r}: must be 'stalled' or 'always'")


def closed_gaps(points: np.ndarray, footprint, clearance_m: float, within_m: float, spacing_m: float) -> np.ndarray:
    """(Q, 2) points along every segment between two of ``points`` that are nearer each other than the body's
    width plus ``clearance_m`` (a gap it cannot pass), every ``spacing_m``; segments that reach within
    ``clearance_m`` of the footprint are left open (the robot stands in that gap and must be able to leave it).

    Args:
        points: (P, 2) obstacle points, base frame (x forward, y left), metres.
        footprint: (L1, L2, W/2), metres.
        clearance_m: room the body needs beyond its width, metres.
        within_m: only points this near the robot are joined, metres.
        spacing_m: the points are first thinned to one per cell of this side, and segments sampled as finely.
    """
    l1, l2, half_width = (float(f) for f in footprint)
    points = np.asarray(points, np.float64).reshape(-1, 2)
    points = points[np.hypot(points[:, 0], points[:, 1]) <= within_m]
    if len(points) < 2:
        return np.zeros((0, 2))
    _, first = np.unique(np.floor(points / spacing_m), axis=0, return_index=True)
    points = points[first]  # real points, one per cell: a segment along a surface stays on it
    width = 2.0 * half_width + clearance_m
    tree = cKDTree(points)
    pairs = tree.query_pairs(width, output_type="ndarray")
    a, b = points[pairs[:, 0]], points[pairs[:, 1]]
    # A segment whose middle is near an obstacle point runs along a surface (or across a nook the body does not
    # fit either): nothing to close. One across free floor is a gap.
    keep = tree.query((a + b) / 2)[0] > 2.0 * spacing_m
    a, b = a[keep], b[keep]
    t = np.linspace(0.0, 1.0, max(2, math.ceil(width / spacing_m) + 1))[None, :, None]
    samples = a[:, None] + t * (b - a)[:, None]  # (pairs, samples, 2)
    x, y = samples[..., 0], samples[..., 1]
    on_robot = (x > -l2 - clearance_m) & (x < l1 + clearance_m) & (np.abs(y) < half_width + clearance_m)
    return samples[~on_robot.any(axis=1)].reshape(-1, 2)


class SubgoalPlanner:
    """Egocentric grid planner over obstacle points for one robot (see the module docstring).

    Args:
        config: grid, path and stall parameters.
        dt: period of the calls to :meth:`guide`, seconds.
    """

    def __init__(self, config: SubgoalConfig | None = None, dt: float = 0.1) -> None:
        self.config = c = config or SubgoalConfig()
        self.size = round(2 * c.extent_m / c.cell_m)
        centres = (np.arange(self.size) + 0.5) * c.cell_m - c.extent_m
        self.cx, self.cy = np.meshgrid(centres, centres, indexing="xy")  # (row = y, column = x)
        self.window = round(c.stall_s / dt) + 1  # distances spanning stall_s
        self.follow_steps = max(1, round(c.follow_s / dt))
        self.reset()

    def reset(self) -> None:
        """Forget the progress history (a new start or goal)."""
        self.distances: deque[float] = deque(maxlen=self.window)
        self.following = 0
        """Steps spent following subgoals so far (0: given the goal itself)."""
        self.began_at = math.inf
        self.side = 0
        """Side of the line to the goal (1 left, -1 right, 0 none yet) of the way the last subgoal took."""

    def guide(self, points: np.ndarray, goal: np.ndarray, footprint, held: bool = False) -> np.ndarray:
        """The goal to give the policy this step: :meth:`subgoal` while the robot is stalled or after the
        shield held it (``held``; see the module docstring), ``goal`` itself otherwise. Call once per control
        period; the other arguments as :meth:`subgoal`."""
        c = self.config
        goal = np.asarray(goal, np.float64)
        distance = float(np.hypot(*goal))
        self.distances.append(distance)
        if self.following:
            done = distance <= self.began_at - c.progress_m or self.following >= self.follow_steps
            self.following = 0 if done else self.following + 1
            if done:  # the progress test starts afresh, and the next stall chooses its way afresh
                self.distances.clear()
                self.distances.append(distance)
                self.side = 0
        elif held or (len(self.distances) == self.window and self.distances[0] - distance < c.progress_m):
            self.following, self.began_at = 1, distance
        return self.subgoal(points, goal, footprint) if self.following or c.replan == "always" else goal

    def _cells(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rows, columns) of the grid cells holding (P, 2) base-frame points, clipped to the grid."""
        c = self.config
        index = np.clip(((np.asarray(points, np.float64) + c.extent_m) / c.cell_m).astype(np.int64), 0, self.size - 1)
        return index[:, 1], index[:, 0]

    def _cell(self, x: float, y: float) -> tuple[int, int]:
        rows, cols = self._cells(np.array([[x, y]]))
        return int(rows[0]), int(cols[0])

    def passable(self, points: np.ndarray, footprint) -> np.ndarray:
        """(size, size) bool: cells a path may cross, rows along y and columns along x from -extent.

        Args:
            points: (P, 2) obstacle points in the base frame, metres.
            footprint: (L1, L2, W/2), metres; the obstacle-free cells within the footprint's reach of the robot
                are passable however near an obstacle (the robot is there and can move away).
        """
        return self._grid(points, footprint)[0]

    def _grid(self, points: np.ndarray, footprint) -> tuple[np.ndarray, np.ndarray]:
        """(passable cells, cost per metre of each cell): see :meth:`passable` and ``turn_cost``."""
        c = self.config
        free = np.ones((self.size, self.size), np.uint8)
        points = np.asarray(points, np.float64).reshape(-1, 2)
        free[self._cells(points[(np.abs(points) < c.extent_m).all(axis=1)])] = 0
        clearance = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * c.cell_m
        l1, l2, half_width = (float(f) for f in footprint)
        # a cell is blocked when its centre is within W/2 + clearance of an obstacle cell's centre; half a cell
        # of that is the rasterisation's own error
        ok = clearance >= half_width + c.clearance_m + c.cell_m / 2
        # The robot may already stand nearer than that (beside a wall): it can still move away, so the cells
        # within that distance of it are passable unless an obstacle is in them.
        near = np.hypot(self.cx, self.cy) < max(l1, l2, half_width) + c.clearance_m + c.cell_m
        ok |= near & (free > 0)
        turning = math.hypot(max(l1, l2), half_width)
        cost = np.where(clearance >= turning + c.clearance_m + c.cell_m / 2, 1.0, c.turn_cost)
        return ok, cost

    def subgoal(self, points: np.ndarray, goal: np.ndarray, footprint) -> np.ndarray:
        """The goal to give the policy, (2,) base frame, metres (``goal`` itself when its straight line is clear
        or no path is known).

        Args:
            points: (P, 2) obstacle points (memory and scan) in the base frame, metres.
            goal: (2,) the goal in the base frame, metres.
            footprint: (L1, L2, W/2), metres.
        """
        c = self.config
        goal = np.asarray(goal, np.float64)
        distance = float(np.hypot(*goal))
        reach = min(distance, c.extent_m - c.cell_m)  # a goal beyond the grid is planned to via its edge
        target = goal * (reach / distance) if distance > 0 else goal
        ok, cost = self._grid(points, footprint)
        if self._line_clear(ok, target):
            return goal
        start, end = self._cell(0.0, 0.0), self._cell(*target)
        ok[end] = True
        field = self._distances(ok, cost, end)
        if not np.isfinite(field[start]):
            return goal
        (row, col), travelled = self._leave_by(ok, field, start, target), 0.0
        if (row, col) != start:
            travelled = float(np.hypot(self.cx[row, col], self.cy[row, col]))
        ahead = (row, col) if travelled >= c.lookahead_m else None
        # down the field to the goal: the direction is that of the cell lookahead_m along the path, the length
        # the path's in metres (the field itself counts turn_cost)
        while (row, col) != end:
            best, step = None, 0.0
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    r, k = row + dr, col + dc
                    inside = 0 <= r < self.size and 0 <= k < self.size
                    if inside and field[r, k] < field[row, col] and (best is None or field[r, k] < field[best]):
                        best, step = (r, k), math.hypot(dr, dc) * c.cell_m
            if best is None:
                break
            (row, col), travelled = best, travelled + step
            if ahead is None and travelled >= c.lookahead_m:
                ahead = row, col
        row, col = ahead or (row, col)
        direction = np.array([self.cx[row, col], self.cy[row, col]])
        length = travelled + (distance - reach)
        return direction / max(float(np.hypot(*direction)), 1e-9) * length

    def _leave_by(self, ok: np.ndarray, field: np.ndarray, start: tuple[int, int], target: np.ndarray):
        """The cell ``side_radius_m`` from the robot, reached in a straight line, through which the way to
        ``target`` leaves: the shortest, but on the last subgoal's side of the line to the goal unless the other
        side is ``side_switch_m`` shorter (records the side taken). ``start`` where no such cell is reachable."""
        c = self.config
        ring = np.abs(np.hypot(self.cx, self.cy) - c.side_radius_m) < c.cell_m / 2
        ring &= ok & np.isfinite(field)
        rows, cols = np.nonzero(ring)
        side = np.sign(target[0] * self.cy[rows, cols] - target[1] * self.cx[rows, cols]).astype(int)
        total = field[rows, cols] + c.side_radius_m + np.where(self.side and side != self.side, c.side_switch_m, 0.0)
        for i in np.argsort(total, kind="stable"):
            if self._line_clear(ok, np.array([self.cx[rows[i], cols[i]], self.cy[rows[i], cols[i]]])):
                self.side = int(side[i]) or self.side
                return int(rows[i]), int(cols[i])
        return start

    def _line_clear(self, ok: np.ndarray, target: np.ndarray) -> bool:
        t = np.linspace(0.0, 1.0, max(2, int(np.hypot(*target) / (self.config.cell_m / 2))))[:, None]
        return bool(ok[self._cells(t * target)].all())

    def _distances(self, ok: np.ndarray, cost: np.ndarray, source: tuple[int, int]) -> np.ndarray:
        index = np.full(ok.shape, -1, np.int64)
        index[ok] = np.arange(int(ok.sum()))
        rows, cols = np.nonzero(ok)
        heads, tails, lengths = [], [], []
        for dr, dc in _NEIGHBOURS:
            r, k = rows + dr, cols + dc
            keep = (r >= 0) & (r < self.size) & (k >= 0) & (k < self.size)
            keep[keep] &= ok[r[keep], k[keep]]
            heads.append(index[rows[keep], cols[keep]])
            tails.append(index[r[keep], k[keep]])
            step = math.hypot(dr, dc) * self.config.cell_m
            lengths.append(step * (cost[rows[keep], cols[keep]] + cost[r[keep], k[keep]]) / 2)
        n = len(rows)
        graph = coo_matrix((np.concatenate(lengths), (np.concatenate(heads), np.concatenate(tails))), shape=(n, n))
        along = dijkstra(graph.tocsr(), directed=False, indices=int(index[source]))
        field = np.full(ok.shape, np.inf)
        field[ok] = along
        return field
