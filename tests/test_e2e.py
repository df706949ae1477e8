"""The end-to-end baseline: its deployed policy's safety rules, its files, and that its training path learns."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
import torch
import yaml

from agninav.baselines.e2e import E2EConfig, E2ENet, E2EPlanner, load_e2e, save_e2e, state_vector
from agninav.errors import ConfigError, InputError

LIMITS = (0.5, 1.0, 0.5, 1.0)  # v_max, w_max, a_max, alpha_max
SCAN = np.full(64, 3.0, np.float32)


def _net(seed: int = 0) -> E2ENet:
    torch.manual_seed(seed)
    return E2ENet(E2EConfig(image_width=32, image_height=24, channels=(8, 8), hidden=16))


def _image(value: int = 128) -> np.ndarray:
    return np.full((24, 32, 3), value, np.uint8)


def test_the_policy_stops_without_an_image_or_a_fresh_frame_and_keeps_inside_the_limits():
    planner = E2EPlanner(_net())
    assert planner.act(SCAN, (3.0, 0.0), (0.0, 0.0), (0.2, 0.2, 0.2), LIMITS) == (0.0, 0.0)  # no image yet
    with pytest.raises(InputError, match=r"\(24, 32, 3\) uint8"):
        planner.see(np.zeros((24, 32), np.uint8))
    rng = np.random.default_rng(0)
    for _ in range(20):
        planner.see(rng.integers(0, 256, (24, 32, 3), dtype=np.uint8))
        v, w = planner.act(SCAN, rng.normal(0, 3, 2), (0.1, 0.2), (0.2, 0.2, 0.2), LIMITS)
        assert abs(v) <= LIMITS[0] and abs(w) <= LIMITS[1]
    assert planner.act(np.full(64, np.nan), (3.0, 0.0), (0.1, 0.0), (0.2, 0.2, 0.2), LIMITS) == (0.0, 0.0)
    with pytest.raises(InputError, match="finite"):
        planner.act(SCAN, (math.nan, 0.0), (0.0, 0.0), (0.2, 0.2, 0.2), LIMITS)
    planner.reset()
    assert planner.act(SCAN, (3.0, 0.0), (0.0, 0.0), (0.2, 0.2, 0.2), LIMITS) == (0.0, 0.0)  # forgot the image


def test_state_vector_scales_the_goal_and_the_velocity():
    s = state_vector(np.array([0.0, 20.0]), (0.25, -0.5), LIMITS)
    assert s == pytest.approx([2.0, 1.0, 0.0, 0.5, -0.5], abs=1e-6)


def test_a_saved_policy_loads_with_the_same_outputs_and_bad_files_are_named(tmp_path):
    net = _net()
    save_e2e(net, tmp_path / "p")
    again = load_e2e(tmp_path / "p")
    images, state = torch.rand(3, 3, 24, 32), torch.rand(3, 5)
    with torch.inference_mode():
        assert torch.equal(net.eval()(images, state), again(images, state))
    assert yaml.safe_load((tmp_path / "p" / "config.yaml").read_text())["channels"] == [8, 8]
    mask = os.umask(0o022)
    os.umask(mask)
    assert (tmp_path / "p" / "model.safetensors").stat().st_mode & 0o777 == 0o666 & ~mask  # as open() makes files
    with pytest.raises(ConfigError, match="not an E2E policy"):
        load_e2e(tmp_path / "missing")
    save_e2e(_net(), tmp_path / "q")
    (tmp_path / "q" / "config.yaml").write_text(yaml.safe_dump({"image_width": 32, "image_height": 24, "hidden": 9}))
    with pytest.raises(ConfigError, match="does not fit"):
        load_e2e(tmp_path / "q")


def test_fit_learns_a_command_that_depends_on_where_the_obstacle_is():
    """Bright left half -> turn right, bright right half -> turn left: the loss falls well below the labels'
    variance (what a constant answer scores)."""
    from agninav.baselines.e2e_train import fit, mse

    rng = np.random.default_rng(0)
    left = rng.random(256) < 0.5
    images = np.zeros((256, 24, 32, 3), np.uint8)
    images[left, :, :16] = 255
    images[~left, :, 16:] = 255
    state = rng.normal(0, 1, (256, 5)).astype(np.float32)
    label = np.stack([np.full(256, 0.5), np.where(left, -0.8, 0.8)], axis=1).astype(np.float32)
    net = _net()
    before = mse(net, (images, state, label))
    losses = fit(net, (images, state, label), epochs=15, batch_size=32, lr=3e-3, seed=0)
    assert losses[-1] < 0.2 * losses[0]
    assert mse(net, (images, state, label)) < 0.05 < before


@pytest.mark.slow
def test_imitation_in_the_closed_loop_beats_a_random_policy_on_the_route_it_learned(tmp_path):
    """The expert drives one training route, the cloned policy drives it with the expert labelling (a DAgger
    round), and the policy trained on both ends at least 0.5 m nearer the goal than random commands (seeded)."""
    from agninav.baselines.e2e_train import E2ETrainArgs, collect_drive, fit, training_route
    from agninav.config import load_robot
    from agninav.evaluate.closed_loop import TrialConfig, run_trial
    from agninav.evaluate.sensing import CameraOnly
    from agninav.planner.env import EnvConfig
    from agninav.sim.render import SceneRenderer

    args = E2ETrainArgs(out="", max_steps=120, record_every=1, seed=3)
    drives = [collect_drive(args, 0, 1.0, None)]
    assert drives[0]["outcome"] == "success" and len(drives[0]["label"]) > 30
    torch.manual_seed(0)
    net = E2ENet(E2EConfig())

    def data():
        return tuple(np.concatenate([d[k] for d in drives]) for k in ("images", "state", "label"))

    losses = fit(net, data(), epochs=20, batch_size=32, lr=1e-3, seed=0)
    assert losses[-1] < 0.5 * losses[0]
    save_e2e(net, tmp_path / "learner")
    drives.append(collect_drive(args, 0, 0.5, str(tmp_path / "learner")))
    fit(net, data(), epochs=20, batch_size=32, lr=1e-3, seed=1)

    class RandomPolicy:
        def __init__(self) -> None:
            self.rng = np.random.default_rng(0)

        def reset(self) -> None: ...

        def act(self, scan, goal, velocity, footprint, limits):
            return float(self.rng.uniform(-1, 1) * limits[0]), float(self.rng.uniform(-1, 1) * limits[1])

    profile = load_robot("dmr1")
    trial = TrialConfig(max_steps=120)
    route, scene = training_route(profile, trial, args.seed, 0)
    remaining = {}
    with SceneRenderer(*trial.image_size, shadow_size=1024) as renderer:
        for name, planner in (("learned", E2EPlanner(net)), ("random", RandomPolicy())):
            result = run_trial(
                profile, route, scene, renderer, CameraOnly(EnvConfig().bin_angles()), planner, method=name,
                config=trial,
            )  # fmt: skip
            remaining[name] = math.dist(result.path[-1][:2], route.goal)
    assert remaining["learned"] < remaining["random"] - 0.5, remaining


def test_e2e_train_writes_its_rounds_and_resumes_without_redoing_them(tmp_path, capsys):
    from agninav.cli import main

    argv = ["e2e", "train", "--out", str(tmp_path / "run"), "--rounds", "2", "--routes-per-round", "1"]
    argv += ["--max-steps", "20", "--epochs", "1", "--workers", "1", "-q"]
    assert main(argv) == 0
    run = tmp_path / "run"
    history = yaml.safe_load((run / "history.yaml").read_text())
    assert [h["round"] for h in history] == [0, 1] and history[1]["driven_by_expert"] == 0.5
    assert history[1]["samples"] > history[0]["samples"] > 0
    assert (run / "rounds" / "round_1" / "model.safetensors").is_file()
    assert "agninav e2e train --out RUN --robot dmr1 --encoder cnn --rounds 2" in (run / "MODEL_CARD.md").read_text()
    load_e2e(run)
    stamp = (run / "data" / "round_1" / "trial_000.npz").stat().st_mtime_ns
    assert main([*argv, "--resume"]) == 0
    assert (run / "data" / "round_1" / "trial_000.npz").stat().st_mtime_ns == stamp
    assert len(yaml.safe_load((run / "history.yaml").read_text())) == 2
    assert main([*argv[:-1], "--epochs", "2", "--resume"]) == 2  # other options: refused, naming the field
    assert "epochs" in capsys.readouterr().err
    assert main([*argv, "--rounds", "3", "--resume"]) == 0  # a run taken further: one more round
    assert [h["round"] for h in yaml.safe_load((run / "history.yaml").read_text())] == [0, 1, 2]
    assert (run / "data" / "round_1" / "trial_000.npz").stat().st_mtime_ns == stamp


def _tiny_i2s(folder, width: int = 56, height: int = 42):
    """A small random I2S model saved in ``folder`` (its backbone and neck are what the I2S encoder takes)."""
    from agninav.perception.checkpoint import save_model
    from agninav.perception.model import build_model
    from test_perception import tiny_config

    torch.manual_seed(1)
    model = build_model(tiny_config(image_width=width, image_height=height, sdt_dim=16))
    save_model(model, folder)
    return model.eval()


def test_the_i2s_encoder_is_the_perception_models_frozen_and_travels_with_the_policy(tmp_path):
    from agninav.baselines.e2e import i2s_encoder_net
    from agninav.baselines.e2e_train import fit, mse

    i2s = _tiny_i2s(tmp_path / "i2s")
    config = E2EConfig(image_width=56, image_height=42, encoder="i2s", pool=(1, 2), hidden=16)
    net = i2s_encoder_net(config, tmp_path / "i2s")
    images = torch.rand(4, 3, 42, 56)
    with torch.inference_mode():
        expected = i2s.sdt(i2s.backbone((images - i2s.mean) / i2s.std))
        assert torch.equal(net.features(images), expected)
    net.train()
    assert not net.encoder.training and not any(p.requires_grad for p in net.encoder.parameters())
    save_e2e(net, tmp_path / "p")
    again = load_e2e(tmp_path / "p")
    state = torch.rand(4, 5)
    with torch.inference_mode():
        assert torch.equal(net.eval()(images, state), again(images, state))
    (tmp_path / "p" / "encoder.yaml").unlink()
    with pytest.raises(ConfigError, match="encoder.yaml"):
        load_e2e(tmp_path / "p")
    with pytest.raises(ConfigError, match="input 56 x 42"):
        i2s_encoder_net(E2EConfig(encoder="i2s"), tmp_path / "i2s")
    # the head learns from cached features: a bright left half turns right, a bright right half left
    rng = np.random.default_rng(0)
    left = rng.random(128) < 0.5
    pixels = np.zeros((128, 42, 56, 3), np.uint8)
    pixels[left, :, :28] = 255
    pixels[~left, :, 28:] = 255
    with torch.inference_mode():
        features = net.features(torch.from_numpy(pixels).permute(0, 3, 1, 2).float() / 255).numpy()
    data = (
        features.astype(np.float16),
        np.zeros((128, 5), np.float32),
        np.stack([np.full(128, 0.5), np.where(left, -0.8, 0.8)], 1).astype(np.float32),
    )
    before = mse(net, data)
    fit(net, data, epochs=30, batch_size=32, lr=3e-3, seed=0)
    assert mse(net, data) < 0.2 * before


def test_e2e_train_with_an_i2s_encoder_caches_features_once(tmp_path):
    from agninav.cli import main

    _tiny_i2s(tmp_path / "i2s", 168, 126)
    argv = ["e2e", "train", "--out", str(tmp_path / "run"), "--encoder", str(tmp_path / "i2s"), "--rounds", "2"]
    argv += ["--routes-per-round", "1", "--max-steps", "15", "--epochs", "1", "--workers", "1", "-q"]
    assert main(argv) == 0
    run = tmp_path / "run"
    cached = sorted(run.glob("data/round_*/trial_*.features.npy"))
    assert len(cached) == 2
    images = np.load(run / "data" / "round_0" / "trial_000.npz")["images"]
    assert np.load(cached[0]).shape == (len(images), 16, 9, 12) and np.load(cached[0]).dtype == np.float16
    policy = load_e2e(run)
    assert policy.config.encoder == "i2s" and (run / "encoder.yaml").is_file()
    assert "frozen" in (run / "MODEL_CARD.md").read_text()


def test_a_drive_without_frames_caches_features_that_stack_with_the_others(tmp_path):
    from agninav.baselines.e2e import i2s_encoder_net
    from agninav.baselines.e2e_train import cache_features, load_drives

    _tiny_i2s(tmp_path / "i2s")
    net = i2s_encoder_net(E2EConfig(image_width=56, image_height=42, encoder="i2s", pool=(1, 2)), tmp_path / "i2s")
    for name, n in (("trial_000.npz", 3), ("trial_001.npz", 0)):
        images = np.zeros((n, 42, 56, 3), np.uint8)
        np.savez(tmp_path / name, images=images, state=np.zeros((n, 5), np.float32), label=np.zeros((n, 2), np.float32))
    files = sorted(tmp_path.glob("trial_*.npz"))
    cache_features(net, files)
    features, state, label = load_drives(files, features=True)
    assert features.shape == (3, 16, 3, 4) and len(state) == len(label) == 3


def test_the_benchmark_drives_the_e2e_policy_on_any_robot(tmp_path):
    from agninav.evaluate.benchmark import BenchmarkConfig, read_results, run_benchmark

    save_e2e(E2ENet(E2EConfig()), tmp_path / "policy")
    config = BenchmarkConfig(
        out=str(tmp_path / "bench"),
        robots=("dmr1", "dmr4"),
        methods=("e2e",),
        models={"e2e": str(tmp_path / "policy")},
        quick=True,
        workers=1,
    )
    run_benchmark(config, progress=False)
    results = read_results(tmp_path / "bench" / "results.jsonl")
    assert sorted(r["robot"] for r in results) == ["dmr1", "dmr4"] and all(r["method"] == "e2e" for r in results)
    with pytest.raises(ConfigError, match="no such E2E policy"):
        run_benchmark(BenchmarkConfig(out=str(tmp_path / "b2"), methods=("e2e",), models={"e2e": "nope"}))
