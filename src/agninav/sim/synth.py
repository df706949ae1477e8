"""Synthetic RGB-D datasets: procedural scenes rendered with MuJoCo from where a robot could stand.

``synthesize(SynthConfig(...))`` writes a dataset in the project's format (``docs/dataset.md``): RGB,
depth, traversability mask, segmentation, calibration, the scene description, and the split, assigned
per scene so that no scene is in two splits. Work is spread over worker processes, one scene at a time;
every frame is written atomically with its JSON last, so an interrupted run resumes where it stopped
(``resume``: only with the configuration it was started with).

Everything is a function of the seed: scene i uses seed (seed, i) and frame j of it (seed, i, j), so the
same configuration gives byte-identical frames whatever the number of workers.

With ``sequence_length`` T > 1 the frames of a scene are short drives instead of independent views: each
run of T frames follows one robot (:func:`drive`) at ``sequence_dt_s`` intervals, and every frame records its
true pose, the odometry's (integrated from noisy wheel or leg velocities) and the commanded velocity
(``extra["sequence"]``, ``docs/dataset.md``), for the multi-frame I2S that reads motion parallax.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import signal
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from agninav.atomic import remove_stale_temporaries
from agninav.config import CalibratedCamera, CameraMount, Embodiment, PinholeCamera
from agninav.data.format import DatasetWriter, Frame
from agninav.errors import ConfigError
from agninav.output import claim_output_dir, job_options
from agninav.sim.collision import CollisionWorld, Pose2D, integrate
from agninav.sim.generate import LAYOUTS, generate_scene
from agninav.sim.scene import Scene

MIN_CAMERA_HEIGHT_M = 0.1
MIN_CEILING_M = 2.4
"""The lowest ceiling the generator makes; cameras must sit below it."""
STAND_CLEARANCE_M = 0.25
"""Half-size of the square that must be free of obstacles around a sampled camera position."""
MAX_PITCH_DEG = 60.0
"""Largest mounting pitch, degrees: steeper cameras see mostly floor and their level canvas grows past its limit."""
MIN_VIEW_M = 0.8
"""Nearest obstacle allowed straight ahead of a sampled camera, so that frames do not show only a wall."""
DRIVE_SPEED_MPS = (0.15, 0.7)
"""Range of a drive's cruise speed: the built-in robots' v_max lie in it (DMR1 0.5, DMR5 0.7 m/s)."""
DRIVE_TURN_RADPS = 0.8
"""Turn rate of a drive that meets an obstacle ahead, and the scale of its yaw-rate wander."""
DRIVE_LOOKAHEAD_M = 0.6
"""A drive turns in place instead of moving on when the way ahead is clear for less than this."""


@dataclass(frozen=True)
class SynthConfig:
    """Options of ``agninav synth`` (all lengths in metres, angles in degrees)."""

    out: str
    """Dataset folder to create (or resume)."""
    scenes: int = 20
    """Number of scenes; each is split whole into train, val or test."""
    frames_per_scene: int = 10
    """Frames rendered per scene."""
    camera_heights: tuple[float, ...] = (0.42, 0.60, 0.90)
    """Camera heights above the floor, metres; frame j of scene i uses camera_heights[(i + j) % len], for
    balance."""
    seed: int = 0
    """Seed of the whole dataset: scenes, views, textures, lights, noise."""
    width: int = 168
    """Image width, pixels (the built-in models' 168 x 126)."""
    height: int = 126
    """Image height, pixels."""
    hfov_deg: float = 80.0
    """Horizontal field of view, degrees (10-150)."""
    pitch_deg: float = 0.0
    """The camera's mounting pitch, degrees, positive down (REP-103): a camera pitched down sees the floor nearer
    ahead."""
    pitch_std_deg: float = 0.0
    """Standard deviation of a random camera pitch about ``pitch_deg``, degrees (legged robots, the
    rectification path)."""
    roll_std_deg: float = 0.0
    """Standard deviation of a random camera roll, degrees."""
    layouts: tuple[str, ...] = tuple(sorted(LAYOUTS))
    """Scene layouts to draw from (:data:`agninav.sim.generate.LAYOUTS`; default: all)."""
    val_fraction: float = 0.1
    """Share of the scenes in the val split."""
    test_fraction: float = 0.1
    """Share of the scenes in the test split."""
    workers: int = field(default_factory=lambda: os.cpu_count() or 1)
    """Rendering processes (default: all cores)."""
    motion_blur: bool = False
    """Allow a random horizontal motion blur."""
    shadow_size: int = 1024
    """Shadow map size, pixels."""
    sequence_length: int = 1
    """Frames per drive: 1 = independent views; T > 1 = runs of T frames along one robot's path, with poses and
    odometry, for the multi-frame model (``frames_per_scene`` must be a multiple of T)."""
    sequence_dt_s: float = 0.2
    """Time between the frames of a drive, seconds."""
    odometry_noise: float = 0.03
    """Relative standard deviation of the odometry's speed and yaw-rate readings (per frame interval)."""

    def __post_init__(self) -> None:
        unknown = sorted(set(self.layouts) - set(LAYOUTS))
        if unknown or not self.layouts:
            raise ConfigError(f"layouts = {list(self.layouts)}: unknown {unknown}; choose from {sorted(LAYOUTS)}")
        for h in self.camera_heights:
            if not (MIN_CAMERA_HEIGHT_M <= h < MIN_CEILING_M):
                raise ConfigError(
                    f"camera height {h} m is impossible: it must lie in [{MIN_CAMERA_HEIGHT_M}, {MIN_CEILING_M}) m "
                    "(above the floor clearance, below the lowest ceiling)"
                )
        if not self.camera_heights:
            raise ConfigError("camera_heights: give at least one height")
        for name in ("scenes", "frames_per_scene", "width", "height", "workers", "sequence_length"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} = {getattr(self, name)}: must be >= 1")
        if not abs(self.pitch_deg) <= MAX_PITCH_DEG:
            raise ConfigError(f"pitch_deg = {self.pitch_deg}: must be within +-{MAX_PITCH_DEG} degrees")
        if not 10.0 <= self.hfov_deg <= 150.0:
            raise ConfigError(f"hfov_deg = {self.hfov_deg}: must be in [10, 150] degrees")
        if self.frames_per_scene % self.sequence_length:
            raise ConfigError(
                f"frames_per_scene = {self.frames_per_scene}: must be a multiple of sequence_length = "
                f"{self.sequence_length}"
            )
        if not (self.sequence_dt_s > 0 and self.odometry_noise >= 0):
            raise ConfigError(
                f"sequence_dt_s = {self.sequence_dt_s}, odometry_noise = {self.odometry_noise}: must be > 0 and >= 0"
            )
        if not (self.val_fraction >= 0 and self.test_fraction >= 0 and self.val_fraction + self.test_fraction < 1):
            raise ConfigError(f"val_fraction + test_fraction = {self.val_fraction + self.test_fraction}: must be < 1")

    @property
    def intrinsics(self) -> PinholeCamera:
        """Square pixels, centred principal point (what MuJoCo renders)."""
        return PinholeCamera.from_hfov(self.width, self.height, math.radians(self.hfov_deg))


@dataclass(frozen=True)
class SceneTask:
    """One scene's share of the work."""

    index: int
    scene_seed: int
    layout: str
    split: str
    frame_ids: tuple[str, ...]


def plan(config: SynthConfig) -> list[SceneTask]:
    """The scenes of the dataset, with their seeds, layouts, splits and frame ids (no rendering)."""
    tasks = []
    for i in range(config.scenes):
        rng = np.random.default_rng([config.seed, i])
        layout = str(rng.choice(config.layouts))
        u = rng.random()
        split = (
            "test" if u < config.test_fraction else "val" if u < config.test_fraction + config.val_fraction else "train"
        )
        scene_id = f"s{i:05d}-{layout}"
        frames = tuple(f"{scene_id}_f{j:03d}" for j in range(config.frames_per_scene))
        tasks.append(SceneTask(i, int(rng.integers(2**31)), layout, split, frames))
    return tasks


def sample_pose(scene: Scene, world: CollisionWorld, z_cam: float, rng: np.random.Generator) -> Pose2D:
    """A random pose inside the scene's walkable bounds where a robot of height z_cam could stand."""
    x0, y0, x1, y1 = scene.bounds
    probe = Embodiment(h_max=z_cam, l1=STAND_CLEARANCE_M, l2=STAND_CLEARANCE_M, half_width=STAND_CLEARANCE_M)
    for _ in range(500):
        pose = Pose2D(
            float(rng.uniform(x0 + 0.3, x1 - 0.3)),
            float(rng.uniform(y0 + 0.3, y1 - 0.3)),
            float(rng.uniform(-math.pi, math.pi)),
        )
        if world.collides(pose, probe):
            continue
        ahead, _ = world.ray_cast((pose.x, pose.y), np.array([pose.yaw]), (0.0, z_cam + 0.5))
        if ahead[0] >= MIN_VIEW_M:
            return pose
    raise ConfigError(f"scene {scene.scene_id}: found no free place to stand in 500 tries")


@dataclass(frozen=True)
class DriveStep:
    """One frame of a drive: the true pose, the odometry's pose (in the drive's odometry frame, which starts at
    the true start pose) and the velocity commanded until the next frame (m/s, rad/s)."""

    pose: Pose2D
    odometry: Pose2D
    v: float
    w: float


def drive(
    scene: Scene, world: CollisionWorld, z_cam: float, rng: np.random.Generator, steps: int, dt: float, noise: float
) -> list[DriveStep]:
    """A robot's path through ``scene``: ``steps`` poses ``dt`` seconds apart from a random free start.

    The robot cruises at a speed drawn from :data:`DRIVE_SPEED_MPS` with a wandering yaw rate, and turns in
    place (about a tenth of the frames: the standstill case the multi-frame network must answer like a single
    frame) where the way ahead is clear for less than :data:`DRIVE_LOOKAHEAD_M` or the next pose would collide.
    The odometry integrates the commanded (v, w) with relative Gaussian errors of ``noise``.
    """
    probe = Embodiment(h_max=z_cam, l1=STAND_CLEARANCE_M, l2=STAND_CLEARANCE_M, half_width=STAND_CLEARANCE_M)
    pose = sample_pose(scene, world, z_cam, rng)
    odometry = Pose2D(pose.x, pose.y, pose.yaw)
    cruise = float(rng.uniform(*DRIVE_SPEED_MPS))
    turn = float(rng.choice([-1.0, 1.0])) * DRIVE_TURN_RADPS
    wander = 0.0
    out = []
    for _ in range(steps):
        wander = 0.7 * wander + float(rng.normal(0.0, 0.3 * DRIVE_TURN_RADPS))
        v, w = cruise, wander
        ahead, _ = world.ray_cast((pose.x, pose.y), np.array([pose.yaw]), (0.0, z_cam + 0.5))
        if ahead[0] < DRIVE_LOOKAHEAD_M + STAND_CLEARANCE_M or world.collides(integrate(pose, v, w, dt), probe):
            v, w = 0.0, turn
            if world.collides(integrate(pose, v, w, dt), probe):
                w = 0.0
        out.append(DriveStep(pose, odometry, v, w))
        pose = integrate(pose, v, w, dt)
        v_read, w_read = (v * (1.0 + float(rng.normal(0.0, noise))), w * (1.0 + float(rng.normal(0.0, noise))))
        odometry = integrate(odometry, v_read, w_read, dt)
    return out


_RENDERER = None  # one per worker process


def _init_pool_worker(width: int, height: int, shadow_size: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group: the parent alone answers it
    _init_worker(width, height, shadow_size)


def _init_worker(width: int, height: int, shadow_size: int) -> None:
    global _RENDERER
    from agninav.sim.render import SceneRenderer

    _RENDERER = SceneRenderer(width, height, shadow_size=shadow_size)


def render_scene(config: SynthConfig, task: SceneTask) -> int:
    """Render and write the frames of one scene that are not on disk yet; returns how many it wrote."""
    writer = DatasetWriter(config.out)
    todo = [(j, fid) for j, fid in enumerate(task.frame_ids) if not writer.has_frame(fid)]
    if not todo:
        return 0
    scene_id = task.frame_ids[0].rsplit("_f", 1)[0]
    scene = generate_scene(task.scene_seed, task.layout, scene_id=scene_id, motion_blur=config.motion_blur)
    if not writer.has_scene(scene_id):
        writer.write_scene(scene_id, scene.to_json())
    world = CollisionWorld(scene)
    _RENDERER.set_scene(scene)
    t_len = config.sequence_length
    drives: dict[int, list[DriveStep]] = {}
    for j, fid in todo:
        rng = np.random.default_rng([config.seed, task.index, j])
        s, k = divmod(j, t_len)
        z_cam = config.camera_heights[(task.index + s) % len(config.camera_heights)]
        extra = {"layout": task.layout, "scene_seed": task.scene_seed}
        if t_len == 1:
            pose = sample_pose(scene, world, z_cam, rng)
        else:
            if s not in drives:  # the whole drive, also when only its last frames are missing (resume)
                drive_rng = np.random.default_rng([config.seed, task.index, s, t_len])
                drives[s] = drive(scene, world, z_cam, drive_rng, t_len, config.sequence_dt_s, config.odometry_noise)
            step = drives[s][k]
            pose = step.pose
            extra["sequence"] = {
                "id": f"{scene_id}_q{s:03d}",
                "index": k,
                "time_s": round(k * config.sequence_dt_s, 9),
                "odometry": [step.odometry.x, step.odometry.y, step.odometry.yaw],
                "velocity": [step.v, step.w],
            }
        mount = CameraMount(
            z_cam=z_cam,
            pitch=math.radians(
                config.pitch_deg + (float(rng.normal(0.0, config.pitch_std_deg)) if config.pitch_std_deg else 0.0)
            ),
            roll=math.radians(float(rng.normal(0.0, config.roll_std_deg))) if config.roll_std_deg else 0.0,
        )
        camera = CalibratedCamera(config.intrinsics, mount)
        view = _RENDERER.render(camera, pose, rng)
        writer.write(
            Frame(
                frame_id=fid,
                rgb=view.rgb,
                depth=view.depth,
                ground_mask=view.ground_mask,
                camera=camera,
                scene_id=scene_id,
                split=task.split,
                source="agninav.sim (MuJoCo)",
                segment=view.segment,
                extra={"pose": [pose.x, pose.y, pose.yaw], **extra},
            )
        )
    return len(todo)


def _work(args: tuple[SynthConfig, SceneTask]) -> int:
    return render_scene(*args)


def synthesize(
    config: SynthConfig, *, resume: bool = False, overwrite: bool = False, progress: bool = True
) -> dict[str, int]:
    """Generate the dataset of ``config`` into a new folder, or finish an interrupted one (``resume``: its
    job record must hold this configuration; :mod:`agninav.output`); returns counts of frames written and
    skipped (already there)."""
    job = job_options(config, drop=("workers",))
    claim_output_dir(config.out, "synth", job, resume=resume, overwrite=overwrite)
    writer = DatasetWriter(config.out, name=Path(config.out).name, description=f"agninav synth, seed {config.seed}")
    remove_stale_temporaries(config.out)  # before any worker starts writing
    tasks = plan(config)
    pending = [t for t in tasks if not all(writer.has_frame(f) for f in t.frame_ids)]
    total = sum(len(t.frame_ids) for t in tasks)
    done_before = total - sum(sum(not writer.has_frame(f) for f in t.frame_ids) for t in pending)
    bar = tqdm(total=total, initial=done_before, desc="synth", unit="frame", disable=not progress)
    written = 0
    for n in _run(config, pending):
        written += n
        bar.update(n)
    bar.close()
    return {"frames": total, "written": written, "skipped": done_before}


def _run(config: SynthConfig, tasks: list[SceneTask]) -> Iterator[int]:
    if not tasks:
        return
    workers = min(config.workers, len(tasks))
    init = (config.width, config.height, config.shadow_size)
    if workers == 1:
        _init_worker(*init)
        try:
            for task in tasks:
                yield render_scene(config, task)
        finally:
            _RENDERER.close()
        return
    # spawn, not fork: each worker owns its GL context from a clean process.
    with mp.get_context("spawn").Pool(workers, initializer=_init_pool_worker, initargs=init) as pool:
        yield from pool.imap_unordered(_work, [(config, t) for t in tasks])
