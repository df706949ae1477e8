"""Motion stereo of the multi-frame I2S: a plane-sweep cost volume between the current frame and earlier ones.

One image leaves the range of an overhang to a guess: its underside below the horizon looks like the floor
z_cam / (z_cam - h_b) times farther. A robot that moved between two frames sees a floor point and an overhang
of the same image row shift by different amounts (motion parallax), which fixes the range with no learned prior.
For every pixel of the current level image at half resolution and each of K depth hypotheses (fronto-parallel
planes, uniform in inverse depth from ``sweep_near_m`` to ``depth_max``), the point is carried into an earlier
level camera by the odometry's relative planar pose and projected; the earlier frame's matching features are
sampled there and correlated with the current pixel's. The correlation minus its mean over the hypotheses is
the cost volume. It is exactly zero where nothing is known (no earlier frame, a baseline below
``min_baseline_m``, a point outside the earlier image), and the layers that read it have no bias, so without
motion the network gives exactly its single-frame answer.

Conventions. ``history_poses`` (B, N, 3): each earlier level camera's planar pose in the current level camera's
planar frame, x forward and y left in metres, yaw counter-clockwise in radians (REP-103); both level cameras
are at the same height (a gait's bob of 1-2 cm is ignored). Level optical frame: x right, y down, z forward.
Matching features are computed once per frame (:meth:`MatchEncoder.forward`), so a deployed robot caches them
for its earlier frames instead of recomputing them.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from agninav.perception.config import CameraInput, I2SConfig


class MatchEncoder(nn.Module):
    """(B, 3, H, W) normalised images -> (B, C, ceil(H/2), ceil(W/2)) unit-length matching features."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(3, dim, 3, stride=2, padding=1), nn.GELU(), nn.Conv2d(dim, dim, 3, padding=1)
        )

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return F.normalize(self.net(images), dim=1)


def camera_pose(base_pose: np.ndarray, x_cam: float) -> np.ndarray:
    """A base pose (x, y, yaw) in an odometry frame -> the planar pose of a camera ``x_cam`` metres ahead of it."""
    x, y, yaw = (float(a) for a in base_pose)
    return np.array([x + x_cam * math.cos(yaw), y + x_cam * math.sin(yaw), yaw])


def relative_pose(earlier: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Planar poses (x, y, yaw) of an earlier and the current camera in one odometry frame -> the earlier camera's
    pose in the current camera's planar frame (the ``history_poses`` convention)."""
    dx, dy = earlier[0] - current[0], earlier[1] - current[1]
    c, s = math.cos(current[2]), math.sin(current[2])
    yaw = math.atan2(math.sin(earlier[2] - current[2]), math.cos(earlier[2] - current[2]))
    return np.array([c * dx + s * dy, -s * dx + c * dy, yaw], np.float32)


def sample_bilinear(features: torch.Tensor, u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Bilinear samples of ``features`` (B, C, h, w) at pixel positions ``u`` (column) and ``v`` (row), (B, P) each
    -> (B, C, P); corners outside the map count zero. The values of ``F.grid_sample(align_corners=True,
    padding_mode="zeros")``, written with gathers because onnxruntime's GridSample is 2.6x slower on a CPU."""
    b, c, h, w = features.shape
    flat = features.reshape(b, c, h * w)
    u0, v0 = torch.floor(u), torch.floor(v)
    out = features.new_zeros(b, c, u.shape[1])
    for du in (0.0, 1.0):
        for dv in (0.0, 1.0):
            uu, vv = u0 + du, v0 + dv
            weight = (1.0 - (u - uu).abs()) * (1.0 - (v - vv).abs())
            weight = weight * ((uu >= 0) & (uu <= w - 1) & (vv >= 0) & (vv <= h - 1)).to(weight.dtype)
            index = (vv.clamp(0, h - 1) * w + uu.clamp(0, w - 1)).long()
            out = out + torch.gather(flat, 2, index[:, None, :].expand(-1, c, -1)) * weight[:, None, :]
    return out


class PlaneSweep(nn.Module):
    """The cost volume (B, K, h, w) of the current features against N earlier frames (see the module docstring)."""

    def __init__(self, config: I2SConfig) -> None:
        super().__init__()
        inverse = torch.linspace(1.0 / config.sweep_near_m, 1.0 / config.depth_max, config.sweep_planes)
        self.register_buffer("depths", 1.0 / inverse, persistent=False)
        self.min_baseline_m = config.min_baseline_m

    def forward(
        self,
        current: torch.Tensor,
        history: torch.Tensor,
        poses: torch.Tensor,
        valid: torch.Tensor,
        camera: torch.Tensor,
    ) -> torch.Tensor:
        """current (B, C, h, w), history (B, N, C, h, w), poses (B, N, 3), valid (B, N) in {0, 1}, camera (B, 5) at
        the network input (pixels; features are at half its resolution) -> (B, K, h, w)."""
        b, n, c, h, w = history.shape
        k = self.depths.shape[0]
        fx, fy, cx, cy = (camera[:, i].view(b, 1, 1, 1, 1) for i in range(4))
        # Integer ranges cast afterwards: ONNX export has no float16 Range.
        u = 2.0 * torch.arange(w, device=current.device).to(current.dtype).view(1, 1, 1, 1, w)
        v = 2.0 * torch.arange(h, device=current.device).to(current.dtype).view(1, 1, 1, h, 1)
        d = self.depths.to(current.dtype).view(1, 1, k, 1, 1)
        forward, left, down = d, -(u - cx) / fx * d, (v - cy) / fy * d  # (B, 1, K, h or 1, w or 1)
        px, py, yaw = (poses[..., i].view(b, n, 1, 1, 1) for i in range(3))
        cos, sin = torch.cos(yaw), torch.sin(yaw)
        ahead = cos * (forward - px) + sin * (left - py)  # in the earlier camera's planar frame
        side = -sin * (forward - px) + cos * (left - py)
        in_front = ahead > 0.05
        depth = torch.where(in_front, ahead, torch.ones_like(ahead))
        u_e, v_e = torch.broadcast_tensors(fx * (-side) / depth + cx, fy * down / depth + cy)  # (B, N, K, h, w) px
        u_half, v_half = u_e / 2.0, v_e / 2.0  # the features' pixels
        inside = in_front & (u_half >= 0) & (u_half <= w - 1) & (v_half >= 0) & (v_half <= h - 1)
        baseline = torch.sqrt(poses[..., 0] ** 2 + poses[..., 1] ** 2)  # (hypot has no ONNX form)
        usable = (valid > 0.5) & (baseline >= self.min_baseline_m)  # (B, N)
        mask = (inside & usable.view(b, n, 1, 1, 1)).to(current.dtype)
        warped = sample_bilinear(
            history.reshape(b * n, c, h, w), u_half.reshape(b * n, k * h * w), v_half.reshape(b * n, k * h * w)
        ).view(b, n, c, k, h, w)
        correlation = (warped * current[:, None, :, None]).sum(2) * mask  # (B, N, K, h, w)
        seen = mask.sum(2, keepdim=True)
        cost = (correlation - correlation.sum(2, keepdim=True) / seen.clamp(min=1.0)) * mask
        return cost.sum(1) / mask.sum(1).clamp(min=1.0)


class MotionFeatures(nn.Module):
    """Cost volume (B, K, h, w) -> (B, dim, rows, cols) features at the column decoder's grid; bias-free, so a
    zero cost volume (nothing known from motion) gives zero features."""

    def __init__(self, planes: int, dim: int) -> None:
        super().__init__()
        self.reduce = nn.Conv2d(planes, dim, 3, padding=1, bias=False)
        self.refine = nn.Conv2d(dim, dim, 3, padding=1, bias=False)

    def forward(self, cost: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        # Half the input resolution -> the column decoder's grid (strides 8 x 4 of the input); averaging, not
        # adaptive pooling, which has no ONNX form for these sizes.
        x = F.avg_pool2d(F.gelu(self.reduce(cost)), kernel_size=(4, 2), ceil_mode=True)
        if tuple(x.shape[-2:]) != tuple(size):
            x = F.interpolate(x, size=size, mode="bilinear", align_corners=False)
        return F.gelu(self.refine(x))


class MotionStereo(nn.Module):
    """Matching encoder, plane sweep and the features the column decoder fuses (``I2SConfig.history`` > 0)."""

    def __init__(self, config: I2SConfig, out_dim: int) -> None:
        super().__init__()
        self.match = MatchEncoder(config.match_dim)
        self.sweep = PlaneSweep(config)
        self.features = MotionFeatures(config.sweep_planes, out_dim)
        self.sweep_scale = nn.Parameter(torch.tensor(10.0))
        """Cost -> logits over the planes, for the training's sweep loss (the true depth's plane)."""

    def forward(
        self,
        images: torch.Tensor,
        history: torch.Tensor,
        poses: torch.Tensor,
        valid: torch.Tensor,
        camera: torch.Tensor,
        size: tuple[int, int],
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Normalised current images (B, 3, H, W) and the earlier frames' cached matching features -> (features
        (B, out_dim, *size), plane logits (B, K, h, w): the scaled cost volume, zero where motion tells nothing)."""
        cost = self.sweep(self.match(images), history, poses, valid, camera[:, : CameraInput.Z_CAM])
        return self.features(cost, size), cost * self.sweep_scale
