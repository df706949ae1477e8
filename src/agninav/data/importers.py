"""Import real RGB-D recordings into the dataset format: recording folders and rosbag2 / MCAP bags.

Folders (:func:`import_folder`) of five layouts (:data:`LAYOUTS`): TUM RGB-D (with or without
``groundtruth.txt``), plain pairs, 7-Scenes, ScanNet SensReader exports and NYU Depth V2 raw scene folders. Each
frame's attitude and camera height come from the best source the layout has: poses (TUM groundtruth, ScanNet
``pose/``; :mod:`agninav.data.poses`: attitude from each pose, height from the recording's floor level), an
accelerometer (NYU raw: attitude; height from the floor fit) or the calibration YAML. Colour and depth are paired by
timestamp (within ``sync_tolerance_s``), undistorted with the calibration's plumb-bob coefficients (OpenCV), given a
traversability mask from a constrained floor-plane fit (:mod:`agninav.data.floor`), and written through
:class:`~agninav.data.format.DatasetWriter`. Frames that cannot be used are skipped and counted by reason.

Bags are read with the ``rosbags`` package (no ROS installation needed): sensor_msgs Image (rgb8, bgr8,
rgba8, bgra8, mono8 colour; 16UC1 millimetre or 32FC1 metre depth), CompressedImage colour (JPEG/PNG),
CameraInfo, and optionally Imu for the per-frame pitch and roll.
"""

from __future__ import annotations

import bisect
import logging
import math
import os
import re
from collections import Counter, deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np
from tqdm import tqdm

from agninav.config import CalibratedCamera, CameraMount, PinholeCamera, load_yaml, to_dict
from agninav.data.floor import FloorFit, fit_floor, floor_mask, nominal_floor
from agninav.data.format import DatasetWriter, Frame
from agninav.data.poses import (
    attitude_from_rotation,
    floor_level,
    pose_at,
    pose_is_finite,
    read_matrix,
    read_tum_trajectory,
    up_vector,
)
from agninav.errors import ConfigError, DatasetError
from agninav.geometry import backproject

log = logging.getLogger(__name__)


INVALID_RAW_DEPTH = (65535,)
"""Raw 16-bit depth values that are no measurement besides 0: the 16-bit maximum (7-Scenes, many drivers)."""
MAX_DEPTH_M = 20.0
"""Depth beyond this is no measurement unless a calibration says otherwise, metres (RGB-D sensors: 4-10 m)."""


@dataclass(frozen=True)
class RecordingCalibration:
    """The calibration file of a folder import (YAML)."""

    intrinsics: PinholeCamera
    mount: CameraMount
    depth_scale: float = 1000.0
    """Depth PNG units per metre: 1000 for millimetres (ROS 16UC1), 5000 for the TUM RGB-D benchmark."""
    distortion: tuple[float, ...] = ()
    """Plumb-bob coefficients (k1, k2, p1, p2[, k3]); empty = none."""
    invalid_depth: tuple[int, ...] = INVALID_RAW_DEPTH
    """Raw depth values that mean "no measurement" besides 0 (7-Scenes writes 65535 for missing depth)."""
    max_depth_m: float = MAX_DEPTH_M
    """Depth beyond this is no measurement: the sensor's useful range, metres."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.depth_scale) and self.depth_scale > 0):
            raise ConfigError(f"depth_scale = {self.depth_scale}: must be positive units per metre")
        if not self.max_depth_m > 0:
            raise ConfigError(f"max_depth_m = {self.max_depth_m}: must be positive metres")


def raw_depth_to_metres(
    raw: np.ndarray,
    per_metre: float,
    invalid: tuple[int, ...] = INVALID_RAW_DEPTH,
    max_depth_m: float = MAX_DEPTH_M,
) -> np.ndarray:
    """A sensor's depth image -> (H, W) float32 metres, 0 where there is no measurement: raw 0, a raw value in
    ``invalid`` (integer images), a non-finite value (float images) or a depth beyond ``max_depth_m``."""
    raw = np.asarray(raw)
    depth = raw.astype(np.float32) / np.float32(per_metre)
    missing = np.isin(raw, invalid) if raw.dtype.kind in "ui" else ~np.isfinite(raw)
    depth[missing | ~np.isfinite(depth) | (depth > max_depth_m) | (depth < 0)] = 0.0
    return depth


@dataclass
class ImportReport:
    """What an import did."""

    written: int = 0
    skipped: Counter = field(default_factory=Counter)
    """Skipped frames by reason."""
    without_floor: int = 0
    """Written frames on which no floor plane met the calibration's height and attitude (``floor_fit:
    calibration``: their ground mask is the calibration's plane)."""
    floor_from_pose: int = 0
    """Written frames whose ground mask is the plane the poses and the floor level give (``floor_fit: pose``):
    the floor is out of view or its fit disagreed with the level of the other frames."""
    floor_unknown: int = 0
    """Written frames with no trustworthy floor (``floor_fit: none``): no fit and no height to derive the plane
    from; their mask marks no floor and their height-conditioned labels are unknown."""
    fits_rejected: int = 0
    """Floor fits more than the tolerance away from the recording's floor level (outliers)."""
    floor_level_note: str = ""
    """Why a recording with poses has no floor level (no frame showed a floor), else empty."""
    previews: int = 0
    """Preview pictures written (``previews/``)."""

    def summary(self) -> str:
        """One line per outcome."""
        lines = [f"imported {self.written} frames"]
        if self.floor_level_note:
            lines.append(self.floor_level_note)
        if self.without_floor:
            lines.append(
                f"{self.without_floor} of them show no floor that fits the calibration: ground mask from its "
                "plane (floor_fit: calibration)"
            )
        if self.floor_from_pose:
            lines.append(
                f"{self.floor_from_pose} of them have no accepted floor fit: ground mask from the plane the poses "
                "and the floor level give (floor_fit: pose)"
            )
        if self.fits_rejected:
            lines.append(f"{self.fits_rejected} floor fits rejected as outliers from the recording's floor level")
        if self.floor_unknown:
            lines.append(
                f"{self.floor_unknown} of them have no trustworthy floor or height (floor_fit: none): no floor in "
                "their mask, height-conditioned labels unknown"
            )
        if self.previews:
            lines.append(f"{self.previews} previews in previews/")
        lines += [f"skipped {n}: {reason}" for reason, n in self.skipped.most_common()]
        return "\n".join(lines)


class UnusableMessage(Exception):
    """A recorded frame or message that cannot be used (the message is the reason): skipped and counted."""


def _undistort(rgb: np.ndarray, depth: np.ndarray, k: PinholeCamera, distortion: tuple[float, ...]):
    if not any(distortion):
        return rgb, depth
    coeffs = np.asarray(distortion, dtype=np.float64)
    map_x, map_y = cv2.initUndistortRectifyMap(k.matrix, coeffs, None, k.matrix, (k.width, k.height), cv2.CV_32FC1)
    return (cv2.remap(rgb, map_x, map_y, cv2.INTER_LINEAR), cv2.remap(depth, map_x, map_y, cv2.INTER_NEAREST))


def _checked(rgb: np.ndarray, depth_m: np.ndarray, k: PinholeCamera, distortion: tuple[float, ...]):
    """(rgb, depth) of the camera ``k``, undistorted; UnusableMessage when the sizes do not fit or no depth is valid."""
    if rgb.shape[:2] != (k.height, k.width):
        raise UnusableMessage(
            f"colour image {rgb.shape[1]}x{rgb.shape[0]} does not match the calibration {k.width}x{k.height}"
        )
    if depth_m.shape != (k.height, k.width):
        raise UnusableMessage(
            f"depth image {depth_m.shape[1]}x{depth_m.shape[0]} does not match the colour camera "
            f"{k.width}x{k.height} (register depth to colour first)"
        )
    rgb, depth_m = _undistort(rgb, depth_m.astype(np.float32), k, distortion)
    if not (depth_m > 0).any():
        raise UnusableMessage("depth image has no valid pixel")
    return np.ascontiguousarray(rgb), depth_m


def _floor_extra(floor_fit: str, share: float, disagreement_m: float | None = None) -> dict:
    """The per-frame record of how the ground mask was made (``extra``)."""
    extra = {"floor_fit": floor_fit, "floor_share": round(float(share), 3)}
    if disagreement_m is not None:
        extra["floor_disagreement_m"] = round(float(disagreement_m), 4)
    return extra


def _frame(rgb, depth_m, camera, distortion, frame_id, scene_id, split, source, extra) -> Frame:
    """A frame whose height comes from the calibration (or a bag's mount): the floor fit is constrained by it, and
    the calibration's plane gives the mask where no floor fits."""
    rgb, depth_m = _checked(rgb, depth_m, camera.intrinsics, distortion)
    fit = fit_floor(depth_m, camera)
    mask = floor_mask(depth_m, camera, fit)
    extra = {
        "attitude_source": "calibration",
        "height_source": "calibration",
        **extra,
        **_floor_extra("ransac" if fit.fitted else "calibration", fit.inlier_share),
    }
    return Frame(frame_id, rgb, depth_m, mask, camera, scene_id=scene_id, split=split, source=source, extra=extra)


PREVIEW_H_MAX_M = 0.5
"""H_max of the column-minimum labels drawn on the import previews, metres."""


def _write_all(
    out,
    frames: Iterable[tuple[str, object]],
    report: ImportReport,
    name: str,
    progress: bool,
    preview_every: int = 0,
) -> None:
    """Write the usable frames, and a preview of every ``preview_every``-th written one (0: none); a recording
    with no usable frame is an error that names why each was skipped."""
    writer = None  # made at the first usable frame: a recording with none leaves no dataset behind
    for frame_id, item in tqdm(frames, desc="import", unit="frame", disable=not progress):
        if isinstance(item, Frame):
            writer = writer or DatasetWriter(out, name=name, description="imported recording")
            writer.write(item)
            if preview_every and report.written % preview_every == 0:
                from agninav.viz import import_preview

                import_preview(Path(out) / "previews" / f"{frame_id}.png", item, PREVIEW_H_MAX_M)
                report.previews += 1
            report.written += 1
            floor_fit = item.extra.get("floor_fit")
            report.without_floor += floor_fit == "calibration"
            report.floor_from_pose += floor_fit == "pose"
            report.floor_unknown += floor_fit == "none"
        else:
            report.skipped[str(item)] += 1
            log.info("skipped %s: %s", frame_id, item)
    if not report.written:
        reasons = "; ".join(f"{n} x {reason}" for reason, n in report.skipped.most_common()) or "no frames found"
        raise DatasetError(f"{name}: no frame could be imported ({reasons})")


# ---------------------------------------------------------------------------------------------------------
# Folders


def nearest_index(stamps: list[float], t: float) -> int | None:
    """Index of the timestamp in sorted ``stamps`` nearest to ``t`` (binary search), None when empty."""
    i = bisect.bisect_left(stamps, t)
    return min((j for j in (i - 1, i) if 0 <= j < len(stamps)), key=lambda j: abs(stamps[j] - t), default=None)


def _read_list(path: Path) -> list[tuple[float, str]]:
    """A TUM list file: ``timestamp filename`` per line, ``#`` comments."""
    entries = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        parts = line.split()
        try:
            entries.append((float(parts[0]), parts[1]))
        except (ValueError, IndexError):
            raise DatasetError(f"{path}:{number}: expected 'timestamp filename', got {line!r}") from None
    return entries


LAYOUTS = {
    "tum": "TUM (rgb.txt, depth.txt)",
    "pairs": "plain pairs (rgb/, depth/)",
    "7scenes": "7-Scenes (frame-*.color.png)",
    "scannet": "ScanNet export (color/, depth/, intrinsic/)",
    "nyu-raw": "NYU Depth V2 raw (r-*.ppm, d-*.pgm)",
}
"""The folder layouts ``import folder`` recognises, by key."""


def detect_layout(src: Path) -> str:
    """The layout key (:data:`LAYOUTS`) of a recording folder.

    Raises:
        DatasetError: a folder of none of the layouts, or of more than one (which frames were meant?).
    """
    tum = (src / "rgb.txt").is_file() and (src / "depth.txt").is_file()
    present = {
        "tum": tum,
        # TUM keeps its listed images in rgb/ and depth/: those folders are plain pairs only without lists.
        "pairs": not tum and (src / "rgb").is_dir() and (src / "depth").is_dir(),
        "7scenes": any(src.glob("frame-*.color.png")),
        "scannet": all((src / sub).is_dir() for sub in ("color", "depth", "intrinsic")),
        "nyu-raw": any(src.glob("r-*.ppm")) or any(src.glob("d-*.pgm")),
    }
    found = [key for key, here in present.items() if here]
    if len(found) > 1:
        raise DatasetError(
            f"{src}: mixes the layouts {[LAYOUTS[k] for k in found]}; import each from a folder of its own"
        )
    if not found:
        raise DatasetError(f"{src}: none of the known layouts: {'; '.join(LAYOUTS.values())}")
    return found[0]


class Pair(NamedTuple):
    """A colour image and its depth image in a folder (or the reason there is none)."""

    frame_id: str
    colour: Path | None
    depth: Path | None
    reason: str
    """Why the frame cannot be used; empty when it can."""
    stamp: float | None = None
    """The colour image's timestamp, seconds (TUM lists)."""


def folder_pairs(src: Path, sync_tolerance_s: float) -> Iterator[Pair]:
    """The colour-depth pairs of a TUM-style, plain-pairs or 7-Scenes folder.

    TUM style: ``rgb.txt`` and ``depth.txt`` list timestamped files, paired by the nearest timestamp.
    Plain pairs: ``rgb/<name>.png|jpg`` and ``depth/<name>.png`` with the same names.
    7-Scenes: ``frame-NNNNNN.color.png`` and ``frame-NNNNNN.depth.png`` side by side (a ``seq-XX`` folder).

    Raises:
        DatasetError: a folder of another layout, of none, or of more than one.
    """
    layout = detect_layout(src)
    if layout == "7scenes":
        for colour in sorted(src.glob("frame-*.color.png")):
            frame_id = colour.name.removesuffix(".color.png")
            depth = src / f"{frame_id}.depth.png"
            yield Pair(
                frame_id, colour, depth if depth.is_file() else None, "" if depth.is_file() else "no depth image"
            )
    elif layout == "tum":
        depths = _read_list(src / "depth.txt")
        stamps = [t for t, _ in depths]
        for t, name in _read_list(src / "rgb.txt"):
            near = nearest_index(stamps, t)
            frame_id = f"t{t:.6f}".replace(".", "_")
            if near is None or abs(stamps[near] - t) > sync_tolerance_s:
                yield Pair(frame_id, None, None, f"no depth image within {sync_tolerance_s} s", t)
            else:
                yield Pair(frame_id, src / name, src / depths[near][1], "", t)
    elif layout == "pairs":
        depth_files = {p.stem: p for p in (src / "depth").iterdir() if p.suffix.lower() == ".png"}
        for colour in sorted(p for p in (src / "rgb").iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg")):
            depth = depth_files.get(colour.stem)
            yield Pair(colour.stem, colour, depth, "" if depth else "no depth image with the same name")
    else:
        raise DatasetError(f"{src}: a {LAYOUTS[layout]} folder has no colour-depth pair list")


def _read_pair(colour: Path, depth: Path) -> tuple[np.ndarray, np.ndarray]:
    """(RGB uint8, raw 16-bit depth) of a colour and a depth PNG; UnusableMessage when either is unreadable."""
    rgb = cv2.imread(str(colour), cv2.IMREAD_COLOR)
    raw = cv2.imread(str(depth), cv2.IMREAD_UNCHANGED)
    if rgb is None:
        raise UnusableMessage(f"unreadable colour image ({colour.suffix})")
    if raw is None or raw.ndim != 2 or raw.dtype != np.uint16:
        raise UnusableMessage("depth is not a readable 16-bit single-channel PNG")
    return cv2.cvtColor(rgb, cv2.COLOR_BGR2RGB), raw


TUM_CAMERAS = {
    # The colour cameras' published calibrations (fr3: the factory one), 640 x 480, checked against stored copies
    # of TUM's table: fr1 517.306408 516.469215 318.643040 255.313989 (luigifreda/pyslam settings/TUM1.yaml, as
    # quoted in the corpus, and other copies), fr2 520.908620 521.007327 325.141442 249.701764 and fr3 535.4 539.2
    # 320.1 247.6 (copies whose repository the index does not name). The plumb-bob distortion of fr1 and fr2 is not
    # applied: TUM's depth is registered to the colour image as it was recorded (docs/import.md).
    "fr1": PinholeCamera(width=640, height=480, fx=517.306408, fy=516.469215, cx=318.643040, cy=255.313989),
    "fr2": PinholeCamera(width=640, height=480, fx=520.908620, fy=521.007327, cx=325.141442, cy=249.701764),
    "fr3": PinholeCamera(width=640, height=480, fx=535.4, fy=539.2, cx=320.1, cy=247.6),
}
"""TUM RGB-D colour intrinsics per Kinect (``--camera fr1|fr2|fr3``)."""
TUM_DEPTH_SCALE = 5000.0
"""TUM RGB-D depth PNG units per metre."""
UNKNOWN_HEIGHT_M = 1.0
"""z_cam written for a frame whose height is unknown (``height_source: none``): a placeholder, never used for labels
(:func:`agninav.data.format.depth_for_labels`)."""


@dataclass(frozen=True)
class _Source:
    """One frame of a recording before its images are read: how to read them and what is known about it."""

    frame_id: str
    load: Callable[[], tuple[np.ndarray, np.ndarray]]
    """() -> (RGB uint8, depth float32 metres) in the grid of ``intrinsics``; raises UnusableMessage."""
    intrinsics: PinholeCamera
    pose: np.ndarray | None = None
    """T_world_optical (4, 4), metres; may be non-finite (tracking lost)."""
    attitude: tuple[float, float] | None = None
    """(pitch, roll) in radians from an accelerometer."""
    extra: dict = field(default_factory=dict)
    pose_file: str = ""
    """Where the pose comes from, for the skip reason of a lost one (``groundtruth.txt``, ``pose/N.txt``)."""


def _camera(intrinsics: PinholeCamera, z_cam: float, x_cam: float, pitch: float, roll: float) -> CalibratedCamera:
    """The frame's calibration; an attitude this project cannot represent (|pitch| or |roll| >= 90 deg: a camera
    upside down, or an up axis that is not the world's) makes the frame unusable instead of stopping the import."""
    try:
        return CalibratedCamera(intrinsics, CameraMount(z_cam, x_cam, pitch, roll))
    except ConfigError:
        raise UnusableMessage(
            "attitude beyond +-90 deg of pitch or roll (camera upside down, or the wrong up axis?)"
        ) from None


def _posed_frames(
    sources: Callable[[], Iterator[_Source | tuple[str, str]]],
    up_name: str,
    tolerance_m: float,
    x_cam: float,
    distortion: tuple[float, ...],
    report: ImportReport,
    meta: tuple[str, str, str],
    progress: bool = False,
) -> Iterator[tuple[str, object]]:
    """Frames of a recording with poses: attitude from each pose, height from the floor level (module docstring
    of :mod:`agninav.data.poses`).

    Two passes over the recording: the first fits the floor (constrained by each pose's gravity, height unknown)
    and keeps only the fit's numbers; the second reads the images again and writes each frame with
    z_cam = elevation - floor level.
    """
    up = up_vector(up_name)
    fits: dict[str, tuple[np.ndarray, float, float]] = {}
    estimates: dict[str, float] = {}
    for item in tqdm(sources(), desc="floor fits", unit="frame", disable=not progress):
        if not isinstance(item, _Source) or item.pose is None or not pose_is_finite(item.pose):
            continue
        try:
            _, depth = _checked(*item.load(), item.intrinsics, distortion)
            pitch, roll = attitude_from_rotation(item.pose[:3, :3], up)
            probe = _camera(item.intrinsics, UNKNOWN_HEIGHT_M, x_cam, pitch, roll)
        except UnusableMessage:
            continue  # counted in the second pass
        fit = fit_floor(depth, probe, known_height=False)
        if fit.fitted:
            fits[item.frame_id] = (fit.normal, fit.offset, fit.inlier_share)
            estimates[item.frame_id] = float(up @ item.pose[:3, 3]) - fit.offset
    level = floor_level(estimates, tolerance_m)
    if level is None:
        report.floor_level_note = (
            f"no frame shows a floor perpendicular to the up axis {up_name}: camera heights unknown, every frame "
            "floor_fit none (is the world's up axis another one? --up-axis)"
        )
    else:
        report.fits_rejected = len(level.rejected)
        log.info(
            "floor level %.3f m from %d frames (%d rejected)", level.level, len(level.accepted), len(level.rejected)
        )

    def build(item: _Source):
        if item.pose is None or not pose_is_finite(item.pose):
            raise UnusableMessage(f"non-finite pose in {item.pose_file} (tracking lost)")
        rgb, depth = _checked(*item.load(), item.intrinsics, distortion)
        pitch, roll = attitude_from_rotation(item.pose[:3, :3], up)
        fitted = fits.get(item.frame_id)
        extra = {**item.extra, "attitude_source": "pose"}
        if level is None:
            camera = _camera(item.intrinsics, UNKNOWN_HEIGHT_M, x_cam, pitch, roll)
            extra |= {"height_source": "none", **_floor_extra("none", 0.0)}
            return rgb, depth, np.zeros(depth.shape, bool), camera, extra
        z_cam = float(up @ item.pose[:3, 3]) - level.level
        if z_cam <= 0:
            raise UnusableMessage("camera not above the recording's floor level (is the up axis right?)")
        camera = _camera(item.intrinsics, z_cam, x_cam, pitch, roll)
        share, disagreement = (fitted[2], fitted[1] - z_cam) if fitted else (0.0, None)
        if fitted and item.frame_id in level.accepted:
            plane = FloorFit(fitted[0], fitted[1], fitted[2], True)
            extra |= {"height_source": "pose", **_floor_extra("ransac", share, disagreement)}
        else:
            # No fit, or an outlier (a table top): the floor is where the level puts it.
            plane = FloorFit(*nominal_floor(camera), share, False)
            extra |= {"height_source": "pose", **_floor_extra("pose", share, disagreement)}
        return rgb, depth, floor_mask(depth, camera, plane), camera, extra

    yield from _source_frames(sources(), build, meta)


def _source_frames(
    sources: Iterable[_Source | tuple[str, str]], build: Callable, meta: tuple[str, str, str]
) -> Iterator[tuple[str, object]]:
    """(frame id, Frame) of each source made by ``build(source) -> (rgb, depth, ground mask, camera, extra)``;
    (frame id, reason) for a source ``build`` refuses (UnusableMessage) and for each reason item passed in."""
    scene_id, split, source = meta
    for item in sources:
        if not isinstance(item, _Source):
            yield item
            continue
        try:
            rgb, depth, mask, camera, extra = build(item)
        except UnusableMessage as exc:
            yield item.frame_id, str(exc)
            continue
        frame = Frame(
            item.frame_id, rgb, depth, mask, camera, scene_id=scene_id, split=split, source=source, extra=extra
        )
        yield item.frame_id, frame


def _accelerometer_frames(
    sources: Iterable[_Source | tuple[str, str]],
    fallback: CameraMount | None,
    x_cam: float,
    distortion: tuple[float, ...],
    meta: tuple[str, str, str],
) -> Iterator[tuple[str, object]]:
    """Frames whose attitude comes from an accelerometer and whose height is unknown in advance: the floor is the
    lowest large plane perpendicular to gravity and the camera's height is the fit's. A frame without such a plane
    takes the calibration's plane when a calibration gives a height (``fallback``), else has no floor."""

    def build(item: _Source):
        rgb, depth = _checked(*item.load(), item.intrinsics, distortion)
        pitch, roll = item.attitude
        probe = _camera(item.intrinsics, UNKNOWN_HEIGHT_M, x_cam, pitch, roll)
        fit = fit_floor(depth, probe, known_height=False)
        extra = {**item.extra, "attitude_source": "imu"}
        if fit.fitted:
            camera = _camera(item.intrinsics, fit.offset, x_cam, pitch, roll)
            extra |= {"height_source": "floor", **_floor_extra("ransac", fit.inlier_share)}
            return rgb, depth, floor_mask(depth, camera, fit), camera, extra
        if fallback is not None:
            camera = _camera(item.intrinsics, fallback.z_cam, x_cam, pitch, roll)
            mask = floor_mask(depth, camera, FloorFit(*nominal_floor(camera), fit.inlier_share, False))
            extra |= {"height_source": "calibration", **_floor_extra("calibration", fit.inlier_share)}
            return rgb, depth, mask, camera, extra
        extra |= {"height_source": "none", **_floor_extra("none", fit.inlier_share)}
        return rgb, depth, np.zeros(depth.shape, bool), probe, extra

    return _source_frames(sources, build, meta)


# --- ScanNet (SensReader export) -------------------------------------------------------------------------


def _intrinsic_matrix(path: Path) -> np.ndarray:
    """The 3 x 3 K of a SensReader intrinsics file (a 4 x 4 matrix)."""
    if not path.is_file():
        raise DatasetError(
            f"{path}: missing (a ScanNet export has intrinsic/intrinsic_color.txt and intrinsic_depth.txt)"
        )
    k = read_matrix(path)
    if not np.isfinite(k).all():
        raise DatasetError(f"{path}: non-finite intrinsics {k[:3, :3].tolist()}")
    return k[:3, :3]


def _scannet_sources(src: Path, invalid: tuple[int, ...], max_depth_m: float) -> tuple[PinholeCamera, Callable]:
    """The depth camera's intrinsics and the frame sources of a ScanNet export.

    Colour (``color/N.jpg``, 1296 x 968 in ScanNet) is resampled into the depth camera's pixel grid
    (``depth/N.png``, 640 x 480 millimetres), treating the two cameras as co-located:
    colour pixel = K_colour K_depth^-1 depth pixel.
    """
    k_colour = _intrinsic_matrix(src / "intrinsic" / "intrinsic_color.txt")
    k_depth = _intrinsic_matrix(src / "intrinsic" / "intrinsic_depth.txt")
    numbered = sorted((p for p in (src / "color").glob("*.jpg") if p.stem.isdigit()), key=lambda p: int(p.stem))
    if not numbered:
        raise DatasetError(f"{src / 'color'}: no N.jpg colour images")
    first_depth = next(
        (src / "depth" / f"{p.stem}.png" for p in numbered if (src / "depth" / f"{p.stem}.png").is_file()), None
    )
    if first_depth is None:
        raise DatasetError(f"{src / 'depth'}: no N.png depth image for any colour image")
    first = cv2.imread(str(first_depth), cv2.IMREAD_UNCHANGED)
    if first is None:
        raise DatasetError(f"{first_depth}: not a readable PNG")
    intrinsics = PinholeCamera.from_matrix(k_depth, int(first.shape[1]), int(first.shape[0]))
    # depth pixel -> colour pixel: cv2 samples the colour image there (WARP_INVERSE_MAP).
    depth_to_colour = k_colour @ np.linalg.inv(k_depth)

    def to_depth_grid(rgb: np.ndarray) -> np.ndarray:
        # Bilinear sampling of a twice larger image aliases: shrink it by area first to about the depth camera's
        # focal length, then warp what is left (a near-unit scale and the principal points' offset).
        h, w = rgb.shape[:2]
        scale = min(1.0, k_depth[0, 0] / k_colour[0, 0]), min(1.0, k_depth[1, 1] / k_colour[1, 1])
        size = (max(1, round(w * scale[0])), max(1, round(h * scale[1])))
        a, b = size[0] / w, size[1] / h  # pixel centres: u' = a (u + 0.5) - 0.5
        shrink = np.array([[a, 0.0, 0.5 * a - 0.5], [0.0, b, 0.5 * b - 0.5], [0.0, 0.0, 1.0]])
        small = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA) if size != (w, h) else rgb
        return cv2.warpPerspective(
            small,
            shrink @ depth_to_colour,
            (intrinsics.width, intrinsics.height),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        )

    def load(colour: Path, depth: Path):
        rgb, raw = _read_pair(colour, depth)
        if raw.shape != (intrinsics.height, intrinsics.width):
            raise UnusableMessage(
                f"depth image {raw.shape[1]}x{raw.shape[0]} does not match the recording's "
                f"{intrinsics.width}x{intrinsics.height}"
            )
        return to_depth_grid(rgb), raw_depth_to_metres(raw, 1000.0, invalid, max_depth_m)

    def sources():
        for colour in numbered:
            depth, pose_path = src / "depth" / f"{colour.stem}.png", src / "pose" / f"{colour.stem}.txt"
            if not depth.is_file():
                yield colour.stem, "no depth image with the same number"
            elif not pose_path.is_file():
                yield colour.stem, "no pose file with the same number"
            else:
                pose = read_matrix(pose_path)
                extra = {"colour": colour.name, "depth": depth.name}
                load_frame = lambda c=colour, d=depth: load(c, d)  # noqa: E731
                yield _Source(colour.stem, load_frame, intrinsics, pose=pose, extra=extra, pose_file="pose/N.txt")

    return intrinsics, sources


# --- NYU Depth V2 raw scene folders ----------------------------------------------------------------------

# The NYU toolbox's Kinect constants, as they stand in the copies of its camera_params.m and
# depth_world2rgb_world.m stored in the code corpus (the index names no repository for them; every copy agrees):
# intrinsics fx_rgb ... cy_d, depthParam1 = 351.3, depthParam2 = 1092.5, maxDepth = 10, and the depth-to-colour
# extrinsics. Depth from the raw 11-bit disparity: depth = 351.3 / (1092.5 - raw) (depth_rel2depth_abs.m).
NYU_DEPTH_PARAMS = (351.3, 1092.5)
NYU_MAX_DEPTH_M = 10.0
NYU_COLOUR = PinholeCamera(
    width=640,
    height=480,
    fx=5.1885790117450188e02,
    fy=5.1946961112127485e02,
    cx=3.2558244941119034e02,
    cy=2.5373616633400465e02,
)
NYU_DEPTH = PinholeCamera(
    width=640,
    height=480,
    fx=5.8262448167737955e02,
    fy=5.8269103270988637e02,
    cx=3.1304475870804731e02,
    cy=2.3844389626620386e02,
)
# camera_params.m: R = inv(R') of the negated literal reshaped column-major, t_x, t_z, t_y below; and
# depth_world2rgb_world.m: p_rgb = R p_depth + [t_x; t_z; t_y]. That R is the negative of a rotation: the toolbox's
# projection x/z, y/z is blind to the sign of the whole point, so the same pixels come from the proper rotation
# inv(literal as rows) and the negated translation, which is what is kept here (z stays positive). It puts the
# depth camera 2.5 cm to the colour camera's left, as on the Kinect.
_NYU_R_LITERAL = (
    9.9997798940829263e-01, 5.0518419386157446e-03, 4.3011152014118693e-03,
    -5.0359919480810989e-03, 9.9998051861143999e-01, -3.6879781309514218e-03,
    -4.3196624923060242e-03, 3.6662365748484798e-03, 9.9998394948385538e-01,
)  # fmt: skip
NYU_DEPTH_TO_COLOUR_ROTATION = np.linalg.inv(np.array(_NYU_R_LITERAL).reshape(3, 3))
"""Rotation taking depth-camera optical coordinates to colour-camera optical coordinates (0.43 deg from identity)."""
NYU_DEPTH_TO_COLOUR_TRANSLATION = -np.array([2.5031875059141302e-02, -2.9342312935846411e-04, 6.6238747008330102e-04])
"""The depth camera's optical centre in the colour camera's optical frame, metres (t_x, t_z, t_y negated)."""
NYU_ACCEL_TOLERANCE_S = 0.5
"""Largest time between a colour image and the accelerometer sample that gives its attitude, seconds."""
_NYU_NAME = re.compile(r"^([rda])-(\d+(?:\.\d+)?)-(\d+)\.(ppm|pgm|dump)$")


def nyu_raw_depth_to_metres(raw: np.ndarray) -> np.ndarray:
    """Kinect v1 raw disparity (NYU ``d-*.pgm``) -> (H, W) float32 metres, 0 = no measurement (the sensor's 2047,
    anything at or beyond 10 m or behind the camera)."""
    a, b = NYU_DEPTH_PARAMS
    with np.errstate(divide="ignore"):
        depth = a / (b - raw.astype(np.float64))
    depth[~np.isfinite(depth) | (depth <= 0) | (depth >= NYU_MAX_DEPTH_M)] = 0.0
    return depth.astype(np.float32)


def read_nyu_pgm(path: Path) -> np.ndarray:
    """A raw NYU depth frame: a binary PGM (P5) of 16-bit values stored least significant byte first.

    The PGM standard says most significant byte first, but NYU's files are not: the toolbox swaps the bytes of
    what MATLAB's imread returns (``swapbytes(depth)`` before ``depth_rel2depth_abs``), and so do C++ readers of
    the set after cv::imread. Raises UnusableMessage for a file that is not such a PGM.
    """
    data = path.read_bytes()
    fields, pos = [], 0
    while len(fields) < 4 and pos < len(data):  # magic, width, height, maxval; '#' comments allowed
        while pos < len(data) and data[pos : pos + 1].isspace():
            pos += 1
        if data[pos : pos + 1] == b"#":
            pos = data.find(b"\n", pos) + 1 or len(data)
            continue
        end = pos
        while end < len(data) and not data[end : end + 1].isspace():
            end += 1
        fields.append(data[pos:end])
        pos = end
    try:
        if fields[0] != b"P5":
            raise ValueError
        width, height, maxval = (int(f) for f in fields[1:])
    except (ValueError, IndexError):
        raise UnusableMessage(f"{path.name}: not a binary PGM (P5) depth image") from None
    pixels = data[pos + 1 :]
    if maxval < 256 or len(pixels) < 2 * width * height:
        raise UnusableMessage(f"{path.name}: not a {width}x{height} 16-bit PGM ({len(pixels)} bytes of pixels)")
    return np.frombuffer(pixels[: 2 * width * height], dtype="<u2").reshape(height, width)


def read_nyu_accelerometer(path: Path) -> np.ndarray:
    """An NYU ``a-*.dump``: four float64 (x, y, z, tilt) as the toolbox's get_accel_data returns them; the first
    three are the accelerometer's specific force, m/s^2. Raises UnusableMessage for another size."""
    data = path.read_bytes()
    if len(data) != 32:
        raise UnusableMessage(f"{path.name}: accelerometer dump of {len(data)} bytes, expected 4 float64 (32)")
    values = np.frombuffer(data, dtype="<f8")
    if not np.isfinite(values[:3]).all() or not np.linalg.norm(values[:3]) > 0:
        raise UnusableMessage("non-finite or zero accelerometer sample")
    return values


def accelerometer_attitude(specific_force_optical: np.ndarray) -> tuple[float, float]:
    """Pitch and roll (radians, REP-103) from an accelerometer at rest: its specific force points up, so in the
    optical frame it is the up vector u of :func:`agninav.data.poses.attitude_from_rotation`."""
    return attitude_from_rotation(np.eye(3), specific_force_optical)


def register_depth(
    depth_m: np.ndarray, depth_camera: PinholeCamera, colour_camera: PinholeCamera, rotation=None, translation=None
) -> np.ndarray:
    """Depth of one camera re-projected into another camera's pixel grid (z-buffer: the nearest point wins).

    Args:
        depth_m: (H_d, W_d) float32 z-depth of the depth camera, metres, 0 = none.
        depth_camera, colour_camera: intrinsics of both.
        rotation, translation: depth-to-colour transform (3, 3) and (3,) metres; default identity (co-located).

    Returns:
        (H_c, W_c) float32 z-depth in the colour camera's optical frame, 0 where no point lands.
    """
    v, u = np.nonzero(depth_m > 0)
    points = backproject(u, v, depth_m[v, u], depth_camera)
    if rotation is not None:
        points = points @ np.asarray(rotation, dtype=np.float64).T
    if translation is not None:
        points = points + np.asarray(translation, dtype=np.float64)
    z = points[:, 2]
    ahead = z > 0
    points, z = points[ahead], z[ahead]
    uc = np.rint(colour_camera.fx * points[:, 0] / z + colour_camera.cx).astype(np.int64)
    vc = np.rint(colour_camera.fy * points[:, 1] / z + colour_camera.cy).astype(np.int64)
    inside = (uc >= 0) & (uc < colour_camera.width) & (vc >= 0) & (vc < colour_camera.height)
    out = np.full((colour_camera.height, colour_camera.width), np.inf)
    np.minimum.at(out, (vc[inside], uc[inside]), z[inside])
    return np.where(np.isfinite(out), out, 0.0).astype(np.float32)


def _nyu_sources(src: Path, sync_tolerance_s: float) -> Iterator[_Source | tuple[str, str]]:
    """Frames of an NYU raw scene folder: each colour image with the depth image and accelerometer sample nearest
    in time (the times are in the file names)."""
    files: dict[str, list[tuple[float, Path]]] = {"r": [], "d": [], "a": []}
    for p in src.iterdir():
        match = _NYU_NAME.match(p.name)
        if match:
            files[match.group(1)].append((float(match.group(2)), p))
    for entries in files.values():
        entries.sort()
    depth_t = [t for t, _ in files["d"]]
    accel_t = [t for t, _ in files["a"]]

    def load(colour: Path, depth: Path):
        bgr = cv2.imread(str(colour), cv2.IMREAD_COLOR)
        if bgr is None:
            raise UnusableMessage(f"unreadable colour image ({colour.suffix})")
        raw = read_nyu_pgm(depth)
        if raw.shape != (NYU_DEPTH.height, NYU_DEPTH.width):
            raise UnusableMessage(
                f"depth image {raw.shape[1]}x{raw.shape[0]} is not the Kinect's {NYU_DEPTH.width}x{NYU_DEPTH.height}"
            )
        depth_m = register_depth(
            nyu_raw_depth_to_metres(raw),
            NYU_DEPTH,
            NYU_COLOUR,
            NYU_DEPTH_TO_COLOUR_ROTATION,
            NYU_DEPTH_TO_COLOUR_TRANSLATION,
        )
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), depth_m

    for t, colour in files["r"]:
        frame_id = colour.stem
        d, a = nearest_index(depth_t, t), nearest_index(accel_t, t)
        if d is None or abs(depth_t[d] - t) > sync_tolerance_s:
            yield frame_id, f"no depth image within {sync_tolerance_s} s"
            continue
        if a is None or abs(accel_t[a] - t) > NYU_ACCEL_TOLERANCE_S:
            yield frame_id, f"no accelerometer sample within {NYU_ACCEL_TOLERANCE_S} s"
            continue
        try:
            attitude = accelerometer_attitude(read_nyu_accelerometer(files["a"][a][1])[:3])
        except UnusableMessage as exc:
            yield frame_id, str(exc)
            continue
        depth = files["d"][d][1]
        extra = {"colour": colour.name, "depth": depth.name, "depth_dt": depth_t[d] - t, "accel": files["a"][a][1].name}
        yield _Source(frame_id, lambda c=colour, p=depth: load(c, p), NYU_COLOUR, attitude=attitude, extra=extra)


# --- The one entry point ---------------------------------------------------------------------------------


def _needs_calibration(src: Path, what: str) -> DatasetError:
    return DatasetError(f"{src}: {what}: give --calibration YAML (docs/import.md)")


def import_folder(
    src: str | os.PathLike,
    out: str | os.PathLike,
    calibration: str | os.PathLike | None = None,
    *,
    camera: str | None = None,
    up_axis: str = "+z",
    scene_id: str = "",
    split: str = "train",
    sync_tolerance_s: float = 0.02,
    pose_tolerance_s: float = 0.02,
    floor_tolerance_m: float = 0.05,
    preview_every: int = 0,
    progress: bool = True,
) -> ImportReport:
    """Import a recording folder of any layout in :data:`LAYOUTS` (docs/import.md has one section per layout).

    Args:
        src: the recording folder.
        out: the dataset folder to write.
        calibration: calibration YAML (:class:`RecordingCalibration`); required where the folder has no
            intrinsics or no height source (plain pairs, 7-Scenes, TUM without ``groundtruth.txt``).
        camera: TUM only: ``fr1``, ``fr2`` or ``fr3``, the Kinect's published colour intrinsics.
        up_axis: the up axis of the poses' world frame (``+z`` for TUM and ScanNet).
        sync_tolerance_s: largest colour-depth time difference, seconds.
        pose_tolerance_s: largest colour-pose time difference (TUM groundtruth), seconds.
        floor_tolerance_m: floor fits farther than this from the recording's floor level are outliers, metres.
        preview_every: a picture in ``OUT/previews/`` of every N-th written frame (0: none).

    Raises:
        DatasetError: an unknown or mixed layout, a missing calibration where one is needed (naming what it
            must give), a malformed list or pose file (naming file and line), or no usable frame.
        ConfigError: an invalid calibration, camera name or up axis.
    """
    src = Path(src)
    layout = detect_layout(src)
    calib = load_yaml(RecordingCalibration, calibration) if calibration is not None else None
    up_vector(up_axis)  # an unknown axis is reported before anything is read
    if camera is not None and layout != "tum":
        raise ConfigError(f"--camera {camera}: only for TUM RGB-D folders; {src} is a {LAYOUTS[layout]} folder")
    if camera is not None and camera not in TUM_CAMERAS:
        raise ConfigError(f"--camera {camera!r}: choose one of {sorted(TUM_CAMERAS)}")
    if camera is not None and calib is not None:
        raise ConfigError("give --camera or --calibration, not both: both would set the intrinsics")
    scene_id = scene_id or src.name
    meta = (scene_id, split, f"folder:{src.name}")
    report = ImportReport()
    x_cam = calib.mount.x_cam if calib else 0.0
    invalid = calib.invalid_depth if calib else INVALID_RAW_DEPTH
    max_depth_m = calib.max_depth_m if calib else MAX_DEPTH_M
    has_poses = layout == "scannet" or (layout == "tum" and (src / "groundtruth.txt").is_file())
    if layout == "scannet":
        intrinsics, sources = _scannet_sources(src, invalid, max_depth_m)
        _check_folder_intrinsics(calib, intrinsics, src)
        frames = _posed_frames(sources, up_axis, floor_tolerance_m, x_cam, (), report, meta, progress)
    elif layout == "nyu-raw":
        _check_folder_intrinsics(calib, NYU_COLOUR, src)
        sources = _nyu_sources(src, sync_tolerance_s)
        frames = _accelerometer_frames(sources, calib.mount if calib else None, x_cam, (), meta)
    elif has_poses:
        if calib is None and camera is None:
            raise DatasetError(
                f"{src}: a TUM folder needs the colour camera's intrinsics: give --camera fr1|fr2|fr3 or --calibration"
            )
        intrinsics = calib.intrinsics if calib else TUM_CAMERAS[camera]
        per_metre = calib.depth_scale if calib else TUM_DEPTH_SCALE
        distortion = calib.distortion if calib else ()
        stamps, poses = read_tum_trajectory(src / "groundtruth.txt")

        def sources():
            for pair in folder_pairs(src, sync_tolerance_s):
                if pair.reason:
                    yield pair.frame_id, pair.reason
                    continue
                pose = pose_at(stamps, poses, pair.stamp, pose_tolerance_s)
                if pose is None:
                    yield pair.frame_id, f"no pose within {pose_tolerance_s} s"
                    continue

                def load(c=pair.colour, d=pair.depth):
                    rgb, raw = _read_pair(c, d)
                    return rgb, raw_depth_to_metres(raw, per_metre, invalid, max_depth_m)

                extra = {"colour": pair.colour.name, "depth": pair.depth.name, "stamp": pair.stamp}
                yield _Source(pair.frame_id, load, intrinsics, pose=pose, extra=extra, pose_file="groundtruth.txt")

        frames = _posed_frames(sources, up_axis, floor_tolerance_m, x_cam, distortion, report, meta, progress)
    else:
        if calib is None:
            what = (
                "no camera height source (no groundtruth.txt)"
                if layout == "tum"
                else "no intrinsics and no camera height"
            )
            raise _needs_calibration(src, f"a {LAYOUTS[layout]} folder has {what}")
        frames = _calibrated_frames(src, calib, sync_tolerance_s, meta)
    _write_all(out, frames, report, src.name, progress, preview_every)
    return report


def _check_folder_intrinsics(calib: RecordingCalibration | None, intrinsics: PinholeCamera, src: Path) -> None:
    """A calibration given for a folder that has its own intrinsics must not contradict them."""
    if calib is not None and calib.intrinsics != intrinsics:
        raise ConfigError(
            f"the calibration's intrinsics {to_dict(calib.intrinsics)} differ from those of {src} "
            f"{to_dict(intrinsics)}: leave them to the folder (the calibration gives x_cam, depth limits)"
        )


def _calibrated_frames(
    src: Path, calib: RecordingCalibration, sync_tolerance_s: float, meta: tuple[str, str, str]
) -> Iterator[tuple[str, object]]:
    """Frames of a folder whose intrinsics, height and attitude all come from the calibration."""
    camera = CalibratedCamera(calib.intrinsics, calib.mount)
    scene_id, split, source = meta
    for pair in folder_pairs(src, sync_tolerance_s):
        if pair.reason:
            yield pair.frame_id, pair.reason
            continue
        try:
            rgb, raw = _read_pair(pair.colour, pair.depth)
            depth = raw_depth_to_metres(raw, calib.depth_scale, calib.invalid_depth, calib.max_depth_m)
            extra = {"colour": pair.colour.name, "depth": pair.depth.name}
            yield (
                pair.frame_id,
                _frame(rgb, depth, camera, calib.distortion, pair.frame_id, scene_id, split, source, extra),
            )
        except UnusableMessage as exc:
            yield pair.frame_id, str(exc)


# ---------------------------------------------------------------------------------------------------------
# NYU Depth V2, labelled set (one MATLAB v7.3 file, i.e. HDF5)


def _matlab_string(f, ref) -> str:
    return "".join(chr(c) for c in np.asarray(f[ref]).ravel())


def import_nyu(
    mat: str | os.PathLike,
    out: str | os.PathLike,
    calibration: str | os.PathLike,
    *,
    scene_id: str = "",
    split: str = "train",
    progress: bool = True,
) -> ImportReport:
    """Import NYU Depth V2's labelled set (``nyu_depth_v2_labeled.mat``) with a calibration YAML.

    Colour from ``images``; depth from ``rawDepths`` (the sensor's, 0 = missing) where the file has it, else
    ``depths`` (in-painted: every pixel filled, so "no measurement" never appears); both are registered to
    the colour camera. Each frame's scene id is its entry of ``scenes`` (e.g. ``kitchen_0028``), so that the
    splits can be made per scene, unless ``scene_id`` gives one for every frame. MATLAB stores arrays
    column-major: h5py sees images as (N, 3, W, H).

    Raises:
        DatasetError: a file that is not such an HDF5 file, or lacks ``images`` / ``depths``.
    """
    try:
        import h5py
    except ImportError:
        raise DatasetError("import nyu needs h5py: pip install 'agninav[nyu]'") from None
    mat = Path(mat)
    calib = load_yaml(RecordingCalibration, calibration)
    camera = CalibratedCamera(calib.intrinsics, calib.mount)
    try:
        f = h5py.File(mat, "r")
    except OSError as exc:
        raise DatasetError(f"{mat}: not a MATLAB v7.3 (HDF5) file ({exc})") from None
    with f:
        key = "rawDepths" if "rawDepths" in f else "depths"
        missing = [k for k in ("images", key) if k not in f]
        if missing:
            raise DatasetError(f"{mat}: no {missing} dataset; it has {sorted(f.keys())}")
        images, depths = f["images"], f[key]
        scenes = f.get("scenes")

        def frames():
            for i in range(images.shape[0]):
                frame_id = f"nyu_{i:04d}"
                rgb = np.ascontiguousarray(np.asarray(images[i]).transpose(2, 1, 0))
                depth = np.asarray(depths[i], dtype=np.float32).T
                scene = scene_id or (_matlab_string(f, scenes[0][i]) if scenes is not None else mat.stem)
                try:
                    yield (
                        frame_id,
                        _frame(
                            rgb,
                            raw_depth_to_metres(depth, 1.0, max_depth_m=calib.max_depth_m),
                            camera,
                            calib.distortion,
                            frame_id,
                            scene,
                            split,
                            f"nyu:{mat.name}",
                            {"index": i, "depth": key},
                        ),
                    )
                except UnusableMessage as exc:
                    yield frame_id, str(exc)

        report = ImportReport()
        _write_all(out, frames(), report, mat.stem, progress)
    return report


# ---------------------------------------------------------------------------------------------------------
# Bags

COLOUR_ENCODINGS = {
    "rgb8": None,
    "bgr8": cv2.COLOR_BGR2RGB,
    "rgba8": cv2.COLOR_RGBA2RGB,
    "bgra8": cv2.COLOR_BGRA2RGB,
    "mono8": cv2.COLOR_GRAY2RGB,
}
DEPTH_ENCODINGS = {"16UC1": (np.uint16, 1000.0), "mono16": (np.uint16, 1000.0), "32FC1": (np.float32, 1.0)}


def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def decode_colour(msg, msgtype: str) -> np.ndarray:
    """sensor_msgs Image or CompressedImage -> (H, W, 3) uint8 RGB."""
    if msgtype.endswith("CompressedImage"):
        image = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_COLOR)
        if image is None:
            raise UnusableMessage(f"undecodable compressed colour image (format {msg.format!r})")
        return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    if msg.encoding not in COLOUR_ENCODINGS:
        raise UnusableMessage(f"unsupported colour encoding {msg.encoding!r} (use one of {sorted(COLOUR_ENCODINGS)})")
    channels = {"mono8": 1, "rgba8": 4, "bgra8": 4}.get(msg.encoding, 3)
    data = np.frombuffer(bytes(msg.data), np.uint8)
    if len(data) != msg.step * msg.height or msg.step < msg.width * channels:
        raise UnusableMessage(
            f"colour image data of {len(data)} bytes does not fit {msg.width}x{msg.height} {msg.encoding}"
        )
    image = data.reshape(msg.height, msg.step)[:, : msg.width * channels].reshape(msg.height, msg.width, channels)
    if channels == 1:
        image = image[..., 0]
    code = COLOUR_ENCODINGS[msg.encoding]
    return np.ascontiguousarray(image) if code is None else cv2.cvtColor(image, code)


def decode_depth(msg) -> np.ndarray:
    """sensor_msgs Image with 16UC1 (mm) or 32FC1 (m) depth -> (H, W) float32 metres, 0 where there is no
    measurement (:func:`raw_depth_to_metres` with the default invalid values and range)."""
    if msg.encoding not in DEPTH_ENCODINGS:
        raise UnusableMessage(f"unsupported depth encoding {msg.encoding!r} (use 16UC1 millimetres or 32FC1 metres)")
    dtype, per_metre = DEPTH_ENCODINGS[msg.encoding]
    dtype = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    data = np.frombuffer(bytes(msg.data), np.uint8)
    if len(data) != msg.step * msg.height:
        raise UnusableMessage(
            f"depth image data of {len(data)} bytes does not fit {msg.width}x{msg.height} {msg.encoding}"
        )
    rows = data.reshape(msg.height, msg.step)[:, : msg.width * dtype.itemsize]
    return raw_depth_to_metres(rows.copy().view(dtype).reshape(msg.height, msg.width), per_metre)


def quaternion_roll_pitch(q) -> tuple[float, float]:
    """REP-103 roll and pitch of a quaternion (x, y, z, w)."""
    x, y, z, w = q.x, q.y, q.z, q.w
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    return roll, pitch


def import_bag(
    bag: str | os.PathLike,
    out: str | os.PathLike,
    *,
    rgb_topic: str,
    depth_topic: str,
    info_topic: str,
    mount: CameraMount,
    imu_topic: str | None = None,
    scene_id: str = "",
    split: str = "train",
    sync_tolerance_s: float = 0.02,
    progress: bool = True,
) -> ImportReport:
    """Import a rosbag2 (MCAP or sqlite3) with colour, depth, CameraInfo and optionally Imu topics.

    Args:
        mount: camera height, forward offset and nominal attitude; with ``imu_topic`` each frame's pitch and
            roll become the nominal ones plus the IMU's (the IMU is taken to be level when the robot is).

    Raises:
        DatasetError: an unreadable bag, a missing topic (the message lists the bag's topics), or no
            CameraInfo message.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    bag = Path(bag)
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    try:
        reader = AnyReader([bag], default_typestore=typestore)
        reader.open()
    except Exception as exc:  # rosbags raises several types for unreadable bags
        raise DatasetError(f"{bag}: cannot read bag ({exc})") from None
    try:
        topics = {c.topic: c for c in reader.connections}
        wanted = [t for t in (rgb_topic, depth_topic, info_topic, imu_topic) if t]
        missing = [t for t in wanted if t not in topics]
        if missing:
            raise DatasetError(f"{bag}: no topic(s) {missing}; the bag has {sorted(topics)}")
        if depth_topic == rgb_topic:
            raise DatasetError(f"{bag}: the depth topic is the colour topic {rgb_topic}; give the depth Image topic")
        info = next((reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages([topics[info_topic]])), None)
        if info is None:
            raise DatasetError(f"{bag}: no CameraInfo message on {info_topic}")
        intrinsics = PinholeCamera.from_matrix(np.reshape(info.k, (3, 3)), int(info.width), int(info.height))
        distortion = (
            tuple(float(c) for c in info.d) if info.distortion_model in ("plumb_bob", "rational_polynomial") else ()
        )
        imu = []
        if imu_topic:
            for c, _, raw in reader.messages([topics[imu_topic]]):
                msg = reader.deserialize(raw, c.msgtype)
                imu.append((_stamp(msg), quaternion_roll_pitch(msg.orientation)))
        imu.sort(key=lambda sample: sample[0])  # header stamps need not follow bag order
        imu_stamps, imu_rp = [t for t, _ in imu], [rp for _, rp in imu]
        frames = _bag_frames(
            reader,
            topics[rgb_topic],
            topics[depth_topic],
            intrinsics,
            distortion,
            mount,
            imu_stamps,
            imu_rp,
            sync_tolerance_s,
            scene_id or bag.stem,
            split,
            f"bag:{bag.name}",
        )
        report = ImportReport()
        _write_all(out, frames, report, bag.stem, progress)
        return report
    finally:
        reader.close()


def _bag_frames(
    reader, rgb_conn, depth_conn, intrinsics, distortion, mount, imu_stamps, imu_rp, tol, scene_id, split, source
) -> Iterator[tuple[str, object]]:
    """Pair colour and depth messages streaming (both arrive in time order) and build frames."""
    pending: deque = deque()  # colour (stamp, msg, msgtype) waiting for depth
    depths: deque = deque()  # recent depth (stamp, msg)

    def resolve(stamp, msg, msgtype):
        frame_id = f"t{stamp:.6f}".replace(".", "_")
        best = min(depths, key=lambda d: abs(d[0] - stamp), default=None)
        if best is None or abs(best[0] - stamp) > tol:
            return frame_id, f"no depth image within {tol} s"
        try:
            cam_mount = mount
            if imu_stamps:
                roll, pitch = imu_rp[nearest_index(imu_stamps, stamp)]
                if not (math.isfinite(roll) and math.isfinite(pitch)):
                    raise UnusableMessage("non-finite IMU orientation")
                cam_mount = CameraMount(mount.z_cam, mount.x_cam, mount.pitch + pitch, mount.roll + roll)
            rgb = decode_colour(msg, msgtype)
            depth = decode_depth(best[1])
            return frame_id, _frame(
                rgb,
                depth,
                CalibratedCamera(intrinsics, cam_mount),
                distortion,
                frame_id,
                scene_id,
                split,
                source,
                {
                    "stamp": stamp,
                    "depth_dt": best[0] - stamp,
                    "attitude_source": "imu" if imu_stamps else "calibration",
                },
            )
        except UnusableMessage as exc:
            return frame_id, str(exc)

    for conn, _, raw in reader.messages([rgb_conn, depth_conn]):
        msg = reader.deserialize(raw, conn.msgtype)
        stamp = _stamp(msg)
        if conn.id == depth_conn.id:
            depths.append((stamp, msg))
            while pending and pending[0][0] + tol < stamp:
                yield resolve(*pending.popleft())
            while len(depths) > 1 and pending and depths[1][0] < pending[0][0] - tol:
                depths.popleft()
            while len(depths) > 64:
                depths.popleft()
        else:
            pending.append((stamp, msg, conn.msgtype))
    while pending:
        yield resolve(*pending.popleft())
