"""Benchmark results -> tables, on fabricated trials (no MuJoCo): every count lands in its own column."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from agninav.errors import ConfigError
from agninav.evaluate.benchmark import BenchmarkConfig
from agninav.evaluate.methods import MethodSpec
from agninav.evaluate.report import write_reports
from agninav.evaluate.stats import bootstrap_interval


def _trial(method: str, i: int, outcome: str, **extra) -> dict:
    return {
        "robot": "dmr1",
        "method": method,
        "index": i % 2,
        "outcome": outcome,
        "path": [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]],
        "start": [0.0, 0.0, 0.0],
        "goal": [1.0, 0.0],
        "collision_with": "",
        "stopped_near": "",
        "perception": None,
        "steps": 2,
        "latency_ms": {"planner": [1.0, 3.0]},
        **extra,
    }


def test_tables_put_success_collision_and_other_in_their_own_columns(tmp_path):
    outcomes = ["success"] * 7 + ["collision"] * 2 + ["timeout"]
    results = [
        _trial("agninav", i, o, collision_with=f"table_leg_{i}" if o == "collision" else "", stopped_near="cable_3")
        for i, o in enumerate(outcomes)
    ]
    results += [_trial("gt-depth-colmin", i, "stuck", stopped_near="wall_1") for i in range(3)]
    config = BenchmarkConfig(out=str(tmp_path), robots=("dmr1",), methods=("agninav", "gt-depth-colmin"), trials=10)
    text = write_reports(results, config).read_text()

    def cell(count: int, hits: list[bool]) -> str:
        lo, hi = bootstrap_interval(hits, seed=0)
        return f"{count}/{len(hits)} [{100 * lo:.0f}-{100 * hi:.0f} %]"

    success, collision = [o == "success" for o in outcomes], [o == "collision" for o in outcomes]
    other = [o == "timeout" for o in outcomes]
    assert f"| dmr1 | agninav | {cell(7, success)} | {cell(2, collision)} | {cell(1, other)} |" in text
    none, all_ = [False] * 3, [True] * 3
    assert f"| dmr1 | gt-depth-colmin | {cell(0, none)} | {cell(0, none)} | {cell(3, all_)} |" in text
    assert "| dmr1 | agninav | table_leg 2 | cable 1 |" in text
    assert "| dmr1 | gt-depth-colmin | - | wall 3 |" in text
    assert re.search(r"\| agninav \| - \| - \| 2\.0 / 3\.0 \| - \| 500\.0 \|", text)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert {k: summary["rates"]["dmr1/agninav"][k] for k in ("trials", "success", "collision", "other")} == {
        "trials": 10,
        "success": 7,
        "collision": 2,
        "other": 1,
    }
    assert (tmp_path / "gallery_dmr1.png").stat().st_size > 10_000


def test_an_unknown_planner_or_scan_source_is_refused_not_run_unshielded():
    with pytest.raises(ConfigError, match="planner = 'dclp-unshieled'"):
        MethodSpec("network", planner="dclp-unshieled")
    with pytest.raises(ConfigError, match="scan = 'depth'"):
        MethodSpec("depth")


def test_one_trial_has_no_interval(tmp_path):
    assert all(np.isnan(bootstrap_interval([True])))
    config = BenchmarkConfig(out=str(tmp_path), robots=("dmr1",), methods=("agninav",), trials=1)
    text = write_reports([_trial("agninav", 0, "success")], config).read_text()
    assert "| dmr1 | agninav | 1/1 [n/a] | 0/1 [n/a] | 0/1 [n/a] |" in text


def _run_folder(folder, seed: int, trials: list[dict]) -> str:
    from dataclasses import asdict

    folder.mkdir()
    methods = tuple(sorted({t["method"] for t in trials}))
    config = asdict(BenchmarkConfig(out=str(folder), methods=methods, seed=seed))
    (folder / "config.json").write_text(json.dumps(config))
    (folder / "results.jsonl").write_text("".join(json.dumps(t) + "\n" for t in trials))
    return str(folder)


def test_the_paper_table_puts_each_method_of_several_runs_beside_the_papers_row(tmp_path):
    from agninav.errors import AgniNavError
    from agninav.evaluate.paper import paper_table

    e2e = [_trial("e2e", i, o) for i, o in enumerate(["success", "collision", "timeout", "success"])]
    upper = [{**_trial("gt-depth-colmin", i, "success"), "robot": "dmr4"} for i in range(3)]
    a, b = _run_folder(tmp_path / "a", 0, e2e), _run_folder(tmp_path / "b", 0, upper)
    table = paper_table([a, b])
    lo, hi = bootstrap_interval([True, False, False, True], seed=0)
    row = f"| E2E DRL | `e2e`, seed 0 | 2 / 1 / 1 [{100 * lo:.0f}-{100 * hi:.0f} %] | not run | not run |"
    assert row in table
    assert "| | paper | 18 / 13 / 9 | 12 / 17 / 11 | 12 / 19 / 9 | 4 / 12 / 4 | 4 / 10 / 6 | 50 / 71 / 39 |" in table
    assert "| not run | 3 / 0 / 0 [100-100 %] | not run | 3 / 0 / 0 [100-100 %] |" in table  # DMR4, all
    assert "| AgniNav | `agninav`, seed 0 | not run |" in table
    with pytest.raises(AgniNavError, match="in both"):
        paper_table([a, _run_folder(tmp_path / "c", 0, e2e)])
    with pytest.raises(AgniNavError, match=r"seeds \[0, 1\]"):
        paper_table([a, _run_folder(tmp_path / "d", 1, upper)])
    with pytest.raises(AgniNavError, match="no results.jsonl"):
        paper_table([str(tmp_path)])
