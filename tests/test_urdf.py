"""c_e and the camera mounting from URDFs the tests write: boxes, cylinders, spheres, a mesh, a legged robot."""

from __future__ import annotations

import math

import pytest

from agninav.cli import main
from agninav.config import load_robot
from agninav.errors import InputError

pytest.importorskip("yourdfpy")

WHEELED = """<?xml version="1.0"?>
<robot name="cart">
  <link name="base_link">
    <collision><origin xyz="0.05 0 0.15"/><geometry><box size="0.6 0.4 0.2"/></geometry></collision>
  </link>
  <link name="wheel_left">
    <collision><origin rpy="1.5707963 0 0"/><geometry><cylinder radius="0.1" length="0.05"/></geometry></collision>
  </link>
  <joint name="wheel_left_joint" type="continuous">
    <parent link="base_link"/><child link="wheel_left"/><origin xyz="0 0.225 0.1"/><axis xyz="0 1 0"/>
  </joint>
  <link name="mast"><collision><geometry><mesh filename="meshes/mast.stl"/></geometry></collision></link>
  <joint name="mast_joint" type="fixed"><parent link="base_link"/><child link="mast"/><origin xyz="-0.1 0 0.5"/></joint>
  <link name="camera_link"/>
  <joint name="camera_joint" type="fixed">
    <parent link="mast"/><child link="camera_link"/><origin xyz="0.1 0 0.2" rpy="0 0.2 0"/>
  </joint>
</robot>
"""

LEGGED = """<?xml version="1.0"?>
<robot name="dog">
  <link name="base_link"><collision><geometry><box size="0.5 0.24 0.12"/></geometry></collision></link>
  {legs}
  <link name="camera_optical_frame"/>
  <joint name="camera_joint" type="fixed">
    <parent link="base_link"/><child link="camera_optical_frame"/>
    <origin xyz="0.25 0 0.05" rpy="-1.5707963 0 -1.5707963"/>
  </joint>
</robot>
"""
LEG = """
  <link name="leg_{n}"><collision><origin xyz="0 0 -0.15"/><geometry><cylinder radius="0.03" length="0.3"/>
  </geometry></collision></link>
  <joint name="hip_{n}" type="revolute"><parent link="base_link"/><child link="leg_{n}"/>
    <origin xyz="{x} {y} 0"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <link name="foot_{n}"><collision><geometry><sphere radius="0.03"/></geometry></collision></link>
  <joint name="ankle_{n}" type="fixed"><parent link="leg_{n}"/><child link="foot_{n}"/><origin xyz="0 0 -0.3"/></joint>
"""


@pytest.fixture
def wheeled(tmp_path):
    import trimesh

    (tmp_path / "meshes").mkdir()
    trimesh.creation.box(extents=(0.1, 0.1, 0.4)).export(tmp_path / "meshes" / "mast.stl")
    path = tmp_path / "cart.urdf"
    path.write_text(WHEELED)
    return path


@pytest.fixture
def legged(tmp_path):
    legs = "".join(
        LEG.format(n=n, x=x, y=y) for n, (x, y) in enumerate([(0.2, 0.15), (0.2, -0.15), (-0.2, 0.15), (-0.2, -0.15)])
    )
    path = tmp_path / "dog.urdf"
    path.write_text(LEGGED.format(legs=legs))
    return path


def test_wheeled_robot_boxes_cylinders_and_a_mesh(wheeled):
    from agninav.urdf import embodiment_from_urdf

    r = embodiment_from_urdf(wheeled, "base_link", "camera_link")
    e, m = r.embodiment, r.mount
    # floor: the wheel bottom (z 0.1 - 0.1 = 0, its circle circumscribed: never higher); top: the mast mesh at 0.7
    assert 0.7 <= e.h_max <= 0.7 + 0.1 * (1 / math.cos(math.pi / 32) - 1) + 1e-6
    assert e.l1 == pytest.approx(0.35, abs=1e-6) and e.l2 == pytest.approx(0.25, abs=1e-6)
    # wheel outer face at y = 0.225 + 0.025; the cylinder's circle is circumscribed, never smaller
    assert e.half_width == pytest.approx(0.25, abs=1e-6)
    assert m.z_cam == pytest.approx(0.7, abs=1e-3) and m.x_cam == pytest.approx(0.0) and m.pitch == pytest.approx(0.2)
    assert "mast.stl" in r.provenance["h_max"] and "wheel_left" in r.provenance["floor"]
    padded = embodiment_from_urdf(wheeled, "base_link", "camera_link", margin_m=0.05).embodiment
    assert padded.h_max == pytest.approx(e.h_max + 0.05) and padded.half_width == pytest.approx(0.30)


def test_legged_robot_legs_outside_the_base_link_and_an_optical_frame(legged):
    from agninav.urdf import embodiment_from_urdf

    r = embodiment_from_urdf(legged, "base_link", "camera_optical_frame")
    e, m = r.embodiment, r.mount
    assert e.h_max == pytest.approx(0.06 + 0.33, abs=1e-6)  # body top 0.06 above the base, feet 0.33 below
    assert e.l1 == pytest.approx(0.25) and e.half_width == pytest.approx(0.15 + 0.03, abs=2e-3)
    assert m.z_cam == pytest.approx(0.38) and m.pitch == pytest.approx(0.0, abs=1e-6)
    assert "foot_" in r.provenance["floor"]
    bent = embodiment_from_urdf(legged, "base_link", "camera_optical_frame", joints={f"hip_{n}": 0.5 for n in range(4)})
    assert bent.embodiment.h_max < e.h_max  # legs swung forward: the body stands lower


def test_command_writes_a_loadable_profile_and_reports_the_derivation(wheeled, tmp_path, capsys):
    out = tmp_path / "cart.yaml"
    assert main(["robot", "from-urdf", str(wheeled), "--camera-link", "camera_link", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| H_max | 0.700 |" in text and "mast.stl" in text
    profile = load_robot(out)
    assert profile.name == "cart" and profile.embodiment.l1 == pytest.approx(0.35)
    assert profile.kinematics == load_robot("dmr1").kinematics and "copied from dmr1" in profile.notes["kinematics"]


def test_bad_urdfs_are_clear_errors(wheeled, tmp_path, capsys):
    from agninav.urdf import embodiment_from_urdf

    with pytest.raises(InputError, match="no camera link 'cam'.*links"):
        embodiment_from_urdf(wheeled, "base_link", "cam")
    with pytest.raises(InputError, match="no movable joints"):
        embodiment_from_urdf(wheeled, "base_link", "camera_link", joints={"elbow": 1.0})
    broken = tmp_path / "broken.urdf"
    broken.write_text("this is not XML")
    with pytest.raises(InputError, match="not a readable URDF"):
        embodiment_from_urdf(broken, "base_link", "base_link")
    empty = tmp_path / "empty.urdf"
    empty.write_text("<robot name='x'><link name='base_link'/></robot>")
    with pytest.raises(InputError, match="no link has collision geometry"):
        embodiment_from_urdf(empty, "base_link", "base_link")
    (tmp_path / "meshes" / "mast.stl").unlink()
    with pytest.raises(InputError, match="mast.stl.*not found"):
        embodiment_from_urdf(wheeled, "base_link", "camera_link")
    sideways = tmp_path / "sideways.urdf"
    sideways.write_text(
        WHEELED.replace('rpy="0 0.2 0"', f'rpy="0 0 {math.pi / 2}"').replace("meshes/mast.stl", "m.stl")
    )
    import trimesh

    trimesh.creation.box(extents=(0.1, 0.1, 0.4)).export(tmp_path / "m.stl")
    with pytest.raises(InputError, match="to the side"):
        embodiment_from_urdf(sideways, "base_link", "camera_link")
    assert main(["robot", "from-urdf", str(wheeled), "--joint", "wheel_left_joint", "--out", "x.yaml"]) == 2
    assert "KEY=VALUE" in capsys.readouterr().err
