"""Pinhole geometry: back-projection, heights above the floor, camera-to-base transform, rectification.

Frames (``docs/conventions.md``): the optical frame has x right, y down, z forward (depth is z, metres);
the base frame (REP-103) has x forward, y left, z up with its origin on the floor under the footprint
centre. A level camera at height z_cam sees a point of image row v and depth d at height
h = z_cam - (v - c_y) d / f_y (paper Eq. 9).

Pitched or rolled frames are handled in two ways, both here: :func:`pixel_heights` uses the full
extrinsic rotation; :func:`rectify_depth` and :func:`rectify_image` warp a frame to the nominal level
frame with H = K R_imu^-1 K^-1 so that the level formulas apply. Label generation uses rectification,
because the network is trained and deployed in the level frame (paper IV-A).
"""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numba
import numpy as np

from agninav.config import CalibratedCamera, CameraMount, PinholeCamera

OPTICAL_TO_BASE = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""Rotation taking optical-frame coordinates (x right, y down, z forward) to base-aligned coordinates
(x forward, y left, z up) for a level camera."""


def attitude_matrix(pitch: float, roll: float) -> np.ndarray:
    """Rotation of the camera body relative to level, in base-aligned axes: R = R_y(pitch) R_x(roll).

    Args:
        pitch: radians, positive tilts the optical axis down (REP-103).
        roll: radians, positive lifts the camera's left side (REP-103).

    Returns:
        (3, 3) float64 rotation mapping camera-body coordinates to level (base-aligned) coordinates.
    """
    cp, sp, cr, sr = math.cos(pitch), math.sin(pitch), math.cos(roll), math.sin(roll)
    r_pitch = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    r_roll = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return r_pitch @ r_roll


def optical_to_base(mount: CameraMount) -> np.ndarray:
    """Homogeneous transform T_base_optical (4, 4): optical-frame points to base-frame points, metres."""
    t = np.eye(4)
    t[:3, :3] = attitude_matrix(mount.pitch, mount.roll) @ OPTICAL_TO_BASE
    t[:3, 3] = (mount.x_cam, 0.0, mount.z_cam)
    return t


def imu_rotation(pitch: float, roll: float) -> np.ndarray:
    """R_imu of the paper: maps coordinates in the nominal (level) optical frame to the measured one.

    With it, ``K @ inv(R_imu) @ inv(K)`` maps measured pixels to nominal pixels (see
    :func:`rectification_homography`).
    """
    r_nominal_from_measured = OPTICAL_TO_BASE.T @ attitude_matrix(pitch, roll) @ OPTICAL_TO_BASE
    return r_nominal_from_measured.T


def rectification_homography(
    intrinsics: PinholeCamera, pitch: float, roll: float, level: PinholeCamera | None = None
) -> np.ndarray:
    """H_imu = K_level R_imu^-1 K^-1 (paper IV-A): measured pixel (u, v, 1) -> nominal level pixel, (3, 3).

    ``level``: the level image's intrinsics (default the measured ones, K_level = K; see :func:`level_canvas`).
    """
    k_level = (level or intrinsics).matrix
    return k_level @ imu_rotation(pitch, roll).T @ np.linalg.inv(intrinsics.matrix)


MAX_CANVAS_ROWS = 4.0
"""A level canvas is at most this many times the measured image's height (pitches near 90 deg need more)."""


def level_canvas(camera: CalibratedCamera) -> PinholeCamera:
    """Intrinsics of a level image that every ray of the measured image reaches: same f, c_x and width, rows
    added above or below (c_y moved) where the measured image's rays leave the level image of the same K.

    A camera pitched down 35 deg with a 62 deg vertical field of view sees 66 deg below the horizon; the level
    image of its own K keeps 31 deg of them, and with them would go the floor and obstacles just ahead.
    """
    k, m = camera.intrinsics, camera.mount
    if m.is_level:
        return k
    h = rectification_homography(k, m.pitch, m.roll)
    u = np.arange(k.width, dtype=np.float64)
    v = np.arange(k.height, dtype=np.float64)
    border = np.concatenate(
        [
            np.stack([u, np.full_like(u, -0.5), np.ones_like(u)], 1),
            np.stack([u, np.full_like(u, k.height - 0.5), np.ones_like(u)], 1),
            np.stack([np.full_like(v, -0.5), v, np.ones_like(v)], 1),
            np.stack([np.full_like(v, k.width - 0.5), v, np.ones_like(v)], 1),
        ]
    )
    mapped = border @ h.T
    ahead = mapped[:, 2] > 0
    rows = mapped[ahead, 1] / mapped[ahead, 2]
    extra = (MAX_CANVAS_ROWS - 1.0) * k.height / 2
    top = math.floor(max(min(rows.min(), 0.0), -extra))
    bottom = math.ceil(min(max(rows.max(), k.height - 1.0), k.height - 1.0 + extra))
    return PinholeCamera(width=k.width, height=bottom - top + 1, fx=k.fx, fy=k.fy, cx=k.cx, cy=k.cy - top)


HORIZON_MARGIN = 0.1
"""Share of a network canvas's rows kept above the horizon: obstacles up to H_max ~ z_cam reach just above it."""


def network_canvas(camera: CalibratedCamera) -> PinholeCamera:
    """Intrinsics of the level image a network of fixed input size sees for a pitched or rolled camera: the
    measured image's size, f and c_x, its rows the window of :func:`level_canvas` that holds the most measured
    rays while keeping ``HORIZON_MARGIN`` of its rows above the horizon (c_y moved).

    The level image of the camera's own K keeps the horizon in the middle: a camera pitched down 30 deg then
    loses the floor and obstacles nearest ahead, and the rows above its measured image are filled with copies.
    """
    k = camera.intrinsics
    if camera.mount.is_level:
        return k
    canvas = level_canvas(camera)
    _, row, lands = _level_pixels(camera, canvas)
    rays_per_row = np.bincount(np.rint(row[lands]).astype(np.intp), minlength=canvas.height)
    in_window = np.convolve(rays_per_row, np.ones(k.height, np.int64), mode="valid")  # window starting at each row
    latest_top = max(0, min(len(in_window) - 1, math.floor(canvas.cy - HORIZON_MARGIN * k.height)))
    top = int(np.argmax(in_window[: latest_top + 1]))
    return replace(k, cy=canvas.cy - top)


def backproject(u: np.ndarray, v: np.ndarray, depth: np.ndarray, intrinsics: PinholeCamera) -> np.ndarray:
    """Optical-frame points of pixels (u, v) with z-depth ``depth`` (metres): (..., 3) float64 metres."""
    depth = np.asarray(depth, dtype=np.float64)
    x = (np.asarray(u, dtype=np.float64) - intrinsics.cx) * depth / intrinsics.fx
    y = (np.asarray(v, dtype=np.float64) - intrinsics.cy) * depth / intrinsics.fy
    return np.stack([x, y, depth], axis=-1)


def pixel_grid(intrinsics: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (u, v), each (H, W) float64, of every pixel centre of the image."""
    v, u = np.mgrid[0 : intrinsics.height, 0 : intrinsics.width].astype(np.float64)
    return u, v


def level_height(v: np.ndarray, depth: np.ndarray, intrinsics: PinholeCamera, z_cam: float) -> np.ndarray:
    """Height above the floor (metres) of row-``v`` pixels with z-depth ``depth`` for a level camera (Eq. 9)."""
    return z_cam - (np.asarray(v, dtype=np.float64) - intrinsics.cy) * depth / intrinsics.fy


def pixel_heights(depth: np.ndarray, camera: CalibratedCamera) -> np.ndarray:
    """Height above the floor of every pixel, with the full extrinsic rotation (any pitch and roll).

    Args:
        depth: (H, W) z-depth, metres; non-finite or zero entries give NaN.
        camera: intrinsics and mount (z_cam, x_cam, pitch, roll).

    Returns:
        (H, W) float64 heights, metres, NaN where depth is missing.
    """
    camera.intrinsics.check_image(depth.shape, "depth")
    u, v = pixel_grid(camera.intrinsics)
    d = np.where(np.isfinite(depth) & (depth > 0), depth, np.nan)
    points = backproject(u, v, d, camera.intrinsics)
    row_z = optical_to_base(camera.mount)[2]
    return points @ row_z[:3] + row_z[3]


def optical_to_base_points(points: np.ndarray, mount: CameraMount) -> np.ndarray:
    """Optical-frame points (..., 3) to base-frame points (..., 3), metres."""
    t = optical_to_base(mount)
    return points @ t[:3, :3].T + t[:3, 3]


def rectify_image(
    image: np.ndarray,
    intrinsics: PinholeCamera,
    pitch: float,
    roll: float,
    *,
    nearest: bool = False,
    replicate_border: bool = False,
    level: PinholeCamera | None = None,
) -> np.ndarray:
    """Warp an image taken with attitude (pitch, roll) to the nominal level frame (same K and size, or the
    intrinsics ``level``, e.g. :func:`level_canvas`).

    Pixels that fall outside the measured image are zero, or with ``replicate_border`` copy the nearest
    measured pixel. ``nearest=True`` keeps label values intact.
    """
    intrinsics.check_image(image.shape, "image")
    out = level or intrinsics
    h = rectification_homography(intrinsics, pitch, roll, out)
    flags = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
    border = cv2.BORDER_REPLICATE if replicate_border else cv2.BORDER_CONSTANT
    return cv2.warpPerspective(image, h, (out.width, out.height), flags=flags, borderMode=border)


def level_view(image: np.ndarray, camera: CalibratedCamera) -> tuple[np.ndarray, CalibratedCamera]:
    """An image of a pitched or rolled camera warped onto :func:`level_canvas` (every measured ray kept, zero
    where none arrives), and that canvas's camera: where level-frame labels are drawn. Level frames pass as they
    are."""
    if camera.mount.is_level:
        return image, camera
    m, canvas = camera.mount, level_canvas(camera)
    return rectify_image(image, camera.intrinsics, m.pitch, m.roll, level=canvas), CalibratedCamera(
        canvas, camera.levelled().mount
    )


def rectify_depth(
    depth: np.ndarray, ground_mask: np.ndarray, camera: CalibratedCamera, *, level: PinholeCamera | None = None
) -> tuple[np.ndarray, np.ndarray, CalibratedCamera]:
    """Depth and ground mask of a pitched/rolled frame, resampled into the nominal level frame: onto the level
    image ``level`` (default the camera's own K and size; :func:`level_canvas` is the one every measured ray
    reaches, :func:`network_canvas` the network's).

    Each measured pixel's point is re-expressed in the level frame and carried to the level pixel its ray hits
    (the nearest point wins where several land; see :func:`level_sources`), so the returned depth is the level
    frame's z-depth and no depth edge is blended.

    Args:
        depth: (H, W) float z-depth in metres of the measured frame (0/NaN/inf = no measurement).
        ground_mask: (H, W) bool, True = traversable ground.
        camera: the measured frame's calibration; its mount's pitch and roll are undone.
        level: intrinsics of the level image.

    Returns:
        (depth_level float32 metres with 0 = no measurement, ground_mask_level bool, levelled camera).
        Level pixels that no measured ray reaches have no depth and are marked ground, so that they count
        neither as obstacle evidence nor as invalid obstacle pixels (:func:`rectify_depth_all_rays` also counts
        the others).
    """
    if camera.mount.is_level:
        return depth, ground_mask, camera
    return _rectify(depth, ground_mask, camera, level or camera.intrinsics)[:3]


def rectify_depth_all_rays(
    depth: np.ndarray, ground_mask: np.ndarray, camera: CalibratedCamera
) -> tuple[np.ndarray, np.ndarray, CalibratedCamera, np.ndarray]:
    """:func:`rectify_depth` onto :func:`level_canvas`, and per column of the level canvas the number of pixels a
    measured ray reaches, (W,) int: the rows the label rule's coverage fractions count (all of them for a level
    frame)."""
    if camera.mount.is_level:
        k = camera.intrinsics
        return depth, ground_mask, camera, np.full(k.width, k.height, np.int64)
    return _rectify(depth, ground_mask, camera, level_canvas(camera))


def level_sources(depth: np.ndarray, camera: CalibratedCamera, level: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
    """Which measured pixel each pixel of the level image ``level`` shows, for a pitched or rolled frame.

    Levelling is a rotation about the optical centre, so every measured pixel lands on one level pixel whatever
    its depth: each measured pixel is carried forward to the level pixel its ray hits, and a level pixel that
    several reach shows the nearest point (or a measured pixel without depth where none has depth). Where the
    level image is finer than the measured one, a level pixel that no measured pixel lands on shows the measured
    pixel its own ray hits when that pixel's azimuth lies within one column of it (the level grid's columns
    part wider than the measured ones below the horizon: without it, a column whose azimuth falls between two
    measured pixels would lose a thin near face and keep what lies behind it).

    Args:
        depth: (H, W) z-depth of the measured frame, metres (0/NaN/inf = no measurement).
        camera: the measured frame's calibration.
        level: intrinsics of the level image.

    Returns:
        (source, z_level): (H_level, W_level) flat index into the measured image (-1 where no measured ray
        reaches) and (H * W,) float64 each measured pixel's level-frame z-depth in metres (NaN without depth).
    """
    k = camera.intrinsics
    r_nominal_from_measured = imu_rotation(camera.mount.pitch, camera.mount.roll).T
    d = np.asarray(depth, dtype=np.float64)
    d = np.where(np.isfinite(d) & (d > 0), d, np.nan)
    u, v = pixel_grid(k)
    z_level = (backproject(u, v, d, k) @ r_nominal_from_measured[2]).ravel()
    z_level = np.where(np.isfinite(z_level) & (z_level > 0), z_level, np.nan)
    u_level, v_level, lands = _level_pixels(camera, level)
    column, row = np.rint(u_level).astype(np.intp), np.rint(v_level).astype(np.intp)
    target = np.where(lands, row * level.width + column, -1).ravel()
    source = _nearest_landing(target, np.nan_to_num(z_level, nan=np.inf), level.height * level.width)
    ui, vi, inside = _measured_pixels(camera, level)
    hit = vi * k.width + ui
    near_column = inside & lands.ravel()[hit] & (np.abs(u_level.ravel()[hit] - pixel_grid(level)[0]) < 1.0)
    source = source.reshape(level.height, level.width)
    return np.where((source < 0) & near_column, hit, source), z_level


def take_levelled(values: np.ndarray, source: np.ndarray, fill) -> np.ndarray:
    """A measured image's per-pixel ``values`` (H, W) on the level image of :func:`level_sources`' ``source``,
    ``fill`` where no measured ray reaches."""
    return np.where(source >= 0, np.asarray(values).ravel()[np.maximum(source, 0)], fill)


def _rectify(depth, ground_mask, camera: CalibratedCamera, level: PinholeCamera):
    """Depth, mask, camera and measured rows per column of a tilted frame resampled onto the level image ``level``."""
    source, z_level = level_sources(depth, camera, level)
    depth_level = take_levelled(np.nan_to_num(z_level, nan=0.0), source, 0.0).astype(np.float32)
    mask_level = take_levelled(np.asarray(ground_mask, dtype=bool), source, True)
    return depth_level, mask_level, CalibratedCamera(level, camera.levelled().mount), (source >= 0).sum(axis=0)


@numba.njit(cache=True, nogil=True)
def _nearest_landing(target: np.ndarray, z: np.ndarray, size: int) -> np.ndarray:
    """(size,) per level pixel the measured pixel (flat index) landing on it (``target``, -1 = off the image) with
    the smallest ``z`` (inf = no depth, kept only where nothing nearer lands), -1 where none lands."""
    source = np.full(size, -1, np.intp)
    for i in range(target.size):
        t = target[i]
        if t >= 0 and (source[t] < 0 or z[i] < z[source[t]]):
            source[t] = i
    return source


def _level_pixels(camera: CalibratedCamera, level: PinholeCamera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every measured pixel: where its ray hits the level image ``level`` (column, row in pixels, float64; 0
    off the image) and whether it lands on a level pixel, each (H, W)."""
    h = rectification_homography(camera.intrinsics, camera.mount.pitch, camera.mount.roll, level)
    u, v = pixel_grid(camera.intrinsics)
    dst = np.stack([u, v, np.ones_like(u)], axis=-1) @ h.T
    with np.errstate(divide="ignore", invalid="ignore"):
        ul = dst[..., 0] / dst[..., 2]
        vl = dst[..., 1] / dst[..., 2]
        lands = (dst[..., 2] > 0) & (np.rint(ul) >= 0) & (np.rint(ul) < level.width)
        lands &= (np.rint(vl) >= 0) & (np.rint(vl) < level.height)
    return np.where(lands, ul, 0.0), np.where(lands, vl, 0.0), lands


def _measured_pixels(camera: CalibratedCamera, level: PinholeCamera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every pixel of the level image ``level``: the measured pixel its ray hits (u, v as indices) and
    whether it hits the measured image at all, each (H_level, W_level)."""
    k = camera.intrinsics
    # Level pixel -> measured pixel is the inverse homography.
    h_inv = np.linalg.inv(rectification_homography(k, camera.mount.pitch, camera.mount.roll, level))
    u, v = pixel_grid(level)
    src = np.stack([u, v, np.ones_like(u)], axis=-1) @ h_inv.T
    with np.errstate(divide="ignore", invalid="ignore"):
        us = np.rint(src[..., 0] / src[..., 2])
        vs = np.rint(src[..., 1] / src[..., 2])
    inside = (src[..., 2] > 0) & (us >= 0) & (us < k.width) & (vs >= 0) & (vs < k.height)
    return np.where(inside, us, 0).astype(np.intp), np.where(inside, vs, 0).astype(np.intp), inside
