"""A short egocentric scan memory: recent scan points carried along by odometry, binned all around.

A forward camera sees ~80 deg; an obstacle that leaves the view while the robot turns is still there.
The memory keeps the obstacle points of the last ``steps`` keyframe scans in the current base frame (x
forward, y left, metres), moves them by the inverse of each control step's motion (integrated from (v, w), so a
deployed robot needs no odometry topic), and summarises them as 64 range bins over 360 deg: the nearest
remembered point per bin, ``range_max`` where none. A point the robot's footprint comes to cover is
forgotten (:meth:`ScanMemory.clear_footprint`), and, where the caller asks (a deployed planner), one that
new scans see through (:meth:`ScanMemory.clear_seen_through`: inside the scan's view, farther ahead than its
blind range, nearer than the new readings). A scan becomes a new keyframe only after the robot has
moved ``keyframe_m`` or turned ``keyframe_rad`` since the last one; otherwise it replaces the last one,
whose nearer points it keeps (per bin). At
cruising speed every scan is a keyframe; a robot that creeps or waits keeps what it saw on the way in
rather than forgetting it after ``steps`` control periods (a wide robot turning slowly beside a table leg
it passed 30 s ago must still know the leg). The same class serves the batched training world
and the deployed planner (N = 1), so both see the same input.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from agninav.scan import PLANNER_BINS

MEMORY_ANGLES = (np.arange(PLANNER_BINS, dtype=np.float32) + 0.5) * (2 * math.pi / PLANNER_BINS) - math.pi
"""(64,) bin-centre angles of the memory ring in the base frame, radians (-pi..pi, REP-103)."""


@numba.njit(cache=True)
def fast_atan2(y: float, x: float) -> float:
    """atan2 for numba kernels over many points, radians (max error 2e-4 rad)."""
    # Polynomial atan2, max error 2e-4 rad (a bin is 0.098 rad wide): the ring is the training world's
    # hottest loop (N x 50 scans x 64 points per step) and libm's atan2 was half its time.
    ax, ay = abs(x), abs(y)
    lo, hi = min(ax, ay), max(ax, ay)
    if hi == 0.0:
        return 0.0
    a = lo / hi
    q = a * a
    r = ((-0.0464964749 * q + 0.15931422) * q - 0.327622764) * q * a + a
    if ay > ax:
        r = math.pi / 2 - r
    if x < 0:
        r = math.pi - r
    return -r if y < 0 else r


@numba.njit(cache=True)
def _bin_min(
    x: np.ndarray, y: np.ndarray, valid: np.ndarray, range_max: float, rows: np.ndarray, out: np.ndarray
) -> None:
    # out: (len(rows), bins) nearest range per bin of the robots ``rows``.
    p = x.shape[1]
    bins = out.shape[1]
    scale = bins / (2 * math.pi)
    r2_max = range_max * range_max
    for k, i in enumerate(rows):
        for b in range(bins):
            out[k, b] = r2_max
        for j in range(p):
            if not valid[i, j]:
                continue
            r2 = x[i, j] * x[i, j] + y[i, j] * y[i, j]
            if r2 >= r2_max:
                continue
            b = min(int((fast_atan2(y[i, j], x[i, j]) + math.pi) * scale), bins - 1)
            out[k, b] = min(out[k, b], r2)
        for b in range(bins):
            out[k, b] = math.sqrt(out[k, b])


@numba.njit(cache=True)
def _see_through(
    x: np.ndarray,
    y: np.ndarray,
    valid: np.ndarray,
    misses: np.ndarray,
    ranges: np.ndarray,
    seen: np.ndarray,
    angle_min: float,
    increment: float,
    blind: np.ndarray,
    margin: float,
    scans: int,
    rows: np.ndarray,
) -> None:
    # Per robot i and point j farther ahead than blind[i] in scan bin b's sector: a reading within ``margin`` of
    # the point confirms it (misses = 0), one more than ``margin`` farther is a miss; ``scans`` misses in a row
    # forget it.
    p = x.shape[1]
    bins = ranges.shape[1]
    half = max(-angle_min, angle_min + bins * increment)  # widest side of the view
    narrow = half < math.pi / 2
    tan_half = math.tan(half) if narrow else 0.0
    for i in rows:
        for j in range(p):
            if not valid[i, j]:
                continue
            px, py = x[i, j], y[i, j]
            if narrow and (px <= 0.0 or abs(py) > px * tan_half):
                continue  # out of view; cheaper than the angle, and most remembered points are
            # The bottom image row of a level camera meets the floor along the line x = blind, not on a circle:
            # a cable 0.78 m off at 35 deg lies 0.64 m ahead, out of the image of a camera blind to 0.67 m.
            if px <= blind[i]:
                continue
            r2 = px * px + py * py
            b = math.floor((fast_atan2(py, px) - angle_min) / increment)
            if b < 0 or b >= bins or not seen[i, b]:
                continue
            near = ranges[i, b] - margin
            far = ranges[i, b] + margin
            if near > 0.0 and r2 < near * near:
                misses[i, j] += 1
                if misses[i, j] >= scans:
                    valid[i, j] = False
            elif r2 <= far * far:
                misses[i, j] = 0


@numba.njit(cache=True)
def _move(x: np.ndarray, y: np.ndarray, forward, left, dyaw) -> None:
    # In place: the memory holds N x steps x 64 points and moves every control step.
    for i in range(x.shape[0]):
        c, s = math.cos(dyaw[i]), math.sin(dyaw[i])
        for j in range(x.shape[1]):
            dx, dy = x[i, j] - forward[i], y[i, j] - left[i]
            x[i, j] = c * dx + s * dy
            y[i, j] = -s * dx + c * dy


def midpoint_step(v: np.ndarray, w: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(forward, left, dyaw) of a step of (v, w) held for ``dt`` seconds, in the frame it starts from: the
    midpoint unicycle, as the training world integrates it (metres, radians)."""
    half = w * dt / 2
    return v * dt * np.cos(half), v * dt * np.sin(half), w * dt


class ScanMemory:
    """Obstacle points of the last ``steps`` scans of N robots, in each robot's current base frame.

    Args:
        n: number of robots.
        steps: keyframe scans kept (50 = 5 s at 10 Hz when moving; 0 keeps nothing and the ring is all
            ``range_max``).
        beams: points per scan (the scan's bins).
        range_max: ranges at or beyond it are no obstacle, metres.
        keyframe_m, keyframe_rad: motion since the last keyframe that makes a scan a new one, metres and
            radians (0.05 m is one step at 0.5 m/s; 0.09 rad, 5 deg, about one memory bin).
    """

    def __init__(
        self,
        n: int,
        steps: int,
        beams: int = PLANNER_BINS,
        range_max: float = 5.0,
        keyframe_m: float = 0.05,
        keyframe_rad: float = 0.09,
    ) -> None:
        self.steps, self.beams, self.range_max = steps, beams, range_max
        self.keyframe_m, self.keyframe_rad = keyframe_m, keyframe_rad
        self.x = np.zeros((n, steps * beams), np.float32)
        self.y = np.zeros((n, steps * beams), np.float32)
        self.valid = np.zeros((n, steps * beams), bool)
        self.misses = np.zeros((n, steps * beams), np.int16)
        """Scans in a row that saw through each point (:meth:`clear_seen_through`)."""
        self.slot = np.zeros(n, np.int64)
        self.moved = np.full(n, np.inf)
        """Distance (m) and turn (rad) since each robot's last keyframe."""
        self.turned = np.full(n, np.inf)

    def clear(self, i: int | slice = slice(None)) -> None:
        """Forget everything robot ``i`` (default: every robot) remembers."""
        self.valid[i] = False
        self.moved[i] = np.inf

    def move(self, forward: np.ndarray, left: np.ndarray, dyaw: np.ndarray) -> None:
        """Carry the points along a motion of each robot expressed in its previous base frame.

        Args:
            forward, left: (N,) translation of the base origin, metres.
            dyaw: (N,) change of heading, radians (counter-clockwise).
        """
        forward, left, dyaw = (np.asarray(a, np.float64) for a in (forward, left, dyaw))
        _move(self.x, self.y, forward, left, dyaw)
        self.moved += np.hypot(forward, left)
        self.turned += np.abs(dyaw)

    def move_by_velocity(self, v: np.ndarray, w: np.ndarray, dt: float) -> None:
        """:meth:`move` for a step of (v, w) held for ``dt`` seconds (:func:`midpoint_step`)."""
        self.move(*midpoint_step(v, w, dt))

    def add(self, ranges: np.ndarray, angles: np.ndarray, rows: np.ndarray | None = None) -> None:
        """Remember the obstacle points of a new scan: a new keyframe in place of the oldest, or, when the
        robot has barely moved since its last keyframe, in place of that keyframe.

        Args:
            ranges: (N, beams) metres; non-finite or >= range_max is no obstacle.
            angles: (beams,) beam angles in the base frame, radians.
            rows: only these robots take the scan (default: all).
        """
        if self.steps == 0:
            return
        rows = np.arange(len(self.x)) if rows is None else np.asarray(rows)
        ranges = np.asarray(ranges)[rows]
        keyframe = (self.moved[rows] >= self.keyframe_m) | (self.turned[rows] >= self.keyframe_rad)
        self.slot[rows] = np.where(keyframe, self.slot[rows], (self.slot[rows] - 1) % self.steps)
        self.moved[rows[keyframe]] = 0.0
        self.turned[rows[keyframe]] = 0.0
        idx = self.slot[rows, None] * self.beams + np.arange(self.beams)[None, :]
        hit = np.isfinite(ranges) & (ranges < self.range_max)
        r = np.where(hit, ranges, 0.0)
        x, y = r * np.cos(angles)[None, :], r * np.sin(angles)[None, :]
        # A scan in place of the last keyframe keeps that keyframe's nearer points: a robot at rest whose camera
        # bobs (a gait) saw a cable in one frame and not the next, and must not forget it.
        slots = rows[:, None], idx
        old_x, old_y = self.x[slots], self.y[slots]
        keep = ~keyframe[:, None] & self.valid[slots] & (~hit | (old_x**2 + old_y**2 < r**2))
        self.x[slots] = np.where(keep, old_x, x)
        self.y[slots] = np.where(keep, old_y, y)
        self.valid[slots] = hit | keep
        self.misses[slots] = np.where(keep, self.misses[slots], 0)
        self.slot[rows] = (self.slot[rows] + 1) % self.steps

    def clear_footprint(self, footprint: np.ndarray, rows: np.ndarray | None = None) -> None:
        """Forget the points inside each robot's footprint rectangle.

        The robot stands there without touching anything, so such a point is a perception error carried
        along (a range under-estimated when it was seen, met as the robot drove on). Kept, it would read as an
        obstacle inside the robot, which the policy never met in training and the safety shield can only
        honour by freezing the robot.

        Args:
            footprint: (N, 3) L1, L2, W/2 of each robot, metres (base frame: x forward, y left).
            rows: only these robots (default: all).
        """
        rows = slice(None) if rows is None else np.asarray(rows)  # a slice: no copies of the whole memory
        fp = np.asarray(footprint, np.float32).reshape(-1, 3)[rows]
        x, y = self.x[rows], self.y[rows]
        inside = (x < fp[:, 0:1]) & (x > -fp[:, 1:2]) & (np.abs(y) < fp[:, 2:3])
        self.valid[rows] &= ~inside

    def clear_seen_through(
        self,
        ranges: np.ndarray,
        angles: np.ndarray,
        blind: np.ndarray,
        margin: float,
        scans: int = 1,
        seen: np.ndarray | None = None,
        rows: np.ndarray | None = None,
    ) -> None:
        """Forget the points that ``scans`` new scans in a row see through.

        A point inside the sector of a scan bin (each bin the nearest return over its sector, as
        :func:`agninav.scan.planner_scan` makes them) that lies farther ahead than the blind range but more than
        ``margin`` nearer than the bin's reading is not there any more, or never was: a perception network's
        under-estimate, kept because every bin of the ring is the nearest of up to 50 scans. A reading within
        ``margin`` of the point confirms it and starts its count again, so a real obstacle that the network
        misses now and then stays. Nearer ahead than the blind range (the forward distance x, since the
        bottom image row of a level camera meets the floor along a line across the view, not on a circle) the
        camera does not see the floor, so a low-lying obstacle it saw earlier must stay.

        Args:
            ranges: (N, beams) the new scan, metres; ``range_max`` and +inf read as free to the end of the
                range, -inf (too close) and NaN (unknown) see through nothing.
            angles: (beams,) uniformly spaced bin-centre angles in the base frame, radians.
            blind: (N,) or scalar blind range of each robot's scan: the distance ahead of the base origin (x)
                nearer than which it does not see the floor (:func:`agninav.scan.floor_blind_range`), metres.
            margin: how much nearer than the reading a point must be to be forgotten, metres (the scan's
                noise: a real obstacle read a little farther now must stay).
            scans: scans in a row that must see through a point before it is forgotten (1: the first).
            seen: (N, beams) bins that observed something (obstacle or free); others (unknown) clear nothing.
            rows: only these robots take the scan (default: all; each robot's count must see each scan once).
        """
        if scans < 1:
            raise ValueError(f"scans = {scans}: must be >= 1")
        ranges = np.asarray(ranges, np.float32).reshape(len(self.x), -1)
        angles = np.asarray(angles, np.float64)
        increment = float(angles[1] - angles[0]) if len(angles) > 1 else 2 * math.pi
        seen = ~np.isnan(ranges) if seen is None else np.asarray(seen, bool).reshape(ranges.shape)
        blind = np.broadcast_to(np.asarray(blind, np.float64), (len(self.x),)).copy()
        # REP-117: +inf is free to range_max, -inf too close to see through anything.
        ranges = np.minimum(np.where(np.isnan(ranges) | (ranges == -np.inf), 0.0, ranges), self.range_max)
        _see_through(
            self.x,
            self.y,
            self.valid,
            self.misses,
            ranges.astype(np.float32),
            seen,
            float(angles[0] - increment / 2),
            increment,
            blind,
            float(margin),
            int(scans),
            np.arange(len(self.x)) if rows is None else np.asarray(rows, np.int64),
        )

    def ring(self, rows: np.ndarray | None = None) -> np.ndarray:
        """(N, 64) nearest remembered obstacle per 360 deg bin (:data:`MEMORY_ANGLES`), metres; with ``rows``,
        (len(rows), 64) of those robots only."""
        rows = np.arange(len(self.x)) if rows is None else np.asarray(rows, np.int64)
        ranges = np.empty((len(rows), PLANNER_BINS), np.float32)
        _bin_min(self.x, self.y, self.valid, float(self.range_max), rows, ranges)
        return ranges

    def points(self, i: int) -> np.ndarray:
        """(P, 2) every point robot ``i`` remembers, where it is (x forward, y left, metres)."""
        known = self.valid[i]
        return np.stack([self.x[i, known], self.y[i, known]], -1).astype(np.float64)
