"""``agninav ros node`` and ``agninav ros bag``: ROS 2 without a ROS installation."""

from __future__ import annotations

import argparse
import math
import os

from agninav.cliargs import (
    add_overwrite,
    add_quiet,
)


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``ros`` on the ``agninav`` command's sub-parsers."""
    p = sub.add_parser(
        "ros",
        help="ROS 2: the scan node (camera in, /scan out) and perception on recorded bags",
        description="ROS 2 tools, no ROS installation needed (docs/ros.md).",
    )
    ros_sub = p.add_subparsers(dest="ros_command", required=True, metavar="node|bag", help="what to do")
    pb = ros_sub.add_parser(
        "bag",
        help="run perception on a rosbag2 and write a new bag (for --distro) with /scan added",
        description="Read a rosbag2 (MCAP or sqlite3) with a camera topic (+ CameraInfo, + Imu for robots that "
        "rectify), run I2S on every image and write a bag for --distro holding every input message plus "
        "/scan (sensor_msgs/LaserScan, base_link) and /agninav/debug_image. Unusable images are logged, counted "
        "and skipped.",
    )
    pb.add_argument("bag", help="the input bag folder or file")
    pb.add_argument("--out", required=True, metavar="DIR", help="the output bag folder")
    add_overwrite(pb, "replace an existing output bag (never the input)")
    pb.add_argument("--robot", default="dmr1", metavar="NAME|FILE", help="robot profile (default dmr1)")
    pb.add_argument("--model", default="default", help="I2S model: run folder, .onnx or default (built-in)")
    pb.add_argument("--image-topic", required=True, help="sensor_msgs Image or CompressedImage topic")
    pb.add_argument("--info-topic", help="CameraInfo topic (default: the profile's intrinsics)")
    pb.add_argument("--imu-topic", help="Imu topic (used when the profile rectifies with the IMU)")
    pb.add_argument("--no-debug", action="store_true", help="do not write /agninav/debug_image")
    pb.add_argument(
        "--distro",
        default="humble",
        choices=("humble", "iron", "jazzy", "kilted", "rolling"),
        help="the ROS 2 distribution to write for: humble = sqlite3, version 8; iron = MCAP, 8; later = MCAP, 9 "
        "(default humble; docs/ros.md)",
    )
    add_quiet(pb)
    pb.set_defaults(func=_cmd_ros_bag)
    pn = ros_sub.add_parser(
        "node",
        help="the I2S scan node: camera in, sensor_msgs/LaserScan on /scan out",
        description="Subscribe Image (or CompressedImage), CameraInfo and Imu; publish LaserScan on /scan in the "
        "base frame (reliable, keep last 10), a drop-in for a planar LiDAR. An rclpy node where ROS 2 is "
        "installed, else CycloneDDS with ROS 2's DDS types (a ROS 2 system with rmw_cyclonedds_cpp sees it). "
        "A watchdog publishes NaN scans when images stop. docs/ros.md.",
    )
    pn.add_argument("--robot", default="dmr1", metavar="NAME|FILE", help="robot profile (default dmr1)")
    pn.add_argument("--model", default="default", help="I2S model: run folder, .onnx or default (built-in)")
    pn.add_argument("--params", metavar="YAML", help="ROS 2 parameter file (agninav_scan: ros__parameters: ...)")
    pn.add_argument("--transport", default="auto", choices=("auto", "rclpy", "dds"), help="middleware (default auto)")
    pn.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0")), help="DDS domain")
    pn.add_argument("--duration", type=float, default=math.inf, help="stop after this many seconds (default never)")
    pn.set_defaults(func=_cmd_ros_node)


def _cmd_ros_bag(args: argparse.Namespace) -> int:
    from agninav.config import load_robot
    from agninav.perception.predict import I2SPredictor
    from agninav.ros.bag import process_bag

    report = process_bag(
        args.bag,
        args.out,
        robot=load_robot(args.robot),
        predictor=I2SPredictor.load(args.model),
        image_topic=args.image_topic,
        info_topic=args.info_topic or "",
        imu_topic=args.imu_topic or "",
        debug=not args.no_debug,
        progress=not args.quiet,
        overwrite=args.overwrite,
        distro=args.distro,
    )
    print(report.summary())
    print(f"bag: {args.out}/{report.storage_file} (for ROS 2 {args.distro}: `ros2 bag play {args.out}`)")
    return 0


def _cmd_ros_node(args: argparse.Namespace) -> int:
    from agninav.config import load_robot
    from agninav.errors import ConfigError
    from agninav.perception.predict import I2SPredictor
    from agninav.ros.node import DdsTransport, NodeParams, ScanNodeCore, load_params, rclpy_available, run_rclpy

    params = load_params(args.params) if args.params else NodeParams()
    core = ScanNodeCore(params, load_robot(args.robot), I2SPredictor.load(args.model))
    transport = args.transport
    if transport == "auto":
        transport = "rclpy" if rclpy_available() else "dds"
    if transport == "rclpy":
        if not rclpy_available():
            raise ConfigError("--transport rclpy: rclpy is not importable (source your ROS 2 installation)")
        run_rclpy(core, args.duration)
        print(core.summary())
        return 0
    banner = f"scan node on CycloneDDS (domain {args.domain_id}): {params.image_topic} -> {params.scan_topic}"
    DdsTransport(core, domain_id=args.domain_id).spin(args.duration, banner=banner)  # Ctrl-C, SIGTERM end it
    print(core.summary())
    return 0
