"""MuJoCo rendering against exact ray casting, and synthetic datasets: determinism and resume."""

from __future__ import annotations

import filecmp
import itertools
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from agninav.config import CalibratedCamera, CameraMount, PinholeCamera
from agninav.data.format import Dataset
from agninav.data.sample import Box, ray_cast
from agninav.labels import OBSTACLE, column_min
from agninav.reference import nearest_in_band
from agninav.sim.collision import CollisionWorld, Pose2D
from agninav.sim.render import SEGMENT_FLOOR, SceneRenderer
from agninav.sim.scene import Primitive, Scene
from agninav.sim.synth import SynthConfig, synthesize

W, H = 160, 120


@pytest.fixture(scope="module")
def renderer():
    with SceneRenderer(W, H, max_boxes=16, max_cylinders=4) as r:
        yield r


def camera(z_cam: float = 0.6, pitch: float = 0.0) -> CalibratedCamera:
    return CalibratedCamera(PinholeCamera.from_hfov(W, H, math.radians(80)), CameraMount(z_cam=z_cam, pitch=pitch))


def boxes_scene(*boxes: tuple[str, str, tuple, tuple]) -> tuple[Scene, tuple[Box, ...]]:
    """The same axis-aligned boxes as a Scene (for MuJoCo) and as sample Boxes (for exact ray casting)."""
    prims, exact = [], []
    for name, hazard, lo, hi in boxes:
        size = tuple(h - lo_ for lo_, h in zip(lo, hi, strict=True))
        prims.append(Primitive(name, "box", name, hazard, (lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2], size))
        exact.append(Box(name, hazard, lo, hi, (0, 0, 0)))
    return Scene("test", "room", 0, (-1.0, -5.0, 9.0, 5.0), 2.5, tuple(prims)), tuple(exact)


ROOM = (
    ("front", "ordinary", (6.0, -6.0, 0.0), (6.2, 6.0, 2.5)),
    ("left", "ordinary", (-2.0, 4.0, 0.0), (6.2, 4.2, 2.5)),
    ("right", "ordinary", (-2.0, -4.2, 0.0), (6.2, -4.0, 2.5)),
    ("ceiling", "overhanging", (-2.0, -6.0, 2.5), (6.2, 6.0, 2.6)),
)


def test_depth_of_a_wall_at_a_known_distance(renderer):
    scene, _ = boxes_scene(("wall", "ordinary", (2.0, -5.0, 0.0), (2.1, 5.0, 2.5)), *ROOM)
    renderer.set_scene(scene)
    view = renderer.render(camera(), Pose2D(0.0, 0.0, 0.0))
    wall = view.segment == 2
    assert wall.mean() > 0.4
    np.testing.assert_allclose(view.depth[wall], 2.0, atol=2e-3)  # z-depth: the same at every pixel


def test_depth_mask_and_segments_match_exact_ray_casting(renderer):
    scene, exact = boxes_scene(
        ("box", "ordinary", (1.5, 0.3, 0.0), (2.0, 0.9, 0.5)),
        ("top", "overhanging", (2.5, -1.2, 0.70), (3.3, -0.4, 0.74)),
        ("cable", "low-lying", (1.2, -1.0, 0.0), (1.25, 0.0, 0.03)),
        *ROOM,
    )
    renderer.set_scene(scene)
    for cam, pose in ((camera(0.6), Pose2D(0.0, 0.0, 0.0)), (camera(0.9, pitch=0.15), Pose2D(0.2, 0.1, 0.0))):
        view = renderer.render(cam, pose)
        world_cam = CalibratedCamera(
            cam.intrinsics, CameraMount(z_cam=cam.mount.z_cam, x_cam=0.0, pitch=cam.mount.pitch)
        )
        shifted = tuple(_moved(b, pose) for b in exact)
        depth, hit, _ = ray_cast(world_cam, shifted)
        agree = (view.segment.astype(int) - 1) == hit  # segment 1 = floor = hit 0, 2 + i = hit 1 + i
        assert agree.mean() > 0.99  # differences only on edge pixels
        assert ((view.segment == SEGMENT_FLOOR) == (hit == 0)).mean() > 0.99
        both = agree & np.isfinite(depth)
        assert np.median(np.abs(view.depth[both] - depth[both])) < 1e-3


def _moved(box: Box, pose: Pose2D) -> Box:
    """The box in the frame of a robot at ``pose`` (yaw 0: a shift keeps boxes axis-aligned)."""
    assert pose.yaw == 0.0
    shift = np.array([pose.x, pose.y, 0.0])
    return Box(box.name, box.hazard, tuple(np.subtract(box.lo, shift)), tuple(np.subtract(box.hi, shift)), box.rgb)


def test_a_known_corner_projects_where_the_intrinsics_say(renderer):
    corner = np.array([2.0, -0.3, 0.8])  # the top-left-front corner of a box, base frame
    scene, _ = boxes_scene(("box", "ordinary", (2.0, -0.3, 0.0), (2.5, 0.5, 0.8)), *ROOM)
    renderer.set_scene(scene)
    cam = camera(0.6)
    view = renderer.render(cam, Pose2D(0.0, 0.0, 0.0))
    k = cam.intrinsics
    u = k.cx + k.fx * (-corner[1]) / corner[0]
    v = k.cy + k.fy * (cam.mount.z_cam - corner[2]) / corner[0]
    iu, iv = round(u), round(v)
    assert view.segment[iv + 2, iu - 2] == 2  # inside the box face, below-left of the corner
    assert view.segment[iv - 2, iu - 2] != 2 and view.segment[iv + 2, iu + 2] != 2


def test_labels_from_rendered_depth_agree_with_the_collision_world(renderer):
    scene, _ = boxes_scene(
        ("box", "ordinary", (1.5, 0.3, 0.0), (2.0, 0.9, 0.5)),
        ("bar", "overhanging", (2.5, -1.5, 0.5), (2.6, -0.3, 0.55)),
        *ROOM,
    )
    renderer.set_scene(scene)
    cam = camera(0.6)
    view = renderer.render(cam, Pose2D(0.0, 0.0, 0.0))
    world = CollisionWorld(scene)
    k = cam.intrinsics
    for h_max in (0.3, 0.6):
        labels = column_min(view.depth, view.ground_mask, cam, h_max, r_max=8.0)
        angles = np.arctan2(-(np.arange(W) - k.cx) / k.fx, 1.0)
        ranges, _ = world.ray_cast((0.0, 0.0), angles, (0.0, h_max))
        forward = ranges * np.cos(angles)
        obstacle = labels.state == OBSTACLE
        assert obstacle.mean() > 0.95
        close = np.abs(labels.z[obstacle] - forward[obstacle]) < 0.02
        assert close.mean() > 0.97  # all but edge columns, where a pixel straddles two objects


def _synth(out, **kw) -> SynthConfig:
    options = {"scenes": 2, "frames_per_scene": 3, "width": 48, "height": 36, "seed": 5, "workers": 1}
    return SynthConfig(out=str(out), **{**options, **kw})


def _same_dataset(a, b) -> bool:
    files_a = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file() and p.name != "dataset.yaml")
    files_b = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file() and p.name != "dataset.yaml")
    return files_a == files_b and all(filecmp.cmp(a / f, b / f, shallow=False) for f in files_a)


def test_same_seed_gives_byte_identical_frames(tmp_path):
    synthesize(_synth(tmp_path / "a"), progress=False)
    synthesize(_synth(tmp_path / "b", pitch_std_deg=0.0), progress=False)
    assert _same_dataset(tmp_path / "a", tmp_path / "b")
    dataset = Dataset(tmp_path / "a")
    assert len(dataset) == 6 and dataset.frame(dataset.frame_ids[0]).segment is not None
    assert sorted({round(dataset.info(f).camera.mount.z_cam, 2) for f in dataset.frame_ids}) == [0.42, 0.6, 0.9]


def test_resume_after_a_killed_run_gives_the_same_dataset(tmp_path):
    synthesize(_synth(tmp_path / "reference"), progress=False)
    code = (
        "from agninav.sim.synth import SynthConfig, synthesize; "
        f"synthesize(SynthConfig(out={str(tmp_path / 'run')!r}, scenes=2, frames_per_scene=3, width=48, "
        "height=36, seed=5, workers=1), progress=False)"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], env={**os.environ, "PYTHONHASHSEED": "0"})
    frames = tmp_path / "run" / "frames"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (frames.is_dir() and any(frames.iterdir())):
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    # Simulate the worst moment too: a frame whose images exist but whose JSON was never written.
    (tmp_path / "run" / "rgb").mkdir(parents=True, exist_ok=True)
    (tmp_path / "run" / "rgb" / "s00001-junk_f000.png").write_bytes(b"partial")
    # And the temporary file of a write the kill cut short, which it may leave at any moment.
    (tmp_path / "run" / "rgb" / ".s00001-junk_f001.png.x1y2z3.tmp").write_bytes(b"partial")
    counts = synthesize(_synth(tmp_path / "run"), resume=True, progress=False)
    assert counts["frames"] == 6 and counts["written"] + counts["skipped"] == 6
    (tmp_path / "run" / "rgb" / "s00001-junk_f000.png").unlink()
    assert _same_dataset(tmp_path / "reference", tmp_path / "run")


def test_drives_follow_their_commanded_motion_and_record_noisy_odometry(tmp_path):
    from agninav.sim.collision import integrate

    config = _synth(tmp_path / "drives", sequence_length=4, sequence_dt_s=0.25, frames_per_scene=8)
    synthesize(config, progress=False)
    dataset = Dataset(tmp_path / "drives")
    drives: dict[str, list] = {}
    for fid in dataset.frame_ids:
        extra = dataset.info(fid).extra
        drives.setdefault(extra["sequence"]["id"], []).append(extra)
    assert len(drives) == 4 and all(len(d) == 4 for d in drives.values())
    moved, odometry_error = 0.0, []
    for frames in drives.values():
        assert [f["sequence"]["index"] for f in frames] == [0, 1, 2, 3]
        assert [f["sequence"]["time_s"] for f in frames] == [0.0, 0.25, 0.5, 0.75]
        assert frames[0]["sequence"]["odometry"] == frames[0]["pose"]  # the odometry frame starts at the start pose
        for a, b in itertools.pairwise(frames):
            v, w = a["sequence"]["velocity"]
            expected = integrate(Pose2D(*a["pose"]), v, w, 0.25)
            assert np.allclose([expected.x, expected.y, expected.yaw], b["pose"], atol=1e-9)
            moved += math.hypot(b["pose"][0] - a["pose"][0], b["pose"][1] - a["pose"][1])
        last = frames[-1]
        odometry_error.append(math.hypot(*(np.subtract(last["sequence"]["odometry"][:2], last["pose"][:2]))))
    assert moved > 0.3  # the robots drive, not only turn
    assert 0.0 < max(odometry_error) < 0.1  # 3 % noise over < 1 m
    with pytest.raises(Exception, match="multiple of sequence_length"):
        SynthConfig(out="x", frames_per_scene=10, sequence_length=4)


def test_bad_synth_options_are_clear_errors():
    from agninav.errors import ConfigError

    with pytest.raises(ConfigError, match="camera height 3.0 m is impossible"):
        SynthConfig(out="x", camera_heights=(0.42, 3.0))
    with pytest.raises(ConfigError, match="camera height 0.05 m"):
        SynthConfig(out="x", camera_heights=(0.05,))
    with pytest.raises(ConfigError, match="unknown \\['castle'\\]"):
        SynthConfig(out="x", layouts=("room", "castle"))


def test_a_missing_gl_back_end_names_what_to_install():
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    code = "from agninav.sim.render import SceneRenderer; SceneRenderer(32, 32)"
    result = subprocess.run(
        [sys.executable, "-c", code], env={**env, "MUJOCO_GL": "glx"}, capture_output=True, text=True, timeout=120
    )
    assert result.returncode != 0
    assert "RenderError" in result.stderr and "MUJOCO_GL=glx" in result.stderr
    assert "libegl1 libopengl0 libgl1-mesa-dri" in result.stderr


@pytest.mark.parametrize(("pitch_deg", "roll_deg"), [(15.0, 0.0), (35.0, 0.0), (35.0, 5.0)])
def test_labels_of_a_pitched_camera_hold_what_the_level_one_sees_and_the_near_field(renderer, pitch_deg, roll_deg):
    # A level camera at 0.6 m with this 60 deg vertical field of view sees the floor from 0.95 m on: the low box
    # 0.5 m ahead is below its image. The camera at the same place pitched down sees it.
    scene, _ = boxes_scene(
        ("near", "low-lying", (0.5, -0.6, 0.0), (0.7, 0.2, 0.1)),
        ("box", "ordinary", (1.6, 0.3, 0.0), (2.0, 0.9, 0.5)),
        ("bar", "overhanging", (2.5, -1.5, 0.5), (2.6, -0.3, 0.55)),
        *ROOM,
    )
    renderer.set_scene(scene)
    world = CollisionWorld(scene)
    level = camera(0.6)
    mount = CameraMount(z_cam=0.6, pitch=math.radians(pitch_deg), roll=math.radians(roll_deg))
    pitched = CalibratedCamera(level.intrinsics, mount)
    level_view = renderer.render(level, Pose2D(0.0, 0.0, 0.0))
    pitched_view = renderer.render(pitched, Pose2D(0.0, 0.0, 0.0))
    k = level.intrinsics
    angles = np.arctan2(-(np.arange(W) - k.cx) / k.fx, 1.0)
    near_columns = np.abs(world.ray_cast((0.0, 0.0), angles, (0.0, 0.1))[0] * np.cos(angles) - 0.5) < 0.01
    assert near_columns.sum() > 20
    for h_max in (0.3, 0.6):
        forward = world.ray_cast((0.0, 0.0), angles, (0.0, h_max))[0] * np.cos(angles)
        level_labels = column_min(level_view.depth, level_view.ground_mask, level, h_max, r_max=8.0)
        labels = column_min(pitched_view.depth, pitched_view.ground_mask, pitched, h_max, r_max=8.0)
        # Level-frame columns are the same azimuths for both (same f_x, c_x, width).
        assert labels.z.shape == level_labels.z.shape
        obstacle = labels.state == OBSTACLE
        # 3 cm, and 1 % beyond 3 m, where the rendered depth's own precision is a few centimetres.
        right = obstacle & (np.abs(labels.z - forward) <= 0.03 + 0.01 * np.maximum(forward - 3.0, 0.0))
        # Every column of the near box is held at its range; the level camera's labels miss them.
        assert right[near_columns].all()
        level_near = (level_labels.state == OBSTACLE) & (np.abs(level_labels.z - 0.5) <= 0.03)
        assert not level_near[near_columns].any()
        # Where the level camera sees an obstacle and the near box is not in front, both agree.
        both = (level_labels.state == OBSTACLE) & obstacle & ~near_columns
        assert both.sum() >= 20
        tolerance = 0.03 + 0.01 * np.maximum(level_labels.z[both] - 3.0, 0.0)
        # but at the edges of objects, where a pixel of either camera straddles two
        assert (np.abs(labels.z[both] - level_labels.z[both]) > tolerance).sum() <= 2
        # Every column where the pitched camera saw an in-band point is an obstacle at the right range, but for
        # a straddling edge column or two.
        seen = np.isfinite(nearest_in_band(pitched_view.depth, pitched_view.ground_mask, pitched, h_max))
        assert obstacle[seen].all()
        assert (seen & ~right).sum() <= 2, np.flatnonzero(seen & ~right)
