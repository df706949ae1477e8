"""Random 2D worlds for planner training, and batched geometry over many worlds at once (numpy).

A batch holds N worlds, each with up to M oriented rectangles (cx, cy, half_x, half_y, yaw) and C circles
(cx, cy, r) in metres and radians; unused slots are marked invalid. Worlds come in four difficulty levels:
0 open arena with a few boxes, 1 more boxes and circles, 2 clutter and wall segments, 3 corridors with
openings plus clutter. Optionally a world also holds low-lying rectangles (cables, low boxes): a robot
collides with them like with any obstacle, but a forward camera loses them from view once they are nearer
ahead than its blind range (the floor closer ahead than z_cam / tan(vertical half-FOV) is outside the image;
DMR1's camera at 0.42 m and 32 deg loses a cable 0.67 m ahead), so only the scan memory still knows them. A
doorway (:func:`doorway`) is a wall across the start-goal line with one opening 15-40 cm wider than the
episode's robot: the tight passages between cabinets and walls that a wide robot meets indoors. A table
(:func:`table_legs`) is four thin posts on the start-goal line, seen as a robot shorter than its top sees it;
the gap between its legs may be a little wider or narrower than the robot. The two geometric queries, both
vectorised over the whole batch, are a ray cast (the simulated range scan) and the footprint-rectangle
collision test (separating axes; circles by the closest point).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numba
import numpy as np

MAX_RECTS = 28
MAX_CIRCLES = 12
DIFFICULTY_LEVELS = 4
_FAR = 1e6
_GRID_M = 0.05
"""Cell size of the reachability grid, metres."""


@dataclass
class WorldBatch:
    """Obstacles of N worlds, padded to fixed counts."""

    rects: np.ndarray
    """(N, M, 5) float32 cx, cy, half_x, half_y, yaw."""
    rect_valid: np.ndarray
    """(N, M) bool."""
    circles: np.ndarray
    """(N, C, 3) float32 cx, cy, r."""
    circle_valid: np.ndarray
    """(N, C) bool."""
    rect_low: np.ndarray
    """(N, M) bool: low-lying (unseen nearer than the blind range, see :func:`ray_cast`)."""

    @classmethod
    def empty(cls, n: int) -> WorldBatch:
        return cls(
            np.zeros((n, MAX_RECTS, 5), np.float32),
            np.zeros((n, MAX_RECTS), bool),
            np.zeros((n, MAX_CIRCLES, 3), np.float32),
            np.zeros((n, MAX_CIRCLES), bool),
            np.zeros((n, MAX_RECTS), bool),
        )

    def take(self, rows: np.ndarray) -> WorldBatch:
        """The worlds ``rows`` as a batch of their own (copies)."""
        return WorldBatch(
            self.rects[rows], self.rect_valid[rows], self.circles[rows], self.circle_valid[rows], self.rect_low[rows]
        )

    def set_world(self, i: int, rects: list[tuple], circles: list[tuple], low: list[bool] | None = None) -> None:
        """Replace world i's obstacles; ``low`` flags the low-lying rectangles (default: none).

        Raises:
            ValueError: if they exceed the slots or ``low`` does not match ``rects``.
        """
        if len(rects) > MAX_RECTS or len(circles) > MAX_CIRCLES:
            raise ValueError(f"{len(rects)} rects / {len(circles)} circles exceed {MAX_RECTS} / {MAX_CIRCLES} slots")
        if low is not None and len(low) != len(rects):
            raise ValueError(f"{len(low)} low-lying flags for {len(rects)} rects")
        self.rects[i] = 0.0
        self.rect_valid[i] = False
        self.rect_low[i] = False
        self.circles[i] = 0.0
        self.circle_valid[i] = False
        if rects:
            self.rects[i, : len(rects)] = rects
            self.rect_valid[i, : len(rects)] = True
            if low is not None:
                self.rect_low[i, : len(rects)] = low
        if circles:
            self.circles[i, : len(circles)] = circles
            self.circle_valid[i, : len(circles)] = True


@numba.njit(cache=True)
def _ray_cast_kernel(d, o, rects, rect_cos, rect_sin, rect_valid, rect_low, circles, circle_valid, blind, heading, out):
    # float32 throughout, in the order of the vectorised form this replaced (the same ranges bit for bit):
    # slab test per rectangle in its own frame, the quadratic's nearer root per circle.
    n, rays = out.shape
    tiny, zero, far_t = np.float32(1e-9), np.float32(0.0), np.float32(_FAR)
    for i in range(n):
        for k in range(rays):
            d0, d1 = d[i, k, 0], d[i, k, 1]
            ahead = d0 * heading[i, 0] + d1 * heading[i, 1]  # metres ahead per metre along the ray
            best = far_t
            for m in range(rects.shape[1]):
                if not rect_valid[i, m]:
                    continue
                c, s = rect_cos[i, m], rect_sin[i, m]
                rx, ry = o[i, 0] - rects[i, m, 0], o[i, 1] - rects[i, m, 1]
                ox = rx * c + ry * s
                oy = -rx * s + ry * c
                dx = d0 * c + d1 * s
                dy = -d0 * s + d1 * c
                if abs(dx) < tiny:
                    dx = tiny
                if abs(dy) < tiny:
                    dy = tiny
                hx, hy = rects[i, m, 2], rects[i, m, 3]
                tx1, tx2 = (-hx - ox) / dx, (hx - ox) / dx
                ty1, ty2 = (-hy - oy) / dy, (hy - oy) / dy
                near = max(min(tx1, tx2), min(ty1, ty2))
                far = min(max(tx1, tx2), max(ty1, ty2))
                if near > far or far < zero or (rect_low[i, m] and near * ahead < blind[i]):
                    continue
                best = min(best, max(near, zero))
            for m in range(circles.shape[1]):
                if not circle_valid[i, m]:
                    continue
                rx, ry = o[i, 0] - circles[i, m, 0], o[i, 1] - circles[i, m, 1]
                b = rx * d0 + ry * d1
                q = (rx * rx + ry * ry) - circles[i, m, 2] * circles[i, m, 2]
                disc = b * b - q
                if disc < zero:
                    continue
                root = np.sqrt(disc)
                if -b + root < zero:
                    continue
                best = min(best, max(-b - root, zero))
            out[i, k] = best


def ray_cast(
    world: WorldBatch,
    origins: np.ndarray,
    angles: np.ndarray,
    max_range: float,
    blind: np.ndarray | None = None,
    headings: np.ndarray | None = None,
) -> np.ndarray:
    """Distance along each ray to the first obstacle, capped at ``max_range``.

    Args:
        origins: (N, 2) ray origins, metres.
        angles: (N, R) world-frame ray directions, radians.
        blind: (N,) blind range per world, metres ahead of the origin along ``headings``: a low-lying
            rectangle entered nearer ahead than this is not seen (the ray passes over it). A forward camera's
            blind floor ends at a line across its view, not at a circle: the image's lowest row meets the
            floor at one distance ahead, so at 40 deg off its axis a cable is lost 1/cos(40 deg) = 1.3 times
            as far away. Default none.
        headings: (N,) world-frame heading of each origin, radians; needed with ``blind``.

    Returns:
        (N, R) float32 ranges in [0, max_range] (an origin inside an obstacle gives 0).
    """
    angles = np.asarray(angles)
    d = np.stack([np.cos(angles), np.sin(angles)], -1).astype(np.float32)  # (N, R, 2)
    n = len(d)
    if blind is None:
        blind, headings = np.full(n, -np.inf, np.float32), np.zeros(n)
    elif headings is None:
        raise ValueError("ray_cast: a blind range is a distance ahead: give the headings too")
    blind = np.broadcast_to(np.float32(blind), (n,))
    heading = np.stack([np.cos(headings), np.sin(headings)], -1).astype(np.float32).reshape(n, 2)
    yaw = world.rects[..., 4]
    out = np.empty(d.shape[:2], np.float32)
    _ray_cast_kernel(
        d,
        np.ascontiguousarray(origins, np.float32),
        world.rects,
        np.cos(yaw),
        np.sin(yaw),
        world.rect_valid,
        world.rect_low,
        world.circles,
        world.circle_valid,
        np.ascontiguousarray(blind, np.float32),
        heading,
        out,
    )
    return np.minimum(out, np.float32(max_range))


@numba.njit(cache=True)
def _footprint_kernel(centre, ca, sa, half, rects, rect_cos, rect_sin, rect_valid, circles, circle_valid, out):
    # float32, the separating-axis test over the robot's and the rectangle's axes; circles by the closest point.
    for i in range(len(out)):
        ux, uy, vx, vy = ca[i], sa[i], -sa[i], ca[i]
        h0, h1 = half[i, 0], half[i, 1]
        hit = False
        for m in range(rects.shape[1]):
            if not rect_valid[i, m]:
                continue
            cb, sb = rect_cos[i, m], rect_sin[i, m]
            bx, by, wx, wy = cb, sb, -sb, cb
            ddx, ddy = rects[i, m, 0] - centre[i, 0], rects[i, m, 1] - centre[i, 1]
            hx, hy = rects[i, m, 2], rects[i, m, 3]
            separated = False
            for axis in range(4):
                if axis == 0:
                    ax, ay = ux, uy
                elif axis == 1:
                    ax, ay = vx, vy
                elif axis == 2:
                    ax, ay = bx, by
                else:
                    ax, ay = wx, wy
                dist = abs(ddx * ax + ddy * ay)
                ra = h0 * abs(ux * ax + uy * ay) + h1 * abs(vx * ax + vy * ay)
                rb = hx * abs(bx * ax + by * ay) + hy * abs(wx * ax + wy * ay)
                if dist > ra + rb:
                    separated = True
                    break
            if not separated:
                hit = True
                break
        if not hit:
            for m in range(circles.shape[1]):
                if not circle_valid[i, m]:
                    continue
                rx, ry = circles[i, m, 0] - centre[i, 0], circles[i, m, 1] - centre[i, 1]
                lx = rx * ux + ry * uy
                ly = rx * vx + ry * vy
                px = min(max(lx, -h0), h0)
                py = min(max(ly, -h1), h1)
                if (lx - px) * (lx - px) + (ly - py) * (ly - py) < circles[i, m, 2] * circles[i, m, 2]:
                    hit = True
                    break
        out[i] = hit


def footprint_collides(world: WorldBatch, poses: np.ndarray, footprints: np.ndarray) -> np.ndarray:
    """(N,) bool: does robot i's footprint rectangle at pose i meet an obstacle of world i?

    Args:
        poses: (N, 3) x, y, yaw.
        footprints: (N, 3) L1, L2, W/2 (the rectangle x in [-L2, L1], y in [-W/2, W/2] of the base frame).
    """
    poses = np.asarray(poses, np.float32)
    footprints = np.asarray(footprints, np.float32)
    yaw = poses[:, 2]
    ca, sa = np.cos(yaw), np.sin(yaw)
    half = np.stack([(footprints[:, 0] + footprints[:, 1]) / 2, footprints[:, 2]], -1)  # (N, 2)
    shift = (footprints[:, 0] - footprints[:, 1]) / 2
    centre = poses[:, :2] + np.stack([ca * shift, sa * shift], -1)
    rect_yaw = world.rects[..., 4]
    out = np.empty(len(poses), bool)
    _footprint_kernel(
        centre,
        ca,
        sa,
        half,
        world.rects,
        np.cos(rect_yaw),
        np.sin(rect_yaw),
        world.rect_valid,
        world.circles,
        world.circle_valid,
        out,
    )
    return out


# ---------------------------------------------------------------------------------------------------------
# Random worlds


def _walls(half: float) -> list[tuple]:
    t = 0.1
    return [
        (0.0, half + t, half + t, t, 0.0),
        (0.0, -half - t, half + t, t, 0.0),
        (half + t, 0.0, t, half + t, 0.0),
        (-half - t, 0.0, t, half + t, 0.0),
    ]


def _corridors(rng: np.random.Generator, half: float) -> list[tuple]:
    """Two or three parallel wall lines across the arena, each with one or two openings."""
    walls = []
    lines = rng.integers(1, 3)
    for k in range(lines):
        y = -half + (k + 1) * 2 * half / (lines + 1) + rng.uniform(-0.3, 0.3)
        gaps = sorted(rng.uniform(-half + 1.0, half - 1.0, rng.integers(1, 3)))
        width = rng.uniform(1.0, 1.8)
        edges = [-half, *[v for g in gaps for v in (g - width / 2, g + width / 2)], half]
        for a, b in zip(edges[0::2], edges[1::2], strict=True):
            if b - a > 0.2:
                walls.append(((a + b) / 2, y, (b - a) / 2, 0.05, 0.0))
    return walls


def _low_lying(rng: np.random.Generator, half: float) -> list[tuple]:
    """One to four cables (2-3 cm wide, 0.8-3 m long) and low boxes (0.2-0.8 m sides)."""
    rects = []
    for _ in range(int(rng.integers(1, 5))):
        cable = rng.random() < 0.5
        hx = rng.uniform(0.4, 1.5) if cable else rng.uniform(0.1, 0.4)
        hy = rng.uniform(0.01, 0.015) if cable else rng.uniform(0.1, 0.4)
        rects.append((rng.uniform(-half, half), rng.uniform(-half, half), hx, hy, rng.uniform(-math.pi, math.pi)))
    return rects


def random_world(
    rng: np.random.Generator, difficulty: int, low_lying: bool = False
) -> tuple[list[tuple], list[tuple], float, list[bool]]:
    """Obstacles of one random world: (rects, circles, half size of the square arena in metres, low-lying
    flag per rect). With ``low_lying`` the world also holds one to four low-lying rectangles."""
    half = float(rng.uniform(3.5, 5.0) + difficulty * 0.5)
    rects, circles = _walls(half), []
    if difficulty >= 3:
        rects += _corridors(rng, half)
    n_boxes = int(rng.integers(*((2, 5), (4, 8), (6, 11), (4, 9))[difficulty]))
    n_circles = int(rng.integers(*((0, 2), (2, 5), (3, 7), (2, 6))[difficulty]))
    for _ in range(n_boxes):
        long_wall = difficulty >= 2 and rng.random() < 0.3
        hx = rng.uniform(0.8, 2.0) if long_wall else rng.uniform(0.1, 0.75)
        hy = 0.05 if long_wall else rng.uniform(0.1, 0.75)
        rects.append((rng.uniform(-half, half), rng.uniform(-half, half), hx, hy, rng.uniform(-math.pi, math.pi)))
    for _ in range(n_circles):
        circles.append((rng.uniform(-half, half), rng.uniform(-half, half), rng.uniform(0.1, 0.5)))
    rects, low = rects[:MAX_RECTS], [False] * min(len(rects), MAX_RECTS)
    if low_lying:  # drawn last, so that worlds without them stay the same for a seed
        extra = _low_lying(rng, half)[: MAX_RECTS - len(rects)]
        rects, low = rects + extra, low + [True] * len(extra)
    return rects, circles[:MAX_CIRCLES], half, low


LINE_STRETCH = (0.35, 0.65)
"""Where along the start-goal line (fractions of its length) a doorway's wall or a table's centre is drawn."""


def doorway(
    rng: np.random.Generator, start: np.ndarray, goal: np.ndarray, half_width: float, half: float, at: float
) -> list[tuple]:
    """Two wall segments across the start-goal line, leaving one opening 2 W/2 + 0.15-0.40 m wide.

    The wall crosses the line at the fraction ``at`` of the way to the goal (drawn from
    :data:`LINE_STRETCH`), at right angles, and ends inside the arena's walls; the opening's centre lies
    within 1 m of the line. Returns the segments as rectangles.
    """
    along = (goal - start) / np.linalg.norm(goal - start)
    across = np.array([-along[1], along[0]])
    centre = start + (goal - start) * at
    opening = 2 * half_width + rng.uniform(0.15, 0.40)
    offset = rng.uniform(-1.0, 1.0)
    thickness = rng.uniform(0.03, 0.10)
    yaw = math.atan2(across[1], across[0])

    def reach(direction: np.ndarray) -> float:  # to the middle of the arena wall (half + 0.1) along direction
        bound = half + 0.1
        return min((bound - np.sign(d) * c) / abs(d) for c, d in zip(centre, direction, strict=True) if abs(d) > 1e-9)

    segments = []
    for a, b in ((-reach(-across), offset - opening / 2), (offset + opening / 2, reach(across))):
        if b <= a:  # the opening reaches past the arena on this side
            continue
        cx, cy = centre + across * (a + b) / 2
        segments.append((float(cx), float(cy), (b - a) / 2, thickness / 2, yaw))
    return segments


TABLE_DEPTH_M = (0.4, 0.85)
"""Depth of a table along the start-goal line, metres."""


def table_legs(
    rng: np.random.Generator,
    start: np.ndarray,
    goal: np.ndarray,
    half_width: float,
    stretch: tuple[float, float] = LINE_STRETCH,
) -> list[tuple]:
    """The four legs (circles, radius 1-2.5 cm) of a table standing on the start-goal line.

    A robot lower than the table top meets only its legs: two gates one behind the other, as a wide robot
    (DMR3, 0.8 m) meets them under the tables of the closed-loop scenes (:func:`agninav.sim.generate.table`).
    The table's centre lies in ``stretch`` (fractions of the way to the goal) and within 0.3 m of the line,
    its long side across the line and :data:`TABLE_DEPTH_M` deep along it; the gap between the legs across
    the line is 2 W/2 - 0.2 m to 2 W/2 + 0.6 m, so some tables let the robot through and some must be driven
    around.
    """
    along = (goal - start) / np.linalg.norm(goal - start)
    across = np.array([-along[1], along[0]])
    centre = start + (goal - start) * rng.uniform(*stretch) + across * rng.uniform(-0.3, 0.3)
    radius = rng.uniform(0.01, 0.025)
    gap = max(2 * half_width + rng.uniform(-0.2, 0.6), 0.3)
    depth = rng.uniform(*TABLE_DEPTH_M)
    legs = []
    for a in (-1, 1):
        for b in (-1, 1):
            x, y = centre + across * a * (gap / 2 + radius) + along * b * depth / 2
            legs.append((float(x), float(y), float(radius)))
    return legs


def table_stretch(door_at: float, start: np.ndarray, goal: np.ndarray, radius: float) -> tuple[float, float]:
    """Where a table's centre may stand (fractions of the start-goal line) when a doorway's wall crosses the
    line at ``door_at``: the longer of the stretches before and after the wall, within 15-85 % of the line,
    that keep half the deepest table plus the robot's circumradius ``radius`` + 0.1 m from the wall, so the
    robot can stand between the two. Empty (high <= low) when the line is too short for both."""
    keep = (TABLE_DEPTH_M[1] / 2 + radius + 0.1) / float(np.linalg.norm(goal - start))
    before, after = (0.15, door_at - keep), (door_at + keep, 0.85)
    return max(before, after, key=lambda stretch: stretch[1] - stretch[0])


def clearance(rects: list[tuple], circles: list[tuple], point: np.ndarray) -> float:
    """Distance from a point to the nearest obstacle (rectangles by their exact distance), metres."""
    best = np.inf
    for cx, cy, hx, hy, yaw in rects:
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = point[0] - cx, point[1] - cy
        lx, ly = abs(c * dx + s * dy) - hx, abs(-s * dx + c * dy) - hy
        best = min(best, math.hypot(max(lx, 0.0), max(ly, 0.0)) + min(max(lx, ly), 0.0))
    for cx, cy, r in circles:
        best = min(best, math.hypot(point[0] - cx, point[1] - cy) - r)
    return best


def free_space(rects: list[tuple], circles: list[tuple], half: float, clearance_m: float) -> tuple[np.ndarray, float]:
    """Cells whose centre lies at least ``clearance_m`` from every obstacle: (mask, metres per cell).

    The grid is ``2 (half + 0.5)`` metres wide, centred on the arena; OpenCV rasterises the obstacles and
    its exact Euclidean distance transform gives the clearance.
    """
    extent = half + 0.5
    cells = math.ceil(2 * extent / _GRID_M)
    occupied = np.zeros((cells, cells), np.uint8)
    to_px = lambda xy: np.round((np.asarray(xy) + extent) / _GRID_M - 0.5).astype(np.int32)  # noqa: E731
    for cx, cy, hx, hy, yaw in rects:
        c, s = math.cos(yaw), math.sin(yaw)
        corners = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]]) @ np.array([[c, s], [-s, c]]) + (cx, cy)
        cv2.fillConvexPoly(occupied, to_px(corners), 1)
    for cx, cy, r in circles:
        centre = to_px([cx, cy])
        cv2.circle(occupied, (int(centre[0]), int(centre[1])), max(1, round(r / _GRID_M)), 1, -1)
    distance = cv2.distanceTransform((1 - occupied).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return distance * _GRID_M >= clearance_m + _GRID_M / 2, _GRID_M


def reachable(
    rects: list[tuple], circles: list[tuple], half: float, start: np.ndarray, goal: np.ndarray, clearance_m: float
) -> bool:
    """Is there a path from start to goal keeping ``clearance_m`` from every obstacle (grid, 8-connected)?"""
    free, cell = free_space(rects, circles, half, clearance_m)
    _, labels = cv2.connectedComponents(free.astype(np.uint8), connectivity=8)
    extent = half + 0.5
    (sx, sy), (gx, gy) = ((np.asarray(p) + extent) / cell - 0.5 for p in (start, goal))
    a, b = labels[round(sy), round(sx)], labels[round(gy), round(gx)]
    return bool(a != 0 and a == b)


def start_and_goal(
    rng: np.random.Generator,
    rects: list[tuple],
    circles: list[tuple],
    half: float,
    radius: float,
    difficulty: int,
    passage_m: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """A start and a goal with ``radius`` + 0.1 m clearance, 2-9 m apart depending on difficulty.

    With ``passage_m`` > 0 the goal must also be reachable along a path that keeps ``passage_m`` from every
    obstacle (a robot of half-width W/2 driving forward needs W/2): no episode is unsolvable by construction.

    Raises:
        RuntimeError: when no such pair is found in 2000 tries (draw another world).
    """
    lo, hi = ((2.0, 4.0), (3.0, 6.0), (3.0, 8.0), (4.0, 9.0))[difficulty]
    for _ in range(2000):
        start = rng.uniform(-half + radius, half - radius, 2)
        goal = rng.uniform(-half + radius, half - radius, 2)
        if not lo <= np.linalg.norm(goal - start) <= hi:
            continue
        if solvable(rects, circles, half, start, goal, radius, passage_m):
            return start, goal
    raise RuntimeError("no free start and goal found in 2000 tries")


def solvable(
    rects: list[tuple],
    circles: list[tuple],
    half: float,
    start: np.ndarray,
    goal: np.ndarray,
    radius: float,
    passage_m: float,
) -> bool:
    """Do start and goal have ``radius`` + 0.1 m clearance and, with ``passage_m`` > 0, a path keeping it?"""
    if clearance(rects, circles, start) <= radius + 0.1 or clearance(rects, circles, goal) <= radius + 0.1:
        return False
    return passage_m <= 0 or reachable(rects, circles, half, start, goal, passage_m)
