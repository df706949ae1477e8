"""Configurations: the paper's robot table, YAML round trips, and clear errors for bad values."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from agninav.config import (
    BUILTIN_ROBOTS,
    CameraMount,
    Embodiment,
    KinematicLimits,
    PinholeCamera,
    RobotProfile,
    load_robot,
    load_yaml,
    save_yaml,
    to_dict,
)
from agninav.errors import ConfigError

# Paper Table "Collision-Relevant Embodiment Configurations": H_max, L1, L2, W/2, z_cam, x_cam, v_max.
PAPER_TABLE = {
    "dmr1": (0.42, 0.17, 0.17, 0.18, 0.42, 0.03, 0.5),
    "dmr2": (0.42, 0.285, 0.285, 0.18, 0.42, 0.03, 0.5),
    "dmr3": (0.42, 0.17, 0.17, 0.40, 0.42, 0.03, 0.5),
    "dmr4": (0.60, 0.35, 0.35, 0.15, 0.60, 0.00, 0.8),
    "dmr5": (0.95, 0.30, 0.30, 0.20, 0.90, 0.00, 0.7),
}


@pytest.mark.parametrize("name", BUILTIN_ROBOTS)
def test_builtin_profiles_match_the_paper_table(name):
    r = load_robot(name)
    e, m = r.embodiment, r.camera.mount
    assert (e.h_max, e.l1, e.l2, e.half_width, m.z_cam, m.x_cam, r.kinematics.v_max) == PAPER_TABLE[name]
    assert m.pitch == 0.0 and m.roll == 0.0
    assert r.rectify_with_imu == (name in ("dmr4", "dmr5"))
    assert "kinematics" in r.notes and "camera.intrinsics" in r.notes  # our choices are documented


@pytest.mark.parametrize("name", BUILTIN_ROBOTS)
def test_yaml_round_trip(tmp_path, name):
    r = load_robot(name)
    save_yaml(r, tmp_path / "robot.yaml")
    assert load_yaml(RobotProfile, tmp_path / "robot.yaml") == r
    assert load_robot(tmp_path / "robot.yaml") == r


def _write(tmp_path, data) -> str:
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (lambda d: d["embodiment"].update(h_max=-0.1), "embodiment.h_max = -0.1"),
        (lambda d: d["embodiment"].update(h_max=0.0), "embodiment.h_max = 0.0"),
        (lambda d: d["embodiment"].update(h_max=3.5), "embodiment.h_max = 3.5"),
        (lambda d: d["embodiment"].update(l1=-0.2), "embodiment.l1 = -0.2"),
        (lambda d: d["embodiment"].update(half_width=0), "embodiment.half_width = 0"),
        (lambda d: d["camera"]["intrinsics"].update(fx=0.0), "camera.intrinsics.fx = 0.0"),
        (lambda d: d["camera"]["intrinsics"].update(cx=900.0), "camera.intrinsics.cx = 900.0"),
        (lambda d: d["camera"]["intrinsics"].update(width=64.5), "camera.intrinsics.width = 64.5"),
        (lambda d: d["camera"]["mount"].update(z_cam=-1), "camera.mount.z_cam = -1"),
        (lambda d: d["kinematics"].update(w_max="fast"), "kinematics.w_max = 'fast'"),
        (lambda d: d["embodiment"].update(height=1.0), "unknown key(s) ['height']"),
        (lambda d: d.update(colour="red"), "unknown key(s) ['colour']"),
        (lambda d: d["embodiment"].pop("l2"), "embodiment.l2: missing required key"),
    ],
)
def test_invalid_profile_names_file_and_field(tmp_path, edit, needle):
    data = to_dict(load_robot("dmr4"))
    edit(data)
    path = _write(tmp_path, data)
    with pytest.raises(ConfigError) as err:
        load_robot(path)
    assert path in str(err.value) and needle in str(err.value)


def test_unreadable_and_unknown_profiles(tmp_path):
    with pytest.raises(ConfigError, match="not a built-in profile"):
        load_robot("dmr9")
    with pytest.raises(ConfigError, match="cannot read"):
        load_robot(tmp_path / "missing.yaml")
    (tmp_path / "broken.yaml").write_text("embodiment: [unclosed")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_robot(tmp_path / "broken.yaml")


def test_direct_construction_validates():
    with pytest.raises(ConfigError, match="h_max"):
        Embodiment(h_max=float("nan"), l1=0.1, l2=0.1, half_width=0.1)
    with pytest.raises(ConfigError, match="alpha_max"):
        KinematicLimits(v_max=1, w_max=1, a_max=1, alpha_max=-1)
    with pytest.raises(ConfigError, match="pitch"):
        CameraMount(z_cam=0.5, pitch=2.0)


def test_embodiment_geometry():
    e = Embodiment(h_max=0.6, l1=0.35, l2=0.25, half_width=0.15)
    assert e.perimeter == pytest.approx(2 * 0.6 + 4 * 0.15)
    corners = e.footprint_corners()
    assert corners[:, 0].max() == 0.35 and corners[:, 0].min() == -0.25
    assert corners[:, 1].max() == 0.15 and corners[:, 1].min() == -0.15


def test_intrinsics_from_matrix_and_errors():
    k = np.array([[500.0, 0, 319.5], [0, 510.0, 239.5], [0, 0, 1]])
    cam = PinholeCamera.from_matrix(k, 640, 480)
    np.testing.assert_array_equal(cam.matrix, k)
    with pytest.raises(ConfigError, match="skew"):
        PinholeCamera.from_matrix([[500, 1, 319.5], [0, 500, 239.5], [0, 0, 1]], 640, 480)
    with pytest.raises(ConfigError, match="cx"):
        PinholeCamera.from_matrix(k, 160, 120)  # K of a 640x480 camera does not fit a 160x120 image


def test_fov_of_a_centred_camera():
    cam = PinholeCamera.from_hfov(640, 480, math.radians(80))
    assert cam.hfov == pytest.approx(math.radians(80))
    assert cam.vfov == pytest.approx(2 * math.atan(240 / cam.fy))


def test_resize_and_crop_keep_rays():
    cam = PinholeCamera(640, 480, 500.0, 505.0, 320.3, 241.7)

    def ray(c: PinholeCamera, u: float, v: float) -> tuple[float, float]:
        return (u - c.cx) / c.fx, (v - c.cy) / c.fy

    small = cam.resized(160, 120)
    # The pixel-centre convention: the edge u = -0.5 stays the edge after resizing.
    assert ray(small, -0.5, -0.5) == pytest.approx(ray(cam, -0.5, -0.5))
    assert ray(small, 159.5, 119.5) == pytest.approx(ray(cam, 639.5, 479.5))
    crop = cam.cropped(100, 50, 300, 200)
    assert ray(crop, 10.0, 20.0) == pytest.approx(ray(cam, 110.0, 70.0))
    with pytest.raises(ConfigError, match="crop"):
        cam.cropped(500, 0, 300, 200)
