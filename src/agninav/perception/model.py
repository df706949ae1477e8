"""The I2S network: backbone -> SDT -> scan decoder (+ auxiliary depth), and its input conventions.

Inputs (all at the network's input resolution, see :class:`agninav.perception.config.I2SConfig`):

- ``images``: (B, 3, H, W) float RGB in [0, 1] (normalised with the ImageNet statistics inside);
- ``h_max``: (B, M) collision heights in metres, one scan per entry;
- ``camera``: (B, 5) fx, fy, cx, cy (pixels) and z_cam (metres) of the levelled camera;
- multi-frame models (``config.history`` N > 0) also take the earlier frames: ``history_features`` (B, N, C, h, w)
  from :meth:`I2S.match_features` of each earlier image, ``history_poses`` (B, N, 3) each earlier level camera's
  planar pose in the current one's frame (x forward, y left, m; yaw, rad) and ``history_valid`` (B, N) 1 or 0
  (:mod:`agninav.perception.stereo`); without them the answer is the single-frame one.

Outputs: ``logit``, ``z`` and ``x`` (B, M, W_s) per scan column, in the level optical frame (x right, z
forward, metres; validity = sigmoid(logit)), ``depth`` (B, 2R, 2Q) auxiliary log depth, and for a multi-frame model
given earlier frames ``sweep_logits`` (B, K, h, w), the plane sweep's scores of its depth hypotheses.
"""

from __future__ import annotations

import torch
from torch import nn

from agninav.perception.backbone import IMAGENET_MEAN, IMAGENET_STD, Backbone
from agninav.perception.config import CameraInput, I2SConfig
from agninav.perception.heads import (
    ColumnDecoder,
    DenseDepthDecoder,
    DepthHead,
    ScanFormer,
    SpatialDepthTransformer,
    cumulative_over_bins,
    select_bins,
)


def add_encoder(module: nn.Module, config: I2SConfig) -> None:
    """Give ``module`` the parts I2S and the depth baselines share: backbone, SDT neck, input normalisation."""
    b = config.backbone
    module.backbone = Backbone(b, (config.image_height, config.image_width))
    module.sdt = SpatialDepthTransformer(b.hidden_size, len(b.feature_layers), config.sdt_dim, config.sdt_blocks)
    module.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
    module.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)


def encode(module: nn.Module, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(normalised images, SDT features (B, sdt_dim, H / patch, W / patch)) of (B, 3, H, W) RGB in [0, 1], by the
    parts :func:`add_encoder` gave ``module``."""
    x = (images - module.mean) / module.std
    return x, module.sdt(module.backbone(x))


class I2S(nn.Module):
    """image2scan: one RGB image and H_max -> a W_s-column pseudo-scan."""

    def __init__(self, config: I2SConfig) -> None:
        super().__init__()
        self.config = config
        add_encoder(self, config)
        self.decoder = ScanFormer(config) if config.head == "scanformer" else ColumnDecoder(config)
        self.depth_head = DepthHead(config.sdt_dim)
        self.register_buffer("edges", torch.tensor(config.height_bins, dtype=torch.float32), persistent=False)
        self.register_buffer(
            "column_centres",
            (torch.arange(config.columns, dtype=torch.float32) + 0.5) * (config.image_width / config.columns) - 0.5,
            persistent=False,
        )

    def forward(
        self,
        images: torch.Tensor,
        h_max: torch.Tensor,
        camera: torch.Tensor,
        history_features: torch.Tensor | None = None,
        history_poses: torch.Tensor | None = None,
        history_valid: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        x, features = encode(self, images)
        planes = None
        if isinstance(self.decoder, ColumnDecoder):
            history = None
            if history_features is not None and self.config.history:
                history = (history_features, history_poses, history_valid)
            logit, z, dx, planes = self.decoder(x, features, h_max, camera, history)
        else:
            logit, z, dx = self.decoder(features, h_max)
        if self.config.conditioning == "height-bins":
            logit, z, dx = cumulative_over_bins(logit, z, dx, self.config.depth_max)
            index = select_bins(h_max, self.edges)[..., None].expand(-1, -1, logit.shape[-1])
            logit, z, dx = (t.gather(1, index) for t in (logit, z, dx))
        c_x, f_x = camera[:, CameraInput.CX, None], camera[:, CameraInput.FX, None]
        tangent = (self.column_centres[None, :] - c_x) / f_x  # (B, W_s)
        out = {"logit": logit, "z": z, "x": z * (tangent[:, None, :] + dx), "depth": self.depth_head(features)}
        if planes is not None:
            out["sweep_logits"] = planes
        return out

    def match_features(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) RGB in [0, 1] -> (B, C, h, w) matching features of a multi-frame model: what a robot
        caches per earlier frame (:class:`agninav.perception.stereo.MatchEncoder`)."""
        if getattr(self.decoder, "motion", None) is None:
            raise ValueError("match_features: this model reads one frame (config.history = 0)")
        return self.decoder.motion.match((images - self.mean) / self.std)

    def parameter_groups(self, backbone_lr: float, head_lr: float, weight_decay: float) -> list[dict]:
        """AdamW groups: the backbone at ``backbone_lr``, everything else at ``head_lr``."""
        backbone = list(self.backbone.parameters())
        ids = {id(p) for p in backbone}
        heads = [p for p in self.parameters() if id(p) not in ids]
        return [
            {"params": backbone, "lr": backbone_lr, "weight_decay": weight_decay},
            {"params": heads, "lr": head_lr, "weight_decay": weight_decay},
        ]


class DepthNet(nn.Module):
    """The depth baselines' network: the I2S backbone family with a dense log-depth decoder.

    Same call as :class:`I2S` (``h_max`` and ``camera`` are ignored); outputs ``log_depth`` (B, H, W) at the
    network input resolution. The scan comes from :func:`agninav.labels.column_min` or
    :func:`agninav.labels.center_row` on ``exp(log_depth)`` (:mod:`agninav.perception.predict`).
    """

    def __init__(self, config: I2SConfig) -> None:
        super().__init__()
        self.config = config
        add_encoder(self, config)
        self.decoder = DenseDepthDecoder(config)

    def forward(self, images: torch.Tensor, h_max: torch.Tensor, camera: torch.Tensor) -> dict[str, torch.Tensor]:
        x, features = encode(self, images)
        return {"log_depth": self.decoder(x, features)}

    parameter_groups = I2S.parameter_groups


def build_model(config: I2SConfig) -> I2S | DepthNet:
    """The network a configuration describes."""
    return DepthNet(config) if config.head == "depth" else I2S(config)
