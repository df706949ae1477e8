"""Closed-loop evaluation: routes, the trial loop (outcomes, watchdog, sensing), the benchmark and its reports."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from agninav.config import Embodiment, load_robot
from agninav.errors import ConfigError
from agninav.evaluate.routes import (
    GRID_M,
    HELD_OUT_SEED_BASE,
    PASSAGE_MARGIN_M,
    ROUTE_LENGTH_M,
    held_out_scene,
    passable,
    trial_routes,
)
from agninav.evaluate.stats import bootstrap_interval
from agninav.sim.collision import CollisionWorld, Pose2D
from agninav.sim.scene import Primitive, Scene

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def test_routes_are_reproducible_feasible_and_in_scenes_never_used_for_training():
    robot = load_robot("dmr3")  # the widest built-in robot
    routes = trial_routes(robot.embodiment, 4, seed=0, robot=robot.name)
    assert routes == trial_routes(robot.embodiment, 4, seed=0, robot=robot.name)
    assert routes != trial_routes(robot.embodiment, 4, seed=1, robot=robot.name)
    for route in routes:
        scene = held_out_scene(route.scene_index, 0)
        assert scene.seed >= HELD_OUT_SEED_BASE  # sim.synth draws training seeds below 2**31
        assert ROUTE_LENGTH_M[0] <= route.length_m <= ROUTE_LENGTH_M[1]
        assert not CollisionWorld(scene).collides(route.start, robot.embodiment)
        bearing = math.atan2(route.goal[1] - route.start.y, route.goal[0] - route.start.x)
        assert abs(math.remainder(bearing - route.start.yaw, 2 * math.pi)) <= math.pi / 6 + 1e-9


def test_a_start_has_nothing_in_the_strip_its_camera_is_blind_to():
    robot = load_robot("dmr5")  # camera at 0.90 m: blind to the floor nearer than 1.43 m
    strip = Embodiment(robot.embodiment.h_max, 1.45, robot.embodiment.l2, robot.embodiment.half_width)
    blind_routes = trial_routes(robot.embodiment, 6, seed=0, robot=robot.name, blind_m=1.43)
    for route in blind_routes:
        assert not CollisionWorld(held_out_scene(route.scene_index, 0)).collides(route.start, strip)
    unaware = trial_routes(robot.embodiment, 6, seed=0, robot=robot.name)
    assert any(CollisionWorld(held_out_scene(r.scene_index, 0)).collides(r.start, strip) for r in unaware)


def _gap_scene(gap_m: float) -> Scene:
    """A 6 x 4 m room split across x = 3 by a wall with one gap of ``gap_m`` centred on y = 2."""
    half = (4.0 - gap_m) / 2
    wall = [Primitive(f"wall_{i}", "box", "wall", "ordinary", 3.0, y, 0.0, (0.1, half, 2.0)) for i, y in
            enumerate((half / 2, 4.0 - half / 2))]  # fmt: skip
    return Scene("gap", "room", 0, (0.0, 0.0, 6.0, 4.0), 2.5, tuple(wall))


@pytest.mark.parametrize("extra_m", [PASSAGE_MARGIN_M - 0.01, PASSAGE_MARGIN_M + GRID_M / 2 + 0.005])
def test_a_route_needs_the_shields_clearance_all_along_its_path(extra_m):
    body = Embodiment(h_max=0.42, l1=0.17, l2=0.17, half_width=0.40)
    scene = _gap_scene(2 * (body.half_width + extra_m))
    clearance, labels = passable(CollisionWorld(scene), scene, body)
    row, left, right = round(2.0 / GRID_M), round(1.0 / GRID_M), round(5.0 / GRID_M)
    # exact distances: the cell centred at (2.025, 1.025) lies 0.925 m from the wall's face at x = 2.95
    assert clearance[round(1.0 / GRID_M), round(2.0 / GRID_M)] == pytest.approx(0.925, abs=1e-9)
    connected = labels[row, left] == labels[row, right] != 0
    # a gap wide enough for the body only without the margin is no way; with it (and the half cell by which the
    # cell centres may miss the gap's middle) it is
    assert connected == (extra_m > PASSAGE_MARGIN_M)


def test_nearest_obstacle_is_the_nearest_in_band_one_and_failures_are_classed():
    from agninav.evaluate.report import failure_causes, with_stopped_near
    from agninav.sim.collision import footprint_polygon

    robot = load_robot("dmr4")
    route = trial_routes(robot.embodiment, 1, seed=0, robot=robot.name)[0]
    world = CollisionWorld(held_out_scene(route.scene_index, 0))
    footprint = footprint_polygon(route.start, robot.embodiment)
    in_band = [i for i in range(len(world.names)) if world.z_min[i] <= robot.embodiment.h_max]
    brute = min(in_band, key=lambda i: footprint.distance(world.polygons[i]))
    index, distance = world.nearest(route.start, robot.embodiment, 20.0)
    assert index == brute and distance == pytest.approx(footprint.distance(world.polygons[brute]))
    assert world.nearest(route.start, robot.embodiment, 0.5 * distance) == (-1, math.inf)
    results = [
        {"outcome": "collision", "collision_with": "table_leg_13", "stopped_near": ""},
        {"outcome": "collision", "collision_with": "table_leg_7", "stopped_near": ""},
        {"outcome": "stuck", "collision_with": "", "stopped_near": "cable_2"},
        {"outcome": "timeout", "collision_with": "", "stopped_near": ""},
        {"outcome": "success", "collision_with": "", "stopped_near": ""},
    ]
    assert failure_causes(results) == {"collision": {"table_leg": 2}, "stopped": {"cable": 1, "open floor": 1}}
    # a result of older code: filled in from its last pose, here moved to 0.1 m from the nearest obstacle
    toward = np.asarray(world.polygons[index].centroid.coords[0]) - (route.start.x, route.start.y)
    x, y = np.array([route.start.x, route.start.y]) + toward / np.linalg.norm(toward) * (distance - 0.1)
    old = {"robot": "dmr4", "index": route.scene_index, "outcome": "stuck", "path": [[x, y, route.start.yaw]]}
    near, _ = world.nearest(Pose2D(x, y, route.start.yaw), robot.embodiment, 0.3)
    assert near >= 0 and with_stopped_near([old], seed=0)[0]["stopped_near"] == world.names[near]


def test_bootstrap_interval_brackets_the_rate_and_narrows_with_more_trials():
    hits = np.array([1] * 36 + [0] * 4)
    lo, hi = bootstrap_interval(hits, seed=0)
    assert lo < 0.9 < hi and lo >= 0.78 and hi <= 0.99
    lo_big, hi_big = bootstrap_interval(np.tile(hits, 10), seed=0)
    assert hi_big - lo_big < (hi - lo) / 2
    assert bootstrap_interval(np.ones(20), seed=0) == (1.0, 1.0)
    assert all(math.isnan(v) for v in bootstrap_interval(np.array([])))


@pytest.fixture(scope="module")
def renderer():
    from agninav.sim.render import SceneRenderer

    with SceneRenderer(168, 126, shadow_size=1024) as r:
        yield r


def _trial(robot: str, source_kind: str, renderer, **config):
    from agninav.evaluate.closed_loop import TrialConfig, run_trial
    from agninav.evaluate.sensing import GroundTruthColumnMin, PlanarLidar
    from agninav.planner.dclp import DclpPlanner
    from agninav.planner.env import EnvConfig

    profile = load_robot(robot)
    route = trial_routes(profile.embodiment, 1, seed=0, robot=profile.name)[0]
    source = GroundTruthColumnMin() if source_kind == "gt" else PlanarLidar(EnvConfig().bin_angles(), 0.30, seed=0)
    return run_trial(
        profile,
        route,
        held_out_scene(route.scene_index, 0),
        renderer,
        source,
        DclpPlanner.default(80.0),
        method=source_kind,
        config=TrialConfig(**config),
    )


def test_perfect_depth_and_the_built_in_policy_reach_the_goal(renderer):
    result = _trial("dmr1", "gt", renderer)
    assert result.outcome == "success", result.outcome
    end = result.path[-1]
    assert math.hypot(end[0] - result.goal[0], end[1] - result.goal[1]) <= 0.3
    assert result.stale_steps == 0 and len(result.latency_ms["render"]) == result.steps


def test_a_planar_lidar_is_blind_to_what_a_tall_robot_meets_above_its_plane(renderer):
    result = _trial("dmr5", "lidar", renderer)
    scene = held_out_scene(0, 0)
    hit = next(p for p in scene.primitives if p.name == result.collision_with)
    assert result.outcome == "collision" and hit.z_min > 0.30  # entirely above the LiDAR's plane


def test_the_watchdog_stops_the_robot_when_no_frame_arrives(renderer):
    from agninav.evaluate.closed_loop import FaultConfig

    result = _trial("dmr1", "gt", renderer, faults=FaultConfig(drop_rate=1.0), max_steps=200, stuck_s=5.0)
    assert result.outcome == "stuck" and result.stale_steps == result.steps == 50
    assert result.stopped_near == ""  # routes start with room around the robot
    start = np.asarray(result.path[0][:2])
    assert np.allclose(np.asarray(result.path)[:, :2], start)  # never moved


def test_benchmark_config_errors_name_the_method():
    from agninav.evaluate.benchmark import BenchmarkConfig, mismatched

    with pytest.raises(ConfigError, match="unknown"):
        BenchmarkConfig(out="x", methods=("agninav", "teleport"))
    with pytest.raises(ConfigError, match="i2s-single-height=RUN"):
        BenchmarkConfig(out="x", methods=("i2s-single-height",))
    assert mismatched(load_robot("dmr5"), "h_max").h_max == pytest.approx(0.42)
    assert mismatched(load_robot("dmr1"), "h_max").h_max == pytest.approx(0.95)
    assert mismatched(load_robot("dmr3"), "footprint").half_width == pytest.approx(0.18)


def test_benchmark_writes_tables_gallery_and_resumes_without_rerunning(tmp_path):
    from agninav.evaluate.benchmark import BenchmarkConfig, read_results, run_benchmark

    config = BenchmarkConfig(
        out=str(tmp_path / "bench"), robots=("dmr1",), methods=("agninav", "lidar-2d"), quick=True, workers=1
    )
    tables = run_benchmark(config, progress=False).read_text()
    assert "| dmr1 | agninav |" in tables and "| dmr1 | lidar-2d |" in tables
    assert "| agninav |" in tables.split("## Perception")[1]  # perception figures for the network method
    assert "## What the failed trials ended at" in tables
    summary = json.loads((tmp_path / "bench" / "summary.json").read_text())
    assert set(summary["rates"]) == {"dmr1/agninav", "dmr1/lidar-2d"}
    assert (tmp_path / "bench" / "gallery_dmr1.png").stat().st_size > 10_000
    results = tmp_path / "bench" / "results.jsonl"
    first = read_results(results)
    assert len(first) == 2 and all(r["steps"] <= 150 for r in first)
    with open(results, "a") as f:
        f.write('{"robot": "dmr1", "meth')  # an interrupted write
    run_benchmark(BenchmarkConfig(**{**config.__dict__, "resume": True}), progress=False)
    assert read_results(results) == first  # nothing re-run, the torn line is gone


def test_the_ray_backend_gives_the_process_backends_results(tmp_path):
    pytest.importorskip("ray")
    from agninav.evaluate.benchmark import BenchmarkConfig, read_results, run_benchmark

    common = {"robots": ("dmr4",), "methods": ("gt-depth-colmin",), "quick": True, "workers": 1}
    for backend in ("process", "ray"):
        run_benchmark(BenchmarkConfig(out=str(tmp_path / backend), backend=backend, **common), progress=False)
    local, on_ray = (read_results(tmp_path / b / "results.jsonl") for b in ("process", "ray"))
    strip = lambda rs: [{k: v for k, v in r.items() if k != "latency_ms"} for r in rs]  # noqa: E731
    assert strip(local) == strip(on_ray) and len(local) == 1


def test_a_network_reads_the_trials_odometry_which_starts_at_zero_and_follows_the_motion(renderer):
    from agninav.evaluate.closed_loop import TrialConfig, run_trial
    from agninav.evaluate.sensing import NetworkScan
    from agninav.perception.predict import I2SPredictor
    from agninav.planner.dclp import DclpPlanner

    inner = I2SPredictor.load("default")

    class Recording:
        config, tau, odometry, resets = inner.config, inner.tau, [], 0

        def reset_history(self):
            self.resets += 1

        def predict(self, *args, odometry=None, **kwargs):
            self.odometry.append(odometry)
            return inner.predict(*args, **kwargs)

    profile = load_robot("dmr1")
    route = trial_routes(profile.embodiment, 1, seed=0, robot=profile.name)[0]
    predictor = Recording()
    result = run_trial(
        profile,
        route,
        held_out_scene(route.scene_index, 0),
        renderer,
        NetworkScan(predictor, rectify=False),
        DclpPlanner.default(80.0),
        method="agninav",
        config=TrialConfig(max_steps=30),
    )
    assert predictor.resets == 1 and predictor.odometry[0] == (0.0, 0.0, 0.0)
    travelled = math.hypot(result.path[-2][0] - result.path[0][0], result.path[-2][1] - result.path[0][1])
    last = predictor.odometry[-1]
    assert travelled > 0.3 and abs(math.hypot(last[0], last[1]) - travelled) < 0.1 * travelled + 0.02
