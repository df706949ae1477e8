"""ROS 2 launch description: the AgniNav scan node beside a camera driver (``ros2 launch agninav_scan.launch.py``).

AgniNav is a plain executable (no ROS package); with a sourced ROS 2 it runs as an rclpy node, otherwise it
speaks DDS directly and a ROS 2 system using rmw_cyclonedds_cpp sees it (docs/ros.md).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.substitutions import LaunchConfiguration


def generate_launch_description() -> LaunchDescription:
    robot = LaunchConfiguration("robot")
    params = LaunchConfiguration("params")
    return LaunchDescription(
        [
            DeclareLaunchArgument("robot", default_value="dmr1", description="built-in profile or profile YAML"),
            DeclareLaunchArgument("params", description="the node's parameter file (agninav_scan.yaml)"),
            ExecuteProcess(
                cmd=["agninav", "ros", "node", "--robot", robot, "--params", params],
                output="screen",
                sigterm_timeout="5",  # the node stops cleanly on SIGTERM and prints its summary
            ),
        ]
    )
