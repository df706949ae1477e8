"""``agninav ros node``: the I2S scan node, a drop-in for a planar LiDAR (paper: a ROS 2 node on /scan).

:class:`ScanNodeCore` is the node's logic, independent of the middleware: it takes sensor_msgs-shaped
Image / CompressedImage, CameraInfo, Imu and Odometry messages (any object with ROS 2's field names) and
returns the scans to publish. A multi-frame model (``config.history`` > 0) reads the odometry (nav_msgs/Odometry
on ``odom_topic``) at each image's stamp; without a reading within ``odom_tolerance_s`` of it, the answer is the
single-frame one. Two transports carry it:

- :class:`DdsTransport` (no ROS installation): CycloneDDS with ROS 2's DDS types (:mod:`agninav.ros.dds`),
  seen by a ROS 2 system that uses ``rmw_cyclonedds_cpp``;
- :func:`run_rclpy` when ``rclpy`` is importable (a ROS 2 installation).

Inputs use the sensor-data QoS (best effort, keep last 5); ``/scan`` is reliable, keep last 10. A watchdog
publishes all-NaN scans (REP-117: unknown; a planner stops) and logs when no usable image has been received
for ``watchdog_s``, or one arrives older than ``max_age_s``. The newest image wins: images that arrive while
the network runs are dropped and counted, never queued. A message that cannot be used (no CameraInfo yet, a
size that does not match it, an unsupported encoding, a non-finite IMU, an inference that fails), and the
invalid samples DDS delivers when a writer leaves (a camera driver restarting), are logged and counted, and
the node goes on with the next one. Every scan has one geometry and stamps never go back. Ctrl-C and
SIGTERM stop it cleanly; :meth:`ScanNodeCore.summary` says what it did.
"""

from __future__ import annotations

import logging
import math
import os
import signal
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import yaml

from agninav.config import CalibratedCamera, PinholeCamera, RobotProfile, from_dict
from agninav.data.importers import UnusableMessage, decode_colour, quaternion_roll_pitch
from agninav.errors import AgniNavError, ConfigError, InputError
from agninav.ros.messages import debug_image
from agninav.scan import LaserScan

log = logging.getLogger(__name__)

NODE_NAME = "agninav_scan"


@dataclass(frozen=True)
class NodeParams:
    """Parameters of the scan node (a ROS 2 parameter file: ``agninav_scan: {ros__parameters: {...}}``)."""

    image_topic: str = "/camera/image_raw"
    compressed: bool = False
    """Subscribe sensor_msgs/CompressedImage on ``image_topic`` instead of Image."""
    info_topic: str = "/camera/camera_info"
    """CameraInfo topic; empty = use the robot profile's intrinsics."""
    imu_topic: str = "/imu"
    """Imu topic, used when the profile rectifies with the IMU; empty = none."""
    odom_topic: str = "/odom"
    """nav_msgs/Odometry topic a multi-frame model reads (its pose, in the odometry frame); empty = none. Unused
    by single-frame models."""
    odom_tolerance_s: float = 0.1
    """Largest gap between an image's stamp and the nearest odometry reading that is still used for it."""
    scan_topic: str = "/scan"
    planner_scan_topic: str = ""
    """Also publish the 64-bin planner scan as a LaserScan here (empty = no)."""
    debug_image_topic: str = ""
    """Also publish the network input with the predicted boundary drawn on it (sensor_msgs/Image rgb8; empty = no)."""
    frame_id: str = "base_link"
    watchdog_s: float = 0.5
    """No image for this long: publish all-NaN scans (at ``watchdog_rate_hz``) and log."""
    watchdog_rate_hz: float = 10.0
    max_age_s: float = 0.5
    """An image stamped longer ago than this is stale: an all-NaN scan instead of a prediction."""

    def __post_init__(self) -> None:
        for name in ("watchdog_s", "max_age_s", "watchdog_rate_hz", "odom_tolerance_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"{name} = {value}: must be a positive number")
        if not self.scan_topic.startswith("/") or not self.image_topic.startswith("/"):
            raise ConfigError(f"topics must be absolute (start with /): {self.image_topic!r}, {self.scan_topic!r}")


def load_params(path: str | os.PathLike) -> NodeParams:
    """NodeParams from a ROS 2 parameter file (``agninav_scan:`` or ``/**:`` then ``ros__parameters:``).

    Raises:
        ConfigError: an unreadable file, no ``ros__parameters`` for this node, or an unknown / ill-typed field.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read the parameter file ({exc})") from None
    section = next((data[k] for k in (NODE_NAME, f"/{NODE_NAME}", "/**") if isinstance(data.get(k), dict)), None)
    if section is None or not isinstance(section.get("ros__parameters"), dict):
        raise ConfigError(f"{path}: expected `{NODE_NAME}: {{ros__parameters: {{...}}}}` (ROS 2 parameter layout)")
    return from_dict(NodeParams, section["ros__parameters"], f"{path}:{NODE_NAME}.ros__parameters")


def _stamp_ns(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


@dataclass(frozen=True)
class _Pending:
    """An accepted image waiting for inference."""

    rgb: np.ndarray
    stamp_ns: int
    camera: CalibratedCamera
    attitude: tuple[float, float] | None
    received_s: float
    odometry: tuple[float, float, float] | None = None


class ScanNodeCore:
    """The scan node without its middleware (see the module docstring).

    A transport hands it what has arrived since its last turn, in this order: :meth:`on_info`, :meth:`on_imu`,
    :meth:`on_odom`, :meth:`accept` (every image taken, newest last: the newest is kept, the others are dropped and
    counted), :meth:`tick` (the watchdog, on the receipt time of the newest usable image, so a slow inference does
    not look like a camera that stopped), then :meth:`infer`. Every scan it returns has the geometry of
    :meth:`~agninav.perception.predict.I2SPredictor.unknown_scan` for the camera, and stamps never go back.

    Args:
        params: node parameters.
        robot: the robot profile (H_max, camera mounting, whether to rectify with the IMU).
        predictor: an :class:`agninav.perception.predict.I2SPredictor`.
        clock: seconds since the epoch (the ROS clock in a real node).
    """

    def __init__(self, params: NodeParams, robot: RobotProfile, predictor, clock=time.time) -> None:
        self.params, self.robot, self.predictor, self.clock = params, robot, predictor, clock
        self.intrinsics: PinholeCamera | None = None if params.info_topic else robot.camera.intrinsics
        self.attitude: tuple[float, float] | None = None
        self.skipped: Counter = Counter()
        self.images_in = self.dropped = self.published = self.unknown_published = 0
        self.latency_ms: deque[float] = deque(maxlen=100_000)
        """Receipt to scan, per inferred image."""
        self.last_image = clock()
        """Receipt time of the newest usable image (the node's start before the first)."""
        self._pending: _Pending | None = None
        self._last_stamp_ns = -1
        self._blind = False
        self._last_watchdog = 0.0
        self._unknown: tuple[PinholeCamera, LaserScan] | None = None
        self._odometry: deque[tuple[int, tuple[float, float, float]]] = deque(maxlen=200)
        """(stamp_ns, (x, y, yaw)) of the latest odometry readings."""
        self.reads_odometry = bool(params.odom_topic) and predictor.config.history > 0

    def _skip(self, reason: str) -> None:
        if not self.skipped[reason]:
            log.warning("skipping a message: %s (logged once per reason; counted)", reason)
        self.skipped[reason] += 1

    def on_info(self, msg) -> None:
        try:
            k = PinholeCamera.from_matrix(
                np.reshape(np.asarray(msg.k, dtype=np.float64), (3, 3)), int(msg.width), int(msg.height)
            )
        except (ConfigError, InputError, ValueError) as exc:
            self._skip(f"unusable CameraInfo ({exc})")
            return
        if self.intrinsics is not None and k != self.intrinsics:
            log.warning(
                "CameraInfo gives %s (was %s): the scan's angles follow the new calibration", k, self.intrinsics
            )
        self.intrinsics = k

    def on_imu(self, msg) -> None:
        roll, pitch = quaternion_roll_pitch(msg.orientation)
        if not (math.isfinite(roll) and math.isfinite(pitch)):
            self._skip("non-finite IMU orientation")
            return
        m = self.robot.camera.mount
        self.attitude = (m.pitch + pitch, m.roll + roll)

    def on_odom(self, msg) -> None:
        """A nav_msgs/Odometry reading: the base's planar pose in the odometry frame at its stamp."""
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
        pose = (float(p.x), float(p.y), yaw)
        if not all(math.isfinite(v) for v in pose):
            self._skip("non-finite odometry")
            return
        stamp = _stamp_ns(msg)
        if self._odometry and stamp < self._odometry[-1][0]:
            self._odometry.clear()  # the odometry restarted (a new stamp base): earlier readings do not apply
        self._odometry.append((stamp, pose))

    def odometry_at(self, stamp_ns: int) -> tuple[float, float, float] | None:
        """The odometry reading nearest an image's stamp, if within ``odom_tolerance_s`` (None otherwise)."""
        if not self._odometry:
            return None
        stamp, pose = min(self._odometry, key=lambda r: abs(r[0] - stamp_ns))
        return pose if abs(stamp - stamp_ns) <= self.params.odom_tolerance_s * 1e9 else None

    def accept(self, msgs: Sequence, compressed: bool = False) -> list[tuple[str, LaserScan, int]]:
        """Take the images that arrived (oldest first): the newest waits for :meth:`infer`, the others (and
        an image still waiting) are dropped and counted. Returns an all-NaN scan for a stale image, else []."""
        if not msgs:
            return []
        now = self.clock()
        self.images_in += len(msgs)
        self.dropped += len(msgs) - 1 + (self._pending is not None)
        self._pending = None
        msg = msgs[-1]
        stamp = _stamp_ns(msg)
        if self.intrinsics is None:
            self._skip(f"no CameraInfo on {self.params.info_topic} yet")
            return []
        try:
            rgb = decode_colour(msg, "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image")
            if rgb.ndim != 3:
                raise UnusableMessage("a single-channel image; AgniNav needs colour")
            self.intrinsics.check_image(rgb.shape[:2], f"image on {self.params.image_topic}")
        except (UnusableMessage, InputError) as exc:
            self._skip(str(exc))
            return []
        self.last_image = now
        if self._blind:
            log.info("images are back on %s", self.params.image_topic)
            self._blind = False
        if now - stamp * 1e-9 > self.params.max_age_s:
            self._skip(f"stale image (older than max_age_s = {self.params.max_age_s} s): NaN scan")
            return self._unknown_out(stamp)
        camera = CalibratedCamera(self.intrinsics, self.robot.camera.mount)
        use_imu = self.robot.rectify_with_imu and self.params.imu_topic
        if use_imu and self.attitude is None:
            self._skip(f"no Imu on {self.params.imu_topic} yet (the profile rectifies with the IMU)")
            return []
        odometry = self.odometry_at(stamp) if self.reads_odometry else None
        self._pending = _Pending(rgb, stamp, camera, self.attitude if use_imu else None, now, odometry)
        return []

    def infer(self) -> list[tuple[str, LaserScan | np.ndarray, int]]:
        """The scans (and debug image) of the image waiting, if any: [(topic, payload, stamp_ns)]."""
        pending, self._pending = self._pending, None
        if pending is None:
            return []
        if pending.stamp_ns < self._last_stamp_ns:
            self._skip("an image older than the last scan published (stamps never go back)")
            return []
        try:
            pred = self.predictor.predict(
                pending.rgb,
                self.robot.embodiment.h_max,
                pending.camera,
                attitude=pending.attitude,
                odometry=pending.odometry,
            )
        except (AgniNavError, ValueError, RuntimeError) as exc:  # one bad frame must not stop the node
            self._skip(f"inference failed ({exc}): NaN scan")
            return self._unknown_out(pending.stamp_ns)
        self.latency_ms.append((self.clock() - pending.received_s) * 1e3)
        scan = replace(pred.laser_scan, frame_id=self.params.frame_id)
        out = [(self.params.scan_topic, scan, pending.stamp_ns)]
        if self.params.planner_scan_topic:
            p = pred.planner_scan
            planner = LaserScan(
                angle_min=p.angle_min,
                angle_max=p.angle_min + p.angle_increment * (len(p.ranges) - 1),
                angle_increment=p.angle_increment,
                range_min=p.range_min,
                range_max=p.range_max,
                ranges=p.ranges,
                blind_ranges=np.full(len(p.ranges), np.nan, np.float32),
                frame_id=self.params.frame_id,
            )
            out.append((self.params.planner_scan_topic, planner, pending.stamp_ns))
        if self.params.debug_image_topic:
            drawn = debug_image(pending.rgb, pending.camera, pred, self.predictor.config, pending.attitude)
            out.append((self.params.debug_image_topic, drawn, pending.stamp_ns))
        self.published += 1
        self._last_stamp_ns = pending.stamp_ns
        return out

    def on_image(self, msg, compressed: bool = False) -> list[tuple[str, LaserScan | np.ndarray, int]]:
        """One image, accepted and inferred at once (a transport that takes one image per turn)."""
        return self.accept([msg], compressed) + self.infer()

    def unknown_scan(self) -> LaserScan:
        """The all-NaN scan of the current camera (the profile's until a CameraInfo arrives)."""
        k = self.intrinsics or self.robot.camera.intrinsics
        if self._unknown is None or self._unknown[0] != k:
            scan = self.predictor.unknown_scan(CalibratedCamera(k, self.robot.camera.mount))
            self._unknown = (k, replace(scan, frame_id=self.params.frame_id))
        return self._unknown[1]

    def _unknown_out(self, stamp_ns: int) -> list[tuple[str, LaserScan, int]]:
        stamp_ns = max(stamp_ns, self._last_stamp_ns + 1)
        self._last_stamp_ns = stamp_ns
        self.unknown_published += 1
        return [(self.params.scan_topic, self.unknown_scan(), stamp_ns)]

    def tick(self) -> list[tuple[str, LaserScan, int]]:
        """The watchdog, called often: all-NaN scans while no usable image has arrived for ``watchdog_s``."""
        now = self.clock()
        if now - self.last_image <= self.params.watchdog_s:
            return []
        if not self._blind:
            log.warning(
                "no image on %s for %.2f s: publishing NaN scans", self.params.image_topic, now - self.last_image
            )
            self._blind = True
        if now - self._last_watchdog < 1.0 / self.params.watchdog_rate_hz:
            return []
        self._last_watchdog = now
        return self._unknown_out(int(now * 1e9))

    def summary(self) -> str:
        """What the node did: images in, scans out, frames dropped and skipped, latency median / p99."""
        latency = np.asarray(self.latency_ms)
        timing = (
            f"latency receipt to scan median {np.median(latency):.0f} ms, p99 {np.percentile(latency, 99):.0f} ms"
            if latency.size
            else "no inference"
        )
        skipped = sum(self.skipped.values())
        reasons = f" {dict(self.skipped)}" if skipped else ""
        return (
            f"images in {self.images_in}, scans out {self.published} (+ {self.unknown_published} all-NaN), "
            f"frames dropped {self.dropped}, skipped {skipped}{reasons}; {timing}"
        )


def _dds_scan(scan: LaserScan, stamp_ns: int):
    from agninav.ros import dds

    fields = {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in scan.message_fields().items()}
    return dds.LaserScan(header=dds.make_header(stamp_ns, scan.frame_id), **fields)


def _dds_image(rgb: np.ndarray, stamp_ns: int):
    from agninav.ros import dds

    h, w, _ = rgb.shape
    return dds.Image(dds.make_header(stamp_ns, "camera_optical"), h, w, "rgb8", 0, w * 3, rgb.ravel().tolist())


class DdsTransport:
    """The node on CycloneDDS with ROS 2's DDS names (no ROS installation needed)."""

    def __init__(self, core: ScanNodeCore, domain_id: int = 0) -> None:
        from cyclonedds.core import Policy, Qos
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic
        from cyclonedds.util import duration

        from agninav.ros import dds

        p = core.params
        self.core = core
        self.participant = DomainParticipant(domain_id)
        sensor = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5), Policy.Durability.Volatile)
        wait = duration(milliseconds=100)
        reliable = Qos(
            Policy.Reliability.Reliable(max_blocking_time=wait), Policy.History.KeepLast(10), Policy.Durability.Volatile
        )
        image_type = dds.CompressedImage if p.compressed else dds.Image
        topic = lambda name, kind: Topic(self.participant, dds.topic_name(name), kind)  # noqa: E731
        self.image_reader = DataReader(self.participant, topic(p.image_topic, image_type), qos=sensor)
        self.info_reader = (
            DataReader(self.participant, topic(p.info_topic, dds.CameraInfo), qos=sensor) if p.info_topic else None
        )
        self.imu_reader = DataReader(self.participant, topic(p.imu_topic, dds.Imu), qos=sensor) if p.imu_topic else None
        self.odom_reader = (
            DataReader(self.participant, topic(p.odom_topic, dds.Odometry), qos=sensor) if core.reads_odometry else None
        )
        self.writers = {
            name: DataWriter(self.participant, topic(name, dds.LaserScan), qos=reliable)
            for name in (p.scan_topic, p.planner_scan_topic)
            if name
        }
        if p.debug_image_topic:
            self.writers[p.debug_image_topic] = DataWriter(
                self.participant, topic(p.debug_image_topic, dds.Image), qos=sensor
            )

    def spin_once(self) -> None:
        """Handle what has arrived, the watchdog, then the newest image (older ones are dropped, not queued)."""
        core = self.core
        readers = ((self.info_reader, core.on_info), (self.imu_reader, core.on_imu), (self.odom_reader, core.on_odom))
        for reader, handler in readers:
            if reader is not None:
                for msg in _valid(reader.take(N=50)):
                    handler(msg)
        outputs = core.accept(_valid(self.image_reader.take(N=100)), compressed=core.params.compressed)
        outputs += core.tick()
        self._publish(outputs)
        self._publish(core.infer())

    def _publish(self, outputs) -> None:
        for name, payload, stamp in outputs:
            self.writers[name].write(
                _dds_scan(payload, stamp) if isinstance(payload, LaserScan) else _dds_image(payload, stamp)
            )

    def spin(self, duration_s: float = math.inf, period_s: float = 0.005, banner: str = "") -> None:
        """Run for ``duration_s`` seconds (forever by default); Ctrl-C or SIGTERM end it cleanly, after the
        step in progress. ``banner`` is logged once the signals are taken over (the node is ready)."""

        def step() -> None:
            self.spin_once()
            time.sleep(period_s)

        _spin(step, duration_s, banner=banner)


def _valid(samples: list) -> list:
    """The samples with data: when a writer leaves (a camera driver restarts), DDS also delivers invalid samples
    that carry only the instance state."""
    from cyclonedds.internal import InvalidSample

    return [s for s in samples if not isinstance(s, InvalidSample)]


def _spin(step: Callable[[], None], duration_s: float, banner: str = "", ok: Callable[[], bool] = lambda: True) -> None:
    """Call ``step`` until ``duration_s`` has passed, ``ok()`` is false, or SIGINT / SIGTERM arrive (both
    transports' loop). A signal sets a flag (:func:`_stop_requested`): the step in progress finishes, then the
    loop ends and the caller prints the summary. ``banner`` is logged once the signals are taken over."""
    end = time.monotonic() + duration_s
    with _stop_requested() as stop:
        if banner:
            log.info(banner)
        while time.monotonic() < end and not stop.is_set() and ok():
            step()
        if stop.is_set():
            log.info("stopping on request")


@contextmanager
def _stop_requested() -> Iterator[threading.Event]:
    """An event that SIGINT (Ctrl-C) and SIGTERM set while the block runs (main thread only). A flag, not an
    exception: a KeyboardInterrupt that lands in a finaliser is ignored by Python, and the node would go on."""
    stop = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = {signum: signal.signal(signum, lambda *_: stop.set()) for signum in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def rclpy_available() -> bool:
    try:
        import rclpy  # noqa: F401
    except ImportError:
        return False
    return True


def run_rclpy(core: ScanNodeCore, duration_s: float = math.inf) -> None:
    """The node as an rclpy node (a ROS 2 installation): the same core, ROS 2's own QoS profiles.

    rclpy installs no signal handlers of its own (``SignalHandlerOptions.NO``): Ctrl-C and SIGTERM set the
    same stop flag as on the DDS transport, so the step in progress finishes and the caller prints the summary.
    """
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import CameraInfo, CompressedImage, Image, Imu
    from sensor_msgs.msg import LaserScan as RosLaserScan

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(NODE_NAME)
    core.clock = lambda: node.get_clock().now().nanoseconds * 1e-9
    core.last_image = core.clock()  # the watchdog counts from the node's start on the ROS clock (sim time too)
    p = core.params
    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    publishers = {
        name: node.create_publisher(RosLaserScan, name, reliable)
        for name in (p.scan_topic, p.planner_scan_topic)
        if name
    }

    if p.debug_image_topic:
        publishers[p.debug_image_topic] = node.create_publisher(Image, p.debug_image_topic, qos_profile_sensor_data)

    def publish(outputs) -> None:
        for name, scan, stamp in outputs:
            if not isinstance(scan, LaserScan):  # the debug image
                image = Image()
                image.header.stamp.sec, image.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
                image.header.frame_id = "camera_optical"
                image.height, image.width = scan.shape[:2]
                image.encoding, image.step, image.data = "rgb8", scan.shape[1] * 3, scan.tobytes()
                publishers[name].publish(image)
                continue
            msg = RosLaserScan()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            msg.header.frame_id = scan.frame_id
            for field, value in scan.message_fields().items():
                setattr(msg, field, value.tolist() if isinstance(value, np.ndarray) else value)
            publishers[name].publish(msg)

    kind = CompressedImage if p.compressed else Image
    # Callbacks only accept (cheap); the loop infers the newest image between them: frames never queue.
    node.create_subscription(
        kind, p.image_topic, lambda m: publish(core.accept([m], p.compressed)), qos_profile_sensor_data
    )
    if p.info_topic:
        node.create_subscription(CameraInfo, p.info_topic, core.on_info, qos_profile_sensor_data)
    if p.imu_topic:
        node.create_subscription(Imu, p.imu_topic, core.on_imu, qos_profile_sensor_data)
    if core.reads_odometry:  # nav_msgs only where a multi-frame model needs it
        from nav_msgs.msg import Odometry

        node.create_subscription(Odometry, p.odom_topic, core.on_odom, qos_profile_sensor_data)

    def step() -> None:
        rclpy.spin_once(node, timeout_sec=0.005)
        publish(core.tick())
        publish(core.infer())

    try:
        _spin(
            step, duration_s, banner=f"scan node {NODE_NAME} on rclpy: {p.image_topic} -> {p.scan_topic}", ok=rclpy.ok
        )
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
