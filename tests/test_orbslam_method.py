"""The benchmark method ``orbslam3-dwa`` (ORB-SLAM3 on a pre-built map + A* + the project's DWA).

The A* and outcome tests need neither ORB-SLAM3 nor a GPU. The closed-loop test needs the optional extra
(``pip install -e '.[orbslam]'``) and MuJoCo; it skips without them. Its bounds come from runs of it (DMR1's
first benchmark route of seed 0, 5.9 m in a room; 960x720 frames): the mapping pass tracked 249 of 253 frames
with 13 mm RMSE after the similarity alignment, ORB-SLAM3 relocalised on the trial's first frames and the
re-driven path had a median position error of 14 mm. ORB-SLAM3 is multi-threaded and not deterministic: the
bounds leave a wide margin.
"""

from __future__ import annotations

import itertools
import math
import os
import sys

import numpy as np
import pytest
import shapely

from agninav.baselines.global_path import GlobalPathConfig, astar, carrot, grid_path
from agninav.config import Embodiment, load_robot
from agninav.errors import ConfigError, InputError
from agninav.evaluate.routes import PASSAGE_MARGIN_M
from agninav.sim.collision import CollisionWorld, Pose2D
from agninav.sim.scene import Primitive, Scene

os.environ.setdefault("MUJOCO_GL", "egl")
pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def _pillar_room() -> Scene:
    """A 6 x 3 m room with a 1.0 x 1.6 m box in the middle (y 0.3-1.9: passages of 0.3 m below, 1.1 m above) and
    a table top at 0.7 m high, out of reach of a short robot, over the upper passage."""
    box = Primitive("box_0", "box", "shelf", "ordinary", 3.0, 1.1, 0.0, (1.0, 1.6, 1.0))
    table = Primitive("table_top_0", "box", "table_top", "overhanging", 3.0, 2.45, 0.7, (1.0, 1.1, 0.04))
    return Scene("pillar", "room", 0, (0.0, 0.0, 6.0, 3.0), 2.5, (box, table))


def test_astar_finds_the_cheapest_way_and_refuses_impossible_ones():
    cost = np.ones((5, 7))
    cost[:4, 3] = np.inf  # a wall with a gap in the last row
    path = astar(cost, (0, 0), (0, 6))
    assert path[0] == (0, 0) and path[-1] == (0, 6)
    assert (4, 3) in path and all(np.isfinite(cost[c]) for c in path)
    assert all(max(abs(a[0] - b[0]), abs(a[1] - b[1])) == 1 for a, b in itertools.pairwise(path))
    cost[4, 3] = np.inf
    assert astar(cost, (0, 0), (0, 6)) is None
    with pytest.raises(InputError, match="not passable"):
        astar(cost, (0, 3), (0, 6))
    with pytest.raises(InputError, match=">= 1"):
        astar(np.full((3, 3), 0.5), (0, 0), (2, 2))


def test_the_global_path_keeps_the_footprint_off_obstacles_at_h_max():
    scene, start, goal = _pillar_room(), (0.6, 1.1), (5.4, 1.1)
    world = CollisionWorld(scene)
    short = Embodiment(h_max=0.42, l1=0.17, l2=0.17, half_width=0.18)
    path = grid_path(scene, world, short, start, goal)
    np.testing.assert_allclose(path[0], start)
    np.testing.assert_allclose(path[-1], goal)
    assert np.all(np.linalg.norm(np.diff(path, axis=0), axis=1) <= GlobalPathConfig().spacing_m + 1e-9)
    box = world.polygons[0]
    inner = path[1:-1]  # the A* cells (start and goal are the route's, themselves clear)
    clearance = shapely.distance(box, shapely.points(inner[:, 0], inner[:, 1]))
    assert clearance.min() >= short.half_width + PASSAGE_MARGIN_M - 1e-9
    # The 0.3 m passage below the box is too narrow for W/2 = 0.18 m plus the margin: it goes over the box,
    # under the table top, which a 0.42 m robot passes beneath.
    assert inner[:, 1].max() > 1.9 + short.half_width
    # Driven along the path, the footprint (facing along it) meets nothing.
    heading = np.arctan2(*np.diff(path, axis=0)[:, ::-1].T)
    assert not any(world.collides(Pose2D(x, y, yaw), short) for (x, y), yaw in zip(path[:-1], heading, strict=True))
    # A tall robot is blocked by the table top too: no way round.
    tall = Embodiment(h_max=0.95, l1=0.3, l2=0.3, half_width=0.2)
    with pytest.raises(InputError, match="no path"):
        grid_path(scene, world, tall, start, goal)


def test_the_carrot_runs_ahead_along_the_path_and_ends_at_the_goal():
    path = np.stack([np.linspace(0, 3, 31), np.zeros(31)], 1)
    index, point = carrot(path, (0.52, 0.3), 0.8)
    assert index == 5 and point == pytest.approx([1.3, 0.0])
    index, point = carrot(path, (0.0, 0.0), 0.8, after=index)  # never back
    assert index == 5
    assert carrot(path, (2.9, 0.0), 0.8)[0] == 20  # the nearest within 2 m of path past ``after`` only
    assert carrot(path, (2.9, 0.0), 0.8, after=20)[1] == pytest.approx([3.0, 0.0])  # the end, when nearer


def test_the_method_without_the_extra_is_a_config_error_naming_the_install(monkeypatch):
    from agninav.evaluate.methods import METHODS, check_method_extras

    assert METHODS["orbslam3-dwa"].scan == "orbslam"
    monkeypatch.setitem(sys.modules, "pyorbslam3", None)  # makes `import pyorbslam3` fail
    with pytest.raises(ConfigError, match=r"orbslam3-dwa.*pip install -e '\.\[orbslam\]'"):
        check_method_extras(("gt-depth-colmin", "orbslam3-dwa"))
    check_method_extras(("gt-depth-colmin",))  # nothing to check


def test_lost_is_an_other_outcome_in_the_tables():
    from agninav.evaluate.compare import outcome_class
    from agninav.evaluate.report import failure_causes, rates

    results = [
        {"outcome": o, "stopped_near": "", "collision_with": "wall_3"}
        for o in ("success", "collision", "lost", "stuck", "timeout")
    ]
    counts = rates(results)
    assert (counts["success"], counts["collision"], counts["other"]) == (1, 1, 3)
    assert failure_causes(results)["stopped"] == {"open floor": 3}
    assert outcome_class("lost") == "other"


class _FakeLocalizer:
    """Gives the true start pose for the first ``located_s`` seconds, then nothing (a track lost for good)."""

    def __init__(self, renderer, pose: Pose2D, located_s: float) -> None:
        self.renderer, self.image_size = renderer, (renderer.width, renderer.height)
        self.pose, self.located_s, self.frames = pose, located_s, []

    def reset(self) -> None:
        self.frames = []

    def locate(self, rgb, t):
        self.frames.append(rgb.shape)
        return self.pose if t < self.located_s else None

    def goal(self, pose, goal):
        return goal

    def stats(self) -> dict:
        return {"fake": True}


def test_a_track_lost_for_good_ends_the_trial_as_lost():
    pytest.importorskip("mujoco")
    from agninav.baselines.orbslam_nav import MapScan
    from agninav.evaluate.closed_loop import TrialConfig, run_trial
    from agninav.evaluate.routes import Route
    from agninav.planner.dwa import DWALocalPlanner
    from agninav.planner.env import EnvConfig
    from agninav.sim.render import SceneRenderer

    profile = load_robot("dmr1")
    scene = _pillar_room()
    route = Route(0, Pose2D(0.6, 2.4, 0.0), (5.4, 2.4), 0)
    env = EnvConfig(fov_deg=80.0)
    config = TrialConfig(max_steps=200, image_size=(84, 63))
    with SceneRenderer(*config.image_size) as trial_renderer, SceneRenderer(128, 96) as tracking:
        localizer = _FakeLocalizer(tracking, route.start, located_s=1.0)
        result = run_trial(
            profile, route, scene, trial_renderer, MapScan(env.bin_angles()), DWALocalPlanner(env),
            method="fake", config=config, localizer=localizer,
        )  # fmt: skip
    assert localizer.frames[0] == (96, 128, 3)  # the localizer's frames at its own size
    assert result.outcome == "lost"
    # located until t = 1.0 s (frames at 0.0-0.9 s), then 5 s without a pose: the step at t = 5.9 s ends it
    assert result.steps == 60
    assert result.localization["frames"] == 60 and result.localization["located"] == 10
    assert result.localization["fake"] is True
    # the error is how far the robot had driven from the start pose it was told, at the last located frame
    driven = math.hypot(result.path[9][0] - route.start.x, result.path[9][1] - route.start.y)
    assert result.localization["error_m"][2] == pytest.approx(driven, abs=1e-3)
    assert result.path[-1] == result.path[-20]  # without a pose the planner stopped the robot


@pytest.mark.slow
def test_orbslam3_dwa_drives_a_route_on_its_own_pose():
    pytest.importorskip("pyorbslam3")
    pytest.importorskip("mujoco")
    from dataclasses import replace

    from agninav.evaluate.benchmark import BenchmarkConfig, WorkItem, robot_routes, run_item

    config = BenchmarkConfig(out="unused", robots=("dmr1",), methods=("orbslam3-dwa",), trials=1)
    route = robot_routes(load_robot("dmr1"), config)[0]
    trial = replace(config.trial_config(), max_steps=300)
    result = run_item(WorkItem("dmr1", "orbslam3-dwa", route), config, trial)
    loc = result.localization
    print(result.outcome, result.steps, loc)
    assert loc["mapping"]["aligned"] >= 100 and loc["mapping"]["rmse_m"] < 0.05
    assert loc["located"] >= 0.7 * loc["frames"]
    assert loc["error_m"][0] < 0.10
    start, end = np.array(result.start[:2]), np.array(result.path[-1][:2])
    goal = np.array(result.goal)
    assert result.outcome == "success" or np.linalg.norm(goal - end) < np.linalg.norm(goal - start) - 1.0
    assert math.isfinite(result.latency_ms["perception"][0])
