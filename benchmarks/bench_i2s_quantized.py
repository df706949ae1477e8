"""Quantized I2S on onnxruntime's CPU provider: int8 and fp16 exports against fp32 in the same run.

    .venv/bin/python benchmarks/bench_i2s_quantized.py [--model default] [--threads 1] [--calls 50]

Exports the model to fp32 and fp16 ONNX (``agninav export``), then quantizes the fp32 graph to int8 with
onnxruntime's tools in the two usual ways: static QDQ (weights per channel, activations calibrated on
network inputs of the built-in sample room seen from DMR1, DMR4 and DMR5 at eight H_max each, MatMul, Gemm
and Conv quantized) and dynamic (weights only, activations quantized at run time). Each model runs through
``I2SPredictor.predict`` on a 640x480 image (resize, network, LaserScan and planner scan), and prints a
markdown table: median latency, its ratio to fp32, and how far the outputs move from fp32's on held-out
inputs (the same frames at other heights): mean |z| difference over the columns both call obstacles, and
the share of columns whose obstacle decision (validity >= tau) flips.

The ratios depend on the CPU: int8 kernels gain most where the CPU has dot-product instructions (x86 VNNI,
ARM SDOT); fp16 on a CPU provider mostly measures conversions, and is there for users who run it on a GPU.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="default", help="I2S run folder (default: the built-in model)")
    parser.add_argument("--threads", type=int, default=1, help="onnxruntime intra-op threads (default 1)")
    parser.add_argument("--calls", type=int, default=50, help="timed calls per model (default 50)")
    args = parser.parse_args()

    from onnxruntime.quantization import (
        CalibrationDataReader,
        QuantFormat,
        QuantType,
        quantize_dynamic,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    from agninav.config import load_robot
    from agninav.data.sample import render_sample_frame
    from agninav.perception.predict import I2SPredictor, default_model_path, export_onnx, match_model_path

    model = default_model_path() if args.model == "default" else Path(args.model)
    work = Path(tempfile.mkdtemp())
    fp32 = export_onnx(model, work / "fp32.onnx")
    fp16 = export_onnx(model, work / "fp16.onnx", fp16=True)
    frames = [render_sample_frame(load_robot(name).camera, frame_id=name) for name in ("dmr1", "dmr4", "dmr5")]
    calibration_heights, held_out_heights = np.linspace(0.2, 0.9, 8), np.linspace(0.25, 0.85, 6)

    # Calibration inputs: the feeds fp32 gets on the sample frames, a multi-frame model's with keyframes of a
    # drive forward (odometry 0.3 m per frame), so that its motion inputs are calibrated too.
    reference = I2SPredictor.load(fp32, threads=args.threads)
    multi_frame = bool(reference.config.history)
    scan_feeds: list[dict[str, np.ndarray]] = []
    match_feeds: list[dict[str, np.ndarray]] = []
    run, match = reference._run, reference._match

    def recording_run(images, h_max, camera, history=None):
        feed = {"images": images, "h_max": h_max, "camera": camera}
        if history is not None:
            feed.update(zip(("history_features", "history_poses", "history_valid"), history, strict=True))
        if history is not None or not multi_frame:  # (a multi-frame graph needs every input fed)
            scan_feeds.append(feed)
        return run(images, h_max, camera, history)

    def recording_match(images):
        match_feeds.append({"images": images})
        return match(images)

    reference._run, reference._match = recording_run, recording_match
    for f in frames:
        for i, h in enumerate(calibration_heights):
            reference.predict(f.rgb, float(h), f.camera, odometry=(0.3 * i, 0.0, 0.0) if multi_frame else None)
        reference.reset_history()
    reference._run, reference._match = run, match

    class Feeds(CalibrationDataReader):
        def __init__(self, feeds: list[dict[str, np.ndarray]]) -> None:
            self.feeds = iter(feeds)

        def get_next(self) -> dict[str, np.ndarray] | None:
            return next(self.feeds, None)

    graphs = [(fp32, scan_feeds)] + ([(match_model_path(fp32), match_feeds)] if multi_frame else [])
    static, dynamic = work / "int8-static.onnx", work / "int8-dynamic.onnx"
    for source, feeds in graphs:
        prepared = source.with_name("prepared.onnx")
        quant_pre_process(str(source), str(prepared))
        suffix = ".match.onnx" if source.name.endswith(".match.onnx") else ".onnx"
        quantize_static(
            str(prepared),
            str(static.with_suffix(suffix)),
            Feeds(feeds),
            quant_format=QuantFormat.QDQ,
            per_channel=True,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            op_types_to_quantize=["MatMul", "Gemm", "Conv"],
        )
        quantize_dynamic(str(prepared), str(dynamic.with_suffix(suffix)), weight_type=QuantType.QInt8)
    for path in (static, dynamic):
        shutil.copy(fp32.with_suffix(".yaml"), path.with_suffix(".yaml"))

    def drive(predictor: I2SPredictor, f, h: float, step: int):
        """One prediction of a drive forward at 0.05 m per frame (a multi-frame model keeps keyframes)."""
        return predictor.predict(f.rgb, h, f.camera, odometry=(0.05 * step, 0.0, 0.0) if multi_frame else None)

    def latency_ms(predictor: I2SPredictor) -> float:
        predictor.reset_history()
        for step in range(5):
            drive(predictor, frames[0], 0.4, step)
        times = []
        for step in range(5, 5 + args.calls):
            start = time.perf_counter()
            drive(predictor, frames[0], 0.4, step)
            times.append(time.perf_counter() - start)
        return statistics.median(times) * 1e3

    # Held out: other heights, each frame the sixth of a drive (five keyframes behind it for a multi-frame model).
    held_out = [(f, float(h)) for f in frames for h in held_out_heights]

    def held_out_scans(predictor: I2SPredictor) -> list:
        scans = []
        for f, h in held_out:
            predictor.reset_history()
            for step in range(0, 5 * 6, 6):
                drive(predictor, f, h, step)
            scans.append(drive(predictor, f, h, 30))
        return scans

    expected = held_out_scans(reference)
    base_ms = latency_ms(reference)
    print(
        f"{model.name}, onnxruntime CPU, {args.threads} thread(s), {args.calls} calls, {len(held_out)} held-out inputs"
    )
    print()
    print("| model | median (ms) | ratio to fp32 | mean abs z difference (m) | obstacle decisions flipped |")
    print("|---|---|---|---|---|")
    print(f"| fp32 | {base_ms:.1f} | 1.00x | - | - |")
    for name, path in (("int8 static (QDQ)", static), ("int8 dynamic", dynamic), ("fp16", fp16)):
        predictor = I2SPredictor.load(path, threads=args.threads)
        ms = latency_ms(predictor)
        dz, flips, columns = [], 0, 0
        for ref, got in zip(expected, held_out_scans(predictor), strict=True):
            both = (ref.validity >= reference.tau) & (got.validity >= reference.tau)
            dz.extend(np.abs(got.z[both] - ref.z[both]))
            flips += int(((ref.validity >= reference.tau) != (got.validity >= reference.tau)).sum())
            columns += len(ref.z)
        print(f"| {name} | {ms:.1f} | {ms / base_ms:.2f}x | {np.mean(dz):.3f} | {100 * flips / columns:.1f} % |")


if __name__ == "__main__":
    main()
