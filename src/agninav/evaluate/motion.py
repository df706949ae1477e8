"""The robot's body in the closed loop: unicycle motion with its limits, gait-like camera motion, an IMU.

Legged robots do not carry their camera level: the body pitches, rolls and bobs with the gait. The gait
model is a sum of sinusoids at the step frequency (pitch and bob at twice the frequency of roll, as a
trot or walk does), with amplitudes typical of a small quadruped and a humanoid (our choice; the paper
gives none). The IMU reports the camera's attitude with white noise and a constant bias per trial.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agninav.config import CameraMount, KinematicLimits, RobotProfile


@dataclass(frozen=True)
class GaitModel:
    """Camera attitude and height oscillation of a walking robot (radians, metres, hertz)."""

    pitch_amp: float
    roll_amp: float
    bob_amp: float
    step_hz: float

    def offsets(self, t: float, phase: float = 0.0) -> tuple[float, float, float]:
        """(pitch, roll, dz) of the camera at time ``t`` seconds."""
        a = 2 * math.pi * self.step_hz * t + phase
        return (
            self.pitch_amp * math.sin(2 * a),
            self.roll_amp * math.sin(a),
            self.bob_amp * math.sin(2 * a + 0.5),
        )


GAITS = {
    "quadruped": GaitModel(pitch_amp=math.radians(3.0), roll_amp=math.radians(2.0), bob_amp=0.012, step_hz=2.0),
    "humanoid": GaitModel(pitch_amp=math.radians(2.0), roll_amp=math.radians(4.0), bob_amp=0.02, step_hz=1.2),
}
"""Gait per platform type; wheeled platforms have none."""


def gait_of(profile: RobotProfile) -> GaitModel | None:
    """The gait of the robot's platform type, or None for a wheeled base."""
    return GAITS.get(profile.platform)


@dataclass(frozen=True)
class ImuModel:
    """Attitude noise (standard deviation) and bias bound of the IMU, radians."""

    noise: float = math.radians(0.3)
    bias: float = math.radians(0.2)
    """Each trial draws a constant bias per axis uniformly in [-bias, bias]."""


def camera_mount(nominal: CameraMount, pitch: float, roll: float, dz: float) -> CameraMount:
    """The nominal mount moved by the body's attitude and height offset."""
    return CameraMount(
        z_cam=nominal.z_cam + dz, x_cam=nominal.x_cam, pitch=nominal.pitch + pitch, roll=nominal.roll + roll
    )


def limit_command(
    command: tuple[float, float], velocity: tuple[float, float], limits: KinematicLimits, dt: float
) -> tuple[float, float]:
    """What the base does with a command: speeds within the limits, reached through the acceleration limits."""
    v0, w0 = velocity
    v = float(np.clip(command[0], -limits.v_max, limits.v_max))
    w = float(np.clip(command[1], -limits.w_max, limits.w_max))
    v = float(np.clip(v, v0 - limits.a_max * dt, v0 + limits.a_max * dt))
    w = float(np.clip(w, w0 - limits.alpha_max * dt, w0 + limits.alpha_max * dt))
    return v, w
