"""The multi-frame I2S: plane-sweep geometry, the exact single-frame fallback, growing a model, the keyframe
predictor, ONNX, drives as training samples, and the evaluation's motion ablations."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import torch

from agninav.data.format import Dataset
from agninav.errors import InputError
from agninav.perception.checkpoint import load_grown_state, save_model
from agninav.perception.config import I2SConfig
from agninav.perception.data import HeightSampler, ScanSamples
from agninav.perception.model import I2S
from agninav.perception.predict import I2SPredictor, export_onnx
from agninav.perception.stereo import PlaneSweep, relative_pose
from agninav.perception.train import forward_batch, scan_losses
from test_perception import HEIGHT, WIDTH, _camera_tensor, tiny_config
from test_perception import sample_data as sample_data  # a fixture of that module, used here too


def motion_config(**overrides) -> I2SConfig:
    return tiny_config(head="columns", conditioning="height-bins", history=2, **overrides)


def test_relative_pose_is_the_earlier_camera_in_the_current_cameras_frame():
    # The robot drove 0.5 m along +y of the odometry frame facing +y: the earlier camera is 0.5 m behind it.
    earlier, current = np.array([1.0, 2.0, math.pi / 2]), np.array([1.0, 2.5, math.pi / 2])
    assert np.allclose(relative_pose(earlier, current), [-0.5, 0.0, 0.0], atol=1e-7)
    # Turned 90 deg left in place: the earlier camera looks to the current one's right (yaw -90 deg).
    assert np.allclose(relative_pose(np.zeros(3), np.array([0.0, 0.0, math.pi / 2])), [0, 0, -math.pi / 2], atol=1e-7)


@pytest.mark.parametrize("pose", [(-0.3, 0.0, 0.0), (-0.25, 0.12, 0.0), (-0.2, -0.1, 0.0)])
def test_the_plane_sweep_finds_the_depth_of_a_textured_plane_from_motion(pose):
    """A textured fronto-parallel plane at one hypothesis' depth, seen by a camera that moved (forward, sideways):
    the cost volume peaks at that hypothesis almost everywhere it sees the plane in both views."""
    config = I2SConfig(head="columns", conditioning="height-bins", history=1, sweep_planes=12)
    sweep = PlaneSweep(config)
    k0 = 6
    depth = float(sweep.depths[k0])
    h, w, fx, cx, cy = 42, 56, 60.0, 55.5, 41.5  # features at half of a 112 x 84 input
    rng = np.random.default_rng(0)
    current = np.stack([cv2.GaussianBlur(rng.normal(size=(h, w)).astype(np.float32), (0, 0), 1.0) for _ in range(8)])
    px, py, _ = pose
    j, i = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    z_earlier = depth - px
    x_current = (2 * j - cx) / fx * z_earlier - py  # X = X' - y: the earlier camera's offset to the left
    y_current = (2 * i - cy) / fx * z_earlier
    map_j = (fx * x_current / depth + cx) / 2
    map_i = (fx * y_current / depth + cy) / 2
    earlier = np.stack([cv2.remap(c, map_j, map_i, cv2.INTER_LINEAR, borderValue=0.0) for c in current])

    def seen_at(d):  # where each current pixel would be in the earlier features if the plane were at depth d
        z = d - px
        return (fx * ((2 * j - cx) / fx * d + py) / z + cx) / 2, (fx * (2 * i - cy) / fx * d / z + cy) / 2

    ju, iu = seen_at(depth)
    inside = (ju > 2) & (ju < w - 3) & (iu > 2) & (iu < h - 3)
    # Near the epipole motion moves nothing: count the pixels that a neighbouring hypothesis shifts by >= 1 px.
    shift = np.minimum(*(np.hypot(a - ju, b - iu) for a, b in (seen_at(float(sweep.depths[k])) for k in (5, 7))))
    seen = inside & (shift >= 1.0)
    assert seen.sum() > 200

    def unit(a):
        t = torch.from_numpy(a)[None]
        return t / t.norm(dim=1, keepdim=True).clamp(min=1e-6)

    cost = sweep(
        unit(current),
        unit(earlier)[:, None],
        torch.tensor([[pose]], dtype=torch.float32),
        torch.ones(1, 1),
        torch.tensor([[fx, fx, cx, cy, 0.6]]),
    )[0]
    best = cost.argmax(0).numpy()
    assert (best[seen] == k0).mean() > 0.8


def test_without_usable_motion_the_answer_is_exactly_the_single_frame_one():
    torch.manual_seed(0)
    model = I2S(motion_config()).eval()
    images, camera = torch.rand(2, 3, HEIGHT, WIDTH), _camera_tensor()
    h_max = torch.tensor([[0.5], [0.8]])
    history = model.match_features(torch.rand(4, 3, HEIGHT, WIDTH)).unflatten(0, (2, 2))
    far, near = torch.tensor([[[-0.3, 0.05, 0.1], [-0.5, 0.0, 0.0]]] * 2), torch.full((2, 2, 3), 0.01)
    with torch.no_grad():
        single = model(images, h_max, camera)
        invalid = model(images, h_max, camera, history, far, torch.zeros(2, 2))
        too_near = model(images, h_max, camera, history, near, torch.ones(2, 2))  # below min_baseline_m
        moved = model(images, h_max, camera, history, far, torch.ones(2, 2))
    for key in ("logit", "z", "x"):
        assert torch.equal(single[key], invalid[key]) and torch.equal(single[key], too_near[key])
    assert not torch.allclose(single["z"], moved["z"])


def test_a_single_frame_model_grows_into_more_bins_and_motion_stereo_unchanged_where_it_answered(tmp_path):
    torch.manual_seed(0)
    small = I2S(tiny_config(head="columns", conditioning="height-bins")).eval()
    save_model(small, tmp_path / "small")
    grown = I2S(motion_config(height_bins=(0.3, 0.5, 0.7, 0.9, 1.1), h_max_range=(0.2, 1.1))).eval()
    names = load_grown_state(grown, tmp_path / "small" / "model.safetensors")
    assert "decoder.fuse.0.weight" in names and any(n.startswith("decoder.motion.") for n in names)
    images, camera = torch.rand(2, 3, HEIGHT, WIDTH), _camera_tensor()
    with torch.no_grad():
        for h in (0.4, 0.9):
            h_max = torch.full((2, 1), h)
            assert torch.allclose(small(images, h_max, camera)["z"], grown(images, h_max, camera)["z"], atol=1e-5)
        top_old = small(images, torch.full((2, 1), 0.9), camera)["z"]
        assert torch.allclose(grown(images, torch.full((2, 1), 1.1), camera)["z"], top_old, atol=1e-5)
    with pytest.raises(InputError, match="cannot grow"):
        load_grown_state(I2S(motion_config(decoder_dim=48)), tmp_path / "small" / "model.safetensors")


def test_the_predictor_keeps_keyframes_from_odometry_and_onnx_matches_it(tmp_path, sample_data):
    torch.manual_seed(0)
    model = I2S(motion_config()).eval()
    with torch.no_grad():  # an untrained model hardly uses the motion features: make them count
        model.decoder.fuse[0].weight[:, -32:] *= 100.0
    save_model(model, tmp_path / "run")
    export_onnx(tmp_path / "run", tmp_path / "run" / "model.onnx")
    assert (tmp_path / "run" / "model.match.onnx").is_file()
    frame = Dataset(sample_data).frame("f08")
    results = []
    for path in (tmp_path / "run", tmp_path / "run" / "model.onnx"):
        predictor = I2SPredictor.load(path)
        single = I2SPredictor.load(path).predict(frame.rgb, 0.6, frame.camera).z
        first = predictor.predict(frame.rgb, 0.6, frame.camera, odometry=(0.0, 0.0, 0.0)).z
        again = predictor.predict(frame.rgb, 0.6, frame.camera, odometry=(0.01, 0.0, 0.0)).z  # too near: no use
        moved = predictor.predict(frame.rgb, 0.6, frame.camera, odometry=(0.3, 0.0, 0.05)).z
        lost = predictor.predict(frame.rgb, 0.6, frame.camera).z  # odometry gone: single frame, history forgotten
        after = predictor.predict(frame.rgb, 0.6, frame.camera, odometry=(0.6, 0.0, 0.0)).z
        for z in (first, again, lost, after):
            assert np.array_equal(z, single)
        assert np.abs(moved - single).max() > 0.01
        results.append(moved)
    assert np.allclose(results[0], results[1], rtol=1e-4, atol=1e-4)
    with pytest.raises(InputError, match="odometry"):
        predictor.predict(frame.rgb, 0.6, frame.camera, odometry=(0.0, np.nan, 0.0))
    with pytest.raises(InputError, match="top height bin"):
        predictor.predict(frame.rgb, 0.95, frame.camera)


def test_a_multi_frame_model_exports_to_fp16_and_runs_close_to_fp32(tmp_path, sample_data):
    torch.manual_seed(0)
    save_model(I2S(motion_config()).eval(), tmp_path / "run")
    export_onnx(tmp_path / "run", tmp_path / "run" / "model.onnx")
    export_onnx(tmp_path / "run", tmp_path / "run" / "model-fp16.onnx", fp16=True)
    assert (tmp_path / "run" / "model-fp16.match.onnx").is_file()
    frame = Dataset(sample_data).frame("f08")
    scans = []
    for name in ("model.onnx", "model-fp16.onnx"):
        predictor = I2SPredictor.load(tmp_path / "run" / name)
        predictor.predict(frame.rgb, 0.6, frame.camera, odometry=(0.0, 0.0, 0.0))
        scans.append(predictor.predict(frame.rgb, 0.6, frame.camera, odometry=(0.3, 0.0, 0.05)).z)
    finite = np.isfinite(scans[0]) & np.isfinite(scans[1])
    assert finite.any() and np.abs(scans[0][finite] - scans[1][finite]).max() < 0.05  # metres


@pytest.fixture(scope="module")
def drives(tmp_path_factory):
    """Two MuJoCo scenes, each two drives of four frames at the tiny network's resolution."""
    from agninav.sim.synth import SynthConfig, synthesize

    root = tmp_path_factory.mktemp("drives")
    config = SynthConfig(
        out=str(root / "data"),
        scenes=3,
        frames_per_scene=8,
        sequence_length=4,
        width=WIDTH,
        height=HEIGHT,
        seed=3,
        workers=1,
        val_fraction=0.0,
        test_fraction=0.0,
    )
    synthesize(config, progress=False)
    return root / "data"


def test_drive_samples_carry_earlier_frames_and_a_multi_frame_model_learns_them(drives):
    torch.manual_seed(0)
    config = motion_config()
    samples = ScanSamples(str(drives), "train", config, HeightSampler("bins"), augment=True, progress=False)
    firsts = [i for i, d in enumerate(samples.drive_of) if d[1] == 0]
    assert all(samples[i]["history_valid"].sum() == 0 for i in firsts)  # the first frame of a drive has none
    later = [i for i, d in enumerate(samples.drive_of) if d[1] == 3]
    valid = [samples[i]["history_valid"].sum().item() for i in later]
    assert max(valid) == 2
    batch = torch.utils.data.default_collate([samples[i] for i in later[:8]])
    assert batch["history_images"].shape == (len(later[:8]), 2, 3, HEIGHT, WIDTH)
    model = I2S(config)
    optimizer = torch.optim.AdamW(model.parameters(), lr=2e-3)

    def loss_of() -> torch.Tensor:
        losses = scan_losses(forward_batch(model, model, batch), batch)
        return 10 * losses["validity"] + losses["regression"] + losses["depth"]

    first = loss_of().item()
    for _ in range(300):
        loss = loss_of()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert loss_of().item() < first / 10


def test_evaluate_reads_drives_in_order_with_true_none_or_shuffled_motion(drives, tmp_path):
    from agninav.perception.evaluate import evaluate

    torch.manual_seed(0)
    save_model(I2S(motion_config()).eval(), tmp_path / "run")
    predictor = I2SPredictor.load(tmp_path / "run")
    reports = {
        m: evaluate(predictor, drives, split="train", heights=(0.5,), pair=(0.3, 0.9), motion=m, progress=False)
        for m in ("true", "none", "shuffled")
    }
    maes = {m: r.summary()["mae"] for m, r in reports.items()}
    assert maes["true"] != maes["none"] and maes["shuffled"] != maes["true"]
    with pytest.raises(InputError, match="motion"):
        evaluate(predictor, drives, split="train", motion="zero", progress=False)


def test_the_scan_node_gives_a_multi_frame_model_the_odometry_at_each_images_stamp(tmp_path):
    pytest.importorskip("cyclonedds")
    from agninav.config import load_robot
    from agninav.ros import dds
    from agninav.ros.node import NodeParams, ScanNodeCore
    from test_ros_node import _FakeClock, _frame_rgb, _image, _info

    torch.manual_seed(0)
    save_model(I2S(motion_config()).eval(), tmp_path / "run")
    inner = I2SPredictor.load(tmp_path / "run")

    class Recording:
        config, unknown_scan, odometry = inner.config, staticmethod(inner.unknown_scan), []

        def predict(self, *args, odometry=None, **kwargs):
            self.odometry.append(odometry)
            return inner.predict(*args, odometry=odometry, **kwargs)

    def odom(stamp_ns: int, x: float, yaw: float) -> dds.Odometry:
        q = dds.Quaternion(0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
        pose = dds.PoseWithCovariance(dds.Pose(dds.Point(x, 0.0, 0.0), q), [0.0] * 36)
        zero = dds.Vector3(0.0, 0.0, 0.0)
        return dds.Odometry(
            dds.make_header(stamp_ns, "odom"),
            "base_link",
            pose,
            dds.TwistWithCovariance(dds.Twist(zero, zero), [0.0] * 36),
        )

    clock, predictor = _FakeClock(), Recording()
    core = ScanNodeCore(NodeParams(imu_topic=""), load_robot("dmr1"), predictor, clock=clock)
    core.on_info(_info())
    now_ns = int(clock.t * 1e9)
    core.on_odom(odom(now_ns - 300_000_000, 0.1, 0.0))
    core.on_odom(odom(now_ns - 40_000_000, 0.2, 0.3))
    core.on_image(_image(_frame_rgb(), now_ns))
    clock.t += 1.0
    core.on_image(_image(_frame_rgb(), now_ns + 1_000_000_000))  # the newest reading is 1 s old: none
    assert predictor.odometry[0] == pytest.approx((0.2, 0.0, 0.3)) and predictor.odometry[1] is None
    core.on_odom(odom(now_ns - 10**9, float("nan"), 0.0))
    assert any("non-finite odometry" in r for r in core.skipped)


def test_sharded_checkpoints_load_exactly_and_a_later_single_file_save_removes_the_shards(tmp_path):
    from agninav.perception.checkpoint import SHARD_INDEX, load_model

    torch.manual_seed(0)
    model = I2S(motion_config()).eval()
    weights = save_model(model, tmp_path / "m", max_shard_mb=0.05)
    shards = sorted((tmp_path / "m").glob("model-*-of-*.safetensors"))
    assert weights.name == SHARD_INDEX and len(shards) > 3 and not (tmp_path / "m" / "model.safetensors").exists()
    biggest = max(t.numel() * t.element_size() for t in model.state_dict().values())
    assert all(s.stat().st_size <= max(0.05e6, biggest) + 10_000 for s in shards)
    loaded = load_model(tmp_path / "m")
    assert all(
        torch.equal(a, b) for a, b in zip(model.state_dict().values(), loaded.state_dict().values(), strict=True)
    )
    save_model(model, tmp_path / "m")
    assert not list((tmp_path / "m").glob("model-*")) and not (tmp_path / "m" / SHARD_INDEX).exists()


@pytest.mark.slow
def test_the_gpu_recipe_runs_end_to_end_at_a_toy_size_on_the_cpu(tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    bin_dir = Path(sys.executable).parent
    env = {**os.environ, "AGNINAV": str(bin_dir / "agninav"), "PYTHON": sys.executable, "OMP_NUM_THREADS": "1"}
    result = subprocess.run(
        ["bash", str(root / "scripts" / "gpu_recipe.sh"), str(tmp_path / "gpu"), "--tiny"],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    model = tmp_path / "gpu" / "model"
    assert (model / "model.onnx").is_file() and (model / "model.match.onnx").is_file()
    assert "| model | all |" in (tmp_path / "gpu" / "evaluation" / "perception.md").read_text()
    assert max(p.stat().st_size for p in model.glob("model*.safetensors")) <= 16e6


def test_the_sweep_loss_is_low_for_scores_that_pick_the_true_depth_and_log_k_for_no_preference():
    from agninav.perception.train import sweep_loss

    depths = torch.tensor([0.5, 1.0, 2.0, 4.0])
    true = torch.tensor([[[1.0, 2.0], [4.0, 0.5]]])  # (B, h, w) metres on the auxiliary grid
    batch = {"depth": true.log(), "depth_mask": torch.ones(1, 2, 2)}
    right = torch.nn.functional.one_hot(torch.tensor([[[1, 2], [3, 0]]]), 4).permute(0, 3, 1, 2).float() * 20 - 10
    flat = torch.full((1, 4, 2, 2), 0.5)
    assert sweep_loss({"sweep_logits": right}, batch, depths) < 1e-6
    assert sweep_loss({"sweep_logits": flat}, batch, depths) == pytest.approx(math.log(4), rel=1e-5)
    assert sweep_loss({"sweep_logits": torch.zeros(1, 4, 2, 2)}, batch, depths) == 0  # motion told nothing
    assert sweep_loss({}, batch, depths) == 0


def test_the_gather_sampler_gives_grid_samples_values():
    from agninav.perception.stereo import sample_bilinear

    torch.manual_seed(0)
    features = torch.randn(2, 5, 9, 13)
    u, v = torch.rand(2, 400) * 17 - 2, torch.rand(2, 400) * 13 - 2  # inside, on the edges and outside the map
    u[:, :3], v[:, :3] = torch.tensor([0.0, 12.0, 12.5]), torch.tensor([0.0, 8.0, 3.0])
    grid = torch.stack([u / 12 * 2 - 1, v / 8 * 2 - 1], -1)[:, :, None]
    expected = torch.nn.functional.grid_sample(features, grid, align_corners=True, padding_mode="zeros")[..., 0]
    assert torch.allclose(sample_bilinear(features, u, v), expected, atol=1e-5)
