"""Inference: one RGB image + H_max -> per-column prediction, LaserScan and the 64-bin planner scan.

``I2SPredictor.load(MODEL)`` runs a run folder / ``model.safetensors`` with PyTorch, or an ``.onnx`` file
written by ``agninav export`` with onnxruntime; both give the same outputs. The image must match the
camera's calibration; it is levelled with the IMU attitude when one is given (H = K R^-1 K^-1), then
resized to the network input with the intrinsics adjusted.

A multi-frame model (``config.history`` N > 0) reads earlier frames with their odometry: give ``predict`` the
robot's base pose in its odometry frame (``odometry``) with every image. The predictor keeps keyframes (the
matching features of earlier images, computed once, and their cameras' poses): a new one when the camera has
moved :attr:`KeyframeRule.spacing_m` since the last, dropped when it lies farther than ``range_m``; each
prediction reads the N most recent keyframes at least ``min_baseline_m`` away. Without odometry, or before the
robot has moved, the answer is the model's single-frame one. :meth:`I2SPredictor.reset_history` forgets them
(a new drive, an odometry reset).
"""

from __future__ import annotations

import logging
import os
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from agninav.config import CalibratedCamera
from agninav.errors import InputError
from agninav.geometry import level_height
from agninav.labels import center_row, column_min
from agninav.perception.config import I2SConfig
from agninav.perception.data import camera_vector, group_columns, network_camera, prepare_image
from agninav.perception.stereo import camera_pose, relative_pose
from agninav.scan import LaserScan, PlannerScan, columns_from_prediction, columns_to_laser_scan, planner_scan

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Prediction:
    """The I2S output for one image, in the level optical frame (x right, z forward, metres)."""

    x: np.ndarray
    """(W_s,) lateral coordinate of each column's obstacle, metres."""
    z: np.ndarray
    """(W_s,) forward depth, metres."""
    validity: np.ndarray
    """(W_s,) predicted probability that the column has an obstacle within range."""
    h_max: float
    camera: CalibratedCamera
    """The levelled camera at the network's input resolution."""
    laser_scan: LaserScan
    planner_scan: PlannerScan


MODEL_DIR = Path(__file__).parent / "models"
"""Built-in trained models, one folder each (``model.safetensors``, ``config.yaml``, ``README.md`` card)."""
DEFAULT_MODEL = "i2s-tiny-geo-motion"


def default_model_path(name: str = DEFAULT_MODEL) -> Path:
    """The folder of a built-in model.

    Raises:
        InputError: when there is no such model (the message lists those that exist).
    """
    path = MODEL_DIR / name
    if not (path / "model.safetensors").is_file():
        have = sorted(p.name for p in MODEL_DIR.glob("*/model.safetensors"))
        raise InputError(f"no built-in model {name!r}; built-in: {[Path(h).parent.name for h in have]}")
    return path


@dataclass(frozen=True)
class KeyframeRule:
    """When a multi-frame predictor keeps an earlier frame (planar distances of the camera, metres)."""

    spacing_m: float = 0.15
    """A frame becomes a keyframe when the camera is this far from the last keyframe (training drives' baselines
    are 3-56 cm: frames 0.2-0.8 s apart at 0.15-0.7 m/s)."""
    range_m: float = 1.0
    """Keyframes farther than this from the camera are dropped (their view has little left in common)."""


@dataclass
class _Keyframe:
    pose: np.ndarray
    """The camera's planar pose (x, y, yaw) in the odometry frame."""
    features: np.ndarray
    """(C, h, w) matching features."""


def match_model_path(onnx_path: str | os.PathLike) -> Path:
    """Where the matching-feature graph of an exported multi-frame model lies: ``NAME.match.onnx`` beside
    ``NAME.onnx``."""
    return Path(onnx_path).with_suffix(".match.onnx")


def output_names(config: I2SConfig) -> tuple[str, ...]:
    """The network outputs the predictor uses (and the ONNX export keeps)."""
    return ("log_depth",) if config.head == "depth" else ("logit", "z", "x")


class I2SPredictor:
    """Runs an I2S model (or a depth baseline) on single images, with PyTorch or onnxruntime.

    Args:
        config: the network configuration.
        run: a function (images (1,3,H,W), h_max (1,1), camera (1,5), history) float32 -> the arrays of
            :func:`output_names`: (logit, z, x) each (1, 1, W_s), or log_depth (1, H, W); ``history`` is None or,
            for a multi-frame model, (features (1, N, C, h, w), poses (1, N, 3), valid (1, N)).
        match: for a multi-frame model, a function images (1,3,H,W) -> (1, C, h, w) matching features.
        tau: validity threshold (paper Eq. 6).
        rule: for a depth network, how its depth becomes a scan: ``colmin`` (depth-colmin) or ``centerrow``
            (depth-centerrow).
        ground_tolerance_m: for a depth network, pixels lower than this above the floor are ground.
    """

    def __init__(
        self,
        config: I2SConfig,
        run,
        tau: float = 0.5,
        rule: str = "colmin",
        ground_tolerance_m: float = 0.05,
        match=None,
        keyframes: KeyframeRule | None = None,
    ) -> None:
        if rule not in ("colmin", "centerrow"):
            raise InputError(f"rule = {rule!r}: must be colmin or centerrow")
        if config.history and match is None:
            raise InputError("a multi-frame model needs its matching-feature function (match)")
        self.config, self._run, self.tau = config, run, tau
        self.rule, self.ground_tolerance_m = rule, ground_tolerance_m
        self._match, self.keyframe_rule = match, keyframes or KeyframeRule()
        self._keyframes: list[_Keyframe] = []
        self._warned: set[str] = set()

    def reset_history(self) -> None:
        """Forget the earlier frames of a multi-frame model (a new drive, or odometry that jumped)."""
        self._keyframes.clear()

    @classmethod
    def load(
        cls, path: str | os.PathLike, *, device: str = "cpu", tau: float = 0.5, threads: int = 0, rule: str = "colmin"
    ) -> I2SPredictor:
        """A predictor for a run folder, a ``model.safetensors``, an exported ``.onnx`` file, or ``default``
        (the built-in model, :func:`default_model_path`). ``device`` (auto, cpu, cuda, cuda:N) places a PyTorch
        model; an ``.onnx`` one runs on onnxruntime's CPU provider.

        Raises:
            InputError: a model that cannot be read. ConfigError: a device this machine does not have.
        """
        path = default_model_path() if str(path) == "default" else Path(path)
        if path.suffix == ".onnx":
            return cls._onnx(path, tau, threads, rule)
        import torch

        from agninav.perception.checkpoint import load_model
        from agninav.perception.device import torch_device

        device = torch_device(device)

        if threads:
            torch.set_num_threads(threads)
        model = load_model(path, device)
        names = output_names(model.config)

        def tensors(*arrays):
            return (torch.from_numpy(a).to(device) for a in arrays)

        @torch.no_grad()
        def run(images, h_max, camera, history=None):
            out = model(*tensors(images, h_max, camera), *(tensors(*history) if history else ()))
            return tuple(out[k].float().cpu().numpy() for k in names)

        @torch.no_grad()
        def match(images):
            return model.match_features(*tensors(images)).float().cpu().numpy()

        return cls(model.config, run, tau, rule, match=match if model.config.history else None)

    @classmethod
    def _onnx(cls, path: Path, tau: float, threads: int, rule: str) -> I2SPredictor:
        import onnxruntime as ort

        from agninav.config import load_yaml

        config_path = path.with_suffix(".yaml")
        if not config_path.is_file():
            raise InputError(f"{config_path}: an exported model needs its config beside it")
        config = load_yaml(I2SConfig, config_path)
        options = ort.SessionOptions()
        if threads:
            options.intra_op_num_threads = threads
        session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        half = session.get_inputs()[0].type == "tensor(float16)"

        names = output_names(config)
        wanted = {i.name for i in session.get_inputs()}
        match = None
        if config.history:
            match_path = match_model_path(path)
            if not match_path.is_file():
                raise InputError(f"{match_path}: a multi-frame model's matching features are exported beside it")
            matcher = ort.InferenceSession(str(match_path), options, providers=["CPUExecutionProvider"])

            def match(images):
                return matcher.run(None, {"images": images.astype(np.float16) if half else images})[0].astype(
                    np.float32
                )

        def run(images, h_max, camera, history=None):
            feed = {"images": images.astype(np.float16) if half else images, "h_max": h_max, "camera": camera}
            if config.history:
                n, shape = config.history, (config.match_dim, -(-config.image_height // 2), -(-config.image_width // 2))
                features, poses, valid = history or (
                    np.zeros((1, n, *shape), np.float32),
                    np.zeros((1, n, 3), np.float32),
                    np.zeros((1, n), np.float32),
                )
                feed.update(
                    history_features=features.astype(np.float16) if half else features,
                    history_poses=poses,
                    history_valid=valid,
                )
            return tuple(o.astype(np.float32) for o in session.run(list(names), {k: feed[k] for k in wanted}))

        return cls(config, run, tau, rule, match=match)

    def _warn_once(self, key: str, message: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            log.warning(message)

    def predict(
        self,
        image: np.ndarray,
        h_max: float,
        camera: CalibratedCamera,
        attitude: tuple[float, float] | None = None,
        odometry: tuple[float, float, float] | None = None,
    ) -> Prediction:
        """Predict the pseudo-scan of one image.

        Args:
            image: (H, W, 3) uint8 RGB at the camera's calibrated size.
            h_max: collision height of the robot, metres.
            camera: calibration and mounting of the camera.
            attitude: optional IMU (pitch, roll) of the camera, radians: the image is levelled first.
            odometry: the robot base's pose (x, y, yaw; metres, radians) in its odometry frame when the image was
                taken; a multi-frame model reads earlier frames with it (the module docstring). Ignored by
                single-frame models; None: the single-frame answer.

        Raises:
            InputError: an image of the wrong size or type, a non-finite H_max, attitude or odometry, or an
                H_max above a height-bin model's top bin (it would answer for a lower robot).
        """
        image = np.asarray(image)
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
            raise InputError(f"image is {image.dtype}{list(image.shape)}: expected (H, W, 3) uint8 RGB")
        camera.intrinsics.check_image(image.shape[:2], "image")
        if not np.isfinite(h_max) or h_max <= 0:
            raise InputError(f"h_max = {h_max}: must be a positive number of metres")
        lo, hi = self.config.h_max_range
        top = self.config.height_bins[-1]
        if self.config.head != "depth" and self.config.conditioning == "height-bins" and h_max > top + 1e-6:
            raise InputError(
                f"h_max = {h_max:.2f} m is above this model's top height bin ({top:.2f} m): it cannot answer for "
                "so tall a robot (use a model trained up to its height)"
            )
        if not lo - 1e-6 <= h_max <= hi + 1e-6:
            self._warn_once("h_max", f"h_max = {h_max:.2f} m is outside the trained range [{lo:.2f}, {hi:.2f}] m")
        k = camera.intrinsics
        if abs(k.width / k.height - self.config.image_width / self.config.image_height) > 0.02 * k.width / k.height:
            self._warn_once(
                "aspect",
                f"a {k.width}x{k.height} camera is resized to the network's "
                f"{self.config.image_width}x{self.config.image_height}: the aspect ratio changes",
            )
        if attitude is not None:
            pitch, roll = (float(a) for a in attitude)
            if not (np.isfinite(pitch) and np.isfinite(roll)):
                raise InputError(f"attitude = {attitude}: pitch and roll must be finite radians")
            camera = CalibratedCamera(camera.intrinsics, replace(camera.mount, pitch=pitch, roll=roll))
        if odometry is not None and not (len(odometry) == 3 and np.all(np.isfinite(odometry))):
            raise InputError(f"odometry = {odometry}: must be three finite numbers (x, y in metres, yaw in radians)")
        net_image, net_camera = prepare_image(image, camera, self.config)
        images = net_image.transpose(2, 0, 1)[None].astype(np.float32) / 255.0
        history = None
        if self.config.history:
            history = self._history(images, odometry, camera.mount.x_cam)
        outputs = self._run(images, np.array([[h_max]], np.float32), camera_vector(net_camera)[None], history)
        if self.config.head == "depth":
            x, z, validity = self._scan_from_depth(np.exp(outputs[0][0]), net_camera, h_max)
        else:
            logit, z, x = (o[0, 0] for o in outputs)
            validity = 1.0 / (1.0 + np.exp(-logit.astype(np.float64)))
        x_cols, z_cols = columns_from_prediction(x, z, validity, self.tau)
        scan = columns_to_laser_scan(x_cols, z_cols, net_camera, range_max=self.config.depth_max)
        return Prediction(x, z, validity, float(h_max), net_camera, scan, planner_scan(scan))

    def _history(self, images: np.ndarray, odometry, x_cam: float) -> tuple[np.ndarray, ...] | None:
        """The usable keyframes as the network's history inputs; keeps this frame when it is a new keyframe."""
        if odometry is None:
            self.reset_history()
            return None
        pose = camera_pose(np.asarray(odometry, np.float64), x_cam)
        rule = self.keyframe_rule
        self._keyframes = [k for k in self._keyframes if np.hypot(*(k.pose[:2] - pose[:2])) <= rule.range_m]
        usable = [k for k in self._keyframes if np.hypot(*(k.pose[:2] - pose[:2])) >= self.config.min_baseline_m]
        chosen = usable[-self.config.history :]
        history = None
        if chosen:
            n = self.config.history
            features = np.zeros((1, n, *chosen[0].features.shape), np.float32)
            poses, valid = np.zeros((1, n, 3), np.float32), np.zeros((1, n), np.float32)
            for slot, k in enumerate(chosen):
                features[0, slot], poses[0, slot], valid[0, slot] = k.features, relative_pose(k.pose, pose), 1.0
            history = (features, poses, valid)
        last = self._keyframes[-1].pose if self._keyframes else None
        if last is None or np.hypot(*(last[:2] - pose[:2])) >= rule.spacing_m:
            self._keyframes.append(_Keyframe(pose, self._match(images)[0]))
        return history

    def unknown_scan(self, camera: CalibratedCamera) -> LaserScan:
        """An all-NaN scan (REP-117: nothing known, so a planner stops) with the very geometry :meth:`predict`
        gives for images of ``camera``: what a node publishes when it has no usable image."""
        net_camera = network_camera(camera.levelled(), self.config)
        unknown = np.full(self.config.columns, np.nan)
        return columns_to_laser_scan(unknown, unknown, net_camera, range_max=self.config.depth_max)

    def _scan_from_depth(self, depth: np.ndarray, camera: CalibratedCamera, h_max: float):
        """A predicted depth map -> (x, z, validity) per scan column, by the column-min or centre-row rule.

        Validity is 1 for an obstacle, 0 for free and NaN for unknown columns.
        """
        depth = depth.astype(np.float32)
        if self.rule == "colmin":
            rows = np.arange(depth.shape[0], dtype=np.float64)[:, None]
            ground = level_height(rows, depth, camera.intrinsics, camera.mount.z_cam) < self.ground_tolerance_m
            labels = column_min(depth, ground, camera, h_max, r_max=self.config.depth_max)
        else:
            labels = center_row(depth, camera, r_max=self.config.depth_max)
        valid, z, x, supervised = group_columns(labels, self.config.columns)
        return x, np.where(valid > 0, z, np.inf), np.where(supervised > 0, valid, np.nan)


def export_onnx(model_path: str | os.PathLike, out: str | os.PathLike, *, fp16: bool = False) -> Path:
    """Export an I2S model to ONNX (inputs images, h_max, camera; outputs logit, z, x) with its config; a
    multi-frame model also takes history_features, history_poses and history_valid, and its matching-feature
    graph (images -> features) goes to :func:`match_model_path`.

    Raises:
        InputError: when the model cannot be loaded.
    """
    import torch

    from agninav.atomic import atomic_output
    from agninav.config import save_yaml
    from agninav.perception.checkpoint import load_model

    model = load_model(model_path)
    c = model.config
    dtype = torch.float16 if fp16 else torch.float32
    model = model.half() if fp16 else model

    class _Scan(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.model = model

        def forward(self, images, h_max, camera, *history):
            out = self.model(
                images, h_max.to(images.dtype), camera.to(images.dtype), *(h.to(images.dtype) for h in history)
            )
            return tuple(out[k] for k in output_names(c))

    class _Match(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.model = model

        def forward(self, images):
            return self.model.match_features(images)

    images = torch.rand(1, 3, c.image_height, c.image_width, dtype=dtype)
    example = (
        images,
        torch.tensor([[0.5]]),
        torch.tensor([[c.image_width / 2, c.image_width / 2, c.image_width / 2 - 0.5, c.image_height / 2 - 0.5, 0.5]]),
    )
    names = ["images", "h_max", "camera"]
    if c.history:
        with torch.no_grad():
            features = model.match_features(images)
        example += (
            features[:, None].expand(-1, c.history, -1, -1, -1).contiguous(),
            torch.tensor([[[-0.2 * (i + 1), 0.0, 0.0] for i in range(c.history)]]),
            torch.ones(1, c.history),
        )
        names += ["history_features", "history_poses", "history_valid"]
    out = Path(out)
    graphs = [(_Scan(), example, names, list(output_names(c)), out)]
    if c.history:
        graphs.append((_Match(), (images,), ["images"], ["features"], match_model_path(out)))
    for module, inputs, input_names, output_names_, path in graphs:
        with atomic_output(path) as tmp, warnings.catch_warnings():
            # The tracer warns where the model branches on shapes; the graph is for the config's one image size.
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            torch.onnx.export(
                module.eval(),
                inputs,
                str(tmp),
                input_names=input_names,
                output_names=output_names_,
                dynamo=False,
                opset_version=17,
            )
    save_yaml(c, out.with_suffix(".yaml"))
    return out
