"""The rclpy transport without ROS 2: ``run_rclpy`` against a stand-in ``rclpy`` (no ROS 2 installation here).

What is checked is AgniNav's side: that rclpy is asked to install no signal handlers, that SIGINT and SIGTERM
end the loop through the same stop flag as the DDS transport (the step in progress finishes: its scan is
published), that the node is destroyed and rclpy shut down, and that the previous handlers come back.
"""

from __future__ import annotations

import math
import os
import signal
import sys
import types
from types import SimpleNamespace

import numpy as np
import pytest

from agninav.config import CalibratedCamera, PinholeCamera, load_robot
from agninav.data.sample import render_sample_frame

dds = pytest.importorskip("agninav.ros.dds", exc_type=ImportError)
W, H = 168, 126
K = PinholeCamera.from_hfov(W, H, math.radians(80))


class _Msg:
    """A ROS 2 message shape: a header with stamp and frame id, other fields set by the node."""

    def __init__(self) -> None:
        self.header = SimpleNamespace(stamp=SimpleNamespace(sec=0, nanosec=0), frame_id="")


class _FakeNode:
    def __init__(self, clock: list[float]) -> None:
        self.clock, self.published, self.callbacks, self.destroyed = clock, [], {}, False

    def get_clock(self):
        return SimpleNamespace(now=lambda: SimpleNamespace(nanoseconds=int(self.clock[0] * 1e9)))

    def create_publisher(self, kind, topic, qos):
        return SimpleNamespace(publish=lambda msg: self.published.append((topic, msg)))

    def create_subscription(self, kind, topic, callback, qos):
        self.callbacks[topic] = callback

    def destroy_node(self) -> None:
        self.destroyed = True


def _install_fake_rclpy(monkeypatch, node, spin_once):
    """``rclpy``, ``rclpy.qos``, ``rclpy.signals``, ``sensor_msgs.msg`` and ``nav_msgs.msg`` modules with what
    run_rclpy uses."""
    calls = {"init": [], "shutdown": 0}
    rclpy = types.ModuleType("rclpy")
    rclpy.init = lambda **kwargs: calls["init"].append(kwargs)
    rclpy.create_node = lambda name: node
    rclpy.ok = lambda: True
    rclpy.spin_once = spin_once
    rclpy.try_shutdown = lambda: calls.__setitem__("shutdown", calls["shutdown"] + 1)
    qos = types.ModuleType("rclpy.qos")
    qos.QoSProfile = lambda **kwargs: kwargs
    qos.ReliabilityPolicy = SimpleNamespace(RELIABLE="reliable")
    qos.qos_profile_sensor_data = "sensor_data"
    signals = types.ModuleType("rclpy.signals")
    signals.SignalHandlerOptions = SimpleNamespace(NO="NO", ALL="ALL")
    msg = types.ModuleType("sensor_msgs.msg")
    for name in ("CameraInfo", "CompressedImage", "Image", "Imu", "LaserScan"):
        setattr(msg, name, type(name, (_Msg,), {}))
    nav = types.ModuleType("nav_msgs.msg")
    nav.Odometry = type("Odometry", (_Msg,), {})
    for name, module in {
        "rclpy": rclpy,
        "rclpy.qos": qos,
        "rclpy.signals": signals,
        "sensor_msgs": types.ModuleType("sensor_msgs"),
        "sensor_msgs.msg": msg,
        "nav_msgs": types.ModuleType("nav_msgs"),
        "nav_msgs.msg": nav,
    }.items():
        monkeypatch.setitem(sys.modules, name, module)
    return calls


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_rclpy_transport_stops_on_the_flag_after_the_step_in_progress(monkeypatch, signum):
    from agninav.perception.predict import I2SPredictor
    from agninav.ros.node import NodeParams, ScanNodeCore, run_rclpy

    clock = [1_000.0]
    robot = load_robot("dmr1")
    core = ScanNodeCore(NodeParams(imu_topic=""), robot, I2SPredictor.load("default"))
    rgb = render_sample_frame(CalibratedCamera(K, robot.camera.mount), frame_id="f").rgb
    node = _FakeNode(clock)
    turns = []

    def spin_once(n, timeout_sec):
        turns.append(timeout_sec)
        clock[0] += 0.05
        if len(turns) == 1:
            n.callbacks["/camera/camera_info"](dds.camera_info(K))
        if len(turns) == 2:
            clock[0] += 1.0  # no image for longer than watchdog_s: a stop scan
        if len(turns) == 3:
            h, w, _ = rgb.shape
            stamp = int(clock[0] * 1e9)
            image = dds.Image(dds.make_header(stamp, "camera_optical"), h, w, "rgb8", 0, w * 3, rgb.ravel().tolist())
            n.callbacks["/camera/image_raw"](image)
            os.kill(os.getpid(), signum)  # the signal lands inside a step: the step must still finish

    calls = _install_fake_rclpy(monkeypatch, node, spin_once)
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    run_rclpy(core, duration_s=30.0)  # bounded even if the signal were lost
    assert calls["init"] == [{"signal_handler_options": "NO"}]  # rclpy's own handlers stay out of the way
    assert len(turns) == 3, "the loop did not stop on the signal"
    assert node.destroyed and calls["shutdown"] == 1
    assert {s: signal.getsignal(s) for s in before} == before
    scans = [m for topic, m in node.published if topic == "/scan"]
    assert len(scans) == 2 and np.isnan(scans[0].ranges).all()  # the watchdog's stop scan, then ...
    assert np.isfinite(scans[1].ranges).any()  # ... the scan of the image taken in the interrupted step
    assert len(scans[0].ranges) == len(scans[1].ranges) == 168 and scans[1].header.frame_id == "base_link"
    assert core.published == 1 and core.unknown_published == 1
    assert "images in 1, scans out 1 (+ 1 all-NaN)" in core.summary()


def test_the_shipped_launch_description_runs_a_command_the_cli_accepts(monkeypatch):
    """``agninav_scan.launch.py`` against stand-in ``launch`` modules: its arguments, and a command line that
    ``agninav`` parses into the ros node with those arguments (SIGTERM given time to print the summary)."""
    import runpy
    from pathlib import Path

    from agninav.cli import build_parser

    class Recorder:
        def __init__(self, *args, **kwargs) -> None:
            self.args, self.kwargs = args, kwargs

    class LaunchConfiguration(Recorder):
        pass

    launch = types.ModuleType("launch")
    launch.LaunchDescription = Recorder
    actions = types.ModuleType("launch.actions")
    actions.DeclareLaunchArgument = type("DeclareLaunchArgument", (Recorder,), {})
    actions.ExecuteProcess = type("ExecuteProcess", (Recorder,), {})
    substitutions = types.ModuleType("launch.substitutions")
    substitutions.LaunchConfiguration = LaunchConfiguration
    for name, module in {"launch": launch, "launch.actions": actions, "launch.substitutions": substitutions}.items():
        monkeypatch.setitem(sys.modules, name, module)
    path = Path(__file__).parents[1] / "src" / "agninav" / "ros" / "launch" / "agninav_scan.launch.py"
    description = runpy.run_path(str(path))["generate_launch_description"]()
    (entities,) = description.args
    declared = {e.args[0]: e.kwargs for e in entities if isinstance(e, actions.DeclareLaunchArgument)}
    (process,) = [e for e in entities if isinstance(e, actions.ExecuteProcess)]
    assert set(declared) == {"robot", "params"} and declared["robot"]["default_value"] == "dmr1"
    values = {"robot": "dmr4", "params": "agninav_scan.yaml"}
    cmd = [values[p.args[0]] if isinstance(p, LaunchConfiguration) else p for p in process.kwargs["cmd"]]
    assert cmd[0] == "agninav"
    args = build_parser().parse_args(cmd[1:])
    assert (args.ros_command, args.robot, args.params) == ("node", "dmr4", "agninav_scan.yaml")
    assert float(process.kwargs["sigterm_timeout"]) >= 2.0
