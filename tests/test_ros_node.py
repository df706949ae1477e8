"""The scan node: ROS 2 wire format without ROS, the node's rules, and a two-process DDS run on loopback."""

from __future__ import annotations

import math
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from agninav.config import CalibratedCamera, PinholeCamera, load_robot
from agninav.data.sample import render_sample_frame
from agninav.errors import ConfigError

dds = pytest.importorskip("agninav.ros.dds", exc_type=ImportError)
W, H = 168, 126
K = PinholeCamera.from_hfov(W, H, math.radians(80))


def _frame_rgb(seed: int = 0) -> np.ndarray:
    return render_sample_frame(CalibratedCamera(K, load_robot("dmr1").camera.mount), frame_id="f", seed=seed).rgb


def _info() -> dds.CameraInfo:
    return dds.camera_info(K)


def _image(rgb: np.ndarray, stamp_ns: int) -> dds.Image:
    h, w, _ = rgb.shape
    return dds.Image(dds.make_header(stamp_ns, "camera_optical"), h, w, "rgb8", 0, w * 3, rgb.ravel().tolist())


def _imu(q=(0.0, 0.0, 0.0, 1.0)) -> dds.Imu:
    zero = dds.Vector3(0.0, 0.0, 0.0)
    return dds.Imu(dds.make_header(0, "imu"), dds.Quaternion(*q), [0.0] * 9, zero, [0.0] * 9, zero, [0.0] * 9)


def test_dds_types_put_the_same_bytes_on_the_wire_as_ros2_cdr():
    from agninav.ros.messages import camera_info_message, image_message, imu_message, laser_scan_message, typestore
    from agninav.ros.node import _dds_scan
    from agninav.scan import LaserScan

    ts = typestore()
    ranges = np.array([1.0, np.inf, np.nan, -np.inf, 2.5], np.float32)
    scan = LaserScan(-0.7, 0.7, 0.35, 0.1, 5.0, ranges, np.full(5, np.nan, np.float32), frame_id="base_link")
    rgb = _frame_rgb()[:4, :6]
    info = camera_info_message(ts, K, 0, "camera_optical")
    imu = imu_message(ts, (0.1, 0.2, 0.3, 0.9), 0)
    cases = [
        (_dds_scan(scan, 1_500_000_123), laser_scan_message(ts, scan, 1_500_000_123), "LaserScan"),
        (_image(rgb, 42), image_message(ts, rgb, 42, "camera_optical"), "Image"),
        (_info(), info, "CameraInfo"),
        (_imu((0.1, 0.2, 0.3, 0.9)), imu, "Imu"),
    ]
    for ours, theirs, name in cases:
        assert ours.serialize() == bytes(ts.serialize_cdr(theirs, f"sensor_msgs/msg/{name}")), name


class _FakeClock:
    def __init__(self) -> None:
        self.t = 1_000.0

    def __call__(self) -> float:
        return self.t


def test_node_core_skips_what_it_cannot_use_and_stops_with_nan_scans():
    from agninav.perception.predict import I2SPredictor
    from agninav.ros.node import NodeParams, ScanNodeCore

    clock = _FakeClock()
    params = NodeParams(planner_scan_topic="/agninav/planner_scan", debug_image_topic="/agninav/debug_image")
    core = ScanNodeCore(params, load_robot("dmr4"), I2SPredictor.load("default"), clock=clock)
    rgb = _frame_rgb()
    now_ns = int(clock.t * 1e9)
    assert core.on_image(_image(rgb, now_ns)) == [] and "no CameraInfo" in " ".join(core.skipped)
    core.on_info(_info())
    assert core.on_image(_image(rgb, now_ns)) == [] and "no Imu" in " ".join(core.skipped)  # dmr4 rectifies
    core.on_imu(_imu((math.nan,) * 4))
    assert core.skipped["non-finite IMU orientation"] == 1
    core.on_imu(_imu())
    assert core.on_image(_image(rgb[:100], now_ns)) == [] and any("shape (100, 168" in r for r in core.skipped)
    bad = _image(rgb, now_ns)
    bad.encoding = "yuv422"
    assert core.on_image(bad) == []
    (topic, scan, stamp), (_, bins, _), (_, picture, _) = core.on_image(_image(rgb, now_ns))
    assert topic == "/scan" and stamp == now_ns and len(scan.ranges) == 168 and np.isfinite(scan.ranges).any()
    assert len(bins.ranges) == 64 and picture.shape == (126, 168, 3) and picture.dtype == np.uint8
    import cv2

    jpeg = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))[1].tobytes()
    compressed = dds.CompressedImage(dds.make_header(now_ns, "camera_optical"), "jpeg", list(jpeg))
    (_, from_jpeg, _), *_ = core.on_image(compressed, compressed=True)
    assert np.isfinite(from_jpeg.ranges).any()
    ((_, stale, _),) = core.on_image(_image(rgb, now_ns - 2_000_000_000))  # 2 s old
    assert np.isnan(stale.ranges).all()
    assert core.tick() == []
    clock.t += 0.6  # no image for longer than watchdog_s
    ((_, blind, _),) = core.tick()
    assert np.isnan(blind.ranges).all() and len(blind.ranges) == 168


def test_a_frame_whose_inference_fails_gives_a_nan_scan_and_the_node_goes_on():
    from agninav.errors import InputError
    from agninav.perception.predict import I2SPredictor
    from agninav.ros.node import NodeParams, ScanNodeCore

    class FailsOnce:
        """The built-in predictor, but the first inference fails as a bad frame would make it."""

        def __init__(self) -> None:
            self.inner, self.calls = I2SPredictor.load("default"), 0
            self.config = self.inner.config

        def unknown_scan(self, camera):
            return self.inner.unknown_scan(camera)

        def predict(self, *args, **kwargs):
            self.calls += 1
            if self.calls == 1:
                raise InputError("images of shape (126, 168, 3) are not float32")
            return self.inner.predict(*args, **kwargs)

    clock = _FakeClock()
    core = ScanNodeCore(NodeParams(), load_robot("dmr1"), FailsOnce(), clock=clock)
    core.on_info(_info())
    now_ns = int(clock.t * 1e9)
    ((_, failed, _),) = core.on_image(_image(_frame_rgb(), now_ns))
    assert np.isnan(failed.ranges).all() and any("inference failed" in r for r in core.skipped)
    ((_, scan, _),) = core.on_image(_image(_frame_rgb(), now_ns))
    assert np.isfinite(scan.ranges).any()


def test_parameter_file_in_the_ros2_layout(tmp_path):
    from agninav.ros.node import NodeParams, load_params

    path = tmp_path / "params.yaml"
    path.write_text("agninav_scan:\n  ros__parameters:\n    image_topic: /front/image\n    watchdog_s: 0.3\n")
    assert load_params(path) == NodeParams(image_topic="/front/image", watchdog_s=0.3)
    path.write_text("agninav_scan:\n  ros__parameters:\n    image_topc: /front/image\n")
    with pytest.raises(ConfigError, match="image_topc"):
        load_params(path)
    path.write_text("other_node:\n  ros__parameters: {}\n")
    with pytest.raises(ConfigError, match="ros__parameters"):
        load_params(path)


@pytest.mark.slow
def test_two_processes_over_loopback_dds(tmp_path):
    """The node in its own process; this process publishes camera data and reads /scan (loopback only)."""
    from cyclonedds.core import Policy, Qos
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration

    domain = 100 + os.getpid() % 100  # apart from other runs on this machine
    env = {**os.environ, "CYCLONEDDS_URI": dds.loopback_config(domain)}
    params = tmp_path / "params.yaml"
    params.write_text("agninav_scan:\n  ros__parameters:\n    imu_topic: ''\n    watchdog_s: 0.4\n")
    argv = [sys.executable, "-m", "agninav.cli", "ros", "node", "--transport", "dds", "--domain-id", str(domain)]
    node = subprocess.Popen(
        [*argv, "--params", str(params), "--duration", "40"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    os.environ["CYCLONEDDS_URI"] = env["CYCLONEDDS_URI"]  # this process's participant: loopback too
    try:
        dp = DomainParticipant(domain)
        qos = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5))
        wait = duration(milliseconds=100)
        reliable = Qos(Policy.Reliability.Reliable(max_blocking_time=wait), Policy.History.KeepLast(10))
        images = DataWriter(dp, Topic(dp, "rt/camera/image_raw", dds.Image), qos=qos)
        infos = DataWriter(dp, Topic(dp, "rt/camera/camera_info", dds.CameraInfo), qos=qos)
        scans = DataReader(dp, Topic(dp, "rt/scan", dds.LaserScan), qos=reliable)
        rgb, got = _frame_rgb(), []
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and len([s for s in got if np.isfinite(s.ranges).any()]) < 3:
            infos.write(_info())
            images.write(_image(rgb, time.time_ns()))
            got += scans.take(N=10)
            time.sleep(0.1)
        real = [s for s in got if np.isfinite(np.asarray(s.ranges)).any()]
        assert len(real) >= 3, node.stdout.read1().decode() if node.poll() is not None else "no scans"
        assert len(real[0].ranges) == 168 and real[0].header.frame_id == "base_link"
        blind = []
        deadline = time.monotonic() + 5  # images stop: the watchdog must publish NaN scans
        while time.monotonic() < deadline and not blind:
            blind = [s for s in scans.take(N=10) if np.isnan(np.asarray(s.ranges)).all()]
            time.sleep(0.05)
        assert blind, "no NaN scan after the images stopped"
    finally:
        os.environ.pop("CYCLONEDDS_URI", None)
        node.terminate()
        node.wait(timeout=10)


class _QueuedReader:
    """A DataReader stand-in: ``take`` returns what the camera has published by now (on the node's clock)."""

    def __init__(self, clock: _FakeClock, period_s: float, make) -> None:
        self.clock, self.period_s, self.make = clock, period_s, make
        self.next_t = clock.t

    def take(self, N: int):
        out = []
        while self.next_t <= self.clock.t and len(out) < N:
            out.append(self.make(int(self.next_t * 1e9)))
            self.next_t += self.period_s
        return out


class _Sink:
    def __init__(self) -> None:
        self.messages = []

    def write(self, msg) -> None:
        self.messages.append(msg)


def test_a_slow_inference_drops_frames_but_never_looks_like_a_stopped_camera():
    """30 Hz images, 0.6 s per inference (longer than the 0.5 s watchdog): no stop scan while images flow, the
    newest image wins, every other one is counted as dropped, stamps never go back, one scan geometry."""
    from agninav.perception.predict import I2SPredictor
    from agninav.ros.node import DdsTransport, NodeParams, ScanNodeCore

    clock = _FakeClock()
    predictor = I2SPredictor.load("default")

    class Slow:
        config = predictor.config
        unknown_scan = staticmethod(predictor.unknown_scan)

        @staticmethod
        def predict(*args, **kwargs):
            clock.t += 0.6
            return predictor.predict(*args, **kwargs)

    robot = load_robot("dmr1")
    core = ScanNodeCore(NodeParams(info_topic="", imu_topic=""), robot, Slow(), clock=clock)  # the profile's K
    rgb = render_sample_frame(robot.camera, frame_id="f").rgb
    transport = object.__new__(DdsTransport)  # the real spin_once over stand-in readers and writers
    transport.core, transport.info_reader, transport.imu_reader, transport.odom_reader = core, None, None, None
    transport.image_reader = _QueuedReader(clock, 1 / 30, lambda ns: _image(rgb, ns))
    transport.writers = {"/scan": _Sink()}
    for _ in range(12):
        transport.spin_once()
        clock.t += 0.005
    scans = transport.writers["/scan"].messages
    assert len(scans) == core.published == 12
    assert all(np.isfinite(np.asarray(s.ranges)).any() for s in scans)  # no all-NaN stop scan
    stamps = [s.header.stamp.sec * 10**9 + s.header.stamp.nanosec for s in scans]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    assert core.images_in == core.published + core.dropped + (core._pending is not None)
    assert core.dropped >= 12 * 15  # ~18 frames arrive per inference; all but the newest are dropped
    assert {len(s.ranges) for s in scans} == {len(core.unknown_scan().ranges)} == {168}
    assert "frames dropped" in core.summary() and "p99" in core.summary()


def test_the_scan_has_one_geometry_before_and_after_the_first_image():
    from agninav.perception.predict import I2SPredictor
    from agninav.ros.node import NodeParams, ScanNodeCore

    clock = _FakeClock()
    robot = load_robot("dmr1")
    core = ScanNodeCore(NodeParams(imu_topic=""), robot, I2SPredictor.load("default"), clock=clock)
    clock.t += 1.0  # no camera yet: the watchdog stops the robot, in the geometry of the profile's camera
    ((_, before, _),) = core.tick()
    k = robot.camera.intrinsics
    info = _info()
    info.width, info.height, info.k = k.width, k.height, k.matrix.ravel().tolist()
    core.on_info(info)
    clock.t += 0.1
    rgb = render_sample_frame(robot.camera, frame_id="f").rgb
    (_, real, _), *_ = core.on_image(_image(rgb, int(clock.t * 1e9)))
    assert np.isnan(before.ranges).all() and np.isfinite(real.ranges).any()
    for field in ("angle_min", "angle_max", "angle_increment", "range_min", "range_max", "frame_id"):
        assert getattr(before, field) == getattr(real, field), field
    assert len(before.ranges) == len(real.ranges) == 168
    # laser_geometry (nav2's costmap layers) places ray i at angle_min + i * angle_increment up to angle_max.
    assert round((real.angle_max - real.angle_min) / real.angle_increment) + 1 == len(real.ranges)
    finite = real.ranges[np.isfinite(real.ranges)]
    assert ((finite >= real.range_min) & (finite <= real.range_max)).all()


def test_a_camera_driver_that_restarts_does_not_stop_the_node():
    """Over real DDS on loopback: the image writer leaves (DDS then delivers invalid samples) and comes back."""
    from cyclonedds.core import Policy, Qos
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic

    from agninav.perception.predict import I2SPredictor
    from agninav.ros.node import DdsTransport, NodeParams, ScanNodeCore

    domain = 150 + os.getpid() % 50
    os.environ["CYCLONEDDS_URI"] = dds.loopback_config(domain)
    try:
        core = ScanNodeCore(NodeParams(imu_topic=""), load_robot("dmr1"), I2SPredictor.load("default"))
        transport = DdsTransport(core, domain_id=domain)
        camera = DomainParticipant(domain)
        qos = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5))
        topics = {name: Topic(camera, f"rt/camera/{name}", kind) for name, kind in (("image_raw", dds.Image),)}
        topics["camera_info"] = Topic(camera, "rt/camera/camera_info", dds.CameraInfo)
        rgb = _frame_rgb()
        for restart in range(2):
            images = DataWriter(camera, topics["image_raw"], qos=qos)
            infos = DataWriter(camera, topics["camera_info"], qos=qos)
            published = core.published
            deadline = time.monotonic() + 20
            while core.published < published + 2 and time.monotonic() < deadline:
                infos.write(_info())
                images.write(_image(rgb, time.time_ns()))
                time.sleep(0.05)
                transport.spin_once()
            assert core.published >= published + 2, f"no scans after start {restart}"
            images.__del__()  # the driver goes away: its readers get invalid samples
            infos.__del__()
            end = time.monotonic() + 0.5
            while time.monotonic() < end:
                transport.spin_once()
    finally:
        os.environ.pop("CYCLONEDDS_URI", None)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_the_node_stops_cleanly_on_a_signal_and_says_what_it_did(signum):
    domain = 60 + os.getpid() % 30
    env = {**os.environ, "CYCLONEDDS_URI": dds.loopback_config(domain), "PYTHONUNBUFFERED": "1"}
    argv = [sys.executable, "-m", "agninav.cli", "ros", "node", "--transport", "dds", "--domain-id", str(domain)]
    node = subprocess.Popen([*argv, "--duration", "60"], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 60
        started = b""
        while b"scan node on CycloneDDS" not in started and time.monotonic() < deadline and node.poll() is None:
            if select.select([node.stdout], [], [], 0.5)[0]:  # bounded: never block on a silent node
                started += node.stdout.read1(4096)
        assert b"scan node on CycloneDDS" in started, started
        time.sleep(1.0)  # spinning (the watchdog publishes stop scans: no camera)
        node.send_signal(signum)
        rest, _ = node.communicate(timeout=30)
    finally:
        if node.poll() is None:
            node.kill()
            node.wait()
    text = (started + rest).decode()
    assert node.returncode == 0, text
    assert "Traceback" not in text and "KeyboardInterrupt" not in text
    assert "images in 0, scans out 0 (+ " in text and "frames dropped 0" in text


def test_the_shipped_ros_files_match_the_node():
    """The parameter file loads and holds the defaults; the nav2 layer reads the node's scan as it is published."""
    import yaml

    from agninav.perception.predict import I2SPredictor
    from agninav.ros.node import NodeParams, load_params

    launch = Path(__file__).parents[1] / "src" / "agninav" / "ros" / "launch"
    assert load_params(launch / "agninav_scan.yaml") == NodeParams()
    nav2 = yaml.safe_load((launch / "nav2_costmap_agninav.yaml").read_text())
    source = nav2["local_costmap"]["local_costmap"]["ros__parameters"]["agninav_layer"]["agninav_scan"]
    params, depth_max = NodeParams(), I2SPredictor.load("default").config.depth_max
    assert source["topic"] == params.scan_topic and source["sensor_frame"] == params.frame_id
    assert source["data_type"] == "LaserScan" and source["inf_is_valid"] is True  # +inf is free space: it clears
    assert source["obstacle_max_range"] == source["raytrace_max_range"] == depth_max
    assert source["expected_update_rate"] == params.watchdog_s
    assert "agninav" in (launch / "agninav_scan.launch.py").read_text()
