"""The seen-free space and the shield's rule that keeps the footprint over it."""

from __future__ import annotations

import numpy as np
import pytest

from agninav.planner.env import EnvConfig
from agninav.planner.rollout import hold_then_brake_rollout
from agninav.planner.seen import SeenSpace, footprint_outline
from agninav.planner.shield import SafetyShield, ShieldConfig

ANGLES = EnvConfig(fov_deg=80.0).bin_angles()
FOOTPRINT = np.array([0.2, 0.2, 0.15])  # L1, L2, W/2
LIMITS = np.array([1.0, 2.0, 1.0, 4.0])  # v_max, w_max, a_max, alpha_max


def _seen_at(space: SeenSpace, points) -> np.ndarray:
    """Whether each (x, y) of the current base frame reads seen (a rollout of one pose, a one-point outline)."""
    points = np.asarray(points, dtype=np.float64)
    zero = np.zeros((len(points), 1))
    # A footprint shrunk to a point: its outline is the base origin, moved to each point by the "rollout".
    return space.rollouts_seen(0, points[:, :1], points[:, 1:], zero, (0.0, 0.0, 0.0))


def test_the_outline_walks_the_rectangle_at_the_spacing():
    outline = footprint_outline((0.3, 0.2, 0.25), 0.05)
    assert len(outline) == 2 * (10 + 10)  # 0.5 m and 0.5 m sides, 10 points each, corners once
    gaps = np.linalg.norm(np.diff(np.vstack([outline, outline[:1]]), axis=0), axis=1)
    assert gaps.max() <= 0.05 + 1e-12
    assert np.isclose(outline[:, 0].max(), 0.3) and np.isclose(outline[:, 1].min(), -0.25)


def test_a_scan_shows_its_view_free_up_to_the_readings_and_nothing_else():
    space = SeenSpace(1, start_clear_m=0.0)
    ranges = np.full(64, np.inf)
    ranges[:32] = 2.0  # the right half of the view sees a wall 2 m out
    ranges[40] = np.nan  # one bin left of centre saw nothing (unknown)
    space.add(ranges[None], ANGLES, FOOTPRINT[None])
    left, right = ANGLES[50], ANGLES[10]
    ahead = [[4.0 * np.cos(left), 4.0 * np.sin(left)], [1.8 * np.cos(right), 1.8 * np.sin(right)]]
    assert _seen_at(space, ahead).all()
    beyond_the_wall = [[2.2 * np.cos(right), 2.2 * np.sin(right)]]
    unknown_bin = [[3.0 * np.cos(ANGLES[40]), 3.0 * np.sin(ANGLES[40])]]
    beside, behind = [[0.0, 1.0]], [[-1.0, 0.0]]
    for point in (beyond_the_wall, unknown_bin, beside, behind):
        assert not _seen_at(space, point).any(), point
    # Where the robot stands is free, seen or not: it is there (a stop, and a rollout of the current pose).
    blind = SeenSpace(1)
    assert blind.rollouts_seen(0, np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), tuple(FOOTPRINT))[0]
    assert not blind.rollouts_seen(0, np.zeros((1, 1)), np.zeros((1, 1)), np.full((1, 1), 0.5), tuple(FOOTPRINT))[0]


def test_the_start_disc_and_earlier_views_stay_free_as_the_grid_follows_the_robot():
    space = SeenSpace(1, start_clear_m=0.3)
    nothing = np.full((1, 64), np.nan)
    space.add(nothing, ANGLES, FOOTPRINT[None])
    assert not space.fresh[0]
    radius = np.hypot(0.2, 0.15) + 0.3
    assert _seen_at(space, [[0.0, radius - 0.04], [-(radius - 0.04), 0.0]]).all()
    assert not _seen_at(space, [[0.0, radius + 0.08]]).any()  # (every cell the disc touches is seen)
    # Turn left 90 deg on the spot: what was beside on the left is now ahead.
    space.move(np.zeros(1), np.zeros(1), np.full(1, np.pi / 2))
    assert _seen_at(space, [[radius - 0.04, 0.0]]).all() and not _seen_at(space, [[radius + 0.08, 0.0]]).any()
    # Look ahead (now along +y of the start), then drive 1 m on, blind: what the view showed stays seen.
    space.add(np.full((1, 64), np.inf), ANGLES, FOOTPRINT[None])
    for _ in range(10):
        space.move_by_velocity(np.ones(1), np.zeros(1), 0.1)
        space.add(nothing, ANGLES, FOOTPRINT[None])
    assert _seen_at(space, [[0.5, 0.0], [0.0, 0.5], [-1.0, 0.0]]).all()  # in the view from 1 m back; the disc
    assert not _seen_at(space, [[0.0, 1.2], [-0.5, -1.0]]).any()  # outside both
    space.clear()
    assert not _seen_at(space, [[0.5, 0.0]]).any() and space.fresh[0]


def test_seen_floor_expires_and_a_cell_of_another_lap_reads_unknown():
    space = SeenSpace(1, keep_scans=5, size=64, start_clear_m=0.0)  # 64 x 5 cm = 3.2 m grid
    space.add(np.full((1, 64), np.inf), ANGLES, FOOTPRINT[None])
    far_ahead = [[2.0, 0.0]]
    assert _seen_at(space, far_ahead).all()
    # The grid wraps around: 1.2 m behind the robot lies in the grid cell of 2.0 m ahead. The cell's
    # absolute index tells them apart.
    assert not _seen_at(space, [[-1.2, 0.0]]).any()
    blind = np.full((1, 64), np.nan)
    for _ in range(4):
        space.add(blind, ANGLES, FOOTPRINT[None])
    assert _seen_at(space, far_ahead).all()  # seen 4 scans ago
    space.add(blind, ANGLES, FOOTPRINT[None])
    space.add(blind, ANGLES, FOOTPRINT[None])
    assert not _seen_at(space, far_ahead).any()  # 6 scans ago: unknown again


def test_seen_floor_lasts_for_metres_driven_and_the_footprint_clears_whole_cells():
    """A robot that waits keeps what it saw (a count of scans alone took it after 20 s); one that drives on
    loses it after keep_m. The cells its footprint covered whole are seen; one its outline crosses is not."""
    space = SeenSpace(1, keep_m=1.0, keep_scans=10_000, start_clear_m=0.0)
    space.add(np.full((1, 64), np.inf), ANGLES, FOOTPRINT[None])
    blind = np.full((1, 64), np.nan)
    for _ in range(1000):  # 100 s at rest, blind
        space.add(blind, ANGLES, FOOTPRINT[None])
    assert _seen_at(space, [[2.0, 0.0]]).all()
    for _ in range(9):  # 0.9 m on, blind
        space.move_by_velocity(np.ones(1), np.zeros(1), 0.1)
        space.add(blind, ANGLES, FOOTPRINT[None])
    assert _seen_at(space, [[1.1, 0.0]]).all()  # the point 2 m ahead of the first scan, 0.9 m ago
    for _ in range(2):
        space.move_by_velocity(np.ones(1), np.zeros(1), 0.1)
        space.add(blind, ANGLES, FOOTPRINT[None])
    assert not _seen_at(space, [[0.9, 0.0]]).any()  # 1.1 m driven since it was seen
    # The footprint (0.4 x 0.3 m) has swept the last 1.1 m blind: the cells it covered whole are seen, those
    # beyond its sides (W/2 = 0.15 m) are not.
    assert _seen_at(space, [[-0.5, 0.0], [-0.8, 0.07]]).all()
    assert not _seen_at(space, [[-0.5, 0.16], [-0.5, -0.16]]).any()


def test_bad_parameters_are_named():
    with pytest.raises(ValueError, match="keep_scans = 0"):
        SeenSpace(1, keep_scans=0)


def _filter(shield, space, command):
    """The shield's command for a robot at rest with an open scan."""
    return shield.filter(command, np.full(64, np.inf), np.zeros(2), FOOTPRINT, LIMITS, None, 0, space)


def test_the_shield_keeps_the_footprint_over_seen_floor():
    shield = SafetyShield(ANGLES, 5.0, ShieldConfig(seen_only="always"))
    with pytest.raises(ValueError, match="seen-free space"):
        shield.filter((0.5, 0.0), np.full(64, np.inf), np.zeros(2), FOOTPRINT, LIMITS)
    space = SeenSpace(1, start_clear_m=0.0)
    space.add(np.full((1, 64), np.nan), ANGLES, FOOTPRINT[None])  # the start disc, then 2 m on, blind
    space.move(np.full(1, 2.0), np.zeros(1), np.zeros(1))
    space.add(np.full((1, 64), np.inf), ANGLES, FOOTPRINT[None])  # an open view ahead
    assert _filter(shield, space, (0.3, 0.0)) == (0.3, 0.0)  # straight on, into the view
    # Turning on the spot swings the rear corners through floor never seen: replaced by one that does not.
    turn = (0.0, 0.4)
    replaced = _filter(shield, space, turn)
    assert replaced != turn
    v, w = np.array([turn[0], replaced[0]]), np.array([turn[1], replaced[1]])
    x, y, yaw = hold_then_brake_rollout(v, w, 1.0, 4.0, 0.2, 0.05, 3.0)
    assert space.rollouts_seen(0, x, y, yaw, tuple(FOOTPRINT)).tolist() == [False, True]
    # The same robot with the floor around it seen (its start disc) may turn.
    around = SeenSpace(1, start_clear_m=0.3)
    around.add(np.full((1, 64), np.inf), ANGLES, FOOTPRINT[None])
    assert _filter(shield, around, (0.0, 0.4)) == (0.0, 0.4)


def test_braking_over_unseen_floor_keeps_straight():
    """Nothing seen ahead (a blind scan), 1 m/s: no command is safe, and with no points to turn away from the
    brake keeps the yaw rate nearest 0 rather than swinging the footprint through more unseen floor."""
    shield = SafetyShield(ANGLES, 5.0, ShieldConfig(seen_only="always"))
    space = SeenSpace(1, start_clear_m=0.0)
    space.add(np.full((1, 64), np.nan), ANGLES, FOOTPRINT[None])
    v, w = shield.filter((1.0, 0.3), np.full(64, np.nan), np.array([1.0, 0.0]), FOOTPRINT, LIMITS, None, 0, space)
    assert v == pytest.approx(0.9) and w == 0.0


def test_a_held_robot_backs_up_only_over_floor_it_has_seen():
    """Boxed in after driving in (the floor behind it was seen on the way): it backs up. Boxed in with
    nothing seen behind it: it stays."""
    config = ShieldConfig(backup=True, seen_only="recovering")
    box = np.array([[0.205, y] for y in np.linspace(-0.15, 0.15, 7)] + [[0.15, 0.155], [0.15, -0.155]])
    started_there = SeenSpace(1, start_clear_m=0.0)
    started_there.add(np.full((1, 64), np.nan), ANGLES, FOOTPRINT[None])  # a start disc far behind
    started_there.move(np.full(1, 2.0), np.zeros(1), np.zeros(1))
    shield = SafetyShield(ANGLES, 5.0, config)
    v, _ = shield.filter((0.3, -1.0), np.full(64, np.inf), np.zeros(2), FOOTPRINT, LIMITS, box, 0, started_there)
    assert v == 0.0
    drove_in = SeenSpace(1, start_clear_m=0.0)
    drove_in.add(np.full((1, 64), np.inf), ANGLES, FOOTPRINT[None])  # an open view, 1 m back
    for _ in range(10):  # 1 m straight on at 1 m/s, blind, up to where it stands now
        drove_in.move_by_velocity(np.ones(1), np.zeros(1), 0.1)
        drove_in.add(np.full((1, 64), np.nan), ANGLES, FOOTPRINT[None])
    shield = SafetyShield(ANGLES, 5.0, config)
    v, _ = shield.filter((0.3, -1.0), np.full(64, np.inf), np.zeros(2), FOOTPRINT, LIMITS, box, 0, drove_in)
    assert v < 0.0


def test_recovering_keeps_a_robot_over_seen_floor_during_a_back_up_and_for_a_while_after():
    config = ShieldConfig(backup=True, seen_only="recovering", recovering_s=1.0)
    with pytest.raises(ValueError, match="seen_only = 'sometimes'"):
        ShieldConfig(seen_only="sometimes")
    space = SeenSpace(1, start_clear_m=0.0, keep_scans=2)
    open_view = np.full((1, 64), np.inf)
    space.add(open_view, ANGLES, FOOTPRINT[None])  # 1 m back
    space.move(np.ones(1), np.zeros(1), np.zeros(1))
    shield = SafetyShield(ANGLES, 5.0, config)
    box = np.array([[0.205, y] for y in np.linspace(-0.15, 0.15, 7)] + [[0.15, 0.155], [0.15, -0.155]])
    velocity, reversed_m = np.zeros(2), 0.0
    for _ in range(40):  # held in the box: back up, the robot following each command exactly
        v, w = shield.filter((0.3, 0.0), np.full(64, np.inf), velocity, FOOTPRINT, LIMITS, box, 0, space)
        if v >= 0.0:
            break
        reversed_m -= v * 0.1
        c, s = np.cos(w * 0.1), np.sin(w * 0.1)
        shifted = box - (v * 0.1, 0.0)
        box = np.stack([c * shifted[:, 0] + s * shifted[:, 1], -s * shifted[:, 0] + c * shifted[:, 1]], -1)
        space.move_by_velocity(np.array([v]), np.array([w]), 0.1)
        velocity = np.array([v, w])
    assert reversed_m >= config.backup_m
    # Three scans on, only the view from here is seen: turning swings the rear corners out of it.
    for _ in range(3):
        space.add(open_view, ANGLES, FOOTPRINT[None])
    creep = (0.1, 0.4)  # the nearest command that keeps the footprint in the view drives straight: not held
    after = [_filter(shield, space, creep) for _ in range(12)]
    assert all(command != creep for command in after[:9]) and after[-1] == creep  # 1 s = 10 control steps
