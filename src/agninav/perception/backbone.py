"""The DINOv2 ViT backbone (Hugging Face ``transformers.Dinov2Model``) and loading pretrained weights.

Weights load from a local directory saved by ``save_pretrained`` (``config.json`` + safetensors), from a
single ``.safetensors`` file (Hugging Face or Meta key names), or from a hub id where the user has
network. Nothing is fetched unless a hub id is given (and not then when ``HF_HUB_OFFLINE=1``, which the
tests set).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import torch
from torch import nn

from agninav.errors import InputError
from agninav.perception.config import BackboneConfig

log = logging.getLogger(__name__)

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def _hf_config(config: BackboneConfig, image_size: int):
    from transformers import Dinov2Config

    return Dinov2Config(
        hidden_size=config.hidden_size,
        num_hidden_layers=config.layers,
        num_attention_heads=config.heads,
        intermediate_size=config.hidden_size * config.mlp_ratio,
        patch_size=config.patch_size,
        image_size=image_size,
    )


class Backbone(nn.Module):
    """DINOv2 tokens of the chosen layers, as (B, C, rows, cols) patch grids (CLS token dropped)."""

    def __init__(self, config: BackboneConfig, image_size: tuple[int, int]) -> None:
        super().__init__()
        from transformers import Dinov2Model

        self.config = config
        height, width = image_size
        self.grid = (height // config.patch_size, width // config.patch_size)
        # Position embeddings are made for the largest side and interpolated by the model for the other.
        self.vit = Dinov2Model(_hf_config(config, max(height, width)))
        if config.pretrained:
            load_pretrained(self.vit, config.pretrained)

    def forward(self, images: torch.Tensor) -> list[torch.Tensor]:
        """images: (B, 3, H, W) normalised RGB -> one (B, C, rows, cols) map per feature layer."""
        out = self.vit(pixel_values=images, output_hidden_states=True)
        rows, cols = self.grid
        maps = []
        for k in self.config.feature_layers:
            tokens = out.hidden_states[k][:, 1:, :]  # hidden_states[0] is the embedding output
            maps.append(tokens.transpose(1, 2).reshape(tokens.shape[0], -1, rows, cols))
        return maps


def load_pretrained(vit: nn.Module, source: str | os.PathLike) -> None:
    """Load DINOv2 weights into a ``Dinov2Model`` from a directory, a safetensors file or a hub id.

    Position embeddings of another size are interpolated once at load (bicubic), as DINOv2 does.

    Raises:
        InputError: a missing path, a file that is not safetensors, or weights of another architecture.
    """
    from safetensors.torch import load_file

    path = Path(source)
    if path.is_dir():
        files = sorted(path.glob("*.safetensors"))
        if not files:
            raise InputError(f"{path}: no .safetensors weights in this directory")
        state: dict[str, torch.Tensor] = {}
        for f in files:
            state.update(load_file(f))
    elif path.is_file():
        if path.suffix != ".safetensors":
            raise InputError(f"{path}: pretrained weights must be a .safetensors file (pickled .pth is not loaded)")
        state = load_file(path)
    elif str(source).count("/") == 1 and not str(source).startswith((".", "/")):
        from transformers import Dinov2Model

        log.info("fetching %s from the Hugging Face hub", source)
        state = Dinov2Model.from_pretrained(str(source)).state_dict()
    else:
        raise InputError(f"{source}: no such pretrained weights (a directory, a .safetensors file or a hub id)")
    state = {k.removeprefix("dinov2."): v for k, v in state.items()}
    own = vit.state_dict()
    pos = "embeddings.position_embeddings"
    if pos in state and state[pos].shape != own[pos].shape:
        state[pos] = _resize_position_embeddings(state[pos], own[pos].shape[1] - 1)
    missing, unexpected = vit.load_state_dict(state, strict=False)
    wrong = [k for k in own if k in state and state[k].shape != own[k].shape]
    if wrong or len(missing) > len(own) // 2:
        raise InputError(
            f"{source}: weights do not fit this backbone ({len(missing)} missing, shape mismatch in {wrong[:3]})"
        )
    if missing or unexpected:
        log.warning("%s: %d missing and %d unexpected keys", source, len(missing), len(unexpected))


def _resize_position_embeddings(pos: torch.Tensor, n_patches: int) -> torch.Tensor:
    cls, grid = pos[:, :1], pos[:, 1:]
    old = round(grid.shape[1] ** 0.5)
    new = round(n_patches**0.5)
    grid = grid.reshape(1, old, old, -1).permute(0, 3, 1, 2)
    grid = nn.functional.interpolate(grid, size=(new, new), mode="bicubic", align_corners=False)
    return torch.cat([cls, grid.permute(0, 2, 3, 1).reshape(1, new * new, -1)], dim=1)
