"""Typed configuration of the image2scan (I2S) network and its presets.

An I2S model is a DINOv2 ViT backbone (:mod:`agninav.perception.backbone`), the Spatial Depth Transformer
(SDT) head over chosen intermediate layers, and one of two scan decoders (:mod:`agninav.perception.heads`):

- ``scanformer`` (paper IV-C): W_s learnable queries cross-attend to the SDT feature map and regress
  (x, z, validity) per scan column;
- ``columns`` (geometry-informed): features are lifted back to image resolution along the width,
  pooled over rows per column, and each column predicts the image row q of its obstacle's ground
  contact below the horizon; z = z_cam f_y / q is then exact for a levelled camera of known height.

(``depth`` makes the dense depth network of the depth baselines instead: backbone, SDT and a dense
decoder; the scan then comes from the foundation's column-min or centre-row rule on the predicted depth),
and one of two H_max conditionings: ``concat`` (the paper: an MLP embedding of H_max joined to every
query) or ``height-bins`` (per column the nearest obstacle of each of K height bins, the scan for any
H_max being the cumulative minimum over the bins below it: monotone in H_max by construction, one
forward pass for every robot).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import IntEnum

from agninav.errors import ConfigError

HEADS = ("scanformer", "columns", "depth")
CONDITIONINGS = ("concat", "height-bins")
INPUT_CANVASES = ("camera", "measured-rays")


class CameraInput(IntEnum):
    """Layout of the network's (B, 5) ``camera`` input: the levelled camera at the input resolution, intrinsics
    in pixels, z_cam (camera height above the floor) in metres."""

    FX = 0
    FY = 1
    CX = 2
    CY = 3
    Z_CAM = 4


@dataclass(frozen=True)
class BackboneConfig:
    """A DINOv2 ViT (Hugging Face ``Dinov2Model``)."""

    hidden_size: int = 192
    layers: int = 6
    heads: int = 3
    mlp_ratio: int = 4
    patch_size: int = 14
    feature_layers: tuple[int, ...] = (2, 4, 6)
    """1-based transformer layers whose tokens feed the SDT head."""
    pretrained: str = ""
    """Local directory or file of DINOv2 weights (Hugging Face or Meta format), or a hub id; "" = none."""

    def __post_init__(self) -> None:
        if self.hidden_size % self.heads:
            raise ConfigError(f"backbone.hidden_size = {self.hidden_size}: must be divisible by heads = {self.heads}")
        bad = [k for k in self.feature_layers if not 1 <= k <= self.layers]
        if bad or not self.feature_layers:
            raise ConfigError(
                f"backbone.feature_layers = {list(self.feature_layers)}: each must be in 1..{self.layers}"
            )


@dataclass(frozen=True)
class I2SConfig:
    """The whole network: input size, backbone, heads, conditioning and the H_max range it is trained on."""

    preset: str = "tiny"
    image_width: int = 168
    """Network input width, px (a multiple of the patch size)."""
    image_height: int = 126
    backbone: BackboneConfig = field(default_factory=BackboneConfig)
    head: str = "scanformer"
    conditioning: str = "concat"
    columns: int = 168
    """W_s: scan columns predicted (queries of the ScanFormer); each stands for image_width / W_s columns."""
    sdt_dim: int = 128
    """Width of the SDT feature map."""
    sdt_blocks: int = 2
    """Depth-wise convolution residual blocks of the Spatial Depth Encoder."""
    decoder_dim: int = 128
    decoder_layers: int = 2
    """Cross-attention layers of the ScanFormer."""
    decoder_heads: int = 4
    height_bins: tuple[float, ...] = (
        0.25,
        0.30,
        0.35,
        0.40,
        0.45,
        0.50,
        0.55,
        0.60,
        0.65,
        0.70,
        0.75,
        0.80,
        0.85,
        0.90,
    )
    """Upper edges of the height bins (metres) of the ``height-bins`` conditioning; a query H_max uses the
    first edge at or above it (conservative by less than one bin)."""
    h_max_range: tuple[float, float] = (0.20, 0.90)
    """H_max range of training; predictions outside it warn."""
    depth_max: float = 5.0
    """Largest range predicted (the labels' r_max), metres."""
    input_canvas: str = "camera"
    """The level image a pitched or rolled camera's frame is warped onto before it is resized to the input:
    ``camera``, the camera's own intrinsics (horizon at its c_y: a camera pitched down loses the floor and the
    obstacles nearest ahead; the built-in models), or ``measured-rays``, :func:`agninav.geometry.network_canvas`
    (c_y moved so that the rows hold most measured rays; for models trained on pitched frames). Level frames are
    the same under both."""

    history: int = 0
    """Earlier frames the network reads with the odometry's relative poses (the multi-frame I2S; motion stereo,
    :mod:`agninav.perception.stereo`; ``columns`` head only); 0 = one frame."""
    sweep_planes: int = 12
    """Depth hypotheses of the plane sweep, uniform in inverse depth from ``sweep_near_m`` to ``depth_max``."""
    sweep_near_m: float = 0.3
    """Nearest depth hypothesis, metres."""
    match_dim: int = 8
    """Channels of the matching features (half the input resolution) cached per earlier frame."""
    min_baseline_m: float = 0.05
    """An earlier frame nearer than this (planar distance of the cameras, metres) is not used: too little parallax."""

    def __post_init__(self) -> None:
        p = self.backbone.patch_size
        if self.image_width % p or self.image_height % p:
            raise ConfigError(
                f"image {self.image_width}x{self.image_height}: "
                f"width and height must be multiples of the patch size {p}"
            )
        if self.head not in HEADS:
            raise ConfigError(f"head = {self.head!r}: must be one of {HEADS}")
        if self.conditioning not in CONDITIONINGS:
            raise ConfigError(f"conditioning = {self.conditioning!r}: must be one of {CONDITIONINGS}")
        if self.input_canvas not in INPUT_CANVASES:
            raise ConfigError(f"input_canvas = {self.input_canvas!r}: must be one of {INPUT_CANVASES}")
        if self.image_width % self.columns:
            raise ConfigError(f"columns = {self.columns}: must divide image_width = {self.image_width}")
        if list(self.height_bins) != sorted(self.height_bins) or not self.height_bins:
            raise ConfigError(f"height_bins = {list(self.height_bins)}: must be increasing")
        if self.history < 0 or (self.history and self.head != "columns"):
            raise ConfigError(f"history = {self.history}: must be >= 0, and > 0 only with head = columns")
        if self.history and not (0 < self.sweep_near_m < self.depth_max and self.sweep_planes >= 2):
            raise ConfigError(
                f"sweep_near_m = {self.sweep_near_m}, sweep_planes = {self.sweep_planes}: need 0 < sweep_near_m < "
                f"depth_max = {self.depth_max} and >= 2 planes"
            )
        if self.sdt_dim % self.decoder_heads or self.decoder_dim % self.decoder_heads:
            raise ConfigError(f"sdt_dim and decoder_dim must be divisible by decoder_heads = {self.decoder_heads}")

    @property
    def patch_grid(self) -> tuple[int, int]:
        """(rows, cols) of backbone tokens."""
        p = self.backbone.patch_size
        return self.image_height // p, self.image_width // p


_SMALL = I2SConfig(
    preset="small",
    image_width=224,
    image_height=224,
    backbone=BackboneConfig(hidden_size=384, layers=12, heads=6, feature_layers=(3, 6, 9, 12)),
    head="scanformer",
    conditioning="concat",
    columns=224,
    sdt_dim=256,
    decoder_dim=256,
    decoder_heads=8,
)

PRESETS: dict[str, I2SConfig] = {
    # The paper's I2S: DINOv2-S/14 at 224 px, one query per input column, concatenated H_max.
    "small": _SMALL,
    # A narrow ViT that trains on two CPU cores; the paper's decoder and conditioning.
    "tiny": I2SConfig(preset="tiny"),
    # The CPU default: geometry-informed column decoder and the monotone height-bin head.
    "tiny-geo": I2SConfig(preset="tiny-geo", head="columns", conditioning="height-bins"),
    # Multi-frame: tiny-geo with motion stereo over two earlier frames, height bins up to 1.0 m (DMR5's 0.95 m).
    "tiny-geo-motion": I2SConfig(
        preset="tiny-geo-motion",
        head="columns",
        conditioning="height-bins",
        height_bins=(*I2SConfig.height_bins, 0.95, 1.00),
        h_max_range=(0.20, 1.00),
        history=2,
    ),
    # The depth baselines (depth-colmin, depth-centerrow): the same backbone, dense depth out.
    "tiny-depth": I2SConfig(preset="tiny-depth", head="depth"),
    "small-depth": replace(_SMALL, preset="small-depth", head="depth"),
}
"""Named configurations; ``agninav train --preset NAME``."""


def preset(name: str, **overrides) -> I2SConfig:
    """A preset by name, with optional field overrides.

    Raises:
        ConfigError: for an unknown preset (the message lists them).
    """
    if name not in PRESETS:
        raise ConfigError(f"preset = {name!r}: must be one of {sorted(PRESETS)}")
    return replace(PRESETS[name], **overrides) if overrides else PRESETS[name]
