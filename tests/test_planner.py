"""The planner's training world, the DWA baseline and the deployment wrapper of DRL-DCLP."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
import shapely.affinity
from hypothesis import given
from hypothesis import strategies as st

from agninav.errors import InputError
from agninav.planner.dwa import DWAPlanner
from agninav.planner.env import OBS, SEE_THROUGH_M, BatchedNavEnv, EnvConfig, NavEnv
from agninav.planner.evaluate import (
    EpisodeResult,
    Evaluation,
    dwa_actions,
    failed_episodes,
    fixed_episodes,
    plot_trajectories,
    run,
    write_episodes,
)
from agninav.planner.local import LocalPlanner
from agninav.planner.memory import MEMORY_ANGLES, ScanMemory
from agninav.planner.sampling import (
    A_RANGE,
    MAX_SIDE_M,
    V_RANGE,
    Curriculum,
    group_perimeters,
    sample_footprint,
    sample_limits,
    size_group,
)
from agninav.planner.world import (
    TABLE_DEPTH_M,
    WorldBatch,
    footprint_collides,
    random_world,
    ray_cast,
    table_stretch,
)


def _rect_polygon(cx, cy, hx, hy, yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    corners = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]]) @ np.array([[c, s], [-s, c]]) + (cx, cy)
    return shapely.Polygon(corners)


def _robot_polygon(pose, footprint):
    l1, l2, hw = footprint
    c, s = math.cos(pose[2]), math.sin(pose[2])
    corners = np.array([[l1, hw], [-l2, hw], [-l2, -hw], [l1, -hw]]) @ np.array([[c, s], [-s, c]]) + pose[:2]
    return shapely.Polygon(corners)


coords = st.floats(-2.0, 2.0)
sizes = st.floats(0.05, 1.0)
angles = st.floats(-math.pi, math.pi)


@given(
    rect=st.tuples(coords, coords, sizes, sizes, angles),
    circle=st.tuples(coords, coords, sizes),
    pose=st.tuples(coords, coords, angles),
    footprint=st.tuples(sizes, sizes, sizes),
)
def test_collision_test_matches_shapely_for_rotated_rectangles_and_circles(rect, circle, pose, footprint):
    world = WorldBatch.empty(1)
    world.set_world(0, [rect], [circle])
    got = footprint_collides(world, np.array([pose], np.float32), np.array([footprint], np.float32))[0]
    robot = _robot_polygon(np.array(pose), footprint)
    expected_rect = robot.intersects(_rect_polygon(*rect))
    gap = robot.distance(shapely.Point(circle[:2])) - circle[2]
    if abs(robot.distance(_rect_polygon(*rect))) < 1e-4 or abs(gap) < 1e-4:
        return  # touching within float32 precision: either answer is right
    assert got == (expected_rect or gap < 0)


def test_ray_cast_distances():
    world = WorldBatch.empty(2)
    world.set_world(0, [(3.0, 0.0, 0.5, 2.0, 0.0)], [])
    world.set_world(1, [(0.0, 5.0, 1.0, 1.0, math.pi / 4)], [(2.0, 0.0, 0.5)])
    angles = np.array([[0.0, math.pi / 2, math.pi], [math.pi / 2, 0.0, math.pi]], np.float32)
    ranges = ray_cast(world, np.zeros((2, 2), np.float32), angles, 6.0)
    np.testing.assert_allclose(ranges[0], [2.5, 6.0, 6.0], atol=1e-5)
    np.testing.assert_allclose(ranges[1], [5.0 - math.sqrt(2), 1.5, 6.0], atol=1e-5)


@given(
    rect=st.tuples(coords, coords, sizes, sizes, angles),
    circle=st.tuples(coords, coords, sizes),
    origin=st.tuples(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0)),
    angle=angles,
)
def test_ray_cast_matches_shapely(rect, circle, origin, angle):
    world = WorldBatch.empty(1)
    world.set_world(0, [rect], [circle])
    got = ray_cast(world, np.array([origin], np.float32), np.array([[angle]], np.float32), 6.0)[0, 0]
    o = shapely.Point(origin)
    obstacles = [_rect_polygon(*rect), shapely.Point(circle[:2]).buffer(circle[2], quad_segs=256)]
    if any(o.distance(shape.exterior) < 1e-3 for shape in obstacles):
        return  # the origin on an outline within float32 precision
    ray = shapely.LineString([origin, (origin[0] + 6.0 * math.cos(angle), origin[1] + 6.0 * math.sin(angle))])
    expected = 6.0
    for shape in obstacles:
        if shape.contains(o):
            expected = 0.0
        elif ray.intersects(shape):
            expected = min(expected, o.distance(ray.intersection(shape)))
    assert got == pytest.approx(expected, abs=2e-3)


def test_low_lying_obstacles_vanish_from_the_scan_inside_the_blind_range_but_still_collide():
    world = WorldBatch.empty(2)
    for i in range(2):  # a cable 1 m ahead, a wall 3 m ahead
        world.set_world(i, [(1.0, 0.0, 0.015, 1.0, 0.0), (3.0, 0.0, 0.1, 2.0, 0.0)], [], low=[True, False])
    angles = np.zeros((2, 1), np.float32)
    origins, headings = np.zeros((2, 2), np.float32), np.zeros(2)
    ranges = ray_cast(world, origins, angles, 5.0, blind=np.array([0.5, 1.2]), headings=headings)
    np.testing.assert_allclose(ranges[:, 0], [0.985, 2.9], atol=1e-5)  # seen from afar; passed over when near
    np.testing.assert_allclose(ray_cast(world, np.zeros((2, 2)), angles, 5.0)[:, 0], 0.985, atol=1e-5)
    # The blind range is a distance ahead: at 30 deg off the heading the cable's face lies 0.985 / cos 30 deg =
    # 1.14 m away but 0.985 m ahead, inside a blind range of 1.1 m (a radius would have shown it).
    slanted = np.full((2, 1), math.radians(30.0), np.float32)
    ranges = ray_cast(world, origins, slanted, 5.0, blind=np.array([1.1, 0.9]), headings=headings)
    np.testing.assert_allclose(ranges[:, 0], [2.9 / math.cos(math.radians(30.0)), 1.137], atol=1e-3)
    turned = ray_cast(world, origins, slanted, 5.0, blind=np.array([1.1, 1.1]), headings=np.radians([30.0, 0.0]))
    np.testing.assert_allclose(turned[:, 0], [1.137, 3.349], atol=1e-3)  # facing along the ray: 1.14 m ahead
    with pytest.raises(ValueError, match="headings"):
        ray_cast(world, origins, angles, 5.0, blind=np.array([0.5, 1.2]))
    on_cable = np.array([[1.0, 0.0, 0.0]] * 2, np.float32)
    assert footprint_collides(world, on_cable, np.full((2, 3), 0.2, np.float32)).all()
    with pytest.raises(ValueError, match="low-lying flags"):
        world.set_world(0, [(1.0, 0.0, 0.1, 0.1, 0.0)], [], low=[True, False])
    with pytest.raises(ValueError, match="blind_range_m"):
        EnvConfig(low_lying=True, blind_range_m=(1.0, 0.5))
    with pytest.raises(ValueError, match="memory_keyframe_m"):
        EnvConfig(memory_keyframe_m=-0.1)


@pytest.mark.parametrize("difficulty", range(4))
def test_low_lying_obstacles_are_added_after_the_ordinary_world_of_a_seed(difficulty):
    rects, circles, half, low = random_world(np.random.default_rng(7), difficulty)
    with_low = random_world(np.random.default_rng(7), difficulty, low_lying=True)
    assert not any(low) and with_low[1:3] == (circles, half)
    assert with_low[0][: len(rects)] == rects and with_low[3][len(rects) :] and all(with_low[3][len(rects) :])


def test_doorways_cross_the_start_goal_line_with_an_opening_barely_wider_than_the_robot():
    episodes = fixed_episodes(2, seed=777)
    env = BatchedNavEnv(len(episodes), EnvConfig(doorway_share=1.0, low_lying=True))
    env.reset(episodes)
    for i in range(len(episodes)):
        left, right = (
            shapely.affinity.rotate(shapely.box(x - hx, y - hy, x + hx, y + hy), yaw, use_radians=True)
            for x, y, hx, hy, yaw in env.world.rects[i, :2]
        )
        line = shapely.LineString([env.pose[i, :2], env.goal[i]])
        wall = shapely.MultiPolygon([left, right])
        opening = left.distance(right) - 2 * env.footprint[i, 2]
        assert 0.15 - 1e-4 <= opening <= 0.40 + 1e-4
        assert line.intersects(wall.convex_hull)  # the wall and its opening cross the start-goal line
        assert not footprint_collides(env.world.take(np.array([i])), env.pose[i : i + 1], env.footprint[i : i + 1])[0]
    with pytest.raises(ValueError, match="doorway_share"):
        EnvConfig(doorway_share=1.5)


def test_tables_put_four_legs_on_the_start_goal_line_some_passable_some_not():
    episodes = fixed_episodes(2, seed=778)
    env = BatchedNavEnv(len(episodes), EnvConfig(table_share=1.0))
    env.reset(episodes)
    gaps = []
    for i in range(len(episodes)):
        legs = env.world.circles[i, :4]
        assert env.world.circle_valid[i, :4].all() and np.all((legs[:, 2] >= 0.01) & (legs[:, 2] <= 0.025))
        start, goal, centre = env.pose[i, :2], env.goal[i], legs[:, :2].mean(axis=0)
        along = np.dot(centre - start, goal - start) / np.dot(goal - start, goal - start)
        assert 0.35 - 1e-3 <= along <= 0.65 + 1e-3
        assert shapely.LineString([start, goal]).distance(shapely.Point(centre)) <= 0.3 + 1e-4
        # legs in the order (left, near), (left, far), (right, near), (right, far)
        depth, gap = (
            np.linalg.norm(legs[1, :2] - legs[0, :2]),
            np.linalg.norm(legs[2, :2] - legs[0, :2]) - 2 * legs[0, 2],
        )
        assert 0.4 - 1e-4 <= depth <= 0.85 + 1e-4
        gaps.append(gap - 2 * env.footprint[i, 2])
        assert not footprint_collides(env.world.take(np.array([i])), env.pose[i : i + 1], env.footprint[i : i + 1])[0]
    assert min(gaps) < 0 < max(gaps) and all(-0.2 - 1e-4 <= g <= 0.6 + 1e-4 for g in gaps)
    plain = BatchedNavEnv(len(episodes), EnvConfig())
    plain.reset(episodes)
    assert not np.allclose(plain.world.circles, env.world.circles)
    with pytest.raises(ValueError, match="table_share"):
        EnvConfig(table_share=-0.1)


def test_a_table_stands_clear_of_the_doorway_on_the_same_line():
    """Both on at once: the table goes to the longer side of the wall, far enough for the robot to stand
    between them (these episodes had no solvable world when the two could overlap)."""
    episodes = [(1, 4, 0), (3, 4, 0), (3, 4, 2), (7, 4, 0), (10, 3, 1), (10, 3, 3), (17, 2, 2), (14, 4, 2)]
    env = BatchedNavEnv(len(episodes), EnvConfig(doorway_share=1.0, table_share=1.0, low_lying=True))
    env.reset(episodes)
    tables = 0
    for i in range(len(episodes)):
        start, goal = env.pose[i, :2].astype(np.float64), env.goal[i].astype(np.float64)
        line = goal - start
        door_at = np.dot(env.world.rects[i, 0, :2] - start, line) / np.dot(line, line)
        radius = float(np.hypot(max(env.footprint[i, 0], env.footprint[i, 1]), env.footprint[i, 2]))
        low, high = table_stretch(door_at, start, goal, radius)
        legs = env.world.circles[i, :4]
        if not (env.world.circle_valid[i, :4].all() and np.allclose(legs[:, 2], legs[0, 2])):  # no table: no room
            assert high <= low
            continue
        tables += 1
        keep = (TABLE_DEPTH_M[1] / 2 + radius + 0.1) / np.linalg.norm(goal - start)
        table_at = np.dot(legs[:, :2].mean(axis=0) - start, line) / np.dot(line, line)
        assert low - 1e-4 <= table_at <= high + 1e-4 and abs(table_at - door_at) >= keep - 1e-4
    assert tables >= 2


def test_sampled_footprints_and_limits_respect_the_paper_ranges():
    rng = np.random.default_rng(0)
    for group in range(5):
        lo, hi = group_perimeters(group)
        for _ in range(50):
            l1, l2, hw = sample_footprint(rng, group)
            perimeter = 2 * (l1 + l2) + 4 * hw
            assert lo - 1e-5 <= perimeter <= hi + 1e-5 and size_group(perimeter) in (group, min(group + 1, 4))
            assert l1 + l2 <= MAX_SIDE_M + 1e-6 and 2 * hw <= MAX_SIDE_M + 1e-6
    limits = np.array([sample_limits(rng) for _ in range(500)])
    assert V_RANGE[0] <= limits[:, 0].min() and limits[:, 0].max() <= V_RANGE[1]
    assert A_RANGE[0] <= limits[:, 2].min() and limits[:, 2].max() <= A_RANGE[1]


def test_curriculum_advances_only_past_the_threshold():
    c = Curriculum(threshold=0.8)
    assert (c.max_group, c.max_difficulty) == (1, 0)
    assert not c.update(0.79) and c.stage == 0
    assert c.update(0.85) and c.stage == 1
    for _ in range(10):
        c.update(1.0)
    assert c.final and c.stage == len(c.stages) - 1
    rng = np.random.default_rng(0)
    assert all(c.sample(rng)[0] <= 4 for _ in range(20))


def test_standard_first_adds_a_deployed_world_stage_after_the_last_standard_one():
    c = Curriculum(threshold=0.8, standard_first=True)
    for _ in range(len(c.stages) - 1):
        assert not c.deployed_world
        c.update(1.0)
    assert c.stage == len(c.stages) - 1 and not c.final and not c.deployed_world
    assert not c.update(0.5) and not c.deployed_world  # the last standard stage must pass too
    assert c.update(0.9) and c.final and c.deployed_world
    assert (c.max_group, c.max_difficulty) == c.stages[-1]
    assert not c.update(1.0) and c.stage == len(c.stages)
    assert Curriculum().deployed_world  # without standard_first the run's world is used from the start


def _open_env(fov=360.0, shield=False, **config):
    env = BatchedNavEnv(1, EnvConfig(fov_deg=fov, range_noise_m=0.0, shield=shield, **config), seed=0)
    env.reset([(1, 0, 0)])
    env.world.set_world(0, [(0.0, 20.0, 20.0, 0.1, 0.0)], [])  # one far wall
    env.pose[0] = (0.0, 0.0, 0.0)
    env.goal[0] = (3.0, 0.0)
    env.footprint[0] = (0.3, 0.3, 0.2)
    env.limits[0] = (1.0, 2.0, 0.5, 3.0)
    env.velocity[0] = 0.0
    return env


def test_reward_kinematics_and_outcomes():
    env = _open_env()
    reward, success, collision, timeout = env.advance(np.array([[1.0, 0.0]]))  # full speed ahead
    # The acceleration limit (0.5 m/s^2) allows 0.05 m/s after one 0.1 s step: progress 0.005 m.
    assert env.velocity[0, 0] == pytest.approx(0.05)
    assert reward[0] == pytest.approx(2 * 0.005, abs=1e-6) and not (success[0] or collision[0] or timeout[0])
    env.pose[0] = (2.75, 0.0, 0.0)
    reward, success, *_ = env.advance(np.array([[-1.0, 0.0]]))
    assert success[0] and 10.0 <= reward[0] <= 10.1
    env = _open_env()
    env.world.set_world(0, [(0.55, 0.0, 0.2, 1.0, 0.0)], [])  # a wall 0.05 m ahead of the front
    env.velocity[0] = (0.5, 0.0)
    reward, success, collision, _ = env.advance(np.array([[1.0, 0.0]]))
    assert collision[0] and reward[0] < -9.0
    env = _open_env()
    env.steps[0] = env.config.max_steps - 1
    *_, timeout = env.advance(np.array([[-1.0, 0.0]]))
    assert timeout[0]


@pytest.mark.parametrize(("margin", "penalised"), [(0.0, False), (0.03, False), (0.08, True)])
def test_near_miss_costs_a_step_with_an_obstacle_inside_the_margin(margin, penalised):
    rewards = []
    for near_miss_m in (0.0, margin):
        env = _open_env(near_miss_m=near_miss_m)
        env.world.set_world(0, [(0.0, 0.26, 2.0, 0.01, 0.0)], [])  # a wall beside the robot, 5 cm off its side
        reward, success, collision, _ = env.advance(np.array([[1.0, 0.0]]))
        assert not (success[0] or collision[0])
        rewards.append(reward[0])
    assert rewards[1] - rewards[0] == pytest.approx(-0.2 if penalised else 0.0)


def test_near_miss_options_are_checked():
    with pytest.raises(ValueError, match="near_miss_m = 0.8"):
        EnvConfig(near_miss_m=0.8)
    with pytest.raises(ValueError, match="near_miss_reward = 1.0"):
        EnvConfig(near_miss_reward=1.0)


@given(
    actions=st.lists(
        st.tuples(
            st.one_of(st.floats(-3, 3), st.just(float("nan"))), st.one_of(st.floats(-3, 3), st.just(float("nan")))
        ),
        min_size=5,
        max_size=5,
    )
)
@pytest.mark.parametrize("shield", [False, True])
def test_commands_never_exceed_the_limits(shield, actions):
    env = _open_env(shield=shield)
    for a in actions:
        before = env.velocity[0].copy()
        env.advance(np.array([a], np.float32))
        v, w = env.velocity[0]
        v_max, w_max, a_max, alpha_max = env.limits[0]
        assert 0.0 <= v <= v_max + 1e-6 and abs(w) <= w_max + 1e-6
        assert abs(v - before[0]) <= a_max * 0.1 + 1e-5 and abs(w - before[1]) <= alpha_max * 0.1 + 1e-5


@pytest.mark.parametrize("backup", [False, True])
def test_a_robot_held_at_a_wall_backs_up_only_with_the_back_up(backup):
    env = BatchedNavEnv(1, EnvConfig(fov_deg=360.0, range_noise_m=0.0, shield=True, shield_backup=backup), seed=0)
    env.reset([(1, 0, 0)])
    env.world.set_world(0, [(0.358, 0.0, 0.05, 0.5, 0.0)], [])  # its face 8 mm ahead of the front edge
    env.pose[0], env.goal[0], env.velocity[0] = (0.0, 0.0, 0.0), (3.0, 0.0), 0.0
    env.footprint[0], env.limits[0] = (0.3, 0.3, 0.2), (1.0, 2.0, 0.5, 3.0)
    env.memory.clear()
    env.sense()
    xs, vs = [], []
    for _ in range(30):  # the policy keeps asking for "ahead and left"; turning swings a corner into the wall
        _, _, collision, _ = env.advance(np.array([[1.0, 0.5]], np.float32))
        assert not collision[0]
        xs.append(env.pose[0, 0])
        vs.append(env.velocity[0, 0])
    if backup:
        assert min(xs) <= -0.14 and min(vs) >= -0.1 - 1e-6  # backup_m 0.15 m at no more than 0.1 m/s
    else:
        assert min(xs) >= -1e-6 and max(np.abs(vs)) < 0.05  # held: it waits


def test_scan_sees_the_wall_in_the_right_bins():
    env = _open_env(fov=80.0)
    env.world.set_world(0, [(2.0, 1.0, 0.1, 0.3, 0.0)], [])  # ahead-left
    env.sense()
    scan = env.observe()[0, OBS["scan"]]
    hit = np.flatnonzero(scan < env.config.range_max)
    assert len(hit) and (env.angles[hit] > 0).all()  # REP-103: left is positive
    np.testing.assert_allclose(scan[hit].min(), 1.9 / math.cos(env.angles[hit][np.argmin(scan[hit])]), atol=0.05)


def test_scan_memory_keeps_what_left_the_view_where_it_is():
    env = _open_env(fov=80.0)
    env.memory.clear()
    env.world.set_world(0, [(2.0, 0.0, 0.1, 0.3, 0.0)], [])  # a post 1.9 m straight ahead
    env.sense()
    env.velocity[0] = 0.0
    env.limits[0] = (1.0, math.pi, 1.0, 4 * math.pi)
    for _ in range(5):  # turn left in place, ~90 deg in 0.5 s; the post leaves the 80 deg view
        env.advance(np.array([[-1.0, 1.0]], np.float32))
    obs = env.observe()[0]
    assert (obs[OBS["scan"]] == env.config.range_max).all()
    yaw = env.pose[0, 2]
    ring = obs[OBS["memory"]]
    nearest = int(np.argmin(ring))
    # The post is now at bearing -yaw (to the right), still ~1.9 m from the base origin.
    assert abs(math.remainder(float(MEMORY_ANGLES[nearest]) + yaw, 2 * math.pi)) < 2 * math.pi / 64 + 0.05
    np.testing.assert_allclose(ring[nearest], 1.9, atol=0.08)
    env.memory.clear()
    assert (env.observe()[0, OBS["memory"]] == env.config.range_max).all()


def test_scan_memory_forgets_after_its_steps_keyframes():
    memory = ScanMemory(1, steps=3, beams=2)
    angles = np.array([0.0, 0.5], np.float32)
    turn = np.array([0.0]), np.array([0.0]), np.array([0.1])  # 0.1 rad: enough for a new keyframe
    memory.add(np.array([[1.0, 9.0]]), angles)
    for _ in range(2):
        memory.move(*turn)
        memory.add(np.array([[9.0, 9.0]]), angles)
    assert memory.ring().min() == pytest.approx(1.0)
    memory.move(*turn)
    memory.add(np.array([[9.0, 9.0]]), angles)  # the fourth keyframe overwrites the first
    assert memory.ring().min() == memory.range_max
    memory.move(*turn)
    memory.add(np.array([[2.0, np.nan]]), angles)
    memory.move_by_velocity(np.array([1.0]), np.array([0.0]), 0.5)  # drive 0.5 m toward the point
    assert memory.ring().min() == pytest.approx(1.5, abs=1e-5)


def test_scan_memory_of_a_robot_that_barely_moves_keeps_its_keyframes():
    memory = ScanMemory(1, steps=3, beams=2)
    angles = np.array([0.0, 0.5], np.float32)
    memory.add(np.array([[1.0, 9.0]]), angles)
    memory.move(np.array([0.1]), np.array([0.0]), np.array([0.0]))
    memory.add(np.array([[9.0, 2.0]]), angles)
    for _ in range(20):  # 20 scans while creeping 1 mm each: they replace the last keyframe, not the first
        memory.move(np.array([0.001]), np.array([0.0]), np.array([0.0]))
        memory.add(np.array([[9.0, 9.0]]), angles)
    ring = memory.ring()[0]
    assert ring.min() == pytest.approx(1.0 - 0.1 - 0.02, abs=1e-5)  # the first scan's point, carried along
    # The second keyframe's point stays: the scans that replaced it saw nothing nearer in its bin (a camera
    # bobbing on a gait sees a cable in one frame and not the next). A nearer reading takes its place.
    assert (ring < memory.range_max).sum() == 2
    assert np.sort(np.hypot(*memory.points(0).T))[1] == pytest.approx(2.0 - 0.02, abs=0.01)
    memory.move(np.array([0.001]), np.array([0.0]), np.array([0.0]))
    memory.add(np.array([[9.0, 1.5]]), angles)
    assert np.sort(np.hypot(*memory.points(0).T)).tolist() == pytest.approx([0.879, 1.5], abs=1e-3)
    memory.clear()
    memory.add(np.array([[3.0, 9.0]]), angles)  # after clear() the first scan is a keyframe
    assert memory.ring().min() == pytest.approx(3.0)


def test_scan_memory_forgets_points_the_footprint_covers_and_gives_the_points_where_they_are():
    memory = ScanMemory(2, steps=2, beams=3)
    angles = np.array([-0.3, 0.0, 0.3], np.float32)
    ranges = np.array([[0.5, 1.0, 2.0], [0.5, 1.0, 2.0]])
    memory.add(ranges, angles)
    memory.clear_footprint(np.array([[0.6, 0.2, 0.3], [0.2, 0.2, 0.2]]))  # robot 0 now covers the 0.5 m point
    ring = memory.ring()
    assert np.sort(ring[0])[:2] == pytest.approx([1.0, 2.0]) and ring[1].min() == pytest.approx(0.5)
    points = [memory.points(i) for i in range(2)]
    # The points themselves, not the bins' centre angles (a bin is 5.6 deg wide; +-0.3 rad is off-centre).
    expected = np.array([[r * math.cos(a), r * math.sin(a)] for r, a in zip([1.0, 2.0], [0.0, 0.3], strict=True)])
    np.testing.assert_allclose(points[0][np.argsort(np.hypot(*points[0].T))], expected, atol=1e-6)
    assert len(points[1]) == 3 and np.hypot(*points[1].T).min() == pytest.approx(0.5)


def test_scan_memory_sees_through_what_a_new_scan_reads_farther_but_not_inside_the_blind_range():
    memory = ScanMemory(1, steps=4, beams=4)
    angles = np.array([-0.3, -0.1, 0.1, 0.3], np.float32)  # 0.2 rad bins over +-0.4 rad
    memory.add(np.array([[1.0, 1.0, 0.4, 1.0]]), angles)  # an under-estimate at 1 m, a cable at 0.4 m
    memory.move(np.array([0.1]), np.array([0.0]), np.array([0.0]))
    far = np.array([[2.0, 1.0, 2.0, np.nan]])  # bin 1 reads 1 m again; bin 3 sees nothing (unknown)
    memory.add(far, angles)
    memory.clear_seen_through(far, angles, blind=0.5, margin=0.1)
    points = np.hypot(memory.x, memory.y)[memory.valid]
    # Bin 0's 0.9 m point is seen through; bin 1's 0.9 m point lies within the margin of its 1 m reading;
    # the cable (0.3 m, inside the blind range) and bin 3's point (unknown now) stay.
    assert sorted(np.round(points, 2)) == pytest.approx([0.3, 0.9, 0.9, 1.0, 2.0, 2.0])
    memory.move(*(np.array([v]) for v in (0.0, 0.0, 0.6)))  # turn left 0.6 rad: only bin 3's point stays in view
    memory.clear_seen_through(np.full((1, 4), -np.inf), angles, blind=0.0, margin=0.1)  # too close: sees nothing
    assert memory.valid.sum() == 6
    memory.clear_seen_through(np.full((1, 4), np.inf), angles, blind=0.0, margin=0.1)  # free: sees through it
    points = np.hypot(memory.x, memory.y)[memory.valid]
    assert sorted(np.round(points, 2)) == pytest.approx([0.3, 0.9, 1.0, 2.0, 2.0])


def test_scan_memory_blind_range_is_a_distance_ahead_not_a_radius():
    # A camera blind to 0.67 m ahead: a cable 0.78 m off at 35 deg lies 0.64 m ahead, out of the image, and a
    # scan that reads farther there says nothing about it; the same cable at 10 deg (0.77 m ahead) is in view.
    angles = np.radians(np.linspace(-38.75, 38.75, 32)).astype(np.float32)  # 2.5 deg bins over 80 deg
    kept = {}
    for bearing in (-35.0, -10.0):
        memory = ScanMemory(1, steps=2, beams=32)
        cable = np.full((1, 32), np.inf)
        cable[0, np.argmin(np.abs(angles - math.radians(bearing)))] = 0.78
        memory.add(cable, angles)
        for _ in range(3):
            memory.clear_seen_through(np.full((1, 32), 3.0), angles, blind=0.67, margin=0.1, scans=3)
        kept[bearing] = memory.valid.sum()
    assert kept == {-35.0: 1, -10.0: 0}


def test_scan_memory_forgets_only_after_scans_in_a_row_see_through_a_point():
    memory = ScanMemory(1, steps=4, beams=1)
    angle, far, at = np.array([0.0], np.float32), np.array([[3.0]]), np.array([[1.05]])
    memory.add(np.array([[1.0]]), angle)
    for reading in (far, at, far, far):  # a reading at the point (within the margin) starts the count again
        memory.clear_seen_through(reading, angle, blind=0.0, margin=0.1, scans=3)
    assert memory.valid.sum() == 1
    memory.clear_seen_through(far, angle, blind=0.0, margin=0.1, scans=3)
    assert memory.valid.sum() == 0


def test_deployed_memory_forgets_a_phantom_the_camera_sees_through_unless_told_not_to():
    rings = {}
    for see_through in (0.1, None):
        planner = LocalPlanner(EnvConfig(view_blind_m=0.5, memory_see_through_m=see_through))
        args = np.array([5.0, 0.0]), np.array([1.0, 0.0]), (0.2, 0.2, 0.2), (1.0, 1.0, 1.0, 1.0)
        planner.observation(np.full(64, 1.0), *args)  # an under-estimate of the obstacle 3 m ahead
        for step in range(1, planner.config.memory_see_through_scans + 1):  # 0.1 m on per scan: new keyframes
            rings[see_through] = planner.observation(np.full(64, 3.0 - 0.1 * step), *args)[OBS["memory"]]
    in_view = np.abs(MEMORY_ANGLES) < math.radians(30)
    assert rings[0.1][in_view] == pytest.approx(2.7, abs=0.03)
    assert rings[None][in_view] == pytest.approx(0.7, abs=0.03)


DEPLOYED_WORLDS = {
    "default": EnvConfig(),
    "360 deg, shield with back-up": EnvConfig(fov_deg=360.0, shield=True, shield_backup=True),
    "camera, shield over seen floor, every obstacle kind": EnvConfig(
        fov_deg=80.0,
        shield=True,
        shield_backup=True,
        shield_seen_only="recovering",
        low_lying=True,
        doorway_share=0.5,
        table_share=0.5,
        memory_see_through_m=SEE_THROUGH_M,
    ),
}


@pytest.mark.parametrize("name", DEPLOYED_WORLDS)
def test_gymnasium_and_sb3_env_checkers_pass(name):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    gym_check(NavEnv(DEPLOYED_WORLDS[name]), skip_render_check=True)
    sb3_check(NavEnv(DEPLOYED_WORLDS[name]), warn=False)


def test_a_backing_up_robot_observes_a_velocity_inside_the_declared_bounds():
    config = DEPLOYED_WORLDS["360 deg, shield with back-up"]
    env = BatchedNavEnv(16, config, seed=4)
    space = NavEnv(config).observation_space
    obs = env.reset()
    lowest = np.inf
    for _ in range(300):  # full speed ahead: robots get held at obstacles and the shield backs them up
        obs, *_ = env.step(np.tile([1.0, 0.0], (16, 1)).astype(np.float32))
        assert all(space.contains(o) for o in obs)
        lowest = min(lowest, float(obs[:, OBS["velocity"]][:, 0].min()))
    assert lowest < 0.0  # a back-up was observed, and it stayed inside the bounds


def test_dwa_reaches_open_goals_and_refuses_to_drive_into_a_wall():
    config = EnvConfig(fov_deg=360.0)
    dwa = DWAPlanner(config.bin_angles(), config.range_max)
    result = run(dwa_actions(config), fixed_episodes(4, seed=3, max_group=1, max_difficulty=0), config)
    assert result.rate("success") >= 0.6 and result.rate("collision") <= 0.2
    angles = config.bin_angles()
    wall = np.where(np.abs(angles) < 0.6, 0.35 / np.cos(angles), 5.0)  # a wall 0.35 m ahead
    v, _ = dwa.act(wall, np.array([3.0, 0.0]), np.array([0.5, 0.0]), (0.3, 0.3, 0.2), (1.0, 2.0, 1.0, 3.0))
    assert v < 0.5  # brakes rather than keeps going into the wall


def test_evaluation_lists_every_episode_and_draws_the_failures_collisions_first(tmp_path):
    episodes = fixed_episodes(1, seed=5, max_group=1, max_difficulty=1)  # 4 episodes
    outcomes = ["timeout", "success", "collision", "timeout"]
    evaluation = Evaluation(
        [
            EpisodeResult(o, g, d, 0.5 + i, 10 * i + 1, np.zeros((2, 3)), np.array([0.3, 0.2, 0.25]), np.ones(2))
            for i, (o, (_, g, d)) in enumerate(zip(outcomes, episodes, strict=True))
        ]
    )
    assert failed_episodes(evaluation) == [2, 0, 3]
    assert failed_episodes(evaluation, count=2) == [2, 0]
    write_episodes(tmp_path / "e.csv", evaluation, episodes)
    lines = (tmp_path / "e.csv").read_text().splitlines()
    assert lines[0].split(",")[0] == "index" and len(lines) == 5
    row = lines[3].split(",")
    assert row[:4] == ["2", str(episodes[2][0]), str(episodes[2][1]), str(episodes[2][2])]
    assert row[-2:] == ["collision", "21"] and float(row[-3]) == 2.5
    plot_trajectories(tmp_path / "f.png", evaluation, episodes, EnvConfig(), failed_episodes(evaluation))
    assert (tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="no episodes"):
        plot_trajectories(tmp_path / "g.png", evaluation, episodes, EnvConfig(), [])
    assert not (tmp_path / "g.png").exists()


@pytest.mark.parametrize("kind", ["dclp", "dwa"])
def test_deployment_planners_follow_the_safety_rules(kind):
    from agninav.planner.dwa import DWALocalPlanner

    config = EnvConfig()
    if kind == "dclp":
        pytest.importorskip("torch")
        from agninav.planner.dclp import DclpPlanner, SB3BatchedEnv, make_sac

        planner = DclpPlanner(make_sac(SB3BatchedEnv(BatchedNavEnv(2, config)), config, seed=0), config)
        assert planner.shield is not None  # deployed behind the safety shield unless told otherwise
        assert planner.subgoal is not None  # with the stall recoveries unless told otherwise
    else:
        planner = DWALocalPlanner(config)
    scan = np.full(64, 3.0)
    limits = (0.5, 1.0, 0.8, 2.0)
    with pytest.raises(InputError, match="64 bins"):
        planner.act(np.ones(10), (1.0, 0.0), (0.0, 0.0), (0.2, 0.2, 0.2), limits)
    with pytest.raises(InputError, match="goal"):
        planner.act(scan, (np.nan, 0.0), (0.0, 0.0), (0.2, 0.2, 0.2), limits)
    assert planner.act(np.full(64, np.nan), (1.0, 0.0), (0.3, 0.0), (0.2, 0.2, 0.2), limits) == (0.0, 0.0)
    rng = np.random.default_rng(0)
    for _ in range(20):
        weird = rng.choice([np.inf, -np.inf, np.nan, 0.05, 2.0, 9.0], 64)
        v0, w0 = rng.uniform(0, 0.5), rng.uniform(-1, 1)
        v, w = planner.act(weird, rng.uniform(-5, 5, 2), (v0, w0), (0.2, 0.3, 0.25), limits)
        assert 0 <= v <= 0.5 and abs(w) <= 1.0
        assert abs(v - v0) <= 0.08 + 1e-9 and abs(w - w0) <= 0.2 + 1e-9
    obs = planner.observation(np.full(64, np.inf), (1.0, 1.0), (0.0, 0.0), (3.0, 0.2, 0.2), (5.0, 1.0, 1.0, 1.0))
    assert np.isfinite(obs).all() and obs[OBS["scan"]].max() == config.range_max
    assert obs[OBS["footprint"]][0] == MAX_SIDE_M and obs[OBS["limits"]][0] == V_RANGE[1]  # clamped for the net


@pytest.mark.slow
def test_training_improves_success_over_the_untrained_policy():
    """A real learning check (seeded, ~3 min on 2 cores): 50k steps of SAC on the easiest stage."""
    from agninav.planner.dclp import SB3BatchedEnv, make_sac
    from agninav.planner.evaluate import sac_actions

    config = EnvConfig()
    easy = fixed_episodes(6, seed=7, max_group=1, max_difficulty=0)
    env = BatchedNavEnv(8, config, seed=3, curriculum=Curriculum(stages=((1, 0),)))
    model = make_sac(SB3BatchedEnv(env), config, seed=3)
    before = run(sac_actions(model), easy, config).rate("success")
    model.learn(50_000)
    after = run(sac_actions(model), easy, config)
    assert after.rate("success") >= max(0.5, before + 0.3), (before, after.table())


def test_the_dclp_critic_trains_exactly_as_sb3s_and_loads_sb3_checkpoints(tmp_path):
    """DclpSACPolicy skips the critic extractor's graph in the actor loss and pools before the last ReLU: the
    same seeded training must give the same parameters as SB3's own MlpPolicy."""
    import torch

    from agninav.planner.dclp import DclpSACPolicy, SB3BatchedEnv, load_sac, make_sac

    config = EnvConfig()
    models = {}
    for policy in ("MlpPolicy", DclpSACPolicy):
        env = SB3BatchedEnv(BatchedNavEnv(4, config, seed=5))
        models[policy] = make_sac(env, config, seed=5, policy=policy, learning_starts=200)
        models[policy].learn(400)  # 50 gradient steps after 200 random ones
    sb3, ours = (models[p].policy.state_dict() for p in models)
    assert type(models[DclpSACPolicy].critic).__name__ == "_DclpCritic"
    start = make_sac(SB3BatchedEnv(BatchedNavEnv(4, config, seed=5)), config, seed=5).policy.state_dict()
    assert not torch.equal(ours["actor.mu.weight"], start["actor.mu.weight"])  # it did train
    for name, value in sb3.items():
        torch.testing.assert_close(ours[name], value, rtol=1e-5, atol=1e-6, msg=name)
    models["MlpPolicy"].save(tmp_path / "sb3.zip")
    loaded = load_sac(tmp_path / "sb3.zip")
    assert isinstance(loaded.policy, DclpSACPolicy)
    torch.testing.assert_close(loaded.policy.state_dict()["critic.qf0.0.weight"], sb3["critic.qf0.0.weight"])


@pytest.mark.parametrize("fov", [80.0, 90.0, 360.0])
def test_the_built_in_policies_load_and_command_within_the_limits(fov):
    from agninav.planner.dclp import DclpPlanner, default_policy_path

    assert default_policy_path(fov).with_suffix(".md").is_file()  # every built-in policy has its card
    with pytest.raises(InputError, match="no built-in policy for a 45 deg scan"):
        default_policy_path(45.0)
    planner = DclpPlanner.default(fov)
    v, w = planner.act(np.full(64, 5.0), (3.0, 0.0), (0.2, 0.0), (0.17, 0.17, 0.18), (0.5, 1.5, 0.8, 3.0))
    assert 0.0 <= v <= 0.5 and abs(w) <= 1.5 and v > 0.2  # open space, goal ahead: it accelerates
    # the shield backs a held robot up; behind a camera, over floor its scans showed free (kept by the planner)
    assert planner.shield is not None and planner.shield.config.backup
    assert planner.shield.config.seen_only == ("never" if fov == 360.0 else "recovering")
    assert (planner.seen is None) == (fov == 360.0)
    if planner.seen is not None:  # the planner keeps its seen floor: the open view ahead, forgotten by reset()
        ahead, zero = np.full((1, 1), 2.0), np.zeros((1, 1))
        assert planner.seen.rollouts_seen(0, ahead, zero, zero, (0.0, 0.0, 0.0))[0]
        planner.reset()
        assert not planner.seen.rollouts_seen(0, ahead, zero, zero, (0.0, 0.0, 0.0))[0]
    assert DclpPlanner.default(fov, shield=None).shield is None
    with pytest.raises(InputError, match="shield = 'on'"):
        DclpPlanner.default(fov, shield="on")
    # the stall recoveries are on as deployed, off on request
    assert planner.subgoal is not None and DclpPlanner.default(fov, subgoal=None).subgoal is None
    with pytest.raises(InputError, match="subgoal = 'on'"):
        DclpPlanner.default(fov, subgoal="on")


def test_training_checkpoints_resumes_and_moves_to_another_field_of_view(tmp_path):
    pytest.importorskip("torch")
    import json

    from agninav.errors import ConfigError
    from agninav.planner.dclp import DclpPlanner, load_sac
    from agninav.planner.train import PolicyTrainArgs, train

    args = {"steps": 400, "n_envs": 4, "eval_every": 200, "eval_per_cell": 1}
    train(PolicyTrainArgs(out=str(tmp_path / "fov80"), fov_deg=80.0, keep_every=400, **args))
    state = json.loads((tmp_path / "fov80" / "curriculum.json").read_text())
    assert state["num_timesteps"] == 400 and len(state["history"]) == 2
    kept = tmp_path / "fov80" / "checkpoints"
    resumed = {**args, "steps": 1000}
    train(PolicyTrainArgs(out=str(tmp_path / "fov80"), fov_deg=80.0, resume=True, keep_every=400, **resumed))
    assert json.loads((tmp_path / "fov80" / "curriculum.json").read_text())["num_timesteps"] == 1000
    # The resumed run keeps the first checkpoint at or past each multiple of 400: 800, not 600 or 1000.
    assert sorted(p.name for p in kept.iterdir()) == ["policy_400.zip", "policy_800.zip"]
    assert [load_sac(kept / f"policy_{n}.zip").num_timesteps for n in (400, 800)] == [400, 800]
    with pytest.raises(ConfigError, match="keep_every = -1"):
        train(PolicyTrainArgs(out=str(tmp_path / "bad"), keep_every=-1))
    assert not (tmp_path / "bad").exists()
    train(
        PolicyTrainArgs(
            out=str(tmp_path / "fov360"), fov_deg=360.0, init_from=str(tmp_path / "fov80" / "policy.zip"), **args
        )
    )
    planner = DclpPlanner.load(tmp_path / "fov360" / "policy.zip", EnvConfig(fov_deg=360.0))
    extractor = planner.model.actor.features_extractor
    np.testing.assert_allclose(extractor.sin_a[:64].numpy(), np.sin(EnvConfig(fov_deg=360.0).bin_angles()), atol=1e-6)


def test_standard_first_trains_in_the_standard_worlds_then_in_the_deployed_one(tmp_path, monkeypatch, caplog):
    pytest.importorskip("torch")
    import functools
    import json
    import logging

    from agninav.errors import ConfigError
    from agninav.planner import train as train_module
    from agninav.planner.train import PolicyTrainArgs, train

    worlds = []  # (low-lying obstacles, doorway share) of the world each evaluation ran in
    evaluate = train_module.run

    def run_and_record(actions, episodes, config):
        worlds.append((config.low_lying, config.doorway_share))
        return evaluate(actions, episodes, config)

    monkeypatch.setattr(train_module, "run", run_and_record)
    monkeypatch.setattr(train_module, "Curriculum", functools.partial(Curriculum, threshold=0.0))  # pass each
    args = PolicyTrainArgs(
        out=str(tmp_path / "run"), steps=700, n_envs=4, eval_every=100, eval_per_cell=1, low_lying=True,
        doorway_share=0.5, standard_first=True,
    )  # fmt: skip
    with caplog.at_level(logging.INFO, logger="agninav.planner.train"):
        train(args)
    # Stages 0-4 evaluated in the standard worlds; the fifth evaluation passes stage 4 and switches.
    assert worlds == [(False, 0.0)] * 5 + [(True, 0.5)] * 2
    assert sum("(deployed world)" in r.getMessage() for r in caplog.records) == 1
    assert json.loads((tmp_path / "run" / "curriculum.json").read_text())["stage"] == len(Curriculum().stages)
    with pytest.raises(ConfigError, match="standard_first"):
        train(PolicyTrainArgs(out=str(tmp_path / "bad"), steps=100, standard_first=True))
    assert not (tmp_path / "bad").exists()


@pytest.mark.parametrize("seen_behind", [True, False])
def test_the_training_world_backs_a_camera_robot_up_only_over_seen_floor(seen_behind):
    config = EnvConfig(fov_deg=80.0, range_noise_m=0.0, shield=True, shield_backup=True, shield_seen_only="recovering")
    env = BatchedNavEnv(1, config, seed=0)
    env.reset([(1, 0, 0)])
    env.world.set_world(0, [(0.358, 0.0, 0.05, 0.5, 0.0)], [])  # its face 8 mm ahead of the front edge
    env.pose[0], env.goal[0], env.velocity[0] = (0.0, 0.0, 0.0), (3.0, 0.0), 0.0
    env.footprint[0], env.limits[0] = (0.3, 0.3, 0.2), (1.0, 2.0, 0.5, 3.0)
    env.memory.clear()
    env.seen.clear()
    env.seen.fresh[0] = seen_behind  # the start disc (the room a robot is started in) or nothing behind it
    env.sense()
    xs = []
    for _ in range(30):
        _, _, collision, _ = env.advance(np.array([[1.0, 0.5]], np.float32))
        assert not collision[0]
        xs.append(env.pose[0, 0])
    if seen_behind:
        assert min(xs) <= -0.14  # backs up 15 cm over its start disc
    else:
        assert min(xs) >= -1e-6  # nothing seen behind it: it waits


def test_a_policy_knows_its_field_of_view_and_warns_when_used_at_another(caplog):
    from agninav.planner.dclp import DclpPlanner, default_policy_path, load_sac, trained_fov_deg

    for fov in (80.0, 360.0):
        assert trained_fov_deg(load_sac(default_policy_path(fov))) == pytest.approx(fov, abs=0.5)
    with caplog.at_level("WARNING", logger="agninav.planner.dclp"):
        DclpPlanner.load(default_policy_path(80.0), EnvConfig(fov_deg=80.0))
        assert not caplog.records
        DclpPlanner.load(default_policy_path(80.0), EnvConfig(fov_deg=360.0))
    assert "trained on a 80 deg scan and is used at 360 deg" in caplog.text


def test_a_cut_policy_file_is_a_clear_error(tmp_path):
    from agninav.planner.dclp import default_policy_path, load_sac

    cut = tmp_path / "cut.zip"
    cut.write_bytes(default_policy_path(80.0).read_bytes()[:5000])
    with pytest.raises(InputError, match="cut.zip: not a readable DRL-DCLP policy"):
        load_sac(cut)
