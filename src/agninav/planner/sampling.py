"""Per-episode footprints and kinematic limits (paper VI-A), size groups, and the training curriculum.

Footprints have a perimeter in [0.6, 4.8] m with length L1 + L2 and width W each at most 1.2 m, split into
K = 5 size groups by perimeter. Limits: v_max in [0.2, 2] m/s, w_max in [pi/6, 2 pi] rad/s, a_max in
[0.2, 10] m/s^2 and alpha_max in [pi/6, 4 pi] rad/s^2 (accelerations log-uniform).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

PERIMETER_RANGE = (0.6, 4.8)
SIZE_GROUPS = 5
MAX_SIDE_M = 1.2
MIN_SIDE_M = 0.1
V_RANGE = (0.2, 2.0)
W_RANGE = (math.pi / 6, 2 * math.pi)
A_RANGE = (0.2, 10.0)
ALPHA_RANGE = (math.pi / 6, 4 * math.pi)
KINEMATIC_BANDS = ((0.2, 0.7), (0.7, 1.3), (1.3, 2.0))
"""v_max bands (m/s) for evaluation tables."""


def group_perimeters(group: int) -> tuple[float, float]:
    """Perimeter band (m) of size group 0..4."""
    lo, hi = PERIMETER_RANGE
    step = (hi - lo) / SIZE_GROUPS
    return lo + group * step, lo + (group + 1) * step


def size_group(perimeter: float) -> int:
    """The size group of a footprint perimeter (clamped to 0..4)."""
    lo, hi = PERIMETER_RANGE
    return int(min(SIZE_GROUPS - 1, max(0, (perimeter - lo) // ((hi - lo) / SIZE_GROUPS))))


def sample_footprint(rng: np.random.Generator, group: int) -> np.ndarray:
    """(L1, L2, W/2) in metres of a random footprint in size group ``group``."""
    p = rng.uniform(*group_perimeters(group))
    half_p = p / 2  # length + width
    length = rng.uniform(max(MIN_SIDE_M, half_p - MAX_SIDE_M), min(MAX_SIDE_M, half_p - MIN_SIDE_M))
    width = half_p - length
    front = length * rng.uniform(0.4, 0.6)
    return np.array([front, length - front, width / 2], np.float32)


def sample_limits(rng: np.random.Generator) -> np.ndarray:
    """(v_max, w_max, a_max, alpha_max): uniform speeds, log-uniform accelerations."""
    log_uniform = lambda lo, hi: math.exp(rng.uniform(math.log(lo), math.log(hi)))  # noqa: E731
    return np.array(
        [rng.uniform(*V_RANGE), rng.uniform(*W_RANGE), log_uniform(*A_RANGE), log_uniform(*ALPHA_RANGE)], np.float32
    )


@dataclass
class Curriculum:
    """Stages over size groups and world difficulty; advance when evaluation success passes a threshold.

    Stage s allows size groups 0..stages[s][0] and world difficulty up to stages[s][1]. The last stage is
    the full task. With ``standard_first`` one more stage follows the last: the full task again, in the
    deployed world (the run's extra obstacles: low-lying ones, doorways, tables), entered when the last
    standard stage passes the threshold; before it the worlds are the standard ones
    (:attr:`deployed_world`).
    """

    stages: tuple[tuple[int, int], ...] = ((1, 0), (2, 1), (3, 1), (4, 2), (4, 3))
    threshold: float = 0.8
    stage: int = 0
    history: list[tuple[int, float]] = field(default_factory=list)
    standard_first: bool = False

    @property
    def max_group(self) -> int:
        return self.stages[min(self.stage, len(self.stages) - 1)][0]

    @property
    def max_difficulty(self) -> int:
        return self.stages[min(self.stage, len(self.stages) - 1)][1]

    @property
    def final(self) -> bool:
        return self.stage == len(self.stages) - 1 + self.standard_first

    @property
    def deployed_world(self) -> bool:
        """Whether episodes get the run's extra obstacles now: always, unless ``standard_first`` holds them
        back to the stage after the last standard one."""
        return not self.standard_first or self.stage == len(self.stages)

    def sample(self, rng: np.random.Generator) -> tuple[int, int]:
        """(size group, world difficulty) of a new episode."""
        return int(rng.integers(0, self.max_group + 1)), int(rng.integers(0, self.max_difficulty + 1))

    def update(self, success_rate: float) -> bool:
        """Record an evaluation; advance (and return True) when it passes the threshold."""
        self.history.append((self.stage, float(success_rate)))
        if success_rate >= self.threshold and not self.final:
            self.stage += 1
            return True
        return False
