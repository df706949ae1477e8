# DMR4 (Quad): paper Table "Collision-Relevant Embodiment Configurations".
# c_e, z_cam, x_cam and v_max are the paper's values; see `notes` for the values we chose.
name: dmr4
platform: quadruped
description: "DMR4 (Quad). Quadruped; body and rigid camera support inside the envelope. The footprint is the paper's conservative gait-sweep box."
camera_model: WHEELTEC C100
rectify_with_imu: true
embodiment:
  h_max: 0.6
  l1: 0.35
  l2: 0.35
  half_width: 0.15
kinematics:
  v_max: 0.8
  w_max: 1.2
  a_max: 1.0
  alpha_max: 2.0
camera:
  intrinsics:
    width: 640
    height: 480
    fx: 381.4
    fy: 381.4
    cx: 319.5
    cy: 239.5
  mount:
    z_cam: 0.6
    x_cam: 0.0
    pitch: 0.0
    roll: 0.0
notes:
  kinematics: "w_max, a_max and alpha_max are not in the paper; chosen for a quadruped of this class (AgniNav default)."
  camera.intrinsics: "Not in the paper. Default 640x480 pinhole with an 80 deg horizontal field of view, centred principal point; replace with your calibration."
  rectify_with_imu: "Legged platform: images are rectified to the level frame with the IMU roll/pitch (paper IV-A)."
