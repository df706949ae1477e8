"""One closed-loop trial: a robot drives a held-out route on what its camera sees (paper VI-A).

Per control step (10 Hz): the camera is placed from the robot pose, its mounting and, for legged
robots, the gait (:mod:`agninav.evaluate.motion`); MuJoCo renders the image; the method's scan source
(:mod:`agninav.evaluate.sensing`) gives the 64-bin planner scan; the planner turns scan, goal, velocity,
c_e and limits into (v, w); the base follows within its limits; the footprint is checked against the 2.5D
collision world with the robot's true H_max (in sub-steps of at most 2 cm, so that no table leg is
jumped over).

Outcomes (DESIGN.md section 5): ``success`` (footprint centre within 0.3 m of the goal), ``collision``,
``timeout`` (500 steps) or ``stuck`` (commanded speed below 0.02 m/s for 15 s); the last two are "other".
A method with its own localizer (``localizer``: ORB-SLAM3 on a pre-built map, :mod:`agninav.baselines.orbslam_nav`)
drives on the pose it estimates, not the true one: without a pose the planner gets an all-NaN scan (and
stops), and a localizer without a pose for ``TrialConfig.lost_s`` ends the trial as ``lost``, a third kind of
"other" (the paper's unrecoverable tracking loss).

Faults (:class:`FaultConfig`) drop frames, blur them, change their exposure and make the IMU worse. A
watchdog gives the planner an all-NaN scan (which stops it) when the newest scan is older than 0.3 s;
until then the planner reuses the newest scan, as a ROS planner does with the latest message.
"""

from __future__ import annotations

import math
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import cv2
import numpy as np

from agninav.config import CalibratedCamera, Embodiment, RobotProfile
from agninav.data.format import Frame
from agninav.data.stats import column_hazards, level_frame
from agninav.evaluate.motion import ImuModel, camera_mount, gait_of, limit_command
from agninav.evaluate.routes import Route
from agninav.evaluate.sensing import View
from agninav.labels import LabelParams, column_min
from agninav.perception.evaluate import HAZARDS, PerceptionReport
from agninav.planner.local import LocalPlanner
from agninav.scan import PLANNER_BINS
from agninav.sim.collision import CollisionWorld, Pose2D, integrate
from agninav.sim.render import SceneRenderer
from agninav.sim.scene import Scene

OUTCOMES = ("success", "collision", "timeout", "stuck", "lost")
OTHER_OUTCOMES = ("timeout", "stuck", "lost")
"""The outcomes tallied as "other" (O of S / C / O)."""
ERROR_BIN_M = 0.01
"""Scan errors are kept as a histogram of 1 cm bins (0-5 m) to merge trials exactly to the centimetre."""
STOPPED_NEAR_M = 0.3
"""A robot that stopped (stuck or timed out) with an obstacle this near its footprint stopped at it, metres."""
_SUBSTEP_M = 0.02


@dataclass(frozen=True)
class FaultConfig:
    """Injected sensor faults (``--faults``)."""

    drop_rate: float = 0.10
    """Probability that a camera frame never arrives."""
    imu_noise: float = math.radians(1.0)
    imu_bias: float = math.radians(2.0)
    blur_rate: float = 0.3
    """Probability of a horizontal motion blur of up to ``blur_px`` pixels on a frame."""
    blur_px: int = 7
    exposure: float = 0.35
    """Exposure gain drawn per frame in [1 - exposure, 1 + exposure]."""


@dataclass(frozen=True)
class TrialConfig:
    """Options of a trial."""

    dt: float = 0.1
    max_steps: int = 500
    stuck_s: float = 15.0
    stuck_speed: float = 0.02
    success_radius: float = 0.3
    watchdog_s: float = 0.3
    """A scan older than this is stale: the planner gets an all-NaN scan and stops."""
    image_size: tuple[int, int] = (168, 126)
    """Rendered image (width, height); the profile's intrinsics are scaled to it (the network's input)."""
    faults: FaultConfig | None = None
    imu: ImuModel = field(default_factory=ImuModel)
    odometry_noise: float = 0.03
    """Relative std of the wheel or leg odometry's (v, w) readings per step (what a multi-frame I2S reads)."""
    lost_s: float = 5.0
    """A method with its own localizer that has had no pose for this long has lost its track for good: the
    trial ends as ``lost``, seconds (ORB-SLAM3's own grace period, 3 s with a predicted pose, comes first)."""


@dataclass
class StepRecord:
    """What happened at one control step (for recordings)."""

    t: float
    pose: Pose2D
    rgb: np.ndarray | None
    """The image the robot received, None when the frame was dropped."""
    scan: np.ndarray
    """(64,) the planner's input scan, metres (NaN when stale)."""
    scan_angles: np.ndarray
    command: tuple[float, float]


@dataclass
class TrialResult:
    """Outcome and measurements of one trial; plain data (JSON lines in the benchmark's results file)."""

    robot: str
    method: str
    index: int
    outcome: str
    steps: int
    path: list[tuple[float, float, float]]
    """(x, y, yaw) per step, world frame."""
    start: tuple[float, float, float]
    goal: tuple[float, float]
    collision_with: str = ""
    """Name of the obstacle hit."""
    stopped_near: str = ""
    """Stuck or timed out: the name of the nearest obstacle within :data:`STOPPED_NEAR_M` of the footprint
    at the end (reaching into the robot's true [0, H_max]); empty when none was that near."""
    stale_steps: int = 0
    """Steps on which the watchdog stopped the robot."""
    latency_ms: dict[str, list[float]] = field(default_factory=dict)
    """Per stage (render, perception, planner, collision): one figure per step, ms."""
    perception: dict = field(default_factory=dict)
    """Scan errors on the frames of the trial: ``error_hist`` (1 cm bins), ``fn`` {class: [missed, n]},
    ``fp`` [false, n]; empty for methods without a perception network."""
    localization: dict = field(default_factory=dict)
    """A method with its own localizer: ``frames`` (frames it was given), ``located`` (those it gave a pose
    for), ``error_m`` [median, p95, max] of its position error, ``yaw_error_deg`` [median, p95], and what the
    localizer adds (:meth:`Localizer.stats`); empty for the other methods."""


class Localizer(Protocol):
    """A method's own pose source (``run_trial(localizer=...)``): it tracks its own frames, rendered at its
    ``image_size`` by its ``renderer`` from the true camera pose, and the planner is given its pose."""

    image_size: tuple[int, int]
    renderer: SceneRenderer

    def reset(self) -> None:
        """A new trial."""

    def locate(self, rgb: np.ndarray, t: float) -> Pose2D | None:
        """The robot's world pose from the frame taken at trial time ``t`` (seconds), None without one."""

    def goal(self, pose: Pose2D, goal: tuple[float, float]) -> tuple[float, float]:
        """Where the planner steers from the estimated ``pose`` toward the route's ``goal`` (world, metres)."""

    def stats(self) -> dict:
        """Figures of the trial for :attr:`TrialResult.localization`."""


def trial_camera(profile: RobotProfile, config: TrialConfig) -> CalibratedCamera:
    """The profile's camera at the rendered size."""
    return CalibratedCamera(profile.camera.intrinsics.resized(*config.image_size), profile.camera.mount)


def _seed_of(*names: str) -> list[int]:
    return [zlib.crc32(n.encode()) for n in names]


def _draw_faults(faults: FaultConfig, rng: np.random.Generator) -> tuple[float, int]:
    """(exposure gain, blur length in pixels, 0 for none) of one frame."""
    gain = float(rng.uniform(1 - faults.exposure, 1 + faults.exposure))
    k = int(rng.integers(2, faults.blur_px + 1)) if rng.random() < faults.blur_rate else 0
    return gain, k


def _apply_faults(rgb: np.ndarray, gain: float, blur_px: int) -> np.ndarray:
    image = rgb.astype(np.float32) * gain
    if blur_px:
        image = cv2.filter2D(image, -1, np.full((1, blur_px), 1.0 / blur_px, np.float32))
    return np.clip(image, 0, 255).astype(np.uint8)


def _hit(world: CollisionWorld, a: Pose2D, v: float, w: float, dt: float, embodiment: Embodiment) -> list[int]:
    substeps = max(1, math.ceil(abs(v) * dt / _SUBSTEP_M), math.ceil(abs(w) * dt / 0.05))
    pose = a
    for _ in range(substeps):
        pose = integrate(pose, v, w, dt / substeps)
        if hits := world.colliding(pose, embodiment):
            return hits
    return []


def run_trial(
    profile: RobotProfile,
    route: Route,
    scene: Scene,
    renderer: SceneRenderer,
    source,
    planner: LocalPlanner,
    *,
    method: str,
    config: TrialConfig = TrialConfig(),
    given: Embodiment | None = None,
    seed: int = 0,
    on_step: Callable[[StepRecord], None] | None = None,
    localizer: Localizer | None = None,
) -> TrialResult:
    """Drive ``route`` once.

    Args:
        profile: the robot (true c_e, limits, camera, platform).
        route: start and goal in ``scene``.
        renderer: a renderer of ``config.image_size``; its scene is set here.
        source: the method's scan source (:mod:`agninav.evaluate.sensing`).
        planner: a deployable planner, reset here.
        method: the method's name (recorded).
        given: the c_e given to perception and planner (default the true one; the mismatch control differs).
        seed: noise seed; the same for every method, so all methods see the same gait, IMU and faults.
        on_step: called with every step's record (e.g. to write a bag).
        localizer: the method's own pose source (module docstring): each arrived frame is rendered for it
            too, at its size, with its own noise stream (the trial's draws stay as for every other method) and
            the frame's faults (blur scaled to its width); the planner's scan source finds its pose in
            ``View.estimate``, and the planner steers to ``localizer.goal`` from that pose.
    """
    world = CollisionWorld(scene)
    if renderer.scene is not scene:
        renderer.set_scene(scene)
    true_c, given = profile.embodiment, given or profile.embodiment
    nominal = trial_camera(profile, config)
    gait, imu, faults = gait_of(profile), config.imu, config.faults
    rng = np.random.default_rng([seed, route.scene_index, *_seed_of(profile.name)])
    imu_noise = faults.imu_noise if faults else imu.noise
    imu_bias = rng.uniform(-1, 1, 2) * (faults.imu_bias if faults else imu.bias)
    phase = float(rng.uniform(0, 2 * math.pi))
    k = profile.kinematics
    limits = (k.v_max, k.w_max, k.a_max, k.alpha_max)
    footprint = (given.l1, given.l2, given.half_width)
    planner.reset()
    if hasattr(source, "reset"):
        source.reset()
    if localizer is not None:
        localizer.reset()
        if localizer.renderer.scene is not scene:
            localizer.renderer.set_scene(scene)
        # Its frames have their own noise stream: the trial's draws, and so every other method's trials, stay.
        localizer_rng = np.random.default_rng([seed, route.scene_index, *_seed_of(profile.name), 2])
        localizer_camera = CalibratedCamera(profile.camera.intrinsics.resized(*localizer.image_size), nominal.mount)
        blur_scale = localizer.image_size[0] / nominal.intrinsics.width
    estimate, located_t, located, tracked_frames, locate_ms = None, 0.0, [], 0, 0.0
    # The odometry has its own noise stream: the other draws, and so every method's trials, stay as they were.
    odometry_rng = np.random.default_rng([seed, route.scene_index, *_seed_of(profile.name), 1])
    pose, velocity = route.start, (0.0, 0.0)
    odometry = Pose2D(0.0, 0.0, 0.0)
    latency = {stage: [] for stage in ("render", "perception", "planner", "collision")}
    report = PerceptionReport((given.h_max,), (given.h_max, given.h_max))
    params = LabelParams()
    hazards = [p.hazard for p in scene.primitives]
    last_scan, last_scan_t, stale, still = None, -math.inf, 0, 0
    path, outcome, hit_name = [(pose.x, pose.y, pose.yaw)], "timeout", ""
    step = 0
    for step in range(1, config.max_steps + 1):
        t = (step - 1) * config.dt
        pitch, roll, dz = gait.offsets(t, phase) if gait else (0.0, 0.0, 0.0)
        camera = CalibratedCamera(nominal.intrinsics, camera_mount(nominal.mount, pitch, roll, dz))
        started = time.perf_counter()
        frame = renderer.render(camera, pose, rng)
        latency["render"].append(1000 * (time.perf_counter() - started))
        arrived = not (faults and rng.random() < faults.drop_rate)
        rgb = None
        if arrived:
            drawn = _draw_faults(faults, rng) if faults else None
            rgb = _apply_faults(frame.rgb, *drawn) if drawn else frame.rgb
            if hasattr(planner, "see"):  # an image-to-velocity policy (agninav.baselines.e2e) reads the camera
                planner.see(rgb)
            attitude = (
                camera.mount.pitch + imu_bias[0] + rng.normal(0, imu_noise),
                camera.mount.roll + imu_bias[1] + rng.normal(0, imu_noise),
            )
            if localizer is not None:
                started = time.perf_counter()
                tracked_camera = CalibratedCamera(localizer_camera.intrinsics, camera.mount)
                tracked = localizer.renderer.render(tracked_camera, pose, localizer_rng).rgb
                if drawn:
                    tracked = _apply_faults(tracked, drawn[0], round(drawn[1] * blur_scale))
                latency["render"][-1] += 1000 * (time.perf_counter() - started)
                started = time.perf_counter()
                estimate = localizer.locate(tracked, t)
                locate_ms = 1000 * (time.perf_counter() - started)
                tracked_frames += 1
                if estimate is not None:
                    located_t = t
                    located.append(
                        (math.hypot(estimate.x - pose.x, estimate.y - pose.y), abs(_wrap(estimate.yaw - pose.yaw)))
                    )
            view = View(rgb, frame.depth, frame.ground_mask, camera, nominal, attitude, pose, world, odometry, estimate)
            started = time.perf_counter()
            scan, pred = source.scan(view, given.h_max)
            latency["perception"].append(1000 * (time.perf_counter() - started) + locate_ms)
            last_scan, last_scan_t = scan, t
            if pred is not None:
                seen = Frame("trial", frame.rgb, frame.depth, frame.ground_mask, camera, segment=frame.segment)
                level = level_frame(seen)
                labels = column_min(frame.depth, frame.ground_mask, camera, given.h_max)
                classes = column_hazards(*level, hazards, given.h_max, params)
                report.add(pred, labels, classes, source.predictor.tau)
        fresh = last_scan is not None and t - last_scan_t <= config.watchdog_s + 1e-9
        scan_in = last_scan.ranges if fresh else np.full(PLANNER_BINS, np.nan, np.float32)
        stale += not fresh
        believed, goal = pose, route.goal
        if localizer is not None:  # the planner knows only the localizer's pose
            if estimate is None:
                scan_in = np.full(PLANNER_BINS, np.nan, np.float32)
            else:
                believed = estimate
                goal = localizer.goal(estimate, route.goal)
        goal_x, goal_y = goal[0] - believed.x, goal[1] - believed.y
        c, s = math.cos(believed.yaw), math.sin(believed.yaw)
        goal_base = np.array([c * goal_x + s * goal_y, -s * goal_x + c * goal_y])
        started = time.perf_counter()
        command = planner.act(scan_in, goal_base, velocity, footprint, limits)
        latency["planner"].append(1000 * (time.perf_counter() - started))
        if on_step is not None:
            angles = last_scan.angles if last_scan is not None else np.zeros(PLANNER_BINS)
            on_step(StepRecord(t, pose, rgb, np.asarray(scan_in), angles, command))
        v, w = limit_command(command, velocity, k, config.dt)
        started = time.perf_counter()
        hits = _hit(world, pose, v, w, config.dt, true_c)
        latency["collision"].append(1000 * (time.perf_counter() - started))
        pose, velocity = integrate(pose, v, w, config.dt), (v, w)
        noise = odometry_rng.normal(0.0, config.odometry_noise, 2)
        odometry = integrate(odometry, v * (1 + noise[0]), w * (1 + noise[1]), config.dt)
        path.append((pose.x, pose.y, pose.yaw))
        if hits:
            outcome, hit_name = "collision", world.names[hits[0]]
            break
        if math.hypot(route.goal[0] - pose.x, route.goal[1] - pose.y) <= config.success_radius:
            outcome = "success"
            break
        if localizer is not None and estimate is None and t - located_t >= config.lost_s - 1e-9:
            outcome = "lost"
            break
        still = still + 1 if abs(command[0]) < config.stuck_speed else 0
        if still * config.dt >= config.stuck_s:
            outcome = "stuck"
            break
    return TrialResult(
        robot=profile.name,
        method=method,
        index=route.scene_index,
        outcome=outcome,
        steps=step,
        path=[tuple(round(v, 4) for v in p) for p in path],
        start=(route.start.x, route.start.y, route.start.yaw),
        goal=route.goal,
        collision_with=hit_name,
        stopped_near=stopped_at(world, pose, true_c) if outcome in OTHER_OUTCOMES else "",
        stale_steps=stale,
        latency_ms={k: [round(v, 3) for v in vals] for k, vals in latency.items()},
        perception=_perception_counts(report) if report.errors else {},
        localization={} if localizer is None else _localization_summary(localizer, tracked_frames, located),
    )


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _localization_summary(localizer: Localizer, frames: int, located: list) -> dict:
    out = {"frames": frames, "located": len(located)}
    if located:
        e = np.asarray(located)
        out["error_m"] = [round(float(v), 4) for v in (np.median(e[:, 0]), np.percentile(e[:, 0], 95), e[:, 0].max())]
        out["yaw_error_deg"] = [
            round(math.degrees(float(v)), 2) for v in (np.median(e[:, 1]), np.percentile(e[:, 1], 95))
        ]
    return {**out, **localizer.stats()}


def stopped_at(world: CollisionWorld, pose: Pose2D, embodiment: Embodiment) -> str:
    """Name of the obstacle reaching into [0, H_max] nearest to a stopped robot's footprint, if it lies within
    :data:`STOPPED_NEAR_M`; empty otherwise (the robot stopped on open floor)."""
    near, _ = world.nearest(pose, embodiment, STOPPED_NEAR_M)
    return world.names[near] if near >= 0 else ""


def _perception_counts(report: PerceptionReport) -> dict:
    errors = np.concatenate([np.asarray(v, np.float64) for v in report.errors.values()])
    bins = round(5.0 / ERROR_BIN_M) + 1
    hist = np.bincount(np.minimum(np.round(errors / ERROR_BIN_M).astype(int), bins - 1), minlength=bins)
    fn = {c: [sum(report.fn[(h, c)][i] for h in report.heights) for i in (0, 1)] for c in HAZARDS}
    fp = [sum(report.fp[h][i] for h in report.heights) for i in (0, 1)]
    return {"error_hist": hist.tolist(), "fn": fn, "fp": fp}
