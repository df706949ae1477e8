"""Closed-loop speed: control steps per second on one core, rendering, perception and planning included.

    .venv/bin/python benchmarks/bench_closed_loop.py [--trials 2] [--robots dmr1,dmr5]

Runs the first ``--trials`` benchmark routes of each robot in this process (one worker, one torch thread)
with ``agninav`` through PyTorch and through onnxruntime (the built-in I2S exported in the run), and with
``gt-depth-colmin`` as the baseline in the same run (the same loop without a network: rendering, the
column-min rule and the planner). Prints a markdown table of steps/s (wall clock over whole trials) and the
median per-stage latency; the issue's goal is >= 20 steps/s per core with the tiny model.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=2, help="routes per robot (default 2)")
    parser.add_argument("--robots", default="dmr1,dmr5", help="robots (default dmr1,dmr5)")
    parser.add_argument("--max-steps", type=int, default=300, help="steps per trial at most (default 300)")
    args = parser.parse_args()

    import torch

    torch.set_num_threads(1)
    from agninav.config import load_robot
    from agninav.evaluate.benchmark import BenchmarkConfig, WorkItem, run_item
    from agninav.evaluate.closed_loop import TrialConfig
    from agninav.evaluate.routes import trial_routes
    from agninav.perception.predict import default_model_path, export_onnx

    onnx = Path(tempfile.mkdtemp()) / "i2s.onnx"
    export_onnx(default_model_path(), onnx)
    variants = {
        "gt-depth-colmin (no network, baseline)": ("gt-depth-colmin", {}),
        "agninav, PyTorch": ("agninav", {}),
        "agninav, onnxruntime": ("agninav", {"agninav": str(onnx)}),
    }
    robots = args.robots.split(",")
    print("| variant | trials | steps | steps/s | render ms | perception ms | planner ms | collision ms |")
    print("|---|---|---|---|---|---|---|---|")
    for label, (method, models) in variants.items():
        config = BenchmarkConfig(out=tempfile.mkdtemp(), robots=tuple(robots), methods=(method,), models=models)
        config_trial = TrialConfig(max_steps=args.max_steps)
        steps, seconds, stages = 0, 0.0, {}
        items = [
            WorkItem(r, method, route)
            for r in robots
            for route in trial_routes(load_robot(r).embodiment, args.trials, 0, r)
        ]
        run_item(items[0], config, trial=TrialConfig(max_steps=5))  # load models and open GL outside the timing
        for item in items:
            started = time.perf_counter()
            result = run_item(item, config, trial=config_trial)
            seconds += time.perf_counter() - started
            steps += result.steps
            for stage, values in result.latency_ms.items():
                stages.setdefault(stage, []).extend(values)
        med = {s: float(np.median(v)) if v else float("nan") for s, v in stages.items()}
        print(
            f"| {label} | {len(items)} | {steps} | {steps / seconds:.1f} | {med['render']:.1f} | "
            f"{med['perception']:.1f} | {med['planner']:.1f} | {med['collision']:.2f} |"
        )


if __name__ == "__main__":
    main()
