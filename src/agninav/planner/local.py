"""The deployment interface of a local planner: one robot, one velocity command per scan.

``act(scan, goal, velocity, footprint, limits) -> (v, w)`` is shared by DRL-DCLP
(:class:`agninav.planner.dclp.DclpPlanner`) and the DWA baseline (:class:`agninav.planner.dwa.DWALocalPlanner`),
so a closed loop or a ROS node swaps one for the other. This module holds what both must do the same way:
input checks, REP-117 values, the scan memory, and the limits. A subclass only turns the observation
into a raw command (:meth:`LocalPlanner.command`).

Safety rules (``docs/planner.md``): the scan must have 64 bins; +inf (free) and NaN (unknown) bins read as
range_max and -inf (too close) as range_min; an all-NaN scan (no perception) stops the robot and forgets
the memory; a non-finite goal is an error; a footprint or limits outside the trained range are clamped for
the network with a warning; the command always respects the robot's own limits and acceleration window.
With a :class:`agninav.planner.shield.SafetyShield` (``shield=``), a command that could not stop short of the
scan or the scan memory is replaced by the nearest one that can.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from agninav.errors import InputError
from agninav.planner.env import EnvConfig, assemble_observation
from agninav.planner.sampling import A_RANGE, ALPHA_RANGE, MAX_SIDE_M, MIN_SIDE_M, V_RANGE, W_RANGE
from agninav.planner.seen import SeenSpace
from agninav.planner.shield import SafetyShield, ShieldConfig, within_window
from agninav.planner.subgoal import SubgoalConfig, SubgoalPlanner, closed_gaps
from agninav.scan import PLANNER_BINS

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Decision:
    """What the planner did at one step (:attr:`LocalPlanner.decisions`, for diagnosis): m/s and rad/s."""

    policy: tuple[float, float]
    """The raw command of the policy (or DWA)."""
    window: tuple[float, float]
    """That command inside the limits and the acceleration window."""
    sent: tuple[float, float]
    """The command sent, after the safety shield."""
    backing_m: float
    """Distance the shield's back-up still had to reverse when the step began, metres (0: none)."""
    following: bool
    """The policy was given a subgoal instead of the goal."""


class LocalPlanner:
    """Base of the deployable planners; stateful (the scan memory).

    The memory integrates the ``velocity`` passed to each call over the control period ``config.dt``; call
    :meth:`reset` when the robot is moved by hand or after a pause. ``shield`` (a :class:`ShieldConfig`) turns
    on the safety shield over the scan and the memory; ``subgoal`` (a :class:`SubgoalConfig`) gives the
    policy the way around what the memory knows when it stalls with the straight line to the goal blocked,
    or after the shield held it, and, when the stall begins with that way more than ``spin_above_deg`` off
    the heading, first turns the robot in place toward it (through the shield, like every command).
    """

    def __init__(
        self, config: EnvConfig, shield: ShieldConfig | None = None, subgoal: SubgoalConfig | None = None
    ) -> None:
        self.config = config
        self.memory = config.scan_memory(1)
        self.angles = config.bin_angles()
        self.shield = None if shield is None else SafetyShield(self.angles, config.range_max, shield)
        self.seen = None if shield is None or shield.seen_only == "never" else SeenSpace(1, range_max=config.range_max)
        self.subgoal = None if subgoal is None else SubgoalPlanner(subgoal, config.dt)
        self._warned: set[str] = set()
        self._started = False
        self._spin_steps = 0
        """Control steps left of a turn in place toward the (sub)goal (a stall's recovery)."""
        self._bearing = 0.0
        """Bearing of the goal given to the policy at the last observation, radians."""
        self._scan = np.full(PLANNER_BINS, config.range_max, np.float32)
        """The scan of the last observation as the shield checks it, metres (the policy's may hold closed gaps)."""
        self.decisions: list[Decision] | None = None
        """Set to a list to have every :meth:`act` that reaches the policy append its :class:`Decision`."""

    def reset(self) -> None:
        """Forget the scan memory (a new start pose)."""
        self.memory.clear()
        self._started = False
        self._spin_steps = 0
        if self.shield is not None:
            self.shield.reset()
        if self.seen is not None:
            self.seen.clear()
        if self.subgoal is not None:
            self.subgoal.reset()

    def _warn_once(self, key: str, message: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            log.warning(message)

    def observation(self, scan, goal, velocity, footprint, limits) -> np.ndarray:
        """The observation vector of the training world (:data:`agninav.planner.env.OBS`) for one robot (see
        :meth:`act` for the arguments); updates the scan memory."""
        c = self.config
        scan = np.asarray(scan, dtype=np.float64)
        if scan.shape != (PLANNER_BINS,):
            raise InputError(f"scan has shape {scan.shape}: the planner takes {PLANNER_BINS} bins")
        goal = np.asarray(goal, dtype=np.float64)
        if goal.shape != (2,) or not np.isfinite(goal).all():
            raise InputError(f"goal = {goal.tolist()}: must be a finite (x, y) in the base frame, metres")
        seen = ~np.isnan(scan)
        scan = np.where(~seen | (scan == np.inf), c.range_max, np.where(scan == -np.inf, c.range_min, scan))
        scan = np.clip(scan, c.range_min, c.range_max)
        fp = np.asarray(footprint, dtype=np.float64)
        fp_net = np.clip(fp, MIN_SIDE_M / 4, MAX_SIDE_M)
        if not np.allclose(fp, fp_net):
            self._warn_once("footprint", f"footprint {fp.tolist()} outside the trained range: clamped for the policy")
        lim = np.asarray(limits, dtype=np.float64)
        lo = [V_RANGE[0], W_RANGE[0], A_RANGE[0], ALPHA_RANGE[0]]
        hi = [V_RANGE[1], W_RANGE[1], A_RANGE[1], ALPHA_RANGE[1]]
        lim_net = np.clip(lim, lo, hi)
        if not np.allclose(lim, lim_net):
            self._warn_once("limits", f"limits {lim.tolist()} outside the trained range: clamped for the policy")
        measured = np.nan_to_num(np.asarray(velocity, dtype=np.float64))
        vel = np.clip(measured, [0.0, -lim_net[1]], lim_net[:2])
        if self._started:  # the robot moved at about ``velocity`` since the previous scan
            self.memory.move_by_velocity(measured[:1], measured[1:], c.dt)
            if self.seen is not None:
                self.seen.move_by_velocity(measured[:1], measured[1:], c.dt)
        self._started = True
        self.memory.add(scan[None], self.angles)
        self.memory.clear_footprint(fp[None])
        if self.seen is not None:
            self.seen.add(scan[None], self.angles, fp[None], seen[None])
        if c.memory_see_through_m is not None:
            self.memory.clear_seen_through(
                scan[None], self.angles, c.view_blind_m, c.memory_see_through_m, c.memory_see_through_scans, seen[None]
            )
        if self.subgoal is not None:
            remembered = self.memory.points(0)  # the latest scan's points included; closed_gaps reads them too
            stalled_before = self.subgoal.following > 0
            held = self.shield is not None and self.shield.backing_m.get(0, 0.0) > 0.0  # backing up since the last step
            goal = self.subgoal.guide(remembered, goal, fp, held=held)
            if self.subgoal.following and not stalled_before:  # a stall begins: turn toward the way first?
                sg = self.subgoal.config
                if abs(math.atan2(goal[1], goal[0])) > math.radians(sg.spin_above_deg):
                    self._spin_steps = round(sg.spin_max_s / c.dt)
        distance, bearing = float(np.linalg.norm(goal)), math.atan2(goal[1], goal[0])
        self._bearing = bearing
        self._scan = scan.astype(np.float32)  # as the observation holds it
        memory = self.memory.ring()[0]
        if self.subgoal is not None and self.subgoal.config.close_gaps:
            sg = self.subgoal.config
            gaps = closed_gaps(remembered, fp, sg.clearance_m, sg.gaps_within_m, sg.cell_m)
            scan, memory = self._with_points(scan, memory, gaps)
        return assemble_observation(
            {
                "scan": scan,
                "memory": memory,
                "footprint": fp_net,
                "goal": [distance, math.sin(bearing), math.cos(bearing)],
                "velocity": vel,
                "limits": lim_net,
            }
        )

    def _with_points(self, scan: np.ndarray, memory: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, ...]:
        """``scan`` (at the view's bins) and ``memory`` (the ring's 360 deg bins) with (Q, 2) base-frame points
        added as obstacles: each bin the nearer of its reading and the nearest point in it."""
        if len(points) == 0:
            return scan, memory
        ranges, bearings = np.hypot(points[:, 0], points[:, 1]), np.arctan2(points[:, 1], points[:, 0])
        ring = memory.astype(np.float64)
        bins = np.minimum(((bearings + math.pi) * (len(ring) / (2 * math.pi))).astype(np.int64), len(ring) - 1)
        np.minimum.at(ring, bins, ranges)
        half = (self.angles[1] - self.angles[0]) / 2
        in_view = (bearings >= self.angles[0] - half) & (bearings < self.angles[-1] + half)
        view = scan.copy()
        index = np.minimum(((bearings[in_view] - self.angles[0] + half) / (2 * half)).astype(np.int64), len(view) - 1)
        np.minimum.at(view, index, np.maximum(ranges[in_view], self.config.range_min))
        return view, ring.astype(memory.dtype)

    def command(self, obs: np.ndarray, footprint: np.ndarray, limits: np.ndarray) -> tuple[float, float]:
        """The raw (v, w) for an observation; :meth:`act` then applies the limits and window."""
        raise NotImplementedError

    def act(self, scan, goal, velocity, footprint, limits) -> tuple[float, float]:
        """Command (v, w) in m/s and rad/s.

        Args:
            scan: (64,) planner scan, metres (REP-117 values allowed).
            goal: (2,) goal in the base frame, metres.
            velocity: (2,) current (v, w).
            footprint: (L1, L2, W/2), metres.
            limits: (v_max, w_max, a_max, alpha_max) of the robot.
        """
        if np.isnan(np.asarray(scan, dtype=np.float64)).all():
            self._warn_once("blind", "scan is all NaN (no perception): stopping")
            self.reset()  # the memory cannot follow motion it does not hear about
            return 0.0, 0.0
        obs = self.observation(scan, goal, velocity, footprint, limits)
        footprint = np.asarray(footprint, dtype=np.float64)
        limits = np.asarray(limits, dtype=np.float64)
        policy = self.command(obs, footprint, limits)
        spinning = self._spin_steps > 0 and abs(self._bearing) > math.radians(self.subgoal.config.spin_until_deg)
        self._spin_steps = self._spin_steps - 1 if spinning else 0
        window = v, w = within_window(
            (0.0, math.copysign(float(limits[1]), self._bearing)) if spinning else policy,
            velocity,
            limits,
            self.config.dt,
        )
        backing = 0.0
        if self.shield is not None:
            velocity = np.nan_to_num(np.asarray(velocity, dtype=np.float64))
            remembered = self.memory.points(0)
            backing = self.shield.backing_m.get(0, 0.0)
            v, w = self.shield.filter((v, w), self._scan, velocity, footprint, limits, remembered, 0, self.seen)
            if spinning and abs(w) < 0.5 * abs(window[1]):  # the shield refuses the turn: the policy takes over
                self._spin_steps = 0
        if self.decisions is not None:
            following = self.subgoal is not None and self.subgoal.following > 0
            self.decisions.append(Decision(policy, window, (v, w), max(backing, 0.0), following))
        return v, w
