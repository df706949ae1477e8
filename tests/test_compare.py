"""`agninav compare`: two benchmark runs paired trial by trial."""

from __future__ import annotations

import json

import pytest

from agninav.cli import main
from agninav.errors import ConfigError
from agninav.evaluate.compare import compare_runs, mcnemar_p, pair_trials


def _trial(robot: str, index: int, outcome: str, path: list, method: str = "agninav", **extra) -> dict:
    return {"robot": robot, "method": method, "index": index, "outcome": outcome, "path": path, **extra}


def _write_run(folder, results: list[dict], seed: int = 0):
    folder.mkdir()
    (folder / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in results))
    (folder / "config.json").write_text(json.dumps({"seed": seed}))
    return folder


STRAIGHT = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.2, 0.0, 0.0], [0.3, 0.0, 0.0]]
TURNED = [*STRAIGHT[:2], [0.19, 0.01, 0.1], [0.28, 0.03, 0.2]]


@pytest.fixture
def runs(tmp_path):
    """Run B frees 6 robots that were stuck in A, turns one success into a collision, keeps one trial."""
    a = [_trial("dmr1", i, "stuck", STRAIGHT, stopped_near=f"table_leg_{i}") for i in range(6)]
    a += [_trial("dmr2", 7, "success", STRAIGHT), _trial("dmr2", 8, "success", STRAIGHT)]
    b = [_trial("dmr1", i, "success", TURNED) for i in range(6)]
    b += [_trial("dmr2", 7, "collision", TURNED, collision_with="cable_42"), _trial("dmr2", 8, "success", STRAIGHT)]
    b += [_trial("dmr3", 1, "success", STRAIGHT)]  # no partner in A: left out
    return _write_run(tmp_path / "a", a), _write_run(tmp_path / "b", b)


def test_trials_pair_by_robot_and_route_and_changes_are_counted_both_ways(runs):
    report = compare_runs(*runs)
    per_robot = report.split("## Outcome transitions")[0].splitlines()
    rows = {line.split(" | ")[0].strip("| *"): line for line in per_robot if line.startswith("| ")}
    # dmr1: 0/0/6 -> 6/0/0, six successes gained, none lost: p = 2 / 2^6
    assert rows["dmr1"] == "| dmr1 | 6 | 0/0/6 | 6/0/0 | +6 / -0 | 0.03 | +0 / -0 | 1.00 | 6 |"
    assert rows["dmr2"] == "| dmr2 | 2 | 2/0/0 | 1/1/0 | +0 / -1 | 1.00 | +1 / -0 | 1.00 | 1 |"
    assert rows["all"].startswith("| **all** | 8 | 2/0/6 | 7/1/0 | +6 / -1 |")
    assert "| other | 6 | 0 | 0 |" in report and "| success | 1 | 1 | 0 |" in report  # the transition matrix
    assert "| dmr1 | 3 | stuck at table_leg | goal | 2 |" in report  # the paths part at step 2
    assert "| dmr2 | 7 | goal | hit cable | 2 |" in report
    assert "| dmr2 | 8 |" not in report.split("## Changed trials")[1]
    assert "1 of 8 paired trials drove the same path step for step." in report


def test_mcnemar_p_is_the_exact_two_sided_binomial_tail():
    assert mcnemar_p(0, 0) == 1.0
    assert mcnemar_p(6, 0) == pytest.approx(2 / 2**6)
    assert mcnemar_p(3, 3) == pytest.approx(1.0)
    assert mcnemar_p(1, 9) == pytest.approx(2 * (1 + 10) / 2**10)


def test_different_methods_pair_within_one_run(tmp_path):
    results = [_trial("dmr1", 0, "stuck", STRAIGHT), _trial("dmr1", 0, "success", TURNED, method="agninav-no-recovery")]
    run = _write_run(tmp_path / "r", results)
    pairs = pair_trials(results, results, "agninav", "agninav-no-recovery")
    assert len(pairs) == 1 and pairs[0].changed and pairs[0].diverged_at == 2
    assert "+1 / -0" in compare_runs(run, run, [("agninav", "agninav-no-recovery")])


def test_bad_runs_are_refused_naming_the_file_or_value(tmp_path, runs, capsys):
    a, _ = runs
    other_seed = _write_run(tmp_path / "s1", [_trial("dmr1", 0, "success", STRAIGHT)], seed=1)
    with pytest.raises(ConfigError, match="different seeds"):
        compare_runs(a, other_seed)
    with pytest.raises(ConfigError, match=r"nothing[/\\]results.jsonl: no such file"):
        compare_runs(a, tmp_path / "nothing")
    (tmp_path / "s1" / "config.json").write_text("{}")
    with pytest.raises(ConfigError, match=r"config.json: no integer field 'seed'"):
        compare_runs(a, other_seed)
    with pytest.raises(ConfigError, match="no trial of method 'lidar-2d'"):
        compare_runs(a, a, [("agninav", "lidar-2d")])
    assert main(["compare", str(a), str(a), "--pair", "agninav"]) == 2
    assert "expected METHOD_A:METHOD_B" in capsys.readouterr().err


def test_the_command_prints_and_writes_the_report(runs, tmp_path, capsys):
    out = tmp_path / "cmp.md"
    assert main(["compare", str(runs[0]), str(runs[1]), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert out.read_text() in printed and "## Changed trials" in out.read_text()
