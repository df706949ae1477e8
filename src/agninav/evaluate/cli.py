"""The closed-loop commands: ``agninav benchmark``, ``agninav compare``, ``agninav table`` and ``agninav diagnose``."""

from __future__ import annotations

import argparse
from pathlib import Path

from agninav.cliargs import add_config_options, add_overwrite, add_quiet, config_from_args, key_values
from agninav.errors import AgniNavError
from agninav.output import check_output_path


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``benchmark``, ``compare``, ``table``, ``diagnose`` on the ``agninav`` command's sub-parsers."""
    p = sub.add_parser(
        "benchmark",
        help="closed-loop trials of perception + planner for DMR1-DMR5 in held-out MuJoCo scenes",
        description="Every robot drives the same held-out routes with every method (docs/benchmark.md): "
        "success / collision / other with 95 % bootstrap intervals, perception errors on the frames of the "
        "trials, per-stage latency, a trajectory gallery per robot. Trials run in worker processes (or on "
        "Ray); results are appended per trial, --resume continues an interrupted run.",
    )
    add_config_options(
        p,
        "agninav.evaluate.benchmark",
        "BenchmarkConfig",
        {
            "robots": {"metavar": "NAME,..."},
            "methods": {
                "metavar": "NAME,...",
                "help": "comma-separated methods (default agninav,depth-colmin,depth-centerrow,gt-depth-colmin,"
                "lidar-2d,agninav-dwa; with --quick agninav,gt-depth-colmin,lidar-2d,agninav-dwa); ablations "
                "i2s-centerrow-labels, i2s-single-height, i2s-scan-only, i2s-static need --model; controls "
                "mismatch-hmax, mismatch-footprint; orbslam3-dwa (ORB-SLAM3 on a pre-built map + DWA) needs the "
                "GPL extra: pip install -e '.[orbslam]'",
            },
            "trials": None,
            "seed": None,
            "workers": None,
            "backend": {"choices": ("process", "ray")},
            "faults": None,
            "quick": None,
            "policy": {"metavar": "ZIP"},
            "runtime": {"choices": ("onnxruntime", "pytorch")},
            "resume": None,
            "out": {"default": "runs/benchmark", "metavar": "DIR"},
        },
    )
    p.add_argument("--model", action="append", metavar="METHOD=MODEL", help="perception model of a method")
    add_overwrite(p)
    add_quiet(p)
    p.set_defaults(func=_cmd_benchmark)
    p = sub.add_parser(
        "compare",
        help="two benchmark runs of one seed, trial by trial (what changed, and is it more than chance?)",
        description="Pair the trials of two `agninav benchmark` output folders by robot, route and method and "
        "print, per robot, both runs' success / collision / other, the successes and collisions gained and "
        "lost with an exact McNemar p-value, the outcome transitions, and every changed trial with what it "
        "ended at and the step at which its two paths part (docs/benchmark.md).",
    )
    p.add_argument("run_a", metavar="RUN_A", help="benchmark output folder (the reference)")
    p.add_argument("run_b", metavar="RUN_B", help="benchmark output folder to compare with it (may be RUN_A)")
    p.add_argument(
        "--pair",
        action="append",
        metavar="METHOD_A:METHOD_B",
        help="compare METHOD_A of RUN_A with METHOD_B of RUN_B (repeatable; default every common method)",
    )
    p.add_argument("--out", metavar="FILE", help="also write the markdown report to FILE")
    add_overwrite(p, "replace an existing output file")
    p.set_defaults(func=_cmd_compare)
    p = sub.add_parser(
        "table",
        help="the paper's Table V from benchmark runs: each method's S / C / O per robot beside the paper's",
        description="Collect the trials of one or more `agninav benchmark` output folders of one seed (each method "
        "from one of them) and print the paper's Table V layout: E2E, ORB-SLAM3 + planner, depth + centre row, "
        "depth + column-min, AgniNav and the upper bound, S / C / O per robot with the success rate's 95 % "
        "bootstrap interval, the paper's counts under each row (agninav.evaluate.paper).",
    )
    p.add_argument("runs", nargs="+", metavar="RUN", help="benchmark output folders of one seed")
    p.add_argument("--out", metavar="FILE", help="also write the markdown table to FILE")
    add_overwrite(p, "replace an existing output file")
    p.set_defaults(func=_cmd_table)
    p = sub.add_parser(
        "diagnose",
        help="why each failed trial of a benchmark run failed (one cause per trial, a table of causes)",
        description="Replay every failed trial of an `agninav benchmark` output folder with the planner's "
        "decisions recorded and name its cause: a route the body cannot drive at the shield's clearance, a "
        "collision with what the scan and its memory never showed there (or with what they showed), a robot "
        "held by the safety shield (backing up and driving back in, or with no back-up), a policy that stops "
        "or chatters, a local minimum, or a timeout while still making progress (agninav.evaluate.diagnose). "
        "Replays take as long as the failed trials did.",
    )
    p.add_argument("run", metavar="RUN", help="benchmark output folder")
    p.add_argument("--methods", metavar="M1,M2", help="only these methods (default every method of the run)")
    p.add_argument("--workers", type=int, default=1, help="parallel replays (default 1)")
    p.add_argument("--out", metavar="FILE", help="also write the markdown report to FILE")
    add_overwrite(p, "replace an existing output file")
    p.set_defaults(func=_cmd_diagnose)


def benchmark_config(args: argparse.Namespace):
    """The :class:`~agninav.evaluate.benchmark.BenchmarkConfig` of ``agninav benchmark``'s options."""
    from agninav.evaluate.benchmark import BenchmarkConfig
    from agninav.evaluate.methods import DEFAULT_METHODS, QUICK_METHODS

    models = key_values(args.model, "--model", "i2s-single-height=runs/i2s-single")
    methods = args.methods or (QUICK_METHODS if args.quick else DEFAULT_METHODS)
    return config_from_args(BenchmarkConfig, args, methods=tuple(methods), models=models)


def _cmd_benchmark(args: argparse.Namespace) -> int:
    from agninav.evaluate.benchmark import run_benchmark

    tables = run_benchmark(benchmark_config(args), progress=not args.quiet)
    print(tables.read_text())
    print(f"tables: {tables}; results: {tables.parent / 'results.jsonl'}; galleries: {tables.parent}/gallery_*.png")
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from agninav.atomic import atomic_write_bytes
    from agninav.evaluate.compare import compare_runs

    pairs = None
    if args.pair:
        pairs = []
        for item in args.pair:
            method_a, sep, method_b = item.partition(":")
            if not (sep and method_a and method_b):
                raise AgniNavError(f"--pair {item!r}: expected METHOD_A:METHOD_B, e.g. agninav:agninav-no-recovery")
            pairs.append((method_a, method_b))
    if args.out:
        check_output_path(args.out, overwrite=args.overwrite, inputs=[args.run_a, args.run_b])
    report = compare_runs(args.run_a, args.run_b, pairs)
    print(report)
    if args.out:
        atomic_write_bytes(Path(args.out), report.encode())
        print(f"report: {args.out}")
    return 0


def _cmd_table(args: argparse.Namespace) -> int:
    from agninav.atomic import atomic_write_bytes
    from agninav.evaluate.paper import paper_table

    if args.out:
        check_output_path(args.out, overwrite=args.overwrite, inputs=args.runs)
    table = paper_table(args.runs)
    print(table)
    if args.out:
        atomic_write_bytes(Path(args.out), table.encode())
        print(f"table: {args.out}")
    return 0


def _cmd_diagnose(args: argparse.Namespace) -> int:
    from agninav.atomic import atomic_write_bytes
    from agninav.evaluate.diagnose import diagnose_run, diagnosis_report

    if args.out:
        check_output_path(args.out, overwrite=args.overwrite, inputs=[args.run])
    methods = tuple(m for m in (args.methods or "").split(",") if m)
    report = diagnosis_report(diagnose_run(args.run, methods, workers=args.workers), args.run)
    print(report)
    if args.out:
        atomic_write_bytes(Path(args.out), report.encode())
        print(f"report: {args.out}")
    return 0
