# DMR3 (Wide): paper Table "Collision-Relevant Embodiment Configurations".
# c_e, z_cam, x_cam and v_max are the paper's values; see `notes` for the values we chose.
name: dmr3
platform: diff-drive
description: "DMR3 (Wide). DMR1 with a widened footprint (configured, same physical base)."
camera_model: WHEELTEC C100
rectify_with_imu: false
embodiment:
  h_max: 0.42
  l1: 0.17
  l2: 0.17
  half_width: 0.4
kinematics:
  v_max: 0.5
  w_max: 1.5
  a_max: 0.8
  alpha_max: 3.0
camera:
  intrinsics:
    width: 640
    height: 480
    fx: 381.4
    fy: 381.4
    cx: 319.5
    cy: 239.5
  mount:
    z_cam: 0.42
    x_cam: 0.03
    pitch: 0.0
    roll: 0.0
notes:
  kinematics: "w_max, a_max and alpha_max are not in the paper; chosen for a diff-drive of this class (AgniNav default)."
  camera.intrinsics: "Not in the paper. Default 640x480 pinhole with an 80 deg horizontal field of view, centred principal point; replace with your calibration."
  rectify_with_imu: "Wheeled platform on flat floors: no rectification."
