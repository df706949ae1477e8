# Parameters of the AgniNav scan node (ROS 2 parameter-file layout): `agninav ros node --params agninav_scan.yaml`.
# Every field is optional; the values here are the defaults (docs/ros.md describes each).
agninav_scan:
  ros__parameters:
    image_topic: /camera/image_raw
    compressed: false
    info_topic: /camera/camera_info     # '' = the robot profile's intrinsics
    imu_topic: /imu                     # '' = none (used only when the profile rectifies with the IMU)
    odom_topic: /odom                   # nav_msgs/Odometry, read by a multi-frame model only; '' = none
    odom_tolerance_s: 0.1               # the odometry reading nearest an image's stamp must be this close
    scan_topic: /scan
    planner_scan_topic: ''              # e.g. /agninav/planner_scan for the 64 bins
    debug_image_topic: ''               # e.g. /agninav/debug_image
    frame_id: base_link                 # the scan is in the base frame: nav2 needs no TF to the camera for it
    watchdog_s: 0.5
    watchdog_rate_hz: 10.0
    max_age_s: 0.5
