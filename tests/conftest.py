"""Shared fixtures: built-in robots, sample frames, and random box scenes made by exact ray casting."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from agninav.config import CalibratedCamera, CameraMount, PinholeCamera, load_robot
from agninav.data.sample import Box, ray_cast, render_sample_frame

os.environ.setdefault("MPLBACKEND", "Agg")
os.environ["HF_HUB_OFFLINE"] = "1"  # nothing downloads during tests
os.environ["TRANSFORMERS_OFFLINE"] = "1"

settings.register_profile(
    "agninav", max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
settings.load_profile("agninav")


def small_camera(
    z_cam: float = 0.6,
    *,
    pitch: float = 0.0,
    roll: float = 0.0,
    width: int = 80,
    height: int = 60,
    hfov_deg: float = 80.0,
    x_cam: float = 0.0,
) -> CalibratedCamera:
    """A small level (or tilted) camera for fast tests."""
    return CalibratedCamera(
        PinholeCamera.from_hfov(width, height, np.radians(hfov_deg)),
        CameraMount(z_cam=z_cam, x_cam=x_cam, pitch=pitch, roll=roll),
    )


def far_room(depth_m: float = 12.0) -> tuple[Box, ...]:
    """A wall and ceiling far beyond the default r_max, so open floor gives confirmed-free columns."""
    return (
        Box("far_wall", "ordinary", (depth_m, -50.0, 0.0), (depth_m + 0.1, 50.0, 3.0), (200, 200, 200)),
        Box("ceiling", "overhanging", (-1.0, -50.0, 3.0), (depth_m + 0.1, 50.0, 3.1), (230, 230, 230)),
    )


def render(camera: CalibratedCamera, boxes: tuple[Box, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(depth float32 metres with 0 = none, ground mask) of ``boxes`` plus a floor, by exact ray casting."""
    depth, hit, _ = ray_cast(camera, boxes)
    return np.where(np.isfinite(depth), depth, 0.0).astype(np.float32), hit == 0


@pytest.fixture(scope="session")
def robots():
    return {name: load_robot(name) for name in ("dmr1", "dmr2", "dmr3", "dmr4", "dmr5")}


@pytest.fixture(scope="session")
def sample_frames(robots):
    return {
        name: render_sample_frame(r.camera, frame_id=name)
        for name, r in robots.items()
        if name in ("dmr1", "dmr4", "dmr5")
    }
