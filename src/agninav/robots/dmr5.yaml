# DMR5 (Humanoid): paper Table "Collision-Relevant Embodiment Configurations".
# c_e, z_cam, x_cam and v_max are the paper's values; see `notes` for the values we chose.
name: dmr5
platform: humanoid
description: "DMR5 (Humanoid). Humanoid; H_max above the camera (0.90 m) because the head is part of the envelope."
camera_model: K1 RGB
rectify_with_imu: true
embodiment:
  h_max: 0.95
  l1: 0.3
  l2: 0.3
  half_width: 0.2
kinematics:
  v_max: 0.7
  w_max: 0.8
  a_max: 0.5
  alpha_max: 1.5
camera:
  intrinsics:
    width: 640
    height: 480
    fx: 381.4
    fy: 381.4
    cx: 319.5
    cy: 239.5
  mount:
    z_cam: 0.9
    x_cam: 0.0
    pitch: 0.0
    roll: 0.0
notes:
  kinematics: "w_max, a_max and alpha_max are not in the paper; chosen for a humanoid of this class (AgniNav default)."
  camera.intrinsics: "Not in the paper. Default 640x480 pinhole with an 80 deg horizontal field of view, centred principal point; replace with your calibration."
  rectify_with_imu: "Legged platform: images are rectified to the level frame with the IMU roll/pitch (paper IV-A)."
