"""Traversability masks without a segmentation network: fit the floor plane and keep the pixels on it.

RANSAC on back-projected depth, constrained by what we know about the robot: the floor lies about
``z_cam`` below the camera and its normal is close to "up" given the camera's pitch and roll. The floor is
the lowest such plane that carries at least ``min_share`` of the valid pixels (a large table top or bed
above it is a horizontal plane too, and may carry more); the least-squares refinement must still meet both
constraints, and a frame with no such plane has no fit. Pixels within ``inlier_m`` of the fitted plane are
ground. Where the camera's height is not known in advance (a recording whose poses give only the attitude, an
accelerometer), ``known_height=False`` drops the height constraint: the floor is then the lowest large plane
perpendicular to gravity, and the fit's offset is the camera's height above it. Generic RANSAC (scikit-learn,
Open3D) cannot take those constraints, and the fit is a few lines of numpy, so it is written here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agninav.config import CalibratedCamera
from agninav.geometry import backproject, optical_to_base, pixel_grid


@dataclass(frozen=True)
class FloorFit:
    """A floor plane n . p + d = 0 in the optical frame (n unit, pointing up; p in metres)."""

    normal: np.ndarray
    offset: float
    inlier_share: float
    """Share of the sampled valid pixels on the plane."""
    fitted: bool
    """False when no plane met the constraints and the nominal plane (from the calibration) is used."""

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed height of optical-frame points above the plane, metres."""
        return points @ self.normal + self.offset


def nominal_floor(camera: CalibratedCamera) -> tuple[np.ndarray, float]:
    """The floor plane the calibration predicts: up vector in the optical frame and offset z_cam."""
    up = optical_to_base(camera.mount)[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    return up, camera.mount.z_cam


def fit_floor(
    depth: np.ndarray,
    camera: CalibratedCamera,
    *,
    height_tolerance_m: float = 0.15,
    angle_tolerance_deg: float = 10.0,
    inlier_m: float = 0.03,
    iterations: int = 200,
    stride: int = 4,
    min_share: float = 0.02,
    seed: int = 0,
    known_height: bool = True,
) -> FloorFit:
    """Constrained RANSAC fit of the floor plane to a depth image.

    Args:
        depth: (H, W) float32 z-depth in metres (0/NaN/inf = no measurement).
        camera: calibration; z_cam, pitch and roll constrain the plane.
        height_tolerance_m: allowed |camera height above the plane - z_cam|.
        angle_tolerance_deg: allowed angle between the plane normal and the calibrated "up".
        inlier_m: distance from the plane that counts as on it.
        iterations: RANSAC hypotheses.
        stride: pixel subsampling for the fit.
        min_share: least share of the valid pixels on the plane for it to count as the floor seen.
        seed: seeds the sampling.
        known_height: False when the camera's height is not known in advance (a recording's poses give the
            attitude only, or nothing gives it): no height constraint, the floor is the lowest plane within
            the angle tolerance that has enough support, and the returned offset is the camera's height above
            it. The camera's z_cam is then not used.

    Returns:
        The fit, or with ``fitted`` False the calibration's nominal plane: no plane met the constraints
        with enough support (a frame that shows no floor).
    """
    up, z_cam = nominal_floor(camera)
    u, v = pixel_grid(camera.intrinsics)
    d = depth[::stride, ::stride].astype(np.float64)
    valid = np.isfinite(d) & (d > 0)
    points = backproject(u[::stride, ::stride][valid], v[::stride, ::stride][valid], d[valid], camera.intrinsics)
    # Only points that could be floor under the calibration's own tolerance take part; without a known
    # height every point below the camera could be.
    near_floor = np.abs(points @ up + z_cam) < height_tolerance_m + 0.2 if known_height else points @ up < 0
    candidates = points[near_floor]
    if len(candidates) < 3:
        return FloorFit(up, z_cam, 0.0, False)
    rng = np.random.default_rng(seed)
    cos_tol = math.cos(math.radians(angle_tolerance_deg))

    def admissible(n: np.ndarray, offset: float) -> bool:
        height_ok = abs(offset - z_cam) <= height_tolerance_m if known_height else offset > 0
        return n @ up >= cos_tol and height_ok

    def ransac(points_: np.ndarray) -> tuple[np.ndarray, float, int] | None:
        best = None
        for _ in range(iterations if len(points_) >= 3 else 0):
            a, b, c = points_[rng.choice(len(points_), 3, replace=False)]
            n = np.cross(b - a, c - a)
            norm = np.linalg.norm(n)
            if norm < 1e-9:
                continue
            n = n / norm
            n = n if n @ up >= 0 else -n
            offset = float(-n @ a)
            if not admissible(n, offset):
                continue
            count = int((np.abs(points_ @ n + offset) < inlier_m).sum())
            if count > (best[2] if best else 0):
                best = (n, offset, count)
        return best

    enough = max(3, min_share * len(points))
    plane = ransac(candidates)
    if plane is None or plane[2] < enough:
        return FloorFit(up, z_cam, 0.0 if plane is None else plane[2] / len(points), False)
    # A large horizontal plane above the floor (a table top, a bed) can carry the most points: the floor is the
    # lowest plane with enough support, so look below the one found until there is none.
    while True:
        n, offset, _ = plane
        lower = ransac(candidates[candidates @ n + offset < -2 * inlier_m])
        if lower is None or lower[2] < enough:
            break
        plane = lower
    n, offset, _ = plane
    inliers = candidates[np.abs(candidates @ n + offset) < inlier_m]
    # Least-squares refinement on the inliers; it must still meet the constraints.
    centre = inliers.mean(axis=0)
    # Only V is needed: full_matrices=False keeps U at N x 3 instead of N x N (seconds and gigabytes at 640 x 480).
    refined = np.linalg.svd(inliers - centre, full_matrices=False)[2][-1]
    refined = refined if refined @ up >= 0 else -refined
    if admissible(refined, float(-refined @ centre)):
        n, offset = refined, float(-refined @ centre)
    return FloorFit(n, float(offset), len(inliers) / len(points), True)


def floor_mask(depth: np.ndarray, camera: CalibratedCamera, fit: FloorFit, inlier_m: float = 0.03) -> np.ndarray:
    """(H, W) bool: pixels with valid depth within ``inlier_m`` of the fitted floor plane."""
    u, v = pixel_grid(camera.intrinsics)
    d = np.where(np.isfinite(depth) & (depth > 0), depth, np.nan)
    heights = fit.height(backproject(u, v, d, camera.intrinsics))
    return np.abs(heights) < inlier_m
