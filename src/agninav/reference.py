"""Straightforward per-column implementations of the label rules.

They follow DESIGN.md section 3 literally, one column at a time, with the band's visibility computed by
sorting and merging intervals. They are the oracle of the tests and the baseline of
``benchmarks/bench_labels.py``; use :func:`agninav.labels.column_min` in real work.
"""

from __future__ import annotations

import numpy as np

from agninav.config import CalibratedCamera
from agninav.labels import (
    FREE,
    OBSTACLE,
    UNKNOWN,
    LabelParams,
    ScanLabels,
    _level_frame,
    check_h_max,
    depth_to_metres,
)


def band_intervals(slopes: np.ndarray, hits: np.ndarray, z_cam: float, h_max: float) -> list[tuple]:
    """Depth intervals [enter, leave] over which rays of the given slopes are inside [0, h_max].

    Args:
        slopes: (v - c_y) / f_y of each ray (positive looks down).
        hits: z-depth at which each ray ends on a surface, metres.
    """
    out = []
    for s, d in zip(slopes, hits, strict=True):
        # Height along the ray is h(z) = z_cam - s z for z in [0, d].
        if s > 0:
            lo, hi = max(0.0, (z_cam - h_max) * (1.0 / s)), min(d, z_cam * (1.0 / s))
        elif s == 0:
            lo, hi = (0.0, d) if z_cam <= h_max else (1.0, 0.0)
        else:
            lo, hi = (0.0, min(d, (z_cam - h_max) * (1.0 / s))) if z_cam <= h_max else (1.0, 0.0)
        if lo <= hi:
            out.append((lo, hi))
    return out


def first_stretch(intervals: list[tuple]) -> tuple[float, float]:
    """(start, end) of the first contiguous stretch of a union of intervals; (inf, -inf) when empty."""
    if not intervals:
        return np.inf, -np.inf
    intervals = sorted(intervals)
    start, end = intervals[0]
    for lo, hi in intervals[1:]:
        if lo > end:
            break
        end = max(end, hi)
    return start, end


def column_min_reference(
    depth: np.ndarray,
    ground_mask: np.ndarray,
    camera: CalibratedCamera,
    h_max: float,
    params: LabelParams | None = None,
) -> ScanLabels:
    """Same contract as :func:`agninav.labels.column_min`, one column at a time."""
    params = params or LabelParams()
    h_max = check_h_max(h_max)
    depth, ground_mask, camera, measured = _level_frame(depth, ground_mask, camera)
    d_all = depth_to_metres(depth).astype(np.float64)
    k, z_cam = camera.intrinsics, camera.mount.z_cam
    rows = np.arange(k.height, dtype=np.float64)
    slopes = (rows - k.cy) / k.fy
    z, x, r, state, blind = (np.full(k.width, np.nan) for _ in range(5))
    for u in range(k.width):
        d, ground = d_all[:, u], ground_mask[:, u]
        valid = np.isfinite(d) & (d > 0)
        heights = z_cam - slopes * d
        candidates = valid & ~ground & (d >= params.r_min) & (d <= params.r_max)
        candidates &= (heights >= 0) & (heights <= h_max)
        start, end = first_stretch(band_intervals(slopes[valid], d[valid], z_cam, h_max))
        blind[u] = start if np.isfinite(start) else np.nan
        if candidates.any():
            state[u] = OBSTACLE
            z[u] = d[candidates].min()
            x[u] = (u - k.cx) * z[u] / k.fx
            r[u] = np.hypot(x[u], z[u])
            continue
        n = measured[u]  # the rows a measured ray reaches (all of them in a level frame)
        coverage_ok = valid.sum() >= params.eta_d * n and (~valid & ~ground).sum() <= params.eta_o * n
        if coverage_ok and np.isfinite(start) and end >= params.r_max:
            state[u], z[u], r[u] = FREE, np.inf, np.inf
        else:
            state[u] = UNKNOWN
    return ScanLabels(
        z=z.astype(np.float32),
        x=x.astype(np.float32),
        range=r.astype(np.float32),
        state=state.astype(np.int8),
        blind_depth=blind.astype(np.float32),
        h_max=h_max,
    )


def nearest_in_band(
    depth: np.ndarray,
    ground_mask: np.ndarray,
    camera: CalibratedCamera,
    h_max: float,
    params: LabelParams | None = None,
) -> np.ndarray:
    """(W,) forward depth of the nearest in-band obstacle point per level-frame column, +inf where none is seen.

    No warp: every measured pixel's 3D point in the gravity-aligned base frame (full extrinsics, any pitch and
    roll) counts where its azimuth puts it, with its height in [0, H_max] and its forward distance in
    [r_min, r_max]. The oracle of what the labels of a pitched camera must hold.
    """
    from agninav.geometry import backproject, optical_to_base_points, pixel_grid

    params = params or LabelParams()
    k = camera.intrinsics
    u, v = pixel_grid(k)
    d = depth_to_metres(depth).astype(np.float64)
    points = optical_to_base_points(backproject(u, v, np.where(d > 0, d, np.nan), k), camera.mount)
    forward, left, up = points[..., 0] - camera.mount.x_cam, points[..., 1], points[..., 2]
    with np.errstate(invalid="ignore"):
        band = (d > 0) & ~ground_mask & (up >= 0) & (up <= h_max)
        band &= (forward >= params.r_min) & (forward <= params.r_max)
        column = np.rint(k.cx - k.fx * left / forward)
    nearest = np.full(k.width, np.inf)
    inside = band & (column >= 0) & (column < k.width)
    np.minimum.at(nearest, column[inside].astype(np.intp), forward[inside])
    return nearest
