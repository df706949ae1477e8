"""``agninav ros bag IN --out OUT``: perception on a recorded rosbag2, written back as a new MCAP bag.

The input (MCAP or sqlite3, read with ``rosbags``) holds a camera topic (sensor_msgs Image or
CompressedImage), optionally CameraInfo (else the robot profile's intrinsics) and, for robots whose profile
rectifies with the IMU, an Imu topic (the nearest sample's roll and pitch level each image). The output is a
rosbag2 in the storage and metadata version of the chosen ROS 2 distribution (:data:`BAG_FORMATS`) with every
input message copied unchanged, plus ``/scan`` (sensor_msgs/LaserScan in ``base_link``, stamped like its
image) and, optionally, ``/agninav/debug_image`` (the boundary drawn on the network input). Messages that
cannot be used (an unsupported encoding, a size that does not match CameraInfo, a non-finite IMU) are logged
and counted, and processing goes on with the next one. A damaged bag or a topic of the wrong type is one
:class:`~agninav.errors.DatasetError` line. The output appears complete or not at all.
"""

from __future__ import annotations

import bisect
import logging
import math
import os
import shutil
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from agninav.config import CalibratedCamera, PinholeCamera, RobotProfile
from agninav.data.importers import UnusableMessage, decode_colour, quaternion_roll_pitch
from agninav.errors import ConfigError, DatasetError, InputError
from agninav.output import check_output_path
from agninav.ros.messages import debug_image, image_message, laser_scan_message, typestore

log = logging.getLogger(__name__)

SCAN_TOPIC = "/scan"
DEBUG_TOPIC = "/agninav/debug_image"

BAG_FORMATS: dict[str, tuple[str, int]] = {
    "humble": ("sqlite3", 8),
    "iron": ("mcap", 8),
    "jazzy": ("mcap", 9),
    "kilted": ("mcap", 9),
    "rolling": ("mcap", 9),
}
"""ROS 2 distribution -> (storage plugin, rosbag2 metadata version) written for it. Humble's default storage is
sqlite3 (MCAP there needs the extra ros-humble-rosbag2-storage-mcap); MCAP is the default from rosbag2 0.19
(Iron) on. Version 9 (rosbag2 0.25, Jazzy) writes ``offered_qos_profiles`` as a YAML list where earlier
decoders read a string, so Humble and Iron get version 8, the oldest ``rosbags`` writes. docs/ros.md says what
of this was verified."""
DEFAULT_DISTRO = "humble"


@dataclass
class BagReport:
    """What a bag run did."""

    scans: int = 0
    copied: int = 0
    skipped: Counter = field(default_factory=Counter)
    not_copied: dict[str, str] = field(default_factory=dict)
    """Input topics left out (topic -> type): the bag holds no definition of their type."""
    storage_file: str = ""
    """The written bag's storage file (``OUT.db3`` or ``OUT.mcap``), relative to the bag folder."""

    def summary(self) -> str:
        lines = [f"wrote {self.scans} scans; copied {self.copied} input messages"]
        lines += [
            f"not copied: {topic} ({kind}: no definition of the type in the bag)"
            for topic, kind in self.not_copied.items()
        ]
        return "\n".join(lines + [f"skipped {n} images: {reason}" for reason, n in self.skipped.most_common()])


def _stamp_ns(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def process_bag(
    bag: str | os.PathLike,
    out: str | os.PathLike,
    *,
    robot: RobotProfile,
    predictor,
    image_topic: str,
    info_topic: str = "",
    imu_topic: str = "",
    debug: bool = True,
    progress: bool = True,
    overwrite: bool = False,
    distro: str = DEFAULT_DISTRO,
) -> BagReport:
    """Run ``predictor`` (an :class:`agninav.perception.predict.I2SPredictor`) on every image of ``bag``.

    The new bag is written beside ``out`` and renamed into place only when complete, in the storage and
    metadata version that ROS 2 ``distro`` reads (:data:`BAG_FORMATS`).

    Raises:
        ConfigError: an unknown ``distro``.
        DatasetError: an unreadable or damaged bag, a named topic it does not have (the message lists its
            topics) or of the wrong type.
        OutputError: ``out`` is the input, or exists and ``overwrite`` is not given.
        InputError: no image gave a scan (the message gives the reasons the images were skipped for).
    """
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin, Writer

    bag, out = Path(bag), Path(out)
    if distro not in BAG_FORMATS:
        raise ConfigError(f"--distro {distro!r}: expected one of {', '.join(BAG_FORMATS)}")
    storage, version = BAG_FORMATS[distro]
    check_output_path(out, folder=True, overwrite=overwrite, inputs=[bag])
    ts = typestore()
    try:
        reader = AnyReader([bag], default_typestore=ts)
        reader.open()
    except MemoryError:  # a damaged length field in the MCAP summary makes rosbags allocate without bound
        raise DatasetError(
            f"{bag}: cannot open the bag (MemoryError: a length field larger than memory): {_files(bag)} damaged?"
        ) from None
    except Exception as exc:  # rosbags raises several types for unreadable bags
        raise DatasetError(f"{bag}: cannot open the bag ({_describe(exc)}): {_files(bag)} damaged?") from None
    # The bag is written as STAGING/OUT, so that its file is named OUT.db3 / OUT.mcap, and renamed into place when
    # complete.
    staging = out.with_name(f".{out.name}.partial")
    shutil.rmtree(staging, ignore_errors=True)
    report = BagReport()
    try:
        topics = {c.topic: c for c in reader.connections}
        missing = [t for t in (image_topic, info_topic, imu_topic) if t and t not in topics]
        if missing:
            raise DatasetError(f"{bag}: no topic(s) {missing}; the bag has {sorted(topics)}")
        for option, topic, types in (
            ("--image-topic", image_topic, ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")),
            ("--info-topic", info_topic, ("sensor_msgs/msg/CameraInfo",)),
            ("--imu-topic", imu_topic, ("sensor_msgs/msg/Imu",)),
        ):
            if topic and topics[topic].msgtype not in types:
                raise DatasetError(f"{bag}: {option} {topic} carries {topics[topic].msgtype}, not {' or '.join(types)}")
        intrinsics = robot.camera.intrinsics
        if info_topic:
            infos = _intact(reader.messages([topics[info_topic]]), bag)
            info = next((reader.deserialize(r, c.msgtype) for c, _, r in infos), None)
            if info is None:
                raise DatasetError(f"{bag}: no CameraInfo message on {info_topic}")
            intrinsics = PinholeCamera.from_matrix(np.reshape(info.k, (3, 3)), int(info.width), int(info.height))
        attitudes: list[tuple[int, tuple[float, float]]] = []
        if imu_topic:
            for c, _, raw in _intact(reader.messages([topics[imu_topic]]), bag):
                msg = reader.deserialize(raw, c.msgtype)
                attitudes.append((_stamp_ns(msg), quaternion_roll_pitch(msg.orientation)))
            attitudes.sort(key=lambda a: a[0])
        imu_stamps = [a[0] for a in attitudes]
        camera = CalibratedCamera(intrinsics, robot.camera.mount)
        h_max = robot.embodiment.h_max
        staging.mkdir(parents=True)
        plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
        with Writer(staging / out.name, version=version, storage_plugin=plugin) as writer:
            copies = {}
            for c in reader.connections:
                qos = getattr(c.ext, "offered_qos_profiles", ())  # e.g. a latched /tf_static replays as latched
                if c.msgtype in ts.types:
                    copies[c.id] = writer.add_connection(c.topic, c.msgtype, typestore=ts, offered_qos_profiles=qos)
                elif c.msgdef.data and c.digest:  # a type of its own, defined in the bag
                    copies[c.id] = writer.add_connection(
                        c.topic, c.msgtype, msgdef=c.msgdef.data, rihs01=c.digest, offered_qos_profiles=qos
                    )
                else:  # no definition to write it with (an sqlite3 bag recorded without definitions)
                    report.not_copied[c.topic] = c.msgtype
                    log.warning(
                        "%s: %s (%s) not copied: the bag holds no definition of its type", bag, c.topic, c.msgtype
                    )
            scan_conn = writer.add_connection(SCAN_TOPIC, "sensor_msgs/msg/LaserScan", typestore=ts)
            debug_conn = writer.add_connection(DEBUG_TOPIC, "sensor_msgs/msg/Image", typestore=ts) if debug else None
            total = sum(c.msgcount for c in reader.connections)
            messages = _intact(reader.messages(), bag)
            for conn, timestamp, raw in tqdm(messages, total=total, desc="bag", disable=not progress):
                if conn.id in copies:
                    writer.write(copies[conn.id], timestamp, raw)
                    report.copied += 1
                if conn.topic != image_topic:
                    continue
                try:
                    msg = reader.deserialize(raw, conn.msgtype)
                except Exception as exc:  # a damaged message: rosbags raises several types
                    report.skipped[f"undecodable message ({_reason(exc)})"] += 1
                    continue
                try:
                    rgb = decode_colour(msg, conn.msgtype)
                    if rgb.ndim != 3:
                        raise UnusableMessage("a single-channel image; AgniNav needs colour")
                    intrinsics.check_image(rgb.shape[:2], f"image on {image_topic}")
                    attitude = None
                    if imu_topic and robot.rectify_with_imu:
                        if not imu_stamps:
                            raise UnusableMessage(f"no Imu message on {imu_topic}")
                        i = min(bisect.bisect_left(imu_stamps, _stamp_ns(msg)), len(imu_stamps) - 1)
                        roll, pitch = attitudes[i][1]
                        if not (math.isfinite(roll) and math.isfinite(pitch)):
                            raise UnusableMessage("non-finite IMU orientation")
                        attitude = (robot.camera.mount.pitch + pitch, robot.camera.mount.roll + roll)
                    pred = predictor.predict(rgb, h_max, camera, attitude=attitude)
                except (UnusableMessage, InputError) as exc:  # counted and skipped; the next image is processed
                    report.skipped[str(exc)] += 1
                    log.warning("%s: skipped the image at %d ns: %s", bag, timestamp, exc)
                    continue
                stamp = _stamp_ns(msg)
                scan_msg = laser_scan_message(ts, pred.laser_scan, stamp)
                writer.write(scan_conn, timestamp, ts.serialize_cdr(scan_msg, "sensor_msgs/msg/LaserScan"))
                report.scans += 1
                if debug_conn is not None:
                    drawn = debug_image(rgb, camera, pred, predictor.config, attitude)
                    picture = image_message(ts, drawn, stamp, "camera_optical")
                    writer.write(debug_conn, timestamp, ts.serialize_cdr(picture, "sensor_msgs/msg/Image"))
        if not report.scans:
            reasons = "; ".join(f"{n} x {reason}" for reason, n in report.skipped.most_common()) or "none on the topic"
            hint = "" if info_topic else " (no --info-topic: the profile's intrinsics were used; give the CameraInfo)"
            raise InputError(f"{bag}: no image on {image_topic} gave a scan, so nothing was written: {reasons}{hint}")
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    finally:
        reader.close()
    (written,) = (p.name for p in (staging / out.name).iterdir() if p.name != "metadata.yaml")
    report.storage_file = written
    shutil.rmtree(out, ignore_errors=True)  # there only with overwrite
    (staging / out.name).replace(out)
    staging.rmdir()
    return report


def _reason(exc: Exception) -> str:
    return str(exc) or type(exc).__name__


def _describe(exc: Exception) -> str:
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def _files(bag: Path, metadata: bool = True) -> str:
    """The files of a bag that can be damaged, for an error message: its storage files (and metadata.yaml)."""
    if not bag.is_dir():
        return bag.name
    suffixes = (".mcap", ".db3", ".yaml") if metadata else (".mcap", ".db3")
    names = sorted(p.name for p in bag.iterdir() if p.suffix in suffixes)
    return " or ".join(names) if names else "its files"


def _intact(messages: Iterator, bag: Path) -> Iterator:
    """``messages`` with a damaged record (rosbags raises several types) turned into one DatasetError."""
    it = iter(messages)
    while True:
        try:
            item = next(it)
        except StopIteration:
            return
        except Exception as exc:
            files = _files(bag, metadata=False)
            raise DatasetError(f"{bag}: damaged bag, stopped reading {files} ({_describe(exc)})") from None
        yield item
