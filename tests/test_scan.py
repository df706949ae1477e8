"""Scan conversion: REP-103 angle order, REP-117 values, no empty cells, the 64-bin nearest-obstacle rule."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from agninav.data.sample import Box
from agninav.errors import InputError
from agninav.labels import column_min
from agninav.scan import (
    PLANNER_BINS,
    LaserScan,
    camera_fov,
    column_edges,
    columns_from_prediction,
    columns_to_laser_scan,
    floor_blind_range,
    labels_to_laser_scan,
    planner_scan,
)
from conftest import far_room, render, small_camera


def on_rays(cam, z):
    """Lateral coordinates that put each column's point on that column's centre ray."""
    k = cam.intrinsics
    edges = column_edges(cam, len(z))
    u = (edges[:-1] + edges[1:]) / 2
    return (u - k.cx) * np.where(np.isfinite(z), z, 0.0) / k.fx


def test_angle_order_is_rep103_and_reverses_the_columns():
    # A pole on the robot's left (+y) must appear in the left image columns and at positive angles.
    pole = Box("pole", "ordinary", (2.0, 0.8, 0.0), (2.1, 0.9, 2.0), (0, 0, 0))
    cam = small_camera(0.5, width=160, height=120)
    labels = column_min(*render(cam, (pole, *far_room())), cam, 0.5)
    columns = np.flatnonzero(labels.state == 1)
    assert columns.max() < 80  # left half of the image
    scan = labels_to_laser_scan(labels, cam)
    assert scan.angle_min < 0 < scan.angle_max
    assert np.all(np.diff(scan.angles) > 0)
    hits = scan.angles[np.isfinite(scan.ranges)]
    assert hits.min() > 0
    np.testing.assert_allclose(np.degrees(np.median(hits)), np.degrees(math.atan2(0.85, 2.0)), atol=1.5)
    # Ranges run in increasing angle, the reverse of the image's column order.
    step = np.where(np.arange(160) < 80, 1.0, 3.0)  # near on the image's left, far on its right
    scan = columns_to_laser_scan(on_rays(cam, step), step, cam, range_max=10.0)
    assert (scan.ranges[:78] > 2.9).all() and (scan.ranges[82:] < 1.5).all()


def test_fov_limits_come_from_the_camera_model():
    cam = small_camera(0.5, width=640, height=480, hfov_deg=80.0)
    fov_min, fov_max = camera_fov(cam)
    assert fov_max == pytest.approx(math.radians(40)) and fov_min == pytest.approx(-math.radians(40))
    scan = columns_to_laser_scan(on_rays(cam, np.full(640, 2.0)), np.full(640, 2.0), cam)
    assert scan.angle_min == pytest.approx(fov_min + scan.angle_increment / 2)
    assert scan.angle_max == pytest.approx(fov_max - scan.angle_increment / 2)
    assert len(scan.ranges) == 640 and scan.angle_increment == pytest.approx(math.radians(80) / 640)


@given(
    width=st.integers(16, 700),
    hfov=st.floats(40, 150),
    cells=st.one_of(st.none(), st.integers(8, 800)),
    columns=st.one_of(st.none(), st.integers(8, 700)),
)
@example(width=16, hfov=125.0, cells=93, columns=8)  # wide free columns: a wedge centred on the mid ray left a gap
def test_no_cell_is_empty_for_any_column_spacing(width, hfov, cells, columns):
    cam = small_camera(0.5, width=width, height=max(8, width * 3 // 4), hfov_deg=hfov)
    n = columns or width
    scan = columns_to_laser_scan(np.zeros(n), np.full(n, np.inf), cam, n_cells=cells)
    assert (scan.ranges == np.inf).all()  # every cell received a free column: none left NaN


def test_rep117_values_and_the_range_max_option():
    cam = small_camera(0.5, width=80, height=60)
    values = [1.0, np.inf, np.nan, 9.0, 0.05, -np.inf, 2.0, 2.0]
    z = np.repeat(values, 10)  # blocks of 10 columns, so each block owns the cells at its centre
    scan = columns_to_laser_scan(on_rays(cam, z), z, cam, range_min=0.1, range_max=5.0)
    r = scan.ranges[::-1][5::10]  # block centres, back in column order
    assert 1.0 < r[0] < 1.3 and r[1] == np.inf and np.isnan(r[2])
    assert r[3] == np.inf  # beyond range_max: no return within range
    assert r[4] == -np.inf and r[5] == -np.inf  # closer than range_min: too close
    paper = columns_to_laser_scan(on_rays(cam, z), z, cam, range_min=0.1, range_max=5.0, no_return="range_max")
    assert paper.ranges[::-1][15] == 5.0 and np.isnan(paper.ranges[::-1][25])
    with pytest.raises(InputError, match="no_return"):
        columns_to_laser_scan(np.zeros(8), np.ones(8), cam, no_return="zero")


def test_cell_priority_obstacle_then_too_close_then_unknown_then_free():
    cam = small_camera(0.5, width=8, height=6)
    cases = {(2.0, np.nan): 2.0, (np.inf, np.nan): np.nan, (np.inf, -np.inf): -np.inf, (np.inf, np.inf): np.inf}
    for pair, expected in cases.items():
        z = np.array(pair)
        x = np.zeros(2)  # both points straight ahead, so that 2.0 is the range
        scan = columns_to_laser_scan(x, z, cam, n_cells=1, range_max=10)
        np.testing.assert_equal(scan.ranges[0], np.float32(expected))


def test_camera_offset_moves_ranges_to_the_base_origin():
    cam = small_camera(0.5, width=8, height=6, x_cam=0.2)
    scan = columns_to_laser_scan(on_rays(cam, np.full(8, 1.0)), np.full(8, 1.0), cam, range_max=10)
    # The central cells see the point 1 m in front of the camera, 1.2 m in front of the base origin.
    assert np.nanmin(scan.ranges) == pytest.approx(1.2, abs=0.02)


def test_blind_depth_is_exposed_in_the_scan():
    cam = small_camera(0.9, width=80, height=60)
    labels = column_min(*render(cam, far_room()), cam, 0.3)
    scan = labels_to_laser_scan(labels, cam)
    central = np.isfinite(scan.blind_ranges)
    assert central.sum() > 40
    k = cam.intrinsics
    blind = (0.9 - 0.3) * k.fy / (k.height - 1 - k.cy)
    assert np.nanmin(scan.blind_ranges) >= blind - 1e-6
    assert np.nanmax(scan.blind_ranges) <= blind / math.cos(cam.intrinsics.hfov / 2) + 1e-3


def test_floor_blind_range_is_where_the_bottom_ray_meets_the_floor():
    cam = small_camera(0.5, width=80, height=60, x_cam=0.1)
    k = cam.intrinsics
    below = math.atan((k.height - 0.5 - k.cy) / k.fy)  # the bottom edge of the lowest pixel row
    assert floor_blind_range(cam) == pytest.approx(0.1 + 0.5 / math.tan(below))
    tilted = small_camera(0.5, width=80, height=60, x_cam=0.1, pitch=0.1)
    assert floor_blind_range(tilted) == pytest.approx(0.1 + 0.5 / math.tan(below + 0.1))
    assert floor_blind_range(small_camera(0.5, pitch=-1.2)) == math.inf  # looking up: never meets the floor


@given(ranges=st.lists(st.one_of(st.floats(0.2, 8.0), st.just(np.inf), st.just(np.nan)), min_size=64, max_size=700))
def test_planner_bins_keep_the_nearest_obstacle(ranges):
    ranges = np.array(ranges, dtype=np.float32)
    n = len(ranges)
    scan = LaserScan(
        angle_min=-1.0 + 1.0 / n,
        angle_max=1.0 - 1.0 / n,
        angle_increment=2.0 / n,
        range_min=0.1,
        range_max=6.0,
        ranges=ranges,
        blind_ranges=np.full(n, np.nan, np.float32),
    )
    bins = planner_scan(scan)
    assert len(bins.ranges) == PLANNER_BINS
    edges = -1.0 + 2.0 / PLANNER_BINS * np.arange(PLANNER_BINS + 1)
    lo, hi = scan.angles - 1.0 / n, scan.angles + 1.0 / n
    for b in range(PLANNER_BINS):
        overlapping = ranges[(hi > edges[b] + 1e-12) & (lo < edges[b + 1] - 1e-12)]
        finite = overlapping[np.isfinite(overlapping)]
        expected = min(float(finite.min()), 6.0) if len(finite) else 6.0
        assert bins.ranges[b] == pytest.approx(expected)
        assert bins.observed[b] == (not np.isnan(overlapping).any() or len(finite) > 0)
    assert ((bins.ranges >= 0.1) & (bins.ranges <= 6.0)).all()


def test_predictions_below_tau_are_no_return():
    x, z = columns_from_prediction([0.1, 0.2, 0.3], [1.0, 2.0, 3.0], [0.9, 0.5, 0.2], tau=0.5)
    np.testing.assert_array_equal(z, [1.0, 2.0, np.inf])
    assert np.isnan(x[2])
    with pytest.raises(InputError, match="equal 1-D"):
        columns_from_prediction([0.1], [1.0, 2.0], [0.9, 0.5])


def wedge_rule_scan(x, z, blind, cam, n_cells, range_min, range_max):
    """The LaserScan cell rule written out with numpy over all columns at once, for comparison."""
    k, x_cam = cam.intrinsics, cam.mount.x_cam
    lateral = (column_edges(cam, len(z)) - k.cx) / k.fx
    mid = (lateral[:-1] + lateral[1:]) / 2
    obstacle = np.isfinite(z)
    depth = np.where(obstacle, z, 1e9)
    bx, by = depth + x_cam, -np.where(obstacle, x, mid * depth)
    half = (
        np.abs(np.arctan2(-lateral[:-1] * depth, depth + x_cam) - np.arctan2(-lateral[1:] * depth, depth + x_cam)) / 2
    )
    centre = np.arctan2(by, bx)
    # a column without an obstacle: the wedge between its edges seen from far away
    lo = np.where(obstacle, centre - half, np.arctan(-lateral[1:]))
    hi = np.where(obstacle, centre + half, np.arctan(-lateral[:-1]))
    r = np.hypot(bx, by)
    key = np.where(obstacle, np.where(r > range_max, np.inf, np.where(r < range_min, -np.inf, r)), z)
    key = np.where(np.isnan(key), 1e30, key)
    b_range = np.where(np.isfinite(blind), np.hypot(blind + x_cam, mid * blind), -np.inf)
    fov_min, fov_max = camera_fov(cam)
    inc = (fov_max - fov_min) / n_cells
    inner_edges = fov_min + inc * np.arange(1, n_cells)  # cell c spans [edge c, edge c + 1), radians
    first = np.searchsorted(inner_edges, lo, side="right")
    last = np.maximum(np.searchsorted(inner_edges, hi, side="left"), first)
    ranges, blind_ranges = np.full(n_cells, np.nan), np.full(n_cells, np.nan)
    for c in range(n_cells):
        inside = (first <= c) & (c <= last)
        if inside.any():
            nearest = key[inside].min()
            ranges[c] = np.nan if nearest == 1e30 else nearest
            farthest = b_range[inside].max()
            blind_ranges[c] = farthest if np.isfinite(farthest) else np.nan
    return ranges.astype(np.float32), blind_ranges.astype(np.float32)


@given(
    columns=st.integers(4, 64),
    cells=st.integers(1, 80),
    x_cam=st.floats(-0.2, 0.3),
    values=st.lists(
        st.one_of(st.floats(0.05, 12.0), st.just(np.inf), st.just(np.nan), st.just(-np.inf)), min_size=64, max_size=64
    ),
    lateral=st.lists(st.floats(-0.3, 0.3), min_size=64, max_size=64),
    blind=st.lists(st.one_of(st.floats(0.1, 3.0), st.just(np.nan)), min_size=64, max_size=64),
)
def test_laser_scan_cells_follow_the_wedge_rule(columns, cells, x_cam, values, lateral, blind):
    cam = small_camera(0.5, width=columns * 2, height=12, x_cam=x_cam)
    z = np.array(values[:columns])
    x = np.where(np.isfinite(z), np.array(lateral[:columns]) * np.where(np.isfinite(z), z, 0.0), np.nan)
    b = np.array(blind[:columns])
    scan = columns_to_laser_scan(x, z, cam, blind_depth=b, n_cells=cells, range_min=0.1, range_max=8.0)
    ranges, blind_ranges = wedge_rule_scan(x, z, b, cam, cells, 0.1, 8.0)
    np.testing.assert_array_equal(scan.ranges, ranges)
    np.testing.assert_array_equal(scan.blind_ranges, blind_ranges)


def test_blind_depth_must_match_the_columns():
    cam = small_camera(0.5, width=8, height=6)
    with pytest.raises(InputError, match="blind_depth"):
        columns_to_laser_scan(np.zeros(8), np.ones(8), cam, blind_depth=np.ones(7))
