"""Import real RGB-D recordings into the dataset format: image folders and rosbag2 / MCAP bags.

Both importers pair colour and depth by timestamp (within ``sync_tolerance_s``), undistort with the
calibration's plumb-bob coefficients (OpenCV), derive the traversability mask from a constrained floor-plane
fit (:mod:`agninav.data.floor`), and write through :class:`~agninav.data.format.DatasetWriter`. Depth must
be registered to the colour camera. Frames that cannot be used are skipped and counted by reason.

Bags are read with the ``rosbags`` package (no ROS installation needed): sensor_msgs Image (rgb8, bgr8,
rgba8, bgra8, mono8 colour; 16UC1 millimetre or 32FC1 metre depth), CompressedImage colour (JPEG/PNG),
CameraInfo, and optionally Imu for the per-frame pitch and roll.
"""

from __future__ import annotations

import bisect
import logging
import math
import os
from collections import Counter, deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from agninav.config import CalibratedCamera, CameraMount, PinholeCamera, load_yaml
from agninav.data.floor import fit_floor, floor_mask
from agninav.data.format import DatasetWriter, Frame
from agninav.errors import ConfigError, DatasetError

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
    """Written frames on which no floor plane met the calibration's height and attitude (``floor_fit: nominal``:
    their ground mask is the calibration's plane)."""

    def summary(self) -> str:
        """One line per outcome."""
        lines = [f"imported {self.written} frames"]
        if self.without_floor:
            lines.append(
                f"{self.without_floor} of them show no floor that fits the calibration: ground mask from its "
                "nominal plane (floor_fit: nominal)"
            )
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


def _frame(rgb, depth_m, camera, distortion, frame_id, scene_id, split, source, extra) -> Frame:
    k = camera.intrinsics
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
    fit = fit_floor(depth_m, camera)
    mask = floor_mask(depth_m, camera, fit)
    extra = {**extra, "floor_fit": "ransac" if fit.fitted else "nominal", "floor_share": round(fit.inlier_share, 3)}
    return Frame(
        frame_id,
        np.ascontiguousarray(rgb),
        depth_m,
        mask,
        camera,
        scene_id=scene_id,
        split=split,
        source=source,
        extra=extra,
    )


def _write_all(out, frames: Iterable[tuple[str, object]], report: ImportReport, name: str, progress: bool) -> None:
    """Write the usable frames; a recording with none is an error that names why each was skipped."""
    writer = None  # made at the first usable frame: a recording with none leaves no dataset behind
    for frame_id, item in tqdm(frames, desc="import", unit="frame", disable=not progress):
        if isinstance(item, Frame):
            writer = writer or DatasetWriter(out, name=name, description="imported recording")
            writer.write(item)
            report.written += 1
            report.without_floor += item.extra.get("floor_fit") == "nominal"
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


def folder_pairs(src: Path, sync_tolerance_s: float) -> Iterator[tuple[str, Path | None, Path | None, str]]:
    """(frame id, colour path, depth path, skip reason) of a TUM-style or plain-pairs folder.

    TUM style: ``rgb.txt`` and ``depth.txt`` list timestamped files, paired by the nearest timestamp.
    Plain pairs: ``rgb/<name>.png|jpg`` and ``depth/<name>.png`` with the same names.
    7-Scenes: ``frame-NNNNNN.color.png`` and ``frame-NNNNNN.depth.png`` side by side (a ``seq-XX`` folder).

    Raises:
        DatasetError: a folder of none of these layouts, or of more than one (which pairs were meant?).
    """
    tum = (src / "rgb.txt").is_file() and (src / "depth.txt").is_file()
    layouts = [
        name
        for name, present in (
            ("TUM (rgb.txt, depth.txt)", tum),
            # TUM keeps its listed images in rgb/ and depth/: those folders are plain pairs only without lists.
            ("plain pairs (rgb/, depth/)", not tum and (src / "rgb").is_dir() and (src / "depth").is_dir()),
            ("7-Scenes (frame-*.color.png)", any(src.glob("frame-*.color.png"))),
        )
        if present
    ]
    if len(layouts) > 1:
        raise DatasetError(f"{src}: mixes the layouts {layouts}; import each from a folder of its own")
    if layouts and layouts[0].startswith("7-Scenes"):
        for colour in sorted(src.glob("frame-*.color.png")):
            frame_id = colour.name.removesuffix(".color.png")
            depth = src / f"{frame_id}.depth.png"
            yield frame_id, colour, depth if depth.is_file() else None, "" if depth.is_file() else "no depth image"
        return
    if (src / "rgb.txt").is_file() and (src / "depth.txt").is_file():
        depths = _read_list(src / "depth.txt")
        stamps = [t for t, _ in depths]
        for t, name in _read_list(src / "rgb.txt"):
            near = nearest_index(stamps, t)
            frame_id = f"t{t:.6f}".replace(".", "_")
            if near is None or abs(stamps[near] - t) > sync_tolerance_s:
                yield frame_id, None, None, f"no depth image within {sync_tolerance_s} s"
            else:
                yield frame_id, src / name, src / depths[near][1], ""
        return
    if (src / "rgb").is_dir() and (src / "depth").is_dir():
        depth_files = {p.stem: p for p in (src / "depth").iterdir() if p.suffix.lower() == ".png"}
        for colour in sorted(p for p in (src / "rgb").iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg")):
            depth = depth_files.get(colour.stem)
            yield colour.stem, colour, depth, "" if depth else "no depth image with the same name"
        return
    raise DatasetError(
        f"{src}: neither a TUM-style folder (rgb.txt, depth.txt), plain pairs (rgb/, depth/) nor 7-Scenes "
        "(frame-NNNNNN.color.png, frame-NNNNNN.depth.png)"
    )


def import_folder(
    src: str | os.PathLike,
    out: str | os.PathLike,
    calibration: str | os.PathLike,
    *,
    scene_id: str = "",
    split: str = "train",
    sync_tolerance_s: float = 0.02,
    progress: bool = True,
) -> ImportReport:
    """Import a folder of colour and depth images with a calibration YAML (:class:`RecordingCalibration`)."""
    src = Path(src)
    calib = load_yaml(RecordingCalibration, calibration)
    camera = CalibratedCamera(calib.intrinsics, calib.mount)
    scene_id = scene_id or src.name

    def frames():
        for frame_id, colour, depth, reason in folder_pairs(src, sync_tolerance_s):
            if reason:
                yield frame_id, reason
                continue
            rgb = cv2.imread(str(colour), cv2.IMREAD_COLOR)
            raw = cv2.imread(str(depth), cv2.IMREAD_UNCHANGED)
            if rgb is None:
                yield frame_id, f"unreadable colour image ({colour.suffix})"
                continue
            if raw is None or raw.ndim != 2 or raw.dtype != np.uint16:
                yield frame_id, "depth is not a readable 16-bit single-channel PNG"
                continue
            try:
                yield (
                    frame_id,
                    _frame(
                        cv2.cvtColor(rgb, cv2.COLOR_BGR2RGB),
                        raw_depth_to_metres(raw, calib.depth_scale, calib.invalid_depth, calib.max_depth_m),
                        camera,
                        calib.distortion,
                        frame_id,
                        scene_id,
                        split,
                        f"folder:{src.name}",
                        {"colour": colour.name, "depth": depth.name},
                    ),
                )
            except UnusableMessage as exc:
                yield frame_id, str(exc)

    report = ImportReport()
    _write_all(out, frames(), report, src.name, progress)
    return report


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
                {"stamp": stamp, "depth_dt": best[0] - stamp},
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
