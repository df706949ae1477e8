"""The safety shield and the footprint rollouts it shares with the DWA baseline."""

from __future__ import annotations

import numpy as np
import pytest

from agninav.planner.env import EnvConfig
from agninav.planner.evaluate import fixed_episodes, run
from agninav.planner.rollout import (
    footprint_clearance,
    footprint_distances,
    hold_then_brake_rollout,
    rollouts_clear,
    rollouts_min_clearance,
)
from agninav.planner.shield import SafetyShield, ShieldConfig

LIMITS = np.array([1.0, 2.0, 1.0, 4.0])  # v_max, w_max, a_max, alpha_max
FOOTPRINT = np.array([0.2, 0.2, 0.15])  # L1, L2, W/2


def _wall_ahead(angles: np.ndarray, distance: float) -> np.ndarray:
    return np.where(np.abs(angles) < 0.6, distance / np.cos(angles), np.inf)


def test_hold_then_brake_stops_at_the_kinematic_stopping_distance():
    x, y, yaw = hold_then_brake_rollout(np.array([1.0, 0.0]), np.array([0.0, 2.0]), 1.0, 4.0, 0.1, 0.01, 2.0)
    # 0.1 s at 1 m/s, then v^2 / (2 a) = 0.5 m of braking; the sampled form errs on the long side by one step.
    assert 0.6 <= x[0, -1] <= 0.6 + 0.011 and np.allclose(y[0], 0.0) and np.allclose(yaw[0], 0.0)
    # Turning on the spot: 0.1 s at 2 rad/s, then w^2 / (2 alpha) = 0.5 rad.
    assert np.allclose(x[1], 0.0) and 0.7 <= yaw[1, -1] <= 0.7 + 0.021
    # Reversing brakes the same way, backwards (the shield's back-up).
    back, _, _ = hold_then_brake_rollout(np.array([-1.0]), np.array([0.0]), 1.0, 4.0, 0.1, 0.01, 2.0)
    assert -0.6 - 0.011 <= back[0, -1] <= -0.6


def test_footprint_clearance_is_the_distance_to_the_rectangle():
    points = np.array([[0.5, 0.0], [0.0, -0.4]])
    zero = np.zeros(1)
    assert footprint_clearance(points, zero, zero, zero, (0.2, 0.2, 0.15))[0] == pytest.approx(0.25)
    turned = footprint_clearance(points, zero, zero, np.full(1, np.pi / 2), (0.2, 0.2, 0.15))[0]
    assert turned == pytest.approx(0.2)  # the long side now faces the point at y = -0.4
    assert footprint_clearance(np.zeros((0, 2)), zero, zero, zero, (0.2, 0.2, 0.15))[0] == np.inf


def test_the_shield_passes_safe_commands_and_brakes_before_a_wall():
    config = EnvConfig(fov_deg=360.0)
    angles = config.bin_angles()
    shield = SafetyShield(angles, config.range_max)
    open_space = np.full(64, np.inf)
    assert shield.filter((0.8, 0.3), open_space, np.array([0.7, 0.2]), FOOTPRINT, LIMITS) == (0.8, 0.3)
    far = _wall_ahead(angles, 3.0)
    assert shield.filter((1.0, 0.0), far, np.array([1.0, 0.0]), FOOTPRINT, LIMITS) == (1.0, 0.0)
    # 0.8 m ahead: holding 1 m/s and braking at 1 m/s^2 needs 0.6 m plus L1 = 0.2 m plus the margin.
    near = _wall_ahead(angles, 0.8)
    v, w = shield.filter((1.0, 0.0), near, np.array([1.0, 0.0]), FOOTPRINT, LIMITS)
    assert v < 1.0 and shield.interventions == 1
    x, y, yaw = hold_then_brake_rollout(np.array([v]), np.array([w]), 1.0, 4.0, 0.1, 0.05, 3.0)
    points = np.stack([near * np.cos(angles), near * np.sin(angles)], -1)[np.isfinite(near)]
    assert footprint_clearance(points, x, y, yaw, tuple(FOOTPRINT)).min() > 0.03  # the replacement is safe


def test_the_shield_brakes_hardest_when_nothing_is_safe_and_lets_a_close_robot_drive_away():
    config = EnvConfig(fov_deg=360.0)
    angles = config.bin_angles()
    shield = SafetyShield(angles, config.range_max)
    boxed_in = np.full(64, 0.25)  # a ring 5 cm outside the footprint's front: no command can stop in time
    v, w = shield.filter((1.0, 0.0), boxed_in, np.array([1.0, 0.5]), FOOTPRINT, LIMITS)
    assert v == pytest.approx(0.9) and 0.1 - 1e-9 <= w <= 0.9 + 1e-9  # the hardest braking, inside the window
    # A point 1 cm beside the robot, nearer than the margin: driving straight past it stays allowed.
    side = np.full(64, np.inf)
    side[np.argmin(np.abs(angles - np.pi / 2))] = 0.16 / np.sin(angles[np.argmin(np.abs(angles - np.pi / 2))])
    assert shield.filter((0.5, 0.0), side, np.array([0.5, 0.0]), FOOTPRINT, LIMITS) == (0.5, 0.0)
    # A remembered point inside the footprint (an artefact: the robot would have collided) does not freeze it.
    inside = np.full(64, np.inf)
    inside[np.argmin(np.abs(angles - 2.5))] = 0.1
    assert shield.filter((0.5, 0.3), inside, np.array([0.5, 0.2]), FOOTPRINT, LIMITS) == (0.5, 0.3)


def test_braking_that_cannot_stop_in_time_turns_away_from_what_it_would_meet():
    """A wall ahead, slanting nearer on the left, too near to stop before: braking straight on meets it."""
    shield = SafetyShield(EnvConfig(fov_deg=80.0).bin_angles())
    wall = np.array([[0.45 - 0.5 * y, y] for y in np.linspace(-1.0, 1.0, 81)])
    v, w = shield.filter((1.0, 0.0), np.full(64, np.inf), np.array([1.0, 0.0]), FOOTPRINT, LIMITS, wall)
    assert v == pytest.approx(0.9) and w < 0.0  # brakes hardest and turns right, away from the near side

    def clearance(w):
        x, y, yaw = hold_then_brake_rollout(np.array([0.9]), np.array([w]), 1.0, 4.0, 0.2, 0.05, 3.0)
        return footprint_clearance(wall, x, y, yaw, tuple(FOOTPRINT)).min()

    assert clearance(w) > clearance(0.0) + 0.01


def test_the_shield_checks_the_whole_stopping_path_of_a_robot_that_brakes_gently():
    """a_max 0.2 m/s^2 from 1 m/s: 2.5 m of braking over 5 s. A wall 2.6 m ahead leaves no room to hold the speed."""
    limits = np.array([2.0, 2.0, 0.2, 4.0])
    angles = EnvConfig(fov_deg=80.0).bin_angles()
    v, _ = SafetyShield(angles).filter((1.02, 0.0), _wall_ahead(angles, 2.8), np.array([1.0, 0.0]), FOOTPRINT, limits)
    assert v < 1.0


def test_the_shield_honours_remembered_points_where_they_are():
    config = EnvConfig(fov_deg=80.0)
    shield = SafetyShield(config.bin_angles(), config.range_max)
    nothing_seen = np.full(64, np.inf)
    wall_behind_the_view = np.array([[0.7, y] for y in np.linspace(-0.3, 0.3, 7)])
    v, _ = shield.filter((1.0, 0.0), nothing_seen, np.array([1.0, 0.0]), FOOTPRINT, LIMITS, wall_behind_the_view)
    assert v < 1.0
    # 1 cm ahead of the front edge: turning away from it stays allowed, driving on does not.
    ahead = np.array([[0.21, 0.145]])
    assert shield.filter((0.0, 0.4), nothing_seen, np.zeros(2), FOOTPRINT, LIMITS, ahead) == (0.0, 0.4)
    assert shield.filter((0.1, 0.0), nothing_seen, np.zeros(2), FOOTPRINT, LIMITS, ahead) != (0.1, 0.0)


def test_a_point_within_the_margin_comes_no_nearer():
    """A robot 2 cm from a post may turn away from it but not creep into it: the post's true surface may lie
    nearer than its samples (halving the gap, down to 1 cm, let robots touch walls' ends and posts)."""
    config = EnvConfig(fov_deg=80.0)
    shield = SafetyShield(config.bin_angles(), config.range_max)
    nothing_seen = np.full(64, np.inf)
    post = np.array([[0.22, 0.10]])  # 2 cm ahead of the front edge, left of centre
    towards, away = (0.02, 0.0), (0.0, 0.05)  # creeping ahead; turning left swings the left front edge back

    def gap(command):
        x, y, yaw = hold_then_brake_rollout(np.array([command[0]]), np.array([command[1]]), 1.0, 4.0, 0.2, 0.05, 3.0)
        return footprint_clearance(post, x, y, yaw, tuple(FOOTPRINT)).min()

    assert 0.01 < gap(towards) < 0.02  # the old rule (half the gap, at least 1 cm) let this command pass
    assert shield.filter(away, nothing_seen, np.zeros(2), FOOTPRINT, LIMITS, post) == away
    replaced = shield.filter(towards, nothing_seen, np.zeros(2), FOOTPRINT, LIMITS, post)
    assert replaced != towards and gap(replaced) >= 0.02 - 1e-6


def test_the_shield_cuts_the_collisions_of_a_reckless_planner():
    """Random commands in seeded worlds with a 360 deg scan: the shield must remove most of their collisions."""
    config = EnvConfig(fov_deg=360.0)
    episodes = fixed_episodes(3, seed=11, max_group=2, max_difficulty=1)

    def reckless(seed: int):
        rng = np.random.default_rng(seed)
        return lambda obs: np.stack([rng.uniform(0.0, 1.0, len(obs)), rng.uniform(-0.5, 0.5, len(obs))], -1)

    bare = run(reckless(0), episodes, config)
    safe = run(reckless(0), episodes, EnvConfig(fov_deg=360.0, shield=True))
    assert bare.rate("collision") >= 0.3, bare.table()
    assert safe.rate("collision") <= bare.rate("collision") / 4, safe.table()


def _in_new_base_frame(points: np.ndarray, v: float, w: float, dt: float = 0.1) -> np.ndarray:
    """``points`` seen from the base after a step of (v, w) (midpoint unicycle, as the training world)."""
    yaw = w * dt
    dx, dy = v * dt * np.cos(yaw / 2), v * dt * np.sin(yaw / 2)
    c, s = np.cos(yaw), np.sin(yaw)
    shifted = points - (dx, dy)
    return np.stack([c * shifted[:, 0] + s * shifted[:, 1], -s * shifted[:, 0] + c * shifted[:, 1]], -1)


def _drive(shield: SafetyShield, command, points: np.ndarray, steps: int) -> list[tuple[float, float]]:
    """Commands the shield sends over ``steps`` control periods while the planner keeps asking for
    ``command`` and the robot follows each one exactly."""
    nothing_seen, velocity, sent = np.full(64, np.inf), np.zeros(2), []
    for _ in range(steps):
        v, w = shield.filter(command, nothing_seen, velocity, FOOTPRINT, LIMITS, points)
        sent.append((v, w))
        points, velocity = _in_new_base_frame(points, v, w), np.array([v, w])
    return sent


# A wall 5 mm ahead of the front edge and posts 5 mm beside both front corners: driving on is blocked and
# turning either way swings a front corner into a post. Nothing behind.
_BOXED_IN = np.array([[0.205, y] for y in np.linspace(-0.15, 0.15, 7)] + [[0.15, 0.155], [0.15, -0.155]])


def test_a_boxed_in_robot_backs_up_then_hands_back_to_the_planner():
    config = EnvConfig(fov_deg=80.0)
    shield = SafetyShield(config.bin_angles(), config.range_max, ShieldConfig(backup=True))
    sent = _drive(shield, (0.3, -1.0), _BOXED_IN, 40)
    reversing = [v for v, _ in sent if v < 0]
    back = shield.config.backup_mps
    assert sent[0][0] < 0 and min(reversing) >= -back - 1e-9
    # It backs up backup_m (to the step it crosses it), then the planner's commands count again.
    travelled = -sum(reversing) * 0.1
    assert shield.config.backup_m <= travelled <= shield.config.backup_m + back * 0.1 + 1e-9
    assert sent[-1][0] >= 0.0
    # Without the back-up (the default) it stays where it is: a stop is all the window offers.
    frozen = SafetyShield(config.bin_angles(), config.range_max)
    assert all(v == 0.0 and abs(w) < 1e-9 for v, w in _drive(frozen, (0.3, -1.0), _BOXED_IN, 10))


def _back_ups(sent: list[tuple[float, float]], dt: float = 0.1) -> list[float]:
    """Distance reversed by each run of reverse commands in ``sent``, metres."""
    runs, current = [], 0.0
    for v, _ in [*sent, (0.0, 0.0)]:
        if v < 0:
            current -= v * dt
        elif current:
            runs, current = [*runs, current], 0.0
    return runs


def test_a_robot_that_drives_straight_back_in_is_backed_out_farther_each_time():
    config = EnvConfig(fov_deg=80.0)
    shield = SafetyShield(config.bin_angles(), config.range_max, ShieldConfig(backup=True))
    # the planner keeps driving straight at the wall: held, backed up, held again at once
    distances = _back_ups(_drive(shield, (0.3, 0.0), _BOXED_IN, 300))
    c, step = shield.config, shield.config.backup_mps * 0.1
    assert len(distances) >= 4
    for distance, planned in zip(distances, [c.backup_m, 2 * c.backup_m, 4 * c.backup_m, c.backup_max_m], strict=False):
        assert planned <= distance <= planned + step + 1e-9
    # a hold long after the last back-up (more than backup_repeat_s) starts again from backup_m
    fresh = SafetyShield(config.bin_angles(), config.range_max, c)
    assert len(_back_ups(_drive(fresh, (0.3, 0.0), _BOXED_IN, 20))) == 1
    for _ in range(round(c.backup_repeat_s / 0.1) + 2):
        fresh.filter((0.3, 0.0), np.full(64, np.inf), np.zeros(2), FOOTPRINT, LIMITS, np.zeros((0, 2)))
    assert c.backup_m <= _back_ups(_drive(fresh, (0.3, 0.0), _BOXED_IN, 20))[0] <= c.backup_m + step + 1e-9


def test_a_robot_boxed_in_front_and_back_does_not_reverse():
    config = EnvConfig(fov_deg=80.0)
    shield = SafetyShield(config.bin_angles(), config.range_max, ShieldConfig(backup=True))
    behind = np.array([[-0.205, y] for y in np.linspace(-0.15, 0.15, 7)])
    sent = _drive(shield, (0.3, -1.0), np.concatenate([_BOXED_IN, behind]), 10)
    assert all(v == 0.0 for v, _ in sent)


def test_the_early_exit_rollout_check_gives_the_dense_verdicts_even_at_the_margin():
    rng = np.random.default_rng(0)
    for _ in range(200):
        points = rng.uniform(-2.5, 2.5, (int(rng.integers(0, 40)), 2))  # near and far: skipped ones too
        x, y = rng.uniform(-0.3, 0.3, (2, 7, 5))
        yaw = rng.uniform(-3.0, 3.0, (7, 5))
        footprint = tuple(rng.uniform(0.1, 0.6, 3))
        distances = footprint_distances(points, x, y, yaw, footprint)
        # margins exactly at, and one ulp below, some point's distance: where a last-bit difference would flip
        for margins in (rng.uniform(0.0, 0.3, len(points)), distances[0, 0], np.nextafter(distances[3, 2], -np.inf)):
            dense = (distances > margins).all(axis=(1, 2))
            np.testing.assert_array_equal(rollouts_clear(points, x, y, yaw, footprint, margins), dense)


def test_the_least_clearance_of_each_rollout_is_the_dense_one_value_for_value():
    rng = np.random.default_rng(1)
    for _ in range(200):
        points = rng.uniform(-2.5, 2.5, (int(rng.integers(1, 60)), 2))
        x, y = rng.uniform(-0.5, 0.5, (2, 9, 6))
        yaw = rng.uniform(-3.0, 3.0, (9, 6))
        footprint = tuple(rng.uniform(0.1, 0.6, 3))
        margins = np.where(rng.random(len(points)) < 0.1, -np.inf, rng.uniform(-0.05, 0.3, len(points)))
        dense = (footprint_distances(points, x, y, yaw, footprint) - margins).min(axis=(1, 2))
        np.testing.assert_array_equal(rollouts_min_clearance(points, x, y, yaw, footprint, margins), dense)
