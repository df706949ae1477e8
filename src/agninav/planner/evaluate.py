"""Evaluating planners on a fixed, seeded test set: outcome tables and trajectory pictures.

Any planner is a function from a batch of observations (N, 140) to actions (N, 2) in [-1, 1]^2:
:func:`sac_actions` for DRL-DCLP, :func:`dwa_actions` for the DWA baseline. Episodes are
(seed, size group, difficulty) triples, so every planner meets the same worlds, robots and goals.
"""

from __future__ import annotations

import math
import os
from collections import Counter, defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from agninav.atomic import atomic_output
from agninav.planner.dwa import DWAConfig, DWALocalPlanner
from agninav.planner.env import OBS, BatchedNavEnv, EnvConfig
from agninav.planner.sampling import KINEMATIC_BANDS, SIZE_GROUPS
from agninav.planner.subgoal import SubgoalConfig, SubgoalPlanner
from agninav.planner.world import DIFFICULTY_LEVELS

Planner = Callable[[np.ndarray], np.ndarray]
OUTCOMES = ("success", "collision", "timeout")


def fixed_episodes(
    per_cell: int, seed: int = 12345, max_group: int = SIZE_GROUPS - 1, max_difficulty: int = DIFFICULTY_LEVELS - 1
) -> list[tuple[int, int, int]]:
    """``per_cell`` episodes for every (size group, difficulty) up to the maxima, as (seed, group, difficulty)."""
    rng = np.random.default_rng(seed)
    return [
        (int(rng.integers(2**31)), g, d)
        for g in range(max_group + 1)
        for d in range(max_difficulty + 1)
        for _ in range(per_cell)
    ]


@dataclass
class EpisodeResult:
    outcome: str
    group: int
    difficulty: int
    v_max: float
    steps: int
    path: np.ndarray
    """(T, 3) poses."""
    footprint: np.ndarray
    goal: np.ndarray


@dataclass
class Evaluation:
    """Results of one planner on one test set."""

    results: list[EpisodeResult] = field(default_factory=list)

    def rate(self, outcome: str = "success") -> float:
        return sum(r.outcome == outcome for r in self.results) / max(1, len(self.results))

    def table(self, name: str = "planner") -> str:
        """Markdown: success / collision / timeout counts per size group, v_max band and difficulty."""
        rows: dict[str, Counter] = defaultdict(Counter)
        for r in self.results:
            band = next(f"v_max {lo}-{hi}" for lo, hi in KINEMATIC_BANDS if r.v_max <= hi)
            for key in (f"group {r.group}", band, f"difficulty {r.difficulty}", "all"):
                rows[key][r.outcome] += 1
        lines = [f"| {name} | episodes | success | collision | timeout |", "|---|---|---|---|---|"]
        for key in sorted(rows, key=lambda k: (k == "all", k)):
            n = sum(rows[key].values())
            cells = " | ".join(f"{rows[key][o]} ({rows[key][o] / n:.0%})" for o in OUTCOMES)
            lines.append(f"| {key} | {n} | {cells} |")
        return "\n".join(lines)


def with_subgoals(obs: np.ndarray, env: BatchedNavEnv, subgoals: list[SubgoalPlanner], rows: np.ndarray) -> np.ndarray:
    """``obs`` with the goal of each robot in ``rows`` replaced by what its :class:`SubgoalPlanner` guides it
    to over its scan memory, as the deployed planner does (:class:`agninav.planner.local.LocalPlanner` with
    ``subgoal``); call once per step."""
    obs = obs.copy()
    for i in rows:
        distance, sin_b, cos_b = (float(x) for x in obs[i, OBS["goal"]])
        goal = subgoals[i].guide(env.memory.points(i), np.array([distance * cos_b, distance * sin_b]), env.footprint[i])
        bearing = math.atan2(goal[1], goal[0])
        obs[i, OBS["goal"]] = (np.hypot(*goal), math.sin(bearing), math.cos(bearing))
    return obs


def run(
    planner: Planner,
    episodes: list[tuple[int, int, int]],
    config: EnvConfig,
    subgoal: SubgoalConfig | None = None,
    *,
    progress: str = "",
) -> Evaluation:
    """Run every episode to its end (success, collision or timeout) and collect the results; with
    ``subgoal`` the planner steers toward subgoals over its memory (:mod:`agninav.planner.subgoal`).
    ``progress``: a progress bar of the finished episodes with this title (none when empty)."""
    from tqdm import tqdm

    bar = tqdm(total=len(episodes), desc=progress, unit="episode", disable=not progress)
    env = BatchedNavEnv(len(episodes), config)
    obs = env.reset(episodes)
    subgoals = None if subgoal is None else [SubgoalPlanner(subgoal, config.dt) for _ in range(env.n)]
    done = np.zeros(env.n, bool)
    paths = [[env.pose[i].copy()] for i in range(env.n)]
    evaluation = Evaluation()
    results: list[EpisodeResult | None] = [None] * env.n
    while not done.all():
        if subgoals is not None:
            obs = with_subgoals(obs, env, subgoals, np.flatnonzero(~done))
        actions = np.asarray(planner(obs), dtype=np.float32)
        actions[done] = (-1.0, 0.0)
        _, success, collision, timeout = env.advance(actions)
        for i in np.flatnonzero(~done):
            paths[i].append(env.pose[i].copy())
        for i in np.flatnonzero((success | collision | timeout) & ~done):
            outcome = "success" if success[i] else "collision" if collision[i] else "timeout"
            results[i] = EpisodeResult(
                outcome,
                int(env.group[i]),
                int(env.difficulty[i]),
                float(env.limits[i, 0]),
                int(env.steps[i]),
                np.array(paths[i]),
                env.footprint[i].copy(),
                env.goal[i].copy(),
            )
        bar.update(int(((success | collision | timeout) & ~done).sum()))
        done |= success | collision | timeout
        obs = env.observe()
    bar.close()
    evaluation.results = [r for r in results if r is not None]
    return evaluation


def sac_actions(model) -> Planner:
    """Deterministic actions of an SB3 SAC model."""
    return lambda obs: model.predict(obs, deterministic=True)[0]


def dwa_actions(config: EnvConfig, dwa_config: DWAConfig | None = None) -> Planner:
    """The DWA baseline as a batched planner; it sees the scan and the scan memory, as DRL-DCLP does."""
    dwa = DWALocalPlanner(config, dwa_config)

    def planner(obs: np.ndarray) -> np.ndarray:
        actions = np.zeros((len(obs), 2), np.float32)
        for i, o in enumerate(obs):
            limits = o[OBS["limits"]]
            v, w = dwa.command(o, o[OBS["footprint"]], limits)
            actions[i] = (2 * v / limits[0] - 1, w / limits[1])
        return actions

    return planner


def failed_episodes(evaluation: Evaluation, count: int = 6) -> list[int]:
    """Indices of up to ``count`` failed episodes, collisions first, then timeouts, each in test-set order."""
    order = [i for o in ("collision", "timeout") for i, r in enumerate(evaluation.results) if r.outcome == o]
    return order[:count]


def write_episodes(path: str | os.PathLike, evaluation: Evaluation, episodes: list[tuple[int, int, int]]) -> None:
    """One CSV row per episode: its index and world seed in the test set, size group, difficulty, footprint
    (L1, L2, W/2, m), v_max (m/s), outcome and steps, so that two planners can be compared episode by episode."""
    header = "index,seed,group,difficulty,l1_m,l2_m,half_width_m,v_max_mps,outcome,steps"
    rows = [
        f"{i},{seed},{r.group},{r.difficulty},{r.footprint[0]:.4f},{r.footprint[1]:.4f},{r.footprint[2]:.4f},"
        f"{r.v_max:.4f},{r.outcome},{r.steps}"
        for i, ((seed, _, _), r) in enumerate(zip(episodes, evaluation.results, strict=True))
    ]
    with atomic_output(path) as tmp:
        tmp.write_text("\n".join([header, *rows]) + "\n")


def plot_trajectories(
    path: str | os.PathLike,
    evaluation: Evaluation,
    episodes: list[tuple[int, int, int]],
    config: EnvConfig,
    indices: list[int] | None = None,
    title: str = "",
) -> None:
    """Top-down pictures of the episodes at ``indices`` of the test set (default: the first six): obstacles,
    path, footprints, start, goal, collisions; each titled with its index, outcome, size group and difficulty."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Patch, Polygon

    if indices is None:
        indices = list(range(min(6, len(evaluation.results))))
    if not indices:
        raise ValueError("plot_trajectories: no episodes to draw")
    env = BatchedNavEnv(1, config)
    fig, axes = plt.subplots(1, len(indices), figsize=(3.2 * len(indices), 3.9), squeeze=False)
    for ax, index in zip(axes[0], indices, strict=True):
        result = evaluation.results[index]
        env.reset([episodes[index]])
        w = env.world
        for cx, cy, hx, hy, yaw in w.rects[0][w.rect_valid[0]]:
            c, s = np.cos(yaw), np.sin(yaw)
            corners = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]]) @ np.array([[c, s], [-s, c]]) + (cx, cy)
            ax.add_patch(Polygon(corners, color="0.4"))
        for cx, cy, r in w.circles[0][w.circle_valid[0]]:
            ax.add_patch(Circle((cx, cy), r, color="0.4"))
        p = result.path
        ax.plot(p[:, 0], p[:, 1], "-", color="tab:blue", lw=1)
        l1, l2, hw = result.footprint
        for pose in p[:: max(1, len(p) // 8)]:
            c, s = np.cos(pose[2]), np.sin(pose[2])
            box = np.array([[l1, hw], [-l2, hw], [-l2, -hw], [l1, -hw]]) @ np.array([[c, s], [-s, c]]) + pose[:2]
            ax.add_patch(Polygon(box, fill=False, ec="tab:blue", lw=0.6))
        ax.plot(*p[0, :2], "go", ms=5)
        ax.plot(*result.goal, "r*", ms=8)
        if result.outcome == "collision":
            ax.plot(*p[-1, :2], "rx", ms=9, mew=2)
        ax.set_title(f"#{index} {result.outcome}, group {result.group}, difficulty {result.difficulty}", fontsize=8)
        ax.set_aspect("equal")
        ax.autoscale_view()
        ax.tick_params(labelsize=6)
        ax.set_xlabel("x (m)", fontsize=7)
        ax.set_ylabel("y (m)", fontsize=7)
    legend = [
        Patch(color="0.4", label="obstacle"),
        Line2D([], [], color="tab:blue", lw=1, label="path"),
        Patch(fill=False, ec="tab:blue", lw=0.6, label="footprint"),
        Line2D([], [], color="g", marker="o", ls="", ms=5, label="start"),
        Line2D([], [], color="r", marker="*", ls="", ms=8, label="goal"),
        Line2D([], [], color="r", marker="x", ls="", ms=8, mew=2, label="collision"),
    ]
    columns = len(legend) if len(indices) > 1 else 3  # one panel is too narrow for one row
    fig.legend(handles=legend, loc="lower center", ncol=columns, fontsize=7, frameon=False)
    fig.suptitle(f"{title}: top-down, world frame" if title else "top-down, world frame", fontsize=9)
    fig.tight_layout(rect=(0, 0.09 * len(legend) / columns, 1, 1))
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
