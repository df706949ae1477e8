"""Geometry: heights above the floor, frame transforms and rectification, checked against ray casting."""

from __future__ import annotations

import numpy as np
import pytest

from agninav.data.sample import SAMPLE_SCENE, ray_cast
from agninav.geometry import (
    HORIZON_MARGIN,
    backproject,
    level_height,
    network_canvas,
    optical_to_base,
    optical_to_base_points,
    pixel_grid,
    pixel_heights,
    rectification_homography,
    rectify_depth,
    rectify_image,
)
from conftest import render, small_camera


def test_level_height_is_the_paper_formula():
    cam = small_camera(z_cam=0.6)
    k = cam.intrinsics
    assert level_height(k.cy, 3.0, k, 0.6) == pytest.approx(0.6)  # the optical axis stays at z_cam
    v = k.cy + 10.0
    assert level_height(v, 2.0, k, 0.6) == pytest.approx(0.6 - 10.0 * 2.0 / k.fy)


def test_level_camera_axes_follow_rep103():
    t = optical_to_base(small_camera(z_cam=0.5, x_cam=0.1).mount)
    np.testing.assert_allclose(t[:3, :3] @ [0, 0, 1], [1, 0, 0])  # optical z -> forward
    np.testing.assert_allclose(t[:3, :3] @ [1, 0, 0], [0, -1, 0])  # optical x (right) -> -y
    np.testing.assert_allclose(t[:3, :3] @ [0, 1, 0], [0, 0, -1])  # optical y (down) -> -z
    np.testing.assert_allclose(t[:3, 3], [0.1, 0, 0.5])


def test_positive_pitch_looks_down():
    t = optical_to_base(small_camera(z_cam=0.5, pitch=0.2).mount)
    forward = t[:3, :3] @ [0, 0, 1]
    assert forward[2] == pytest.approx(-np.sin(0.2))


@pytest.mark.parametrize(("pitch", "roll"), [(0.0, 0.0), (0.15, 0.0), (-0.1, 0.08), (0.05, -0.2)])
def test_pixel_heights_match_ray_cast_geometry(pitch, roll):
    cam = small_camera(z_cam=0.7, pitch=pitch, roll=roll)
    depth, hit, _ = ray_cast(cam, SAMPLE_SCENE)
    depth = np.where(np.isfinite(depth), depth, 0.0)
    heights = pixel_heights(depth, cam)
    # Floor pixels are at height 0; the table top's upper face at 0.74 m.
    np.testing.assert_allclose(heights[hit == 0], 0.0, atol=1e-9)
    u, v = pixel_grid(cam.intrinsics)
    points = optical_to_base_points(backproject(u, v, depth, cam.intrinsics), cam.mount)
    np.testing.assert_allclose(points[..., 2][depth > 0], heights[depth > 0], atol=1e-9)


@pytest.mark.parametrize(("pitch", "roll"), [(0.12, 0.0), (-0.08, 0.1), (0.0, -0.15)])
def test_homography_moves_points_to_the_level_image(pitch, roll):
    tilted = small_camera(z_cam=0.6, pitch=pitch, roll=roll)
    level = tilted.levelled()
    k = tilted.intrinsics
    rng = np.random.default_rng(1)
    world = np.column_stack([rng.uniform(1, 5, 50), rng.uniform(-2, 2, 50), rng.uniform(0, 1.2, 50)])

    def project(camera, points):
        t = np.linalg.inv(optical_to_base(camera.mount))
        p = points @ t[:3, :3].T + t[:3, 3]
        return np.column_stack([k.fx * p[:, 0] / p[:, 2] + k.cx, k.fy * p[:, 1] / p[:, 2] + k.cy])

    measured = project(tilted, world)
    h = rectification_homography(k, pitch, roll)
    mapped = np.column_stack([measured, np.ones(len(measured))]) @ h.T
    np.testing.assert_allclose(mapped[:, :2] / mapped[:, 2:], project(level, world), atol=1e-9)


def test_rectify_depth_recovers_the_level_frame():
    tilted = small_camera(z_cam=0.6, pitch=0.1, roll=0.05, width=160, height=120)
    depth, ground = render(tilted, SAMPLE_SCENE)
    level_depth, level_ground, level_cam = rectify_depth(depth, ground, tilted)
    assert level_cam.mount.is_level and level_cam.mount.z_cam == 0.6
    truth_depth, truth_ground = render(level_cam, SAMPLE_SCENE)
    both = (level_depth > 0) & (truth_depth > 0)
    assert both.mean() > 0.8
    rel = np.abs(level_depth[both] - truth_depth[both]) / truth_depth[both]
    assert np.median(rel) < 0.01  # nearest-pixel resampling; errors only at depth edges
    assert (level_ground[both] == truth_ground[both]).mean() > 0.97


def test_rectify_image_is_identity_when_level_and_moves_when_tilted():
    cam = small_camera()
    image = np.random.default_rng(0).integers(0, 255, (60, 80, 3), dtype=np.uint8)
    np.testing.assert_array_equal(rectify_image(image, cam.intrinsics, 0.0, 0.0, nearest=True), image)
    assert (rectify_image(image, cam.intrinsics, 0.1, 0.0) != image).any()


def _measured_rays_in(camera, level) -> int:
    """How many measured pixels' rays land on the level image ``level``."""
    h = rectification_homography(camera.intrinsics, camera.mount.pitch, camera.mount.roll, level)
    u, v = pixel_grid(camera.intrinsics)
    p = np.stack([u, v, np.ones_like(u)], -1) @ h.T
    ul, vl = np.rint(p[..., 0] / p[..., 2]), np.rint(p[..., 1] / p[..., 2])
    return int(((ul >= 0) & (ul < level.width) & (vl >= 0) & (vl < level.height)).sum())


def test_the_network_canvas_of_a_pitched_camera_keeps_its_size_and_holds_more_of_its_rays():
    level = small_camera(0.6, width=168, height=126)
    assert network_canvas(level) == level.intrinsics
    for pitch_deg in (5, 15, 30):
        pitched = small_camera(0.6, pitch=np.radians(pitch_deg), width=168, height=126)
        k, canvas = pitched.intrinsics, network_canvas(pitched)
        assert (canvas.width, canvas.height, canvas.fx, canvas.fy, canvas.cx) == (k.width, k.height, k.fx, k.fy, k.cx)
        assert HORIZON_MARGIN * k.height - 1 <= canvas.cy < k.cy  # the horizon moves up, but stays in view
        assert _measured_rays_in(pitched, canvas) > _measured_rays_in(pitched, k)
    # Pitched up, the horizon moves down.
    assert network_canvas(small_camera(0.6, pitch=np.radians(-10), width=168, height=126)).cy > level.intrinsics.cy
