"""Label-generation and scan-conversion speed on 640x480 frames, as ratios against baselines of the same run.

    .venv/bin/python benchmarks/bench_labels.py [--repeats 3] [--seconds 1.0]

Prints a markdown table (mean +- std over repeats, the rows interleaved within each repeat so that a
machine's drift moves them together) with each row's ratio to its baseline and the goal of issue 41:
``column_min`` against one ``np.min(axis=0)`` pass over the same depth array (float32 metres, uint16 mm),
and the breakpoint store and the scan conversion against ``column_min``. Everything runs on one core:
numba kernels are single-threaded and BLAS threads are pinned to 1 before numpy loads. Frames are the
built-in sample room seen from the DMR1, DMR4 and DMR5 cameras.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numba  # noqa: E402
import numpy as np  # noqa: E402

from agninav.config import load_robot  # noqa: E402
from agninav.data.format import depth_to_millimetres  # noqa: E402
from agninav.data.sample import render_sample_frame  # noqa: E402
from agninav.labels import LabelStore, _column_min_kernel, center_row, column_min  # noqa: E402
from agninav.reference import column_min_reference  # noqa: E402
from agninav.scan import labels_to_laser_scan, planner_scan  # noqa: E402


@numba.njit(cache=True, nogil=True)
def candidate_min(depth, ground, fy, cy, z_cam, h_max, r_min, r_max):  # pragma: no cover
    """Eq. 8 alone: the nearest non-ground depth in range whose height is in [0, H_max], per column (float32
    metres) -- no visibility, no counts, no attributed row. What column_min costs at least per pixel."""
    rows, cols = depth.shape
    z = np.full(cols, np.inf, np.float32)
    for v in range(rows):
        slope = np.float32((v - cy) / fy)
        lo = np.float32(z_cam - h_max)  # h >= 0 and h <= H_max as bounds on slope * d
        for u in range(cols):
            d = depth[v, u]
            sd = slope * d
            ok = (not ground[v, u]) & (d >= r_min) & (d <= r_max) & (sd >= lo) & (sd <= z_cam)
            z[u] = min(z[u], d) if ok else z[u]
    return z


def rate(fn: Callable[[int], object], seconds: float) -> float:
    """Calls per second of fn(i), run for about ``seconds`` after one warm-up call."""
    fn(0)
    n, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        fn(n)
        n += 1
    return n / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="repeats per measurement (default 3)")
    parser.add_argument("--seconds", type=float, default=1.0, help="seconds per repeat (default 1.0)")
    args = parser.parse_args()

    frames = [render_sample_frame(load_robot(name).camera, frame_id=name) for name in ("dmr1", "dmr4", "dmr5")]
    depth_mm = [depth_to_millimetres(f.depth) for f in frames]
    heights = np.random.default_rng(0).uniform(0.2, 0.9, 1024)  # H_max ~ U(0.20, 0.90) as in training
    stores = [LabelStore.from_frame(f.depth, f.ground_mask, f.camera) for f in frames]
    k = frames[0].camera.intrinsics

    def pick(i: int):
        return frames[i % 3], heights[i % 1024]

    def colmin_f32(i):
        f, h = pick(i)
        return column_min(f.depth, f.ground_mask, f.camera, h)

    def colmin_u16(i):
        f, h = pick(i)
        return column_min(depth_mm[i % 3], f.ground_mask, f.camera, h)

    def kernel_only(i):
        f, h = pick(i)
        m = f.camera.mount
        return _column_min_kernel(f.depth, np.float32(1.0), f.ground_mask, k.fy, k.cy, m.z_cam, h, 0.1, 5.0, False)

    def bound(i):
        f, h = pick(i)
        m = f.camera.mount
        return candidate_min(f.depth, f.ground_mask, k.fy, k.cy, np.float32(m.z_cam), np.float32(h), 0.1, 5.0)

    def reference(i):
        f, h = pick(i)
        return column_min_reference(f.depth, f.ground_mask, f.camera, h)

    def baseline(i):
        return center_row(frames[i % 3].depth, frames[i % 3].camera)

    def store_build(i):
        f = frames[i % 3]
        return LabelStore.from_frame(f.depth, f.ground_mask, f.camera)

    def store_query(i):
        return stores[i % 3].query(heights[i % 1024])

    labels = [column_min(f.depth, f.ground_mask, f.camera, 0.5) for f in frames]

    def to_scans(i):
        return planner_scan(labels_to_laser_scan(labels[i % 3], frames[i % 3].camera))

    def min_f32(i):
        return frames[i % 3].depth.min(axis=0)

    def min_u16(i):
        return depth_mm[i % 3].min(axis=0)

    f32, u16, store_ref = "np.min(axis=0), float32 m", "np.min(axis=0), uint16 mm", "column_min, float32 m (API)"
    # (name, call, unit, baseline row, goal ratio)
    rows = [
        (f32, min_f32, "passes/s", None, None),
        (u16, min_u16, "passes/s", None, None),
        ("column_min, float32 m (API)", colmin_f32, "frames/s", f32, 4.0),
        ("column_min, uint16 mm (API)", colmin_u16, "frames/s", u16, 4.0),
        ("column_min kernel alone, float32 m", kernel_only, "frames/s", f32, None),
        ("Eq. 8 minimum alone (no visibility, no counts), float32 m", bound, "frames/s", f32, None),
        ("per-column Python reference", reference, "frames/s", None, None),
        ("center_row (1 row)", baseline, "frames/s", store_ref, None),
        ("LabelStore.from_frame (build)", store_build, "frames/s", store_ref, 5.0),
        ("LabelStore.query (all 640 columns)", store_query, "queries/s", store_ref, 0.2),
        ("LaserScan + 64-bin planner scan", to_scans, "frames/s", store_ref, 0.1),
    ]
    results: dict[str, list[float]] = {name: [] for name, *_ in rows}
    for _ in range(args.repeats):
        for name, fn, *_ in rows:
            results[name].append(rate(fn, args.seconds * (3 if fn is reference else 1)))
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    print(f"640x480 frames, one core, {args.repeats} repeats x {args.seconds:.1f} s, commit {commit or 'unknown'}\n")
    print("| measurement | rate | per call | ratio to | ratio | goal |\n|---|---|---|---|---|---|")
    per_call = {name: 1e3 / statistics.mean(values) for name, values in results.items()}
    for name, _, unit, base, goal in rows:
        mean, std = statistics.mean(results[name]), statistics.pstdev(results[name])
        ratio = f"{per_call[name] / per_call[base]:.2f}x" if base else ""
        met = (
            ""
            if goal is None
            else f"<= {goal:g}x " + ("(met)" if per_call[name] / per_call[base] <= goal else "(not met)")
        )
        print(
            f"| {name} | {mean:,.0f} +- {std:,.0f} {unit} | {per_call[name]:.3f} ms | {base or ''} | {ratio} | {met} |"
        )
    ref = statistics.mean(results["per-column Python reference"])
    fast = statistics.mean(results["column_min, float32 m (API)"])
    print(f"\ncolumn_min speed-up over the reference: {fast / ref:,.0f}x")
    q = statistics.mean(results["LabelStore.query (all 640 columns)"])
    print(f"breakpoint-store column queries: {q * k.width:,.0f} columns/s")


if __name__ == "__main__":
    main()
