"""ROS 2 integration without a ROS installation: messages, bag processing."""
