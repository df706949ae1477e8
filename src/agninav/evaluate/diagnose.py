"""``agninav diagnose``: why each failed trial of a benchmark run failed, one cause per trial.

The benchmark's tables say what a failed trial ended at (the obstacle hit, or the one nearest a robot that
stopped). That is where, not why: a robot stopped at a table leg may have been held there by the safety
shield, left there by a policy that asked for nothing, or sent on a route its body cannot drive. This
module replays each failed trial of a run in this process with the planner's decisions recorded
(:attr:`agninav.planner.local.LocalPlanner.decisions`; the closed loop is deterministic, so the replay
drives the recorded path, which is checked) and names one cause from :data:`CAUSES`, judged on the trial's
last :data:`TAIL_S` seconds:

- ``route``: start and goal are not connected at the shield's clearance (:func:`agninav.evaluate.routes.passable`;
  routes are built to be, so this flags runs made with an older route rule);
- ``unseen`` / ``seen``: a collision where no scan or memory point lay within :data:`SEEN_NEAR_M` of the
  contact (the camera never showed that part of the obstacle, or it was forgotten), or where one did (the
  shield let the robot through, or was off);
- ``backup-loop``: held by the shield (it refused the forward command the policy asked for on at least half
  of the steps) and backed up again and again: the policy drove straight back in;
- ``held``: held by the shield with no back-up (no reverse command was safe, or the back-up is off);
- ``slow``: not held, and still coming nearer the goal (at least :data:`PROGRESS_M` in that span): a
  timeout while making progress;
- ``minimum``: not held, moving (at least :data:`MOVING_M`) but no nearer the goal, the policy steady: a
  local minimum the purely local policy does not leave;
- ``policy``: not held and not moving on, the policy asking for no forward speed on at least half of the
  steps, chattering (its yaw rate changing sign on at least half of them) or creeping.
"""

from __future__ import annotations

import functools
import itertools
import json
import math
import multiprocessing
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
from tqdm import tqdm

from agninav.config import load_robot
from agninav.errors import ConfigError
from agninav.evaluate import benchmark
from agninav.evaluate.benchmark import BenchmarkConfig, WorkItem, read_results
from agninav.evaluate.report import object_class
from agninav.evaluate.routes import GRID_M, held_out_scene, passable
from agninav.sim.collision import CollisionWorld, Pose2D, footprint_polygon

CAUSES = {
    "route": "route not drivable at the shield's clearance",
    "unseen": "collision with what the scan and its memory never showed there",
    "seen": "collision with what the scan or its memory showed",
    "backup-loop": "held by the shield; backs up and drives back in",
    "held": "held by the shield; no back-up",
    "policy": "the policy stops or chatters",
    "minimum": "moves without progress (local minimum)",
    "slow": "timed out while making progress",
}
"""Cause -> what it means (the module docstring)."""
TAIL_S = 15.0
"""The span at a trial's end on which a stop is judged, seconds (the benchmark's stuck time)."""
SEEN_NEAR_M = 0.05
MOVING_M = 0.3
PROGRESS_M = 0.5
_SLOW_MPS = 0.02


@dataclass(frozen=True)
class Diagnosis:
    """The cause of one failed trial."""

    robot: str
    method: str
    index: int
    outcome: str
    cause: str
    """A key of :data:`CAUSES`."""
    obstacle: str
    """The obstacle hit, or the one the robot stopped at (empty: open floor)."""
    replayed: bool
    """The replay drove the recorded path (False: the code changed since the run; the cause is the replay's)."""


def route_drivable(robot: str, index: int, config: BenchmarkConfig) -> bool:
    """Whether the route of ``robot`` in held-out scene ``index`` of the run ``config`` connects start and goal
    at the shield's clearance (the rule of :mod:`agninav.evaluate.routes`)."""
    profile = load_robot(robot)
    route = _route(robot, index, config)
    scene = held_out_scene(index, config.seed)
    _, labels = passable(CollisionWorld(scene), scene, profile.embodiment)
    x0, y0 = scene.bounds[:2]

    def cell(x: float, y: float) -> int:
        return int(labels[int((y - y0) / GRID_M), int((x - x0) / GRID_M)])

    start = cell(route.start.x, route.start.y)
    return start != 0 and start == cell(*route.goal)


@functools.cache
def _routes(robot: str, seed: int, trials: int, quick: bool) -> tuple:
    config = BenchmarkConfig(out="", seed=seed, trials=trials, quick=quick)
    return tuple(benchmark.robot_routes(load_robot(robot), config))


def _route(robot: str, index: int, config: BenchmarkConfig):
    for route in _routes(robot, config.seed, config.trials, config.quick):
        if route.scene_index == index:
            return route
    raise ConfigError(f"robot {robot}: no route in held-out scene {index} of seed {config.seed}")


def classify(decisions: list, path: np.ndarray, goal: tuple[float, float], dt: float = 0.1) -> str:
    """The cause of a stop (stuck or timeout) from the planner's decisions and the path, (N, 3) world poses:
    ``backup-loop``, ``held``, ``slow``, ``minimum`` or ``policy``, tested in that order (the module
    docstring)."""
    tail = decisions[-round(TAIL_S / dt) :]
    n = max(len(tail), 1)
    held = sum(d.window[0] >= _SLOW_MPS and abs(d.sent[0]) < _SLOW_MPS for d in tail)
    backing = sum(d.backing_m > 0.0 for d in tail)
    if held + backing >= n / 2:
        return "backup-loop" if backing >= 10 else "held"
    last = np.asarray(path, np.float64)[-len(tail) - 1 :, :2]
    to_goal = np.hypot(last[:, 0] - goal[0], last[:, 1] - goal[1])
    if to_goal[0] - to_goal[-1] >= PROGRESS_M:
        return "slow"
    asked_nothing = sum(d.policy[0] < _SLOW_MPS for d in tail)
    flips = sum(a.policy[1] * b.policy[1] < 0 for a, b in itertools.pairwise(tail))
    moved = float(np.hypot(*np.diff(last, axis=0).T).sum())
    if moved >= MOVING_M and asked_nothing < n / 2 and flips < n / 2:
        return "minimum"
    return "policy"


def collision_seen(world: CollisionWorld, obstacle: int, pose: Pose2D, embodiment, points_world: np.ndarray) -> bool:
    """Whether any of ``points_world`` ((P, 2) the scan and memory points of the last step, world frame) lay
    within :data:`SEEN_NEAR_M` of where the footprint at ``pose`` met obstacle ``obstacle``."""
    polygon = world.polygons[obstacle]
    contact = footprint_polygon(pose, embodiment).buffer(0.02).intersection(polygon)
    if contact.is_empty:
        contact = polygon
    if len(points_world) == 0:
        return False
    return bool((shapely.distance(shapely.points(points_world), contact) <= SEEN_NEAR_M).any())


def diagnose_trial(args: tuple[dict, BenchmarkConfig]) -> Diagnosis:
    """Replay one failed trial (a results line) and return its :class:`Diagnosis`."""
    result, config = args
    robot, method, index = result["robot"], result["method"], result["index"]
    seed = config.seed
    if not route_drivable(robot, index, config):
        cause, replayed = "route", True
    else:
        profile = load_robot(robot)
        trial = config.trial_config()
        planner = benchmark.method_planner(method, profile, config, trial)
        planner.decisions = []
        try:
            replay = benchmark.run_item(WorkItem(robot, method, _route(robot, index, config)), config)
            decisions = planner.decisions
        finally:
            planner.decisions = None
        replayed = [list(p) for p in replay.path] == [list(p) for p in result["path"]]
        if replay.outcome == "collision":
            world = CollisionWorld(held_out_scene(index, seed))
            x, y, yaw = replay.path[-2]  # the memory is that of the last planner step, taken at this pose
            points = planner.memory.points(0)
            c, s = math.cos(yaw), math.sin(yaw)
            points_world = np.stack(
                [x + c * points[:, 0] - s * points[:, 1], y + s * points[:, 0] + c * points[:, 1]], 1
            )
            hit = world.names.index(replay.collision_with)
            seen = collision_seen(world, hit, Pose2D(*replay.path[-1]), profile.embodiment, points_world)
            cause = "seen" if seen else "unseen"
        else:
            cause = classify(decisions, np.asarray(replay.path), replay.goal, trial.dt)
        result = {**result, "outcome": replay.outcome, "collision_with": replay.collision_with,
                  "stopped_near": replay.stopped_near}  # fmt: skip
    obstacle = result["collision_with"] if result["outcome"] == "collision" else result.get("stopped_near", "")
    return Diagnosis(robot, method, index, result["outcome"], cause, obstacle, replayed)


def load_run_config(run: str | Path) -> BenchmarkConfig:
    """The :class:`BenchmarkConfig` a benchmark run was made with (its ``config.json``), pointed at ``run``."""
    path = Path(run) / "config.json"
    if not path.is_file():
        raise ConfigError(f"{run}: not a benchmark output folder (no config.json)")
    fields = json.loads(path.read_text())
    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()}
    return BenchmarkConfig(**{**fields, "out": str(run), "resume": False, "overwrite": False})


def diagnose_run(
    run: str | Path, methods: tuple[str, ...] = (), workers: int = 1, progress: bool = True
) -> list[Diagnosis]:
    """Diagnose every failed trial of the benchmark run in ``run`` (of ``methods``; default all), with a progress
    bar of the replays on stderr unless ``progress`` is False."""
    config = load_run_config(run)
    results = read_results(Path(run) / "results.jsonl")
    if not results:
        raise ConfigError(f"{run}: no trial results (results.jsonl is missing or empty)")
    unknown = sorted(set(methods) - {r["method"] for r in results})
    if unknown:
        raise ConfigError(f"methods {unknown}: not in {run} (it has {sorted({r['method'] for r in results})})")
    failed = [r for r in results if r["outcome"] != "success" and (not methods or r["method"] in methods)]
    failed.sort(key=lambda r: (r["method"], r["robot"], r["index"]))
    runnable = benchmark.exported(config)
    jobs = [(r, runnable) for r in failed]
    bar = functools.partial(tqdm, total=len(jobs), desc="replays", disable=not progress)
    if workers == 1:
        return [diagnose_trial(job) for job in bar(jobs)]
    with multiprocessing.get_context("spawn").Pool(workers, initializer=benchmark._init_process) as pool:
        return list(bar(pool.imap(diagnose_trial, jobs)))


def diagnosis_report(diagnoses: list[Diagnosis], run: str | Path) -> str:
    """Markdown: causes -> trials per method (and per robot), then every failed trial."""
    robots = sorted({d.robot for d in diagnoses})
    lines = [f"# Why the failed trials of {run} failed", ""]
    for method in sorted({d.method for d in diagnoses}):
        mine = [d for d in diagnoses if d.method == method]
        per = Counter((d.cause, d.robot) for d in mine)
        lines += [f"## {method}: {len(mine)} failed trials", "", "| cause | trials | " + " | ".join(robots) + " |"]
        lines.append("|---|---|" + "---|" * len(robots))
        for cause, n in Counter(d.cause for d in mine).most_common():
            cells = " | ".join(str(per[(cause, r)] or "") for r in robots)
            lines.append(f"| {CAUSES[cause]} | {n} | {cells} |")
        lines += ["", "| robot | route | outcome | cause | obstacle |", "|---|---|---|---|---|"]
        for d in mine:
            flag = "" if d.replayed else " (replay differs)"
            obstacle = object_class(d.obstacle) if d.obstacle else "open floor"
            lines.append(f"| {d.robot} | {d.index} | {d.outcome}{flag} | {d.cause} | {obstacle} |")
        lines.append("")
    if not diagnoses:
        lines.append("No failed trials.")
    return "\n".join(lines) + "\n"
