"""How many measured in-band obstacles the labels of a pitched camera keep, levelled onto an image of the camera's
own K (as before) or onto the canvas that every measured ray reaches (now).

    .venv/bin/python scripts/pitched_labels.py

One ray-cast scene (a low box at 0.45-0.6 m, a post at 0.7 m, a wall at 2.5 m), an 80 x 60 camera with an 80 deg
horizontal field of view at 0.60 m, H_max 0.42 m. The reference per level-frame column is the nearest in-band point
among the measured pixels' 3D points in the gravity-aligned base frame (no warp) whose azimuth rounds to that
column. Below the horizon the level grid's columns are finer than the measured ones, so a thin face can have no
pixel whose azimuth rounds to a column it crosses: the labels then take the face's pixel within one column, and are
nearer than the reference (counted apart; tests/test_sim_render.py checks those columns against the exact scene).
Prints a markdown table.
"""

from __future__ import annotations

import math

import numpy as np

from agninav.config import CalibratedCamera, CameraMount, PinholeCamera
from agninav.data.sample import Box, ray_cast
from agninav.geometry import rectify_depth
from agninav.labels import OBSTACLE, LabelParams, _level_frame_labels, column_min
from agninav.reference import nearest_in_band

H_MAX = 0.42
SCENE = (
    Box("near_low", "low-lying", (0.45, -0.4, 0.0), (0.6, 0.1, 0.08), (50, 50, 50)),
    Box("near_post", "ordinary", (0.7, 0.2, 0.0), (0.8, 0.3, 1.0), (60, 60, 60)),
    Box("far", "ordinary", (2.5, -1.0, 0.0), (2.7, 1.0, 0.5), (70, 70, 70)),
    Box("far_wall", "ordinary", (12.0, -50.0, 0.0), (12.1, 50.0, 3.0), (200, 200, 200)),
)


def same_k_labels(depth: np.ndarray, ground: np.ndarray, cam: CalibratedCamera):
    """The labels as they were made before: levelled onto an image of the camera's own K."""
    level_depth, level_ground, level = rectify_depth(depth, ground, cam)
    rows = np.full(level.intrinsics.width, level.intrinsics.height)
    return _level_frame_labels(level_depth, level_ground, level, H_MAX, LabelParams(), rows)[0]


def main() -> None:
    k = PinholeCamera.from_hfov(80, 60, math.radians(80))
    print(
        "| pitch, roll (deg) | columns with an in-band obstacle | same K: obstacle / within 3 cm / nearer | all rays:"
        " obstacle / within 3 cm / nearer |"
    )
    print("|---|---|---|---|")
    for pitch, roll in ((15, 0), (35, 0), (35, 5)):
        cam = CalibratedCamera(k, CameraMount(z_cam=0.6, pitch=math.radians(pitch), roll=math.radians(roll)))
        depth, hit, _ = ray_cast(cam, SCENE)
        depth = np.where(np.isfinite(depth), depth, 0.0)
        ground = hit == 0
        seen = np.isfinite(expected := nearest_in_band(depth, ground, cam, H_MAX))
        cells = []
        for labels in (same_k_labels(depth, ground, cam), column_min(depth, ground, cam, H_MAX)):
            obstacle = labels.state[seen] == OBSTACLE
            right = obstacle & (np.abs(labels.z[seen] - expected[seen]) <= 0.03)
            nearer = obstacle & (labels.z[seen] < expected[seen] - 0.03)
            cells.append(f"{obstacle.sum()} / {right.sum()} / {nearer.sum()}")
        print(f"| {pitch}, {roll} | {seen.sum()} | {cells[0]} | {cells[1]} |")


if __name__ == "__main__":
    main()
