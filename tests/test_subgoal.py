"""Subgoals over the scan memory: the way around a known obstacle, the goal itself where the way is clear."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agninav.errors import ConfigError
from agninav.planner.env import OBS, EnvConfig
from agninav.planner.local import LocalPlanner
from agninav.planner.subgoal import SubgoalConfig, SubgoalPlanner, closed_gaps

FOOTPRINT = (0.2, 0.2, 0.3)


def _wall(x: float, y0: float, y1: float) -> np.ndarray:
    """Points of a wall across the way at ``x``, from ``y0`` to ``y1`` (base frame, metres)."""
    y = np.arange(y0, y1, 0.02)
    return np.stack([np.full_like(y, x), y], -1)


def test_a_clear_straight_line_keeps_the_goal():
    planner = SubgoalPlanner()
    goal = np.array([3.0, 1.0])
    assert np.array_equal(planner.subgoal(np.zeros((0, 2)), goal, FOOTPRINT), goal)
    beside = _wall(1.5, 1.2, 3.0)  # a wall that does not cross the line
    assert np.array_equal(planner.subgoal(beside, goal, FOOTPRINT), goal)


def test_a_wall_across_the_way_turns_the_goal_toward_its_open_end_at_the_path_length():
    planner = SubgoalPlanner()
    goal = np.array([3.0, 0.0])
    wall = _wall(1.5, -1.0, 3.0)  # open below y = -1 m
    sub = planner.subgoal(wall, goal, FOOTPRINT)
    assert math.atan2(sub[1], sub[0]) < -math.radians(20)  # toward the open end, to the right
    # the way around is longer than the line; the wall's end is 1.8 m away, the goal 1.5 m on from there
    assert np.hypot(*sub) > 3.0 + 0.5
    mirrored = planner.subgoal(wall * [1, -1], goal, FOOTPRINT)
    assert math.atan2(mirrored[1], mirrored[0]) > math.radians(20)


def test_a_gap_narrower_than_the_robot_is_no_way():
    planner = SubgoalPlanner()
    goal = np.array([3.0, 0.0])
    gap = np.concatenate([_wall(1.5, -5.0, -0.25), _wall(1.5, 0.25, 5.0)])  # 0.5 m, robot 0.6 m wide
    assert np.array_equal(planner.subgoal(gap, goal, FOOTPRINT), goal)  # walled off: the goal unchanged
    wide = np.concatenate([_wall(1.5, -5.0, -1.0), _wall(1.5, -0.1, 5.0)])  # 0.9 m, off to the right
    sub = planner.subgoal(wide, goal, FOOTPRINT)
    assert math.atan2(sub[1], sub[0]) < 0


def test_the_path_keeps_to_room_the_body_can_turn_in_where_the_way_round_is_not_much_longer():
    # two gaps in a wall across the way: 0.81 m at y = -0.8 (the 0.6 m wide body fits, its corners' 0.72 m
    # circle does not) and 1.2 m at y = +1.6, neither on the straight line to the goal
    wall = np.concatenate([_wall(1.5, -5.0, -1.205), _wall(1.5, -0.395, 1.0), _wall(1.5, 2.2, 5.0)])
    goal = np.array([3.0, 0.0])
    roomy = SubgoalPlanner().subgoal(wall, goal, FOOTPRINT)
    assert roomy[1] > 0  # the wide gap
    tight = SubgoalPlanner(SubgoalConfig(turn_cost=1.0)).subgoal(wall, goal, FOOTPRINT)
    assert tight[1] < 0  # planned with the half width alone: the shorter way through the narrow gap
    # the subgoal's length is the path's in metres, not its cost: about 2 x 2.2 m by the wide gap
    assert 4.2 < np.hypot(*roomy) < 5.0


def test_a_robot_standing_close_beside_a_wall_still_finds_the_way():
    planner = SubgoalPlanner()
    side = np.stack([np.arange(-2.0, 2.0, 0.02), np.full(200, 0.33)], -1)  # 3 cm from its left side
    across = _wall(1.0, -1.0, 0.34)
    sub = planner.subgoal(np.concatenate([side, across]), np.array([3.0, 0.0]), FOOTPRINT)
    assert sub[1] < 0  # around the wall across, to the right


def test_a_goal_beyond_the_grid_is_planned_to_through_its_edge():
    planner = SubgoalPlanner(SubgoalConfig(extent_m=3.0))
    goal = np.array([8.0, 0.0])
    assert np.array_equal(planner.subgoal(np.zeros((0, 2)), goal, FOOTPRINT), goal)
    sub = planner.subgoal(_wall(1.5, -1.0, 3.0), goal, FOOTPRINT)
    assert sub[1] < 0 and np.hypot(*sub) > 8.0


def test_guide_plans_only_for_a_stalled_robot_until_it_has_made_progress():
    config = SubgoalConfig(stall_s=1.0, progress_m=0.5, follow_s=3.0)
    guide = SubgoalPlanner(config, dt=0.1)
    wall = _wall(1.5, -1.0, 3.0)
    goal = np.array([3.0, 0.0])
    for _ in range(10):  # progress is judged over 1 s: 11 distances, 10 steps apart
        assert np.array_equal(guide.guide(wall, goal, FOOTPRINT), goal)
    assert guide.guide(wall, goal, FOOTPRINT)[1] < 0  # no progress in 1 s: around the wall's open end
    assert np.array_equal(guide.guide(wall, goal - (0.6, 0.0), FOOTPRINT), goal - (0.6, 0.0))  # 0.6 m nearer: done
    moving = SubgoalPlanner(config, dt=0.1)
    for step in range(30):  # a robot that keeps coming nearer is never diverted
        shift = np.array([5.0 - 0.1 * step, 0.0])
        assert np.array_equal(moving.guide(wall + shift, goal + shift, FOOTPRINT), goal + shift)
    stuck = SubgoalPlanner(config, dt=0.1)
    diverted = [stuck.guide(wall, goal, FOOTPRINT)[1] < 0 for _ in range(60)]
    assert (
        not any(diverted[:10]) and all(diverted[10:40]) and not diverted[40]
    )  # at most follow_s = 3 s, then the goal again


def test_replanning_always_gives_a_moving_robot_the_way_around_and_the_clear_line_the_goal():
    config = SubgoalConfig(stall_s=1.0, progress_m=0.5, replan="always")
    guide = SubgoalPlanner(config, dt=0.1)
    wall = _wall(1.5, -1.0, 3.0)
    goal = np.array([3.0, 0.0])
    for step in range(30):  # coming nearer all the time, never stalled, yet led around the wall from the start
        shift = np.array([1.0 - 0.06 * step, 0.0])
        assert guide.guide(wall + shift, goal + shift, FOOTPRINT)[1] < 0
        assert guide.following == 0
    assert np.array_equal(guide.guide(np.zeros((0, 2)), goal, FOOTPRINT), goal)  # a clear line: the goal itself
    with pytest.raises(ConfigError, match="replan"):
        SubgoalConfig(replan="sometimes")


def test_the_deployed_planner_gives_its_stalled_policy_the_subgoal_of_what_it_remembers():
    args = np.array([3.0, 0.0]), np.zeros(2), FOOTPRINT, (1.0, 1.0, 1.0, 1.0)
    config = EnvConfig(fov_deg=80.0)
    angles = config.bin_angles()
    scan = np.minimum(1.5 / np.cos(angles), 5.0)  # a wall 1.5 m ahead across the whole view
    bearings = {}
    for subgoal in (SubgoalConfig(), None):
        planner = LocalPlanner(config, subgoal=subgoal)
        for _ in range(round(SubgoalConfig().stall_s / config.dt) + 1):  # standing still in front of it
            obs = planner.observation(scan, *args)
        _, sin_b, cos_b = obs[OBS["goal"]]
        bearings[subgoal is None] = math.atan2(sin_b, cos_b)
    assert bearings[True] == 0.0  # the goal straight ahead
    assert abs(bearings[False]) > math.radians(20)  # around the wall's end, which the view does not reach


class _Creeper(LocalPlanner):
    """A policy that creeps and barely turns, whatever the goal (as the built-in one does beside a wall)."""

    def command(self, obs, footprint, limits):
        return 0.01, 0.05


def test_a_stall_with_the_goal_beside_the_robot_turns_it_in_place_toward_the_goal_first():
    config = EnvConfig(fov_deg=80.0)
    planner = _Creeper(config, subgoal=SubgoalConfig())
    limits = (1.0, 1.0, 1.0, 1.0)
    open_scan = np.full(64, np.inf)
    yaw, velocity, commands = 0.0, (0.0, 0.0), []
    for _ in range(round(SubgoalConfig().stall_s / config.dt) + 40):
        goal_world = np.array([0.0, 2.0])  # 2 m to the left of the start, 90 deg off the heading
        c, s = math.cos(yaw), math.sin(yaw)
        goal = np.array([c * goal_world[0] + s * goal_world[1], -s * goal_world[0] + c * goal_world[1]])
        velocity = planner.act(open_scan, goal, velocity, FOOTPRINT, limits)
        commands.append(velocity)
        yaw += velocity[1] * config.dt
    stall = round(SubgoalConfig().stall_s / config.dt)
    assert all(w == 0.05 for _, w in commands[:stall])  # the policy's own commands until the stall
    spin = commands[stall : stall + 20]
    assert all(v < 0.011 for v, _ in spin) and max(w for _, w in spin) == 1.0  # in place, at w_max
    assert abs(math.remainder(yaw - math.pi / 2, 2 * math.pi)) < math.radians(SubgoalConfig().spin_until_deg) + 0.1
    assert commands[-1][1] == 0.05  # facing the goal, the policy has it back


def test_the_way_round_a_box_keeps_its_side_until_the_other_is_clearly_shorter():
    box = np.concatenate([_wall(1.5, -0.8, 0.8), _wall(1.7, -0.8, 0.8)])  # 1.6 m wide, across the line
    planner = SubgoalPlanner()

    def side(goal_y: float) -> float:
        return float(np.sign(planner.subgoal(box, np.array([3.0, goal_y]), FOOTPRINT)[1]))

    assert side(0.1) == 1  # the left way is a little shorter
    assert side(-0.1) == 1  # the right one is now, but not by side_switch_m: no flip
    assert side(-1.5) == -1  # clearly shorter on the right: it switches
    fresh = SubgoalPlanner(SubgoalConfig(side_switch_m=0.0))
    assert np.sign(fresh.subgoal(box, np.array([3.0, 0.1]), FOOTPRINT)[1]) == 1
    assert np.sign(fresh.subgoal(box, np.array([3.0, -0.1]), FOOTPRINT)[1]) == -1  # without hysteresis it flips


def _post(x: float, y: float, radius: float = 0.03) -> np.ndarray:
    """Points round a post at (x, y), base frame, metres."""
    a = np.linspace(0, 2 * math.pi, 12, endpoint=False)
    return np.stack([x + radius * np.cos(a), y + radius * np.sin(a)], -1)


def test_a_gap_narrower_than_the_body_is_closed_and_a_wider_one_is_not():
    wide_body = (0.17, 0.17, 0.4)  # DMR3: 0.8 m wide, needs 0.83 m with the clearance
    narrow = np.concatenate([_post(1.5, 0.35), _post(1.5, -0.35)])  # 0.64 m between the posts' faces
    closed = closed_gaps(narrow, wide_body, 0.03, 2.5, 0.05)
    across = closed[np.abs(closed[:, 0] - 1.5) < 0.05]
    assert len(across) and across[:, 1].min() < -0.25 and across[:, 1].max() > 0.25  # a wall from post to post
    wide = np.concatenate([_post(1.5, 0.5), _post(1.5, -0.5)])  # 0.94 m: passable
    assert len(closed_gaps(wide, wide_body, 0.03, 2.5, 0.05)) == 0
    assert len(closed_gaps(narrow, (0.17, 0.17, 0.2), 0.03, 2.5, 0.05)) == 0  # a 0.4 m wide body passes it
    around_robot = np.concatenate([_post(0.0, 0.44), _post(0.0, -0.44)])  # the robot stands in a 0.82 m gap
    assert len(closed_gaps(around_robot, wide_body, 0.03, 2.5, 0.05)) == 0


class _Recorder(LocalPlanner):
    """A policy that stands still and keeps the observations it is given."""

    def command(self, obs, footprint, limits):
        self.seen_obs = obs
        return 0.0, 0.0


@pytest.mark.parametrize("close", [True, False])
def test_the_policy_sees_a_wall_across_a_gap_it_cannot_pass_and_the_shield_the_real_scan(close):
    assert not SubgoalConfig().close_gaps  # off by default: a tie in the closed loop
    config = EnvConfig(fov_deg=80.0)
    planner = _Recorder(config, subgoal=SubgoalConfig(close_gaps=close))
    posts = np.concatenate([_post(1.5, 0.35), _post(1.5, -0.35)])
    ranges = np.full(64, np.inf)
    angles = planner.angles.astype(np.float64)
    for x, y in posts:  # what a scan of the two posts reads
        b = int(np.argmin(np.abs(angles - math.atan2(y, x))))
        ranges[b] = min(ranges[b], math.hypot(x, y))
    planner.act(ranges, np.array([4.0, 0.0]), (0.0, 0.0), (0.17, 0.17, 0.4), (0.5, 1.5, 0.8, 3.0))
    ahead = planner.seen_obs[OBS["scan"]][np.abs(angles) < 0.1]
    if close:
        assert np.all(ahead < 1.6)  # the wall between the posts
    else:
        assert np.all(ahead == config.range_max)
    assert np.array_equal(planner._scan == config.range_max, ~np.isfinite(ranges))  # the shield's: real readings


def test_closing_gaps_leaves_what_the_policy_sees_of_a_wall_and_a_post_as_it_is():
    # points along a wall and round a thick post, no gap between them: the scan and the ring the policy is given
    # stay as they are (a segment along the wall lies on it; one across the post lies behind its face)
    wall = np.stack([np.full(60, 1.2), np.linspace(-1.5, 1.5, 60)], -1)
    points = np.concatenate([wall, _post(0.4, -0.9, 0.15)])  # 0.65 m apart: a 0.36 m wide body passes
    planner = LocalPlanner(EnvConfig(fov_deg=80.0), subgoal=SubgoalConfig(close_gaps=True))
    gaps = closed_gaps(points, (0.285, 0.285, 0.18), 0.03, 2.5, 0.05)
    scan, ring = planner._with_points(np.full(64, 5.0), np.full(64, 5.0, np.float32), points)
    scan_closed, ring_closed = planner._with_points(scan, ring, gaps)
    np.testing.assert_allclose(scan_closed, scan, atol=1e-3)
    np.testing.assert_allclose(ring_closed, ring, atol=1e-3)
