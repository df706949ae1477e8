"""The ``--device`` of perception commands: a name checked against what this machine has."""

from __future__ import annotations

import re

import torch

from agninav.errors import ConfigError

DEVICE_CHOICES = "auto, cpu, cuda or cuda:N"


def check_device_name(name: str) -> str:
    """``name`` when it is one of :data:`DEVICE_CHOICES`.

    Raises:
        ConfigError: any other name.
    """
    if not re.fullmatch(r"auto|cpu|cuda(:\d+)?", name):
        raise ConfigError(f"device = {name!r}: must be {DEVICE_CHOICES}")
    return name


def torch_device(name: str) -> torch.device:
    """The torch device of a ``--device`` name: ``auto`` is the first CUDA device when there is one, else the CPU.

    Raises:
        ConfigError: an unknown name, or CUDA asked for where there is none (or not that many).
    """
    check_device_name(name)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError(f"device = {name!r}: this machine has no CUDA device (use cpu or auto)")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ConfigError(f"device = {name!r}: this machine has {torch.cuda.device_count()} CUDA device(s)")
    return device
