"""Footprint-against-scan geometry shared by the DWA baseline and the safety shield.

Everything here is in the robot's base frame at the moment of the scan (x forward, y left, REP-103):
scan points are (x, y) in metres, a rollout is a set of future poses (x, y, yaw) of the base origin, and the
footprint is the rectangle [-L2, L1] x [-W/2, W/2] around it.
"""

from __future__ import annotations

import math

import numba
import numpy as np


def scan_points(scan: np.ndarray, angles: np.ndarray, range_max: float) -> np.ndarray:
    """(P, 2) obstacle points of a scan: the bins with a finite range below ``range_max``.

    Args:
        scan: (B,) ranges, metres (non-finite or >= range_max = no obstacle).
        angles: (B,) bin-centre angles, radians.
    """
    scan = np.asarray(scan, dtype=np.float64)
    angles = np.asarray(angles, dtype=np.float64)
    hit = np.isfinite(scan) & (scan < range_max)
    return np.stack([scan[hit] * np.cos(angles[hit]), scan[hit] * np.sin(angles[hit])], -1)


def footprint_distances(
    points: np.ndarray, x: np.ndarray, y: np.ndarray, yaw: np.ndarray, footprint: tuple[float, float, float]
) -> np.ndarray:
    """Signed distance from every point to the footprint rectangle at every pose, metres: the distance
    outside, minus the depth (the distance to the nearest side) inside.

    Args:
        points: (P, 2) obstacle points.
        x, y, yaw: poses of the base origin, any shape ``S`` (metres, radians).
        footprint: (L1, L2, W/2) of the rectangle, metres.

    Returns:
        Array of shape ``S + (P,)``.
    """
    l1, l2, half_w = footprint
    dx = points[:, 0] - np.asarray(x)[..., None]
    dy = points[:, 1] - np.asarray(y)[..., None]
    c, s = np.cos(yaw)[..., None], np.sin(yaw)[..., None]
    px, py = c * dx + s * dy, -s * dx + c * dy
    beyond_x = np.maximum(px - l1, -l2 - px)  # > 0 in front of or behind the rectangle
    beyond_y = np.abs(py) - half_w  # > 0 beside it
    outside = np.hypot(np.maximum(beyond_x, 0.0), np.maximum(beyond_y, 0.0))
    return np.where((beyond_x <= 0.0) & (beyond_y <= 0.0), np.maximum(beyond_x, beyond_y), outside)


def rollouts_clear(
    points: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    yaw: np.ndarray,
    footprint: tuple[float, float, float],
    margins: np.ndarray,
) -> np.ndarray:
    """Whether each rollout keeps every point farther than its margin from the footprint at all its poses.

    The same as ``(footprint_distances(points, x, y, yaw, footprint) > margins).all(axis=(1, 2))``, value for
    value, but a rollout is given up at its first point too near. The safety shield checks up to the 7 x 15
    commands of its window, each a rollout until the robot stands, against every scan and memory point it can
    reach, every control step; the dense form was 71 % of a shielded training step (cProfile, 8 robots).

    Args:
        points: (P, 2) obstacle points.
        x, y, yaw: (S, T) poses of S rollouts (metres, radians).
        footprint: (L1, L2, W/2) of the rectangle, metres.
        margins: (P,) clearance each point needs, metres.

    Returns:
        (S,) bool.
    """
    return _clearances(points, x, y, yaw, footprint, margins, first_contact=True) > 0.0


def rollouts_min_clearance(
    points: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    yaw: np.ndarray,
    footprint: tuple[float, float, float],
    margins: np.ndarray,
) -> np.ndarray:
    """(S,) the least (distance - margin) of any point to the footprint over each rollout, metres: > 0 when
    the rollout is clear (:func:`rollouts_clear`), the deepest intrusion into the margins otherwise; +inf
    without points. Arguments as :func:`rollouts_clear`."""
    return _clearances(points, x, y, yaw, footprint, margins, first_contact=False)


def _clearances(points, x, y, yaw, footprint, margins, first_contact: bool) -> np.ndarray:
    l1, l2, half_w = (float(f) for f in footprint)
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
    margins = np.broadcast_to(np.asarray(margins, dtype=np.float64), (len(points),)).copy()
    x, y, yaw = (np.ascontiguousarray(a, dtype=np.float64) for a in np.broadcast_arrays(x, y, yaw))
    return _rollout_clearances(points, x, y, np.cos(yaw), np.sin(yaw), l1, l2, half_w, margins, first_contact)


@numba.njit(cache=True)
def _rollout_clearances(points, x, y, c, s, l1, l2, half_w, margins, first_contact):
    # No point of the rectangle is farther than `reach` from the base origin, so (distance - margin) of a
    # point is at least its distance to the pose minus reach + margin. Terms that this bound puts above what
    # could still change the result (the least so far, or 0 for a verdict) are skipped: per rollout the
    # points far from the bounding box of its poses, per pose those far from it. The point nearest that
    # box goes first, so that its clearance makes the bound bite at once.
    n_rollouts = x.shape[0]
    least = np.full(n_rollouts, np.inf)
    reach = math.hypot(max(l1, l2), half_w) + 1e-9  # the 1e-9 m outweighs the rounding of the bound
    bound = np.empty(points.shape[0])
    for i in range(n_rollouts):
        x_lo, x_hi, y_lo, y_hi = x[i].min(), x[i].max(), y[i].min(), y[i].max()
        first = -1
        for p in range(points.shape[0]):
            gap_x = max(x_lo - points[p, 0], points[p, 0] - x_hi, 0.0)
            gap_y = max(y_lo - points[p, 1], points[p, 1] - y_hi, 0.0)
            bound[p] = math.sqrt(gap_x * gap_x + gap_y * gap_y) - reach - margins[p]
            if first < 0 or bound[p] < bound[first]:
                first = p
        if first < 0:
            continue  # no points
        for k in range(points.shape[0] + 1):
            p = first if k == 0 else k - 1
            if k > 0 and p == first:
                continue
            above = 0.0 if first_contact else least[i]
            if bound[p] > above:
                continue
            least[i] = min(
                least[i],
                _point_clearance(
                    points[p, 0],
                    points[p, 1],
                    x[i],
                    y[i],
                    c[i],
                    s[i],
                    l1,
                    l2,
                    half_w,
                    margins[p],
                    reach,
                    above,
                    first_contact,
                ),
            )
            if first_contact and not least[i] > 0.0:
                break
    return least


@numba.njit(cache=True)
def _point_clearance(px, py, x, y, c, s, l1, l2, half_w, margin, reach, above, first_contact):
    """The least (distance - margin) of one point to the footprint over the poses (x, y, cos yaw, sin yaw),
    skipping poses where it cannot come to ``above`` or below; with first_contact, up to the first <= 0."""
    least = np.inf
    pad = above + reach + margin  # a pose farther than this from the point gives a term above `above`
    for t in range(len(x)):
        # The arithmetic of footprint_distances, element by element, so that the verdicts are identical.
        dx = px - x[t]
        dy = py - y[t]
        if pad < np.inf and dx * dx + dy * dy > pad * pad:
            continue
        ux = c[t] * dx + s[t] * dy
        uy = -s[t] * dx + c[t] * dy
        beyond_x = max(ux - l1, -l2 - ux)
        beyond_y = abs(uy) - half_w
        if beyond_x <= 0.0 and beyond_y <= 0.0:
            distance = max(beyond_x, beyond_y)
        else:
            distance = math.hypot(max(beyond_x, 0.0), max(beyond_y, 0.0))
        least = min(least, distance - margin)
        if first_contact and not least > 0.0:
            break
    return least


def footprint_clearance(
    points: np.ndarray, x: np.ndarray, y: np.ndarray, yaw: np.ndarray, footprint: tuple[float, float, float]
) -> np.ndarray:
    """Signed distance of the nearest point to the footprint rectangle at every pose (shape of ``x``),
    metres, <= 0 when a point is inside; +inf where there are no points (see :func:`footprint_distances`)."""
    if len(points) == 0:
        return np.full(np.shape(x), np.inf)
    return footprint_distances(points, x, y, yaw, footprint).min(axis=-1)


def constant_command_rollout(v: np.ndarray, w: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, ...]:
    """Exact unicycle poses (x, y, yaw), each (S, T), for commands (v, w) of shape (S,) held over times (T,) s."""
    yaw = w[:, None] * t[None, :]
    straight = np.abs(w) < 1e-6
    safe_w = np.where(straight, 1.0, w)[:, None]
    x = np.where(straight[:, None], v[:, None] * t, v[:, None] / safe_w * np.sin(yaw))
    y = np.where(straight[:, None], 0.0, v[:, None] / safe_w * (1 - np.cos(yaw)))
    return x, y, yaw


def hold_then_brake_rollout(
    v: np.ndarray, w: np.ndarray, a_max: float, alpha_max: float, hold_s: float, step_s: float, horizon_s: float
) -> tuple[np.ndarray, ...]:
    """Poses (x, y, yaw), each (S, T), when (v, w) of shape (S,) is held for ``hold_s`` and then braked to a
    stop at the robot's accelerations ``a_max`` (m/s^2) and ``alpha_max`` (rad/s^2), sampled every ``step_s``
    up to ``horizon_s`` (midpoint integration)."""
    t = np.arange(1, max(1, round(horizon_s / step_s)) + 1) * step_s  # (T,)
    braking = np.maximum(t - step_s - hold_s, 0.0)[None, :]  # at each interval's start: the faster speed
    speed = np.sign(v)[:, None] * np.maximum(np.abs(v)[:, None] - a_max * braking, 0.0)
    turn = np.sign(w)[:, None] * np.maximum(np.abs(w)[:, None] - alpha_max * braking, 0.0)
    yaw = np.cumsum(turn, axis=1) * step_s
    mid_yaw = yaw - turn * step_s / 2
    x = np.cumsum(speed * np.cos(mid_yaw), axis=1) * step_s
    y = np.cumsum(speed * np.sin(mid_yaw), axis=1) * step_s
    return x, y, yaw
