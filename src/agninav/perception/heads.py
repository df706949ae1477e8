"""I2S heads: the Spatial Depth Transformer (SDT) neck, the two scan decoders, and the auxiliary depth head.

Shapes: B images, C channels, (R, Q) the patch grid, W_s scan columns, M requested H_max values, K height
bins. Every decoder returns per requested H_max and column a validity logit, a forward depth z (metres,
level optical frame) and a lateral offset dx (the obstacle's x is z * (tan of the column ray + dx)).
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from agninav.perception.config import CameraInput, I2SConfig
from agninav.perception.stereo import MotionStereo

MOTION_CHANNELS = 32
"""Channels of the motion-stereo features the column decoder fuses (multi-frame models)."""


def sincos_1d(n: int, dim: int) -> torch.Tensor:
    """(n, dim) sine-cosine encodings of positions 0..n-1."""
    pos = torch.arange(n, dtype=torch.float32)[:, None]
    freq = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))
    out = torch.zeros(n, dim)
    out[:, 0::2] = torch.sin(pos * freq)
    out[:, 1::2] = torch.cos(pos * freq)
    return out


def sincos_2d(rows: int, cols: int, dim: int) -> torch.Tensor:
    """(rows * cols, dim) 2D sine-cosine encodings (half the channels for rows, half for columns)."""
    r = sincos_1d(rows, dim // 2)[:, None, :].expand(rows, cols, dim // 2)
    c = sincos_1d(cols, dim // 2)[None, :, :].expand(rows, cols, dim // 2)
    return torch.cat([r, c], dim=-1).reshape(rows * cols, dim)


class SpatialDepthTransformer(nn.Module):
    """SDT: per feature layer Linear + GELU, a softmax-weighted sum, and depth-wise conv residual blocks."""

    def __init__(self, in_dim: int, n_layers: int, dim: int, blocks: int) -> None:
        super().__init__()
        self.project = nn.ModuleList([nn.Sequential(nn.Linear(in_dim, dim), nn.GELU()) for _ in range(n_layers)])
        self.layer_logits = nn.Parameter(torch.zeros(n_layers))
        self.encoder = nn.ModuleList(
            [
                nn.Sequential(
                    nn.Conv2d(dim, dim, 3, padding=1, groups=dim),
                    nn.BatchNorm2d(dim),
                    nn.GELU(),
                    nn.Conv2d(dim, dim, 1),
                )
                for _ in range(blocks)
            ]
        )

    def forward(self, maps: list[torch.Tensor]) -> torch.Tensor:
        """maps: per layer (B, C_in, R, Q) -> (B, dim, R, Q)."""
        weights = torch.softmax(self.layer_logits, dim=0)
        x = sum(
            w * proj(m.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)
            for w, proj, m in zip(weights, self.project, maps, strict=True)
        )
        for block in self.encoder:
            x = x + block(x)
        return x


class HeightEmbedding(nn.Module):
    """H_max (metres) -> a learned embedding (the paper's MLP)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(1, dim), nn.GELU(), nn.Linear(dim, dim))

    def forward(self, h_max: torch.Tensor) -> torch.Tensor:
        return self.mlp(h_max[..., None])


def cumulative_over_bins(logit: torch.Tensor, z: torch.Tensor, dx: torch.Tensor, depth_max: float):
    """Height-bin outputs (B, K, W) -> the scan at every bin's upper edge, monotone in H_max.

    Validity is the running maximum over the bins below; depth the running minimum over the bins that
    claim an obstacle (logit > 0), so a higher H_max never removes an obstacle or moves one away.
    """
    far = torch.full_like(z[:, 0], 2.0 * depth_max)
    out_logit, out_z, out_dx = [logit[:, 0]], [torch.where(logit[:, 0] > 0, z[:, 0], far)], [dx[:, 0]]
    for k in range(1, logit.shape[1]):  # a loop, not cummax: ONNX has no cumulative max
        claim = torch.where(logit[:, k] > 0, z[:, k], far)
        nearer = claim < out_z[-1]
        out_logit.append(torch.maximum(out_logit[-1], logit[:, k]))
        out_z.append(torch.where(nearer, claim, out_z[-1]))
        out_dx.append(torch.where(nearer, dx[:, k], out_dx[-1]))
    z_cum = torch.stack(out_z, 1)
    # Where no bin claims an obstacle, keep the network's own depth so the regression still has a gradient.
    z_cum = torch.where(z_cum >= 2.0 * depth_max, z, z_cum)
    return torch.stack(out_logit, 1), z_cum, torch.stack(out_dx, 1)


def select_bins(h_max: torch.Tensor, edges: torch.Tensor) -> torch.Tensor:
    """(B, M) H_max -> (B, M) index of the first bin edge at or above it (the last for larger values)."""
    index = (h_max[..., None] > edges + 1e-6).sum(-1)
    return index.clamp(max=edges.shape[0] - 1)


class _CrossAttentionLayer(nn.Module):
    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.norm_q, self.norm_ff = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.attention = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.ff = nn.Sequential(nn.Linear(dim, 2 * dim), nn.GELU(), nn.Linear(2 * dim, dim))

    def forward(self, queries: torch.Tensor, memory: torch.Tensor, memory_pos: torch.Tensor) -> torch.Tensor:
        attended, _ = self.attention(self.norm_q(queries), memory + memory_pos, memory, need_weights=False)
        queries = queries + attended
        return queries + self.ff(self.norm_ff(queries))


class ScanFormer(nn.Module):
    """W_s learnable queries (+ 1D encodings, + H_max embedding) cross-attend to the SDT map (paper IV-C)."""

    def __init__(self, config: I2SConfig) -> None:
        super().__init__()
        c, d = config, config.decoder_dim
        self.config = config
        self.bins = len(c.height_bins) if c.conditioning == "height-bins" else 1
        self.queries = nn.Parameter(torch.randn(c.columns, d) * 0.02)
        self.register_buffer("query_pos", sincos_1d(c.columns, d), persistent=False)
        rows, cols = c.patch_grid
        self.register_buffer("memory_pos", sincos_2d(rows, cols, d), persistent=False)
        self.memory = nn.Linear(c.sdt_dim, d)
        self.height = HeightEmbedding(d) if c.conditioning == "concat" else None
        self.join = nn.Linear(2 * d, d) if self.height is not None else None
        self.layers = nn.ModuleList([_CrossAttentionLayer(d, c.decoder_heads) for _ in range(c.decoder_layers)])
        self.out = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, d), nn.GELU(), nn.Linear(d, 3 * self.bins))

    def forward(self, features: torch.Tensor, h_max: torch.Tensor):
        """features (B, C, R, Q), h_max (B, M) -> raw (logit, z, dx): (B, M, W_s) or per bin (B, K, W_s). (It
        regresses z itself, so it needs no camera.)"""
        b, m = h_max.shape
        memory = self.memory(features.flatten(2).transpose(1, 2))  # (B, R*Q, d)
        q = (self.queries + self.query_pos)[None].expand(b, -1, -1)
        if self.height is not None:  # one decoder pass per requested height
            emb = self.height(h_max)  # (B, M, d)
            q = self.join(
                torch.cat([q[:, None].expand(-1, m, -1, -1), emb[:, :, None].expand(-1, -1, q.shape[1], -1)], -1)
            )
            q = q.reshape(b * m, -1, q.shape[-1])
            memory = memory[:, None].expand(-1, m, -1, -1).reshape(b * m, *memory.shape[1:])
        for layer in self.layers:
            q = layer(q, memory, self.memory_pos)
        raw = self.out(q).reshape(b, -1, self.config.columns, self.bins, 3)  # (B, M or 1, W_s, K, 3)
        raw = raw.permute(0, 1, 3, 2, 4).reshape(b, -1, self.config.columns, 3)  # (B, M or K, W_s, 3)
        z = (F.softplus(raw[..., 1] + 1.0) + 0.05).clamp(max=1.5 * self.config.depth_max)
        return raw[..., 0], z, 0.1 * torch.tanh(raw[..., 2])


def image_stem(width: int, last_stride: tuple[int, int] = (2, 2)) -> nn.Sequential:
    """Three 3x3 convolutions (strides 2, 2, ``last_stride``) on the image: fine detail the patch grid loses."""
    return nn.Sequential(
        nn.Conv2d(3, 24, 3, stride=2, padding=1),
        nn.BatchNorm2d(24),
        nn.GELU(),
        nn.Conv2d(24, width, 3, stride=2, padding=1),
        nn.BatchNorm2d(width),
        nn.GELU(),
        nn.Conv2d(width, width, 3, stride=last_stride, padding=1),
        nn.BatchNorm2d(width),
        nn.GELU(),
    )


class ColumnDecoder(nn.Module):
    """Geometry-informed decoder: image-resolution columns predict their ground-contact row offset q.

    A small strided CNN on the image keeps fine columns (thin legs, poles) that the patch grid loses; the
    SDT map is upsampled onto it; each column's features over all rows (the vertical position is what
    matters) become one vector; a per-column MLP gives the validity logit and q = v_contact - c_y in input
    pixels, converted exactly with the camera: z = z_cam * f_y / q. An overhang with no ground contact in
    its column, or an obstacle whose contact lies below the image, has a virtual contact row (where the
    floor at its depth would be), which the network learns like any other.

    With ``config.history`` > 0 the fusion also reads the motion-stereo features of earlier frames
    (:class:`agninav.perception.stereo.MotionStereo`); they are zero without usable motion, and then the
    decoder's answer is its single-frame one.
    """

    def __init__(self, config: I2SConfig) -> None:
        super().__init__()
        c, d = config, config.decoder_dim
        self.config = config
        self.bins = len(c.height_bins) if c.conditioning == "height-bins" else 1
        stem = 48
        self.stem = image_stem(stem, last_stride=(2, 1))
        self.stem.eval()  # a probe for the stem's output height, whatever its strides (no batch-norm update)
        with torch.no_grad():
            self.rows = int(self.stem(torch.zeros(1, 3, c.image_height, 8)).shape[2])
        self.stem.train()
        self.motion = MotionStereo(config, MOTION_CHANNELS) if c.history else None
        motion = MOTION_CHANNELS if c.history else 0
        self.fuse = nn.Sequential(
            nn.Conv2d(stem + c.sdt_dim + motion, d, 3, padding=1),
            nn.BatchNorm2d(d),
            nn.GELU(),
            nn.Conv2d(d, d // 2, 1),
        )
        self.row_scale = c.image_height / 8  # q in pixels per unit of the raw output: starts near 3 m
        self.column = nn.Sequential(nn.Linear(self.rows * (d // 2), d), nn.GELU())
        self.widen = nn.Conv1d(d, d, 3, padding=1)
        self.height = HeightEmbedding(d) if c.conditioning == "concat" else None
        self.out = nn.Sequential(
            nn.Linear(2 * d if self.height is not None else d, d), nn.GELU(), nn.Linear(d, 3 * self.bins)
        )

    def forward(
        self,
        images: torch.Tensor,
        features: torch.Tensor,
        h_max: torch.Tensor,
        camera: torch.Tensor,
        history: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None,
    ):
        """``history``: the earlier frames' (matching features, poses, validity) of
        :class:`~agninav.perception.stereo.PlaneSweep` (None: none, the single-frame answer). Returns (logit, z, dx,
        plane logits of the sweep or None)."""
        b, m = h_max.shape
        fine = self.stem(images)  # (B, stem, rows, cols)
        coarse = F.interpolate(features, size=fine.shape[-2:], mode="bilinear", align_corners=False)
        parts, planes = [fine, coarse], None
        if self.motion is not None:
            if history is None:
                parts.append(fine.new_zeros(b, MOTION_CHANNELS, *fine.shape[-2:]))
            else:
                motion, planes = self.motion(images, *history, camera, fine.shape[-2:])
                parts.append(motion)
        x = self.fuse(torch.cat(parts, 1))  # (B, d/2, rows, cols)
        x = self.column(x.permute(0, 3, 1, 2).flatten(2))  # (B, cols, d)
        x = F.interpolate(x.transpose(1, 2), size=self.config.columns, mode="linear", align_corners=False)
        x = F.gelu(self.widen(x)).transpose(1, 2)  # (B, W_s, d)
        if self.height is not None:
            emb = self.height(h_max)[:, :, None].expand(-1, -1, x.shape[1], -1)  # (B, M, W_s, d)
            x = torch.cat([x[:, None].expand(-1, m, -1, -1), emb], -1)
        else:
            x = x[:, None]
        raw = self.out(x).reshape(b, -1, self.config.columns, self.bins, 3)
        raw = raw.permute(0, 1, 3, 2, 4).reshape(b, -1, self.config.columns, 3)
        # The network places the contact in the image, below its centre row; q counts from the horizon at c_y,
        # which a pitched camera's canvas (or a real camera's principal point) moves off the centre.
        below_centre = F.softplus(raw[..., 1]) * self.row_scale + 0.5
        centre_to_horizon = (self.config.image_height - 1) / 2 - camera[:, CameraInput.CY, None, None]
        q = (below_centre + centre_to_horizon).clamp(min=0.5)  # pixels below the horizon
        z_cam, f_y = camera[:, CameraInput.Z_CAM, None, None], camera[:, CameraInput.FY, None, None]
        z = (z_cam * f_y / q).clamp(max=1.5 * self.config.depth_max)
        return raw[..., 0], z, torch.zeros_like(z), planes


class DepthHead(nn.Module):
    """Auxiliary dense log-depth from the SDT map at twice the patch grid (used by the curriculum)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.up = nn.Sequential(
            nn.ConvTranspose2d(dim, dim // 2, 2, stride=2), nn.GELU(), nn.Conv2d(dim // 2, 1, 3, padding=1)
        )

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """(B, C, R, Q) -> (B, 2R, 2Q) log depth (log metres)."""
        return self.up(features)[:, 0]


class DenseDepthDecoder(nn.Module):
    """Full-resolution log depth for the depth baselines: the SDT map upsampled x4 and fused with a CNN stem."""

    def __init__(self, config: I2SConfig) -> None:
        super().__init__()
        d = config.decoder_dim
        self.size = (config.image_height, config.image_width)
        self.stem = image_stem(48, last_stride=(1, 1))  # 1/4 resolution
        self.up = nn.Sequential(
            nn.ConvTranspose2d(config.sdt_dim, d, 2, stride=2),
            nn.GELU(),
            nn.ConvTranspose2d(d, d // 2, 2, stride=2),
            nn.GELU(),
        )
        self.fuse = nn.Sequential(
            nn.Conv2d(48 + d // 2, d // 2, 3, padding=1),
            nn.BatchNorm2d(d // 2),
            nn.GELU(),
            nn.Conv2d(d // 2, 1, 3, padding=1),
        )

    def forward(self, images: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W), (B, C, R, Q) -> (B, H, W) log depth (log metres)."""
        fine = self.stem(images)
        coarse = F.interpolate(self.up(features), size=fine.shape[-2:], mode="bilinear", align_corners=False)
        out = self.fuse(torch.cat([fine, coarse], 1))
        return F.interpolate(out, size=self.size, mode="bilinear", align_corners=False)[:, 0]
