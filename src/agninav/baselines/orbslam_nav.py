"""The paper's "ORB-SLAM3 + map-based planner" baseline in the closed loop (benchmark method ``orbslam3-dwa``).

As the paper has it (pre-built maps of the evaluation environments), each trial has three stages:

1. **Global path** on the known 2D occupancy of the scene at the robot's H_max (:mod:`global_path`: A* over
   the routes module's grid, obstacles inflated by the footprint).
2. **Mapping pass**: a camera at the robot's mount drives that path from the start to the goal and back, then
   turns in place to the start heading (pure pursuit,
   :attr:`OrbNavConfig.mapping_speed_mps`, turns limited to :attr:`OrbNavConfig.mapping_turn_radps`), MuJoCo
   renders every frame at :attr:`OrbNavConfig.image_size` (monocular ORB-SLAM3 needs resolution: it tracked
   the project's renders at 960x720, tests/test_orbslam.py) and ORB-SLAM3 maps them. The map's frame and
   its monocular scale are aligned to the world once: a similarity (:func:`~agninav.baselines.orbslam.umeyama`
   with scale) from the pass's tracked camera positions to the true ones.
3. **Trial** in localization mode (mapping stopped): each frame's pose, through that similarity and the
   camera's nominal mount, is the robot's pose for the planner (:class:`OrbSlamLocalizer`, the closed loop's
   ``localizer``). The local planner is the project's DWA (:class:`agninav.planner.dwa.DWALocalPlanner`,
   footprint-aware), steering to a carrot :attr:`OrbNavConfig.lookahead_m` along the path from that pose,
   and its obstacles are the map's: the occupancy ray-cast from that pose (:class:`MapScan`). So a pose
   error becomes a collision or a wrong turn, and a lost track a stop, as on a real robot with a pre-built
   map. A timed-elastic-band planner (the paper's TEB) is not built: the DWA stands in, named as such.

Relocalisation: in localization mode ORB-SLAM3 tracks with its motion model or the reference keyframe and
relocalises against the whole map only once it is LOST, which it never declares there by itself; while mapping
it relocalises on every frame of a short loss and, after 3 s, declares LOST and on the next frame starts a new
map. So on a loss the localizer resumes mapping for up to :attr:`OrbNavConfig.relocalise_s` (less than ORB-SLAM3's
3 s) and stops it again at the first pose, or at once when ORB-SLAM3 declares LOST (from then on it relocalises
on every frame in localization mode). The pass ends where the trial begins, so its first frame continues the
track. The closed loop ends a
trial whose localizer had no pose for :attr:`~agninav.evaluate.closed_loop.TrialConfig.lost_s` as ``lost``.

The trial renders its usual frame too (the other methods' random draws stay as they are); the localizer's
frame has its own noise stream and gets the faults drawn for the trial's frame (:func:`run_trial`).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from agninav.baselines.global_path import GlobalPathConfig, carrot, grid_path
from agninav.baselines.orbslam import OrbSlamConfig, TrackState, umeyama
from agninav.config import CalibratedCamera, RobotProfile
from agninav.errors import ConfigError
from agninav.geometry import optical_to_base
from agninav.scan import PlannerScan
from agninav.sim.collision import CollisionWorld, Pose2D, integrate

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class OrbNavConfig:
    """Options of the ORB-SLAM3 + DWA baseline."""

    image_width: int = 960
    """Width of the frames ORB-SLAM3 tracks, pixels; the height keeps the profile's aspect ratio."""
    mapping_speed_mps: float = 0.25
    """Speed of the mapping pass, m/s."""
    mapping_turn_radps: float = 0.3
    """Largest turn rate of the mapping pass, rad/s (monocular tracking loses fast turns)."""
    mapping_min_ok: int = 10
    """Tracked frames the mapping pass needs for an alignment; with fewer the trial has no map (no pose)."""
    lookahead_m: float = 0.8
    """The local planner steers to the path point this far along the path past the nearest one, metres."""
    relocalise_s: float = 2.5
    """After a loss, mapping resumes for this long so that ORB-SLAM3 relocalises, seconds (< 3 s: see the
    module docstring)."""
    path: GlobalPathConfig = field(default_factory=GlobalPathConfig)
    orb: OrbSlamConfig = field(default_factory=OrbSlamConfig)
    """ORB-SLAM3's options; ``fps`` is replaced by the trial's control rate."""

    def __post_init__(self) -> None:
        for name, ok in (
            ("image_width", self.image_width >= 320),
            ("mapping_speed_mps", self.mapping_speed_mps > 0.0),
            ("mapping_turn_radps", self.mapping_turn_radps > 0.0),
            ("mapping_min_ok", self.mapping_min_ok >= 3),
            ("lookahead_m", self.lookahead_m > 0.0),
            ("relocalise_s", 0.0 <= self.relocalise_s < 3.0),
        ):
            if not ok:
                raise ConfigError(f"OrbNavConfig.{name} = {getattr(self, name)!r}: out of range")
        if self.orb.mode != "monocular":
            raise ConfigError(f"OrbNavConfig.orb.mode = {self.orb.mode!r}: the baseline is monocular")

    def image_size(self, profile: RobotProfile) -> tuple[int, int]:
        """(width, height) of the tracked frames for a robot's camera."""
        k = profile.camera.intrinsics
        return self.image_width, round(self.image_width * k.height / k.width)


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def mapping_drive(path: np.ndarray, start: Pose2D, dt: float, config: OrbNavConfig) -> list[Pose2D]:
    """Base poses of the mapping pass along ``path`` from ``start`` (pure pursuit), one per ``dt``, until the
    path's end is within 5 cm (or three times the path's length at the pass's speed has been driven)."""
    pose, poses, index = start, [start], 0
    length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    for _ in range(math.ceil(3 * length / (config.mapping_speed_mps * dt)) + 1):
        if math.hypot(path[-1][0] - pose.x, path[-1][1] - pose.y) < 0.05:
            break
        index, target = carrot(path, (pose.x, pose.y), config.lookahead_m, index)
        bearing = _wrap(math.atan2(target[1] - pose.y, target[0] - pose.x) - pose.yaw)
        w = float(np.clip(2.0 * bearing, -config.mapping_turn_radps, config.mapping_turn_radps))
        v = config.mapping_speed_mps * max(0.0, 1.0 - abs(bearing) / (math.pi / 3))
        v = min(v, math.hypot(path[-1][0] - pose.x, path[-1][1] - pose.y) / dt)
        pose = integrate(pose, v, w, dt)
        poses.append(pose)
    return poses


def _turn(yaw: float, to: float, dt: float, config: OrbNavConfig) -> list[float]:
    """Headings of a turn in place from ``yaw`` to ``to`` at the mapping pass's turn rate, one per ``dt``."""
    steps = math.ceil(abs(_wrap(to - yaw)) / (config.mapping_turn_radps * dt))
    return [yaw + _wrap(to - yaw) * (i + 1) / steps for i in range(steps)]


def _run_lengths(states: list[TrackState]) -> str:
    """``ok 120, recently_lost 8, ...``: the tracking states of a frame sequence, run-length coded."""
    runs: list[list] = []
    for state in states:
        if runs and runs[-1][0] is state:
            runs[-1][1] += 1
        else:
            runs.append([state, 1])
    return ", ".join(f"{s.value} {n}" for s, n in runs)


def camera_position(pose: Pose2D, camera: CalibratedCamera) -> np.ndarray:
    """(3,) world position of the optical centre of ``camera`` on a robot at ``pose``, metres."""
    return (_world_base(pose) @ optical_to_base(camera.mount))[:3, 3]


def _world_base(pose: Pose2D) -> np.ndarray:
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    return np.array([[c, -s, 0, pose.x], [s, c, 0, pose.y], [0, 0, 1, 0], [0, 0, 0, 1]])


@dataclass(frozen=True)
class Alignment:
    """The similarity from ORB-SLAM3's map frame to the world: world = scale R map + t."""

    scale: float
    rotation: np.ndarray
    translation: np.ndarray
    rmse_m: float
    """Residual of the mapping pass's camera positions after the alignment, metres."""

    def base_pose(self, t_map_camera: np.ndarray, camera: CalibratedCamera) -> Pose2D:
        """The robot's world pose from a camera pose in the map (``camera``'s nominal mount)."""
        world_camera = np.eye(4)
        world_camera[:3, :3] = self.rotation @ t_map_camera[:3, :3]
        world_camera[:3, 3] = self.scale * self.rotation @ t_map_camera[:3, 3] + self.translation
        world_base = world_camera @ np.linalg.inv(optical_to_base(camera.mount))
        return Pose2D(float(world_base[0, 3]), float(world_base[1, 3]), math.atan2(world_base[1, 0], world_base[0, 0]))


class OrbSlamLocalizer:
    """ORB-SLAM3 on a pre-built map of the trial scene as the robot's pose source (the closed loop's
    ``localizer``), with the global path it steers along.

    Build it with :meth:`prepare` (the global path and the mapping pass); then the closed loop calls
    :meth:`reset`, :meth:`locate` with each frame at :attr:`image_size` and :meth:`goal`.

    Args:
        profile: the robot (camera intrinsics and mount, footprint, H_max).
        renderer: a renderer of ``config.image_size(profile)`` (the closed loop renders the trial's frames
            for the localizer with it too).
        vocabulary: the ORB vocabulary file (:func:`agninav.baselines.orb_vocabulary.vocabulary_path`).
        dt: the control period, seconds (ORB-SLAM3's frame rate is 1 / dt).

    Raises:
        OrbSlamUnavailableError: without pyorbslam3.
    """

    def __init__(self, profile: RobotProfile, renderer, vocabulary, dt: float, config: OrbNavConfig | None = None):
        from agninav.baselines.orbslam import OrbSlamTracker

        self.config = config or OrbNavConfig()
        self.profile, self.renderer, self.dt = profile, renderer, dt
        self.image_size = self.config.image_size(profile)
        self.camera = CalibratedCamera(profile.camera.intrinsics.resized(*self.image_size), profile.camera.mount)
        orb = OrbSlamConfig(**{**self.config.orb.__dict__, "fps": max(1, round(1.0 / dt))})
        self.tracker = OrbSlamTracker(self.camera, vocabulary, orb)
        self.path = np.zeros((0, 2))
        self.alignment: Alignment | None = None
        self.mapping: dict = {}
        self._time = 0.0
        self.reset()

    def close(self) -> None:
        """Stop ORB-SLAM3."""
        self.tracker.close()

    # --- before the trial --------------------------------------------------------------------------------

    def prepare(self, scene, world: CollisionWorld, start: Pose2D, goal: tuple[float, float], seed) -> dict:
        """Plan the global path and run the mapping pass; returns the pass's figures (also :attr:`mapping`).

        Args:
            seed: seeds the renders' camera noise (a sequence of ints, e.g. the trial's).
        """
        started = time.perf_counter()
        e = self.profile.embodiment
        self.path = grid_path(scene, world, e, (start.x, start.y), goal, self.config.path)
        if self.renderer.scene is not scene:
            self.renderer.set_scene(scene)
        rng = np.random.default_rng([*seed, 3])
        states, estimated, truth = [], [], []
        self.tracker.localization_mode(False)
        lost_since, frozen = None, False
        there = mapping_drive(self.path, start, self.dt, self.config)
        back = mapping_drive(self.path[::-1], there[-1], self.dt, self.config)
        # Back to the start and facing as the trial will: monocular ORB-SLAM3 initialises its map only after
        # some parallax, so the first frames of the way there are not in it, and a trial that began where the
        # pass ended (at the goal) found its motion model 5-10 m off; it then never relocalised (0 of 51 frames).
        turn = [Pose2D(back[-1].x, back[-1].y, yaw) for yaw in _turn(back[-1].yaw, start.yaw, self.dt, self.config)]
        for pose in there + back[1:] + turn:
            rgb = self.renderer.render(self.camera, pose, rng).rgb
            t = self._tick()
            state, t_map_camera = self.tracker.track(rgb, t)
            if state is TrackState.NOT_INITIALISED and states and states[-1] is not TrackState.NOT_INITIALISED:
                estimated, truth = [], []  # ORB-SLAM3 began a new map: only the last (the active one) counts
            if self.tracker.slam_lost:  # declared LOST: relocalises on every frame in localization mode
                self.tracker.localization_mode(True)
            elif state is TrackState.RECENTLY_LOST and not frozen:
                lost_since = t if lost_since is None else lost_since
                if t - lost_since >= self.config.relocalise_s:  # before ORB-SLAM3 would begin a new map
                    self.tracker.localization_mode(True)
                    frozen = True
            elif state is TrackState.OK:
                lost_since = None
                if frozen:  # tracked again on the map: mapping goes on
                    self.tracker.localization_mode(False)
                    frozen = False
            states.append(state)
            if state is TrackState.OK:
                estimated.append(t_map_camera[:3, 3])
                truth.append(camera_position(pose, self.camera))
        self.tracker.localization_mode(True)
        ok = sum(s is TrackState.OK for s in states)
        self.mapping = {
            "frames": len(states),
            "ok": ok,
            "aligned": len(estimated),
            "sequence": _run_lengths(states),
            "path_m": round(float(np.linalg.norm(np.diff(self.path, axis=0), axis=1).sum()), 3),
        }
        if len(estimated) >= self.config.mapping_min_ok:
            s, r, t = umeyama(np.array(estimated), np.array(truth), with_scale=True)
            residual = s * np.array(estimated) @ r.T + t - np.array(truth)
            rmse = float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))
            self.alignment = Alignment(s, r, t, rmse)
            self.mapping.update(scale=round(s, 5), rmse_m=round(rmse, 4))
        else:
            self.alignment = None
            log.warning("mapping pass: %d tracked frames (need %d): no map", len(estimated), self.config.mapping_min_ok)
        self.mapping["seconds"] = round(time.perf_counter() - started, 2)
        self.reset()
        return self.mapping

    # --- the closed loop's localizer ---------------------------------------------------------------------

    def _tick(self) -> float:
        self._time += self.dt
        return self._time

    def reset(self) -> None:
        """A new trial on the same map (the path and the alignment stay)."""
        self._index = 0
        self._t0 = self._time + 1.0  # ORB-SLAM3's clock: the trial's first frame comes 1 s after the last
        self._relocalise_until: float | None = None
        self._window_used = False
        self._map_lost = False
        self._states: dict[str, int] = {s.value: 0 for s in TrackState}

    def _mapping(self, on: bool) -> None:
        self.tracker.localization_mode(not on)

    def locate(self, rgb: np.ndarray, t: float) -> Pose2D | None:
        """The robot's world pose from one frame at :attr:`image_size`, or None (no map, or track lost).

        Args:
            rgb: (H, W, 3) uint8 frame of the camera at :attr:`camera`'s intrinsics.
            t: trial time, seconds (ORB-SLAM3's clock runs on from the mapping pass's).
        """
        if self.alignment is None or self._map_lost:
            self._states[TrackState.LOST.value] += 1
            return None
        self._time = self._t0 + t
        state, t_map_camera = self.tracker.track(rgb, self._time)
        self._states[state.value] += 1
        if state is TrackState.OK:
            if self._relocalise_until is not None:  # relocalised: stop mapping again
                self._mapping(False)
                self._relocalise_until = None
            self._window_used = False
        elif state is TrackState.NOT_INITIALISED:  # ORB-SLAM3 dropped the map: poses would be in another frame
            self._mapping(False)
            self._map_lost, self._relocalise_until = True, None
            log.warning("ORB-SLAM3 left the pre-built map at t = %.1f s: no pose for the rest of the trial", t)
        elif self.tracker.slam_lost:  # ORB-SLAM3's own LOST: while mapping its next frame would begin a new map,
            self._mapping(False)  # in localization mode it relocalises against the whole map on every frame
            self._relocalise_until = None
        elif self._relocalise_until is None and not self._window_used:
            self._mapping(True)  # a loss: ORB-SLAM3 relocalises against the whole map only while mapping
            self._relocalise_until, self._window_used = t + self.config.relocalise_s, True

        elif self._relocalise_until is not None and t >= self._relocalise_until:
            self._mapping(False)  # before ORB-SLAM3's own 3 s, after which it would begin a new map
            self._relocalise_until = None
        if state is not TrackState.OK or t_map_camera is None:
            return None  # a RECENTLY_LOST pose is ORB-SLAM3's motion model alone: not given to the planner
        return self.alignment.base_pose(t_map_camera, self.camera)

    def goal(self, pose: Pose2D, goal: tuple[float, float]) -> tuple[float, float]:
        """Where the local planner steers from ``pose``: the carrot on the global path."""
        if not len(self.path):
            return goal
        self._index, point = carrot(self.path, (pose.x, pose.y), self.config.lookahead_m, self._index)
        return float(point[0]), float(point[1])

    def stats(self) -> dict:
        """The trial's tracking counts per state and the mapping pass's figures."""
        return {"states": dict(self._states), "mapping": dict(self.mapping)}


class MapScan:
    """The planner's 64-bin scan from the known map: the occupancy in [0, H_max] ray-cast from the localizer's
    pose (``View.estimate``), all NaN without one (the planner stops)."""

    def __init__(self, bin_angles: np.ndarray, range_max: float = 5.0, range_min: float = 0.1) -> None:
        self.angles = np.asarray(bin_angles, dtype=np.float64)
        self.range_max, self.range_min = range_max, range_min

    def scan(self, view, h_max: float) -> tuple[PlannerScan, None]:
        p = view.estimate
        if p is None:
            ranges = np.full(len(self.angles), np.nan)
        else:
            ranges, _ = view.world.ray_cast((p.x, p.y), p.yaw + self.angles, (0.0, h_max))
            ranges = np.clip(np.where(np.isfinite(ranges), ranges, self.range_max), self.range_min, self.range_max)
        inc = float(self.angles[1] - self.angles[0])
        scan = PlannerScan(
            ranges=ranges.astype(np.float32),
            observed=np.isfinite(ranges),
            angle_min=float(self.angles[0]),
            angle_increment=inc,
            range_min=self.range_min,
            range_max=self.range_max,
        )
        return scan, None
