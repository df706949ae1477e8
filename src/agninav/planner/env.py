"""The planner's training world: a batched 2D navigation environment (numpy) and its Gymnasium form.

Per episode a robot gets a random footprint (L1, L2, W/2) and limits (v_max, w_max, a_max, alpha_max)
(:mod:`agninav.planner.sampling`) in a random world (:mod:`agninav.planner.world`). Control runs at 10 Hz
with unicycle kinematics; commanded speeds are limited by the accelerations as a real base would. The
robot sees K = 64 range bins over the camera's horizontal field of view (default 80 deg, the built-in
profiles' cameras; 360 deg optional) from its base origin, with range noise, clipped to [r_min, r_max].
With ``low_lying`` the worlds also hold cables and low boxes that the scan loses nearer ahead than a blind range
drawn per episode (a forward camera does not see the floor right in front of it; see
:mod:`agninav.planner.world`): the policy learns to trust its scan memory for them. With ``doorway_share``
that share of the worlds also gets a wall across the start-goal line with an opening barely wider than the
robot, and with ``table_share`` a table's four legs stand on that line. With ``shield`` every command
passes the safety shield first (:mod:`agninav.planner.shield`), as in deployment.

Outcomes (DESIGN.md section 5): success when the footprint centre is within 0.3 m of the goal; collision
when an obstacle meets the footprint rectangle; timeout after 500 steps. Reward: 2 x progress toward the
goal, +10 on success, -10 on collision (paper: c1 = 2, r_s = 10, r_c = -10).

Observation (float32, see :data:`OBS`): 64 ranges (m) | the scan memory, 64 ranges over 360 deg (m,
:mod:`agninav.planner.memory`) | L1, L2, W/2 (m) | goal distance (m), sin and cos of its bearing |
v (m/s), w (rad/s) | v_max, w_max, a_max, alpha_max. Action in [-1, 1]^2: forward speed
(a0 + 1) / 2 * v_max (the camera sees only ahead, so the policy does not reverse; only the shield's
back-up does (``--backup`` in the training world), :mod:`agninav.planner.shield`) and yaw rate a1 * w_max.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import gymnasium as gym
import numpy as np

from agninav.errors import ConfigError
from agninav.planner.memory import ScanMemory
from agninav.planner.sampling import (
    A_RANGE,
    ALPHA_RANGE,
    MAX_SIDE_M,
    V_RANGE,
    W_RANGE,
    Curriculum,
    sample_footprint,
    sample_limits,
)
from agninav.planner.seen import SeenSpace
from agninav.planner.shield import SafetyShield, ShieldConfig, within_window
from agninav.planner.world import (
    LINE_STRETCH,
    MAX_CIRCLES,
    MAX_RECTS,
    WorldBatch,
    doorway,
    footprint_collides,
    random_world,
    ray_cast,
    solvable,
    start_and_goal,
    table_legs,
    table_stretch,
)
from agninav.scan import PLANNER_BINS

OBS = {
    "scan": slice(0, 64),
    "memory": slice(64, 128),
    "footprint": slice(128, 131),
    "goal": slice(131, 134),
    "velocity": slice(134, 136),
    "limits": slice(136, 140),
}
"""Named slices of the observation vector."""
OBS_SIZE = 140


def assemble_observation(parts: dict[str, np.ndarray]) -> np.ndarray:
    """The observation from its named parts (:data:`OBS`), each (..., width of its slice), in the layout's order:
    the one place the layout is written out (training, bounds and the deployed planner use it)."""
    if set(parts) != set(OBS):
        raise ValueError(f"observation parts {sorted(parts)}: need exactly {sorted(OBS)}")
    arrays = [np.asarray(parts[name], np.float32) for name in OBS]
    for name, array in zip(OBS, arrays, strict=True):
        width = OBS[name].stop - OBS[name].start
        if array.shape[-1] != width:
            raise ValueError(f"observation part {name!r} has width {array.shape[-1]}: expected {width}")
    return np.concatenate(arrays, axis=-1)


_WORLD_TRIES = 50


SEE_THROUGH_M = 0.1
"""``EnvConfig.memory_see_through_m`` of a planner deployed behind a camera, metres."""


@dataclass(frozen=True)
class EnvConfig:
    """Options of the training world."""

    fov_deg: float = 80.0
    """Horizontal field of view of the scan, degrees, 10-360 (the built-in policies: 80, 90 and 360)."""
    bins: int = PLANNER_BINS
    range_min: float = 0.1
    range_max: float = 5.0
    range_noise_m: float = 0.02
    """Standard deviation of Gaussian range noise."""
    memory_steps: int = 50
    """Scans kept in the egocentric scan memory (50 = 5 s at 10 Hz; 0 = none). 5 s rather than 2 s: a robot
    that slows down near a cable it lost from view (or a table leg beside a wide robot) must still know it."""
    memory_keyframe_m: float = 0.05
    memory_keyframe_deg: float = 5.0
    """Motion since the memory's last keyframe that makes a scan a new keyframe (0 and 0: every scan is one,
    a pure 5 s memory); below it a scan replaces the last keyframe, so a creeping robot forgets nothing."""
    memory_see_through_m: float | None = None
    """A remembered point inside the scan's view, beyond the blind range, that ``memory_see_through_scans``
    scans in a row read more than this farther is forgotten (:meth:`ScanMemory.clear_seen_through`), metres;
    None keeps every point for ``memory_steps`` keyframes. Deployed behind a camera, 0.1
    (:data:`SEE_THROUGH_M`, :func:`agninav.evaluate.benchmark.planner_config`): otherwise the ring in view is the
    nearest of up to 50 scans, and a perception network's under-estimates pile up into phantom obstacles in
    front of the robot. Off in the training world: its scan casts one ray per bin, not the nearest return over
    the bin's sector that the rule assumes, so a thin cable a ray passes beside would be forgotten."""
    memory_see_through_scans: int = 3
    """Scans in a row that must see through a remembered point before it is forgotten; a reading at the point
    starts the count again, so an obstacle that perception misses now and then stays."""
    view_blind_m: float = 0.0
    """Distance ahead of the base origin (x) nearer than which the scan may miss low obstacles (a forward
    camera does not see the floor there: :func:`agninav.scan.floor_blind_range`), metres; the memory never sees
    through a point nearer ahead. With ``low_lying`` the training world uses each episode's blind range
    instead."""
    low_lying: bool = False
    """Worlds also hold cables and low boxes that the scan loses nearer ahead than a blind range drawn per
    episode (``blind_range_m``; a forward camera does not see the floor just ahead), a distance along the
    robot's heading (:func:`agninav.planner.world.ray_cast`)."""
    doorway_share: float = 0.0
    """Share of the episodes whose world also gets a doorway across the start-goal line, an opening 15-40 cm
    wider than the robot (:func:`agninav.planner.world.doorway`): threading a gap barely wider than itself."""
    table_share: float = 0.0
    """Share of the episodes whose world also gets a table's four legs on the start-goal line, 20 cm
    narrower to 60 cm wider apart than the robot (:func:`agninav.planner.world.table_legs`): the posts a
    robot lower than the table top passes between, or must drive around. With a doorway too, the table
    stands on the longer side of its wall (:func:`agninav.planner.world.table_stretch`), or is left out
    where the line is too short for both."""
    blind_range_m: tuple[float, float] = (0.3, 1.5)
    """Range of the per-episode blind range with ``low_lying``, metres (the built-in cameras: 0.67 m for
    DMR1-DMR3, 0.95 m for DMR4, 1.43 m for DMR5)."""
    shield: bool = False
    """Pass every command through the safety shield over the scan and the memory, as the deployed planner does:
    one that could not stop short of them is replaced by the nearest one that can (:mod:`agninav.planner.shield`,
    docs/planner.md). Deployed with ``shield_backup``, and behind a camera ``shield_seen_only``; training with it
    teaches the policy to work with it."""
    shield_backup: bool = False
    """With ``shield``: a robot held where only a stop is safe backs up 15 cm, slowly, through what the scan
    memory shows free (:attr:`agninav.planner.shield.ShieldConfig.backup`; deployed)."""
    shield_seen_only: str = "never"
    """With ``shield``: when commands must keep the footprint over floor the scans showed free in the last 5 m
    driven, at most 60 s (what a forward camera never saw may hold an obstacle; :mod:`agninav.planner.seen`):
    ``never``, ``recovering`` (during a back-up and 3 s after it; deployed behind a camera) or ``always``
    (:attr:`agninav.planner.shield.ShieldConfig.seen_only`)."""
    dt: float = 0.1
    max_steps: int = 500
    success_radius: float = 0.3
    progress_weight: float = 2.0
    success_reward: float = 10.0
    collision_reward: float = -10.0
    near_miss_m: float = 0.0
    """Margin around the footprint rectangle, metres: a step that ends with an obstacle inside the rectangle
    grown by it on every side (but not touching the footprint) earns ``near_miss_reward``. 0 (the paper's
    reward) turns it off. A training-world term on the true geometry, seen or not, meant to teach keeping room
    from what the camera no longer sees (tried in docs/planner.md, not adopted)."""
    near_miss_reward: float = -0.2
    """Reward of a near-miss step (see ``near_miss_m``); progress earns at most 2 x v_max x dt per step."""

    def __post_init__(self) -> None:
        if not 10.0 <= self.fov_deg <= 360.0:
            raise ConfigError(f"fov_deg = {self.fov_deg}: must be in [10, 360]")
        if not 0 <= self.memory_steps <= 100:
            raise ConfigError(f"memory_steps = {self.memory_steps}: must be in [0, 100]")
        if self.bins != PLANNER_BINS:
            raise ConfigError(f"bins = {self.bins}: the planner scan has {PLANNER_BINS} bins")
        if self.memory_keyframe_m < 0 or self.memory_keyframe_deg < 0:
            raise ConfigError(
                f"memory_keyframe_m = {self.memory_keyframe_m}, memory_keyframe_deg = {self.memory_keyframe_deg}: "
                "must be >= 0"
            )
        if self.memory_see_through_m is not None and not self.memory_see_through_m >= 0:
            raise ConfigError(f"memory_see_through_m = {self.memory_see_through_m}: must be >= 0 or None")
        if self.memory_see_through_scans < 1:
            raise ConfigError(f"memory_see_through_scans = {self.memory_see_through_scans}: must be >= 1")
        if not 0.0 <= self.view_blind_m <= self.range_max:
            raise ConfigError(f"view_blind_m = {self.view_blind_m}: must be in [0, range_max]")
        for name in ("doorway_share", "table_share"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"{name} = {getattr(self, name)}: must be in [0, 1]")
        if not 0.0 <= self.near_miss_m <= 0.5:
            raise ConfigError(f"near_miss_m = {self.near_miss_m}: must be in [0, 0.5]")
        if self.near_miss_reward > 0:
            raise ConfigError(f"near_miss_reward = {self.near_miss_reward}: must be <= 0 (a penalty)")
        lo, hi = self.blind_range_m
        if not 0.0 <= lo <= hi <= self.range_max:
            raise ConfigError(f"blind_range_m = {self.blind_range_m}: must satisfy 0 <= low <= high <= range_max")

    def scan_memory(self, n: int) -> ScanMemory:
        """An empty scan memory of N robots with these options."""
        return ScanMemory(
            n,
            self.memory_steps,
            range_max=self.range_max,
            keyframe_m=self.memory_keyframe_m,
            keyframe_rad=math.radians(self.memory_keyframe_deg),
        )

    def bin_angles(self) -> np.ndarray:
        """(64,) bin-centre angles relative to the heading, radians (REP-103, increasing)."""
        fov = math.radians(self.fov_deg)
        edges = (
            np.linspace(-fov / 2, fov / 2, self.bins + 1)
            if self.fov_deg < 360
            else np.linspace(-math.pi, math.pi, self.bins + 1)
        )
        return ((edges[:-1] + edges[1:]) / 2).astype(np.float32)


def observation_bounds(config: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of every observation entry (the velocity's forward part goes below 0 only when the shield
    backs a held robot up)."""
    # The back-up's top speed, and a millimetre per second for the float32 rounding of the commands near it.
    v_low = -(ShieldConfig.backup_mps + 1e-3) if config.shield and config.shield_backup else 0.0
    low = assemble_observation(
        {
            "scan": np.full(PLANNER_BINS, config.range_min),
            "memory": np.full(PLANNER_BINS, config.range_min),
            "footprint": [0.0, 0.0, 0.0],
            "goal": [0.0, -1.0, -1.0],
            "velocity": [v_low, -W_RANGE[1]],
            "limits": [V_RANGE[0], W_RANGE[0], A_RANGE[0], ALPHA_RANGE[0]],
        }
    )
    high = assemble_observation(
        {
            "scan": np.full(PLANNER_BINS, config.range_max),
            "memory": np.full(PLANNER_BINS, config.range_max),
            "footprint": [MAX_SIDE_M] * 3,
            "goal": [50.0, 1.0, 1.0],
            "velocity": [V_RANGE[1], W_RANGE[1]],
            "limits": [V_RANGE[1], W_RANGE[1], A_RANGE[1], ALPHA_RANGE[1]],
        }
    )
    return low, high


class BatchedNavEnv:
    """N independent episodes stepped together; finished ones reset automatically.

    ``step`` returns (obs, reward, terminated, truncated, infos) with the arrays of all N episodes; for an
    episode that ended, ``infos[i]`` holds ``terminal_observation`` and ``outcome`` (success, collision,
    timeout), and ``obs[i]`` is already the first observation of the next episode.
    """

    render_mode = None  # nothing to render; vector-env wrappers ask for it

    def __init__(
        self, n: int, config: EnvConfig | None = None, *, seed: int = 0, curriculum: Curriculum | None = None
    ) -> None:
        self.n, self.config = n, config or EnvConfig()
        self.curriculum = curriculum or Curriculum(stage=len(Curriculum().stages) - 1)
        self.rng = np.random.default_rng(seed)
        self.world = WorldBatch.empty(n)
        self.angles = self.config.bin_angles()
        self.memory = self.config.scan_memory(n)
        self.ranges = np.zeros((n, self.config.bins), np.float32)
        self.pose = np.zeros((n, 3), np.float32)
        self.velocity = np.zeros((n, 2), np.float32)
        self.goal = np.zeros((n, 2), np.float32)
        self.footprint = np.zeros((n, 3), np.float32)
        self.limits = np.zeros((n, 4), np.float32)
        self.blind = np.zeros(n, np.float32)
        self.steps = np.zeros(n, np.int64)
        self.group = np.zeros(n, np.int64)
        self.difficulty = np.zeros(n, np.int64)
        self.fixed_episodes: list[tuple] | None = None
        shield = ShieldConfig(backup=self.config.shield_backup, seen_only=self.config.shield_seen_only)
        self.shield = SafetyShield(self.angles, self.config.range_max, shield) if self.config.shield else None
        tracks_seen = self.shield is not None and shield.seen_only != "never"
        self.seen = SeenSpace(n, range_max=self.config.range_max) if tracks_seen else None

    # --- episodes ---------------------------------------------------------------------------------------

    def _new_episode(self, i: int, spec: tuple | None = None) -> None:
        rng = self.rng if spec is None else np.random.default_rng(spec[0])
        group, difficulty = self.curriculum.sample(rng) if spec is None else spec[1:3]
        footprint = sample_footprint(rng, group)
        limits = sample_limits(rng)
        radius = float(math.hypot(max(footprint[0], footprint[1]), footprint[2]))
        passage = footprint[2] + 0.05  # the closed-loop routes' clearance (agninav.evaluate.routes)
        for _ in range(_WORLD_TRIES):
            rects, circles, half, low = random_world(rng, difficulty, self.config.low_lying)
            try:
                start, goal = start_and_goal(rng, rects, circles, half, radius, difficulty, passage)
            except RuntimeError:
                continue
            # Drawn only when doorways / tables are on, so that worlds without them stay the same for a seed.
            door_at = None
            if self.config.doorway_share and rng.random() < self.config.doorway_share:
                door_at = rng.uniform(*LINE_STRETCH)
                wall = doorway(rng, start, goal, footprint[2], half, door_at)
                kept = MAX_RECTS - len(wall)  # the last-drawn boxes give up their slots (fewer obstacles)
                if not solvable(wall + rects[:kept], circles, half, start, goal, radius, passage):
                    continue
                rects, low = wall + rects[:kept], [False] * len(wall) + low[:kept]
            stretch = LINE_STRETCH if door_at is None else table_stretch(door_at, start, goal, radius)
            if self.config.table_share and rng.random() < self.config.table_share and stretch[1] > stretch[0]:
                legs = table_legs(rng, start, goal, footprint[2], stretch)
                kept = MAX_CIRCLES - len(legs)
                if not solvable(rects, legs + circles[:kept], half, start, goal, radius, passage):
                    continue
                circles = legs + circles[:kept]
            break
        else:
            raise RuntimeError(f"no solvable episode in {_WORLD_TRIES} worlds (group {group}, difficulty {difficulty})")
        self.world.set_world(i, rects, circles, low)
        self.blind[i] = rng.uniform(*self.config.blind_range_m) if self.config.low_lying else 0.0
        heading = math.atan2(goal[1] - start[1], goal[0] - start[0]) + rng.uniform(-math.pi / 2, math.pi / 2)
        self.pose[i] = (start[0], start[1], heading)
        self.goal[i] = goal
        self.velocity[i] = 0.0
        self.footprint[i], self.limits[i] = footprint, limits
        self.steps[i], self.group[i], self.difficulty[i] = 0, group, difficulty
        self.memory.clear(i)
        if self.shield is not None:
            self.shield.reset(i)
        if self.seen is not None:
            self.seen.clear(i)

    def reset(self, episodes: list[tuple] | None = None) -> np.ndarray:
        """Start N new episodes; with ``episodes`` (seed, group, difficulty) per slot, a fixed test set."""
        if episodes is not None and len(episodes) != self.n:
            raise ConfigError(f"{len(episodes)} episode specs for {self.n} environments")
        for i in range(self.n):
            self._new_episode(i, None if episodes is None else episodes[i])
        self.sense()
        return self.observe()

    # --- observation ------------------------------------------------------------------------------------

    def scan(self, rows: np.ndarray | None = None) -> np.ndarray:
        """(N, 64) ranges in metres (only ``rows``' rays are cast, the other rows are range_max), noisy,
        clipped to [range_min, range_max]."""
        c = self.config
        world, index = (self.world, slice(None)) if rows is None else (self.world.take(rows), rows)
        world_angles = self.pose[index, 2:3] + self.angles[None, :]
        blind = self.blind[index] if c.low_lying else None
        ranges = np.full((self.n, c.bins), c.range_max, np.float32)
        headings = self.pose[index, 2]
        ranges[index] = ray_cast(world, self.pose[index, :2], world_angles, c.range_max, blind, headings)
        if c.range_noise_m > 0:  # drawn for every row, so the noise stream does not depend on who resets
            ranges = ranges + self.rng.normal(0.0, c.range_noise_m, ranges.shape).astype(np.float32)
        return np.clip(ranges, c.range_min, c.range_max)

    def sense(self, rows: np.ndarray | None = None) -> None:
        """Take a new scan (of every robot, or only ``rows``) and remember its points."""
        ranges = self.scan(rows)
        if rows is None:
            self.ranges = ranges
        else:
            self.ranges[rows] = ranges[rows]
        self.memory.add(ranges, self.angles, rows)
        self.memory.clear_footprint(self.footprint, rows)
        if self.seen is not None:
            self.seen.add(ranges, self.angles, self.footprint, rows=rows)
        c = self.config
        if c.memory_see_through_m is not None:
            blind = self.blind if c.low_lying else c.view_blind_m
            self.memory.clear_seen_through(
                self.ranges, self.angles, blind, c.memory_see_through_m, c.memory_see_through_scans, rows=rows
            )

    def goal_in_robot_frame(self, rows: np.ndarray | slice = slice(None)) -> np.ndarray:
        """(N, 3) distance (m), sin and cos of the goal bearing relative to the heading (of ``rows`` only)."""
        delta = self.goal[rows] - self.pose[rows, :2]
        bearing = np.arctan2(delta[:, 1], delta[:, 0]) - self.pose[rows, 2]
        return np.stack([np.linalg.norm(delta, axis=1), np.sin(bearing), np.cos(bearing)], -1).astype(np.float32)

    def observe(self, rows: np.ndarray | None = None) -> np.ndarray:
        """(N, 140) float32 observations of the latest scan (see :meth:`sense`); with ``rows``, of those only."""
        index = slice(None) if rows is None else rows
        return assemble_observation(
            {
                "scan": self.ranges[index],
                "memory": self.memory.ring(rows),
                "footprint": self.footprint[index],
                "goal": self.goal_in_robot_frame(index),
                "velocity": self.velocity[index],
                "limits": self.limits[index],
            }
        )

    # --- dynamics ---------------------------------------------------------------------------------------

    def command(self, actions: np.ndarray) -> np.ndarray:
        """(N, 2) commanded (v, w) from actions in [-1, 1]^2 (through the shield when ``config.shield``);
        non-finite actions command a stop."""
        a = np.where(np.isfinite(actions), np.clip(actions, -1.0, 1.0), np.array([-1.0, 0.0], np.float32))
        command = np.stack([(a[:, 0] + 1) / 2 * self.limits[:, 0], a[:, 1] * self.limits[:, 1]], -1)
        if self.shield is not None:
            for i in range(self.n):
                limits, velocity = self.limits[i].astype(np.float64), self.velocity[i].astype(np.float64)
                proposed = within_window(tuple(command[i]), velocity, limits, self.config.dt)
                command[i] = self.shield.filter(
                    proposed, self.ranges[i], velocity, self.footprint[i], limits, self.memory.points(i), i, self.seen
                )
        return command.astype(np.float32)

    def apply(self, command: np.ndarray) -> None:
        """Accelerate toward ``command`` (N, 2) within the limits and integrate one step."""
        dt = self.config.dt
        dv = np.clip(command[:, 0] - self.velocity[:, 0], -self.limits[:, 2] * dt, self.limits[:, 2] * dt)
        dw = np.clip(command[:, 1] - self.velocity[:, 1], -self.limits[:, 3] * dt, self.limits[:, 3] * dt)
        v = np.clip(self.velocity[:, 0] + dv, -self.limits[:, 0], self.limits[:, 0])
        w = np.clip(self.velocity[:, 1] + dw, -self.limits[:, 1], self.limits[:, 1])
        self.velocity = np.stack([v, w], -1).astype(np.float32)
        self.memory.move_by_velocity(v, w, dt)
        if self.seen is not None:
            self.seen.move_by_velocity(v, w, dt)
        yaw = self.pose[:, 2] + w * dt / 2  # midpoint heading
        self.pose[:, 0] += v * np.cos(yaw) * dt
        self.pose[:, 1] += v * np.sin(yaw) * dt
        self.pose[:, 2] = np.arctan2(np.sin(self.pose[:, 2] + w * dt), np.cos(self.pose[:, 2] + w * dt))

    def advance(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Apply one control step to every episode and sense: (reward, success, collision, timeout), each (N,)."""
        c = self.config
        before = np.linalg.norm(self.goal - self.pose[:, :2], axis=1)
        self.apply(self.command(np.asarray(actions, dtype=np.float32).reshape(self.n, 2)))
        self.steps += 1
        after = np.linalg.norm(self.goal - self.pose[:, :2], axis=1)
        success = after <= c.success_radius
        collision = footprint_collides(self.world, self.pose, self.footprint) & ~success
        timeout = (self.steps >= c.max_steps) & ~success & ~collision
        self.sense()
        reward = c.progress_weight * (before - after) + c.success_reward * success + c.collision_reward * collision
        if c.near_miss_m > 0:
            near = footprint_collides(self.world, self.pose, self.footprint + np.float32(c.near_miss_m))
            reward += c.near_miss_reward * (near & ~collision & ~success)
        return reward.astype(np.float32), success, collision, timeout

    def step(self, actions: np.ndarray):
        """Advance every episode one control step (see the class docstring for the return values)."""
        reward, success, collision, timeout = self.advance(actions)
        terminated = success | collision
        obs = self.observe()
        infos = [{} for _ in range(self.n)]
        ended = np.flatnonzero(terminated | timeout)
        for i in ended:
            outcome = "success" if success[i] else "collision" if collision[i] else "timeout"
            infos[i] = {
                "terminal_observation": obs[i].copy(),
                "outcome": outcome,
                "group": int(self.group[i]),
                "difficulty": int(self.difficulty[i]),
                "v_max": float(self.limits[i, 0]),
            }
            self._new_episode(i)
        if len(ended):
            self.sense(ended)
            obs[ended] = self.observe(ended)
        return obs, reward, terminated, timeout, infos


class NavEnv(gym.Env):
    """The same world as a single Gymnasium environment (``BatchedNavEnv`` with N = 1, no auto-reset)."""

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self, config: EnvConfig | None = None, curriculum: Curriculum | None = None) -> None:
        self.config = config or EnvConfig()
        self._curriculum = curriculum
        self._batch = BatchedNavEnv(1, self.config, curriculum=curriculum)
        self.observation_space = gym.spaces.Box(*observation_bounds(self.config), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._batch = BatchedNavEnv(1, self.config, seed=seed, curriculum=self._curriculum)
        return self._batch.reset()[0], {}

    def step(self, action):
        reward, success, collision, timeout = self._batch.advance(np.asarray(action, dtype=np.float32))
        outcome = "success" if success[0] else "collision" if collision[0] else "timeout" if timeout[0] else None
        return (
            self._batch.observe()[0],
            float(reward[0]),
            bool(success[0] or collision[0]),
            bool(timeout[0]),
            {"outcome": outcome},
        )
