"""AgniNav records as ROS 2 messages (the ``rosbags`` Humble typestore), and the debug image.

One place for the conversions the bag processor and the node share: :func:`laser_scan_message` (REP-103
angles, REP-117 values: +inf free, NaN unknown, -inf too close) and :func:`debug_image` (the predicted
boundary drawn on the camera image).
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from agninav.config import CalibratedCamera, PinholeCamera
from agninav.perception.predict import Prediction
from agninav.scan import LaserScan


def typestore():
    """The ROS 2 Humble typestore of ``rosbags`` (the message layouts every ROS 2 distribution since shares)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def header(ts, stamp_ns: int, frame_id: str):
    """std_msgs/Header at ``stamp_ns`` nanoseconds."""
    t = ts.types
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame_id)


def laser_scan_message(ts, scan: LaserScan, stamp_ns: int, scan_time: float = 0.0):
    """sensor_msgs/LaserScan of an AgniNav LaserScan (its frame, angle limits and range limits)."""
    fields = scan.message_fields()
    fields["scan_time"] = float(scan_time or scan.scan_time)
    return ts.types["sensor_msgs/msg/LaserScan"](header=header(ts, stamp_ns, scan.frame_id), **fields)


def image_message(ts, rgb: np.ndarray, stamp_ns: int, frame_id: str):
    """sensor_msgs/Image rgb8 of an (H, W, 3) uint8 image."""
    h, w, _ = rgb.shape
    return ts.types["sensor_msgs/msg/Image"](
        header=header(ts, stamp_ns, frame_id),
        height=h,
        width=w,
        encoding="rgb8",
        is_bigendian=0,
        step=w * 3,
        data=np.ascontiguousarray(rgb, dtype=np.uint8).ravel(),
    )


def camera_info_message(ts, intrinsics: PinholeCamera, stamp_ns: int, frame_id: str):
    """sensor_msgs/CameraInfo of pinhole intrinsics (no distortion, identity rectification)."""
    t = ts.types
    k = intrinsics.matrix
    return t["sensor_msgs/msg/CameraInfo"](
        header=header(ts, stamp_ns, frame_id),
        height=intrinsics.height,
        width=intrinsics.width,
        distortion_model="plumb_bob",
        d=np.zeros(5),
        k=k.ravel(),
        r=np.eye(3).ravel(),
        p=np.hstack([k, np.zeros((3, 1))]).ravel(),
        binning_x=0,
        binning_y=0,
        roi=t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
    )


def imu_message(ts, orientation: tuple[float, float, float, float], stamp_ns: int, frame_id: str = "imu"):
    """sensor_msgs/Imu with an orientation quaternion (x, y, z, w); rates and accelerations zero."""
    t = ts.types
    zero = t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    x, y, z, w = orientation
    return t["sensor_msgs/msg/Imu"](
        header=header(ts, stamp_ns, frame_id),
        orientation=t["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),
        orientation_covariance=np.zeros(9),
        angular_velocity=zero,
        angular_velocity_covariance=np.zeros(9),
        linear_acceleration=zero,
        linear_acceleration_covariance=np.zeros(9),
    )


def debug_image(
    rgb: np.ndarray, camera: CalibratedCamera, pred: Prediction, config, attitude: tuple[float, float] | None = None
) -> np.ndarray:
    """The network's input (``rgb`` levelled with ``attitude`` and resized as the predictor does, ``config`` its
    I2SConfig) with, per scan column, where the predicted obstacle meets the floor (red dot) or a green tick
    along the bottom edge where the column is predicted free."""
    from agninav.perception.data import prepare_image

    if attitude is not None:
        camera = CalibratedCamera(camera.intrinsics, replace(camera.mount, pitch=attitude[0], roll=attitude[1]))
    k, z_cam = pred.camera.intrinsics, pred.camera.mount.z_cam
    image = np.ascontiguousarray(prepare_image(rgb, camera, config)[0], dtype=np.uint8).copy()
    columns = len(pred.z)
    u = (np.arange(columns) + 0.5) * k.width / columns - 0.5
    obstacle = (pred.validity >= 0.5) & np.isfinite(pred.z) & (pred.z > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.clip(k.cy + k.fy * z_cam / pred.z, 0, k.height - 1)
    for ui, vi, hit in zip(u, v, obstacle, strict=True):
        if hit:
            cv2.circle(image, (round(ui), round(vi)), 1, (255, 40, 40), -1)
        else:
            cv2.line(image, (round(ui), k.height - 4), (round(ui), k.height - 1), (40, 220, 40), 1)
    return image
