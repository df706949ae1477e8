"""A safety shield for a learned local planner: keep every command one that can still stop short of the scan.

A command (v, w) is *safe* when holding it for the reaction time (two control periods) and then braking at
the robot's own accelerations (a_max, alpha_max) keeps every obstacle point of the scan and the scan memory
farther than ``margin_m`` from the footprint rectangle (:func:`agninav.planner.rollout.hold_then_brake_rollout`).
The braking is followed until the robot stands: a robot that brakes gently (a_max 0.2 m/s^2 from 2 m/s takes
10 s and 10 m) must see its whole stopping path clear, or it builds up speeds it cannot shed before what it
saw. The shield passes a safe command through unchanged; otherwise it returns the safe command of the
acceleration window nearest to it (speeds normalised by the limits), and when none is safe, the hardest
braking the window allows, at the window's yaw rate whose braking keeps the most clearance. DRL-DCLP alone
learns to avoid collisions only as well as its reward taught it; the shield makes "never drive into what the
scan shows" a rule, which is what a safety reviewer asks of a learned controller. It cannot see what
perception missed.

The memory's points are checked where they are (``remembered``): every remembered point the robot could reach
before it stands, not the nearest per bin of its ring, which beside a wide robot leaves the 5.6 deg between two
bins' points unchecked, enough to miss the corner of a wall it turns past. A point already nearer than the margin
may come no nearer, so a robot close to an obstacle may still turn or drive away from it instead of freezing, but
not creep into it. The points sample the surfaces, with range noise (2 cm in the training world) and gaps between
the rays where a wall's end or the flank of a post seen at a slant lies unsampled: a rule that let a robot
approach a point to half its distance, down to 1 cm, let robots turning past them touch them (fewer collisions
with the margin kept: docs/results/planner-history-2026-12.md). A point inside the footprint now cannot be an
obstacle where it reads (the robot would have collided): range noise (the memory forgets such points itself).
Honouring it would freeze the robot and ignoring it would let noise hide a real obstacle just outside, so a
command may not take the footprint deeper over it than ``inside_tolerance_m``; one that is more than
``artefact_depth_m`` inside is ignored.

A robot that came to rest a few millimetres from an obstacle it saw late (a wide robot under a table, its
front corner at a leg) is *held*: the only safe command left is a stop, and the planner, which does not
reverse, would wait there until the timeout. With ``backup`` (off here; on in ``DclpPlanner``'s default,
:func:`agninav.planner.dclp.default_shield`) the shield backs it up:
``backup_m`` (15 cm) at no more than ``backup_mps`` (0.1 m/s), each reverse command checked as every other
one, turning the way the planner asks, before the planner's commands count again. Nav2's BackUp recovery
does much the same for a stuck robot (0.15 m by default, straight back, checked against the local costmap;
docs.nav2.org, BackUp). The point check knows only what the scan and its memory show, and a held robot stands
in clutter, with what it backs into and what its corners sweep as it turns away beside it, mostly outside a
forward camera's view. With ``seen_only = "recovering"`` (the camera default) every command of a back-up and
of ``recovering_s`` after it must also keep the footprint over floor the scans showed free
(:mod:`agninav.planner.seen`). What perception missed in its view the shield cannot avoid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from agninav.errors import ConfigError
from agninav.planner.rollout import (
    footprint_distances,
    hold_then_brake_rollout,
    rollouts_clear,
    rollouts_min_clearance,
    scan_points,
)
from agninav.planner.seen import SeenSpace

_NUMERIC_M = 1e-6
"""Rounding allowance of the no-nearer test (a stop keeps every distance as it is), metres."""


def within_window(command: tuple[float, float], velocity, limits, dt: float) -> tuple[float, float]:
    """``command`` (v, w) clipped to the limits and to what the accelerations reach from ``velocity`` in ``dt``
    (forward speeds only: the camera sees ahead)."""
    v_max, w_max, a_max, alpha_max = (float(x) for x in limits)
    v0, w0 = (float(x) for x in np.nan_to_num(np.asarray(velocity, dtype=np.float64)))
    v, w = command
    v = min(max(v, v0 - a_max * dt, 0.0), v0 + a_max * dt, v_max)
    w = min(max(w, w0 - alpha_max * dt, -w_max), w0 + alpha_max * dt, w_max)
    return v, w


SEEN_RULES = ("never", "recovering", "always")
"""Values of :attr:`ShieldConfig.seen_only`."""


@dataclass(frozen=True)
class ShieldConfig:
    """Parameters of the check."""

    margin_m: float = 0.03
    """Distance every point must keep from the footprint rectangle, metres; a point already nearer may come no
    nearer."""
    inside_tolerance_m: float = 0.002
    """How much deeper over a point that is inside the footprint now a command may go, metres."""
    artefact_depth_m: float = 0.05
    """A point deeper inside than this is ignored, metres (no sensor noise explains it)."""
    reaction_s: float = 0.2
    """How long a command is held before the braking starts, s: the control period in which it is applied,
    plus one more, since the next command comes from a scan up to a period old (two periods at 10 Hz)."""
    dt: float = 0.1
    """Control period (the acceleration window spans one), s."""
    step_s: float = 0.05
    """Time step of the braking rollout, s."""
    horizon_s: float = 15.0
    """Longest rollout, s: a cap on the work, beyond the stop of every robot the training world samples
    (v_max 2 m/s at a_max 0.2 m/s^2: 10 s; w_max 2 pi rad/s at alpha_max pi/6 rad/s^2: 12 s). A robot that
    needs longer is checked over this span only."""
    v_samples: int = 7
    w_samples: int = 15
    """Grid of the acceleration window searched for a replacement command."""
    backup: bool = False
    """Back a held robot up (see the module docstring). Off here; :class:`agninav.planner.dclp.DclpPlanner` turns
    it on (``default_shield``), behind a forward camera with ``seen_only = "recovering"``: without that rule
    freed robots went on to collide about as often as they reached the goal in the closed loop
    (docs/planner.md)."""
    backup_mps: float = 0.1
    """Top speed of a back-up, m/s, and at most ``backup_share`` of v_max."""
    backup_share: float = 0.25
    backup_m: float = 0.15
    """Distance a back-up reverses before the planner's commands count again, metres: a fixed distance, as
    Nav2's BackUp, not "until the planner's command is safe", which lets the robot rock in place."""
    backup_repeat_s: float = 10.0
    backup_max_m: float = 0.6
    """A hold that comes within ``backup_repeat_s`` of the end of the last back-up backs up twice as far as that
    one did, up to ``backup_max_m``: a long body held between table legs that 15 cm do not free to turn is
    held again at once, and backed out farther each time (nav2's recoveries escalate likewise)."""
    seen_only: Literal["never", "recovering", "always"] = "never"
    """When a command must also keep the footprint's outline over floor the scans have shown free
    (:mod:`agninav.planner.seen`; the planner that owns the shield keeps that space and passes it to
    :meth:`SafetyShield.filter`): ``never``; ``recovering``, during a back-up and ``recovering_s`` after it
    (a held robot stands in clutter, and backing or turning out of it swings the footprint through what a
    forward camera never saw: the closed loop's back-up collisions, docs/planner.md); or ``always`` (too
    strict behind a forward camera: it holds the robot whenever a turn would swing a corner over floor
    beside it that the 80 deg view never showed: fewer successes in 2D than ``recovering``,
    docs/results/planner-history-2026-12.md)."""
    recovering_s: float = 3.0
    """How long after a back-up ``seen_only = "recovering"`` holds, s."""
    held_mps: float = 0.01
    held_radps: float = 0.02
    """A robot is *held* when the nearest safe forward command is slower than both (a stop, in effect) while
    the planner asks for more and the acceleration window reaches forward speeds (a robot still reversing at
    the end of a back-up is not yet held): forward and turning are blocked, and only backing up can free it."""

    def __post_init__(self) -> None:
        if self.seen_only not in SEEN_RULES:
            raise ConfigError(f"seen_only = {self.seen_only!r}: must be one of {', '.join(SEEN_RULES)}")
        if not self.recovering_s >= 0:
            raise ConfigError(f"recovering_s = {self.recovering_s}: must be >= 0")
        if not self.backup_max_m >= self.backup_m:
            raise ConfigError(f"backup_max_m = {self.backup_max_m}: must be >= backup_m ({self.backup_m})")
        if not self.horizon_s >= self.reaction_s + self.step_s:
            raise ConfigError(f"horizon_s = {self.horizon_s}: must cover the reaction time and a step")


class SafetyShield:
    """Command filter over a scan (see the module docstring).

    Args:
        bin_angles: (B,) bin-centre angles of the scan it is given, base frame, radians.
        range_max: ranges at or beyond it are no obstacle, metres.
    """

    def __init__(self, bin_angles: np.ndarray, range_max: float = 5.0, config: ShieldConfig | None = None) -> None:
        self.angles = np.asarray(bin_angles, dtype=np.float64)
        self.range_max = range_max
        self.config = config or ShieldConfig()
        self.interventions = 0
        """Commands replaced since construction (a diagnostic)."""
        self.backing_m: dict[int, float] = {}
        """Distance still to reverse, per robot of a batch, metres."""
        self.recovering: dict[int, int] = {}
        """Control steps of ``seen_only = "recovering"`` still to go after a back-up, per robot."""
        self._since_backup: dict[int, tuple[int, float]] = {}
        """Per robot: control steps since its last back-up ended, and that back-up's distance (metres)."""

    def reset(self, robot: int | None = None) -> None:
        """Forget a back-up in progress (of ``robot``, or of every robot): a new episode or start pose."""
        if robot is None:
            self.backing_m.clear()
            self.recovering.clear()
            self._since_backup.clear()
        else:
            self.backing_m.pop(robot, None)
            self.recovering.pop(robot, None)
            self._since_backup.pop(robot, None)

    def _seen_rule(self, robot: int, seen: SeenSpace | None) -> tuple[SeenSpace, int] | None:
        """What this step's commands must keep the footprint over (see ``ShieldConfig.seen_only``), if anything."""
        rule = self.config.seen_only
        if rule == "never":
            return None
        if seen is None:
            raise ConfigError(f"ShieldConfig.seen_only = {rule!r}: filter() needs the seen-free space (seen=)")
        if rule == "always" or self.backing_m.get(robot, 0.0) > 0.0:
            return seen, robot
        left = self.recovering.get(robot, 0)
        if left <= 0:
            return None
        self.recovering[robot] = left - 1
        return seen, robot

    def _rollouts(self, v: np.ndarray, w: np.ndarray, limits) -> tuple[np.ndarray, ...]:
        """Poses (x, y, yaw), each (S, T), of holding each (v, w) for the reaction time and braking until the
        slowest of them stands (at most ``horizon_s``)."""
        c = self.config
        a_max, alpha_max = float(limits[2]), float(limits[3])
        stop_s = c.reaction_s + c.step_s + max(float(np.max(np.abs(v))) / a_max, float(np.max(np.abs(w))) / alpha_max)
        return hold_then_brake_rollout(v, w, a_max, alpha_max, c.reaction_s, c.step_s, min(stop_s, c.horizon_s))

    def _reach(self, velocity, footprint, limits) -> float:
        """Farthest a point can be from the base origin and still come within ``margin_m`` of the footprint on
        any rollout of this step's window, metres: the longest hold-then-brake path plus the footprint's
        circumscribed radius."""
        c = self.config
        v_max, a_max = float(limits[0]), float(limits[2])
        v = min(v_max, abs(float(velocity[0])) + a_max * c.dt)
        path = v * (c.reaction_s + 2 * c.step_s) + v * v / (2 * a_max)
        return path + math.hypot(max(footprint[0], footprint[1]), footprint[2]) + c.margin_m

    def _safe(self, v, w, points, footprint, limits, margins, seen: tuple[SeenSpace, int] | None) -> np.ndarray:
        x, y, yaw = self._rollouts(v, w, limits)
        safe = rollouts_clear(points, x, y, yaw, footprint, margins)
        if seen is not None and safe.any():
            space, robot = seen
            safe[safe] = space.rollouts_seen(robot, x[safe], y[safe], yaw[safe], footprint)
        return safe

    def filter(
        self,
        command: tuple[float, float],
        scan: np.ndarray,
        velocity: np.ndarray,
        footprint: np.ndarray,
        limits: np.ndarray,
        remembered: np.ndarray | None = None,
        robot: int = 0,
        seen: SeenSpace | None = None,
    ) -> tuple[float, float]:
        """The command to send instead of ``command``.

        Args:
            command: (v, w) proposed, inside the acceleration window of ``velocity``, m/s and rad/s.
            scan: (B,) ranges at ``bin_angles``, metres (non-finite or >= range_max = no obstacle).
            velocity: (2,) current (v, w).
            footprint: (L1, L2, W/2), metres.
            limits: (v_max, w_max, a_max, alpha_max).
            remembered: (P, 2) further obstacle points where they are, base frame, metres (every point of the
                scan memory, :meth:`~agninav.planner.memory.ScanMemory.points`).
            robot: which robot of a batch this is (a back-up in progress is kept per robot).
            seen: the robots' seen-free floor, which commands must keep the footprint over when
                ``config.seen_only`` says so (required then).
        """
        c = self.config
        if robot in self._since_backup and self.backing_m.get(robot, 0.0) <= 0.0:
            steps, distance = self._since_backup[robot]
            self._since_backup[robot] = steps + 1, distance
        seen_of = self._seen_rule(robot, seen)
        points = scan_points(scan, self.angles, self.range_max)
        if remembered is not None:
            points = np.concatenate([points, np.asarray(remembered, dtype=np.float64).reshape(-1, 2)])
        footprint = tuple(float(f) for f in footprint)
        points = points[np.hypot(points[:, 0], points[:, 1]) <= self._reach(velocity, footprint, limits)]
        backing = self.backing_m.get(robot, 0.0) > 0.0
        if len(points) == 0 and seen_of is None and not backing:  # a back-up goes its whole distance
            return command
        now = footprint_distances(points, 0.0, 0.0, 0.0, footprint)  # (P,)
        margins = np.where(
            now > 0.0,
            np.minimum(c.margin_m, now - _NUMERIC_M),
            np.where(now >= -c.artefact_depth_m, now - c.inside_tolerance_m, -np.inf),
        )
        v_c, w_c = command
        if backing:
            return self._back_up(robot, w_c, velocity, points, footprint, limits, margins, seen)
        if self._safe(np.array([v_c]), np.array([w_c]), points, footprint, limits, margins, seen_of)[0]:
            return command
        self.interventions += 1
        v_max, w_max, a_max = (float(x) for x in limits[:3])
        v0 = float(velocity[0])
        vs = np.linspace(max(0.0, v0 - a_max * c.dt), min(v_max, max(v0 + a_max * c.dt, 0.0)), c.v_samples)
        ws = self._yaw_window(velocity, limits)
        v, w = (a.ravel() for a in np.meshgrid(vs, ws, indexing="ij"))
        safe = self._safe(v, w, points, footprint, limits, margins, seen_of)
        if not safe.any():
            return self._brake(vs[0], ws, points, footprint, limits, margins)
        gap = ((v - v_c) / max(v_max, 1e-6)) ** 2 + ((w - w_c) / max(w_max, 1e-6)) ** 2
        best = int(np.argmin(np.where(safe, gap, np.inf)))
        held = v[best] < c.held_mps and abs(w[best]) < c.held_radps and (v_c >= c.held_mps or abs(w_c) >= c.held_radps)
        held &= v0 + a_max * c.dt >= c.held_mps  # still reversing (a back-up just ended): no forward speed yet
        if held and c.backup and self._backup_speed(v_max) > 0.0:
            steps, last = self._since_backup.get(robot, (math.inf, 0.0))
            repeated = steps * c.dt <= c.backup_repeat_s
            self.backing_m[robot] = min(2.0 * last, c.backup_max_m) if repeated else c.backup_m
            self._since_backup[robot] = 0, self.backing_m[robot]
            return self._back_up(robot, w_c, velocity, points, footprint, limits, margins, seen)
        return float(v[best]), float(w[best])

    def _brake(self, v: float, ws: np.ndarray, points, footprint, limits, margins) -> tuple[float, float]:
        """The hardest braking ``v`` at the yaw rate of ``ws`` whose rollout keeps the most clearance (the
        least intrusion into the margins), for when no command is safe: braking straight on is no better
        than turning away from what it is about to meet. Among equals (no points within reach: only the
        seen-floor rule refused) the yaw rate nearest 0, which sweeps the least floor."""
        v = np.full(len(ws), float(v))
        x, y, yaw = self._rollouts(v, ws, limits)
        clearance = rollouts_min_clearance(points, x, y, yaw, footprint, margins)
        best = np.flatnonzero(clearance == clearance.max())
        return float(v[0]), float(ws[best[np.argmin(np.abs(ws[best]))]])

    def _yaw_window(self, velocity, limits) -> np.ndarray:
        """The yaw rates sampled in the acceleration window of ``velocity``, rad/s."""
        c, w0 = self.config, float(velocity[1])
        w_max, alpha_max = float(limits[1]), float(limits[3])
        return np.linspace(max(-w_max, w0 - alpha_max * c.dt), min(w_max, w0 + alpha_max * c.dt), c.w_samples)

    def _backup_speed(self, v_max: float) -> float:
        """Top reverse speed of a back-up, m/s."""
        return min(self.config.backup_mps, self.config.backup_share * v_max)

    def _back_up(self, robot, w_c, velocity, points, footprint, limits, margins, seen) -> tuple[float, float]:
        """The next command of a back-up: the safe reverse command of the window nearest to (-top speed,
        the planner's w), so the robot turns the way the planner wants while it backs off; a stop (and the
        back-up ends) when no reverse command is safe. With ``seen_only`` other than ``never``, over seen
        floor only, and each reverse command starts the recovering time again."""
        c = self.config
        seen_of = None if c.seen_only == "never" else (seen, robot)
        v_max, w_max, a_max = (float(x) for x in limits[:3])
        v0 = float(velocity[0])
        top = self._backup_speed(v_max)
        vs = np.linspace(max(-top, v0 - a_max * c.dt), min(0.0, v0 + a_max * c.dt), c.v_samples)
        ws = self._yaw_window(velocity, limits)
        v, w = (a.ravel() for a in np.meshgrid(vs, ws, indexing="ij"))
        safe = self._safe(v, w, points, footprint, limits, margins, seen_of) & (v < 0.0)
        if not safe.any():  # no recovering time either: a back-up that never moved has nothing to recover from
            self.backing_m.pop(robot, None)
            return float(np.clip(0.0, v0 - a_max * c.dt, v0 + a_max * c.dt)), float(np.clip(0.0, ws[0], ws[-1]))
        if seen_of is not None:
            self.recovering[robot] = round(c.recovering_s / c.dt)
        gap = ((v + top) / max(v_max, 1e-6)) ** 2 + ((w - w_c) / max(w_max, 1e-6)) ** 2
        best = int(np.argmin(np.where(safe, gap, np.inf)))
        self.backing_m[robot] -= abs(float(v[best])) * c.dt
        return float(v[best]), float(w[best])
