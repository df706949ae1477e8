"""``agninav diagnose``: one cause per failed trial, from a replay that drives the recorded path."""

from __future__ import annotations

import numpy as np
import pytest

from agninav.evaluate.benchmark import BenchmarkConfig, run_benchmark
from agninav.evaluate.closed_loop import TrialConfig
from agninav.evaluate.diagnose import classify, diagnose_run, diagnosis_report
from agninav.planner.local import Decision

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def _steps(n: int, policy, sent, backing: float = 0.0) -> list[Decision]:
    window = (max(policy[0], 0.0), policy[1])
    return [Decision(policy, window, sent, backing, False) for _ in range(n)]


def _path(xs) -> np.ndarray:
    return np.stack([np.asarray(xs, float), np.zeros(len(xs)), np.zeros(len(xs))], 1)


def test_stops_are_told_apart_by_what_the_planner_did():
    still = _path(np.zeros(151))
    goal = (3.0, 0.0)
    assert classify(_steps(150, (0.3, 0.1), (0.0, 0.0)), still, goal) == "held"
    loop = _steps(75, (0.3, 0.1), (0.0, 0.0)) + _steps(75, (0.3, 0.1), (-0.1, 0.0), backing=0.1)
    assert classify(loop, still, goal) == "backup-loop"
    assert classify(_steps(150, (0.0, 0.1), (0.0, 0.1)), still, goal) == "policy"
    chatter = [Decision((0.3, w), (0.3, w), (0.3, w), 0.0, False) for w in [0.5, -0.5] * 75]
    assert classify(chatter, still, goal) == "policy"
    back_and_forth = _path(0.2 * (np.arange(151) % 2))  # 30 m driven, no nearer the goal, steadily
    assert classify(_steps(150, (0.3, 0.0), (0.3, 0.0)), back_and_forth, goal) == "minimum"
    creeping = _path(np.linspace(0.0, 1.0, 151))  # 1 m nearer in 15 s
    assert classify(_steps(150, (0.3, 0.0), (0.3, 0.0)), creeping, goal) == "slow"


def test_a_failed_trial_is_replayed_exactly_and_given_its_cause(tmp_path, monkeypatch):
    # Trials cut at 40 steps (4 s) time out: a failure to diagnose, cheaply.
    monkeypatch.setattr(BenchmarkConfig, "trial_config", lambda self: TrialConfig(max_steps=40))
    config = BenchmarkConfig(
        out=str(tmp_path / "run"), robots=("dmr1",), methods=("gt-depth-colmin",), trials=1, workers=1
    )
    run_benchmark(config, progress=False)
    (diagnosis,) = diagnose_run(config.out)
    assert diagnosis.replayed  # the replay drove the recorded path step for step
    assert (diagnosis.robot, diagnosis.outcome, diagnosis.cause) == ("dmr1", "timeout", "slow")
    report = diagnosis_report([diagnosis], config.out)
    assert "| timed out while making progress | 1 | 1 |" in report
    with pytest.raises(Exception, match="not in"):
        diagnose_run(config.out, methods=("agninav",))
