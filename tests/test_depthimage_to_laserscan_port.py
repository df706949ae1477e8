"""The semantics of ros-perception/depthimage_to_laserscan's test cases, ported to our center-row mode.

The cases are described as data in ``tests/data/depthimage_to_laserscan_cases.json`` (a copy of
shared/testdata). Where upstream leaves holes (uniform angle bins over atan-spaced columns: 24 NaN bins
of 640), our footprint binning fills every cell, and the tests assert that.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from agninav.config import CalibratedCamera, CameraMount, PinholeCamera
from agninav.errors import InputError
from agninav.labels import center_row
from agninav.scan import camera_fov, labels_to_laser_scan

CASES = {c["name"]: c for c in json.loads((Path(__file__).parent / "data" / "depthimage_to_laserscan_cases.json").read_text())["cases"]}  # fmt: skip  # noqa: E501
BASE = CASES["setupLibrary"]
W, H = BASE["image_w"], BASE["image_h"]
CAMERA = CalibratedCamera(PinholeCamera.from_matrix(np.reshape(BASE["K"], (3, 3)), W, H), CameraMount(z_cam=0.5))
R_MIN, R_MAX = BASE["params"]["range_min"], BASE["params"]["range_max"]


def convert(depth: np.ndarray, scan_height: int = 1):
    labels = center_row(depth, CAMERA, scan_height=scan_height, r_min=R_MIN, r_max=R_MAX)
    params = BASE["params"]
    return labels_to_laser_scan(
        labels, CAMERA, range_min=R_MIN, range_max=R_MAX, frame_id=params["output_frame"], scan_time=params["scan_time"]
    )


def test_setup_library():
    scan = convert(np.full((H, W), 0x0F0F, np.uint16))
    assert np.float32(scan.scan_time) == np.float32(1 / 30)
    assert np.float32(scan.range_min) == np.float32(0.45) and np.float32(scan.range_max) == np.float32(10.0)
    assert scan.frame_id == "camera_depth_frame"
    assert len(scan.ranges) == W
    np.testing.assert_allclose(np.nanmin(scan.ranges), 3.855, rtol=1e-6)


def test_angle_limits_come_from_the_camera_model():
    scan = convert(np.full((H, W), 3855, np.uint16))
    k = CAMERA.intrinsics
    fov_min, fov_max = camera_fov(CAMERA)
    assert fov_max == pytest.approx(math.atan((k.cx + 0.5) / k.fx))
    assert fov_min == pytest.approx(-math.atan((W - 0.5 - k.cx) / k.fx))
    assert scan.angle_min == pytest.approx(fov_min + scan.angle_increment / 2)
    assert scan.angle_max == pytest.approx(fov_max - scan.angle_increment / 2)


def test_exceptions():
    with pytest.raises(InputError, match="2-D"):
        convert(np.zeros((H, W, 3), np.uint8))  # rgb8
    with pytest.raises(InputError, match="uint8 is not supported"):
        convert(np.zeros((H, W), np.uint8))
    convert(np.full((H, W), 3.855, np.float32))  # 32FC1
    convert(np.full((H, W), 3855, np.uint16))  # 16UC1
    with pytest.raises(InputError, match="scan_height"):
        convert(np.full((H, W), 3855, np.uint16), scan_height=H + 1)


def test_scan_height_takes_the_column_minimum():
    depth = np.full((H, W), 0x0F0F, np.uint16)
    for h in range(1, 101):
        offset = int(CAMERA.intrinsics.cy - h / 2)
        u = np.arange(W)
        band = np.full((h, W), 3000, np.uint16)
        band[u % h, u] = 500
        depth[offset : offset + h] = band
        ranges = convert(depth, scan_height=h).ranges
        assert np.isfinite(ranges).all(), f"scan_height {h}: empty cells"
        assert ((ranges >= 0.5 - 1e-6) & (ranges <= 0.57483 + 1e-5)).all(), f"scan_height {h}"


def test_random_depth_stays_in_range():
    depth = np.random.default_rng(8675309).integers(0, 501, (H, W), dtype=np.uint16)
    ranges = convert(depth).ranges
    finite = ranges[np.isfinite(ranges)]
    assert ((finite >= R_MIN) & (finite <= R_MAX)).all()
    assert (ranges[~np.isfinite(ranges)] == -np.inf).all() or np.isnan(ranges).any()


def test_nan():
    assert np.isnan(convert(np.full((H, W), np.nan, np.float32)).ranges).all()


def test_positive_inf():
    ranges = convert(np.full((H, W), np.inf, np.float32)).ranges
    assert (ranges == np.inf).all()  # upstream: only >= 20 % because of its holes


def test_negative_inf():
    ranges = convert(np.full((H, W), -np.inf, np.float32)).ranges
    assert (ranges == -np.inf).all()


def test_zero_is_no_measurement_in_both_encodings():
    assert np.isnan(convert(np.zeros((H, W), np.uint16)).ranges).all()
    assert np.isnan(convert(np.zeros((H, W), np.float32)).ranges).all()
