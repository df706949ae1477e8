"""Per-column scans (predicted or labelled) to a LaserScan in the base frame and to the planner's bins.

Paper IV-A: each scan column is a horizontal ray of the camera; its point (x, z) in the level optical
frame (x right, z forward) moves to the base frame (REP-103: x forward, y left) as
(z + x_cam, -x). A LaserScan cell takes the minimum valid range among the columns that fall in it;
the planner scan downsamples the LaserScan to K = 64 uniform polar bins with the same nearest-obstacle
rule.

Values follow REP-117: a finite range is an obstacle, +inf is confirmed free space ("no return within
range_max"), NaN is unknown, -inf is an obstacle closer than range_min. When the columns of a cell
disagree, the cell takes the nearest obstacle if there is one, otherwise -inf if any column is too
close, otherwise NaN if any column is unknown, and +inf only when every column is free.

Columns are assigned to cells by their angular *footprint* (the wedge between the column's pixel
edges), not by their centre ray alone, so no cell can stay empty because of the non-uniform angular
spacing of image columns (the defect of depthimage_to_laserscan, whose uniform bins over atan-spaced
columns leave some bins never filled).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from agninav.config import CalibratedCamera
from agninav.errors import InputError
from agninav.labels import LabelParams, ScanLabels, check_range_limits

PLANNER_BINS = 64
"""K, the number of polar bins of the DRL-DCLP scan."""

_UNKNOWN_KEY = 1e30  # orders NaN between every finite range and +inf in a min-reduction


@dataclass(frozen=True)
class LaserScan:
    """A sensor_msgs/LaserScan-like record in the robot base frame (REP-103 angles, REP-117 values).

    ``ranges[i]`` is at angle ``angle_min + i * angle_increment`` (radians, counter-clockwise from the
    base x axis, so the image's rightmost column has the most negative angle).
    """

    angle_min: float
    angle_max: float
    angle_increment: float
    range_min: float
    range_max: float
    ranges: np.ndarray
    """(n,) float32 metres: finite obstacle, +inf free, NaN unknown, -inf too close."""
    blind_ranges: np.ndarray
    """(n,) float32 metres: range from which the protected band was observed in the cell (the largest
    of its columns'), NaN where unknown. Space closer than this was not seen by the camera."""
    frame_id: str = "base_link"
    scan_time: float = 0.0
    time_increment: float = 0.0

    @property
    def angles(self) -> np.ndarray:
        """(n,) float64 angle of every range, radians."""
        return self.angle_min + self.angle_increment * np.arange(len(self.ranges))

    def points(self) -> np.ndarray:
        """(m, 2) base-frame (x, y) of the finite ranges, metres."""
        finite = np.isfinite(self.ranges)
        a, r = self.angles[finite], self.ranges[finite].astype(np.float64)
        return np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)

    def message_fields(self) -> dict:
        """The fields of a sensor_msgs/LaserScan after its header, by name, as every ROS 2 transport writes them
        (the DDS node, rclpy, bags): float angles and limits, float32 ranges, no intensities."""
        return {
            "angle_min": float(self.angle_min),
            "angle_max": float(self.angle_max),
            "angle_increment": float(self.angle_increment),
            "time_increment": float(self.time_increment),
            "scan_time": float(self.scan_time),
            "range_min": float(self.range_min),
            "range_max": float(self.range_max),
            "ranges": np.asarray(self.ranges, dtype=np.float32),
            "intensities": np.zeros(0, np.float32),
        }


@dataclass(frozen=True)
class PlannerScan:
    """The planner's K-bin scan: every bin holds a range in [range_min, range_max] (empty = range_max)."""

    ranges: np.ndarray
    """(K,) float32 metres, nearest obstacle per bin; free, unknown or empty bins hold range_max."""
    observed: np.ndarray
    """(K,) bool, False where every contributing LaserScan cell was unknown (NaN)."""
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float

    @property
    def angles(self) -> np.ndarray:
        """(K,) float64 bin-centre angles, radians (REP-103)."""
        return self.angle_min + self.angle_increment * np.arange(len(self.ranges))


def camera_fov(camera: CalibratedCamera) -> tuple[float, float]:
    """(angle_min, angle_max) of the camera's horizontal field of view in the base frame, radians.

    The limits are the outer pixel edges u = -0.5 and u = W - 0.5 of a level camera, seen from far away.
    """
    k = camera.intrinsics
    return -math.atan((k.width - 0.5 - k.cx) / k.fx), math.atan((k.cx + 0.5) / k.fx)


def floor_blind_range(camera: CalibratedCamera) -> float:
    """Distance ahead of the base origin at which the camera's lowest image row meets the floor, metres.

    Nearer than this a forward camera sees nothing lower than its bottom ray (a cable, a low box), so a
    planner must not take the scan's silence there as free floor (the scan memory keeps what it saw). The
    nominal mount's pitch counts (tilting down shortens it); +inf when the bottom ray never meets the floor.
    """
    k, mount = camera.intrinsics, camera.mount
    below_horizon = math.atan((k.height - 0.5 - k.cy) / k.fy) + mount.pitch
    if below_horizon <= 0.0:
        return math.inf
    return max(0.0, mount.x_cam + mount.z_cam / math.tan(below_horizon))


def column_edges(camera: CalibratedCamera, n_columns: int) -> np.ndarray:
    """(n_columns + 1,) pixel-u edges of scan columns that split the image width evenly.

    With ``n_columns == width`` these are the pixel edges u - 0.5 and u + 0.5; with fewer columns each scan
    column stands for a group of image columns (as for I2S presets with fewer queries).
    """
    return np.linspace(-0.5, camera.intrinsics.width - 0.5, n_columns + 1)


def columns_from_prediction(
    x: np.ndarray, z: np.ndarray, validity: np.ndarray, tau: float = 0.5
) -> tuple[np.ndarray, np.ndarray]:
    """I2S output (x, z, validity) per column -> (x, z) with z = +inf ("no return") where validity < tau.

    Args:
        x, z: (W_s,) predicted lateral and forward coordinates in the level optical frame, metres.
        validity: (W_s,) predicted confidence in [0, 1].
        tau: confidence threshold (paper Eq. 6, tau = 0.5).
    """
    x, z, validity = (np.asarray(a, dtype=np.float64) for a in (x, z, validity))
    if not (x.shape == z.shape == validity.shape and x.ndim == 1):
        raise InputError(f"x, z, validity must be equal 1-D arrays, got {x.shape}, {z.shape}, {validity.shape}")
    keep = (validity >= tau) & np.isfinite(x) & np.isfinite(z) & (z > 0)
    return np.where(keep, x, np.nan), np.where(keep, z, np.where(np.isnan(validity), np.nan, np.inf))


@numba.njit(cache=True, nogil=True)
def _cell_span(lo, hi, start, inc, n):  # pragma: no cover
    """First and last of n uniform cells from ``start`` (width ``inc``) that the angle interval [lo, hi)
    overlaps; an interval that overlaps none goes to the nearest end cell."""
    first = min(max(math.floor((lo - start) / inc), 0), n - 1)
    return first, max(min(max(math.ceil((hi - start) / inc) - 1, 0), n - 1), first)


@numba.njit(cache=True, nogil=True)
def _laser_scan_cells(
    x, z, blind_depth, width, cx, fx, x_cam, range_min, range_max, start, inc, n_cells, free_as_range_max
):  # pragma: no cover
    """(ranges, blind_ranges) of the LaserScan cells, float32, by the rules of :func:`columns_to_laser_scan`.

    Column i spans the pixel edges i W / n_columns - 0.5 and the next (as ``column_edges``). An obstacle's
    wedge is the angle those edges subtend at its point's depth, centred on the point; a column without one
    takes the wedge seen from far away."""
    n_columns = len(z)
    step = width / n_columns  # the edges as np.linspace makes them, value for value
    cell_keys = np.full(n_cells, np.inf)
    blind = np.full(n_cells, -np.inf)
    counts = np.zeros(n_cells, np.int64)
    lateral_right = (-0.5 - cx) / fx  # x / z of the column's edges
    for i in range(n_columns):
        lateral_left = lateral_right
        edge = (i + 1) * step - 0.5 if i + 1 < n_columns else width - 0.5
        lateral_right = (edge - cx) / fx
        mid = (lateral_left + lateral_right) / 2
        obstacle = np.isfinite(z[i])
        depth = z[i] if obstacle else 1e9
        bx, by = depth + x_cam, -(x[i] if obstacle else mid * depth)
        centre = math.atan2(by, bx)
        left = math.atan2(-lateral_left * depth, depth + x_cam)
        half = abs(left - math.atan2(-lateral_right * depth, depth + x_cam)) / 2.0
        if obstacle:
            r = math.hypot(bx, by)
            key = np.inf if r > range_max else (-np.inf if r < range_min else r)
        else:
            key = _UNKNOWN_KEY if np.isnan(z[i]) else z[i]
        b = blind_depth[i]
        b_range = math.hypot(b + x_cam, mid * b) if np.isfinite(b) else -np.inf
        first, last = _cell_span(centre - half, centre + half, start, inc, n_cells)
        for c in range(first, last + 1):
            cell_keys[c] = min(cell_keys[c], key)
            blind[c] = max(blind[c], b_range)
            counts[c] += 1
    ranges = np.empty(n_cells, np.float32)
    blind_ranges = np.empty(n_cells, np.float32)
    for c in range(n_cells):
        key = cell_keys[c]
        if key == _UNKNOWN_KEY or counts[c] == 0:
            ranges[c] = np.nan
        else:
            ranges[c] = range_max if free_as_range_max and key == np.inf else key
        blind_ranges[c] = blind[c] if np.isfinite(blind[c]) else np.nan
    return ranges, blind_ranges


@numba.njit(cache=True, nogil=True)
def _planner_bins(cell_ranges, cell_min, cell_inc, range_min, range_max, start, inc, k):  # pragma: no cover
    """(ranges float32, observed) of the planner's k bins, by the rules of :func:`planner_scan`."""
    keys = np.full(k, np.inf)
    counts = np.zeros(k, np.int64)
    half = cell_inc / 2
    for j in range(len(cell_ranges)):
        a = cell_min + cell_inc * j
        r = np.float64(cell_ranges[j])
        key = _UNKNOWN_KEY if np.isnan(r) else r
        first, last = _cell_span(a - half, a + half, start, inc, k)
        for b in range(first, last + 1):
            keys[b] = min(keys[b], key)
            counts[b] += 1
    ranges = np.empty(k, np.float32)
    observed = np.empty(k, np.bool_)
    for b in range(k):
        key = keys[b]
        observed[b] = key != _UNKNOWN_KEY and counts[b] > 0
        if not observed[b] or key == np.inf:
            ranges[b] = range_max
        elif key == -np.inf:
            ranges[b] = range_min
        else:
            ranges[b] = min(max(key, range_min), range_max)
    return ranges, observed


def columns_to_laser_scan(
    x: np.ndarray,
    z: np.ndarray,
    camera: CalibratedCamera,
    *,
    blind_depth: np.ndarray | None = None,
    n_cells: int | None = None,
    range_min: float = LabelParams.r_min,
    range_max: float = LabelParams.r_max,
    no_return: str = "inf",
    frame_id: str = "base_link",
    scan_time: float = 0.0,
) -> LaserScan:
    """Per-column points in the level optical frame -> LaserScan in the base frame.

    Args:
        x: (W_s,) lateral coordinate of each column's obstacle, metres (optical x, right positive).
        z: (W_s,) forward depth, metres: finite obstacle, +inf free, NaN unknown, -inf too close.
            Column i covers image pixels between ``column_edges(camera, W_s)[i]`` and ``[i + 1]``.
        camera: level-frame calibration (intrinsics, x_cam).
        blind_depth: (W_s,) optional forward depth from which each column's band was observed, metres.
        n_cells: number of LaserScan cells; default W_s.
        range_min, range_max: metres; obstacles farther than range_max count as free (+inf), nearer than
            range_min as too close (-inf).
        no_return: ``"inf"`` (REP-117) or ``"range_max"`` (the paper: free cells report range_max).
        frame_id, scan_time: copied to the record.

    Raises:
        InputError: mismatched lengths (x, z, blind_depth), an unknown ``no_return`` or bad range limits.
    """
    check_range_limits(range_min, range_max)
    x = np.asarray(x, dtype=np.float64)
    z = np.asarray(z, dtype=np.float64)
    if x.shape != z.shape or x.ndim != 1 or len(x) == 0:
        raise InputError(f"x and z must be equal non-empty 1-D arrays, got {x.shape} and {z.shape}")
    if no_return not in ("inf", "range_max"):
        raise InputError(f"no_return = {no_return!r}: must be 'inf' or 'range_max'")
    n_columns = len(z)
    n_cells = n_columns if n_cells is None else int(n_cells)
    if n_cells < 1:
        raise InputError(f"n_cells = {n_cells}: must be >= 1")
    k = camera.intrinsics
    blind_depth = np.full(n_columns, np.nan) if blind_depth is None else np.asarray(blind_depth, dtype=np.float64)
    if blind_depth.shape != z.shape:
        raise InputError(f"blind_depth must have the shape of z, {z.shape}, got {blind_depth.shape}")
    fov_min, fov_max = camera_fov(camera)
    inc = (fov_max - fov_min) / n_cells
    ranges, blind_ranges = _laser_scan_cells(
        x,
        z,
        blind_depth,
        float(k.width),
        k.cx,
        k.fx,
        camera.mount.x_cam,
        range_min,
        range_max,
        fov_min,
        inc,
        n_cells,
        no_return == "range_max",
    )
    return LaserScan(
        angle_min=fov_min + inc / 2,
        angle_max=fov_max - inc / 2,
        angle_increment=inc,
        range_min=range_min,
        range_max=range_max,
        ranges=ranges,
        blind_ranges=blind_ranges,
        frame_id=frame_id,
        scan_time=scan_time,
    )


def labels_to_laser_scan(labels: ScanLabels, camera: CalibratedCamera, **kwargs) -> LaserScan:
    """:func:`columns_to_laser_scan` of labels (z carries their REP-117 values; blind depth included)."""
    z = np.where(labels.range == -np.inf, -np.inf, labels.z)
    return columns_to_laser_scan(labels.x, z, camera, blind_depth=labels.blind_depth, **kwargs)


def planner_scan(scan: LaserScan, k: int = PLANNER_BINS) -> PlannerScan:
    """Downsample a LaserScan to K uniform polar bins over the same field of view (nearest obstacle).

    Too-close cells give range_min; free, unknown and empty bins give range_max (the paper's rule); the
    ``observed`` mask tells unknown bins apart so that a safety layer can treat them differently.
    """
    if k < 1:
        raise InputError(f"k = {k}: the planner scan needs at least one bin")
    half = scan.angle_increment / 2
    fov_min, fov_max = scan.angle_min - half, scan.angle_max + half
    inc = (fov_max - fov_min) / k
    ranges, observed = _planner_bins(
        scan.ranges, scan.angle_min, scan.angle_increment, scan.range_min, scan.range_max, fov_min, inc, k
    )
    return PlannerScan(
        ranges=ranges,
        observed=observed,
        angle_min=fov_min + inc / 2,
        angle_increment=inc,
        range_min=scan.range_min,
        range_max=scan.range_max,
    )
