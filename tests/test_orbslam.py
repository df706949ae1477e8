"""The ORB-SLAM3 baseline's parts: the project's ORB vocabulary (DBoW2 text format) and the ORB-SLAM3 tracker.

The tracker tests need the optional extra (``pip install -e '.[orbslam]'``) and MuJoCo, and skip without them.
Their bounds come from runs of this file (960x720, training scene room-5, 75 frames at 15 Hz, 0.25 m/s with a
0.15 rad/s turn, 1.15 m of path): monocular ORB-SLAM3 with the project's k=10, L=3 vocabulary initialised at
frame 5 in 3 of 3 runs, tracked 67-70 of the 75 frames and had 3.8-6.7 mm RMSE after a similarity alignment;
RGB-D tracked 75 of 75 frames with 5.4 mm RMSE (rigid alignment). The bounds below leave about 2x margin.
ORB-SLAM3 is multi-threaded and not deterministic. At 640x480 the same drive gave 20 mm (monocular), and with
ORB-SLAM3's example FAST thresholds (20/7) no monocular map initialised at either size.
"""

from __future__ import annotations

import math
import os
import sys
import time

import numpy as np
import pytest

from agninav.baselines.orb_vocabulary import (
    Vocabulary,
    VocabularyConfig,
    build_from_renders,
    build_vocabulary,
    full_tree_nodes,
    hamming,
    orb_descriptors,
    vocabulary_path,
)
from agninav.baselines.orbslam import (
    OrbSlamConfig,
    OrbSlamUnavailableError,
    TrackState,
    check_vocabulary_file,
    import_pyorbslam3,
    settings_yaml,
    umeyama,
)
from agninav.config import CalibratedCamera, CameraMount, Embodiment, PinholeCamera
from agninav.errors import ConfigError, InputError

os.environ.setdefault("MUJOCO_GL", "egl")  # as agninav.sim.render does, before importorskip("mujoco") loads it


def _clustered_descriptors(n_images: int, per_image: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (per_image, 32), dtype=np.uint8) for _ in range(n_images)]


# --- vocabulary -------------------------------------------------------------------------------------------


def test_vocabulary_text_round_trip_has_the_full_tree(tmp_path):
    k, levels = 5, 3
    per_image = _clustered_descriptors(20, 250, seed=1)  # 5000 distinct descriptors: every node splits
    vocabulary = build_vocabulary(per_image, k, levels, seed=0)
    assert vocabulary.n_nodes == full_tree_nodes(k, levels) == 5 + 25 + 125
    assert vocabulary.n_words == k**levels
    path = tmp_path / "voc.txt"
    vocabulary.save_text(path)
    text = path.read_text()
    lines = text.split("\n")
    assert lines[0] == f"{k} {levels} 0 0"  # L1 scoring, tf-idf weighting, as ORBvoc.txt
    assert not text.endswith("\n")  # DBoW2's loader would read a spurious node from a trailing newline
    assert len(lines) == 1 + vocabulary.n_nodes
    assert all(len(line.split()) == 35 for line in lines[1:])
    back = Vocabulary.load_text(path)
    assert (back.k, back.levels, back.n_nodes, back.n_words) == (k, levels, vocabulary.n_nodes, k**levels)
    np.testing.assert_array_equal(back.parents, vocabulary.parents)
    np.testing.assert_array_equal(back.is_leaf, vocabulary.is_leaf)
    np.testing.assert_array_equal(back.descriptors, vocabulary.descriptors)
    np.testing.assert_allclose(back.weights, vocabulary.weights, rtol=1e-8)
    # Parents precede children, and leaves sit at depth L.
    assert np.all(back.parents[1:] < np.arange(1, len(back.parents)))
    depth = np.zeros(len(back.parents), int)
    for node in range(1, len(back.parents)):
        depth[node] = depth[back.parents[node]] + 1
    assert set(depth[back.is_leaf]) == {levels}


def test_vocabulary_is_seeded_and_words_are_nearest_leaves():
    per_image = _clustered_descriptors(6, 200, seed=2)
    a = build_vocabulary(per_image, 4, 2, seed=3)
    b = build_vocabulary(per_image, 4, 2, seed=3)
    np.testing.assert_array_equal(a.descriptors, b.descriptors)
    words = a.words_of(per_image[0])
    assert np.all(a.is_leaf[words])
    # idf weights: ln(N / N_i) > 0 for words seen in some but not all images, 0 for inner nodes.
    assert np.all(a.weights[~a.is_leaf] == 0)
    assert np.all((a.weights[a.is_leaf] >= 0) & (a.weights[a.is_leaf] <= math.log(6) + 1e-12))
    # A leaf's centre is the k-majority of its members: no member is farther from it than from a sibling's
    # centre on the first level (descent is greedy, as in DBoW2).
    children = a.children()
    top = children[0][children[0] >= 0]
    d = hamming(per_image[0], a.descriptors[top])
    first_level = top[np.argmin(d, axis=1)]
    ancestors = a.parents[words]
    np.testing.assert_array_equal(ancestors, first_level)


def test_vocabulary_with_few_descriptors_and_bad_input(tmp_path):
    few = [np.arange(7 * 32, dtype=np.uint8).reshape(7, 32)]
    vocabulary = build_vocabulary(few, 10, 3)
    assert vocabulary.n_nodes == vocabulary.n_words == 7  # one leaf per descriptor under the root
    with pytest.raises(InputError, match="uint8"):
        build_vocabulary([np.zeros((4, 32), np.int32)])
    with pytest.raises(InputError, match="no descriptors"):
        build_vocabulary([np.zeros((0, 32), np.uint8)])
    with pytest.raises(ConfigError, match="k = 21"):
        build_vocabulary(few, 21, 3)
    bad = tmp_path / "bad.txt"
    bad.write_text("10 6 0 0\n0 1 1 2 3\n")
    with pytest.raises(InputError, match="35 fields"):
        Vocabulary.load_text(bad)
    bad.write_text("10 6 0 0\n3 1 " + "0 " * 32 + "0.5")
    with pytest.raises(InputError, match="earlier node"):
        Vocabulary.load_text(bad)
    bad.write_text("30 6 0 0\n")
    with pytest.raises(InputError, match="DBoW2 needs"):
        Vocabulary.load_text(bad)
    with pytest.raises(ConfigError, match="levels"):
        VocabularyConfig(levels=11)


def test_vocabulary_path_prefers_the_environment(tmp_path, monkeypatch):
    upstream = tmp_path / "ORBvoc.txt"
    upstream.write_text("10 6  0 0\n")
    monkeypatch.setenv("PYORBSLAM3_VOCAB", str(upstream))
    assert vocabulary_path(tmp_path / "cache") == upstream
    monkeypatch.setenv("PYORBSLAM3_VOCAB", str(tmp_path / "missing.txt"))
    with pytest.raises(ConfigError, match="PYORBSLAM3_VOCAB"):
        vocabulary_path(tmp_path / "cache")
    assert check_vocabulary_file(upstream) == upstream  # the upstream header has a double space
    not_a_vocabulary = tmp_path / "x.txt"
    not_a_vocabulary.write_text("hello world\n")
    with pytest.raises(ConfigError, match="DBoW2"):
        check_vocabulary_file(not_a_vocabulary)
    with pytest.raises(ConfigError, match="no such file"):
        check_vocabulary_file(tmp_path / "missing.txt")


def test_vocabulary_from_renders_of_training_scenes(tmp_path):
    pytest.importorskip("mujoco")
    config = VocabularyConfig(k=10, levels=3, scenes=3, views_per_scene=4, width=320, height=240, seed=1)
    start = time.perf_counter()
    vocabulary = build_from_renders(config)
    assert time.perf_counter() - start < 60.0
    assert 10 < vocabulary.n_words <= 10**3
    assert vocabulary.n_nodes <= full_tree_nodes(10, 3)
    path = tmp_path / "voc.txt"
    vocabulary.save_text(path)
    assert Vocabulary.load_text(path).n_nodes == vocabulary.n_nodes


def test_orb_descriptors_of_blank_and_bad_images():
    out = orb_descriptors([np.zeros((120, 160), np.uint8), np.zeros((120, 160, 3), np.uint8)])
    assert [d.shape for d in out] == [(0, 32), (0, 32)]
    with pytest.raises(InputError, match="uint8"):
        orb_descriptors([np.zeros((120, 160), np.float32)])


# --- tracker without ORB-SLAM3 ----------------------------------------------------------------------------


def test_missing_extra_names_the_install_command(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyorbslam3", None)  # makes `import pyorbslam3` fail
    with pytest.raises(OrbSlamUnavailableError, match=r"pip install -e '\.\[orbslam\]'"):
        import_pyorbslam3()


def test_settings_file_from_the_camera():
    camera = CalibratedCamera(PinholeCamera.from_hfov(640, 480, math.radians(80)), CameraMount(z_cam=0.42))
    text = settings_yaml(camera, OrbSlamConfig(fps=20))
    assert text.startswith("%YAML:1.0\n")
    for key in (
        f"Camera1.fx: {camera.intrinsics.fx:.6f}",
        "Camera1.cx: 319.500000",
        "Camera.width: 640",
        "Camera.height: 480",
        "Camera.fps: 20",
        "ORBextractor.nFeatures: 1000",
        "Viewer.KeyFrameSize",
    ):
        assert key in text
    assert "RGBD.DepthMapFactor" not in text
    assert "RGBD.DepthMapFactor: 1.0" in settings_yaml(camera, OrbSlamConfig(mode="rgbd"))
    with pytest.raises(ConfigError, match="mode"):
        OrbSlamConfig(mode="stereo")
    with pytest.raises(ConfigError, match="min_fast"):
        OrbSlamConfig(ini_fast=5, min_fast=7)


def test_umeyama_recovers_a_similarity():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(50, 3))
    angle = 0.7
    rot = np.array([[math.cos(angle), -math.sin(angle), 0], [math.sin(angle), math.cos(angle), 0], [0, 0, 1]])
    dst = 2.5 * src @ rot.T + np.array([1.0, -2.0, 0.5])
    s, r, t = umeyama(src, dst)
    assert s == pytest.approx(2.5)
    np.testing.assert_allclose(r, rot, atol=1e-9)
    np.testing.assert_allclose(t, [1.0, -2.0, 0.5], atol=1e-9)
    with pytest.raises(InputError):
        umeyama(src[:2], dst[:2])


# --- ORB-SLAM3 on a rendered sequence ---------------------------------------------------------------------

SEQ_W, SEQ_H, SEQ_FPS, SEQ_FRAMES = 960, 720, 15, 75
SEQ_SPEED_MPS, SEQ_TURN_RADPS = 0.25, 0.15
SEQ_SCENE = (5, "room")  # a training scene: seed below 2**31


@pytest.fixture(scope="module")
def sequence():
    """(camera, frames of (rgb, depth, true camera position in the world)) of a slow drive through a scene."""
    pytest.importorskip("mujoco")
    from agninav.geometry import optical_to_base
    from agninav.sim.collision import CollisionWorld, Pose2D, integrate
    from agninav.sim.generate import generate_scene
    from agninav.sim.render import SceneRenderer

    camera = CalibratedCamera(PinholeCamera.from_hfov(SEQ_W, SEQ_H, math.radians(80)), CameraMount(z_cam=0.42))
    scene = generate_scene(*SEQ_SCENE)
    world = CollisionWorld(scene)
    rng = np.random.default_rng(0)
    probe = Embodiment(h_max=0.5, l1=0.3, l2=0.3, half_width=0.3)
    x0, y0, x1, y1 = scene.bounds
    best = (-1.0, None)
    for _ in range(400):  # the free start with the longest clear view ahead
        pose = Pose2D(rng.uniform(x0 + 0.5, x1 - 0.5), rng.uniform(y0 + 0.5, y1 - 0.5), rng.uniform(-math.pi, math.pi))
        if not world.collides(pose, probe):
            ahead = world.ray_cast((pose.x, pose.y), np.array([pose.yaw]), (0.0, 0.9))[0][0]
            best = max(best, (ahead, pose), key=lambda b: b[0])
    pose = best[1]
    frames = []
    with SceneRenderer(SEQ_W, SEQ_H) as renderer:
        renderer.set_scene(scene)
        for i in range(SEQ_FRAMES):
            view = renderer.render(camera, pose, np.random.default_rng([1, i]))
            c, s = math.cos(pose.yaw), math.sin(pose.yaw)
            world_base = np.array([[c, -s, 0, pose.x], [s, c, 0, pose.y], [0, 0, 1, 0], [0, 0, 0, 1]])
            frames.append((view.rgb, view.depth, (world_base @ optical_to_base(camera.mount))[:3, 3]))
            pose = integrate(pose, SEQ_SPEED_MPS, SEQ_TURN_RADPS, 1.0 / SEQ_FPS)
    return camera, frames


@pytest.fixture(scope="module")
def project_vocabulary(tmp_path_factory):
    """The project's own small vocabulary (k=10, L=3) from renders of training scenes (never $PYORBSLAM3_VOCAB)."""
    pytest.importorskip("mujoco")
    path = tmp_path_factory.mktemp("vocabulary") / "orbvoc.txt"
    build_from_renders(VocabularyConfig(k=10, levels=3, scenes=4, views_per_scene=8, seed=0)).save_text(path)
    return path


def _aligned_rmse(estimated: np.ndarray, truth: np.ndarray, with_scale: bool) -> float:
    s, r, t = umeyama(estimated, truth, with_scale)
    return float(np.sqrt(np.mean(np.sum((s * estimated @ r.T + t - truth) ** 2, axis=1))))


@pytest.mark.slow
def test_monocular_orbslam3_tracks_a_rendered_drive(sequence, project_vocabulary):
    pytest.importorskip("pyorbslam3")
    from agninav.baselines.orbslam import OrbSlamTracker

    camera, frames = sequence
    states, estimated, truth = [], [], []
    with OrbSlamTracker(camera, project_vocabulary, OrbSlamConfig(fps=SEQ_FPS)) as tracker:
        for i, (rgb, _, position) in enumerate(frames):
            if i == 50:
                tracker.localization_mode(True)  # the rest against the map built so far
            state, pose = tracker.track(rgb, i / SEQ_FPS)
            states.append(state)
            if state is TrackState.OK:
                assert pose.shape == (4, 4) and np.allclose(pose[3], [0, 0, 0, 1])
                estimated.append(pose[:3, 3])
                truth.append(position)
            elif state is TrackState.NOT_INITIALISED:
                assert pose is None
        # A blank view has no features: the track is lost, first "recently lost" with a predicted pose, then
        # (the tracker's 3 s timeout, as ORB-SLAM3 has it while mapping) lost without one.
        t0 = len(frames) / SEQ_FPS
        blank = np.full_like(frames[0][0], 128)
        lost = [tracker.track(blank, t0 + j / SEQ_FPS) for j in range(int(4.5 * SEQ_FPS))]
        lost_states = [state for state, _ in lost]
        assert all((p is None) == (s is TrackState.LOST) for s, p in lost)
        tracker.localization_mode(False)
        tracker.reset()
        after_reset, pose = tracker.track(frames[0][0], t0 + 7.0)
    first_ok = states.index(TrackState.OK)
    ok = sum(s is TrackState.OK for s in states)
    rmse = _aligned_rmse(np.array(estimated), np.array(truth), with_scale=True)
    print(f"monocular: first OK frame {first_ok}, {ok}/{len(states)} OK, RMSE {rmse * 1000:.1f} mm")
    assert first_ok <= 20
    assert ok >= 50
    assert rmse < 0.015
    assert TrackState.OK not in lost_states
    # The drive's last frames, facing a wall, may already be "recently lost": the timeout can come before 3 s.
    assert lost_states[:SEQ_FPS] == [TrackState.RECENTLY_LOST] * SEQ_FPS
    assert set(lost_states[3 * SEQ_FPS + 1 :]) == {TrackState.LOST}
    assert after_reset is TrackState.NOT_INITIALISED and pose is None


@pytest.mark.slow
def test_rgbd_orbslam3_tracks_in_metres(sequence, project_vocabulary):
    pytest.importorskip("pyorbslam3")
    from agninav.baselines.orbslam import OrbSlamTracker

    camera, frames = sequence
    estimated, truth = [], []
    with OrbSlamTracker(camera, project_vocabulary, OrbSlamConfig(mode="rgbd", fps=SEQ_FPS)) as tracker:
        with pytest.raises(InputError, match="depth"):
            tracker.track(frames[0][0], 0.0)
        for i, (rgb, depth, position) in enumerate(frames):
            state, pose = tracker.track(rgb, i / SEQ_FPS, depth)
            if state is TrackState.OK:
                estimated.append(pose[:3, 3])
                truth.append(position)
        with pytest.raises(InputError, match="time_s"):
            tracker.track(frames[0][0], 0.0, frames[0][1])
    rmse = _aligned_rmse(np.array(estimated), np.array(truth), with_scale=False)
    print(f"rgbd: {len(estimated)}/{len(frames)} OK, RMSE {rmse * 1000:.1f} mm")
    assert len(estimated) >= 70
    assert rmse < 0.012
