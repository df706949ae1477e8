"""The benchmark's reports from its trial results: ``tables.md`` (success / collision / other with bootstrap
intervals, perception errors, latency, what failed trials ended at), ``summary.json`` and the galleries."""

from __future__ import annotations

import json
import re
from collections import defaultdict
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from agninav.atomic import atomic_write_bytes
from agninav.config import load_robot
from agninav.evaluate.closed_loop import (
    ERROR_BIN_M,
    OTHER_OUTCOMES,
    STOPPED_NEAR_M,
    stopped_at,
)
from agninav.evaluate.gallery import benchmark_panels, plot_gallery
from agninav.evaluate.routes import held_out_scene
from agninav.evaluate.stats import bootstrap_interval
from agninav.perception.evaluate import HAZARDS

if TYPE_CHECKING:
    from agninav.evaluate.benchmark import BenchmarkConfig


def rates(results: list[dict], seed: int = 0) -> dict:
    """Counts and 95 % bootstrap intervals of success, collision and other (timeout, stuck or lost track)."""
    outcomes = np.array([r["outcome"] for r in results])
    out = {"trials": len(results)}
    for name, hit in (
        ("success", outcomes == "success"),
        ("collision", outcomes == "collision"),
        ("other", np.isin(outcomes, OTHER_OUTCOMES)),
    ):
        out[name] = int(hit.sum())
        out[f"{name}_ci"] = bootstrap_interval(hit, seed=seed)
    return out


def perception_summary(results: list[dict]) -> dict | None:
    """Scan MAE, p95 and FN / FP rates over the frames of the given trials (None without perception)."""
    counted = [r["perception"] for r in results if r.get("perception")]
    if not counted:
        return None
    hist = np.sum([np.asarray(p["error_hist"]) for p in counted], axis=0)
    centres = np.arange(len(hist)) * ERROR_BIN_M
    n = hist.sum()
    out = {"columns": int(n), "mae": float((hist * centres).sum() / max(n, 1))}
    out["p95"] = float(centres[np.searchsorted(np.cumsum(hist), 0.95 * n)]) if n else float("nan")
    for c in HAZARDS:
        bad, total = (sum(p["fn"][c][i] for p in counted) for i in (0, 1))
        out[f"fn_{c}"] = bad / total if total else float("nan")
    bad, total = (sum(p["fp"][i] for p in counted) for i in (0, 1))
    out["fp"] = bad / total if total else float("nan")
    return out


def latency_summary(results: list[dict]) -> dict:
    """Median and p95 ms per stage, and closed-loop steps per second (compute only) of the given trials."""
    stages = defaultdict(list)
    for r in results:
        for stage, values in r["latency_ms"].items():
            stages[stage].extend(values)
    out = {s: (float(np.median(v)), float(np.percentile(v, 95))) for s, v in stages.items() if v}
    steps = sum(r["steps"] for r in results)
    total_ms = sum(sum(sum(v) for v in r["latency_ms"].values()) for r in results)
    out["steps_per_s"] = 1000 * steps / total_ms if total_ms else float("nan")
    return out


def object_class(name: str) -> str:
    """A scene object's class from its name: ``table_leg_13`` -> ``table_leg``."""
    return re.sub(r"_\d+$", "", name)


def with_stopped_near(results: list[dict], seed: int) -> list[dict]:
    """The results with ``stopped_near`` filled in where older code did not record it (from the last pose
    of the path, in the trial's scene)."""
    from agninav.sim.collision import CollisionWorld, Pose2D

    filled, worlds, embodiments = [], {}, {}
    for r in results:
        if r["outcome"] in OTHER_OUTCOMES and "stopped_near" not in r:
            if r["index"] not in worlds:  # every method drives the same scenes
                worlds[r["index"]] = CollisionWorld(held_out_scene(r["index"], seed))
            if r["robot"] not in embodiments:
                embodiments[r["robot"]] = load_robot(r["robot"]).embodiment
            name = stopped_at(worlds[r["index"]], Pose2D(*r["path"][-1]), embodiments[r["robot"]])
            r = {**r, "stopped_near": name}
        filled.append(r)
    return filled


def failure_causes(results: list[dict]) -> dict[str, dict[str, int]]:
    """What the failed trials ended at, by object class: ``collision`` (the obstacle hit) and ``stopped``
    (stuck, timed out or lost track: the nearest obstacle within :data:`STOPPED_NEAR_M` of the footprint, ``open floor``
    when none was that near), each {class: count}, most frequent first."""
    causes: dict[str, dict[str, int]] = {"collision": defaultdict(int), "stopped": defaultdict(int)}
    for r in results:
        if r["outcome"] == "collision":
            causes["collision"][object_class(r["collision_with"])] += 1
        elif r["outcome"] in OTHER_OUTCOMES:
            causes["stopped"][object_class(r["stopped_near"]) if r["stopped_near"] else "open floor"] += 1
    return {k: dict(sorted(v.items(), key=lambda kv: (-kv[1], kv[0]))) for k, v in causes.items()}


def _pct(count: int, n: int, ci: tuple[float, float]) -> str:
    interval = "n/a" if np.isnan(ci[0]) else f"{100 * ci[0]:.0f}-{100 * ci[1]:.0f} %"
    return f"{count}/{n} [{interval}]"


def write_reports(results: list[dict], config: BenchmarkConfig) -> Path:
    """``tables.md``, ``summary.json`` and the galleries from the trial results."""
    out = Path(config.out)
    results = with_stopped_near(results, config.seed)
    groups = defaultdict(list)
    for r in results:
        groups[(r["robot"], r["method"])].append(r)
    robots = [load_robot(n).name for n in config.robots]
    methods = list(config.methods)
    lines = [
        "# Closed-loop benchmark",
        "",
        f"Seed {config.seed}; faults {'on' if config.faults else 'off'}; {'quick mode; ' if config.quick else ''}"
        "success / collision / other (timeout, stuck or lost track) with 95 % bootstrap percentile intervals "
        "(B = 10,000).",
        "",
        "| robot | method | S | C | O |",
        "|---|---|---|---|---|",
    ]
    summary: dict = {"config": asdict(config), "rates": {}, "perception": {}, "latency": {}}
    for robot in robots:
        for method in methods:
            rs = groups.get((robot, method), [])
            if not rs:
                continue
            rate = rates(rs, config.seed)
            summary["rates"][f"{robot}/{method}"] = rate
            n = rate["trials"]
            lines.append(
                f"| {robot} | {method} | {_pct(rate['success'], n, rate['success_ci'])} | "
                f"{_pct(rate['collision'], n, rate['collision_ci'])} | {_pct(rate['other'], n, rate['other_ci'])} |"
            )
    lines += [
        "",
        "## Perception on the frames seen in the trials",
        "",
        "Column-min labels of the rendered depth at the H_max given to perception; MAE and p95 over labelled "
        "obstacle columns (predicted free = r_max), FN per hazard class, FP over labelled free columns.",
        "",
        "| method | columns | MAE (m) | p95 (m) | " + " | ".join(f"FN {c}" for c in HAZARDS) + " | FP |",
        "|---|---|---|---|" + "---|" * (len(HAZARDS) + 1),
    ]
    for method in methods:
        p = perception_summary([r for r in results if r["method"] == method])
        if p is None:
            continue
        summary["perception"][method] = p
        fns = " | ".join(f"{100 * p[f'fn_{c}']:.1f} %" for c in HAZARDS)
        lines.append(f"| {method} | {p['columns']} | {p['mae']:.3f} | {p['p95']:.2f} | {fns} | {100 * p['fp']:.1f} % |")
    lines += [
        "",
        "## What the failed trials ended at",
        "",
        "Collisions: the obstacle hit. Stopped (stuck, timed out or lost track): the nearest obstacle reaching "
        f"into the robot's [0, H_max] within {STOPPED_NEAR_M:g} m of its footprint at the end, or open floor.",
        "",
        "| robot | method | collisions with | stopped at |",
        "|---|---|---|---|",
    ]
    summary["failures"] = {}
    for robot in robots:
        for method in methods:
            causes = failure_causes(groups.get((robot, method), []))
            if not any(causes.values()):
                continue
            summary["failures"][f"{robot}/{method}"] = causes
            cells = (", ".join(f"{name} {n}" for name, n in causes[k].items()) or "-" for k in causes)
            lines.append(f"| {robot} | {method} | " + " | ".join(cells) + " |")
    stages = ("render", "perception", "planner", "collision")
    lines += [
        "",
        "## Latency per control step (median / p95 ms, one core per worker)",
        "",
        "| method | " + " | ".join(stages) + " | steps/s |",
        "|---|" + "---|" * (len(stages) + 1),
    ]
    for method in methods:
        lat = latency_summary([r for r in results if r["method"] == method])
        if "steps_per_s" not in lat or not any(s in lat for s in stages):
            continue
        summary["latency"][method] = lat
        cells = " | ".join(f"{lat[s][0]:.1f} / {lat[s][1]:.1f}" if s in lat else "-" for s in stages)
        lines.append(f"| {method} | {cells} | {lat['steps_per_s']:.1f} |")
    path = out / "tables.md"
    atomic_write_bytes(path, ("\n".join(lines) + "\n").encode())
    atomic_write_bytes(out / "summary.json", json.dumps(summary, indent=1).encode())
    for robot in robots:
        robot_results = [r for r in results if r["robot"] == robot]
        if robot_results:
            panels = benchmark_panels(robot_results, load_robot(robot), config.seed)
            title = f"{robot}: closed-loop trajectories (footprint of {methods[0]} every 1 s)"
            plot_gallery(out / f"gallery_{robot}.png", panels, methods, title)
    return path
