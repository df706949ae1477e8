"""The I2S network: shapes, conditioning, learning, checkpoints, resume, ONNX and the inference API."""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import pytest
import torch

from agninav.config import save_yaml
from agninav.data.format import Dataset, DatasetWriter
from agninav.data.sample import render_sample_frame
from agninav.errors import ConfigError, InputError
from agninav.perception.checkpoint import load_model, save_model
from agninav.perception.config import BackboneConfig, I2SConfig, preset
from agninav.perception.data import HeightSampler, ScanSamples
from agninav.perception.device import torch_device
from agninav.perception.model import I2S
from agninav.perception.train import TrainArgs, height_dependent, scan_losses, train
from conftest import small_camera

WIDTH, HEIGHT = 56, 42


def tiny_config(**overrides) -> I2SConfig:
    """A network small enough to train in seconds."""
    base = I2SConfig(
        preset="test",
        image_width=WIDTH,
        image_height=HEIGHT,
        backbone=BackboneConfig(hidden_size=32, layers=2, heads=2, feature_layers=(1, 2)),
        columns=28,
        sdt_dim=32,
        sdt_blocks=1,
        decoder_dim=32,
        decoder_heads=2,
        height_bins=(0.3, 0.5, 0.7, 0.9),
    )
    return dataclasses.replace(base, **overrides)


@pytest.fixture(scope="module")
def sample_data(tmp_path_factory):
    """Ten ray-cast frames of the sample room at three camera heights: 8 train, 2 val."""
    root = tmp_path_factory.mktemp("i2s-data")
    writer = DatasetWriter(root, name="i2s-test")
    for i in range(10):
        camera = small_camera((0.42, 0.60, 0.90)[i % 3], width=WIDTH, height=HEIGHT)
        frame = render_sample_frame(camera, frame_id=f"f{i:02d}", seed=i)
        split = "train" if i < 8 else "val"
        writer.write(dataclasses.replace(frame, split=split, scene_id=f"{split}-room"))
    return root


def _camera_tensor(b: int = 2) -> torch.Tensor:
    k = small_camera(width=WIDTH, height=HEIGHT).intrinsics
    return torch.tensor([[k.fx, k.fy, k.cx, k.cy, 0.6]] * b)


@pytest.mark.parametrize("head", ["scanformer", "columns"])
@pytest.mark.parametrize("conditioning", ["concat", "height-bins"])
def test_shapes_dtypes_and_h_max_changes_the_output(head, conditioning):
    torch.manual_seed(0)
    model = I2S(tiny_config(head=head, conditioning=conditioning)).eval()
    images = torch.rand(2, 3, HEIGHT, WIDTH)
    out = model(images, torch.tensor([[0.3, 0.9], [0.5, 0.6]]), _camera_tensor())
    for key in ("logit", "z", "x"):
        assert out[key].shape == (2, 2, 28) and out[key].dtype == torch.float32
    assert out["depth"].shape == (2, 6, 8)
    assert (out["z"] > 0).all()
    assert not torch.allclose(out["logit"][:, 0], out["logit"][:, 1])  # H_max reaches the output


def test_height_bins_are_monotone_in_h_max():
    torch.manual_seed(1)
    model = I2S(tiny_config(head="columns", conditioning="height-bins")).eval()
    heights = torch.linspace(0.2, 1.0, 9)[None].expand(2, -1)
    out = model(torch.rand(2, 3, HEIGHT, WIDTH), heights, _camera_tensor())
    assert (out["logit"].diff(dim=1) >= 0).all()  # validity never falls as H_max grows
    claims = torch.where(out["logit"] > 0, out["z"], torch.full_like(out["z"], 1e3))
    assert (claims.diff(dim=1) <= 1e-6).all()  # an obstacle never moves away


def test_the_column_decoder_counts_contact_rows_from_the_cameras_horizon():
    """The same image with the principal point 5 rows higher puts every contact 5 rows farther below the
    horizon: z = z_cam f_y / q with q grown by 5 (a pitched canvas or a real camera's c_y)."""
    torch.manual_seed(2)
    model = I2S(tiny_config(head="columns", conditioning="height-bins")).eval()
    image, heights = torch.rand(1, 3, HEIGHT, WIDTH), torch.tensor([[0.5]])
    camera = _camera_tensor(1)
    assert camera[0, 3] == (HEIGHT - 1) / 2
    raised = camera.clone()
    raised[0, 3] -= 5.0
    with torch.no_grad():
        z, z_raised = model(image, heights, camera)["z"], model(image, heights, raised)["z"]
    scale = camera[0, 4] * camera[0, 1]  # z_cam f_y
    unclamped = torch.maximum(z, z_raised) < 1.5 * model.config.depth_max
    assert unclamped.any()
    torch.testing.assert_close((scale / z_raised - scale / z)[unclamped], torch.full_like(z[unclamped], 5.0))


def test_bad_configs_name_the_field():
    with pytest.raises(ConfigError, match="multiples of the patch size"):
        tiny_config(image_width=50)
    with pytest.raises(ConfigError, match="head"):
        tiny_config(head="mlp")
    with pytest.raises(ConfigError, match="preset"):
        preset("huge")
    with pytest.raises(ConfigError, match="feature_layers"):
        BackboneConfig(layers=2, feature_layers=(3,))


def test_samples_carry_labels_for_the_requested_heights(sample_data):
    config = tiny_config()
    samples = ScanSamples(str(sample_data), "train", config, HeightSampler("bins"), progress=False)
    item = samples[0]
    assert item["image"].shape == (3, HEIGHT, WIDTH) and item["validity"].shape == (4, 28)
    # A taller robot meets at least the obstacles of a shorter one (the labels are monotone in H_max).
    obstacle = item["validity"] * item["supervised"] > 0
    both = obstacle[0] & obstacle[-1]
    assert (obstacle[-1] >= obstacle[0]).all()
    assert (item["z"][-1][both] <= item["z"][0][both] + 1e-6).all() and (item["z"][-1][both] < item["z"][0][both]).any()
    flipped = ScanSamples(str(sample_data), "train", config, HeightSampler("bins"), augment=True, progress=False)
    assert flipped[0]["image"].shape == item["image"].shape


@pytest.mark.parametrize("head,conditioning", [("columns", "height-bins"), ("scanformer", "concat")])
def test_a_tiny_model_overfits_eight_samples(sample_data, head, conditioning):
    """The whole training path learns: the loss on 8 frames falls by at least 10x (seeded)."""
    torch.manual_seed(0)
    config = tiny_config(head=head, conditioning=conditioning)
    mode = "bins" if conditioning == "height-bins" else "pair"
    samples = ScanSamples(str(sample_data), "train", config, HeightSampler(mode, change_prob=1.0), progress=False)
    batch = torch.utils.data.default_collate([samples[i] for i in range(8)])
    model = I2S(config)
    optimizer = torch.optim.AdamW(model.parameters(), lr=2e-3)

    def loss_of() -> torch.Tensor:
        losses = scan_losses(model(batch["image"], batch["h_max"], batch["camera"]), batch)
        return 10 * losses["validity"] + losses["regression"] + losses["depth"]

    first = loss_of().item()
    for _ in range(300):
        loss = loss_of()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert loss_of().item() < first / 10


def test_save_load_round_trip_is_exact_and_bad_checkpoints_are_refused(tmp_path):
    torch.manual_seed(0)
    model = I2S(tiny_config()).eval()
    save_model(model, tmp_path / "run")
    loaded = load_model(tmp_path / "run")
    for key, value in model.state_dict().items():
        assert torch.equal(value, loaded.state_dict()[key])
    (tmp_path / "corrupt").mkdir()
    (tmp_path / "corrupt" / "model.safetensors").write_bytes(b"\x80\x04 not a checkpoint")
    save_yaml(model.config, tmp_path / "corrupt" / "config.yaml")
    with pytest.raises(InputError, match="not a readable safetensors"):
        load_model(tmp_path / "corrupt")
    save_yaml(tiny_config(columns=14), tmp_path / "run" / "config.yaml")
    with pytest.raises(InputError, match="does not match the configuration"):
        load_model(tmp_path / "run")
    with pytest.raises(InputError, match="no such model"):
        load_model(tmp_path / "nowhere")


def test_pretrained_backbone_weights_load_from_a_local_safetensors_file(tmp_path):
    from safetensors.torch import save_file

    config = tiny_config()
    source = I2S(config).backbone.vit
    path = tmp_path / "dinov2-test.safetensors"
    save_file({f"dinov2.{k}": v.contiguous() for k, v in source.state_dict().items()}, path)
    loaded = I2S(dataclasses.replace(config, backbone=dataclasses.replace(config.backbone, pretrained=str(path))))
    for key, value in source.state_dict().items():
        assert torch.equal(value, loaded.backbone.vit.state_dict()[key])
    (tmp_path / "empty").mkdir()
    (tmp_path / "meta.pth").write_bytes(b"pickle")
    for bad in (tmp_path / "empty", tmp_path / "meta.pth"):
        with pytest.raises(InputError, match="safetensors"):
            I2S(dataclasses.replace(config, backbone=dataclasses.replace(config.backbone, pretrained=str(bad))))


def test_resume_repeats_the_uninterrupted_run(sample_data, tmp_path, monkeypatch):
    import yaml

    import agninav.perception.train as training

    config_file = tmp_path / "net.yaml"
    save_yaml(tiny_config(), config_file)
    args = {"data": str(sample_data), "config_file": str(config_file), "batch_size": 4, "epochs": 2}
    train(TrainArgs(out=str(tmp_path / "straight"), **args))
    validate, calls = training.validate, []

    def interrupted(*a, **k):  # stopped without warning during the second epoch, before its checkpoint
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return validate(*a, **k)

    monkeypatch.setattr(training, "validate", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train(TrainArgs(out=str(tmp_path / "resumed"), **args))
    monkeypatch.setattr(training, "validate", validate)
    assert yaml.safe_load((tmp_path / "resumed" / "state.yaml").read_text())["epoch"] == 1
    train(TrainArgs(out=str(tmp_path / "resumed"), resume=True, device="cpu", **args))  # the device may change
    a, b = load_model(tmp_path / "straight"), load_model(tmp_path / "resumed")
    for key, value in a.state_dict().items():
        torch.testing.assert_close(value, b.state_dict()[key], rtol=0, atol=1e-6)
    history = yaml.safe_load((tmp_path / "resumed" / "history.yaml").read_text())
    assert [h["epoch"] for h in history] == [0, 1]


def test_init_from_starts_from_the_trained_weights_and_configuration(sample_data, tmp_path):
    import yaml

    config_file = tmp_path / "net.yaml"
    save_yaml(tiny_config(), config_file)
    common = {"data": str(sample_data), "batch_size": 4, "seed": 1}
    train(TrainArgs(out=str(tmp_path / "source"), config_file=str(config_file), epochs=3, **common))
    train(TrainArgs(out=str(tmp_path / "fresh"), config_file=str(config_file), epochs=1, **common))
    # the default preset differs from the source's configuration: init_from's configuration wins
    train(TrainArgs(out=str(tmp_path / "more"), init_from=str(tmp_path / "source"), epochs=1, **common))
    assert load_model(tmp_path / "more").config == load_model(tmp_path / "source").config
    val = {run: yaml.safe_load((tmp_path / run / "history.yaml").read_text()) for run in ("source", "fresh", "more")}
    # one more epoch from the trained weights is at least as good as the source, and better than from scratch
    assert val["more"][0]["val_mae"] < val["fresh"][0]["val_mae"]
    assert val["more"][0]["val_mae"] <= val["source"][-1]["val_mae"] * 1.1
    with pytest.raises(ConfigError, match="exclude each other"):
        TrainArgs(out=str(tmp_path / "x"), data=str(sample_data), resume=True, init_from=str(tmp_path / "source"))
    # The input canvas changes no weight: a model can be fine-tuned onto another. A split smaller than one batch
    # (8 frames, batch 32) still trains.
    canvas = {**common, "batch_size": 32, "input_canvas": "measured-rays"}
    train(TrainArgs(out=str(tmp_path / "canvas"), init_from=str(tmp_path / "source"), epochs=1, **canvas))
    config = load_model(tmp_path / "canvas").config
    assert config.input_canvas == "measured-rays"
    assert dataclasses.replace(config, input_canvas="camera") == load_model(tmp_path / "source").config
    assert yaml.safe_load((tmp_path / "canvas" / "history.yaml").read_text())[0]["loss"] > 0
    with pytest.raises(ConfigError, match="input_canvas = 'tilted'"):
        TrainArgs(out=str(tmp_path / "x"), data=str(sample_data), input_canvas="tilted")


def test_onnx_export_matches_pytorch(tmp_path, sample_data):
    pytest.importorskip("onnxruntime")
    from agninav.perception.predict import I2SPredictor, export_onnx

    torch.manual_seed(0)
    save_model(I2S(tiny_config(head="columns", conditioning="height-bins")).eval(), tmp_path / "run")
    onnx_path = export_onnx(tmp_path / "run", tmp_path / "i2s.onnx")
    frame = Dataset(sample_data).frame("f08")
    a = I2SPredictor.load(tmp_path / "run").predict(frame.rgb, 0.6, frame.camera)
    b = I2SPredictor.load(onnx_path).predict(frame.rgb, 0.6, frame.camera)
    for key in ("x", "z", "validity"):
        np.testing.assert_allclose(getattr(a, key), getattr(b, key), atol=1e-4, rtol=0)


def test_predict_gives_scans_and_refuses_bad_input(tmp_path, sample_data, caplog):
    from agninav.perception.predict import I2SPredictor

    torch.manual_seed(0)
    save_model(I2S(tiny_config()).eval(), tmp_path / "run")
    predictor = I2SPredictor.load(tmp_path / "run")
    frame = Dataset(sample_data).frame("f08")
    pred = predictor.predict(frame.rgb, 0.6, frame.camera)
    assert pred.x.shape == (28,) and len(pred.planner_scan.ranges) == 64
    assert len(pred.laser_scan.ranges) == 28 and pred.laser_scan.angle_min < 0 < pred.laser_scan.angle_max
    tilted = predictor.predict(frame.rgb, 0.6, frame.camera, attitude=(0.05, -0.02))
    assert not np.allclose(tilted.z, pred.z)  # the image was levelled first
    with pytest.raises(InputError, match="camera is 56x42"):
        predictor.predict(np.zeros((10, 10, 3), np.uint8), 0.6, frame.camera)
    with pytest.raises(InputError, match="uint8"):
        predictor.predict(frame.rgb.astype(np.float32), 0.6, frame.camera)
    with pytest.raises(InputError, match="h_max"):
        predictor.predict(frame.rgb, float("nan"), frame.camera)
    with pytest.raises(InputError, match="attitude"):
        predictor.predict(frame.rgb, 0.6, frame.camera, attitude=(np.nan, 0.0))
    with caplog.at_level(logging.WARNING):  # a concat model extrapolates (a height-bin one refuses: test_motion_stereo)
        predictor.predict(frame.rgb, 1.5, frame.camera)
    assert "outside the trained range" in caplog.text


@pytest.mark.slow
def test_distributed_training_with_two_cpu_processes(sample_data, tmp_path):
    """torchrun with 2 gloo processes over loopback trains one epoch and writes one checkpoint (bounded time)."""
    import os
    import socket
    import subprocess
    import sys

    config_file = tmp_path / "net.yaml"
    save_yaml(tiny_config(), config_file)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {**os.environ, "GLOO_SOCKET_IFNAME": "lo", "OMP_NUM_THREADS": "1"}
    command = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nproc-per-node",
        "2",
        "--master-addr",
        "127.0.0.1",
        "--master-port",
        str(port),
        "-m",
        "agninav.cli",
        "train",
        "--data",
        str(sample_data),
        "--config",
        str(config_file),
        "--epochs",
        "1",
        "--batch-size",
        "2",
        "--out",
        str(tmp_path / "ddp"),
    ]
    result = subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, (result.stdout + result.stderr)[-4000:]
    import yaml

    state = yaml.safe_load((tmp_path / "ddp" / "state.yaml").read_text())
    assert state["epoch"] == 1 and state["step"] == 2  # 8 frames / (2 processes x batch 2)
    load_model(tmp_path / "ddp")


@pytest.mark.parametrize("rule", ["colmin", "centerrow"])
def test_depth_baseline_learns_depth_and_gives_scans_through_the_foundation_rules(sample_data, tmp_path, rule):
    from agninav.perception.model import DepthNet, build_model
    from agninav.perception.predict import I2SPredictor, export_onnx
    from agninav.perception.train import depth_losses

    torch.manual_seed(0)
    config = tiny_config(head="depth")
    model = build_model(config)
    assert isinstance(model, DepthNet)
    samples = ScanSamples(str(sample_data), "train", config, progress=False)
    batch = torch.utils.data.default_collate([samples[i] for i in range(8)])
    assert batch["depth"].shape == (8, HEIGHT, WIDTH)
    optimizer = torch.optim.AdamW(model.parameters(), lr=2e-3)
    first = None
    for _ in range(60):
        loss = depth_losses(model(batch["image"], batch["h_max"], batch["camera"]), batch)["depth"]
        first = first if first is not None else loss.item()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert loss.item() < first / 3
    save_model(model.eval(), tmp_path / "depth")
    frame = Dataset(sample_data).frame("f08")
    a = I2SPredictor.load(tmp_path / "depth", rule=rule).predict(frame.rgb, 0.6, frame.camera)
    assert a.z.shape == (28,) and len(a.planner_scan.ranges) == 64
    b = I2SPredictor.load(export_onnx(tmp_path / "depth", tmp_path / "depth.onnx"), rule=rule).predict(
        frame.rgb, 0.6, frame.camera
    )
    np.testing.assert_allclose(a.z, b.z, atol=1e-3)


def test_center_row_label_ablation_ignores_h_max(sample_data):
    config = tiny_config()
    rows = ScanSamples(str(sample_data), "train", config, HeightSampler("bins"), label_rule="centerrow", progress=False)
    colmin = ScanSamples(str(sample_data), "train", config, HeightSampler("bins"), progress=False)
    item = rows[0]
    assert torch.equal(item["validity"][0], item["validity"][-1]) and torch.equal(item["z"][0], item["z"][-1])
    assert not torch.equal(item["validity"] * item["supervised"], colmin[0]["validity"] * colmin[0]["supervised"])


def test_cli_trains_evaluates_and_exports(sample_data, tmp_path, capsys):
    from agninav.cli import main

    config_file = tmp_path / "net.yaml"
    save_yaml(tiny_config(head="columns", conditioning="height-bins"), config_file)
    run = tmp_path / "run"
    common = ["--data", str(sample_data)]
    assert (
        main(["train", *common, "--config", str(config_file), "--epochs", "1", "--batch-size", "4", "--out", str(run)])
        == 0
    )
    assert (run / "model.safetensors").is_file() and (run / "tb").is_dir()
    out = tmp_path / "eval"
    assert (
        main(["evaluate", "perception", "--model", str(run), *common, "--split", "val", "--out", str(out), "-q"]) == 0
    )
    table = capsys.readouterr().out
    assert "| run | all |" in table and "Conditioning:" in table and "Latency" in table
    assert (out / "perception.md").is_file() and (out / "sweep.png").stat().st_size > 10_000
    assert main(["export", "--model", str(run)]) == 0
    assert (run / "model.onnx").is_file() and (run / "model.yaml").is_file()


def test_cli_exports_the_built_in_model_into_the_working_directory(tmp_path, monkeypatch):
    from agninav.cli import main
    from agninav.perception.predict import DEFAULT_MODEL, match_model_path

    monkeypatch.chdir(tmp_path)
    assert main(["export", "--model", "default", "--fp16"]) == 0
    out = tmp_path / f"{DEFAULT_MODEL}-model-fp16.onnx"
    assert out.is_file() and out.with_suffix(".yaml").is_file() and match_model_path(out).is_file()


def test_levelled_network_input_replicates_the_border_instead_of_black_wedges():
    from agninav.config import CalibratedCamera, CameraMount
    from agninav.geometry import rectify_image
    from agninav.perception.data import prepare_image

    camera = small_camera(width=WIDTH, height=HEIGHT)
    tilted = CalibratedCamera(camera.intrinsics, CameraMount(z_cam=0.6, pitch=0.06, roll=0.07))
    grey = np.full((HEIGHT, WIDTH, 3), 120, np.uint8)
    assert (rectify_image(grey, camera.intrinsics, 0.06, 0.07) == 0).any()  # the plain warp leaves wedges
    levelled, net_camera = prepare_image(grey, tilted, tiny_config())
    assert (levelled == 120).all() and net_camera.mount.is_level


def test_height_dependent_columns_are_those_whose_label_changes_with_h_max():
    """Of four columns (free, wall, table top in front of a wall, overhang), the last two depend on H_max."""
    validity = torch.tensor([[[0.0, 1, 1, 0], [0.0, 1, 1, 1]]])  # (B=1, heights=2, W_s=4), H_max rising
    z = torch.tensor([[[0.0, 2.0, 3.0, 0.0], [0.0, 2.0, 1.2, 1.5]]])
    batch = {"validity": validity, "z": z, "supervised": torch.ones_like(validity)}
    assert height_dependent(batch)[0, 0].tolist() == [False, False, True, True]
    batch["supervised"] = torch.tensor([[[1.0, 1, 1, 1], [1.0, 1, 1, 0]]])  # unknown at one height: left out
    assert height_dependent(batch)[0, 0].tolist() == [False, False, True, False]


def test_height_weight_raises_the_share_of_the_height_dependent_columns_in_the_loss():
    validity = torch.tensor([[[0.0, 1, 1, 0], [0.0, 1, 1, 1]]])
    z = torch.tensor([[[0.0, 2.0, 3.0, 0.0], [0.0, 2.0, 1.2, 1.5]]])
    batch = {
        "validity": validity,
        "z": z,
        "x": torch.zeros_like(z),
        "supervised": torch.ones_like(validity),
        "depth": torch.zeros(1, 2, 2),
        "depth_mask": torch.ones(1, 2, 2),
    }
    # Right on every column but the overhang (column 3), which is predicted free at both heights.
    out = {
        "logit": torch.tensor([[[-9.0, 9, 9, -9], [-9.0, 9, 9, -9]]]),
        "z": z.clone(),
        "x": torch.zeros_like(z),
        "depth": torch.zeros(1, 2, 2),
    }
    plain, weighted = scan_losses(out, batch), scan_losses(out, batch, height_weight=4.0)
    # The one wrong entry weighs 1 of 8 plainly, 4 of 20 when columns 2 and 3 weigh 4.
    assert torch.isclose(weighted["validity"], plain["validity"] * (4 / 20) / (1 / 8))
    assert torch.isclose(weighted["regression"], plain["regression"])  # the obstacles' ranges are right
    with pytest.raises(ConfigError, match="height_weight"):
        TrainArgs(data="d", out="o", height_weight=0.5)


def test_labels_of_any_width_group_by_azimuth_into_the_scan_columns():
    from agninav.labels import ScanLabels
    from agninav.perception.data import column_groups, group_columns

    groups = column_groups(640, 168)
    assert groups[0] == 0 and groups[-1] == 167 and (np.diff(groups) >= 0).all()
    assert set(np.bincount(groups)) <= {3, 4}  # 640 / 168 = 3.8 image columns per scan column
    state = np.zeros(640, np.int8)  # free everywhere ...
    state[321] = 1  # ... but one obstacle column, just right of the centre
    z = np.where(state == 1, 2.0, np.inf).astype(np.float32)
    labels = ScanLabels(z, np.where(state == 1, 0.01, np.nan).astype(np.float32), z, state, np.full(640, np.nan), 0.5)
    valid, z_group, x_group, supervised = group_columns(labels, 168)
    assert np.flatnonzero(valid).tolist() == [int(groups[321])] == [84]
    assert z_group[84] == 2.0 and x_group[84] == pytest.approx(0.01) and supervised.all()
    with pytest.raises(Exception, match="fewer than the 168 scan columns"):
        group_columns(ScanLabels(z[:100], z[:100], z[:100], state[:100], z[:100], 0.5), 168)


def test_evaluate_perception_runs_on_frames_of_another_resolution_and_says_n_a(tmp_path, capsys):
    from agninav.cli import main

    data = tmp_path / "data"
    assert main(["sample", "--out", str(data), "--robots", "dmr1,dmr3"]) == 0  # 640 x 480 frames
    argv = ["evaluate", "perception", "--model", "default", "--data", str(data), "--out", str(tmp_path / "ev")]
    assert main([*argv, "-q", "--h-max", "0.42"]) == 0
    table = capsys.readouterr().out
    row = next(line for line in table.splitlines() if line.startswith("| default | 0.42 |"))
    mae = float(row.split("|")[3])
    assert 0.0 < mae < 5.0
    assert row.count("n/a") == 3  # the sample room has no hazard classes: no FN rate, not 0 %
    assert "of 0 columns" in table and "n/a are predicted right" in table


def test_a_dataset_wider_than_the_network_trains_with_labels_grouped_by_azimuth(tmp_path):
    """Frames wider than the network (`agninav synth --width 224`) train: the built-in preset has 168 scan columns."""
    config = preset("tiny-geo")
    writer = DatasetWriter(tmp_path, name="wide")
    camera = small_camera(0.6, width=224, height=168)
    writer.write(dataclasses.replace(render_sample_frame(camera, frame_id="f0"), split="train", scene_id="room"))
    samples = ScanSamples(tmp_path, "train", config, progress=False)
    item = samples[0]
    assert item["validity"].shape[-1] == config.columns == 168
    assert item["image"].shape[-2:] == (config.image_height, config.image_width)
    assert item["validity"].sum() > 0 and item["supervised"].sum() > 0


def test_device_names_are_checked_and_a_missing_gpu_is_a_clear_error(monkeypatch, sample_data, tmp_path):
    with pytest.raises(ConfigError, match="gpu"):
        TrainArgs(data=str(sample_data), out=str(tmp_path / "x"), device="gpu")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert torch_device("auto") == torch.device("cpu")
    assert torch_device("cpu") == torch.device("cpu")
    with pytest.raises(ConfigError, match="no CUDA device"):
        torch_device("cuda")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    assert torch_device("auto") == torch.device("cuda")
    assert torch_device("cuda:0") == torch.device("cuda", 0)
    with pytest.raises(ConfigError, match="1 CUDA device"):
        torch_device("cuda:3")
