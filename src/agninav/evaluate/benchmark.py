"""``agninav benchmark``: closed-loop trials of every (robot, method, route), the paper's tables and pictures.

Every method drives the same routes (:mod:`agninav.evaluate.routes`) with the same noise seeds; only the
scan source, the planner or the c_e given to them differ (:data:`METHODS`). Trials run in worker
processes (each with its own MuJoCo GL context and models), or on Ray (``backend="ray"``). Each finished
trial is appended to ``results.jsonl`` at once, so an interrupted benchmark resumes where it stopped
(``resume=True``); the tables are then computed from that file:

- ``tables.md``: success / collision / other per robot and method with 95 % bootstrap percentile
  intervals (B = 10,000); the perception errors on the frames seen in the trials; per-stage latency;
- ``summary.json``: the same figures for machines;
- ``gallery_<robot>.png``: top-down trajectories per route, footprint outlines, S and E, collisions.
"""

from __future__ import annotations

import json
import logging
import math
import os
import signal
import zlib
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

from tqdm import tqdm

from agninav.atomic import atomic_write_bytes
from agninav.config import BUILTIN_ROBOTS, Embodiment, RobotProfile, load_robot
from agninav.errors import ConfigError
from agninav.evaluate.closed_loop import (
    FaultConfig,
    TrialConfig,
    TrialResult,
    run_trial,
    trial_camera,
)
from agninav.evaluate.methods import DEFAULT_METHODS, METHODS, QUICK_METHODS, check_method_extras  # noqa: F401
from agninav.evaluate.motion import gait_of
from agninav.evaluate.report import object_class, write_reports  # noqa: F401
from agninav.evaluate.routes import Route, held_out_scene, trial_routes
from agninav.output import claim_output_dir, job_options

if TYPE_CHECKING:
    from agninav.planner.env import EnvConfig

log = logging.getLogger(__name__)


LIDAR_HEIGHT_M = 0.30


@dataclass(frozen=True)
class BenchmarkConfig:
    """Options of ``agninav benchmark``."""

    out: str
    """Output folder: ``results.jsonl`` (one line per trial), tables, galleries, the job record."""
    robots: tuple[str, ...] = BUILTIN_ROBOTS
    """Built-in robot names or profile YAML paths (default: all five)."""
    methods: tuple[str, ...] = DEFAULT_METHODS
    """Methods (:data:`agninav.evaluate.methods.METHODS`, docs/benchmark.md)."""
    trials: int = 0
    """Routes per robot; 0: the paper's counts (40 for wheeled robots, 20 for legged ones)."""
    seed: int = 0
    """Route and noise seed; the held-out scenes of seed S are the same for every method."""
    workers: int = 2
    """Trials run at once (processes, or Ray tasks)."""
    backend: str = "process"
    """Where trials run: process (a local pool) or ray (a Ray cluster, or a local Ray instance)."""
    faults: bool = False
    """Inject frame drops, motion blur, exposure changes and IMU faults."""
    quick: bool = False
    """One short trial (150 steps) per robot and method: checks the whole pipeline in a few minutes."""
    models: dict[str, str] = field(default_factory=dict)
    """Perception model per method name (run folder, model directory, .onnx or a built-in name)."""
    policy: str = ""
    """DRL-DCLP policy zip; default: the built-in one for the camera's field of view."""
    runtime: str = "onnxruntime"
    """Perception runtime: onnxruntime (each model exported once into ``out``/onnx/; ~1.7x faster on one core,
    the same outputs) or pytorch."""
    resume: bool = False
    """Continue the run in ``out``: its job record must hold this configuration (:mod:`agninav.output`)."""
    overwrite: bool = False
    """Replace whatever ``out`` holds."""

    def __post_init__(self) -> None:
        unknown = [m for m in self.methods if m not in METHODS]
        if unknown:
            raise ConfigError(f"methods {unknown}: unknown; choose from {sorted(METHODS)}")
        for method in self.methods:
            if not METHODS[method].model and method not in self.models:
                raise ConfigError(
                    f"method {method} needs its model: --model {method}=RUN ({METHODS[method].about}; train it "
                    "with `agninav train`, docs/benchmark.md)"
                )
        if self.runtime not in ("onnxruntime", "pytorch"):
            raise ConfigError(f"runtime = {self.runtime!r}: must be onnxruntime or pytorch")
        if self.backend not in ("process", "ray"):
            raise ConfigError(f"backend = {self.backend!r}: must be process or ray")
        if self.trials < 0 or self.workers < 1:
            raise ConfigError(f"trials = {self.trials}, workers = {self.workers}: must be >= 0 and >= 1")

    def trial_config(self) -> TrialConfig:
        return TrialConfig(max_steps=150 if self.quick else 500, faults=FaultConfig() if self.faults else None)

    def trials_for(self, profile: RobotProfile) -> int:
        if self.quick:
            return 1
        return self.trials or (20 if gait_of(profile) else 40)

    def model_for(self, method: str) -> str:
        return self.models.get(method) or METHODS[method].model


@dataclass(frozen=True)
class WorkItem:
    robot: str
    method: str
    route: Route


# ---------------------------------------------------------------------------------------------------------
# Workers: one renderer and one copy of each model per process, kept across trials.

_CACHE: dict = {}


def _predictor(path: str, rule: str):
    from agninav.perception.predict import I2SPredictor

    key = ("predictor", path, rule)
    if key not in _CACHE:
        _CACHE[key] = I2SPredictor.load(_model_location(path), rule=rule, threads=1)
    return _CACHE[key]


def _planner(kind: str, policy: str, config: EnvConfig, subgoal: bool):
    key = ("planner", kind, policy, config, subgoal)
    if key not in _CACHE:
        from agninav.planner.subgoal import SubgoalConfig

        subgoals = SubgoalConfig() if subgoal else None
        if kind == "dwa":
            from agninav.planner.dwa import DWALocalPlanner

            _CACHE[key] = DWALocalPlanner(config, subgoal=subgoals)
        else:
            from agninav.planner.dclp import DclpPlanner, default_policy_path, default_shield

            deployed = default_shield(config.fov_deg)
            shields = {
                "dclp": deployed,
                "dclp-no-backup": replace(deployed, backup=False, seen_only="never"),
                "dclp-blind-backup": replace(deployed, backup=True, seen_only="never"),
                "dclp-unshielded": None,
            }
            if kind not in shields:
                raise ConfigError(f"planner = {kind!r}: unknown; choose from {sorted([*shields, 'dwa'])}")
            shield = shields[kind]
            path = policy or default_policy_path(config.fov_deg)
            _CACHE[key] = DclpPlanner.load(path, config, shield, subgoals)
    return _CACHE[key]


def trial_renderer(size: tuple[int, int]):
    """The renderer of this process's trials at ``size`` (width, height), made once and kept."""
    from agninav.sim.render import SceneRenderer

    if _CACHE.get("renderer_size") != size:
        if "renderer" in _CACHE:
            _CACHE["renderer"].close()
        _CACHE["renderer"], _CACHE["renderer_size"] = SceneRenderer(*size, shadow_size=1024), size
    return _CACHE["renderer"]


def _tracking_renderer(size: tuple[int, int]):
    """A second renderer, for a localizer's frames (ORB-SLAM3 at its resolution), kept beside the trial's."""
    from agninav.sim.render import SceneRenderer

    if _CACHE.get("tracking_renderer_size") != size:
        if "tracking_renderer" in _CACHE:
            _CACHE["tracking_renderer"].close()
        _CACHE["tracking_renderer"] = SceneRenderer(*size, shadow_size=1024)
        _CACHE["tracking_renderer_size"] = size
    return _CACHE["tracking_renderer"]


def _scene(index: int, seed: int):
    if _CACHE.get("scene_key") != (index, seed):
        _CACHE["scene"], _CACHE["scene_key"] = held_out_scene(index, seed), (index, seed)
    return _CACHE["scene"]


def camera_fov_deg(profile: RobotProfile) -> float:
    """The camera's horizontal field of view, whole degrees (the planner's scan span)."""
    return float(round(math.degrees(profile.camera.intrinsics.hfov)))


def planner_config(profile: RobotProfile, trial: TrialConfig, lidar: bool = False) -> EnvConfig:
    """The deployed planner's :class:`~agninav.planner.env.EnvConfig` for a robot: its camera's field of view,
    the scan memory's see-through rule and the camera's floor blind range (none for the planar LiDAR, which
    sees everything at its height), and the deployed memory (:data:`DEPLOYED_MEMORY`)."""
    from agninav.planner.env import SEE_THROUGH_M, EnvConfig
    from agninav.scan import floor_blind_range

    blind = 0.0 if lidar else min(floor_blind_range(trial_camera(profile, trial)), EnvConfig.range_max)
    return EnvConfig(
        fov_deg=camera_fov_deg(profile), memory_see_through_m=SEE_THROUGH_M, view_blind_m=blind, **DEPLOYED_MEMORY
    )


DEPLOYED_MEMORY = {"memory_steps": 100, "memory_keyframe_deg": 10.0}
"""The deployed planner's scan memory: 100 keyframes, a turn of 10 deg making a new one (the training world's:
50 and 5 deg). A stalled robot turns in place (its recoveries), and every 5 deg turned pushed an old keyframe
out: a wide robot that had turned 250 deg beside a low box forgot it, then swung a corner into it. Measured
with perfect depth on seed 0, on the same 136 and 71 trials: 1 collision against 5, 0 against 3, the
successes within one (docs/results/closed-loop-2026-12-22-ceiling.md)."""


def mismatched(profile: RobotProfile, kind: str) -> Embodiment:
    """The wrong c_e of the mismatch control: a tall robot is told DMR1's H_max 0.42 m and a short one DMR5's
    0.95 m; a robot is told DMR1's footprint (DMR3's, the widest, if it is DMR1-sized)."""
    e = profile.embodiment
    if kind == "h_max":
        source = load_robot("dmr1" if e.h_max > 0.6 else "dmr5").embodiment
        return replace(e, h_max=source.h_max)
    small = load_robot("dmr1").embodiment
    same = (e.l1, e.l2, e.half_width) == (small.l1, small.l2, small.half_width)
    source = load_robot("dmr3").embodiment if same else small
    return replace(e, l1=source.l1, l2=source.l2, half_width=source.half_width)


def method_planner(method: str, profile: RobotProfile, config: BenchmarkConfig, trial: TrialConfig):
    """The planner ``method`` drives ``profile`` with (cached in this process, reset by each trial)."""
    spec = METHODS[method]
    if spec.planner == "e2e":
        from agninav.baselines.e2e import E2EPlanner, load_e2e

        key = ("e2e", config.model_for(method))
        if key not in _CACHE:
            _CACHE[key] = E2EPlanner(load_e2e(config.model_for(method)))
        return _CACHE[key]
    env = planner_config(profile, trial, lidar=spec.scan in ("lidar", "orbslam"))  # a map has no blind range
    return _planner(spec.planner, config.policy, env, spec.subgoal)


def run_item(item: WorkItem, config: BenchmarkConfig, trial: TrialConfig | None = None) -> TrialResult:
    """Run one trial in this process (models and renderer cached between calls); ``trial`` overrides the
    benchmark's trial options."""
    import torch

    from agninav.evaluate.sensing import CameraOnly, GroundTruthColumnMin, NetworkScan, PlanarLidar
    from agninav.planner.env import EnvConfig

    torch.set_num_threads(1)
    profile = load_robot(item.robot)
    spec = METHODS[item.method]
    trial = trial or config.trial_config()
    fov = camera_fov_deg(profile)
    if spec.scan == "network":
        predictor = _predictor(config.model_for(item.method), spec.rule)
        source = NetworkScan(predictor, rectify=profile.rectify_with_imu, odometry=spec.odometry)
    elif spec.scan == "gt":
        source = GroundTruthColumnMin()
    elif spec.scan == "orbslam":
        return _run_orbslam(item, config, trial, profile)
    elif spec.scan == "camera":
        source = CameraOnly(EnvConfig(fov_deg=fov).bin_angles())
    else:
        source = PlanarLidar(EnvConfig(fov_deg=fov).bin_angles(), LIDAR_HEIGHT_M, seed=item.route.scene_index)
    given = mismatched(profile, spec.mismatch) if spec.mismatch else None
    return run_trial(
        profile,
        item.route,
        _scene(item.route.scene_index, config.seed),
        trial_renderer(trial.image_size),
        source,
        method_planner(item.method, profile, config, trial),
        method=item.method,
        config=trial,
        given=given,
        seed=config.seed,
    )


ORBSLAM_ATTEMPTS = 2
"""Tries of an ORB-SLAM3 trial whose process ORB-SLAM3 aborted (module :func:`_run_orbslam`)."""


def _run_orbslam(item: WorkItem, config: BenchmarkConfig, trial: TrialConfig, profile: RobotProfile) -> TrialResult:
    """A trial of the ORB-SLAM3 baseline in a child process of its own.

    ORB-SLAM3 can end the process from native code (seen once in 8 trials: Sophus's ``SO3::exp failed`` on
    a NaN rotation, then abort), which would take the benchmark or its worker with it. The trial is tried
    again (ORB-SLAM3 is not deterministic); when it aborts :data:`ORBSLAM_ATTEMPTS` times it is counted
    ``lost`` (the method failed to localise), its ``localization`` naming the exit status.
    """
    import pickle
    import subprocess
    import sys
    import tempfile

    code = "from agninav.evaluate.benchmark import _orbslam_child; _orbslam_child()"
    status = []
    for _ in range(ORBSLAM_ATTEMPTS):
        with tempfile.TemporaryDirectory(prefix="agninav-orbslam-trial-") as folder:
            out = Path(folder) / "result.pickle"
            done = subprocess.run(
                [sys.executable, "-c", code, str(out)],
                input=pickle.dumps((item, config, trial)),
                stdout=subprocess.DEVNULL,  # ORB-SLAM3 prints its progress
                stderr=subprocess.PIPE,
                check=False,
            )
            if done.returncode == 0 and out.is_file():
                return pickle.loads(out.read_bytes())  # written by our own child process just now
        tail = done.stderr.decode(errors="replace").strip().splitlines()[-1:] or [""]
        status.append(f"exit {done.returncode}: {tail[0][:200]}")
        log.warning(
            "%s/%s/%d: ORB-SLAM3 ended its process (%s)", item.robot, item.method, item.route.scene_index, status[-1]
        )
    r = item.route
    return TrialResult(
        robot=profile.name,
        method=item.method,
        index=r.scene_index,
        outcome="lost",
        steps=0,
        path=[(r.start.x, r.start.y, r.start.yaw)],
        start=(r.start.x, r.start.y, r.start.yaw),
        goal=r.goal,
        latency_ms={stage: [] for stage in ("render", "perception", "planner", "collision")},
        localization={"crashed": status},
    )


def _orbslam_child() -> None:
    """The child process of :func:`_run_orbslam`: (item, config, trial) pickled on stdin, the result to argv[1]."""
    import pickle
    import sys

    _init_process()
    item, config, trial = pickle.loads(sys.stdin.buffer.read())  # from our own parent process
    result = _orbslam_trial(item, config, trial, load_robot(item.robot))
    Path(sys.argv[1]).write_bytes(pickle.dumps(result))


def _orbslam_trial(item: WorkItem, config: BenchmarkConfig, trial: TrialConfig, profile: RobotProfile) -> TrialResult:
    """A trial of the ORB-SLAM3 baseline: the global path and the mapping pass in the trial's scene, then the
    trial on the localizer's pose (:mod:`agninav.baselines.orbslam_nav`); one ORB-SLAM3 per trial."""
    from agninav.baselines.orb_vocabulary import vocabulary_path
    from agninav.baselines.orbslam_nav import MapScan, OrbNavConfig, OrbSlamLocalizer
    from agninav.planner.env import EnvConfig
    from agninav.sim.collision import CollisionWorld

    scene = _scene(item.route.scene_index, config.seed)
    nav = OrbNavConfig()
    localizer = OrbSlamLocalizer(profile, _tracking_renderer(nav.image_size(profile)), vocabulary_path(), trial.dt, nav)
    try:
        seed = [config.seed, item.route.scene_index, zlib.crc32(profile.name.encode())]
        localizer.prepare(scene, CollisionWorld(scene), item.route.start, item.route.goal, seed)
        return run_trial(
            profile,
            item.route,
            scene,
            trial_renderer(trial.image_size),
            MapScan(EnvConfig(fov_deg=camera_fov_deg(profile)).bin_angles()),
            method_planner(item.method, profile, config, trial),
            method=item.method,
            config=trial,
            seed=config.seed,
            localizer=localizer,
        )
    finally:
        localizer.close()


def _run_packed(args: tuple[WorkItem, BenchmarkConfig]) -> dict:
    return asdict(run_item(*args))


def _init_process() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group: the parent alone answers it
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("MUJOCO_GL", "egl")


def _execute(items: list[WorkItem], config: BenchmarkConfig) -> Iterator[dict]:
    if config.backend == "ray":
        yield from _execute_ray(items, config)
        return
    if config.workers == 1:
        for item in items:
            yield _run_packed((item, config))
        return
    import multiprocessing

    # spawn: every worker opens its own GL context; a forked copy of the parent's would be unusable
    with multiprocessing.get_context("spawn").Pool(config.workers, initializer=_init_process) as pool:
        yield from pool.imap_unordered(_run_packed, [(item, config) for item in items])


def _execute_ray(items: list[WorkItem], config: BenchmarkConfig) -> Iterator[dict]:
    try:
        import ray
    except ImportError:
        raise ConfigError("backend ray needs the ray package: pip install 'agninav[ray]'") from None
    started_here = not ray.is_initialized()
    if started_here:
        os.environ.setdefault("RAY_ACCEL_ENV_VAR_OVERRIDE_ON_ZERO", "0")  # we ask for no GPUs; silence its notice
        env = {"env_vars": {"OMP_NUM_THREADS": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}}
        if os.environ.get("RAY_ADDRESS"):  # a cluster: each trial asks for one CPU of it
            ray.init(runtime_env=env, log_to_driver=False)
        else:  # a local instance on this machine only, reachable on loopback
            ray.init(
                num_cpus=config.workers,
                include_dashboard=False,
                log_to_driver=False,
                runtime_env=env,
                _node_ip_address="127.0.0.1",
            )
    remote = ray.remote(num_cpus=1)(_run_packed)
    pending = [remote.remote((item, config)) for item in items]
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        if started_here:
            ray.shutdown()


# ---------------------------------------------------------------------------------------------------------
# The benchmark: plan, run (resumable), report.


def _model_location(path: str) -> str:
    from agninav.perception.predict import MODEL_DIR, default_model_path

    if path == "default":
        return str(default_model_path())
    return str(default_model_path(path)) if (MODEL_DIR / path / "model.safetensors").is_file() else path


def exported(config: BenchmarkConfig) -> BenchmarkConfig:
    """``config`` with every network method's model exported to ONNX under ``out/onnx/`` (once, reused on resume)
    when the runtime is onnxruntime."""
    if config.runtime != "onnxruntime":
        return config
    from agninav.perception.predict import export_onnx

    models = dict(config.models)
    for method in config.methods:
        model = config.model_for(method)
        if METHODS[method].scan != "network" or model.endswith(".onnx"):
            continue
        location = Path(_model_location(model))
        tag = zlib.crc32(str(location.resolve()).encode())
        target = Path(config.out) / "onnx" / f"{location.name}-{tag:08x}.onnx"
        if not target.is_file():
            export_onnx(location, target)
        models[method] = str(target)
    return replace(config, models=models)


def robot_routes(profile: RobotProfile, config: BenchmarkConfig) -> list[Route]:
    """The routes ``profile`` drives in the benchmark (:func:`agninav.evaluate.routes.trial_routes`, the start's
    strip ahead clear over its camera's floor blind range)."""
    from agninav.scan import floor_blind_range

    blind = min(floor_blind_range(trial_camera(profile, config.trial_config())), 5.0)
    return trial_routes(profile.embodiment, config.trials_for(profile), config.seed, profile.name, blind)


def plan_items(config: BenchmarkConfig) -> list[WorkItem]:
    """Every (robot, method, route) of the benchmark, routes first so workers reuse their scenes."""
    items = []
    for robot in config.robots:
        for route in robot_routes(load_robot(robot), config):
            items += [WorkItem(robot, method, route) for method in config.methods]
    return sorted(items, key=lambda i: (i.route.scene_index, i.robot))


def _key(robot: str, method: str, index: int) -> str:
    return f"{robot}/{method}/{index}"


def read_results(path: Path) -> list[dict]:
    """The complete lines of a results file (a line cut by an interruption is dropped)."""
    if not path.is_file():
        return []
    results = []
    for line in path.read_text().splitlines():
        try:
            results.append(json.loads(line))
        except json.JSONDecodeError:
            log.warning("%s: dropping an incomplete line (an interrupted run)", path)
    return results


def run_benchmark(config: BenchmarkConfig, *, progress: bool = True) -> Path:
    """Run (or resume) the benchmark into ``config.out``; returns the path of ``tables.md``."""
    out = Path(config.out)
    for robot in config.robots:
        load_robot(robot)  # a bad profile or model is reported before anything is written
    check_method_extras(config.methods)
    for method in config.methods:
        location = Path(_model_location(config.model_for(method)))
        if METHODS[method].scan == "network" and not location.exists():
            raise ConfigError(f"method {method}: model {config.model_for(method)!r}: no such run folder or file")
        if METHODS[method].scan == "camera":
            from agninav.baselines.e2e import e2e_location

            if not (e2e_location(config.model_for(method)) / "model.safetensors").is_file():
                raise ConfigError(
                    f"method {method}: policy {config.model_for(method)!r}: no such E2E policy (train one with "
                    "`agninav e2e train`, docs/benchmark.md)"
                )
    job = job_options(config)
    claim_output_dir(
        out, "benchmark", job, resume=config.resume, overwrite=config.overwrite, volatile=("workers", "backend")
    )
    results_path = out / "results.jsonl"
    done = read_results(results_path) if config.resume else []
    if config.resume:  # rewrite without a torn last line before appending
        atomic_write_bytes(results_path, "".join(json.dumps(r) + "\n" for r in done).encode())
    else:
        atomic_write_bytes(out / "config.json", json.dumps(asdict(config), indent=1).encode())
    finished = {_key(r["robot"], r["method"], r["index"]) for r in done}
    runnable = exported(config)
    items = [i for i in plan_items(config) if _key(i.robot, i.method, i.route.scene_index) not in finished]
    with open(results_path, "a") as sink:
        for result in tqdm(_execute(items, runnable), total=len(items), desc="trials", disable=not progress):
            sink.write(json.dumps(result) + "\n")
            sink.flush()
            os.fsync(sink.fileno())
            done.append(result)
    return write_reports(done, config)
