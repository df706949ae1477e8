"""A built-in sample scene, ray-cast exactly without any renderer: the demo frame and a test oracle.

The scene is a room of axis-aligned boxes on a floor, in a world frame that coincides with the robot
base frame at the origin (x forward, y left, z up, metres). It holds one obstacle of each hazard class
the paper cares about: a table top at 0.70-0.74 m on thin legs and a hanging bar at 0.50-0.56 m
(overhanging), a 6 cm box (low-lying), and walls, a pole and a cabinet (ordinary); a doorway in the
front wall opens onto a second room whose far wall lies beyond the default r_max (5 m), so some
columns are confirmed free. Because depth, the
ground mask and the obstacle extents are known exactly, tests can check labels against geometry.

Procedural MuJoCo scenes (``agninav.sim``) replace this for training data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from agninav.config import CalibratedCamera
from agninav.data.format import Frame
from agninav.geometry import optical_to_base, pixel_grid


@dataclass(frozen=True)
class Box:
    """An axis-aligned box obstacle in the world frame, metres."""

    name: str
    hazard: str
    """``overhanging``, ``low-lying`` or ``ordinary``."""
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    rgb: tuple[int, int, int]


def _table(x0: float, x1: float, y0: float, y1: float, top: float, leg: float = 0.04) -> list[Box]:
    colour = (150, 100, 60)
    boxes = [Box("table_top", "overhanging", (x0, y0, top - 0.04), (x1, y1, top), colour)]
    for i, (x, y) in enumerate(((x0, y0), (x0, y1 - leg), (x1 - leg, y0), (x1 - leg, y1 - leg))):
        boxes.append(Box(f"table_leg_{i}", "ordinary", (x, y, 0.0), (x + leg, y + leg, top - 0.04), colour))
    return boxes


SAMPLE_SCENE: tuple[Box, ...] = (
    Box("wall_front_left", "ordinary", (4.5, 0.7, 0.0), (4.6, 3.0, 2.5), (200, 200, 190)),
    Box("wall_front_right", "ordinary", (4.5, -3.0, 0.0), (4.6, -0.5, 2.5), (200, 200, 190)),
    Box("door_lintel", "overhanging", (4.5, -0.5, 2.0), (4.6, 0.7, 2.5), (200, 200, 190)),
    Box("wall_left", "ordinary", (-1.0, 2.5, 0.0), (9.1, 2.6, 2.5), (190, 200, 205)),
    Box("wall_right", "ordinary", (-1.0, -2.6, 0.0), (9.1, -2.5, 2.5), (205, 195, 190)),
    Box("wall_far", "ordinary", (9.0, -2.6, 0.0), (9.1, 2.6, 2.5), (180, 185, 200)),
    Box("ceiling", "overhanging", (-1.0, -2.6, 2.5), (9.1, 2.6, 2.6), (235, 235, 230)),
    *_table(1.6, 2.4, -1.4, -0.4, top=0.74),
    Box("hanging_bar", "overhanging", (1.5, 0.3, 0.50), (1.56, 1.3, 0.56), (60, 60, 180)),
    Box("low_box", "low-lying", (0.9, 0.1, 0.0), (1.2, 0.5, 0.06), (200, 60, 40)),
    Box("pole", "ordinary", (2.8, 0.2, 0.0), (2.88, 0.28, 2.0), (90, 90, 90)),
    Box("cabinet", "ordinary", (3.0, 1.6, 0.0), (3.6, 2.4, 1.0), (120, 150, 90)),
)


@numba.njit(cache=True, nogil=True)
def _ray_cast_kernel(dirs, origin, lo, hi):  # pragma: no cover
    """Nearest hit of each ray (slab method): depth, hit index (-1 none, 0 floor, 1 + box) and face axis."""
    rows, cols = dirs.shape[:2]
    depth = np.full((rows, cols), np.inf)
    hit = np.full((rows, cols), -1, np.int64)
    axis = np.full((rows, cols), 2, np.int64)
    for v in range(rows):
        for u in range(cols):
            if dirs[v, u, 2] < 0.0:
                depth[v, u] = -origin[2] / dirs[v, u, 2]
                hit[v, u] = 0
            for b in range(lo.shape[0]):
                t_near, t_far, near_axis = -np.inf, np.inf, 2
                for a in range(3):
                    d = dirs[v, u, a]
                    if d == 0.0:
                        if origin[a] < lo[b, a] or origin[a] > hi[b, a]:
                            t_near, t_far = np.inf, -np.inf
                        continue
                    t1 = (lo[b, a] - origin[a]) / d
                    t2 = (hi[b, a] - origin[a]) / d
                    if t1 > t2:
                        t1, t2 = t2, t1
                    if t1 > t_near:
                        t_near, near_axis = t1, a
                    t_far = min(t_far, t2)
                if t_near <= t_far and t_near > 0.0 and t_near < depth[v, u]:
                    depth[v, u], hit[v, u], axis[v, u] = t_near, b + 1, near_axis
    return depth, hit, axis


def ray_cast(camera: CalibratedCamera, boxes: tuple[Box, ...] = SAMPLE_SCENE) -> tuple[np.ndarray, ...]:
    """Cast one ray per pixel centre from a camera at the base origin's mount pose.

    Returns:
        depth (H, W) float64 z-depth in metres (inf where nothing is hit), hit index (H, W) int
        (-1 nothing, 0 floor, 1 + i box i), and the hit axis (H, W) int (0/1/2 = x/y/z face normal).
    """
    k = camera.intrinsics
    u, v = pixel_grid(k)
    # Directions with unit optical z, so the ray parameter is the z-depth.
    dirs_optical = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)], axis=-1)
    t_base = optical_to_base(camera.mount)
    dirs = np.ascontiguousarray(dirs_optical @ t_base[:3, :3].T)
    lo = np.array([b.lo for b in boxes], dtype=np.float64).reshape(-1, 3)
    hi = np.array([b.hi for b in boxes], dtype=np.float64).reshape(-1, 3)
    return _ray_cast_kernel(dirs, t_base[:3, 3].copy(), lo, hi)


def render_sample_frame(
    camera: CalibratedCamera,
    *,
    frame_id: str = "sample",
    seed: int = 0,
    depth_noise_m: float = 0.0,
    boxes: tuple[Box, ...] = SAMPLE_SCENE,
) -> Frame:
    """RGB, depth and ground mask of the sample scene seen by ``camera`` standing at the origin.

    Args:
        camera: calibration; its mount places the camera (z_cam, x_cam, pitch, roll).
        frame_id: the frame's id.
        seed: seeds the image noise and the optional depth noise.
        depth_noise_m: standard deviation of Gaussian depth noise proportional to depth^2 / 4 m.
        boxes: the scene.
    """
    rng = np.random.default_rng(seed)
    depth, hit, axis = ray_cast(camera, boxes)
    k = camera.intrinsics
    t_base = optical_to_base(camera.mount)
    u, v = pixel_grid(k)
    dirs_optical = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)], axis=-1)
    points = t_base[:3, 3] + np.where(np.isfinite(depth), depth, 0.0)[..., None] * (dirs_optical @ t_base[:3, :3].T)
    rgb = np.zeros((*depth.shape, 3))
    tiles = (np.floor(points[..., 0] / 0.5) + np.floor(points[..., 1] / 0.5)) % 2
    floor_rgb = np.where(tiles[..., None] > 0, [170.0, 160.0, 140.0], [120.0, 110.0, 95.0])
    rgb = np.where((hit == 0)[..., None], floor_rgb, rgb)
    shade = np.array([0.8, 0.65, 1.0])[axis]
    for i, box in enumerate(boxes):
        rgb = np.where((hit == i + 1)[..., None], np.asarray(box.rgb, float) * shade[..., None], rgb)
    sky = np.array([225.0, 230.0, 235.0])
    rgb = np.where((hit < 0)[..., None], sky, rgb)
    rgb = np.clip(rgb + rng.normal(0.0, 3.0, rgb.shape), 0, 255).astype(np.uint8)
    if depth_noise_m > 0:
        depth = depth + rng.normal(0.0, 1.0, depth.shape) * depth_noise_m * depth**2 / 4.0
    depth_m = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float32)
    return Frame(
        frame_id=frame_id,
        rgb=rgb,
        depth=depth_m,
        ground_mask=hit == 0,
        camera=camera,
        scene_id="sample-room",
        split="test",
        source="agninav.data.sample",
        extra={"seed": seed, "depth_noise_m": depth_noise_m},
    )
