"""Recording a closed-loop trial as a rosbag2 MCAP bag a ROS 2 user can open in Foxglove or replay.

Topics (ROS 2 Humble types, written with ``rosbags``, bag format version 8 for Humble's rosbag2):
``/camera/image_raw`` (sensor_msgs/Image rgb8, frame ``camera_optical``; absent on dropped frames),
``/scan`` (sensor_msgs/LaserScan: the planner's 64 bins, frame ``base_link``, NaN when stale),
``/cmd_vel`` (geometry_msgs/Twist), ``/pose`` (geometry_msgs/PoseStamped of the base, frame ``map``).
The bag folder appears complete or not at all (written beside, then renamed).
"""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path

import numpy as np

from agninav.evaluate.closed_loop import StepRecord
from agninav.ros.messages import header, image_message, laser_scan_message
from agninav.scan import LaserScan

TOPICS = (
    ("image", "/camera/image_raw", "sensor_msgs/msg/Image"),
    ("scan", "/scan", "sensor_msgs/msg/LaserScan"),
    ("cmd_vel", "/cmd_vel", "geometry_msgs/msg/Twist"),
    ("pose", "/pose", "geometry_msgs/msg/PoseStamped"),
)


class TrialRecorder:
    """An ``on_step`` callback of :func:`agninav.evaluate.closed_loop.run_trial` writing an MCAP bag.

    Use as a context manager; ``path`` is the bag folder (rosbag2 layout: ``metadata.yaml`` + ``.mcap``).
    """

    def __init__(self, path: str | os.PathLike, range_max: float = 5.0) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        from agninav.ros.messages import typestore

        self.path = Path(path)
        self._tmp = self.path.with_name(self.path.name + ".partial")
        shutil.rmtree(self._tmp, ignore_errors=True)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.ts = typestore()
        self.range_max = range_max
        self._writer = Writer(self._tmp, version=8, storage_plugin=StoragePlugin.MCAP)
        self._conns: dict = {}

    def __enter__(self) -> TrialRecorder:
        self._writer.open()
        self._conns = {
            name: self._writer.add_connection(topic, kind, typestore=self.ts) for name, topic, kind in TOPICS
        }
        return self

    def __exit__(self, exc_type, *exc) -> None:
        self._writer.close()
        if exc_type is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            return
        shutil.rmtree(self.path, ignore_errors=True)
        self._tmp.replace(self.path)

    def _write(self, name: str, t: float, msg, kind: str) -> None:
        self._writer.write(self._conns[name], round(t * 1e9), self.ts.serialize_cdr(msg, kind))

    def __call__(self, step: StepRecord) -> None:
        types, stamp = self.ts.types, round(step.t * 1e9)
        if step.rgb is not None:
            self._write("image", step.t, image_message(self.ts, step.rgb, stamp, "camera_optical"), TOPICS[0][2])
        angles = np.asarray(step.scan_angles, dtype=np.float64)
        scan = LaserScan(
            angle_min=float(angles[0]),
            angle_max=float(angles[-1]),
            angle_increment=float(angles[1] - angles[0]) if len(angles) > 1 else 0.0,
            range_min=0.1,
            range_max=self.range_max,
            ranges=np.asarray(step.scan, dtype=np.float32),
            blind_ranges=np.full(len(angles), np.nan, np.float32),
            scan_time=0.1,
        )
        self._write("scan", step.t, laser_scan_message(self.ts, scan, stamp), TOPICS[1][2])
        vec = types["geometry_msgs/msg/Vector3"]
        twist = types["geometry_msgs/msg/Twist"](
            linear=vec(x=float(step.command[0]), y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=float(step.command[1]))
        )
        self._write("cmd_vel", step.t, twist, TOPICS[2][2])
        p = step.pose
        pose = types["geometry_msgs/msg/PoseStamped"](
            header=header(self.ts, stamp, "map"),
            pose=types["geometry_msgs/msg/Pose"](
                position=types["geometry_msgs/msg/Point"](x=p.x, y=p.y, z=0.0),
                orientation=types["geometry_msgs/msg/Quaternion"](
                    x=0.0, y=0.0, z=math.sin(p.yaw / 2), w=math.cos(p.yaw / 2)
                ),
            ),
        )
        self._write("pose", step.t, pose, TOPICS[3][2])
