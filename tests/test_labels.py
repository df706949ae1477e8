"""Column-minimum labels: the rule, its visibility safeguard, the breakpoint store and bad input."""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from agninav.data.format import depth_to_millimetres
from agninav.data.sample import Box
from agninav.errors import InputError
from agninav.labels import (
    FREE,
    FREE_THRESHOLD_MARGIN_M,
    OBSTACLE,
    UNKNOWN,
    EmptyDepthError,
    LabelParams,
    LabelStore,
    _millimetre_interval,
    center_row,
    column_min,
    column_min_rows,
    depth_to_metres,
)
from agninav.reference import column_min_reference, nearest_in_band
from conftest import far_room, render, small_camera


def assert_same_labels(a, b):
    np.testing.assert_array_equal(a.state, b.state)
    for name in ("z", "x", "range", "blind_depth"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


boxes = st.builds(
    lambda x, y, w, d, z0, hgt: Box("b", "ordinary", (x, y, z0), (x + d, y + w, z0 + hgt), (100, 100, 100)),
    x=st.floats(0.3, 4.0),
    y=st.floats(-2.0, 1.5),
    w=st.floats(0.03, 1.0),
    d=st.floats(0.03, 1.0),
    z0=st.sampled_from([0.0, 0.0, 0.2, 0.45, 0.7]),
    hgt=st.floats(0.02, 1.2),
)
scenes = st.lists(boxes, min_size=0, max_size=5).map(lambda b: (*b, *far_room()))
z_cams = st.sampled_from([0.42, 0.6, 0.9])


label_params = st.builds(
    lambda r_min, r_span, eta_d, eta_o: LabelParams(r_min=r_min, r_max=r_min + r_span, eta_d=eta_d, eta_o=eta_o),
    r_min=st.floats(0.0, 2.5),  # up to beyond the nearest boxes (0.3 m): the r_min rule decides columns
    r_span=st.floats(0.5, 12.0),
    eta_d=st.floats(0.0, 1.0),
    eta_o=st.floats(0.0, 1.0),
)


@given(scene=scenes, z_cam=z_cams, h_max=st.floats(0.05, 1.5), params=label_params)
def test_kernel_matches_the_per_column_reference(scene, z_cam, h_max, params):
    cam = small_camera(z_cam)
    depth, ground = render(cam, scene)
    labels = column_min(depth, ground, cam, h_max, **asdict(params))
    assert_same_labels(labels, column_min_reference(depth, ground, cam, h_max, params))
    # The attributed row is the kernel's: a pixel at the column's range wherever it is an obstacle, else -1.
    rows = column_min_rows(depth, ground, cam, h_max, r_min=params.r_min, r_max=params.r_max)
    obstacle = labels.state == OBSTACLE
    np.testing.assert_array_equal(rows >= 0, obstacle)
    cols = np.flatnonzero(obstacle)
    np.testing.assert_allclose(depth[rows[cols], cols], labels.z[cols], rtol=1e-6)


@given(seed=st.integers(0, 2**32 - 1), z_cam=z_cams, h_max=st.floats(0.05, 1.5), params=label_params)
def test_kernel_matches_the_reference_on_depths_at_the_rules_boundaries(seed, z_cam, h_max, params):
    """Random frames whose depths sit where the kernel's float32 bounds must be exact: the floor hit and the band
    entry of their own row (to within a float32 ulp), the band entry of the row above (a stretch that just
    touches the next row's interval), no measurement (0, NaN, inf, negative), in float32 metres and uint16
    millimetres; free and closed visibility stretches both occur."""
    rng = np.random.default_rng(seed)
    cam = small_camera(z_cam, width=24, height=40)
    k = cam.intrinsics
    slope = ((np.arange(k.height) - k.cy) / k.fy)[:, None] * np.ones((1, k.width))
    with np.errstate(divide="ignore", invalid="ignore"):
        floor_hit = np.where(slope > 0, z_cam / slope, np.nan)
        band_entry = np.where(slope > 0, (z_cam - h_max) / slope, np.nan)
    depth = rng.uniform(0.05, 8.0, slope.shape)
    pick = rng.random(slope.shape)
    depth = np.where((pick < 0.4) & np.isfinite(floor_hit), floor_hit, depth)
    near_entry = band_entry * (1 + rng.choice([-1e-7, 0.0, 1e-7], slope.shape))
    depth = np.where((pick > 0.8) & (band_entry > 0), near_entry, depth)
    entry_above = np.roll(band_entry, 1, axis=0).astype(np.float32)  # the least float32 >= it, where it is finite
    entry_above = np.where(entry_above < np.roll(band_entry, 1, axis=0), np.nextafter(entry_above, np.inf), entry_above)
    depth = np.where((pick > 0.6) & (pick <= 0.8) & (entry_above > 0), entry_above, depth)
    depth[rng.random(slope.shape) < 0.06] = rng.choice([0.0, np.nan, np.inf, -1.0])
    ground = rng.random(slope.shape) < 0.3
    for frame in (depth.astype(np.float32), depth_to_millimetres(np.where(depth > 0, depth, 0.0).astype(np.float32))):
        labels = column_min(frame, ground, cam, h_max, **asdict(params))
        assert_same_labels(labels, column_min_reference(frame, ground, cam, h_max, params))


def test_millimetre_bounds_select_exactly_the_raw_values_whose_metres_pass():
    """The uint16 pass compares raw millimetres against bounds derived from the float32 metre bounds: checked
    against all 65,536 conversions at bounds on, next to and between them."""
    metres = np.arange(65536).astype(np.float32) / np.float32(1000.0)
    rng = np.random.default_rng(0)
    on = metres[rng.integers(0, 65536, 3000)]
    bounds = np.concatenate(
        [on, np.nextafter(on, np.float32(np.inf)), np.nextafter(on, np.float32(0)), rng.uniform(0, 70, 3000)]
    ).astype(np.float32)
    for x in [*bounds, np.float32(0), np.float32(np.inf), np.float32(65.536)]:
        least, _ = _millimetre_interval(x, np.float32(-1.0), np.float32(1000.0))
        _, greatest = _millimetre_interval(np.float32(np.inf), x, np.float32(1000.0))
        assert least == (np.searchsorted(metres, x, side="left") if x < np.inf else 65536)
        assert greatest == np.searchsorted(metres, x, side="right") - 1


def test_of_equal_depths_the_lowest_row_is_the_attributed_one():
    cam = small_camera(0.6)
    k = cam.intrinsics
    depth = np.full((k.height, k.width), 3.0, np.float32)
    ground = np.ones_like(depth, dtype=bool)
    ground[5:50, 10] = False  # a face square to the optical axis: one z-depth over many rows
    depth[5:50, 10] = 2.0
    v = np.arange(k.height)
    height = 0.6 - (v - k.cy) / k.fy * 2.0
    in_band = (~ground[:, 10]) & (height >= 0.0) & (height <= 1.5)
    assert in_band.sum() > 10
    rows = column_min_rows(depth, ground, cam, 1.5)
    assert rows[10] == v[in_band].max()
    assert (np.delete(rows, 10) == -1).all()


def test_a_missing_pixel_is_never_the_attributed_row_even_with_r_min_zero():
    cam = small_camera(0.6)
    depth, ground = render(cam, far_room(3.0))
    depth[:, :5] = 0.0  # no measurement in five whole columns
    labels = column_min(depth, ground, cam, 0.5, r_min=0.0)
    rows = column_min_rows(depth, ground, cam, 0.5, r_min=0.0)
    assert (labels.state[:5] != OBSTACLE).all() and (rows[:5] == -1).all()


@given(scene=scenes, z_cam=z_cams, h1=st.floats(0.05, 1.5), h2=st.floats(0.05, 1.5))
def test_z_never_increases_when_h_max_grows(scene, z_cam, h1, h2):
    lo, hi = sorted((h1, h2))
    cam = small_camera(z_cam)
    depth, ground = render(cam, scene)
    z_lo = column_min(depth, ground, cam, lo)
    z_hi = column_min(depth, ground, cam, hi)
    as_obstacle = lambda lab: np.where(lab.state == OBSTACLE, lab.z, np.inf)  # noqa: E731
    assert (as_obstacle(z_hi) <= as_obstacle(z_lo)).all()
    store = LabelStore.from_frame(depth, ground, cam)
    assert (as_obstacle(store.query(hi)) <= as_obstacle(store.query(lo))).all()


@given(scene=scenes, z_cam=z_cams, h_max=st.floats(0.05, 1.5), seed=st.integers(0, 2**16))
def test_ground_pixels_are_never_obstacles(scene, z_cam, h_max, seed):
    cam = small_camera(z_cam)
    depth, ground = render(cam, scene)
    # Relabel random obstacle pixels as ground: they must drop out of the candidates.
    ground = ground | (np.random.default_rng(seed).random(ground.shape) < 0.5)
    labels = column_min(depth, ground, cam, h_max)
    for u in np.flatnonzero(labels.state == OBSTACLE):
        assert labels.z[u] in depth[~ground[:, u], u]
    assert not (column_min(depth, np.ones_like(ground), cam, h_max).state == OBSTACLE).any()


@given(bottom=st.floats(0.15, 1.2), h_max=st.floats(0.05, 1.5), z_cam=z_cams)
def test_overhang_above_h_max_is_ignored_and_below_is_kept(bottom, h_max, z_cam):
    # A slab from x = 1.5 m to 3 m across the whole view, hanging in the air (no legs).
    slab = Box("slab", "overhanging", (1.5, -10.0, bottom), (3.0, 10.0, bottom + 0.04), (0, 0, 255))
    cam = small_camera(z_cam, width=64, height=48)
    depth, ground = render(cam, (slab, *far_room()))
    labels = column_min(depth, ground, cam, h_max)
    if h_max < bottom - 1e-6:
        assert not (labels.state == OBSTACLE).any()
    elif h_max > bottom + 0.04 and bottom + 0.04 < z_cam:
        # The slab's underside or front face is seen inside the band: an obstacle at 1.5-3 m depth.
        hits = labels.state == OBSTACLE
        assert hits.all()
        assert ((labels.z[hits] >= 1.5 - 1e-6) & (labels.z[hits] <= 3.0 + 1e-6)).all()
    else:
        # H_max inside the slab, or the slab level with the camera: what counts is only the slab's face in the
        # band, as the independent per-column rule finds it, and never anything nearer or farther.
        hits = labels.state == OBSTACLE
        assert ((labels.z[hits] >= 1.5 - 1e-6) & (labels.z[hits] <= 3.0 + 1e-6)).all()
        assert_same_labels(labels, column_min_reference(depth, ground, cam, h_max))


def test_center_row_misses_the_low_box_that_column_min_catches(sample_frames, robots):
    frame = sample_frames["dmr1"]
    low_box = (0.9, 0.1, 1.2, 0.5)  # x0, y0, x1, y1 of the 6 cm box in the sample scene
    cam = frame.camera
    colmin = column_min(frame.depth, frame.ground_mask, cam, robots["dmr1"].embodiment.h_max)
    baseline = center_row(frame.depth, cam)
    # Columns whose column-min point lies on the box's footprint.
    x_fwd, y_left = colmin.z + cam.mount.x_cam, -colmin.x
    on_box = (colmin.state == OBSTACLE) & (x_fwd >= low_box[0] - 0.01) & (x_fwd <= low_box[2] + 0.01)
    on_box &= (y_left >= low_box[1] - 0.01) & (y_left <= low_box[3] + 0.01)
    assert on_box.sum() >= 20
    assert (baseline.range[on_box] > colmin.range[on_box] + 1.0).all()


def test_uint16_millimetres_and_float_metres_give_identical_labels(sample_frames):
    frame = sample_frames["dmr4"]
    mm = depth_to_millimetres(frame.depth)
    a = column_min(mm, frame.ground_mask, frame.camera, 0.6)
    b = column_min(depth_to_metres(mm), frame.ground_mask, frame.camera, 0.6)
    for name in ("z", "x", "range", "blind_depth", "state"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    c = center_row(mm, frame.camera, scan_height=5)
    d = center_row(depth_to_metres(mm), frame.camera, scan_height=5)
    np.testing.assert_array_equal(c.range, d.range)


def test_wall_close_to_a_high_camera_is_unknown_not_free():
    """A wall 0.5 m in front of a 0.9 m camera, H_max 0.3: the band is never seen, so no column is free."""
    wall = Box("wall", "ordinary", (0.5, -10.0, 0.0), (0.6, 10.0, 2.5), (200, 200, 200))
    cam = small_camera(0.9, hfov_deg=90.0, width=80, height=60)
    depth, ground = render(cam, (wall,))
    labels = column_min(depth, ground, cam, 0.3)
    assert (labels.state == UNKNOWN).all()
    assert np.isnan(labels.blind_depth).all()
    # The naive rule (no obstacle, full coverage -> free) would have called every column free:
    assert (depth > 0).all() and not (labels.state == OBSTACLE).any()
    # A tall robot's band reaches the wall's lower part: the wall is an obstacle at 0.5 m.
    tall = column_min(depth, ground, cam, 0.6)
    np.testing.assert_allclose(tall.z[tall.state == OBSTACLE], 0.5, atol=1e-5)
    assert (tall.state == OBSTACLE).mean() > 0.9


def test_open_floor_is_free_from_the_blind_depth_of_a_high_camera():
    cam = small_camera(0.9, width=80, height=60)
    depth, ground = render(cam, far_room())
    labels = column_min(depth, ground, cam, 0.3)
    k = cam.intrinsics
    expected = (0.9 - 0.3) * k.fy / (k.height - 1 - k.cy)  # DESIGN.md section 3
    central = slice(10, 70)
    assert (labels.state[central] == FREE).all()
    np.testing.assert_allclose(labels.blind_depth[central], expected, rtol=1e-6)
    # A camera inside the band sees it from the lens on.
    low = column_min(*render(small_camera(0.42), far_room()), small_camera(0.42), 0.6)
    assert (low.state == FREE).all() and (low.blind_depth == 0).all()


def test_table_top_hides_the_band_behind_it():
    """Camera 0.9 m, H_max 0.3: a table top (no legs) at 0.7 m from 1-3 m hides the band from ~4 m on."""
    top = Box("top", "overhanging", (1.0, -10.0, 0.70), (3.0, 10.0, 0.74), (150, 100, 60))
    cam = small_camera(0.9)
    depth, ground = render(cam, (top, *far_room()))
    assert (column_min(depth, ground, cam, 0.3, r_max=8.0).state == UNKNOWN).all()
    # Within a 3.5 m range the band is seen under the table top all the way.
    assert (column_min(depth, ground, cam, 0.3, r_max=3.5).state == FREE).all()


def test_coverage_thresholds_turn_free_into_unknown():
    cam = small_camera(0.6)
    depth, ground = render(cam, far_room())
    holes = depth.copy()
    holes[:, :40] = 0.0  # no depth at all in the left half
    labels = column_min(holes, ground, cam, 0.6)
    assert (labels.state[:40] == UNKNOWN).all() and (labels.state[40:] == FREE).all()
    # Invalid non-ground pixels (e.g. a mirror) above eta_o: unknown.
    mirror = depth.copy()
    mirror[10:20, 60:] = np.nan
    labels = column_min(mirror, ground, cam, 0.6, eta_o=0.1)
    assert (labels.state[60:] == UNKNOWN).all() and (labels.state[:60] == FREE).all()


def test_all_nan_depth_is_all_unknown_and_strict_raises():
    cam = small_camera()
    depth = np.full((60, 80), np.nan, np.float32)
    labels = column_min(depth, np.zeros((60, 80), bool), cam, 0.5)
    assert (labels.state == UNKNOWN).all() and np.isnan(labels.z).all()
    with pytest.raises(EmptyDepthError, match="no valid measurement"):
        column_min(depth, np.zeros((60, 80), bool), cam, 0.5, strict=True)


def test_pitched_frames_are_rectified_before_labelling():
    scene = (Box("box", "ordinary", (2.0, -0.5, 0.0), (2.3, 0.5, 0.3), (0, 0, 0)), *far_room())
    level = small_camera(0.6, width=160, height=120)
    tilted = small_camera(0.6, pitch=0.12, roll=0.04, width=160, height=120)
    a = column_min(*render(level, scene), level, 0.5)
    b = column_min(*render(tilted, scene), tilted, 0.5)
    both = (a.state == OBSTACLE) & (b.state == OBSTACLE)
    assert both.sum() > 30
    np.testing.assert_allclose(b.z[both], a.z[both], atol=0.03)


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"h_max": 0.0}, "h_max = 0.0"),
        ({"h_max": 3.2}, "h_max = 3.2"),
        ({"r_min": 2.0, "r_max": 1.0}, "r_max = 1.0"),
        ({"r_min": -1.0}, "r_min = -1.0"),
        ({"eta_d": 1.5}, "eta_d = 1.5"),
    ],
)
def test_bad_parameters_name_the_value(kwargs, needle):
    cam = small_camera()
    depth, ground = render(cam, far_room())
    args = {"h_max": 0.5, **kwargs}
    h_max = args.pop("h_max")
    with pytest.raises(InputError, match=needle.replace(".", r"\.")):
        column_min(depth, ground, cam, h_max, **args)


def test_bad_arrays_name_the_problem():
    cam = small_camera()
    depth, ground = render(cam, far_room())
    with pytest.raises(InputError, match=r"ground_mask has shape \(60, 79\)"):
        column_min(depth, ground[:, :79], cam, 0.5)
    with pytest.raises(InputError, match="camera is 80x60"):
        column_min(depth[:, :70], ground[:, :70], cam, 0.5)
    with pytest.raises(InputError, match="dtype int32"):
        column_min(depth.astype(np.int32), ground, cam, 0.5)
    with pytest.raises(InputError, match="bool"):
        column_min(depth, ground.astype(np.uint8), cam, 0.5)
    with pytest.raises(InputError, match="2-D"):
        column_min(np.dstack([depth] * 3), ground, cam, 0.5)


@given(scene=scenes, z_cam=z_cams, h_max=st.floats(0.05, 1.5))
def test_store_answers_like_column_min(scene, z_cam, h_max):
    cam = small_camera(z_cam)
    depth, ground = render(cam, scene)
    params = LabelParams()
    store = LabelStore.from_frame(depth, ground, cam, params)
    direct = column_min(depth, ground, cam, h_max)
    answer = store.query(h_max)
    same = answer.state == direct.state
    # The store may be more cautious (unknown) just above a column's free threshold, never less; there
    # its z reads NaN (unknown) where column_min's reads +inf (free).
    assert ((answer.state == UNKNOWN) & (direct.state == FREE) | same).all()
    assert (same | (store.free_from_h - h_max > -FREE_THRESHOLD_MARGIN_M)).all()
    for name in ("z", "x", "range", "blind_depth"):
        np.testing.assert_allclose(getattr(answer, name)[same], getattr(direct, name)[same], rtol=1e-6, atol=1e-6)


def test_store_on_a_real_frame(sample_frames):
    frame = sample_frames["dmr5"]
    store = LabelStore.from_frame(frame.depth, frame.ground_mask, frame.camera)
    for h_max in (0.2, 0.42, 0.6, 0.9, 0.95):
        direct = column_min(frame.depth, frame.ground_mask, frame.camera, h_max)
        answer = store.query(h_max)
        np.testing.assert_allclose(answer.z, direct.z, rtol=1e-6)
        assert (answer.state == direct.state).mean() > 0.99


def test_a_principal_point_on_a_whole_pixel_gives_no_numpy_warning():
    import warnings

    from agninav.config import CalibratedCamera, CameraMount, PinholeCamera

    cam = CalibratedCamera(PinholeCamera(width=80, height=60, fx=60.0, fy=60.0, cx=40.0, cy=30.0), CameraMount(0.6))
    depth, ground = render(cam, far_room())  # the wall lies beyond r_max: free columns, z = inf
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # 7-Scenes has c_x = 320: `0 * inf` used to warn at u = c_x
        labels = column_min(depth, ground, cam, 0.5)
    assert labels.state[40] == FREE and np.isnan(labels.x[labels.state != OBSTACLE]).all()


@pytest.mark.parametrize(("pitch_deg", "roll_deg"), [(15, 0), (35, 0), (35, 5)])
def test_a_pitched_camera_keeps_the_near_obstacles_only_it_sees(pitch_deg, roll_deg):
    """Same place, level and pitched down: the pitched frame's labels hold the near obstacles below the level
    frame's view (levelling onto an image of the same K lost them) and agree with it where both see."""
    boxes = (
        Box("near_low", "low-lying", (0.45, -0.4, 0.0), (0.6, 0.1, 0.08), (50, 50, 50)),
        Box("near_post", "ordinary", (0.7, 0.2, 0.0), (0.8, 0.3, 1.0), (60, 60, 60)),
        Box("far", "ordinary", (2.5, -1.0, 0.0), (2.7, 1.0, 0.5), (70, 70, 70)),
        *far_room(),
    )
    level = small_camera(0.6, width=80, height=60)
    pitched = small_camera(0.6, pitch=np.radians(pitch_deg), roll=np.radians(roll_deg), width=80, height=60)
    level_labels = column_min(*render(level, boxes), level, 0.42)
    depth, ground = render(pitched, boxes)
    labels = column_min(depth, ground, pitched, 0.42)
    truth = nearest_in_band(depth, ground, pitched, 0.42)
    seen = np.isfinite(truth)
    near = seen & (truth < 0.9)  # below the level camera's view: it sees the floor from 1.0 m on
    assert near.sum() >= 30 and not (level_labels.state[near] == OBSTACLE).all()
    assert (labels.state[seen] == OBSTACLE).all()  # no measured in-band obstacle is lost
    assert (labels.z[seen] <= truth[seen] + 0.03).all()  # never farther than what the camera saw
    right = np.abs(labels.z[seen] - truth[seen]) <= 0.03
    assert right.mean() >= 0.85  # the rest hold a thin face where the reference's columns have no pixel of it
    both = (level_labels.state == OBSTACLE) & (labels.state == OBSTACLE)
    assert (labels.z[both] <= level_labels.z[both] + 0.03).all()  # never farther than what the level frame saw
