"""The end-to-end baseline: one camera image, the goal and the current velocity to a velocity command.

It stands for the paper's E2E DRL baseline (Kulhanek et al. 2021, a visual navigation policy pre-trained in
simulation; the paper's Table V): a policy that learns perception and control together, for the one body it
was trained on. It is given no c_e: what it knows of the robot's height and footprint is what its training
body taught it, which is the paper's point (c_e-conditioned scans transfer, an end-to-end policy does not).
Trained by imitation of the DRL-DCLP expert with DAgger rounds in the MuJoCo closed loop
(:mod:`agninav.baselines.e2e_train`), not by visual RL, which is too slow on CPUs to be a fair baseline.

The network (:class:`E2ENet`): an encoder over the RGB image at the camera's resolution, its feature map
averaged to a grid (``pool``, 2 x 4 by default: where in the image an obstacle is), concatenated with the state
(goal distance / 5 m, sine and cosine of its bearing, v / v_max, w / w_max) into a two-layer MLP whose tanh
outputs are the command normalised by the robot's limits: (v / v_max, w / w_max), reverse allowed. The encoder
is either four strided 3 x 3 convolutions (the first 5 x 5) trained with the policy (``encoder="cnn"``), or
the backbone and SDT neck of an I2S model, frozen (``encoder="i2s"``: a visual encoder pre-trained on the
project's perception task, as visual navigation policies are commonly given one; it never sees c_e, whose
H_max enters I2S only after the neck). Deployed on another robot, it commands that robot's limits (the only
thing of the new body it is told).

:class:`E2EPlanner` is the deployable policy: the :class:`agninav.planner.local.LocalPlanner` interface
(``reset``, ``act``) plus ``see(rgb)``, which the closed loop calls with every camera frame that arrives.
Safety: no image yet, or an all-NaN scan (the closed loop's watchdog: no fresh frame for 0.3 s), stops the
robot; a non-finite goal or velocity is an :class:`agninav.errors.InputError`; the command stays inside the
limits. It has no safety shield: the baseline is the policy alone, as the paper's is.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import yaml
from torch import nn

from agninav.atomic import atomic_write_bytes
from agninav.config import from_dict, load_yaml, save_yaml
from agninav.errors import ConfigError, InputError
from agninav.perception.config import I2SConfig
from agninav.perception.model import add_encoder, encode

MODEL_DIR = Path(__file__).parent / "models"
"""Built-in E2E policies, one folder each (``model.safetensors``, ``config.yaml``, ``MODEL_CARD.md``; with the
I2S encoder also ``encoder.yaml``)."""
STATE_SIZE = 5
GOAL_SCALE_M = 5.0
"""Goal distances are divided by this (and clipped to 2) for the network."""
ENCODERS = ("cnn", "i2s")
ENCODER_CONFIG = "encoder.yaml"
"""The I2S configuration of a policy whose encoder is an I2S backbone and neck (its shape; weights in the policy)."""


@dataclass(frozen=True)
class E2EConfig:
    """The shape of an :class:`E2ENet`."""

    image_width: int = 168
    """Input image width, pixels (the closed loop's camera: 168 x 126)."""
    image_height: int = 126
    encoder: str = "cnn"
    """"cnn": strided convolutions trained with the policy; "i2s": the backbone and SDT neck of an I2S model,
    frozen (a visual encoder pre-trained on the project's perception task, before any c_e is given)."""
    channels: tuple[int, ...] = (16, 32, 64, 64)
    """Output channels of the CNN encoder's strided convolutions."""
    pool: tuple[int, int] = (2, 4)
    """The grid (rows, columns) the encoder's feature map is averaged to: where in the image things are."""
    hidden: int = 128
    """Width of the MLP's two hidden layers."""
    i2s_model: str = ""
    """With the I2S encoder: the perception model its weights were taken from (informational)."""
    trained_on: str = ""
    """The robot profile whose body and camera it was trained with (informational)."""

    def __post_init__(self) -> None:
        if self.image_width < 16 or self.image_height < 16:
            raise ConfigError(f"image {self.image_width} x {self.image_height}: must be at least 16 x 16 pixels")
        if self.encoder not in ENCODERS:
            raise ConfigError(f"encoder = {self.encoder!r}: must be one of {ENCODERS}")
        if not self.channels or min(self.channels) < 1 or self.hidden < 1 or min(self.pool) < 1:
            raise ConfigError(f"channels = {self.channels}, hidden = {self.hidden}, pool = {self.pool}: must be >= 1")


class FrozenI2SEncoder(nn.Module):
    """The backbone and SDT neck of an I2S model, never trained here: (B, 3, H, W) RGB in [0, 1] ->
    (B, sdt_dim, H / patch, W / patch) features (:mod:`agninav.perception.model`)."""

    def __init__(self, config: I2SConfig) -> None:
        super().__init__()
        add_encoder(self, config)
        self.requires_grad_(False)
        self.eval()

    def train(self, mode: bool = True) -> FrozenI2SEncoder:
        return super().train(False)  # frozen: no dropout, whatever the policy's mode

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return encode(self, images)[1]


class E2ENet(nn.Module):
    """(images (B, 3, H, W) float in [0, 1], state (B, 5) as :func:`state_vector` makes it) -> normalised command
    (B, 2) in [-1, 1]: ``policy(features(images), state)``. ``encoder_config``: the I2S configuration whose
    backbone and neck encode the image (``config.encoder == "i2s"`` only)."""

    def __init__(self, config: E2EConfig, encoder_config: I2SConfig | None = None) -> None:
        super().__init__()
        self.config = config
        if config.encoder == "i2s":
            if encoder_config is None:
                raise ConfigError("encoder = 'i2s' needs the I2S configuration of its backbone and neck")
            self.encoder_config = encoder_config
            self.encoder = FrozenI2SEncoder(encoder_config)
            width = encoder_config.sdt_dim
        else:
            layers, width = [], 3
            for i, channels in enumerate(config.channels):
                kernel = 5 if i == 0 else 3
                layers += [nn.Conv2d(width, channels, kernel, stride=2, padding=kernel // 2), nn.ReLU()]
                width = channels
            self.encoder_config = None
            self.encoder = nn.Sequential(*layers)
        self.pool = nn.Sequential(nn.AdaptiveAvgPool2d(config.pool), nn.Flatten())
        self.head = nn.Sequential(
            nn.Linear(width * config.pool[0] * config.pool[1] + STATE_SIZE, config.hidden),
            nn.ReLU(),
            nn.Linear(config.hidden, config.hidden),
            nn.ReLU(),
            nn.Linear(config.hidden, 2),
            nn.Tanh(),
        )

    @property
    def frozen_encoder(self) -> bool:
        """Whether the encoder is not trained (its features can be computed once per image)."""
        return self.config.encoder == "i2s"

    def features(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) in [0, 1] -> the encoder's feature map (B, C, h, w)."""
        return self.encoder(images) if self.frozen_encoder else self.encoder(images - 0.5)

    def policy(self, features: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """Feature map (B, C, h, w) and state (B, 5) -> normalised command (B, 2)."""
        return self.head(torch.cat([self.pool(features.float()), state], dim=1))

    def forward(self, images: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        return self.policy(self.features(images), state)


def i2s_encoder_net(config: E2EConfig, i2s_model: str | os.PathLike) -> E2ENet:
    """A new :class:`E2ENet` (``config.encoder == "i2s"``) whose encoder holds the backbone and neck weights of
    the I2S model ``i2s_model`` (a model folder or weights file, :func:`agninav.perception.checkpoint.load_model`);
    the head is freshly initialised.

    Raises:
        ConfigError: the model's input size is not the policy's image size.
    """
    from agninav.perception.checkpoint import load_model

    i2s = load_model(i2s_model)
    c = i2s.config
    if (c.image_width, c.image_height) != (config.image_width, config.image_height):
        raise ConfigError(
            f"{i2s_model}: input {c.image_width} x {c.image_height}, the policy's images are "
            f"{config.image_width} x {config.image_height}"
        )
    net = E2ENet(config, c)
    net.encoder.backbone.load_state_dict(i2s.backbone.state_dict())
    net.encoder.sdt.load_state_dict(i2s.sdt.state_dict())
    return net


def state_vector(goal: np.ndarray, velocity, limits) -> np.ndarray:
    """The network's state input: goal (x, y) in the base frame, metres, -> (distance / 5 m clipped to 2, sin and
    cos of its bearing); velocity (v, w) divided by limits (v_max, w_max, ...). (5,) float32."""
    distance = math.hypot(goal[0], goal[1])
    bearing = math.atan2(goal[1], goal[0])
    v_max, w_max = limits[0], limits[1]
    return np.array(
        [
            min(distance / GOAL_SCALE_M, 2.0),
            math.sin(bearing),
            math.cos(bearing),
            velocity[0] / v_max,
            velocity[1] / w_max,
        ],
        np.float32,
    )


def image_tensor(rgb: np.ndarray) -> torch.Tensor:
    """(H, W, 3) or (N, H, W, 3) uint8 -> (N, 3, H, W) float32 in [0, 1]."""
    array = torch.from_numpy(np.ascontiguousarray(rgb))
    if array.ndim == 3:
        array = array[None]
    return array.permute(0, 3, 1, 2).float().div_(255.0)


def save_e2e(model: E2ENet, folder: str | os.PathLike) -> Path:
    """Write ``model.safetensors`` and ``config.yaml`` into ``folder`` (each atomically); returns the weights."""
    from safetensors.torch import save

    folder = Path(folder)
    weights = folder / "model.safetensors"
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    atomic_write_bytes(weights, save(state, metadata={"format": "agninav-e2e"}))
    atomic_write_bytes(folder / "config.yaml", yaml.safe_dump(asdict(model.config), sort_keys=False).encode())
    if model.encoder_config is not None:
        save_yaml(model.encoder_config, folder / ENCODER_CONFIG)
    return weights


def e2e_location(name: str) -> Path:
    """The folder of an E2E policy: a built-in name (:data:`MODEL_DIR`), a model folder or a run folder."""
    path = MODEL_DIR / name if (MODEL_DIR / name / "model.safetensors").is_file() else Path(name)
    return path.parent if path.suffix == ".safetensors" else path


def load_e2e(name: str | os.PathLike) -> E2ENet:
    """An :class:`E2ENet` from :func:`e2e_location` of ``name``, on the CPU, in eval mode.

    Raises:
        ConfigError: no such model, or weights that do not fit its config.
    """
    from safetensors.torch import load_file

    folder = e2e_location(str(name))
    weights, config_file = folder / "model.safetensors", folder / "config.yaml"
    if not (weights.is_file() and config_file.is_file()):
        raise ConfigError(f"{folder}: not an E2E policy (needs model.safetensors and config.yaml)")
    config = from_dict(E2EConfig, yaml.safe_load(config_file.read_text()) or {})
    encoder_file = folder / ENCODER_CONFIG
    if config.encoder == "i2s" and not encoder_file.is_file():
        raise ConfigError(f"{folder}: an I2S-encoder policy needs {ENCODER_CONFIG}")
    model = E2ENet(config, load_yaml(I2SConfig, encoder_file) if config.encoder == "i2s" else None)
    try:
        model.load_state_dict(load_file(str(weights)))
    except (RuntimeError, OSError) as exc:
        raise ConfigError(f"{weights}: does not fit {config_file} ({exc})") from None
    return model.eval()


class E2EPlanner:
    """The E2E policy deployed: ``see(rgb)`` with each frame, ``act(...)`` each control step (module doc)."""

    def __init__(self, model: E2ENet) -> None:
        self.model = model.eval()
        self._rgb: np.ndarray | None = None

    def reset(self) -> None:
        """A new trial: forget the last image."""
        self._rgb = None

    def see(self, rgb: np.ndarray) -> None:
        """The newest camera image, (H, W, 3) uint8 at the network's input size."""
        c = self.model.config
        if rgb.shape != (c.image_height, c.image_width, 3) or rgb.dtype != np.uint8:
            raise InputError(
                f"E2E image {rgb.shape} {rgb.dtype}: expected ({c.image_height}, {c.image_width}, 3) uint8"
            )
        self._rgb = rgb

    def act(self, scan, goal, velocity, footprint, limits) -> tuple[float, float]:
        """(v, w) in m/s and rad/s for goal (x, y) in the base frame (m), velocity (v, w) and limits
        (v_max, w_max, a_max, alpha_max). ``footprint`` is not read (the policy knows only its training body);
        ``scan`` only for the watchdog: all NaN means no fresh frame, and the robot stops."""
        if self._rgb is None or not np.isfinite(np.asarray(scan, np.float64)).any():
            return 0.0, 0.0
        state_in = np.array([*goal, *velocity], np.float64)
        if not np.isfinite(state_in).all():
            raise InputError(f"E2E goal {tuple(goal)} or velocity {tuple(velocity)}: must be finite")
        with torch.inference_mode():
            state = torch.from_numpy(state_vector(goal, velocity, limits))[None]
            out = self.model(image_tensor(self._rgb), state)[0].numpy().astype(np.float64)
        v_max, w_max = limits[0], limits[1]
        return float(np.clip(out[0], -1, 1) * v_max), float(np.clip(out[1], -1, 1) * w_max)
