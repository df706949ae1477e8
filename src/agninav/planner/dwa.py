"""A footprint-aware Dynamic Window Approach, the classical baseline of DRL-DCLP.

Velocity samples inside the acceleration-limited window, constant-command rollouts of ``horizon_s``, a
rollout rejected when any scan point falls inside the footprint rectangle (plus ``margin_m``) at any pose,
and score = heading toward the goal + progress + clearance + speed. When every sample is rejected the
planner stops. :class:`DWAPlanner` is the algorithm on one scan; :class:`DWALocalPlanner` deploys it with the
scan memory and the safety rules of the learned policy (:class:`agninav.planner.local.LocalPlanner`), so the
two are interchangeable: ``act(scan, goal, velocity, footprint, limits)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agninav.planner.env import OBS, EnvConfig
from agninav.planner.local import LocalPlanner
from agninav.planner.memory import MEMORY_ANGLES
from agninav.planner.rollout import constant_command_rollout, footprint_clearance, scan_points
from agninav.planner.subgoal import SubgoalConfig


@dataclass(frozen=True)
class DWAConfig:
    """Weights and sampling of the window."""

    horizon_s: float = 1.5
    dt: float = 0.1
    """Control period (the window spans one period of acceleration) and rollout step, s."""
    v_samples: int = 7
    w_samples: int = 15
    margin_m: float = 0.05
    heading_weight: float = 1.0
    progress_weight: float = 1.0
    clearance_weight: float = 0.4
    speed_weight: float = 0.2
    clearance_cap_m: float = 1.0


class DWAPlanner:
    """Footprint-aware DWA over the planner's 64-bin scan.

    Args:
        bin_angles: (B,) bin-centre angles in the base frame, radians (the scan's 64, optionally followed
            by the scan memory's).
        range_max: ranges at or beyond it are no obstacle, metres.
    """

    def __init__(self, bin_angles: np.ndarray, range_max: float = 5.0, config: DWAConfig | None = None) -> None:
        self.angles = np.asarray(bin_angles, dtype=np.float64)
        self.range_max = range_max
        self.config = config or DWAConfig()

    def act(
        self, scan: np.ndarray, goal: np.ndarray, velocity: np.ndarray, footprint: np.ndarray, limits: np.ndarray
    ) -> tuple[float, float]:
        """Command (v, w) for one robot.

        Args:
            scan: (B,) ranges at ``bin_angles``, metres (non-finite or >= range_max = no obstacle).
            goal: (2,) goal position in the base frame, metres.
            velocity: (2,) current (v, w).
            footprint: (L1, L2, W/2), metres.
            limits: (v_max, w_max, a_max, alpha_max).
        """
        c = self.config
        v0, w0 = float(velocity[0]), float(velocity[1])
        v_max, w_max, a_max, alpha_max = (float(x) for x in limits)
        vs = np.linspace(max(0.0, v0 - a_max * c.dt), min(v_max, v0 + a_max * c.dt), c.v_samples)
        ws = np.linspace(max(-w_max, w0 - alpha_max * c.dt), min(w_max, w0 + alpha_max * c.dt), c.w_samples)
        v, w = (a.ravel() for a in np.meshgrid(vs, ws, indexing="ij"))  # (S,)
        t = np.arange(1, round(c.horizon_s / c.dt) + 1) * c.dt  # (T,)
        x, y, yaw = constant_command_rollout(v, w, t)
        points = scan_points(scan, self.angles, self.range_max)
        inflated = tuple(float(f) + c.margin_m for f in footprint)
        distance = footprint_clearance(points, x, y, yaw, inflated).min(axis=1)  # (S,), 0 = a point inside
        collides = distance <= 0.0
        clearance = np.minimum(distance, c.clearance_cap_m)
        if collides.all():
            return 0.0, 0.0
        end = np.stack([x[:, -1], y[:, -1]], -1)
        to_goal = np.asarray(goal, dtype=np.float64)[None] - end
        bearing = np.arctan2(to_goal[:, 1], to_goal[:, 0]) - yaw[:, -1]
        heading = np.cos(bearing)
        progress = (np.linalg.norm(goal) - np.linalg.norm(to_goal, axis=1)) / max(v_max * c.horizon_s, 1e-6)
        score = (
            c.heading_weight * heading
            + c.progress_weight * progress
            + c.clearance_weight * clearance
            + c.speed_weight * v / max(v_max, 1e-6)
        )
        score[collides] = -np.inf
        best = int(np.argmax(score))
        return float(v[best]), float(w[best])


class DWALocalPlanner(LocalPlanner):
    """The DWA baseline behind the deployment interface; it sees the scan and the scan memory (and, with
    ``subgoal``, steers toward the subgoals of :mod:`agninav.planner.subgoal`)."""

    def __init__(
        self, config: EnvConfig, dwa_config: DWAConfig | None = None, subgoal: SubgoalConfig | None = None
    ) -> None:
        super().__init__(config, subgoal=subgoal)
        self.dwa = DWAPlanner(np.concatenate([config.bin_angles(), MEMORY_ANGLES]), config.range_max, dwa_config)

    def command(self, obs: np.ndarray, footprint: np.ndarray, limits: np.ndarray) -> tuple[float, float]:
        distance, sin_b, cos_b = obs[OBS["goal"]]
        return self.dwa.act(
            np.concatenate([obs[OBS["scan"]], obs[OBS["memory"]]]),
            np.array([distance * cos_b, distance * sin_b]),
            obs[OBS["velocity"]],
            footprint,
            limits,
        )
