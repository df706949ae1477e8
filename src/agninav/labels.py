"""Height-conditioned pseudo-scan labels from RGB-D frames (paper IV-B, Eq. 8-10; DESIGN.md section 3).

For image column u of a level camera, the obstacle candidates are

    Z_u = { d(v, u) : mask(v, u) = non-ground, d in [r_min, r_max], 0 <= h(v, d) <= H_max },
    h(v, d) = z_cam - (v - c_y) d / f_y.

A column is an *obstacle* (state 1) when Z_u is non-empty, with z_u = min Z_u and x_u = (u - c_x) z_u / f_x.
Otherwise it is *confirmed free* (state 0) only when the protected band [0, H_max] was observed: the
column has valid depth on at least a fraction ``eta_d`` of its pixels, invalid non-ground pixels on at most
a fraction ``eta_o``, and the depth intervals over which its rays pass through the band, each ending where
the ray hits a surface, cover the band without a gap from the column's *blind depth* out to ``r_max``.
Every other column is *unknown* (state -1) and is excluded from supervision.

The blind depth is the nearest forward depth at which any ray of the column is inside the band. A camera
above H_max cannot see the band closer than (z_cam - H_max) f_y / (v_bottom - c_y); a surface seen only
above the band (a close wall, a table top) hides the band behind it.

Pitched or rolled frames are first rectified to the level frame (:func:`agninav.geometry.rectify_depth`),
because the network is trained and deployed in that frame.

Two implementations of the same rule live in this package: this module's compiled kernel (row-major passes
over the image) and :mod:`agninav.reference` (a per-column Python loop, the oracle of the tests).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numba.extending import overload

from agninav.config import H_MAX_LIMIT_M, CalibratedCamera
from agninav.errors import InputError
from agninav.geometry import rectify_depth_all_rays

OBSTACLE, FREE, UNKNOWN = 1, 0, -1
"""Label states: obstacle (v* = 1), confirmed free (v* = 0), unknown (supervision mask m* = 0)."""


@dataclass(frozen=True)
class LabelParams:
    """Parameters of the column-minimum rule (all keyword arguments of :func:`column_min`)."""

    r_min: float = 0.1
    """Nearest valid depth, metres (depth sensor minimum)."""
    r_max: float = 5.0
    """Farthest valid depth, metres; a free column's band must be observed out to here."""
    eta_d: float = 0.5
    """Minimum fraction of a column's pixels with valid depth for it to be confirmed free."""
    eta_o: float = 0.05
    """Maximum fraction of a column's pixels that are non-ground without valid depth for it to be free."""

    def __post_init__(self) -> None:
        check_range_limits(self.r_min, self.r_max)
        for name in ("eta_d", "eta_o"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise InputError(f"{name} = {value!r}: must be a fraction in [0, 1]")


@dataclass(frozen=True)
class ScanLabels:
    """Per-column pseudo-scan of one frame in the level camera frame (x right, z forward, metres).

    Arrays have one entry per image column u = 0..W-1, in image order (left to right).
    """

    z: np.ndarray
    """(W,) float32 forward depth of the nearest collision-relevant obstacle; +inf free, NaN unknown, -inf too close
    (center-row strategy only, as ``range``)."""
    x: np.ndarray
    """(W,) float32 lateral coordinate (optical x, right positive) of that obstacle; NaN elsewhere."""
    range: np.ndarray
    """(W,) float32 horizontal range hypot(x, z) from the camera; +inf free, NaN unknown, -inf too close
    (center-row strategy only, REP-117)."""
    state: np.ndarray
    """(W,) int8: 1 obstacle, 0 confirmed free, -1 unknown."""
    blind_depth: np.ndarray
    """(W,) float32 forward depth from which the band [0, H_max] is observed; NaN where never observed
    (and for the center-row strategy, which has no visibility rule)."""
    h_max: float
    """The H_max the labels were made for, metres (NaN for center-row labels)."""

    @property
    def width(self) -> int:
        """Number of columns W."""
        return int(self.state.shape[0])

    @property
    def supervised(self) -> np.ndarray:
        """(W,) bool supervision mask m*: the column has a known label (obstacle or free)."""
        return self.state != UNKNOWN

    @property
    def validity(self) -> np.ndarray:
        """(W,) float32 validity target v*: 1 obstacle, 0 otherwise."""
        return (self.state == OBSTACLE).astype(np.float32)


def check_range_limits(r_min: float, r_max: float) -> None:
    """Raise InputError unless 0 <= r_min < r_max < inf (metres)."""
    if not (math.isfinite(r_min) and r_min >= 0.0):
        raise InputError(f"r_min = {r_min!r}: must be a finite distance >= 0 m")
    if not (math.isfinite(r_max) and r_max > r_min):
        raise InputError(f"r_max = {r_max!r}: must be finite and greater than r_min = {r_min!r} m")


def check_h_max(h_max: float) -> float:
    """Raise InputError unless H_max lies in (0, 3] m; return it as float."""
    if not (isinstance(h_max, (int, float, np.floating)) and 0.0 < float(h_max) <= H_MAX_LIMIT_M):
        raise InputError(f"h_max = {h_max!r}: must be in (0, {H_MAX_LIMIT_M}] m")
    return float(h_max)


def depth_metres_divisor(depth: np.ndarray) -> float:
    """Divisor that turns ``depth`` into metres: 1000 for uint16 millimetres, 1 for float metres.

    (For every uint16 value, float32(raw / 1000) == float32(raw * 0.001), so kernels multiply.)

    Raises:
        InputError: for any other dtype or a non-2D array.
    """
    if not isinstance(depth, np.ndarray) or depth.ndim != 2:
        shape = getattr(depth, "shape", None)
        raise InputError(f"depth must be a 2-D (H, W) array, got shape {shape}")
    if depth.dtype == np.uint16:
        return 1000.0
    if depth.dtype in (np.float32, np.float64):
        return 1.0
    raise InputError(f"depth dtype {depth.dtype} is not supported: use float32 metres or uint16 millimetres")


def depth_to_metres(depth: np.ndarray) -> np.ndarray:
    """(H, W) float32 metres from float metres or uint16 millimetres; missing values stay 0/NaN/inf."""
    divisor = depth_metres_divisor(depth)
    if divisor == 1.0:
        return depth.astype(np.float32, copy=False)
    return (depth.astype(np.float64) / divisor).astype(np.float32)


def _check_frame(depth: np.ndarray, ground_mask: np.ndarray, camera: CalibratedCamera) -> None:
    depth_metres_divisor(depth)
    camera.intrinsics.check_image(depth.shape, "depth")
    if not isinstance(ground_mask, np.ndarray) or ground_mask.dtype != np.bool_:
        dtype = getattr(ground_mask, "dtype", type(ground_mask).__name__)
        raise InputError(f"ground_mask must be a bool array (True = ground), got dtype {dtype}")
    if ground_mask.shape != depth.shape:
        raise InputError(f"ground_mask has shape {ground_mask.shape}, depth has shape {depth.shape}")


class EmptyDepthError(InputError):
    """A depth frame without a single valid measurement (raised only when asked for with ``strict``)."""


# ---------------------------------------------------------------------------------------------------------
# The compiled kernel: one bottom-up walk over the rows; per row, the rule's float64 tests become float32 depth
# bounds (exactly), and each row is two vectorised passes over its columns.

_F32_INF_BITS = 0x7F800000
"""Bit pattern of float32 +inf: the non-negative float32 values, ordered as their bit patterns, end there."""


@numba.njit(cache=True, nogil=True)
def _rule_test(test, d, slope, z_cam, h_max, bound):  # pragma: no cover
    """One of the rule's per-pixel tests at depth ``d`` (metres), in the arithmetic of the rule: 0 d >= bound,
    1 d > bound, 2 h < 0, 3 h <= H_max, 4 h >= 0, 5 h > H_max, with h = z_cam - slope d."""
    if test == 0:
        return d >= bound
    if test == 1:
        return d > bound
    h = z_cam - slope * d
    if test == 2:
        return h < 0.0
    if test == 3:
        return h <= h_max
    if test == 4:
        return h >= 0.0
    return h > h_max


@numba.njit(cache=True, nogil=True)
def _least_float32(test, guess, slope, z_cam, h_max, bound, bits, value):  # pragma: no cover
    """Bit pattern of the least non-negative float32 depth at which ``test`` (false up to some depth, true from
    there on) holds; _F32_INF_BITS + 1 when it never does. Searches outwards from ``guess`` (metres) with doubling
    steps, then bisects, evaluating the test itself: a few evaluations when the guess is a few ulps off, and no
    rounding argument needed. ``bits`` (1,) int32 and ``value``, its float32 view, are scratch."""

    def holds(b):
        bits[0] = b
        return _rule_test(test, np.float64(value[0]), slope, z_cam, h_max, bound)

    value[0] = np.float32(min(max(guess, 0.0), 3.4028234663852886e38))
    start = np.int64(bits[0])
    step = 1
    if holds(start):  # search down for a depth where it fails
        lo, hi = start - 1, start
        while lo >= 0 and holds(lo):
            hi, step = lo, 2 * step
            lo = hi - step
        lo = max(lo, -1)
    else:  # search up for a depth where it holds
        lo, hi = start, start + 1
        while hi < _F32_INF_BITS and not holds(hi):
            lo, step = hi, 2 * step
            hi = lo + step
        if hi >= _F32_INF_BITS:
            if not holds(_F32_INF_BITS):
                return _F32_INF_BITS + 1
            hi = _F32_INF_BITS
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if holds(mid):
            hi = mid
        else:
            lo = mid
    return hi


@numba.njit(cache=True, nogil=True)
def _band_entry(slope, z_cam, h_max):  # pragma: no cover
    """(enter, leave_cap), metres: a ray of this slope is inside the band [0, H_max] from forward depth ``enter``
    to min(d, ``leave_cap``) -- down, where it meets the floor; up, where it leaves the band through H_max. A camera
    above the band sees none of it at or above the horizon (enter +inf)."""
    above = z_cam > h_max
    inv_slope = 1.0 / slope if slope != 0.0 else np.inf
    enter = ((z_cam - h_max) * inv_slope if slope > 0.0 else np.inf) if above else 0.0
    leave_cap = z_cam * inv_slope if slope > 0.0 else ((z_cam - h_max) * inv_slope if slope < 0.0 else np.inf)
    return enter, leave_cap


@numba.njit(cache=True, nogil=True)
def _float32_at_least(x):  # pragma: no cover
    """The least float32 >= ``x`` (float64; +inf above the float32 range): d >= x iff d >= it, for float32 d."""
    f = np.float32(x)
    return np.nextafter(f, np.float32(np.inf)) if f < x else f


@numba.njit(cache=True, nogil=True)
def _float32_at_most(x):  # pragma: no cover
    """The greatest float32 <= ``x`` (float64; +inf for +inf): d <= x iff d <= it, for finite float32 d."""
    f = np.float32(x)
    return np.nextafter(f, np.float32(-np.inf)) if f > x else f


@numba.njit(cache=True, nogil=True)
def _as_float32(pattern, bits, view):  # pragma: no cover
    """The float32 of a non-negative bit pattern (+inf at and above _F32_INF_BITS)."""
    bits[0] = min(pattern, _F32_INF_BITS)
    return view[0]


@numba.njit(cache=True, nogil=True)
def _row_bounds(rows, fy, cy, z_cam, h_max, r_min, r_max):  # pragma: no cover
    """Per row v, the rule's float64 tests of a pixel as float32 bounds on its depth d, exactly. Each test is
    monotone in d, so the float32 depths that pass it are an interval, found by :func:`_least_float32`:

    - candidate (Eq. 8) iff the pixel is non-ground and lo[v] <= d <= hi[v];
    - in the band before its ray ends iff d >= enter_f32[v] (+inf: never; the rows where it is finite, the
      *running* rows, are the bottom ``n_run`` rows, and bottom-up their band entries only grow);
    - the ray leaves the band at d itself (it meets a surface) iff d <= leave_f32[v], else at the row's leave cap
      (:func:`_band_entry`), which enters the stretch as ``leave_key[v]`` = 2 k + f: k the highest bottom-up index
      of a running row whose band entry the leave cap reaches, f whether it reaches r_max. Both are monotone in
      the leave cap, so the greater key is the farther reach.

    Also blind_f32[v], the row's band entry as the float32 blind depth, and r_max_f32, the least float32 >= r_max.
    """
    bits = np.zeros(1, np.int32)
    value = bits.view(np.float32)
    lo_out = np.empty(rows, np.float32)
    hi_out = np.empty(rows, np.float32)
    enter_f32 = np.full(rows, np.inf, np.float32)
    enter_out = np.full(rows, np.inf)
    leave_cap_out = np.empty(rows)
    # In range [r_min, r_max], and > 0 (0 is no measurement): the least positive float32 has bit pattern 1.
    lo_range = max(_least_float32(0, r_min, 0.0, 0.0, 0.0, r_min, bits, value), 1)
    hi_range = _least_float32(1, r_max, 0.0, 0.0, 0.0, r_max, bits, value) - 1
    for v in range(rows):
        slope = (v - cy) / fy
        lo, hi = lo_range, hi_range
        if slope > 0.0:  # h falls with d: h >= 0 bounds d above, h <= H_max below
            hi = min(hi, _least_float32(2, z_cam / slope, slope, z_cam, h_max, 0.0, bits, value) - 1)
            lo = max(lo, _least_float32(3, (z_cam - h_max) / slope, slope, z_cam, h_max, 0.0, bits, value))
        elif slope < 0.0:  # h rises with d
            lo = max(lo, _least_float32(4, z_cam / slope, slope, z_cam, h_max, 0.0, bits, value))
            hi = min(hi, _least_float32(5, (z_cam - h_max) / slope, slope, z_cam, h_max, 0.0, bits, value) - 1)
        elif not (0.0 <= z_cam <= h_max):  # a level ray stays at z_cam
            lo = _F32_INF_BITS + 1
        lo_out[v] = _as_float32(lo, bits, value)
        hi_out[v] = _as_float32(max(hi, 0), bits, value) if hi >= lo else np.float32(-1.0)
        enter, leave_cap = _band_entry(slope, z_cam, h_max)
        leave_cap_out[v] = leave_cap
        if enter <= leave_cap and enter < np.inf:
            enter_out[v] = enter
            enter_f32[v] = _float32_at_least(enter)
    n_run = 0
    while n_run < rows and enter_f32[rows - 1 - n_run] < np.inf:
        n_run += 1
    leave_f32 = np.full(rows, np.inf, np.float32)
    leave_key = np.full(rows, -1, np.int32)
    reached = -1  # the highest running row whose band entry the leave cap reaches (bottom-up the entries grow)
    for i in range(n_run):
        v = rows - 1 - i
        cap = leave_cap_out[v]
        leave_f32[v] = _float32_at_most(cap)
        while reached >= 0 and enter_out[rows - 1 - reached] > cap:  # from the last row's: caps move little
            reached -= 1
        while reached + 1 < n_run and enter_out[rows - 2 - reached] <= cap:
            reached += 1
        leave_key[v] = 2 * reached + (cap >= r_max)
    blind_f32 = enter_out.astype(np.float32)
    r_max_f32 = _float32_at_least(r_max)
    return lo_out, hi_out, enter_f32, n_run, leave_f32, leave_key, blind_f32, r_max_f32


def _row_metres(row, divisor, scratch):  # pragma: no cover
    """(W,) float32 metres of one depth row (compiled per dtype below)."""
    raise NotImplementedError


@overload(_row_metres, jit_options={"nogil": True})
def _row_metres_compiled(row, divisor, scratch):  # pragma: no cover
    """float32 metres are used in place; other dtypes convert into ``scratch``. For every uint16 value,
    float32(raw) / 1000f == float32(raw * 0.001) (checked for all 65,536), the rule's conversion."""
    if row.dtype == numba.float32:
        return lambda row, divisor, scratch: row

    def convert(row, divisor, scratch):
        for u in range(row.shape[0]):
            scratch[u] = np.float32(row[u]) / divisor
        return scratch

    return convert


@numba.njit(cache=True, nogil=True)
def _is_candidate(d, ground, lo, hi):  # pragma: no cover
    """Eq. 8 for one pixel of a row with candidate bounds [lo, hi] (float32 metres)."""
    return (not ground) & (d >= lo) & (d <= hi)


@numba.njit(cache=True, nogil=True)
def _row_candidates(d, ground, lo, hi, z):  # pragma: no cover
    """One row's pass of the nearest obstacle candidate z (float32 metres, +inf none)."""
    for u in range(d.shape[0]):
        nearer = _is_candidate(d[u], ground[u], lo, hi) & (d[u] < z[u])
        z[u] = d[u] if nearer else z[u]


@numba.njit(cache=True, nogil=True)
def _metres_candidates(depth, divisor, ground, lo, hi, scratch):  # pragma: no cover
    """(W,) nearest candidate per column, float32 metres (+inf none), over rows converted to float32 metres."""
    rows, cols = depth.shape
    z = np.full(cols, np.inf, np.float32)
    for i in range(rows):
        v = rows - 1 - i
        _row_candidates(_row_metres(depth[v], divisor, scratch), ground[v], lo[v], hi[v], z)
    return z


@numba.njit(cache=True, nogil=True)
def _millimetre_interval(lo, hi, divisor):  # pragma: no cover
    """(least, greatest) uint16 r, as int64, with lo <= float32(r) / divisor <= hi (float32 metres); least > greatest
    when none. r = ceil(divisor lo) is exact in float64 (24 + 10 bits) and at most one too large, since the float32
    rounding of r / divisor moves by far less than 1 / divisor below 65.536 m; likewise floor(divisor hi)."""
    least = 65536
    if lo < np.inf:
        least = min(max(math.ceil(np.float64(lo) * divisor), 0), 65536)
        if least > 0 and np.float32(least - 1) / divisor >= lo:
            least -= 1
    greatest = -1 if hi < np.inf else 65535
    if 0.0 <= hi < np.inf:
        greatest = min(max(math.floor(np.float64(hi) * divisor), -1), 65535)
        if greatest < 65535 and np.float32(greatest + 1) / divisor <= hi:
            greatest += 1
    return least, greatest


@numba.njit(cache=True, nogil=True)
def _millimetre_candidates(depth, divisor, ground, lo, hi, scratch):  # pragma: no cover
    """:func:`_metres_candidates` of a uint16 millimetre frame, compared in millimetres: per row the float32 bounds
    become the uint16 interval of the raw values whose metres pass them (exactly, by the same conversion), so the
    pass reads two bytes a pixel and converts nothing. 65,535 mm is the accumulator's "none"; a frame whose bounds
    reach it (r_max >= 65.535 m) is compared in metres instead."""
    rows, cols = depth.shape
    lo_mm = np.empty(rows, np.uint16)
    hi_mm = np.empty(rows, np.uint16)
    for v in range(rows):
        least, greatest = _millimetre_interval(lo[v], hi[v], divisor)
        if greatest >= 65535:
            return _metres_candidates(depth, divisor, ground, lo, hi, scratch)
        lo_mm[v], hi_mm[v] = (least, greatest) if least <= greatest else (1, 0)
    nearest = np.full(cols, 65535, np.uint16)
    for i in range(rows):
        v = rows - 1 - i
        _row_candidates(depth[v], ground[v], lo_mm[v], hi_mm[v], nearest)
    z = np.full(cols, np.inf, np.float32)
    for u in range(cols):
        z[u] = np.float32(nearest[u]) / divisor if nearest[u] < 65535 else np.inf
    return z


def _frame_candidates(depth, divisor, ground, lo, hi, scratch):  # pragma: no cover
    """(W,) nearest candidate per column, float32 metres (+inf none), of a frame in its own units (compiled per
    dtype below)."""
    raise NotImplementedError


@overload(_frame_candidates, jit_options={"nogil": True})
def _frame_candidates_compiled(depth, divisor, ground, lo, hi, scratch):  # pragma: no cover
    """uint16 millimetres are compared as they are; float metres as float32."""
    kernel = _millimetre_candidates if depth.dtype == numba.uint16 else _metres_candidates
    return lambda depth, divisor, ground, lo, hi, scratch: kernel(depth, divisor, ground, lo, hi, scratch)


@numba.njit(cache=True, nogil=True)
def _row_attribution(d, ground, lo, hi, v, z, row):  # pragma: no cover
    """One row's pass of the attributed row: bottom-up, the first row whose candidate is the column's z."""
    for u in range(d.shape[0]):
        hit = (row[u] < 0) & _is_candidate(d[u], ground[u], lo, hi) & (d[u] == z[u])
        row[u] = v if hit else row[u]


@numba.njit(cache=True, nogil=True)
def _row_blind(d, enter_f32, blind_f32, blind):  # pragma: no cover
    """One row's pass of the blind depth: the band entry of the first row whose ray is in the band before it ends.
    Returns how many columns are still without one."""
    missing = 0
    for u in range(d.shape[0]):
        first = (d[u] >= enter_f32) & (d[u] < np.inf) & (d[u] > 0.0) & (blind[u] == np.inf)
        blind[u] = blind_f32 if first else blind[u]
        missing += blind[u] == np.inf
    return missing


@numba.njit(cache=True, nogil=True)
def _free_tests(
    depth, divisor, ground, start, stop, n_run, enter_f32, leave_f32, leave_key, r_max_f32, n_valid, n_invalid, reaches
):  # pragma: no cover
    """The free rule's tests in columns [start, stop) without a candidate (the outputs are (stop - start,)): the
    valid and invalid non-ground counts over every row, and whether the visibility stretch from the blind depth
    reaches r_max, bottom-up over the running rows until every column's answer is settled.

    The stretch: a running row's rays are in the band from their entry to min(d, leave cap); the first interval
    that does not touch the running stretch ends it. Its reach is the greater of ``reach_d`` (the farthest ray that
    met a surface, float32 metres, -inf none) and the leave cap behind ``reach_key`` (see :func:`_row_bounds`; -1
    none): an entry joins iff either reaches it. The loops over a row's columns stay free of calls and of index
    arithmetic, so that LLVM vectorises them.
    """
    rows, n = depth.shape[0], stop - start
    scratch = np.empty(n, np.float32)
    for i in range(rows):
        d = _row_metres(depth[rows - 1 - i, start:stop], divisor, scratch)
        g = ground[rows - 1 - i, start:stop]
        for u in range(n):
            valid = (d[u] > 0.0) & (d[u] < np.inf)
            n_valid[u] += valid
            n_invalid[u] += (not valid) & (not g[u])
    reach_d = np.full(n, -np.inf, np.float32)
    reach_key = np.full(n, -1, np.int32)
    open_stretch = np.ones(n, np.bool_)
    for i in range(n_run):
        v = rows - 1 - i
        d = _row_metres(depth[v, start:stop], divisor, scratch)
        entry, leave, key = enter_f32[v], leave_f32[v], leave_key[v]
        unsettled = 0
        for u in range(n):
            present = (d[u] > 0.0) & (d[u] < np.inf) & (d[u] >= entry) & open_stretch[u]
            started = (reach_d[u] > -np.inf) | (reach_key[u] >= 0)
            grows = present & ((not started) | (reach_d[u] >= entry) | (i <= reach_key[u] >> 1))
            at_d = d[u] <= leave
            reach_d[u] = max(reach_d[u], d[u]) if grows & at_d else reach_d[u]
            reach_key[u] = max(reach_key[u], key) if grows & (not at_d) else reach_key[u]
            open_stretch[u] = open_stretch[u] & ((not present) | grows)
            reaches[u] = ((reach_key[u] >= 0) & ((reach_key[u] & 1) == 1)) | (reach_d[u] >= r_max_f32)
            unsettled += open_stretch[u] & (not reaches[u])
        if unsettled == 0:
            break


@numba.njit(cache=True, nogil=True)
def _column_runs(no_candidate):  # pragma: no cover
    """(starts, stops) of the runs of consecutive True columns."""
    cols = no_candidate.shape[0]
    starts = np.empty(cols, np.int64)
    stops = np.empty(cols, np.int64)
    n = 0
    u = 0
    while u < cols:
        if no_candidate[u]:
            starts[n] = u
            while u < cols and no_candidate[u]:
                u += 1
            stops[n] = u
            n += 1
        else:
            u += 1
    return starts[:n], stops[:n]


@numba.njit(cache=True, nogil=True)
def _column_min_kernel(depth, divisor, ground, fy, cy, z_cam, h_max, r_min, r_max, attribute):  # pragma: no cover
    """Per column of a level frame: the nearest candidate (float32 metres, +inf none), the blind depth (float32
    metres, +inf none), and, in the columns without a candidate (the others are obstacles whatever these are),
    whether the visibility stretch from the blind depth reaches r_max and the valid and invalid non-ground counts
    (False and 0 elsewhere); with ``attribute`` the row that sets z (-1 none; else all -1).

    Passes over the rows, bottom row first: the candidates over the whole frame; the blind depth until every
    column has one; the free rule's tests in each run of columns without a candidate (:func:`_free_tests`); the
    attributed row on request. Each pass over a row is a function of its own and the rows are counted up: LLVM
    vectorises a pass only so.
    """
    rows, cols = depth.shape
    lo, hi, enter_f32, n_run, leave_f32, leave_key, blind_f32, r_max_f32 = _row_bounds(
        rows, fy, cy, z_cam, h_max, r_min, r_max
    )
    scratch = np.empty(cols, np.float32)
    z = _frame_candidates(depth, divisor, ground, lo, hi, scratch)
    blind = np.full(cols, np.inf, np.float32)
    for i in range(n_run):
        v = rows - 1 - i
        if _row_blind(_row_metres(depth[v], divisor, scratch), enter_f32[v], blind_f32[v], blind) == 0:
            break
    n_valid = np.zeros(cols, np.int32)
    n_invalid = np.zeros(cols, np.int32)
    reaches = np.zeros(cols, np.bool_)
    starts, stops = _column_runs(z == np.inf)
    for j in range(starts.shape[0]):
        s, e = starts[j], stops[j]
        _free_tests(
            depth, divisor, ground, s, e, n_run, enter_f32, leave_f32, leave_key, r_max_f32,
            n_valid[s:e], n_invalid[s:e], reaches[s:e],
        )  # fmt: skip
    row = np.full(cols, -1, np.int32)
    for i in range(rows if attribute else 0):
        v = rows - 1 - i
        _row_attribution(_row_metres(depth[v], divisor, scratch), ground[v], lo[v], hi[v], v, z, row)
    return z, blind, reaches, n_valid, n_invalid, row


@numba.njit(cache=True, nogil=True)
def _labels_kernel(
    depth, divisor, ground, fy, cy, z_cam, h_max, r_min, r_max, rows, eta_d, eta_o, cx, fx
):  # pragma: no cover
    """ScanLabels arrays (z, x, range, state, blind depth) of a level frame at one H_max, and whether any pixel has
    valid depth; ``rows`` (W,) the measured rows of each column, the base of the coverage fractions."""
    z, blind, reaches, n_valid, n_invalid, _ = _column_min_kernel(
        depth, divisor, ground, fy, cy, z_cam, h_max, r_min, r_max, False
    )
    cols = z.shape[0]
    z_out = np.empty(cols, np.float32)
    x_out = np.full(cols, np.nan, np.float32)
    r_out = np.empty(cols, np.float32)
    state = np.empty(cols, np.int8)
    blind_out = np.empty(cols, np.float32)
    any_valid = False
    for u in range(cols):
        blind_out[u] = blind[u] if blind[u] < np.inf else np.nan
        any_valid |= (z[u] < np.inf) | (n_valid[u] > 0)
        if z[u] < np.inf:
            zu = np.float64(z[u])
            xu = (u - cx) * zu / fx
            z_out[u], x_out[u], r_out[u], state[u] = zu, xu, np.hypot(xu, zu), OBSTACLE
        elif blind[u] < np.inf and reaches[u] and n_valid[u] >= eta_d * rows[u] and n_invalid[u] <= eta_o * rows[u]:
            z_out[u], r_out[u], state[u] = np.inf, np.inf, FREE
        else:
            z_out[u], r_out[u], state[u] = np.nan, np.nan, UNKNOWN
    return z_out, x_out, r_out, state, blind_out, any_valid


def _kernel_args(depth, ground_mask, camera: CalibratedCamera, h_max: float, r_min: float, r_max: float) -> tuple:
    """The leading arguments of :func:`_column_min_kernel` and :func:`_labels_kernel` for a level frame at one
    H_max: (depth, divisor, ground, fy, cy, z_cam, h_max, r_min, r_max)."""
    k = camera.intrinsics
    divisor = np.float32(depth_metres_divisor(depth))
    return depth, divisor, ground_mask, k.fy, k.cy, camera.mount.z_cam, h_max, r_min, r_max


def _level_frame_labels(depth, ground_mask, camera: CalibratedCamera, h_max: float, params: LabelParams, rows):
    """(ScanLabels, whether any pixel has valid depth) of a level frame whose columns have ``rows`` (W,) measured
    rows."""
    args = _kernel_args(depth, ground_mask, camera, h_max, params.r_min, params.r_max)
    k = camera.intrinsics
    *arrays, any_valid = _labels_kernel(*args, rows, params.eta_d, params.eta_o, k.cx, k.fx)
    return ScanLabels(*arrays, h_max=h_max), any_valid


def _level_frame(depth, ground_mask, camera: CalibratedCamera):
    """(depth, ground, camera, rows) in the level frame: a pitched or rolled frame resampled onto the level
    canvas that every measured ray reaches (no measured pixel is lost), with the measured rows per column."""
    if not camera.mount.is_level:  # resampled in metres; a level frame keeps its dtype (the kernel reads uint16 mm)
        depth = depth_to_metres(depth)
    return rectify_depth_all_rays(depth, ground_mask, camera)


def column_min(
    depth: np.ndarray,
    ground_mask: np.ndarray,
    camera: CalibratedCamera,
    h_max: float,
    *,
    r_min: float = LabelParams.r_min,
    r_max: float = LabelParams.r_max,
    eta_d: float = LabelParams.eta_d,
    eta_o: float = LabelParams.eta_o,
    strict: bool = False,
) -> ScanLabels:
    """Visibility-aware tri-state column-minimum labels of one RGB-D frame for one H_max.

    Args:
        depth: (H, W) z-depth, float32/float64 metres or uint16 millimetres; 0, NaN and inf mean
            no measurement.
        ground_mask: (H, W) bool, True where the pixel is traversable ground.
        camera: calibration of the frame; a non-zero pitch/roll is rectified to the level frame first.
        h_max: collision-relevant height H_max, metres, in (0, 3].
        r_min, r_max: valid depth interval, metres (Eq. 8).
        eta_d: minimum valid-depth fraction of a free column.
        eta_o: maximum fraction of invalid non-ground pixels of a free column.
        strict: raise :class:`EmptyDepthError` when no pixel has valid depth (otherwise the result is
            all unknown).

    Returns:
        ScanLabels in the level camera frame, one entry per image column.

    Raises:
        InputError: mismatched shapes, an unsupported depth dtype, a camera that does not fit the image,
            H_max outside (0, 3], r_min >= r_max, or eta outside [0, 1].
    """
    params = LabelParams(r_min=r_min, r_max=r_max, eta_d=eta_d, eta_o=eta_o)
    h_max = check_h_max(h_max)
    _check_frame(depth, ground_mask, camera)
    depth, ground_mask, camera, rows = _level_frame(depth, ground_mask, camera)
    labels, any_valid = _level_frame_labels(depth, ground_mask, camera, h_max, params, rows)
    if strict and not any_valid:
        raise EmptyDepthError("depth has no valid measurement (all 0, NaN or inf)")
    return labels


def column_min_rows(
    depth: np.ndarray,
    ground_mask: np.ndarray,
    camera: CalibratedCamera,
    h_max: float,
    *,
    r_min: float = LabelParams.r_min,
    r_max: float = LabelParams.r_max,
) -> np.ndarray:
    """Row of the pixel that sets z_u in each column of a level frame, (W,) int, -1 where no candidate.

    Used to attribute a label to the object seen there (segmentation, hazard class). The row comes from the
    kernel of :func:`column_min` itself, so it is -1 exactly where that calls the column free or unknown.

    Raises:
        InputError: the same input errors as :func:`column_min`, or a camera that is not level (rectify
            the frame first with :func:`agninav.geometry.rectify_depth`).
    """
    h_max = check_h_max(h_max)
    check_range_limits(r_min, r_max)
    _check_frame(depth, ground_mask, camera)
    if not camera.mount.is_level:
        raise InputError("column_min_rows needs a level frame: rectify it first (geometry.rectify_depth)")
    *_, rows = _column_min_kernel(*_kernel_args(depth, ground_mask, camera, h_max, r_min, r_max), True)
    return rows.astype(np.int64)


def center_row(
    depth: np.ndarray,
    camera: CalibratedCamera,
    *,
    scan_height: int = 1,
    r_min: float = LabelParams.r_min,
    r_max: float = LabelParams.r_max,
) -> ScanLabels:
    """Center-row baseline: the nearest return in a band of rows around c_y, like depthimage_to_laserscan.

    The band is rows ``int(c_y - scan_height / 2)`` to that plus ``scan_height - 1``. Value semantics follow
    depthimage_to_laserscan and REP-117 for float input: NaN and 0 are no measurement, +inf is "no return"
    (free), -inf is "too close"; a finite range hypot(x, z) outside [r_min, r_max] counts as +inf beyond
    r_max and -inf below r_min. Per column the priority is: smallest in-range range > -inf > +inf > NaN.
    There is no H_max and no visibility rule (blind_depth is NaN).

    Args:
        depth: (H, W) z-depth, float metres or uint16 millimetres (0 = no measurement).
        camera: calibration (only the intrinsics are used).
        scan_height: number of rows in the band, 1..H.
        r_min, r_max: valid range interval, metres.

    Raises:
        InputError: an unsupported dtype, a camera that does not fit, a band that leaves the image, or
            r_min >= r_max.
    """
    check_range_limits(r_min, r_max)
    depth_metres_divisor(depth)
    k = camera.intrinsics
    k.check_image(depth.shape, "depth")
    first = int(k.cy - scan_height / 2)
    if not (isinstance(scan_height, int) and scan_height >= 1 and first >= 0 and first + scan_height <= k.height):
        raise InputError(
            f"scan_height = {scan_height!r}: the band of rows around c_y = {k.cy} must lie inside the "
            f"{k.height}-row image"
        )
    band = depth_to_metres(depth[first : first + scan_height]).astype(np.float64)
    band[band == 0] = np.nan  # 0 is "no measurement" in 16UC1 and in our float convention
    u = np.arange(k.width, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        ranges = np.where(np.isfinite(band), np.hypot((u - k.cx) * band / k.fx, band), band)
        ranges = np.where(np.isfinite(ranges) & (ranges > r_max), np.inf, ranges)
        ranges = np.where(np.isfinite(ranges) & (ranges < r_min), -np.inf, ranges)
    finite = np.isfinite(ranges)
    nearest = np.where(finite, ranges, np.inf).min(axis=0)
    has_finite = finite.any(axis=0)
    z_band = np.where(finite, band, np.inf)
    z_nearest = np.take_along_axis(z_band, np.argmin(np.where(finite, ranges, np.inf), axis=0)[None], 0)[0]
    too_close = (ranges == -np.inf).any(axis=0)
    no_return = (ranges == np.inf).any(axis=0)
    state = np.where(has_finite, OBSTACLE, np.where(too_close, UNKNOWN, np.where(no_return, FREE, UNKNOWN)))
    r_out = np.where(has_finite, nearest, np.where(too_close, -np.inf, np.where(no_return, np.inf, np.nan)))
    z_out = np.where(has_finite, z_nearest, r_out)
    x_out = np.where(has_finite, (u - k.cx) * z_nearest / k.fx, np.nan)
    return ScanLabels(
        z=z_out.astype(np.float32),
        x=x_out.astype(np.float32),
        range=r_out.astype(np.float32),
        state=state.astype(np.int8),
        blind_depth=np.full(k.width, np.nan, np.float32),
        h_max=math.nan,
    )


# ---------------------------------------------------------------------------------------------------------
# Breakpoint store: labels for any H_max from a per-column summary, without the depth.

FREE_THRESHOLD_MARGIN_M = 1e-6
"""How far above its exact visibility threshold the store first calls a column free, metres: the kernel's
rounding at the threshold itself must never make the store call free what :func:`column_min` does not."""


@numba.njit(cache=True, nogil=True)
def _staircase_insert(keys, values, n, key, value):  # pragma: no cover
    """Insert (key, value) into the staircase keys[:n] (ascending) / values[:n] (strictly descending), the
    steps of the running minimum of the values in key order; return the new length.

    A point is dropped when an earlier-or-equal key already has a value at most its own; a kept point removes
    the later steps it makes redundant. Equal keys keep the smaller value.
    """
    lo, hi = 0, n  # i = number of keys <= key
    while lo < hi:
        mid = (lo + hi) // 2
        if keys[mid] <= key:
            lo = mid + 1
        else:
            hi = mid
    i = lo
    if i > 0 and values[i - 1] <= value:
        return n
    if i > 0 and keys[i - 1] == key:
        i -= 1  # same key, smaller value: replaces it
    j = i
    while j < n and values[j] >= value:
        j += 1  # later steps no lower than the new one are redundant
    if j == i:  # nothing redundant: make room
        for m in range(n, i, -1):
            keys[m] = keys[m - 1]
            values[m] = values[m - 1]
        n += 1
    elif j > i + 1:  # steps i..j-1 give way to one
        for m in range(j, n):
            keys[m - (j - i - 1)] = keys[m]
            values[m - (j - i - 1)] = values[m]
        n -= j - i - 1
    keys[i] = key
    values[i] = value
    return n


@numba.njit(cache=True, nogil=True, inline="always")
def _metres64(raw, to_metres):  # pragma: no cover
    """One pixel's depth in metres as the rule reads it (float32, then float64)."""
    return np.float64(np.float32(raw * to_metres))


@numba.njit(cache=True, nogil=True, inline="always")
def _staircase_event(d, ground, h, r_min, r_max, h_limit, last_h, last_d):  # pragma: no cover
    """Whether a pixel may change its column's staircase: a candidate below the last step or nearer than it.
    Most candidates (a face seen up the column) are neither; a stale last step (see :func:`_breakpoints_kernel`)
    only lets more through, since a point that a step dominates stays dominated."""
    candidate = (not ground) & (d >= r_min) & (d <= r_max) & (h >= 0.0) & (h <= h_limit)
    return candidate & ((h < last_h) | (d < last_d))


@numba.njit(cache=True, nogil=True, inline="always")
def _pixel_below(d, ground, s, z_cam, cap, r_min, r_max, h_limit, state):  # pragma: no cover
    """One pixel of a row below the horizon (ray slope s > 0, leave cap z_cam / s): the column's ``state`` (counts,
    lowest ray end, the visibility chain, flat reach, staircase's last step) updated, and its event (1 a blind
    step, 2 a staircase candidate)."""
    valid, invalid, lowest_end, longest, e, reaches, flat_reach, last_h, last_d = state
    ok = (d > 0.0) & (d < np.inf)
    invalid += (not ok) & (not ground)
    valid += ok
    # The ray enters the band [0, H] before it ends iff H >= the height where it ends; of the rays present at H
    # the steepest (the first bottom-up) sets the blind depth.
    end_h = max(0.0, z_cam - s * d)
    blind_step = ok & (end_h < lowest_end)
    lowest_end = end_h if blind_step else lowest_end
    ell = min(d, cap)
    grows = ok & (ell > longest) & (not reaches)
    e = ((ell * s) if longest == -np.inf else min(e, longest * s)) if grows else e
    longest = ell if grows else longest
    reaches = (ell >= r_max) if grows else reaches
    flat_reach = max(flat_reach, ell) if ok else flat_reach
    step = ok & _staircase_event(d, ground, z_cam - s * d, r_min, r_max, h_limit, last_h, last_d)
    state = (valid, invalid, lowest_end, longest, e, reaches, flat_reach, last_h, last_d)
    return state, np.uint8(blind_step) | (np.uint8(step) << np.uint8(1))


@numba.njit(cache=True, nogil=True)
def _rows_below(
    d0, d1, g0, g1, to_metres, s0, s1, z_cam, pair, r_min, r_max, h_limit, st, events0, events1
):  # pragma: no cover
    """Rows v (``d0``, slope s0) and, with ``pair``, v - 1 (``d1``, s1) below the horizon in one pass over the
    columns: their state is read and written once for both. ``st`` the nine state arrays of :func:`_pixel_below`;
    returns each row's number of events."""
    valid, invalid, lowest_end, longest, e, reaches, flat_reach, last_h, last_d = st
    cap0 = z_cam / s0
    cap1 = z_cam / s1 if pair else cap0
    n0, n1 = 0, 0
    for u in range(d0.shape[0]):
        state = (valid[u], invalid[u], lowest_end[u], longest[u], e[u], reaches[u], flat_reach[u], last_h[u], last_d[u])
        state, a = _pixel_below(_metres64(d0[u], to_metres), g0[u], s0, z_cam, cap0, r_min, r_max, h_limit, state)
        b = np.uint8(0)
        if pair:
            state, b = _pixel_below(_metres64(d1[u], to_metres), g1[u], s1, z_cam, cap1, r_min, r_max, h_limit, state)
        valid[u], invalid[u], lowest_end[u], longest[u], e[u], reaches[u], flat_reach[u], _, _ = state
        events0[u], events1[u] = a, b
        n0 += a != 0
        n1 += b != 0
    return n0, n1


@numba.njit(cache=True, nogil=True)
def _row_above(d_row, g_row, to_metres, s, z_cam, r_min, r_max, h_limit, st, events):  # pragma: no cover
    """A row at or above the horizon (s <= 0): its rays stay in a band that reaches up to z_cam, so they matter
    for the free threshold only through their reach; returns its number of events (staircase candidates)."""
    valid, invalid, flat_reach, up_slope, last_h, last_d = st
    n = 0
    for u in range(d_row.shape[0]):
        d = _metres64(d_row[u], to_metres)
        ok = (d > 0.0) & (d < np.inf)
        invalid[u] += (not ok) & (not g_row[u])
        valid[u] += ok
        flat_reach[u] = max(flat_reach[u], d) if ok & (s == 0.0) else flat_reach[u]
        up_slope[u] = min(up_slope[u], -s) if ok & (s < 0.0) & (d >= r_max) else up_slope[u]
        step = ok & _staircase_event(d, g_row[u], z_cam - s * d, r_min, r_max, h_limit, last_h[u], last_d[u])
        events[u] = np.uint8(step) << np.uint8(1)
        n += step
    return n


@numba.njit(cache=True, nogil=True)
def _row_events(depth, v, s, z_cam, to_metres, events, n, stairs, blinds):  # pragma: no cover
    """A row's events in its columns' lists: a blind step (entry height, slope) appended, a staircase candidate
    inserted (:func:`_staircase_insert`) and the last step noted. ``stairs`` (keys, values, lengths, last_h,
    last_d) and ``blinds`` (entry heights, slopes, lengths) hold step k of column u at [k, u]."""
    stair_h, stair_d, n_stair, last_h, last_d = stairs
    blind_h, blind_s, n_blind = blinds
    u = 0
    while n > 0:
        if events[u] != 0:
            n -= 1
            d = _metres64(depth[v, u], to_metres)
            if events[u] & 1:
                blind_h[n_blind[u], u] = max(0.0, z_cam - s * d)
                blind_s[n_blind[u], u] = s
                n_blind[u] += 1
            if events[u] & 2:
                k = _staircase_insert(stair_h[:, u], stair_d[:, u], n_stair[u], z_cam - s * d, d)
                n_stair[u], last_h[u], last_d[u] = k, stair_h[k - 1, u], stair_d[k - 1, u]
        u += 1


@numba.njit(cache=True, nogil=True)
def _breakpoints_kernel(depth, to_metres, ground, fy, cy, z_cam, r_min, r_max, h_limit):  # pragma: no cover
    """Per column, bottom-up: obstacle breakpoints (h ascending, z strictly descending), blind-depth breakpoints
    (entry height ascending, ray slope strictly ascending), as flat arrays with column offsets; its counts of
    valid and of invalid non-ground pixels; and the smallest H at which its band is observed out to r_max (+inf:
    never up to h_limit).

    Observed out to r_max. A ray of slope s > 0 that ends at L = min(d, z_cam / s) covers the forward depths
    [E / s, L] of the band, E = z_cam - H > 0. Bottom-up (s descending) the kernel of :func:`column_min`
    grows one stretch from the first ray that enters the band and ends it at the first gap; only the rays
    whose L exceeds every L before them matter (the others lie inside one of them). Between two such rays j
    and j+1 there is no gap while E <= L_j s_{j+1}; the first one enters the band while E <= L_1 s_1; the
    stretch reaches r_max at the first one with L >= r_max. So the band is observed for every E up to the
    least of these terms. (The kernel can also see the band when the bottom rays have left it and a later
    chain reaches r_max; that happens only further from z_cam, where this threshold is the cautious end.)
    For H >= z_cam every ray enters at depth 0: the band is observed when a ray at or below the horizon ends
    at r_max or beyond, or else from H = z_cam + r_max |s| for the shallowest upward ray with d >= r_max.

    The walk goes over the rows, all columns at once, in vectorised passes (two rows below the horizon at a time,
    their state read and written once); the few pixels that change a column's lists (a blind step, a candidate
    the staircase may keep) are events, handled per row afterwards. The second row of a pair is tested against
    the staircase before the first row's insertions: the test only passes more candidates so.
    """
    rows, cols = depth.shape
    last_h, last_d = np.full(cols, np.inf), np.full(cols, np.inf)  # the staircase's last step (none yet)
    stairs = (np.empty((rows + 1, cols)), np.empty((rows + 1, cols)), np.zeros(cols, np.int64), last_h, last_d)
    blinds = (np.empty((rows, cols)), np.empty((rows, cols)), np.zeros(cols, np.int64))
    valid, invalid = np.zeros(cols, np.int32), np.zeros(cols, np.int32)
    lowest_end = np.full(cols, np.inf)  # of the rays so far: the blind-depth steps are where it drops
    longest, e = np.full(cols, -np.inf), np.zeros(cols)  # of the rays so far below the horizon, L; the threshold E
    reaches = np.zeros(cols, np.bool_)
    flat_reach = np.full(cols, -np.inf)  # farthest a ray at or below the horizon ends (bands reaching up to z_cam)
    up_slope = np.full(cols, np.inf)  # shallowest upward ray ending beyond r_max
    below = (valid, invalid, lowest_end, longest, e, reaches, flat_reach, last_h, last_d)
    above = (valid, invalid, flat_reach, up_slope, last_h, last_d)
    events0, events1 = np.empty(cols, np.uint8), np.empty(cols, np.uint8)
    i = 0
    while i < rows:
        v = rows - 1 - i
        s0, s1 = (v - cy) / fy, (v - 1 - cy) / fy
        if s0 > 0.0:
            pair = i + 1 < rows and s1 > 0.0
            v1 = v - 1 if pair else v
            n0, n1 = _rows_below(
                depth[v], depth[v1], ground[v], ground[v1], to_metres, s0, s1, z_cam, pair, r_min, r_max, h_limit,
                below, events0, events1,
            )  # fmt: skip
            _row_events(depth, v, s0, z_cam, to_metres, events0, n0, stairs, blinds)
            _row_events(depth, v1, s1, z_cam, to_metres, events1, n1, stairs, blinds)
            i += 2 if pair else 1
        else:
            n0 = _row_above(depth[v], ground[v], to_metres, s0, z_cam, r_min, r_max, h_limit, above, events0)
            _row_events(depth, v, s0, z_cam, to_metres, events0, n0, stairs, blinds)
            i += 1
    stair_h, stair_d, n_stair, _, _ = stairs
    blind_h, blind_s, n_blind = blinds
    obst_off, blind_off = np.zeros(cols + 1, np.int64), np.zeros(cols + 1, np.int64)
    obst_off[1:], blind_off[1:] = np.cumsum(n_stair), np.cumsum(n_blind)
    obst_h, obst_z = np.empty(obst_off[cols]), np.empty(obst_off[cols])
    flat_h, flat_s = np.empty(blind_off[cols]), np.empty(blind_off[cols])
    observed_from = np.full(cols, np.inf)
    for u in range(cols):
        obst_h[obst_off[u] : obst_off[u + 1]] = stair_h[: n_stair[u], u]
        obst_z[obst_off[u] : obst_off[u + 1]] = stair_d[: n_stair[u], u]
        # Found steepest first (entry height descending): stored ascending.
        flat_h[blind_off[u] : blind_off[u + 1]] = blind_h[: n_blind[u], u][::-1]
        flat_s[blind_off[u] : blind_off[u + 1]] = blind_s[: n_blind[u], u][::-1]
        if reaches[u]:
            observed_from[u] = z_cam - e[u]
        elif flat_reach[u] >= r_max:
            observed_from[u] = z_cam
        elif up_slope[u] < np.inf:
            observed_from[u] = z_cam + r_max * up_slope[u]
    counts = valid.astype(np.int64), invalid.astype(np.int64)
    return obst_h, obst_z, obst_off, flat_h, flat_s, blind_off, *counts, observed_from


@numba.njit(cache=True, nogil=True)
def _last_at_or_below(keys, lo, hi, value):  # pragma: no cover
    """Index of the last key in keys[lo:hi] (ascending) that is <= value, or -1."""
    found = -1
    while lo < hi:
        mid = (lo + hi) // 2
        if keys[mid] <= value:
            found = mid
            lo = mid + 1
        else:
            hi = mid
    return found


@numba.njit(cache=True, nogil=True)
def _query_kernel(
    h_max, obst_h, obst_z, obst_off, blind_h, blind_s, blind_off, has_valid, free_from, z_cam, cx, fx
):  # pragma: no cover
    """ScanLabels arrays (z, x, range, state, blind depth) of every column at one H_max."""
    cols = obst_off.shape[0] - 1
    z = np.empty(cols, np.float32)
    x = np.empty(cols, np.float32)
    r = np.empty(cols, np.float32)
    state = np.empty(cols, np.int8)
    blind = np.empty(cols, np.float32)
    for u in range(cols):
        i = _last_at_or_below(obst_h, obst_off[u], obst_off[u + 1], h_max)
        if i >= 0:
            zu = obst_z[i]
            xu = (u - cx) * zu / fx
            z[u], x[u], r[u], state[u] = zu, xu, np.hypot(xu, zu), 1
        elif h_max >= free_from[u]:
            z[u], x[u], r[u], state[u] = np.inf, np.nan, np.inf, 0
        else:
            z[u], x[u], r[u], state[u] = np.nan, np.nan, np.nan, -1
        if z_cam <= h_max:
            blind[u] = 0.0 if has_valid[u] else np.nan
        else:
            j = _last_at_or_below(blind_h, blind_off[u], blind_off[u + 1], h_max)
            blind[u] = (z_cam - h_max) / blind_s[j] if j >= 0 else np.nan
    return z, x, r, state, blind


@dataclass(frozen=True)
class LabelStore:
    """Labels of one frame for any H_max, from per-column breakpoints (DESIGN.md section 3).

    z_u(H) is a non-increasing step function of H: the store keeps, per column, the heights at which it
    steps down and the new depth, and answers z_u, x_u and the blind depth exactly in O(log n) per
    column. Whether a column without obstacles is *free* depends on visibility, which grows with H; the
    store keeps the smallest H at which the column passes the visibility and coverage tests, computed
    exactly from the column's rays (:func:`_free_threshold`) and raised by ``FREE_THRESHOLD_MARGIN_M``, so
    it may call a column unknown within that margin above the threshold where :func:`column_min` calls
    it free, never the reverse.

    Build with :meth:`from_frame`; query with :meth:`query`. Arrays are flat with column offsets.
    """

    camera: CalibratedCamera
    """The level-frame calibration of the frame."""
    obstacle_h: np.ndarray
    obstacle_z: np.ndarray
    obstacle_offsets: np.ndarray
    blind_h: np.ndarray
    blind_slope: np.ndarray
    blind_offsets: np.ndarray
    has_valid: np.ndarray
    free_from_h: np.ndarray
    """(W,) float64 smallest H_max at which the column is confirmed free (inf: never)."""

    @classmethod
    def from_frame(
        cls,
        depth: np.ndarray,
        ground_mask: np.ndarray,
        camera: CalibratedCamera,
        params: LabelParams | None = None,
    ) -> LabelStore:
        """Summarise one frame (same inputs as :func:`column_min`) for queries at any H_max in (0, 3] m."""
        params = params or LabelParams()
        _check_frame(depth, ground_mask, camera)
        depth, ground_mask, camera, rows = _level_frame(depth, ground_mask, camera)
        k, z_cam = camera.intrinsics, camera.mount.z_cam
        to_metres = 1.0 / depth_metres_divisor(depth)
        *arrays, n_valid, n_inv, observed_from = _breakpoints_kernel(
            depth, to_metres, ground_mask, k.fy, k.cy, z_cam, params.r_min, params.r_max, H_MAX_LIMIT_M
        )
        covered = (n_valid >= params.eta_d * rows) & (n_inv <= params.eta_o * rows)
        free_from = observed_from + FREE_THRESHOLD_MARGIN_M
        free_from = np.where(covered & (free_from <= H_MAX_LIMIT_M), free_from, np.inf)
        return cls(camera, *arrays, has_valid=n_valid > 0, free_from_h=free_from)

    def query(self, h_max: float) -> ScanLabels:
        """Labels for ``h_max`` (metres, in (0, 3]), as :func:`column_min` would give them."""
        h_max = check_h_max(h_max)
        k = self.camera.intrinsics
        z, x, r, state, blind = _query_kernel(
            h_max,
            self.obstacle_h,
            self.obstacle_z,
            self.obstacle_offsets,
            self.blind_h,
            self.blind_slope,
            self.blind_offsets,
            self.has_valid,
            self.free_from_h,
            self.camera.mount.z_cam,
            k.cx,
            k.fx,
        )
        return ScanLabels(z=z, x=x, range=r, state=state, blind_depth=blind, h_max=h_max)
