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

import functools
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
    return _pixel_edges(camera.intrinsics.width, n_columns)


def _pixel_edges(width: int, n_columns: int) -> np.ndarray:
    """:func:`column_edges` of an image ``width`` pixels wide."""
    return np.linspace(-0.5, width - 0.5, n_columns + 1)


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
def _edges_below(edges, t, guess, strict):  # pragma: no cover
    """How many of the cells' inner edges (tangents, ascending) are <= t (< t if ``strict``): the cell that t
    falls in. Walks from ``guess``, the previous column's cell (a step or two: the columns are in angle order)."""
    c = guess
    while c > 0 and (edges[c - 1] >= t if strict else edges[c - 1] > t):
        c -= 1
    while c < len(edges) and (edges[c] < t if strict else edges[c] <= t):
        c += 1
    return c


@numba.njit(cache=True, nogil=True)
def _angle_wedge_tangents(bx, by, left_y, right_y):  # pragma: no cover
    """tan of the ends of the wedge of :func:`_column_wedges` from its angles (clamped to +-90 deg), for a point
    beside or behind the base origin, where the tangent formula does not hold."""
    centre = math.atan2(by, bx)
    half = abs(math.atan2(left_y, bx) - math.atan2(right_y, bx)) / 2.0
    lo = min(max(centre - half, -math.pi / 2), math.pi / 2)
    hi = min(max(centre + half, -math.pi / 2), math.pi / 2)
    return math.tan(lo), math.tan(hi)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _column_wedges(x, z, blind_depth, lateral, x_cam, range_min, range_max):  # pragma: no cover
    """Per column: the key its cells take (range, +-inf, or the unknown key), the tangents of its wedge's ends, the
    range of its blind depth (-inf none), and whether the tangents hold (else :func:`_angle_wedge_tangents`).

    An obstacle's wedge, centred on its point (bx, by) in the base frame, is as wide as the angle between the
    column's edge points (bx, left_y) and (bx, right_y): tan(centre -+ half) = (t_centre -+ t_half) / (1 +- p)
    with p = t_centre t_half, over 1 - p^2 at once. A column without one takes the wedge between its edges seen
    from far away. Free of branches and calls, and numpy's error model (a division by zero gives inf, which the
    selections drop, instead of raising), so that LLVM vectorises it."""
    n = len(z)
    key, t_lo, t_hi = np.empty(n), np.empty(n), np.empty(n)
    b_range, exact = np.empty(n), np.empty(n, np.bool_)
    for i in range(n):
        bx, by = z[i] + x_cam, -x[i]
        r = np.sqrt(bx * bx + by * by)
        inv_bx = 1.0 / bx
        t_centre, t_left, t_right = by * inv_bx, -lateral[i] * z[i] * inv_bx, -lateral[i + 1] * z[i] * inv_bx
        den = 1.0 + t_left * t_right
        t_wedge = (t_left - t_right) / den  # tan of the angle between the edges
        t_half = t_wedge / (1.0 + np.sqrt(1.0 + t_wedge * t_wedge))
        p = t_centre * t_half
        inv = 1.0 / (1.0 - p * p)
        finite = np.isfinite(z[i])
        far_key = _UNKNOWN_KEY if np.isnan(z[i]) else z[i]
        key[i] = (np.inf if r > range_max else (-np.inf if r < range_min else r)) if finite else far_key
        t_lo[i] = (t_centre - t_half) * (1.0 - p) * inv if finite else -lateral[i + 1]
        t_hi[i] = (t_centre + t_half) * (1.0 + p) * inv if finite else -lateral[i]
        exact[i] = (not finite) | ((bx > 0.0) & (den > 0.0) & (np.abs(p) < 1.0))
        b = np.float64(blind_depth[i])
        forward, side = b + x_cam, (lateral[i] + lateral[i + 1]) / 2 * b
        b_range[i] = np.sqrt(forward * forward + side * side) if np.isfinite(b) else -np.inf
    return key, t_lo, t_hi, b_range, exact


@numba.njit(cache=True, nogil=True)
def _laser_scan_cells(
    x, z, blind_depth, lateral, x_cam, range_min, range_max, edges, free_as_range_max
):  # pragma: no cover
    """(ranges, blind_ranges) of the LaserScan cells, float32, by the rules of :func:`columns_to_laser_scan`.

    Column i spans the pixel edges whose x / z in the optical frame are lateral[i] and lateral[i + 1]
    (:func:`_column_laterals`); its wedge (:func:`_column_wedges`) is placed by comparing its ends with the cells'
    inner edges as tangents (``edges``: :func:`_cell_edge_tangents`; tan is monotone on (-90, 90) deg), a square
    root and four divisions per column instead of three arctangents. A wedge reaching beyond +-90 deg (a point
    beside or behind the base origin) is placed by its angles."""
    n_columns, n_cells = len(z), len(edges) + 1
    key, t_lo, t_hi, b_range, exact = _column_wedges(x, z, blind_depth, lateral, x_cam, range_min, range_max)
    first, last = n_cells - 1, n_cells - 1  # the columns run from the leftmost angle down
    cell_keys = np.full(n_cells, np.inf)
    blind = np.full(n_cells, -np.inf)
    counts = np.zeros(n_cells, np.int64)
    for i in range(n_columns):
        lo, hi = t_lo[i], t_hi[i]
        if not exact[i]:
            bx = z[i] + x_cam
            lo, hi = _angle_wedge_tangents(bx, -x[i], -lateral[i] * z[i], -lateral[i + 1] * z[i])
        first = _edges_below(edges, lo, first, False)
        last = max(_edges_below(edges, hi, last, True), first)
        for c in range(first, last + 1):
            cell_keys[c] = min(cell_keys[c], key[i])
            blind[c] = max(blind[c], b_range[i])
            counts[c] += 1
    ranges = np.empty(n_cells, np.float32)
    blind_ranges = np.empty(n_cells, np.float32)
    for c in range(n_cells):
        cell_key = cell_keys[c]
        if cell_key == _UNKNOWN_KEY or counts[c] == 0:
            ranges[c] = np.nan
        else:
            ranges[c] = range_max if free_as_range_max and cell_key == np.inf else cell_key
        blind_ranges[c] = blind[c] if np.isfinite(blind[c]) else np.nan
    return ranges, blind_ranges


@functools.lru_cache(maxsize=64)
def _column_laterals(width: int, cx: float, fx: float, n_columns: int) -> np.ndarray:
    """(n_columns + 1,) x / z in the optical frame of the scan columns' pixel edges (:func:`column_edges` of a
    camera ``width`` pixels wide, principal point ``cx`` and focal length ``fx``, pixels)."""
    lateral = (_pixel_edges(width, n_columns) - cx) / fx
    lateral.flags.writeable = False
    return lateral


@functools.lru_cache(maxsize=64)
def _cell_edge_tangents(start: float, inc: float, n_cells: int) -> np.ndarray:
    """(n_cells - 1,) tan of the LaserScan cells' inner edges start + c inc, radians (kept: one camera, many
    scans)."""
    edges = np.tan(start + inc * np.arange(1, n_cells))
    edges.flags.writeable = False
    return edges


@numba.njit(cache=True, nogil=True)
def _bin_spans(n_cells, cell_min, cell_inc, start, inc, k):  # pragma: no cover
    """(first, last) of the k uniform bins from ``start`` (width ``inc``) that each of the n_cells LaserScan cells
    (centres cell_min + j cell_inc, radians) overlaps."""
    first, last = np.empty(n_cells, np.int64), np.empty(n_cells, np.int64)
    half = cell_inc / 2
    for j in range(n_cells):
        a = cell_min + cell_inc * j
        first[j], last[j] = _cell_span(a - half, a + half, start, inc, k)
    return first, last


@functools.lru_cache(maxsize=64)
def _planner_bin_cells(
    n_cells: int, cell_min: float, cell_inc: float, start: float, inc: float, k: int
) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi): bin b of the planner scan takes the LaserScan cells lo[b] .. hi[b] - 1, those whose span
    (:func:`_bin_spans`) holds b (contiguous: the spans only move on with j). Kept: the cells and bins of one
    camera are the same for every scan."""
    first, last = _bin_spans(n_cells, cell_min, cell_inc, start, inc, k)
    bins = np.arange(k)
    cells = np.searchsorted(last, bins, side="left"), np.searchsorted(first, bins, side="right")
    for array in cells:
        array.flags.writeable = False
    return cells


@numba.njit(cache=True, nogil=True)
def _planner_bins(cell_ranges, lo, hi, range_min, range_max):  # pragma: no cover
    """(ranges float32, observed) of the planner's bins, by the rules of :func:`planner_scan`; bin b takes the
    cells lo[b] .. hi[b] - 1."""
    k = len(lo)
    ranges = np.empty(k, np.float32)
    observed = np.empty(k, np.bool_)
    for b in range(k):
        key = np.inf
        for j in range(lo[b], hi[b]):
            r = np.float64(cell_ranges[j])
            key = min(key, _UNKNOWN_KEY if np.isnan(r) else r)
        observed[b] = key != _UNKNOWN_KEY and hi[b] > lo[b]
        if not observed[b] or key == np.inf:
            ranges[b] = range_max
        elif key == -np.inf:
            ranges[b] = range_min
        else:
            ranges[b] = min(max(key, range_min), range_max)
    return ranges, observed


def _float_array(values) -> np.ndarray:
    """``values`` as a float32 or float64 array (as given: the kernels read either; a copy costs more than the
    conversion of a 640-column scan)."""
    array = np.asarray(values)
    return array if array.dtype in (np.float32, np.float64) else array.astype(np.float64)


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
    x, z = _float_array(x), _float_array(z)
    if x.shape != z.shape or x.ndim != 1 or len(x) == 0:
        raise InputError(f"x and z must be equal non-empty 1-D arrays, got {x.shape} and {z.shape}")
    if no_return not in ("inf", "range_max"):
        raise InputError(f"no_return = {no_return!r}: must be 'inf' or 'range_max'")
    n_columns = len(z)
    n_cells = n_columns if n_cells is None else int(n_cells)
    if n_cells < 1:
        raise InputError(f"n_cells = {n_cells}: must be >= 1")
    k = camera.intrinsics
    blind_depth = np.full(n_columns, np.nan) if blind_depth is None else _float_array(blind_depth)
    if blind_depth.shape != z.shape:
        raise InputError(f"blind_depth must have the shape of z, {z.shape}, got {blind_depth.shape}")
    fov_min, fov_max = camera_fov(camera)
    inc = (fov_max - fov_min) / n_cells
    ranges, blind_ranges = _laser_scan_cells(
        x,
        z,
        blind_depth,
        _column_laterals(k.width, k.cx, k.fx, n_columns),
        camera.mount.x_cam,
        range_min,
        range_max,
        _cell_edge_tangents(fov_min, inc, n_cells),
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
    """:func:`columns_to_laser_scan` of labels (their z carries the REP-117 values; blind depth included)."""
    return columns_to_laser_scan(labels.x, labels.z, camera, blind_depth=labels.blind_depth, **kwargs)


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
    lo, hi = _planner_bin_cells(len(scan.ranges), scan.angle_min, scan.angle_increment, fov_min, inc, k)
    ranges, observed = _planner_bins(scan.ranges, lo, hi, scan.range_min, scan.range_max)
    return PlannerScan(
        ranges=ranges,
        observed=observed,
        angle_min=fov_min + inc / 2,
        angle_increment=inc,
        range_min=scan.range_min,
        range_max=scan.range_max,
    )
