"""The I2S commands: ``agninav train``, ``agninav evaluate perception`` and ``agninav export``."""

from __future__ import annotations

import argparse
from pathlib import Path

from agninav.cliargs import (
    CLI_ONLY,
    add_device,
    add_overwrite,
    add_quiet,
    add_rule,
    floats,
)
from agninav.output import check_output_path, claim_output_dir, job_options


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``train``, ``evaluate``, ``export`` on the ``agninav`` command's sub-parsers."""
    p = sub.add_parser(
        "train",
        help="train the image2scan (I2S) perception network",
        description="Train I2S on a dataset's train split (validated on val), labels made on the fly for random "
        "H_max from the column-min rule; progressive depth-to-scan curriculum; a checkpoint (safetensors + "
        "YAML) every epoch; --resume continues exactly (docs/perception.md).",
    )
    p.add_argument("--data", required=True, metavar="DIR", help="dataset folder (docs/dataset.md)")
    p.add_argument("--out", required=True, metavar="RUN", help="run folder")
    p.add_argument(
        "--preset",
        default="",
        help="network preset: tiny-geo (default: the CPU model; with --init-from, the initial model's "
        "configuration), tiny-geo-motion (multi-frame: motion stereo over earlier frames, needs drives from "
        "`synth --sequence-length`), tiny, small (the paper's DINOv2-S), tiny-depth and small-depth (the "
        "monocular depth baselines)",
    )
    p.add_argument("--config", metavar="YAML", help="an I2S config file instead of a preset")
    p.add_argument("--epochs", type=int, default=10, help="epochs (default 10)")
    p.add_argument("--batch-size", type=int, default=32, help="batch size per process (default 32)")
    p.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    p.add_argument(
        "--curriculum", default="progressive", choices=("progressive", "static", "scan-only"), help="loss schedule"
    )
    p.add_argument(
        "--heights",
        default="auto",
        choices=("auto", "pair", "fixed"),
        help="H_max per sample: auto (bin edges or pairs, by head), pair, fixed (single-height ablation)",
    )
    p.add_argument("--fixed-h-max", type=float, default=0.60, help="H_max of --heights fixed, m (default 0.60)")
    add_rule(p, "--labels", "label rule (default colmin; centerrow: the label ablation; --labels: the old name)")
    p.add_argument(
        "--height-weight",
        type=float,
        default=1.0,
        metavar="W",
        help="weight of the columns whose label depends on H_max (overhangs) in the scan losses (default 1: "
        "every column alike)",
    )
    p.add_argument(
        "--input-canvas",
        choices=("camera", "measured-rays"),
        default="",
        help="how pitched frames are levelled for the network: onto the camera's own intrinsics (camera: the "
        "built-in model) or a canvas whose rows hold most measured rays (measured-rays); default: the preset's "
        "or --init-from model's (docs/perception.md)",
    )
    p.add_argument("--limit-frames", type=int, default=0, help="use only the first N frames per split")
    p.add_argument("--workers", type=int, default=0, help="data-loading processes (default 0)")
    p.add_argument(
        "--sweep-weight",
        type=float,
        default=0.2,
        metavar="W",
        help="multi-frame models: weight of the plane sweep's depth loss (default 0.2; 0 = none)",
    )
    p.add_argument(
        "--precision",
        default="auto",
        choices=("auto", "fp32", "bf16"),
        help="fp32, or bf16 autocast (weights stay fp32); auto (default): bf16 on a CUDA GPU that supports it",
    )
    p.add_argument(
        "--max-shard-mb",
        type=float,
        default=0.0,
        metavar="MB",
        help="split model.safetensors into shards of at most MB megabytes (default 0: one file)",
    )
    add_device(p, "train")
    add_quiet(p)
    p.add_argument("--resume", action="store_true", help="continue the run in --out (the same options it began with)")
    add_overwrite(p)
    p.add_argument(
        "--init-from",
        metavar="MODEL",
        help="start from a trained model's weights and configuration (run folder, model directory or 'default' "
        "for the built-in model), with a fresh optimizer and schedule: e.g. to go on training on more data; with "
        "--preset or --config, grow it into that configuration (more height bins above its top one, motion stereo)",
    )
    p.set_defaults(func=_cmd_train)
    p = sub.add_parser(
        "evaluate",
        help="evaluate a model (perception)",
        description="`agninav evaluate perception --model RUN --data DIR`: scan MAE, p95, FN per hazard class, "
        "FP, the H_max conditioning diagnostic and latency on a held-out split, as a markdown table, plus a "
        "picture of the predicted boundary for several H_max.",
    )
    esub = p.add_subparsers(dest="evaluate_command", required=True, metavar="perception", help="what to evaluate")
    ep = esub.add_parser(
        "perception",
        help="I2S scan accuracy on a dataset split",
        description="Scan MAE and p95, FN per hazard class, FP, the H_max conditioning diagnostic and latency of a "
        "model on a dataset split (frames of any resolution: labels are grouped by azimuth into the scan columns), "
        "as a markdown table in OUT/perception.md, and OUT/sweep.png: the boundary for several H_max. "
        "docs/perception.md.",
    )
    ep.add_argument("--model", required=True, metavar="RUN|ONNX", help="run folder, model.safetensors or .onnx")
    ep.add_argument("--data", required=True, metavar="DIR", help="dataset folder")
    ep.add_argument("--split", default="test", choices=("train", "val", "test"), help="split (default test)")
    ep.add_argument(
        "--h-max",
        type=floats,
        default=(0.30, 0.45, 0.60, 0.75, 0.85),
        metavar="M,M,...",
        help="heights to evaluate, m (default 0.30,0.45,0.60,0.75,0.85)",
    )
    ep.add_argument(
        "--limit-frames", "--limit", dest="limit", type=int, default=0, help="evaluate only the first N frames"
    )
    add_rule(ep, None, "for a depth-baseline model: depth -> scan rule (depth-colmin or depth-centerrow)")
    ep.add_argument(
        "--motion",
        default="true",
        choices=("true", "none", "shuffled"),
        help="for a multi-frame model: the drives' own odometry (default), none (the single-frame answer), or "
        "shuffled (another drive's: the ablation that shows the gain comes from motion)",
    )
    ep.add_argument("--seed", type=int, default=0, help="seed of --motion shuffled (default 0)")
    ep.add_argument("--out", default="runs/perception-eval", metavar="DIR", help="where the table and picture go")
    add_overwrite(ep)
    add_device(ep, "run a PyTorch model (an .onnx one runs on onnxruntime's CPU provider)")
    add_quiet(ep)
    p.set_defaults(func=_cmd_evaluate)
    p = sub.add_parser(
        "export",
        help="export an I2S model to ONNX for onnxruntime",
        description="Write MODEL.onnx (inputs images, h_max, camera; outputs logit, z, x) and its config YAML; "
        "a multi-frame model also takes its history inputs and writes its matching-feature graph to "
        "MODEL.match.onnx. `I2SPredictor.load(MODEL.onnx)` runs it with onnxruntime.",
    )
    p.add_argument(
        "--model", required=True, metavar="RUN", help="run folder, model.safetensors, or default (the built-in model)"
    )
    p.add_argument("--format", default="onnx", choices=("onnx",), help="export format (onnx)")
    p.add_argument("--fp16", action="store_true", help="half-precision weights and image input")
    p.add_argument(
        "--out",
        metavar="FILE",
        help="output file (default RUN/model.onnx, or RUN/model-fp16.onnx with --fp16; for the built-in model "
        "MODEL-model.onnx in the working directory)",
    )
    add_overwrite(p, "replace an existing output file")
    p.set_defaults(func=_cmd_export)


def _cmd_train(args: argparse.Namespace) -> int:
    from agninav.perception.predict import default_model_path
    from agninav.perception.train import TrainArgs, train

    run = train(
        TrainArgs(
            data=args.data,
            out=args.out,
            preset=args.preset,
            config_file=args.config or "",
            epochs=args.epochs,
            batch_size=args.batch_size,
            seed=args.seed,
            curriculum=args.curriculum,
            heights=args.heights,
            fixed_h_max=args.fixed_h_max,
            labels=args.rule,
            height_weight=args.height_weight,
            input_canvas=args.input_canvas,
            limit_frames=args.limit_frames,
            workers=args.workers,
            resume=args.resume,
            overwrite=args.overwrite,
            init_from=str(default_model_path()) if args.init_from == "default" else args.init_from or "",
            device=args.device,
            precision=args.precision,
            max_shard_mb=args.max_shard_mb,
            sweep_weight=args.sweep_weight,
        ),
        progress=not args.quiet,
    )
    print(
        f"model: {run / 'model.safetensors'} (+ config.yaml); history: {run / 'history.yaml'}; "
        f"TensorBoard: tensorboard --logdir {run / 'tb'}"
    )
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from agninav.atomic import atomic_write_bytes
    from agninav.data.format import Dataset
    from agninav.perception.evaluate import evaluate, plot_sweep
    from agninav.perception.predict import I2SPredictor

    predictor = I2SPredictor.load(args.model, rule=args.rule, device=args.device)
    Dataset(args.data)  # a bad dataset is reported before --out is made
    out = Path(args.out)
    job = job_options(args, CLI_ONLY)
    claim_output_dir(
        out, "evaluate perception", job, overwrite=args.overwrite, inputs=[args.data, args.model], resumable=False
    )
    report = evaluate(
        predictor,
        args.data,
        split=args.split,
        heights=args.h_max,
        limit=args.limit,
        progress=not args.quiet,
        motion=args.motion,
        seed=args.seed,
    )
    name = Path(args.model).name + (f" ({args.rule})" if predictor.config.head == "depth" else "")
    table = report.table(name)
    print(table)
    atomic_write_bytes(out / "perception.md", (table + "\n").encode())
    plot_sweep(out / "sweep.png", predictor, args.data, split=args.split)
    print(f"\ntable and H_max sweep picture in {out}/")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from agninav.perception.predict import DEFAULT_MODEL, default_model_path, export_onnx

    name = "model-fp16.onnx" if args.fp16 else "model.onnx"
    if args.model == "default":  # the built-in model: written to the working directory, not into the package
        model, default_out = default_model_path(), Path(f"{DEFAULT_MODEL}-{name}")
    else:
        model, default_out = Path(args.model), Path(args.model) / name
    out = Path(args.out) if args.out else default_out
    check_output_path(out, overwrite=args.overwrite, inputs=[model])
    export_onnx(model, out, fp16=args.fp16)
    print(f"wrote {out} and {out.with_suffix('.yaml')}")
    return 0
