"""The I2S commands: ``agninav train``, ``agninav evaluate perception`` and ``agninav export``."""

from __future__ import annotations

import argparse
from pathlib import Path

from agninav.cliargs import (
    CLI_ONLY,
    add_config_options,
    add_device,
    add_overwrite,
    add_quiet,
    add_rule,
    config_from_args,
    floats,
)
from agninav.output import check_output_path, claim_output_dir, job_options
from agninav.perception.config import INPUT_CANVASES


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``train``, ``evaluate``, ``export`` on the ``agninav`` command's sub-parsers."""
    p = sub.add_parser(
        "train",
        help="train the image2scan (I2S) perception network",
        description="Train I2S on a dataset's train split (validated on val), labels made on the fly for random "
        "H_max from the column-min rule; progressive depth-to-scan curriculum; a checkpoint (safetensors + "
        "YAML) every epoch; --resume continues exactly (docs/perception.md).",
    )
    add_config_options(
        p,
        "agninav.perception.train",
        "TrainArgs",
        {
            "data": {"required": True, "metavar": "DIR"},
            "out": {"required": True, "metavar": "RUN"},
            "preset": {"metavar": "NAME"},
            "config_file": {"flags": ("--config",), "metavar": "YAML"},
            "epochs": None,
            "batch_size": None,
            "seed": None,
            "curriculum": {"choices": ("progressive", "static", "scan-only")},  # train.CURRICULA
            "backbone_lr": {"metavar": "LR"},
            "head_lr": {"metavar": "LR"},
            "weight_decay": {"metavar": "W"},
            "heights": {"choices": ("auto", "pair", "fixed")},
            "fixed_h_max": {"metavar": "M"},
            "height_weight": {"metavar": "W"},
            "sweep_weight": {"metavar": "W"},
            "input_canvas": {"choices": INPUT_CANVASES},
            "limit_frames": None,
            "workers": None,
            "precision": {"choices": ("auto", "fp32", "bf16")},  # train.PRECISIONS
            "max_shard_mb": {"metavar": "MB"},
            "resume": None,
            "init_from": {"metavar": "MODEL"},
        },
    )
    add_rule(p, "--labels", "label rule (default colmin; centerrow: the label ablation; --labels: the old name)")
    add_device(p, "train")
    add_overwrite(p)
    add_quiet(p)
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

    init_from = str(default_model_path()) if args.init_from == "default" else args.init_from
    run = train(
        config_from_args(TrainArgs, args, labels=args.rule, init_from=init_from),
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
