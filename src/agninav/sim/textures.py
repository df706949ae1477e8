"""Procedurally generated greyscale texture images (tinted per scene by the material colour).

Floors: tiles, wood, carpet, concrete, noise; walls: plaster, concrete, tiles, noise. Each image is
made from a seed with numpy and OpenCV, so the renderer needs no texture files.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

SIZE = 256


def _value_noise(rng: np.random.Generator, cells: int) -> np.ndarray:
    """Smooth noise in [0, 1]: random values on a coarse grid, resized with cubic interpolation."""
    grid = rng.random((cells, cells)).astype(np.float32)
    tiled = np.tile(grid, (2, 2))  # wrap, so the texture repeats without seams
    big = cv2.resize(tiled, (2 * SIZE, 2 * SIZE), interpolation=cv2.INTER_CUBIC)
    return np.clip(big[SIZE // 2 : SIZE // 2 + SIZE, SIZE // 2 : SIZE // 2 + SIZE], 0, 1)


def _fractal(rng: np.random.Generator, octaves: tuple[int, ...] = (4, 8, 16, 32, 64)) -> np.ndarray:
    total = sum(_value_noise(rng, c) / (i + 1) for i, c in enumerate(octaves))
    return (total - total.min()) / (np.ptp(total) + 1e-9)


def tiles(rng: np.random.Generator) -> np.ndarray:
    n = int(rng.choice([2, 4]))
    step = SIZE // n
    img = 0.75 + 0.2 * np.kron(rng.random((n, n)), np.ones((step, step)))
    img += 0.05 * _value_noise(rng, 32)
    grout = max(2, SIZE // 64)
    img[:, :grout] = img[:grout, :] = 0.35
    for k in range(1, n):
        img[:, k * step : k * step + grout] = 0.35
        img[k * step : k * step + grout, :] = 0.35
    return img


def wood(rng: np.random.Generator) -> np.ndarray:
    y = np.linspace(0, 1, SIZE, endpoint=False)[:, None]
    warp = _value_noise(rng, 8) * 0.15
    rings = 0.5 + 0.5 * np.sin(2 * np.pi * (rng.integers(6, 14) * (y + warp)))
    planks = np.kron(rng.random((int(rng.choice([4, 8])), 1)), np.ones((SIZE // 4, SIZE)))[:SIZE]
    if planks.shape[0] < SIZE:
        planks = cv2.resize(planks, (SIZE, SIZE), interpolation=cv2.INTER_NEAREST)
    return 0.45 + 0.3 * rings + 0.2 * planks + 0.05 * _value_noise(rng, 64)


def carpet(rng: np.random.Generator) -> np.ndarray:
    fibres = rng.random((SIZE, SIZE)).astype(np.float32)
    fibres = cv2.GaussianBlur(fibres, (3, 3), 0.8)
    return 0.55 + 0.35 * fibres + 0.1 * _value_noise(rng, 8)


def concrete(rng: np.random.Generator) -> np.ndarray:
    pits = (rng.random((SIZE, SIZE)) < 0.004).astype(np.float32)
    return 0.6 + 0.3 * _fractal(rng) - 0.3 * cv2.GaussianBlur(pits, (5, 5), 1.0)


def noise(rng: np.random.Generator) -> np.ndarray:
    blobs = _value_noise(rng, int(rng.integers(3, 12)))
    return 0.35 + 0.6 * (blobs > rng.uniform(0.35, 0.65)) * 0.5 + 0.3 * _fractal(rng)


def plaster(rng: np.random.Generator) -> np.ndarray:
    return 0.85 + 0.12 * _fractal(rng, (16, 32, 64))


TEXTURES: dict[str, Callable[[np.random.Generator], np.ndarray]] = {
    "tiles": tiles,
    "wood": wood,
    "carpet": carpet,
    "concrete": concrete,
    "noise": noise,
    "plaster": plaster,
}


def texture_png(name: str, seed: int = 0) -> bytes:
    """PNG bytes of texture ``name`` (RGB, 256x256), reproducible from ``seed``."""
    img = np.clip(TEXTURES[name](np.random.default_rng([seed, sorted(TEXTURES).index(name)])), 0, 1)
    grey = (img * 255).astype(np.uint8)
    ok, buf = cv2.imencode(".png", np.dstack([grey] * 3))
    assert ok  # encoding an 8-bit 3-channel array cannot fail
    return buf.tobytes()
