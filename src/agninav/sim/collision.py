"""The 2.5D collision world of a scene: obstacle footprints with vertical extents.

Every primitive becomes a 2D footprint (an oriented rectangle or a circle, in the world frame: x, y
metres) with its vertical extent [z_min, z_max]. A robot with embodiment c_e collides when its footprint
rectangle meets an obstacle whose extent meets [0, H_max] (DESIGN.md section 5). A 2D ray cast at a
height band gives a simulated planar LiDAR and ground-truth scans.

Footprint intersection uses shapely (an STR tree of the footprints); ray casting is analytic in numpy,
vectorised over rays and obstacles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.strtree import STRtree

from agninav.config import Embodiment
from agninav.sim.scene import Scene

CIRCLE_SEGMENTS = 32
"""Polygon sides used for a cylinder's footprint in intersection tests (circumscribed: never smaller)."""


@dataclass(frozen=True)
class Pose2D:
    """A robot pose in the world frame: position (m) and heading (rad, counter-clockwise from x)."""

    x: float
    y: float
    yaw: float


def integrate(pose: Pose2D, v: float, w: float, dt: float) -> Pose2D:
    """Exact unicycle motion over ``dt`` at constant (v, w) (an arc, or a line when w is 0)."""
    if abs(w) < 1e-9:
        return Pose2D(pose.x + v * dt * math.cos(pose.yaw), pose.y + v * dt * math.sin(pose.yaw), pose.yaw)
    yaw = pose.yaw + w * dt
    r = v / w
    return Pose2D(
        pose.x + r * (math.sin(yaw) - math.sin(pose.yaw)),
        pose.y - r * (math.cos(yaw) - math.cos(pose.yaw)),
        math.atan2(math.sin(yaw), math.cos(yaw)),
    )


def footprint_polygon(pose: Pose2D, embodiment: Embodiment) -> shapely.Polygon:
    """The footprint rectangle x in [-L2, L1], y in [-W/2, W/2] of the base frame, placed at ``pose``."""
    corners = embodiment.footprint_corners()
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    world = corners @ np.array([[c, s], [-s, c]]) + (pose.x, pose.y)
    return shapely.Polygon(world)


class CollisionWorld:
    """Obstacle footprints and vertical extents of one scene."""

    def __init__(self, scene: Scene) -> None:
        prims = scene.primitives
        self.names = [p.name for p in prims]
        self.hazards = [p.hazard for p in prims]
        self.z_min = np.array([p.z_min for p in prims])
        self.z_max = np.array([p.z_max for p in prims])
        self.is_box = np.array([p.shape == "box" for p in prims])
        self.centre = np.array([(p.x, p.y) for p in prims]).reshape(-1, 2)
        self.yaw = np.array([p.yaw for p in prims])
        self.half = np.array([(p.size[0] / 2, p.size[1] / 2) for p in prims]).reshape(-1, 2)
        self.radius = np.array([p.size[0] for p in prims])
        polygons = []
        for p in prims:
            if p.shape == "box":
                pose = Pose2D(p.x, p.y, p.yaw)
                e = Embodiment(h_max=1.0, l1=p.size[0] / 2, l2=p.size[0] / 2, half_width=p.size[1] / 2)
                polygons.append(footprint_polygon(pose, e))
            else:
                r = p.size[0] / math.cos(math.pi / CIRCLE_SEGMENTS)
                polygons.append(shapely.Point(p.x, p.y).buffer(r, quad_segs=CIRCLE_SEGMENTS // 4))
        self.polygons = np.array(polygons, dtype=object)
        self._tree = STRtree(self.polygons)

    def colliding(self, pose: Pose2D, embodiment: Embodiment) -> list[int]:
        """Indices of the obstacles that meet the footprint at ``pose`` and the band [0, H_max]."""
        hits = self._tree.query(footprint_polygon(pose, embodiment), predicate="intersects")
        return sorted(int(i) for i in hits if self.z_min[i] <= embodiment.h_max)

    def nearest(self, pose: Pose2D, embodiment: Embodiment, within: float) -> tuple[int, float]:
        """The obstacle reaching into [0, H_max] nearest to the footprint at ``pose``, if it lies within
        ``within`` metres: (index, distance in metres), or (-1, inf)."""
        footprint = footprint_polygon(pose, embodiment)
        best = (-1, math.inf)
        for i in self._tree.query(footprint.buffer(within)):
            distance = footprint.distance(self.polygons[i])
            if self.z_min[i] <= embodiment.h_max and distance <= within and distance < best[1]:
                best = (int(i), float(distance))
        return best

    def collides(self, pose: Pose2D, embodiment: Embodiment) -> bool:
        """True when the robot's footprint rectangle meets an obstacle reaching into [0, H_max]."""
        return bool(self.colliding(pose, embodiment))

    def ray_cast(
        self,
        origin: tuple[float, float],
        angles: np.ndarray,
        band: tuple[float, float],
        max_range: float = np.inf,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Distance along each ray to the first obstacle whose extent meets the height ``band``.

        Args:
            origin: (x, y) in the world frame, metres.
            angles: (N,) world-frame ray directions, radians.
            band: (h_lo, h_hi) heights above the floor, metres.
            max_range: rays that hit nothing nearer report inf.

        Returns:
            ranges (N,) float64 metres (inf = no hit within max_range) and the index of the obstacle hit
            (N,) int (-1 = none).
        """
        angles = np.asarray(angles, dtype=np.float64)
        d = np.stack([np.cos(angles), np.sin(angles)], axis=-1)  # (N, 2)
        active = (self.z_min <= band[1]) & (self.z_max >= band[0])
        t = np.full((len(angles), len(self.names)), np.inf)
        rel = np.asarray(origin, dtype=np.float64) - self.centre  # (M, 2)
        boxes = np.flatnonzero(active & self.is_box)
        if len(boxes):
            c, s = np.cos(self.yaw[boxes]), np.sin(self.yaw[boxes])
            # Ray in each box's own frame, then the slab method.
            o_local = np.stack([c * rel[boxes, 0] + s * rel[boxes, 1], -s * rel[boxes, 0] + c * rel[boxes, 1]], -1)
            d_local = np.stack([d[:, None, 0] * c + d[:, None, 1] * s, -d[:, None, 0] * s + d[:, None, 1] * c], -1)
            with np.errstate(divide="ignore", invalid="ignore"):
                t1 = (-self.half[boxes] - o_local) / d_local
                t2 = (self.half[boxes] - o_local) / d_local
            inside_slab = np.abs(o_local) <= self.half[boxes]
            t_lo = np.where(np.isnan(t1), np.where(inside_slab, -np.inf, np.inf), np.minimum(t1, t2))
            t_hi = np.where(np.isnan(t1), np.where(inside_slab, np.inf, -np.inf), np.maximum(t1, t2))
            near, far = t_lo.max(-1), t_hi.min(-1)
            hit = (near <= far) & (far >= 0)
            t[:, boxes] = np.where(hit, np.maximum(near, 0.0), np.inf)
        circles = np.flatnonzero(active & ~self.is_box)
        if len(circles):
            # |rel + t d|^2 = r^2, with |d| = 1.
            b = d @ rel[circles].T  # (N, K)
            cc = (rel[circles] ** 2).sum(-1) - self.radius[circles] ** 2
            disc = b**2 - cc
            with np.errstate(invalid="ignore"):
                root = np.sqrt(disc)
            t_near, t_far = -b - root, -b + root
            hit = (disc >= 0) & (t_far >= 0)
            t[:, circles] = np.where(hit, np.maximum(t_near, 0.0), np.inf)
        index = np.argmin(t, axis=1) if t.shape[1] else np.zeros(len(angles), int)
        ranges = t[np.arange(len(angles)), index] if t.shape[1] else np.full(len(angles), np.inf)
        miss = ~(ranges <= max_range)
        return np.where(miss, np.inf, ranges), np.where(miss, -1, index)
