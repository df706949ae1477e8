"""``agninav compare``: two benchmark runs on the same routes, trial by trial.

Two runs of one seed drive the same routes, so each trial of one run has a partner in the other (same
robot, route and, unless told otherwise, method). Totals alone hide what changed: +1 success may be 5
gained and 4 lost. This module pairs the trials and reports, per robot, the outcomes of both runs, the
trials that changed, and an exact McNemar test on the changed pairs (is "more successes" or "fewer
collisions" more than the chaotic divergence of a closed loop produces?), then lists every changed trial
with what it ended at and the first step at which its two paths part.

Outcomes are compared as S / C / O (``success``, ``collision``, other = ``timeout``, ``stuck`` or ``lost``), as in the
benchmark's tables.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from scipy.stats import binomtest

from agninav.errors import ConfigError
from agninav.evaluate.benchmark import read_results
from agninav.evaluate.report import object_class

OUTCOME_CLASSES = ("success", "collision", "other")


def outcome_class(outcome: str) -> str:
    """``success``, ``collision`` or ``other`` (a trial that timed out, got stuck or lost its track)."""
    return outcome if outcome in ("success", "collision") else "other"


@dataclass(frozen=True)
class PairedTrial:
    """One route driven by one robot in both runs."""

    robot: str
    index: int
    """The route's held-out scene index."""
    a: dict
    b: dict

    @property
    def changed(self) -> bool:
        """Whether the two outcomes differ as S / C / O."""
        return outcome_class(self.a["outcome"]) != outcome_class(self.b["outcome"])

    @property
    def diverged_at(self) -> int | None:
        """The first control step at which the two paths differ (None when they are the same)."""
        pa, pb = self.a["path"], self.b["path"]
        for step, (u, v) in enumerate(zip(pa, pb, strict=False)):
            if list(u) != list(v):
                return step
        return None if len(pa) == len(pb) else min(len(pa), len(pb))


def pair_trials(a: list[dict], b: list[dict], method_a: str, method_b: str) -> list[PairedTrial]:
    """The trials of ``method_a`` in ``a`` and of ``method_b`` in ``b`` on the same (robot, route), in robot
    then route order; trials without a partner are left out."""
    side_b = {(r["robot"], r["index"]): r for r in b if r["method"] == method_b}
    pairs = [
        PairedTrial(r["robot"], r["index"], r, side_b[(r["robot"], r["index"])])
        for r in a
        if r["method"] == method_a and (r["robot"], r["index"]) in side_b
    ]
    return sorted(pairs, key=lambda p: (p.robot, p.index))


def mcnemar_p(gained: int, lost: int) -> float:
    """Two-sided exact McNemar p-value: the chance of a split at least this uneven among ``gained + lost``
    changed trials if each change were a fair coin (1.0 when nothing changed)."""
    n = gained + lost
    return 1.0 if n == 0 else float(binomtest(gained, n, 0.5).pvalue)


def _ended_at(r: dict) -> str:
    if r["outcome"] == "collision":
        return f"hit {object_class(r['collision_with'])}"
    if r["outcome"] in ("stuck", "timeout", "lost"):
        near = r.get("stopped_near", "")
        return f"{r['outcome']} at {object_class(near)}" if near else f"{r['outcome']}, open floor"
    return "goal"


def _counts(results: list[dict]) -> str:
    c = Counter(outcome_class(r["outcome"]) for r in results)
    return "/".join(str(c[k]) for k in OUTCOME_CLASSES)


def compare_report(pairs: list[PairedTrial], label_a: str, label_b: str) -> str:
    """A markdown report of the paired trials: per robot S / C / O of both runs, successes and collisions
    gained and lost with their McNemar p-values, the S / C / O transition matrix, and the changed trials."""
    if not pairs:
        raise ConfigError("the two runs have no trial in common (same robots, routes and methods?)")
    robots = sorted({p.robot for p in pairs})
    lines = [
        f"# Trial by trial: {label_a} and {label_b}",
        "",
        f"{len(pairs)} paired trials; S / C / O = success / collision / other (timeout, stuck or lost). Gained and "
        "lost count the trials that changed; p is the two-sided exact McNemar test on them.",
        "",
        "| robot | trials | A: S/C/O | B: S/C/O | successes +/- | p | collisions +/- | p | changed |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for robot in [*robots, "all"]:
        rows = [p for p in pairs if robot in ("all", p.robot)]
        classes = [(outcome_class(p.a["outcome"]), outcome_class(p.b["outcome"])) for p in rows]
        cells = []
        for k in ("success", "collision"):
            gained, lost = sum(cb == k != ca for ca, cb in classes), sum(ca == k != cb for ca, cb in classes)
            cells.append(f"+{gained} / -{lost} | {mcnemar_p(gained, lost):.2f}")
        name = "**all**" if robot == "all" else robot
        lines.append(
            f"| {name} | {len(rows)} | {_counts([p.a for p in rows])} | {_counts([p.b for p in rows])} | "
            f"{cells[0]} | {cells[1]} | {sum(p.changed for p in rows)} |"
        )
    matrix = Counter((outcome_class(p.a["outcome"]), outcome_class(p.b["outcome"])) for p in pairs)
    lines += ["", "## Outcome transitions (rows A, columns B)", "", "| A \\ B | " + " | ".join(OUTCOME_CLASSES) + " |"]
    lines.append("|---|" + "---|" * len(OUTCOME_CLASSES))
    for ca in OUTCOME_CLASSES:
        lines.append(f"| {ca} | " + " | ".join(str(matrix[(ca, cb)]) for cb in OUTCOME_CLASSES) + " |")
    changed = [p for p in pairs if p.changed]
    lines += ["", "## Changed trials", ""]
    if not changed:
        lines.append("None.")
    else:
        lines += ["| robot | route | A | B | paths part at step |", "|---|---|---|---|---|"]
        for p in changed:
            lines.append(f"| {p.robot} | {p.index} | {_ended_at(p.a)} | {_ended_at(p.b)} | {p.diverged_at} |")
    same_path = sum(p.diverged_at is None for p in pairs)
    lines += ["", f"{same_path} of {len(pairs)} paired trials drove the same path step for step."]
    return "\n".join(lines) + "\n"


def load_run(run: str | Path) -> tuple[list[dict], int]:
    """The trial results and the seed of a benchmark output folder."""
    run = Path(run)
    results_path, config_path = run / "results.jsonl", run / "config.json"
    if not results_path.is_file():
        raise ConfigError(f"{results_path}: no such file (is {run} an `agninav benchmark --out` folder?)")
    results = read_results(results_path)
    if not results:
        raise ConfigError(f"{results_path}: no finished trial")
    try:
        seed = int(json.loads(config_path.read_text())["seed"])
    except FileNotFoundError as exc:
        raise ConfigError(f"{config_path}: no such file (the run's seed is needed to pair its routes)") from exc
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"{config_path}: no integer field 'seed' ({exc})") from exc
    return results, seed


def compare_runs(run_a: str | Path, run_b: str | Path, methods: list[tuple[str, str]] | None = None) -> str:
    """The report of ``run_b`` against ``run_a``, one section per method pair (method in A, method in B).

    By default every method both runs hold, paired with itself. The runs must share a seed (otherwise their
    routes differ and no trial has a partner).
    """
    a, seed_a = load_run(run_a)
    b, seed_b = load_run(run_b)
    if seed_a != seed_b:
        raise ConfigError(f"the runs have different seeds ({run_a}: {seed_a}, {run_b}: {seed_b}): different routes")
    if methods is None:
        in_b = {r["method"] for r in b}
        methods = [(m, m) for m in dict.fromkeys(r["method"] for r in a) if m in in_b]
        if not methods:
            raise ConfigError(f"{run_a} and {run_b} have no method in common (pair methods with --pair A:B)")
    sections = []
    for method_a, method_b in methods:
        for run, results, method in ((run_a, a, method_a), (run_b, b, method_b)):
            if not any(r["method"] == method for r in results):
                raise ConfigError(f"{run}: no trial of method {method!r}")
        label_a, label_b = f"A = {run_a} `{method_a}`", f"B = {run_b} `{method_b}`"
        sections.append(compare_report(pair_trials(a, b, method_a, method_b), label_a, label_b))
    return "\n".join(sections)
