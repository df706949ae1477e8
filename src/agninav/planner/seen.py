"""Seen-free space: where a forward camera's scans have recently shown the floor free, around each robot.

A forward camera sees ~80 deg. The scan memory (:mod:`agninav.planner.memory`) remembers the obstacles it
saw; what it never saw, beside and behind the robot, reads as free to everything that checks the footprint
against points. A wide robot turning in place swings its front corners through space outside the view, and a
robot backing up drives into space behind it: the closed-loop collisions of the shield's back-up were with
things never in view, with perfect depth as with I2S (docs/planner.md). This module keeps the other half of
the picture, what is known to be *free*, so that the safety shield can refuse a command that takes the
footprint over floor nobody has seen (:attr:`agninav.planner.shield.ShieldConfig.seen_only`), as a costmap
that tracks unknown space does for a global planner (Nav2's ``track_unknown_space``).

Free is:

- a scan's view up to each bin's reading less ``margin_m`` (the whole view to ``range_max`` where the bin
  reads nothing); bins without a reading (NaN, unknown) show nothing. The floor nearer than a camera's blind
  range counts as seen here: the seen-free check is about the walls and furniture the scan shows; a low
  obstacle seen from afar and lost near the robot is the scan memory's job;
- the current footprint, and every cell it has covered whole: the robot stood there without touching
  anything. Only whole cells count, never a cell the outline crosses: a trace marked free with any
  tolerance would let a robot that creeps claim a little more each step;
- at a start, the disc of the footprint's circumscribed radius plus ``start_clear_m`` around it: the robot
  must be started where it can turn in place (the closed-loop routes keep 0.5 m of room, the training world
  0.1 m beyond that radius), or it could never turn before it has seen its sides. A planner reset (a new
  start, or perception lost long enough that the planner stopped the robot and forgot its memory) starts
  again from such a disc.

A cell stays seen until the robot has driven ``keep_m`` (5 m) since, or for at most ``keep_scans`` scans
(60 s at 10 Hz), then reads unknown again: the odometry (integrated from (v, w), as the scan memory's) drifts
with the distance driven, and a person may have stepped in meanwhile. A robot that waits or rocks in place
keeps the floor it drove in over, which a count of scans alone took from it after 20 s: a robot held for a
while could then no longer back out the way it came.

The space is a grid of ``cell_m`` cells in each robot's odometry frame (its pose at :meth:`SeenSpace.clear`),
``size`` x ``size`` cells that wrap around (each cell keeps its absolute index, so a cell from another lap
reads unknown): no copy of the grid as the robot moves. Queries are in the current base frame (x forward,
y left, metres), as everywhere in the planner.
"""

from __future__ import annotations

import itertools
import math

import numba
import numpy as np

from agninav.planner.memory import fast_atan2, midpoint_step

_ON_EDGE_M = 1e-6
"""A point this near the current footprint counts as on it (the outline at the rollout's start), metres."""

_NEVER = np.iinfo(np.int64).min // 2
"""Stamp of a cell never seen (far enough below any clock that ``now - stamp`` cannot overflow)."""


@numba.njit(cache=True)
def _mark(stamp, odo, key_x, key_y, i, ix, iy, now, travelled):
    size = stamp.shape[1]
    gx, gy = ix % size, iy % size
    stamp[i, gx, gy] = now
    odo[i, gx, gy] = travelled
    key_x[i, gx, gy] = ix
    key_y[i, gx, gy] = iy


@numba.njit(cache=True)
def _mark_view(
    stamp, odo, key_x, key_y, i, pose, ranges, seen, angle_min, increment, margin, range_max, cell, now, travelled
):
    # Every cell whose centre lies inside a seen bin's sector, nearer than its reading less the margin.
    bins = ranges.shape[0]
    far = 0.0
    for b in range(bins):
        if seen[b]:
            far = max(far, min(ranges[b], range_max) - margin)
    if far <= 0.0:
        return
    ox, oy, oyaw = pose[0], pose[1], pose[2]
    lo_x, hi_x, lo_y, hi_y = ox, ox, oy, oy
    for k in range(65):  # the view's bounding box: its apex and its arc
        a = oyaw + angle_min + bins * increment * k / 64
        lo_x, hi_x = min(lo_x, ox + far * math.cos(a)), max(hi_x, ox + far * math.cos(a))
        lo_y, hi_y = min(lo_y, oy + far * math.sin(a)), max(hi_y, oy + far * math.sin(a))
    c, s = math.cos(oyaw), math.sin(oyaw)
    for ix in range(math.floor(lo_x / cell), math.floor(hi_x / cell) + 1):
        dx = (ix + 0.5) * cell - ox
        for iy in range(math.floor(lo_y / cell), math.floor(hi_y / cell) + 1):
            dy = (iy + 0.5) * cell - oy
            bx, by = c * dx + s * dy, -s * dx + c * dy
            b = math.floor((fast_atan2(by, bx) - angle_min) / increment)
            if b < 0 or b >= bins or not seen[b]:
                continue
            reach = min(ranges[b], range_max) - margin
            if reach > 0.0 and bx * bx + by * by < reach * reach:
                _mark(stamp, odo, key_x, key_y, i, ix, iy, now, travelled)


@numba.njit(cache=True)
def _mark_disc(stamp, odo, key_x, key_y, i, pose, radius, cell, now, travelled):
    # Every cell the disc touches, so that any point of the disc reads seen (a corner turning on its rim).
    ox, oy = pose[0], pose[1]
    radius += cell * math.sqrt(0.5)
    for ix in range(math.floor((ox - radius) / cell), math.floor((ox + radius) / cell) + 1):
        dx = (ix + 0.5) * cell - ox
        for iy in range(math.floor((oy - radius) / cell), math.floor((oy + radius) / cell) + 1):
            dy = (iy + 0.5) * cell - oy
            if dx * dx + dy * dy <= radius * radius:
                _mark(stamp, odo, key_x, key_y, i, ix, iy, now, travelled)


@numba.njit(cache=True)
def _mark_footprint(stamp, odo, key_x, key_y, i, pose, l1, l2, half_w, cell, now, travelled):
    # Every cell whose four corners lie inside the footprint rectangle at ``pose``.
    ox, oy, c, s = pose[0], pose[1], math.cos(pose[2]), math.sin(pose[2])
    reach = math.hypot(max(l1, l2), half_w)
    for ix in range(math.floor((ox - reach) / cell), math.floor((ox + reach) / cell) + 1):
        for iy in range(math.floor((oy - reach) / cell), math.floor((oy + reach) / cell) + 1):
            inside = True
            for corner in range(4):
                dx = (ix + corner % 2) * cell - ox
                dy = (iy + corner // 2) * cell - oy
                bx, by = c * dx + s * dy, -s * dx + c * dy
                if not (-l2 <= bx <= l1 and abs(by) <= half_w):
                    inside = False
                    break
            if inside:
                _mark(stamp, odo, key_x, key_y, i, ix, iy, now, travelled)


@numba.njit(cache=True)
def _rollouts_seen(
    stamp, odo, key_x, key_y, i, pose, x, y, yaw, outline, l1, l2, half_w, cell, now, keep, travelled, keep_m
):
    # A rollout fails at the first outline point outside the current footprint over a cell not seen within
    # ``keep`` scans and ``keep_m`` metres driven.
    size = stamp.shape[1]
    n_rollouts, n_poses = x.shape
    ok = np.ones(n_rollouts, np.bool_)
    oc, os_ = math.cos(pose[2]), math.sin(pose[2])
    for r in range(n_rollouts):
        for t in range(n_poses):
            c, s = math.cos(yaw[r, t]), math.sin(yaw[r, t])
            for p in range(outline.shape[0]):
                bx = x[r, t] + c * outline[p, 0] - s * outline[p, 1]
                by = y[r, t] + s * outline[p, 0] + c * outline[p, 1]
                if -l2 - _ON_EDGE_M <= bx <= l1 + _ON_EDGE_M and abs(by) <= half_w + _ON_EDGE_M:
                    continue
                ix = math.floor((pose[0] + oc * bx - os_ * by) / cell)
                iy = math.floor((pose[1] + os_ * bx + oc * by) / cell)
                gx, gy = ix % size, iy % size
                if (
                    key_x[i, gx, gy] != ix
                    or key_y[i, gx, gy] != iy
                    or now - stamp[i, gx, gy] > keep
                    or travelled - odo[i, gx, gy] > keep_m
                ):
                    ok[r] = False
                    break
            if not ok[r]:
                break
    return ok


def footprint_outline(footprint: tuple[float, float, float], spacing: float) -> np.ndarray:
    """(M, 2) points along the footprint rectangle's edges, corners included, no farther apart than
    ``spacing``, base frame, metres."""
    l1, l2, half_w = footprint
    corners = np.array([[l1, half_w], [-l2, half_w], [-l2, -half_w], [l1, -half_w], [l1, half_w]])
    points = []
    for a, b in itertools.pairwise(corners):
        n = max(1, math.ceil(float(np.linalg.norm(b - a)) / spacing))
        points.append(a + (b - a) * (np.arange(n) / n)[:, None])
    return np.concatenate(points)


class SeenSpace:
    """Seen-free floor of N robots (see the module docstring).

    Args:
        n: number of robots.
        cell_m: grid cell, metres.
        size: cells per side of the wrapping grid (256 x 5 cm = 12.8 m: more than twice the 5 m scan range).
        keep_m: metres the robot drives before a seen cell reads unknown again.
        keep_scans: scans after which a seen cell reads unknown however little the robot drove.
        margin_m: how much nearer than a bin's reading the floor counts as seen, metres (range noise, and
            the half-diagonal of a cell).
        start_clear_m: room assumed free around a robot at a start, beyond its circumscribed radius, metres.
        range_max: readings at or beyond it see free to it, metres.
    """

    def __init__(
        self,
        n: int,
        cell_m: float = 0.05,
        size: int = 256,
        keep_m: float = 5.0,
        keep_scans: int = 600,
        margin_m: float = 0.05,
        start_clear_m: float = 0.3,
        range_max: float = 5.0,
    ) -> None:
        if cell_m <= 0 or size < 8 or keep_scans < 1 or not keep_m > 0 or margin_m < 0 or start_clear_m < 0:
            raise ValueError(
                f"cell_m = {cell_m}, size = {size}, keep_m = {keep_m}, keep_scans = {keep_scans}, margin_m = "
                f"{margin_m}, start_clear_m = {start_clear_m}: need cell_m > 0, size >= 8, keep_m > 0, "
                "keep_scans >= 1, margins >= 0"
            )
        self.cell_m, self.keep_m, self.keep_scans, self.margin_m = cell_m, keep_m, keep_scans, margin_m
        self.start_clear_m, self.range_max = start_clear_m, range_max
        self.stamp = np.full((n, size, size), _NEVER, np.int64)
        """Scan count at which each cell was last seen free."""
        self.odo = np.zeros((n, size, size), np.float64)
        """Distance the robot had driven when each cell was last seen free, metres."""
        self.key_x = np.zeros((n, size, size), np.int64)
        self.key_y = np.zeros((n, size, size), np.int64)
        """Absolute cell index each grid cell holds (the grid wraps around)."""
        self.pose = np.zeros((n, 3), np.float64)
        """Each robot's pose (x, y, yaw) in its odometry frame, metres and radians."""
        self.clock = np.zeros(n, np.int64)
        """Scans taken since construction, per robot."""
        self.travelled = np.zeros(n, np.float64)
        """Distance driven since construction, per robot, metres."""
        self.fresh = np.ones(n, bool)
        """Robots at a start (their next :meth:`add` assumes the start disc free)."""

    def clear(self, i: int | slice = slice(None)) -> None:
        """Forget what robot ``i`` (default: every robot) has seen: a new start pose."""
        self.stamp[i] = _NEVER
        self.pose[i] = 0.0
        self.fresh[i] = True

    def move(self, forward: np.ndarray, left: np.ndarray, dyaw: np.ndarray) -> None:
        """Follow a motion of each robot expressed in its previous base frame (metres, radians)."""
        forward, left, dyaw = (np.asarray(a, np.float64) for a in (forward, left, dyaw))
        c, s = np.cos(self.pose[:, 2]), np.sin(self.pose[:, 2])
        self.pose[:, 0] += c * forward - s * left
        self.pose[:, 1] += s * forward + c * left
        self.pose[:, 2] += dyaw
        self.travelled += np.hypot(forward, left)

    def move_by_velocity(self, v: np.ndarray, w: np.ndarray, dt: float) -> None:
        """:meth:`move` for a step of (v, w) held for ``dt`` seconds (as :meth:`ScanMemory.move_by_velocity`)."""
        self.move(*midpoint_step(v, w, dt))

    def add(
        self,
        ranges: np.ndarray,
        angles: np.ndarray,
        footprint: np.ndarray,
        seen: np.ndarray | None = None,
        rows: np.ndarray | None = None,
    ) -> None:
        """Mark a new scan's view and the footprint's whole cells as seen free (and, at a start, the start disc).

        Args:
            ranges: (N, beams) metres; >= range_max or +inf is free to range_max.
            angles: (beams,) uniformly spaced bin-centre angles in the base frame, radians.
            footprint: (N, 3) L1, L2, W/2 of each robot, metres.
            seen: (N, beams) bins that observed something; others show nothing (default: the finite ones and +inf).
            rows: only these robots take the scan (default: all).
        """
        n = len(self.pose)
        ranges = np.asarray(ranges, np.float64).reshape(n, -1)
        angles = np.asarray(angles, np.float64)
        if seen is None:
            seen = ~np.isnan(ranges) & (ranges != -np.inf)
        seen = np.asarray(seen, bool).reshape(ranges.shape)
        ranges = np.where(np.isfinite(ranges), ranges, np.where(ranges == np.inf, self.range_max, 0.0))
        footprint = np.asarray(footprint, np.float64).reshape(n, 3)
        increment = float(angles[1] - angles[0]) if len(angles) > 1 else 2 * math.pi
        cell = self.cell_m
        for i in range(n) if rows is None else np.asarray(rows).tolist():
            self.clock[i] += 1
            now, pose, odo = int(self.clock[i]), self.pose[i], float(self.travelled[i])
            l1, l2, half_w = footprint[i]
            grid = (self.stamp, self.odo, self.key_x, self.key_y, i)
            if self.fresh[i]:
                radius = math.hypot(max(l1, l2), half_w) + self.start_clear_m
                _mark_disc(*grid, pose, radius, cell, now, odo)
                self.fresh[i] = False
            _mark_footprint(*grid, pose, l1, l2, half_w, cell, now, odo)
            _mark_view(
                *grid, pose, ranges[i], seen[i], float(angles[0] - increment / 2), increment, self.margin_m,
                self.range_max, cell, now, odo,
            )  # fmt: skip

    def rollouts_seen(
        self, robot: int, x: np.ndarray, y: np.ndarray, yaw: np.ndarray, footprint: tuple[float, float, float]
    ) -> np.ndarray:
        """Whether each rollout keeps the footprint's outline over seen-free floor, or over the current
        footprint (where the robot stands), at all its poses.

        Args:
            robot: which robot.
            x, y, yaw: (S, T) poses of S rollouts in the robot's current base frame (metres, radians).
            footprint: (L1, L2, W/2), metres.

        Returns:
            (S,) bool.
        """
        footprint = tuple(float(f) for f in footprint)
        outline = footprint_outline(footprint, self.cell_m)
        x, y, yaw = (np.ascontiguousarray(a, dtype=np.float64) for a in np.broadcast_arrays(x, y, yaw))
        return _rollouts_seen(
            self.stamp, self.odo, self.key_x, self.key_y, robot, self.pose[robot], x, y, yaw, outline, *footprint,
            self.cell_m, int(self.clock[robot]), self.keep_scans, float(self.travelled[robot]), self.keep_m,
        )  # fmt: skip
