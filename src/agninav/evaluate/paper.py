"""The paper's Table V from benchmark runs: each of its methods' S / C / O per robot beside the paper's own.

``agninav table RUN [RUN ...]`` collects the trials of one or more ``agninav benchmark`` output folders of one
seed (a method may come from any of them, but from one only) and prints, per row of the paper's table, this
project's counts with the success rate's 95 % bootstrap interval, and the paper's counts under them. The rows
stand for the paper's methods as :data:`PAPER_ROWS` maps them; ``gt-depth-colmin`` (perfect depth, the upper
bound) has no row in the paper.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from agninav.errors import AgniNavError
from agninav.evaluate.report import rates

ROBOTS = ("dmr1", "dmr2", "dmr3", "dmr4", "dmr5")
PAPER_ROWS = (
    ("E2E DRL", "e2e"),
    ("ORB-SLAM3 + TEB (here: + DWA)", "orbslam3-dwa"),
    ("DPT+CR (here: depth network + centre row)", "depth-centerrow"),
    ("DAv2+FT+ColMin (here: depth network + column-min)", "depth-colmin"),
    ("AgniNav", "agninav"),
    ("upper bound: perfect depth + column-min", "gt-depth-colmin"),
)
"""(the paper's row, the benchmark method standing for it)."""
PAPER_TABLE_V = {
    "e2e": ((18, 13, 9), (12, 17, 11), (12, 19, 9), (4, 12, 4), (4, 10, 6)),
    "orbslam3-dwa": ((28, 6, 6), (22, 10, 8), (20, 12, 8), (7, 8, 5), (5, 11, 4)),
    "depth-centerrow": ((30, 6, 4), (24, 11, 5), (22, 11, 7), (9, 8, 3), (7, 9, 4)),
    "depth-colmin": ((34, 3, 3), (32, 4, 4), (31, 5, 4), (14, 3, 3), (13, 4, 3)),
    "agninav": ((39, 0, 1), (38, 1, 1), (38, 1, 1), (18, 1, 1), (18, 2, 0)),
}
"""The paper's Table V, S / C / O per robot DMR1-DMR5 (real robots, 40 or 20 trials)."""


def collect_runs(runs: list[str | os.PathLike]) -> tuple[int, dict[str, list[dict]]]:
    """(seed, trials per method) of benchmark output folders.

    Raises:
        AgniNavError: a folder without results, runs of different seeds, or a method in two of them.
    """
    from agninav.evaluate.benchmark import read_results
    from agninav.evaluate.diagnose import load_run_config

    seeds, by_method, source = set(), {}, {}
    for run in runs:
        results_file = Path(run) / "results.jsonl"
        if not results_file.is_file():
            raise AgniNavError(f"{run}: not a benchmark output folder (no results.jsonl)")
        seeds.add(load_run_config(run).seed)
        for r in read_results(results_file):
            method = r["method"]
            if source.setdefault(method, str(run)) != str(run):
                raise AgniNavError(f"method {method} is in both {source[method]} and {run}: give one of them")
            by_method.setdefault(method, []).append(r)
    if len(seeds) > 1:
        raise AgniNavError(f"runs of seeds {sorted(seeds)}: a table compares trials of one seed")
    return seeds.pop() if seeds else 0, by_method


def paper_table(runs: list[str | os.PathLike]) -> str:
    """The markdown report of :func:`collect_runs`'s trials in the paper's Table V layout (module doc)."""
    seed, by_method = collect_runs(runs)
    head = "| method | | " + " | ".join(r.upper() for r in ROBOTS) + " | all |"
    lines = [head, "|" + "---|" * (len(ROBOTS) + 3)]
    for paper_name, method in PAPER_ROWS:
        trials = by_method.get(method, [])
        cells = []
        for robot in (*ROBOTS, None):
            mine = [t for t in trials if robot is None or t["robot"] == robot]
            cells.append(_cell(mine, seed) if mine else "not run")
        lines.append(f"| {paper_name} | `{method}`, seed {seed} | " + " | ".join(cells) + " |")
        if method in PAPER_TABLE_V:
            paper = PAPER_TABLE_V[method]
            total = tuple(sum(row[i] for row in paper) for i in range(3))
            lines.append("| | paper | " + " | ".join(" / ".join(map(str, c)) for c in (*paper, total)) + " |")
    return (
        f"# Table V of the paper beside this benchmark (seed {seed})\n\n"
        "S / C / O (success / collision / other); this project's cells add the success rate's 95 % bootstrap "
        "interval. Simulated held-out scenes here, real robots and buildings in the paper.\n\n"
        + "\n".join(lines)
        + "\n"
    )


def _cell(trials: list[dict], seed: int) -> str:
    r = rates(trials, seed)
    lo, hi = r["success_ci"]
    interval = "" if math.isnan(lo) else f" [{100 * lo:.0f}-{100 * hi:.0f} %]"
    return f"{r['success']} / {r['collision']} / {r['other']}{interval}"
