"""I2S speed: image in -> LaserScan out, median and p95 latency and peak memory, per preset and backend.

    .venv/bin/python benchmarks/bench_i2s.py [--model RUN | --presets tiny-geo,tiny-geo-motion] [--threads 2]

Each configuration runs in its own process (so peak resident memory is its own): the presets ``tiny-geo``,
``tiny-geo-motion`` (the multi-frame model, fed odometry of a robot driving 5 cm per call, so every call reads
two cached keyframes: compare it with the ``tiny-geo`` row above it), ``tiny-depth`` (depth-colmin: the depth
network then column-min), ``small-depth``,
``tiny`` and ``small`` with random weights (latency does not depend on the weights), or ``--model RUN``
for a trained one, with PyTorch and with onnxruntime (exported in the run). The input is a 640x480 RGB
image from the DMR1 camera, so the timing includes the resize to the network input, the network, and
the conversion to the LaserScan and the 64-bin planner scan. The baseline in the same run is the same
model through PyTorch eager mode.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path


def _child(model: str, backend: str, threads: int, calls: int) -> dict:
    import resource
    import time

    import numpy as np
    import torch

    torch.set_num_threads(threads)
    from agninav.config import load_robot
    from agninav.perception.checkpoint import save_model
    from agninav.perception.config import PRESETS, preset
    from agninav.perception.model import build_model
    from agninav.perception.predict import I2SPredictor, export_onnx

    work = Path(tempfile.mkdtemp())
    if model in PRESETS:
        torch.manual_seed(0)
        save_model(build_model(preset(model)).eval(), work / "run")
        model = str(work / "run")
    path = export_onnx(model, work / "i2s.onnx") if backend == "onnxruntime" else model
    predictor = I2SPredictor.load(path, threads=threads)
    camera = load_robot("dmr1").camera
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (camera.intrinsics.height, camera.intrinsics.width, 3), dtype=np.uint8)

    def odometry(i: int):  # a robot driving 0.5 m/s at 10 Hz: a keyframe every third call
        return (0.05 * i, 0.0, 0.0) if predictor.config.history else None

    for i in range(5):
        predictor.predict(image, 0.4, camera, odometry=odometry(i))
    times = []
    for i in range(5, 5 + calls):
        start = time.perf_counter()
        predictor.predict(image, 0.4, camera, odometry=odometry(i))
        times.append(1000 * (time.perf_counter() - start))
    return {
        "median_ms": float(np.median(times)),
        "p95_ms": float(np.percentile(times, 95)),
        "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "parameters_m": sum(p.numel() for p in build_model(predictor.config).parameters()) / 1e6,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", help="a trained run folder (default: the presets with random weights)")
    parser.add_argument("--presets", help="comma-separated presets to time (default: all of them)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--calls", type=int, default=100)
    parser.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(_child(args.child[0], args.child[1], args.threads, args.calls)))
        return
    presets = ["tiny-geo", "tiny-geo-motion", "tiny", "tiny-depth", "small", "small-depth"]
    models = [args.model] if args.model else args.presets.split(",") if args.presets else presets
    print(f"| model | backend | parameters (M) | median (ms) | p95 (ms) | peak memory (MB) |  ({args.threads} threads)")
    print("|---|---|---|---|---|---|")
    for model in models:
        for backend in ("pytorch", "onnxruntime"):
            out = subprocess.run(
                [
                    sys.executable,
                    __file__,
                    "--child",
                    model,
                    backend,
                    "--threads",
                    str(args.threads),
                    "--calls",
                    str(args.calls),
                ],
                capture_output=True,
                text=True,
                check=True,
            )
            r = json.loads(out.stdout.strip().splitlines()[-1])
            print(
                f"| {Path(model).name} | {backend} | {r['parameters_m']:.2f} | {r['median_ms']:.1f} | "
                f"{r['p95_ms']:.1f} | {r['peak_mb']:.0f} |"
            )


if __name__ == "__main__":
    main()
