"""I2S model files: ``model.safetensors`` (weights) beside ``config.yaml`` (the full :class:`I2SConfig`).

A model path is either a run folder holding both files or the ``.safetensors`` file itself (its
``config.yaml`` beside it, or the same name with ``.yaml``). Large models may be stored in shards, as
Hugging Face does: ``model-00001-of-00003.safetensors``... with ``model.safetensors.index.json`` mapping each
tensor to its shard (``save_model(max_shard_mb=...)``), for stores that limit file sizes. Only safetensors and
YAML are read, never a pickle, and a checkpoint that does not fit its configuration is refused with the names of
the tensors.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch

from agninav.atomic import atomic_write_bytes
from agninav.config import load_yaml, save_yaml
from agninav.errors import InputError
from agninav.perception.config import I2SConfig
from agninav.perception.model import I2S, DepthNet, build_model


def model_files(path: str | os.PathLike) -> tuple[Path, Path]:
    """(weights, config) of a run folder or a weights file.

    Raises:
        InputError: when either file is missing.
    """
    path = Path(path)
    weights = path / "model.safetensors" if path.is_dir() else path
    if path.is_dir() and not weights.is_file() and (path / SHARD_INDEX).is_file():
        weights = path / SHARD_INDEX
    candidates = [weights.parent / "config.yaml"] if weights.name == SHARD_INDEX else []
    candidates = candidates or [weights.with_suffix(".yaml"), weights.parent / "config.yaml"]
    config = next((c for c in candidates if c.is_file()), candidates[-1])
    for f, what in ((weights, "weights"), (config, "configuration")):
        if not f.is_file():
            raise InputError(f"{f}: no such model {what} (a model is model.safetensors + config.yaml)")
    return weights, config


SHARD_INDEX = "model.safetensors.index.json"


def save_model(model: I2S | DepthNet, folder: str | os.PathLike, max_shard_mb: float = 0.0) -> Path:
    """Write ``model.safetensors`` (or, with ``max_shard_mb`` > 0 and a larger model, shards of at most that size
    and their index) and ``config.yaml`` into ``folder`` atomically; returns the weights file (or the index).
    The other form's files, from an earlier save, are removed."""
    from safetensors.torch import save

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    metadata = {"format": "pt", "preset": model.config.preset}
    limit = max_shard_mb * 1e6
    shards: list[dict[str, torch.Tensor]] = [{}]
    for key, tensor in state.items():
        size = tensor.numel() * tensor.element_size()
        if limit and shards[-1] and sum(t.numel() * t.element_size() for t in shards[-1].values()) + size > limit:
            shards.append({})
        shards[-1][key] = tensor
    old_index = folder / SHARD_INDEX
    old_shards = set(json.loads(old_index.read_text())["weight_map"].values()) if old_index.is_file() else set()
    if len(shards) == 1:
        atomic_write_bytes(folder / "model.safetensors", save(state, metadata=metadata))
        weights = folder / "model.safetensors"
        old_index.unlink(missing_ok=True)
    else:
        names = [f"model-{i + 1:05d}-of-{len(shards):05d}.safetensors" for i in range(len(shards))]
        for name, shard in zip(names, shards, strict=True):
            atomic_write_bytes(folder / name, save(shard, metadata=metadata))
        weight_map = {key: name for name, shard in zip(names, shards, strict=True) for key in shard}
        atomic_write_bytes(old_index, json.dumps({"metadata": metadata, "weight_map": weight_map}, indent=1).encode())
        weights = old_index
        (folder / "model.safetensors").unlink(missing_ok=True)
        old_shards -= set(names)
    for name in old_shards:
        (folder / name).unlink(missing_ok=True)
    save_yaml(model.config, folder / "config.yaml")
    return weights


def _read_state(weights: str | os.PathLike) -> dict[str, torch.Tensor]:
    """The tensors of a safetensors file, or of every shard a shard index names."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    weights = Path(weights)
    try:
        if weights.name.endswith(".index.json"):
            files = sorted(set(json.loads(weights.read_text())["weight_map"].values()))
            return {k: v for name in files for k, v in load_file(weights.parent / name).items()}
        return load_file(weights)
    except (SafetensorError, OSError, ValueError, KeyError) as exc:
        raise InputError(f"{weights}: not a readable safetensors checkpoint ({exc})") from None


GROWN_INPUTS = ("decoder.fuse.0.weight",)
"""Tensors that gain input channels when a single-frame model grows into a multi-frame one (the motion features
are appended to the column decoder's fusion): the new channels start at zero."""
GROWN_BINS = ("decoder.out.2.weight", "decoder.out.2.bias")
"""Tensors that gain rows when height bins are added above the top one: the new bins start as the top bin."""


def load_grown_state(model: I2S, weights: str | os.PathLike) -> list[str]:
    """Initialise ``model`` from a smaller I2S checkpoint of the same family: more height bins above the old top
    one, and the motion stereo of a multi-frame model (kept at its fresh initialisation); every other tensor must
    match. Grown as described the network answers at first exactly like the checkpoint's for the old heights
    and without motion. Returns the names of the tensors that were grown or are new.

    Raises:
        InputError: a checkpoint whose tensors do not fit this way.
    """
    state = _read_state(weights)
    own = model.state_dict()
    unexpected = sorted(set(state) - set(own))
    missing = sorted(k for k in set(own) - set(state) if not k.startswith("decoder.motion."))
    wrong = sorted(
        k
        for k in set(own) & set(state)
        if own[k].shape != state[k].shape and not (k in GROWN_INPUTS + GROWN_BINS and own[k].ndim == state[k].ndim)
    )
    if unexpected or missing or wrong:
        raise InputError(
            f"{weights}: cannot grow into this configuration: {len(missing)} missing (e.g. {missing[:2]}), "
            f"{len(unexpected)} unexpected (e.g. {unexpected[:2]}), {len(wrong)} of another shape (e.g. {wrong[:2]})"
        )
    grown = sorted(k for k in own if k not in state or own[k].shape != state[k].shape)
    for key in state:
        old, new = state[key], own[key].clone()
        if key in GROWN_INPUTS and old.shape != new.shape:
            new.zero_()
            new[:, : old.shape[1]] = old
        elif key in GROWN_BINS and old.shape != new.shape:
            last = old[-3:]  # (logit, q, dx) of the top bin, the decoder's output order
            new[: old.shape[0]] = old
            new[old.shape[0] :] = last.repeat((new.shape[0] - old.shape[0]) // 3, *([1] * (old.ndim - 1)))
        else:
            new = old
        own[key] = new
    model.load_state_dict(own)
    return grown


def load_model_state(model: I2S | DepthNet, weights: str | os.PathLike) -> None:
    """Load weights into ``model`` strictly.

    Raises:
        InputError: an unreadable or corrupt file, or tensors that do not match the model's configuration.
    """
    state = _read_state(weights)
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    wrong = sorted(k for k in set(own) & set(state) if own[k].shape != state[k].shape)
    if missing or unexpected or wrong:
        raise InputError(
            f"{weights}: checkpoint does not match the configuration: {len(missing)} missing (e.g. {missing[:2]}), "
            f"{len(unexpected)} unexpected (e.g. {unexpected[:2]}), {len(wrong)} of another shape (e.g. {wrong[:2]})"
        )
    model.load_state_dict(state)


def load_model(path: str | os.PathLike, device: str | torch.device = "cpu") -> I2S | DepthNet:
    """An I2S (or depth-baseline) model in eval mode from a run folder or weights file (see :func:`model_files`)."""
    weights, config_path = model_files(path)
    model = build_model(load_yaml(I2SConfig, config_path))
    load_model_state(model, weights)
    return model.to(device).eval()
