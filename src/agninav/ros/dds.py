"""ROS 2 messages on the wire without ROS: ``cyclonedds`` IDL types with ROS 2's DDS names and layout.

ROS 2 (rmw_cyclonedds_cpp, and every DDS RMW) maps ``sensor_msgs/msg/LaserScan`` to the DDS type
``sensor_msgs::msg::dds_::LaserScan_`` on topic ``rt/<name>``, serialised as XCDR1 final structs without
keys. The types below follow the ROS 2 message definitions field by field, so a ROS 2 system using
``RMW_IMPLEMENTATION=rmw_cyclonedds_cpp`` sees what this module publishes (``tests/test_ros_node.py``
checks that the bytes equal the CDR that ``rosbags`` writes for the same message).

:func:`loopback_config` restricts CycloneDDS to the loopback interface with multicast off (tests, and a
single machine); it must be in ``CYCLONEDDS_URI`` before the first participant is created.
"""

# No `from __future__ import annotations`: cyclonedds reads the field types from the live annotations.

from dataclasses import dataclass

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.annotations import final
from cyclonedds.idl.types import array, float32, float64, int32, sequence, uint8, uint32


@final
@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@final
@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@final
@dataclass
class LaserScan(IdlStruct, typename="sensor_msgs::msg::dds_::LaserScan_"):
    header: Header
    angle_min: float32
    angle_max: float32
    angle_increment: float32
    time_increment: float32
    scan_time: float32
    range_min: float32
    range_max: float32
    ranges: sequence[float32]
    intensities: sequence[float32]


@final
@dataclass
class Image(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    header: Header
    height: uint32
    width: uint32
    encoding: str
    is_bigendian: uint8
    step: uint32
    data: sequence[uint8]


@final
@dataclass
class CompressedImage(IdlStruct, typename="sensor_msgs::msg::dds_::CompressedImage_"):
    header: Header
    format: str
    data: sequence[uint8]


@final
@dataclass
class RegionOfInterest(IdlStruct, typename="sensor_msgs::msg::dds_::RegionOfInterest_"):
    x_offset: uint32
    y_offset: uint32
    height: uint32
    width: uint32
    do_rectify: bool


@final
@dataclass
class CameraInfo(IdlStruct, typename="sensor_msgs::msg::dds_::CameraInfo_"):
    header: Header
    height: uint32
    width: uint32
    distortion_model: str
    d: sequence[float64]
    k: array[float64, 9]
    r: array[float64, 9]
    p: array[float64, 12]
    binning_x: uint32
    binning_y: uint32
    roi: RegionOfInterest


@final
@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@final
@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@final
@dataclass
class Imu(IdlStruct, typename="sensor_msgs::msg::dds_::Imu_"):
    header: Header
    orientation: Quaternion
    orientation_covariance: array[float64, 9]
    angular_velocity: Vector3
    angular_velocity_covariance: array[float64, 9]
    linear_acceleration: Vector3
    linear_acceleration_covariance: array[float64, 9]


@final
@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64
    y: float64
    z: float64


@final
@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion


@final
@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose
    covariance: array[float64, 36]


@final
@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3


@final
@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist
    covariance: array[float64, 36]


@final
@dataclass
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header
    child_frame_id: str
    pose: PoseWithCovariance
    twist: TwistWithCovariance


def topic_name(ros_topic: str) -> str:
    """The DDS topic of a ROS 2 topic: ``/scan`` -> ``rt/scan``."""
    return "rt/" + ros_topic.lstrip("/")


def loopback_config(domain_id: int = 0) -> str:
    """A CYCLONEDDS_URI document: loopback interface only, no multicast, the local peer."""
    return (
        f'<CycloneDDS><Domain id="{domain_id}"><General><Interfaces><NetworkInterface name="lo"/></Interfaces>'
        "<AllowMulticast>false</AllowMulticast></General>"
        '<Discovery><ParticipantIndex>auto</ParticipantIndex><Peers><Peer address="127.0.0.1"/></Peers>'
        "<MaxAutoParticipantIndex>20</MaxAutoParticipantIndex></Discovery></Domain></CycloneDDS>"
    )


def stamp_ns(header: Header) -> int:
    """Nanoseconds of a header's stamp."""
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def make_header(ns: int, frame_id: str) -> Header:
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return Header(Time(sec, nanosec), frame_id)


def camera_info(k, stamp_ns: int = 0, frame_id: str = "camera_optical") -> CameraInfo:
    """The CameraInfo of an undistorted pinhole camera (an :class:`agninav.config.PinholeCamera`), as a camera
    driver publishes it: K, identity R, P = [K | 0], no distortion."""
    matrix = [[k.fx, 0.0, k.cx], [0.0, k.fy, k.cy], [0.0, 0.0, 1.0]]
    identity = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    projection = [v for row in matrix for v in (*row, 0.0)]
    roi = RegionOfInterest(0, 0, 0, 0, False)
    header = make_header(stamp_ns, frame_id)
    return CameraInfo(
        header,
        k.height,
        k.width,
        "plumb_bob",
        [0.0] * 5,
        [v for row in matrix for v in row],
        identity,
        projection,
        0,
        0,
        roi,
    )
