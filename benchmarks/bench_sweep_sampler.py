"""The multi-frame I2S's ONNX graph with the plane sweep sampling by gathers (as shipped) against grid_sample.

    .venv/bin/python benchmarks/bench_sweep_sampler.py [--threads 2] [--calls 40]

Both graphs are exported from the built-in model in this process and run alternately on the same inputs (two
earlier frames, usable motion), so the ratio holds on a busy machine; printed: the largest difference of their z
and the median time of each.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch
from torch.nn import functional as F

import agninav.perception.stereo as stereo
from agninav.perception.predict import default_model_path, export_onnx, match_model_path


def grid_sampled(features: torch.Tensor, u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """What :func:`agninav.perception.stereo.sample_bilinear` replaced."""
    h, w = features.shape[-2:]
    grid = torch.stack([u / (w - 1) * 2 - 1, v / (h - 1) * 2 - 1], -1)[:, :, None]
    return F.grid_sample(features, grid, align_corners=True, padding_mode="zeros")[..., 0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--calls", type=int, default=40)
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp())
    export_onnx(default_model_path(), work / "gather.onnx")
    shipped = stereo.sample_bilinear
    stereo.sample_bilinear = grid_sampled
    try:
        export_onnx(default_model_path(), work / "grid.onnx")
    finally:
        stereo.sample_bilinear = shipped
    options = ort.SessionOptions()
    options.intra_op_num_threads = args.threads
    sessions = {
        name: ort.InferenceSession(str(work / f"{name}.onnx"), options, providers=["CPUExecutionProvider"])
        for name in ("gather", "grid")
    }
    matcher = ort.InferenceSession(str(match_model_path(work / "gather.onnx")), options)
    image = np.random.default_rng(0).random((1, 3, 126, 168), dtype=np.float32)
    features = matcher.run(None, {"images": image})[0]
    feed = {
        "images": image,
        "h_max": np.array([[0.42]], np.float32),
        "camera": np.array([[100.0, 100.0, 83.5, 62.5, 0.42]], np.float32),
        "history_features": np.stack([features[0], features[0]])[None],
        "history_poses": np.array([[[-0.15, 0.0, 0.0], [-0.3, 0.02, 0.05]]], np.float32),
        "history_valid": np.ones((1, 2), np.float32),
    }
    z = {name: s.run(["z"], feed)[0] for name, s in sessions.items()}
    times: dict[str, list[float]] = {name: [] for name in sessions}
    for _ in range(args.calls):
        for name, session in sessions.items():
            start = time.perf_counter()
            session.run(["logit", "z", "x"], feed)
            times[name].append(1000 * (time.perf_counter() - start))
    print(f"max |z difference| {np.abs(z['gather'] - z['grid']).max():.2e} m ({args.threads} threads)")
    for name, values in times.items():
        print(f"{name}: median {np.median(values):.1f} ms")


if __name__ == "__main__":
    main()
