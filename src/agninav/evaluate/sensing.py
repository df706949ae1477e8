"""Where each compared method's 64-bin planner scan comes from, given what the robot's sensors saw.

- :class:`NetworkScan`: a perception network on the RGB image (I2S, or a depth baseline whose depth map
  becomes a scan by column-min or the centre row), levelled with the IMU attitude where the robot's profile
  says so.
- :class:`GroundTruthColumnMin`: a perfect depth camera (the rendered depth, true attitude) and the column-min
  rule: the upper bound of any monocular method.
- :class:`PlanarLidar`: a 2D LiDAR at a fixed height over the camera's field of view, blind to whatever
  is above or below its plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agninav.config import CalibratedCamera
from agninav.labels import column_min
from agninav.perception.predict import I2SPredictor, Prediction
from agninav.scan import PlannerScan, labels_to_laser_scan, planner_scan
from agninav.sim.collision import CollisionWorld, Pose2D


@dataclass(frozen=True)
class View:
    """What the robot's sensors give at one control step."""

    rgb: np.ndarray
    """(H, W, 3) uint8 camera image (after any injected fault)."""
    depth: np.ndarray
    """(H, W) float32 rendered z-depth, metres (ground truth; only the upper-bound method reads it)."""
    ground_mask: np.ndarray
    """(H, W) bool rendered floor mask (ground truth)."""
    camera: CalibratedCamera
    """The camera as it really was (gait attitude and height included)."""
    nominal: CalibratedCamera
    """The camera as calibrated (the robot profile's mount)."""
    attitude: tuple[float, float]
    """IMU (pitch, roll) of the camera, radians, with noise and bias."""
    pose: Pose2D
    world: CollisionWorld
    odometry: Pose2D
    """The robot's pose in its odometry frame (integrated from noisy (v, w) readings since the trial began)."""
    estimate: Pose2D | None = None
    """The pose the method's own localizer gave for this frame (world frame; None without a localizer or a
    pose): what a map-based method's scan is taken from (:class:`agninav.baselines.orbslam_nav.MapScan`)."""


class NetworkScan:
    """A perception network (I2S or a depth baseline) as the scan source.

    Args:
        predictor: the loaded network.
        rectify: level each image with the IMU attitude first (the robot profile's ``rectify_with_imu``).
        odometry: give the network the robot's odometry (a multi-frame I2S reads it; False: its single-frame answer).
    """

    def __init__(self, predictor: I2SPredictor, rectify: bool, odometry: bool = True) -> None:
        self.predictor, self.rectify, self.odometry = predictor, rectify, odometry

    def reset(self) -> None:
        """A new trial: a multi-frame network forgets the earlier frames."""
        self.predictor.reset_history()

    def scan(self, view: View, h_max: float) -> tuple[PlannerScan, Prediction]:
        odometry = (view.odometry.x, view.odometry.y, view.odometry.yaw) if self.odometry else None
        pred = self.predictor.predict(
            view.rgb, h_max, view.nominal, attitude=view.attitude if self.rectify else None, odometry=odometry
        )
        return pred.planner_scan, pred


class GroundTruthColumnMin:
    """Column-min labels of the rendered depth with the true attitude (``gt-depth-colmin``)."""

    def __init__(self, range_max: float = 5.0) -> None:
        self.range_max = range_max

    def scan(self, view: View, h_max: float) -> tuple[PlannerScan, None]:
        labels = column_min(view.depth, view.ground_mask, view.camera, h_max, r_max=self.range_max)
        return planner_scan(labels_to_laser_scan(labels, view.camera.levelled(), range_max=self.range_max)), None


class CameraOnly:
    """No scan: the image alone (``e2e``, whose policy reads it through ``see``). Its planner scan, over the
    bins ``bin_angles`` (base frame, radians), has every bin unobserved at ``range_max``; it tells the closed
    loop's watchdog only that a frame arrived."""

    def __init__(self, bin_angles: np.ndarray, range_max: float = 5.0) -> None:
        self.angles, self.range_max = np.asarray(bin_angles, dtype=np.float64), range_max

    def scan(self, view: View, h_max: float) -> tuple[PlannerScan, None]:
        n = len(self.angles)
        empty = PlannerScan(
            ranges=np.full(n, self.range_max, np.float32),
            observed=np.zeros(n, bool),
            angle_min=float(self.angles[0]),
            angle_increment=float(self.angles[1] - self.angles[0]),
            range_min=0.1,
            range_max=self.range_max,
        )
        return empty, None


class PlanarLidar:
    """A 2D LiDAR at ``height_m`` above the floor at the base origin (``lidar-2d``), 64 bins over the field of
    view ``bin_angles`` (base frame, radians), with Gaussian range noise."""

    def __init__(
        self, bin_angles: np.ndarray, height_m: float = 0.30, range_max: float = 5.0, noise_m: float = 0.02, seed=0
    ) -> None:
        self.angles = np.asarray(bin_angles, dtype=np.float64)
        self.height_m, self.range_max, self.noise_m = height_m, range_max, noise_m
        self.rng = np.random.default_rng(seed)

    def scan(self, view: View, h_max: float) -> tuple[PlannerScan, None]:
        p = view.pose
        ranges, _ = view.world.ray_cast((p.x, p.y), p.yaw + self.angles, (self.height_m, self.height_m))
        ranges = ranges + self.rng.normal(0.0, self.noise_m, len(ranges))
        inc = float(self.angles[1] - self.angles[0])
        return (
            PlannerScan(
                ranges=np.clip(np.where(np.isfinite(ranges), ranges, self.range_max), 0.1, self.range_max).astype(
                    np.float32
                ),
                observed=np.ones(len(ranges), bool),
                angle_min=float(self.angles[0]),
                angle_increment=inc,
                range_min=0.1,
                range_max=self.range_max,
            ),
            None,
        )
