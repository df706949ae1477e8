"""The ``agninav`` command. Each sub-command parses its options and calls one library function."""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import re
import shlex
import shutil
import sys
from pathlib import Path
from typing import NoReturn

import numpy as np
import yaml

from agninav import __version__
from agninav.errors import AgniNavError
from agninav.output import check_output_path, claim_output_dir, job_options, output_dir

CLI_ONLY = ("func", "quiet", "verbose")
"""Parsed arguments that do not change what a command produces (left out of its job record)."""


def _cmd_robots(args: argparse.Namespace) -> int:
    from agninav.config import BUILTIN_ROBOTS, builtin_robot_path, load_robot

    if args.show:
        load_robot(args.show)  # validates before printing
        path = builtin_robot_path(args.show) if args.show in BUILTIN_ROBOTS else Path(args.show)
        print(path.read_text())
        return 0
    print("| robot | platform | H_max | L1 | L2 | W/2 | z_cam | x_cam | v_max | w_max | a_max | alpha_max | rectify |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name in BUILTIN_ROBOTS:
        r = load_robot(name)
        e, k, m = r.embodiment, r.kinematics, r.camera.mount
        print(
            f"| {name} | {r.platform} | {e.h_max} | {e.l1} | {e.l2} | {e.half_width} | {m.z_cam} | {m.x_cam} | "
            f"{k.v_max} | {k.w_max} | {k.a_max} | {k.alpha_max} | {'IMU' if r.rectify_with_imu else 'no'} |"
        )
    print(
        "\nLengths in m, speeds in m/s and rad/s, accelerations in m/s^2 and rad/s^2. "
        "`agninav robots --show dmr4` prints one profile as YAML."
    )
    return 0


def _cmd_labels(args: argparse.Namespace) -> int:
    from agninav.config import load_robot
    from agninav.data.format import Dataset
    from agninav.labeling import LabelJob, label_dataset
    from agninav.labels import LabelParams

    embodiment = None
    if args.robot:
        embodiment = load_robot(args.robot).embodiment
    h_max = args.h_max if args.h_max is not None else (embodiment.h_max if embodiment else None)
    if args.rule == "colmin" and h_max is None:
        raise AgniNavError("give --robot NAME or --h-max METRES for --rule colmin")
    if args.rule == "centerrow" and args.h_max is not None:
        raise AgniNavError("--h-max is a parameter of --rule colmin: the center-row baseline has no height")
    strategy = "colmin" if args.rule == "colmin" else "center-row"  # the label file's name for it
    dataset = Dataset(args.dataset)
    params = LabelParams(r_min=args.r_min, r_max=args.r_max, eta_d=args.eta_d, eta_o=args.eta_o)
    job = LabelJob(h_max=h_max, strategy=strategy, params=params, scan_height=args.scan_height, strict=args.strict)
    suffix = f"h{h_max:.2f}" if strategy == "colmin" else f"center_row{args.scan_height}"
    out = Path(args.out) if args.out else Path(args.dataset) / f"labels_{strategy}_{suffix}.npz"
    check_output_path(out, overwrite=args.overwrite, inputs=[args.dataset])
    plot_dir = None
    if args.plot:
        plot_dir = Path(args.plot_dir) if args.plot_dir else out.with_suffix("").with_name(out.stem + "_plots")
        check_output_path(plot_dir, folder=True, overwrite=args.overwrite, inputs=[args.dataset], inside_ok=True)
        shutil.rmtree(plot_dir, ignore_errors=True)  # only there with --overwrite: no old picture stays beside
    counts = label_dataset(dataset, job, out, plot_dir=plot_dir, embodiment=embodiment, progress=not args.quiet)
    total = max(1, counts["obstacle"] + counts["free"] + counts["unknown"])
    print(f"wrote {out} ({counts['frames']} frames)")
    for reason, n in counts["skipped"].items():
        print(f"skipped {n} frames: {reason} (--strict stops at the first)")
    print("| obstacle | free | unknown | frames without depth |\n|---|---|---|---|")
    print(
        f"| {counts['obstacle'] / total:.1%} | {counts['free'] / total:.1%} | {counts['unknown'] / total:.1%} | "
        f"{counts['empty_frames']} |"
    )
    if plot_dir:
        print(f"pictures in {plot_dir}/")
    return 0


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


LABEL_RULES = ("colmin", "centerrow")
"""The column rules, one spelling for every command (``--rule``): the paper's column-min, or the center-row
baseline of depthimage_to_laserscan."""


def _add_rule(parser: argparse.ArgumentParser, old_name: str | None, help_text: str) -> None:
    """The --rule option; ``old_name`` is the option's earlier name, still accepted (as is ``center-row``)."""

    def rule(text: str) -> str:
        text = "centerrow" if text == "center-row" else text
        if text not in LABEL_RULES:
            raise argparse.ArgumentTypeError(f"invalid choice: {text!r} (choose from {', '.join(LABEL_RULES)})")
        return text

    names = ("--rule",) if old_name is None else ("--rule", old_name)
    parser.add_argument(*names, dest="rule", type=rule, default="colmin", metavar="{colmin,centerrow}", help=help_text)


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value}: must be >= 0")
    return value


def _names(text: str) -> tuple[str, ...]:
    return tuple(v.strip() for v in text.split(",") if v.strip())


def _cmd_synth(args: argparse.Namespace) -> int:
    if args.synth_command == "stats":
        return _cmd_synth_stats(args)
    from agninav.sim.synth import SynthConfig, synthesize

    if not args.out:
        raise AgniNavError("give --out DIR (or use `agninav synth stats DIR`)")
    options = {
        k: getattr(args, k)
        for k in (
            "scenes",
            "frames_per_scene",
            "camera_heights",
            "seed",
            "width",
            "height",
            "hfov_deg",
            "pitch_deg",
            "pitch_std_deg",
            "roll_std_deg",
            "val_fraction",
            "test_fraction",
            "motion_blur",
            "shadow_size",
            "sequence_length",
            "sequence_dt_s",
            "odometry_noise",
        )
    }
    if args.layouts:
        options["layouts"] = args.layouts
    if args.workers:
        options["workers"] = args.workers
    counts = synthesize(
        SynthConfig(out=args.out, **options), resume=args.resume, overwrite=args.overwrite, progress=not args.quiet
    )
    print(f"{args.out}: {counts['frames']} frames ({counts['written']} written now, {counts['skipped']} already there)")
    return 0


def _cmd_synth_stats(args: argparse.Namespace) -> int:
    from agninav.data.format import Dataset, check_scene_splits
    from agninav.data.stats import dataset_stats
    from agninav.viz import contact_sheet

    dataset = Dataset(args.dataset)
    check_scene_splits(dataset)
    print(dataset_stats(dataset, progress=not args.quiet).table())
    sheet = Path(args.sheet) if args.sheet else Path(args.dataset) / "contact_sheet.png"
    by_height: dict[float, list[str]] = {}
    for fid in dataset.frame_ids:
        by_height.setdefault(round(dataset.info(fid).camera.mount.z_cam, 2), []).append(fid)
    rng = np.random.default_rng(args.seed)
    chosen = [
        str(f) for ids in by_height.values() for f in rng.choice(ids, min(args.per_height, len(ids)), replace=False)
    ]
    contact_sheet(sheet, [dataset.frame(f) for f in chosen], title=f"{dataset.root.name}: contact sheet")
    print(f"\ncontact sheet: {sheet}")
    return 0


def _cmd_import(args: argparse.Namespace) -> int:
    from agninav.data.importers import import_bag, import_folder, import_nyu

    common = {"scene_id": args.scene_id, "split": args.split, "progress": not args.quiet}
    job = job_options(args, CLI_ONLY)
    if args.source_kind in ("folder", "nyu"):
        from agninav.config import load_yaml
        from agninav.data.importers import RecordingCalibration

        _require_recording(args.source)
        if args.calibration is not None:  # a bad calibration is reported before --out is made
            load_yaml(RecordingCalibration, args.calibration)
        if args.source_kind == "folder":
            from agninav.data.importers import detect_layout

            detect_layout(Path(args.source))  # an unknown or mixed layout too
        with output_dir(args.out, "import", job, overwrite=args.overwrite, inputs=[args.source], resumable=False):
            if args.source_kind == "folder":
                report = import_folder(
                    args.source,
                    args.out,
                    args.calibration,
                    camera=args.camera,
                    up_axis=args.up_axis,
                    sync_tolerance_s=args.sync_tolerance,
                    pose_tolerance_s=args.pose_tolerance,
                    floor_tolerance_m=args.floor_tolerance,
                    preview_every=args.preview_every,
                    **common,
                )
            else:
                report = import_nyu(args.source, args.out, args.calibration, **common)
        print(report.summary())
        return 0
    from agninav.config import CameraMount, load_robot

    if args.robot:
        mount = load_robot(args.robot).camera.mount
    elif args.z_cam is not None:
        mount = CameraMount(z_cam=args.z_cam, x_cam=args.x_cam, pitch=args.pitch, roll=args.roll)
    else:
        raise AgniNavError("give --robot NAME|FILE or --z-cam METRES for the camera mounting")
    _require_recording(args.source)
    with output_dir(args.out, "import", job, overwrite=args.overwrite, inputs=[args.source], resumable=False):
        report = import_bag(
            args.source,
            args.out,
            rgb_topic=args.rgb_topic,
            depth_topic=args.depth_topic,
            info_topic=args.info_topic,
            imu_topic=args.imu_topic,
            mount=mount,
            sync_tolerance_s=args.sync_tolerance,
            **common,
        )
    print(report.summary())
    return 0


def _require_recording(source: str) -> None:
    if not Path(source).exists():
        raise AgniNavError(f"{source}: no such recording")


def _cmd_planner(args: argparse.Namespace) -> int:
    for option, given in (("--backup", args.backup), ("--seen-only", args.seen_only != "never")):
        if given and not args.shield:
            raise AgniNavError(f"{option} is a rule of the shield: give --shield too")
    if args.planner_command == "train":
        from agninav.planner.train import PolicyTrainArgs, train

        run_dir = train(
            PolicyTrainArgs(
                out=args.out,
                steps=args.steps,
                seed=args.seed,
                n_envs=args.n_envs,
                fov_deg=args.fov_deg,
                low_lying=args.low_lying,
                doorway_share=args.doorway_share,
                table_share=args.table_share,
                standard_first=args.standard_first,
                shield=args.shield,
                shield_backup=args.backup,
                shield_seen_only=args.seen_only,
                near_miss_m=args.near_miss,
                near_miss_reward=args.near_miss_reward,
                eval_every=args.eval_every,
                keep_every=args.keep_every,
                resume=args.resume,
                overwrite=args.overwrite,
                init_from=args.init_from or "",
            ),
            progress=not args.quiet,
        )
        print(f"policy: {run_dir / 'policy.zip'}; TensorBoard: tensorboard --logdir {run_dir / 'tb'}")
        return 0
    from agninav.atomic import atomic_write_bytes
    from agninav.evaluate.stats import bootstrap_interval
    from agninav.planner.env import EnvConfig
    from agninav.planner.evaluate import (
        OUTCOMES,
        dwa_actions,
        failed_episodes,
        fixed_episodes,
        plot_trajectories,
        run,
        sac_actions,
        write_episodes,
    )
    from agninav.planner.subgoal import SubgoalConfig

    config = EnvConfig(
        fov_deg=args.fov_deg,
        low_lying=args.low_lying,
        doorway_share=args.doorway_share,
        table_share=args.table_share,
        shield=args.shield,
        shield_backup=args.backup,
        shield_seen_only=args.seen_only,
    )
    if args.per_cell < 1:
        raise AgniNavError(f"--per-cell {args.per_cell}: give at least 1 episode per cell")
    episodes = fixed_episodes(args.per_cell, seed=args.seed)
    policies = []
    for given in args.policy or []:
        path = Path(given)
        path = path / "policy.zip" if path.is_dir() else path
        if not path.is_file():
            raise AgniNavError(f"{path}: no such policy file")
        policies.append(path)
    planners = {}
    if policies:
        from agninav.planner.dclp import load_sac, warn_on_fov_mismatch

        for path in policies:
            # One policy keeps the plain name; several are told apart (and their files named) by their paths.
            name = "DRL-DCLP" if len(policies) == 1 else f"DRL-DCLP {path.with_suffix('')}"
            model = load_sac(path)
            warn_on_fov_mismatch(model, args.fov_deg, path)
            planners[name] = sac_actions(model)
    if args.dwa or not planners:
        planners["DWA"] = dwa_actions(config)
    out = Path(args.out)
    job = job_options(args, CLI_ONLY)
    claim_output_dir(out, "planner evaluate", job, overwrite=args.overwrite, inputs=policies, resumable=False)
    subgoal = SubgoalConfig() if args.subgoal else None
    summary = [
        "| planner | episodes | success | collision | timeout | success, 95 % bootstrap interval |",
        "|---|---|---|---|---|---|",
    ]
    for name, planner in planners.items():
        result = run(planner, episodes, config, subgoal, progress="" if args.quiet else name)
        rates = " | ".join(f"{result.rate(o):.0%}" for o in OUTCOMES)
        lo, hi = bootstrap_interval([r.outcome == "success" for r in result.results])
        interval = "n/a" if np.isnan(lo) else f"{lo:.0%}-{hi:.0%}"
        summary.append(f"| {name} | {len(episodes)} | {rates} | {interval} |")
        table = result.table(name)
        world = (", low-lying obstacles" if args.low_lying else "") + (", safety shield" if args.shield else "")
        world += " with back-up" if args.backup else ""
        world += f", over seen floor ({args.seen_only})" if args.seen_only != "never" else ""
        world += f", doorways in {args.doorway_share:.0%} of episodes" if args.doorway_share else ""
        world += f", tables in {args.table_share:.0%} of episodes" if args.table_share else ""
        world += ", memory subgoals" if args.subgoal else ""
        print(f"{name} ({len(episodes)} episodes, FOV {args.fov_deg:g} deg{world}, seed {args.seed})\n\n{table}\n")
        stem = out / re.sub(r"[^\w.-]+", "_", name.lower())
        atomic_write_bytes(f"{stem}.md", (table + "\n").encode())
        write_episodes(f"{stem}_episodes.csv", result, episodes)
        plot_trajectories(f"{stem}_trajectories.png", result, episodes, config, title=name)
        failed = failed_episodes(result)
        if failed:
            plot_trajectories(f"{stem}_failures.png", result, episodes, config, failed, title=f"{name}: failures")
    if len(planners) > 1:
        print("\n".join(summary))
    atomic_write_bytes(out / "summary.md", ("\n".join(summary) + "\n").encode())
    print(f"tables, summary.md, episode lists (*_episodes.csv) and trajectories (first episodes, failures) in {out}/")
    return 0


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


def _cmd_sample(args: argparse.Namespace) -> int:
    from agninav.config import load_robot
    from agninav.demo import write_sample_dataset

    robots = tuple(r.strip() for r in args.robots.split(",") if r.strip())
    for robot in robots:
        load_robot(robot)  # a bad profile is reported before --out is made
    with output_dir(
        args.out, "sample", {"robots": robots, "seed": args.seed}, overwrite=args.overwrite, resumable=False
    ):
        dataset = write_sample_dataset(args.out, robots, seed=args.seed)
    print(f"wrote {len(dataset)} frames to {args.out}")
    return 0


def _key_values(specs: list[str] | None, option: str, example: str, convert=str) -> dict:
    """``KEY=VALUE`` options -> {KEY: convert(VALUE)}; a malformed one is a ConfigError naming the option."""
    from agninav.errors import ConfigError

    out = {}
    for spec in specs or []:
        key, sep, value = spec.partition("=")
        try:
            out[key] = convert(value)
        except ValueError:
            sep = ""
        if not (key and sep and value) or (convert is float and not math.isfinite(out[key])):
            raise ConfigError(f"{option} {spec!r}: expected KEY=VALUE, e.g. {example}")
    return out


def _cmd_robot_from_urdf(args: argparse.Namespace) -> int:
    from agninav.config import save_yaml
    from agninav.urdf import embodiment_from_urdf, profile_from_urdf

    joints = _key_values(args.joint, "--joint", "hip_fl=0.3", float)
    check_output_path(args.out, overwrite=args.overwrite, inputs=[args.urdf])
    result = embodiment_from_urdf(
        args.urdf, args.base_link, args.camera_link, margin_m=args.margin, joints=joints or None
    )
    name = args.name or Path(args.urdf).stem
    profile = profile_from_urdf(result, name, like=args.like, source=str(args.urdf))
    e, m = profile.embodiment, profile.camera.mount
    print(f"| field | value | how |\n|---|---|---|\n| floor | | {result.provenance['floor']} |")
    for label, value, key in (
        ("H_max", e.h_max, "h_max"),
        ("L1", e.l1, "l1"),
        ("L2", e.l2, "l2"),
        ("W/2", e.half_width, "half_width"),
        ("z_cam", m.z_cam, "z_cam"),
        ("x_cam", m.x_cam, "x_cam"),
        ("pitch (rad)", m.pitch, "pitch"),
    ):
        print(f"| {label} | {value:.3f} | {result.provenance[key]} |")
    save_yaml(profile, args.out)
    print(f"\nprofile: {args.out} (kinematic limits and intrinsics copied from {args.like}: set your robot's)")
    return 0


def _cmd_ros_bag(args: argparse.Namespace) -> int:
    from agninav.config import load_robot
    from agninav.perception.predict import I2SPredictor
    from agninav.ros.bag import process_bag

    report = process_bag(
        args.bag,
        args.out,
        robot=load_robot(args.robot),
        predictor=I2SPredictor.load(args.model),
        image_topic=args.image_topic,
        info_topic=args.info_topic or "",
        imu_topic=args.imu_topic or "",
        debug=not args.no_debug,
        progress=not args.quiet,
        overwrite=args.overwrite,
        distro=args.distro,
    )
    print(report.summary())
    print(f"bag: {args.out}/{report.storage_file} (for ROS 2 {args.distro}: `ros2 bag play {args.out}`)")
    return 0


def _cmd_ros_node(args: argparse.Namespace) -> int:
    from agninav.config import load_robot
    from agninav.errors import ConfigError
    from agninav.perception.predict import I2SPredictor
    from agninav.ros.node import DdsTransport, NodeParams, ScanNodeCore, load_params, rclpy_available, run_rclpy

    params = load_params(args.params) if args.params else NodeParams()
    core = ScanNodeCore(params, load_robot(args.robot), I2SPredictor.load(args.model))
    transport = args.transport
    if transport == "auto":
        transport = "rclpy" if rclpy_available() else "dds"
    if transport == "rclpy":
        if not rclpy_available():
            raise ConfigError("--transport rclpy: rclpy is not importable (source your ROS 2 installation)")
        run_rclpy(core, args.duration)
        print(core.summary())
        return 0
    banner = f"scan node on CycloneDDS (domain {args.domain_id}): {params.image_topic} -> {params.scan_topic}"
    DdsTransport(core, domain_id=args.domain_id).spin(args.duration, banner=banner)  # Ctrl-C, SIGTERM end it
    print(core.summary())
    return 0


def _benchmark_config(args: argparse.Namespace):
    """The :class:`~agninav.evaluate.benchmark.BenchmarkConfig` of ``agninav benchmark``'s options."""
    from agninav.evaluate.benchmark import DEFAULT_METHODS, QUICK_METHODS, BenchmarkConfig

    models = _key_values(args.model, "--model", "i2s-single-height=runs/i2s-single")
    methods = args.methods.split(",") if args.methods else QUICK_METHODS if args.quick else DEFAULT_METHODS
    return BenchmarkConfig(
        out=args.out,
        robots=tuple(args.robots.split(",")),
        methods=tuple(methods),
        trials=args.trials,
        seed=args.seed,
        workers=args.workers,
        backend=args.backend,
        faults=args.faults,
        quick=args.quick,
        models=models,
        policy=args.policy or "",
        runtime=args.runtime,
        resume=args.resume,
        overwrite=args.overwrite,
    )


def _cmd_benchmark(args: argparse.Namespace) -> int:
    from agninav.evaluate.benchmark import run_benchmark

    tables = run_benchmark(_benchmark_config(args), progress=not args.quiet)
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


def _cmd_demo(args: argparse.Namespace) -> int:
    from agninav.demo import run_demo

    lines = run_demo(args.out, seed=args.seed, closed_loop_steps=args.steps, overwrite=args.overwrite)
    print("\n".join(lines))
    print(f"\noutputs in {args.out}/ (dataset/, pictures/, labels_h0.42.npz, synth/, closed_loop/)")
    return 0


def _add_device(parser: argparse.ArgumentParser, what: str) -> None:
    """The --device option of a command that runs a PyTorch model."""
    parser.add_argument(
        "--device",
        default="auto",
        metavar="DEVICE",
        help=f"where to {what}: auto (a CUDA GPU when there is one, else the CPU), cpu, cuda or cuda:N (default auto)",
    )


def _add_quiet(parser: argparse.ArgumentParser) -> None:
    """The -q flag of a command that shows a progress bar."""
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


def _add_overwrite(parser: argparse.ArgumentParser, what: str = "replace what an existing --out holds") -> None:
    """The --overwrite flag of a command that writes an output (docs/cli.md)."""
    parser.add_argument(
        "--overwrite", action="store_true", help=f"{what}; without it an existing output is refused (docs/cli.md)"
    )


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line (with where to read more), exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class _CommandParser(_Parser):
    """The parser of a sub-command: it takes ``-v`` too, so that it may come after the sub-command's name."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        # SUPPRESS: without -v here the top-level parser's value stands.
        self.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS, help="log debug messages")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``agninav`` and all its sub-commands."""
    from agninav.labels import LabelParams

    parser = _Parser(
        prog="agninav",
        description="AgniNav: monocular local navigation across robot bodies, configured by "
        "c_e = (H_max, L1, L2, W/2). Units: metres, radians, seconds.",
    )
    parser.add_argument("--version", action="version", version=f"agninav {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_CommandParser)

    p = sub.add_parser(
        "robots",
        help="list the built-in robot profiles (DMR1-DMR5)",
        description="List the built-in robot profiles as a markdown table, or print one.",
    )
    p.add_argument("--show", metavar="NAME|FILE", help="print one profile (built-in name or YAML file) as YAML")
    p.set_defaults(func=_cmd_robots)

    p = sub.add_parser("robot", help="make a robot profile (from-urdf)", description="Robot profile tools.")
    robot_sub = p.add_subparsers(dest="robot_command", required=True, metavar="from-urdf", help="what to do")
    pu = robot_sub.add_parser(
        "from-urdf",
        help="compute c_e and the camera mounting from a URDF's collision geometry",
        description="H_max, L1, L2, W/2 from the collision primitives and meshes of every link in the base link's "
        "frame (default joint configuration, floor at the lowest collision point), the camera's z_cam, x_cam, "
        "pitch and roll from the camera link; prints how each number was obtained and writes a profile "
        "(kinematic limits and intrinsics copied from --like). docs/robots.md.",
    )
    pu.add_argument("urdf", help="the robot's URDF file")
    pu.add_argument("--base-link", default="base_link", help="the base frame (default base_link)")
    pu.add_argument("--camera-link", default="camera_link", help="the camera frame (default camera_link)")
    pu.add_argument("--margin", type=float, default=0.0, help="safety margin added to H_max, L1, L2, W/2, m")
    pu.add_argument("--joint", action="append", metavar="NAME=VALUE", help="a joint position other than 0")
    pu.add_argument("--name", help="profile name (default: the URDF's file name)")
    pu.add_argument("--like", default="dmr1", help="profile to copy limits and intrinsics from (default dmr1)")
    pu.add_argument("--out", required=True, metavar="PROFILE.yaml", help="the profile to write")
    _add_overwrite(pu, "replace an existing output file")
    pu.set_defaults(func=_cmd_robot_from_urdf)

    p = sub.add_parser(
        "labels",
        help="make pseudo-scan labels for every frame of a dataset",
        description="Make height-conditioned pseudo-scan labels (column-min, paper IV-B) or the center-row "
        "baseline for every frame of an AgniNav dataset, written to one .npz label file. "
        "States: 1 obstacle, 0 confirmed free, -1 unknown.",
    )
    p.add_argument("dataset", help="dataset folder (docs/dataset.md)")
    who = p.add_mutually_exclusive_group()
    who.add_argument("--robot", metavar="NAME|FILE", help="take H_max (and the footprint for pictures) from a profile")
    who.add_argument("--h-max", type=float, metavar="M", help="collision-relevant height H_max, metres, in (0, 3]")
    _add_rule(
        p,
        "--strategy",
        "colmin: nearest obstacle in [0, H_max] over the whole column (default); "
        "centerrow: rows around c_y only, like depthimage_to_laserscan (--strategy center-row: the old spelling)",
    )
    p.add_argument("--scan-height", type=int, default=1, metavar="ROWS", help="rows of the center-row band (default 1)")
    for option, metavar, what in (
        ("r_min", "M", "nearest valid depth, m"),
        ("r_max", "M", "farthest valid depth, m"),
        ("eta_d", "FRAC", "min valid-depth fraction of a free column"),
        ("eta_o", "FRAC", "max fraction of invalid non-ground pixels of a free column"),
    ):
        default = getattr(LabelParams, option)
        p.add_argument(
            f"--{option.replace('_', '-')}",
            type=float,
            default=default,
            metavar=metavar,
            help=f"{what} (default {default})",
        )
    p.add_argument("--out", metavar="FILE.npz", help="label file (default: inside the dataset folder)")
    _add_overwrite(p, "replace an existing label file and its pictures")
    p.add_argument("--plot", action="store_true", help="also write one PNG per frame (scan over image, top-down)")
    p.add_argument("--plot-dir", metavar="DIR", help="where the PNGs go (default: beside the label file)")
    p.add_argument("--strict", action="store_true", help="fail on a frame without any valid depth")
    _add_quiet(p)
    p.set_defaults(func=_cmd_labels)

    p = sub.add_parser(
        "sample",
        help="write the built-in sample dataset",
        description="Write the built-in sample room (exact ray casting), one frame per robot camera.",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="dataset folder to create")
    _add_overwrite(p)
    p.add_argument("--robots", default="dmr1,dmr2,dmr3,dmr4,dmr5", help="comma-separated profiles (default: all five)")
    p.add_argument("--seed", type=int, default=0, help="image-noise seed (default 0)")
    p.set_defaults(func=_cmd_sample)

    p = sub.add_parser(
        "synth",
        help="generate a synthetic RGB-D dataset from procedural scenes (MuJoCo), or `synth stats DIR`",
        description="Render procedural indoor scenes (rooms, corridors, offices, labs, junctions) with MuJoCo "
        "into an AgniNav dataset: RGB, depth, ground mask, segmentation, calibration, scene descriptions, split "
        "by scene. Uses worker processes, shows progress, and resumes an interrupted run. "
        "`agninav synth stats DIR` prints the dataset table and writes a contact sheet.",
    )
    p.add_argument("--out", metavar="DIR", help="dataset folder to create (or --resume)")
    p.add_argument(
        "--resume", action="store_true", help="finish an interrupted run in --out (the same options it began with)"
    )
    _add_overwrite(p)
    p.add_argument("--scenes", type=int, default=20, help="number of scenes (default 20)")
    p.add_argument("--frames-per-scene", type=int, default=10, help="frames per scene (default 10)")
    p.add_argument(
        "--camera-heights",
        type=_floats,
        default=(0.42, 0.60, 0.90),
        metavar="M,M,...",
        help="camera heights above the floor, m (default 0.42,0.60,0.90)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the whole dataset (default 0)")
    p.add_argument("--width", type=int, default=224, help="image width, px (default 224)")
    p.add_argument("--height", type=int, default=224, help="image height, px (default 224)")
    p.add_argument("--hfov-deg", type=float, default=80.0, help="horizontal field of view, degrees (default 80)")
    p.add_argument(
        "--pitch-deg", type=float, default=0.0, help="camera mounting pitch, degrees, positive down (default 0)"
    )
    p.add_argument(
        "--pitch-std-deg",
        type=float,
        default=0.0,
        help="random camera pitch std about --pitch-deg, degrees (default 0)",
    )
    p.add_argument("--roll-std-deg", type=float, default=0.0, help="random camera roll std, degrees (default 0)")
    p.add_argument("--layouts", type=_names, metavar="NAME,...", help="layouts to draw from (default: all)")
    p.add_argument("--val-fraction", type=float, default=0.1, help="share of scenes in val (default 0.1)")
    p.add_argument("--test-fraction", type=float, default=0.1, help="share of scenes in test (default 0.1)")
    p.add_argument("--workers", type=int, help="worker processes (default: all cores)")
    p.add_argument("--motion-blur", action="store_true", help="allow random horizontal motion blur")
    p.add_argument("--shadow-size", type=int, default=1024, help="shadow map size (default 1024)")
    p.add_argument(
        "--sequence-length",
        type=int,
        default=1,
        metavar="T",
        help="frames per drive: 1 = independent views (default); T > 1 = runs of T frames along a robot's path, "
        "with poses and odometry, for the multi-frame model (--frames-per-scene must be a multiple of T)",
    )
    p.add_argument(
        "--sequence-dt-s", type=float, default=0.2, metavar="S", help="seconds between a drive's frames (default 0.2)"
    )
    p.add_argument(
        "--odometry-noise",
        type=float,
        default=0.03,
        metavar="F",
        help="relative std of the odometry's speed and yaw-rate readings (default 0.03)",
    )
    _add_quiet(p)
    synth_sub = p.add_subparsers(
        dest="synth_command", metavar="stats", help="`synth stats DIR`: dataset table and contact sheet"
    )
    ps = synth_sub.add_parser(
        "stats",
        help="dataset table and contact sheet",
        description="Print frames per camera height and the share of columns whose label "
        "changes with H_max per hazard class; write a contact sheet PNG.",
    )
    ps.add_argument("dataset", help="dataset folder")
    ps.add_argument("--sheet", metavar="PNG", help="contact sheet path (default DATASET/contact_sheet.png)")
    ps.add_argument("--per-height", type=int, default=2, help="frames per camera height on the sheet (default 2)")
    ps.add_argument("--seed", type=int, default=0, help="seed of the frame choice (default 0)")
    _add_quiet(ps)
    p.set_defaults(func=_cmd_synth)

    p = sub.add_parser(
        "import",
        help="import a real RGB-D recording (image folder or rosbag2/MCAP) into a dataset",
        description="Turn a real recording into an AgniNav dataset: colour and depth paired by timestamp, "
        "undistorted, with a traversability mask from a floor-plane fit constrained by the camera height and "
        "attitude. Depth must be registered to the colour camera. Skipped frames are reported with the reason.",
    )
    kinds = p.add_subparsers(dest="source_kind", required=True, metavar="folder|nyu|bag", help="the kind of recording")
    pf = kinds.add_parser(
        "folder",
        help="a recording folder: TUM RGB-D (with or without groundtruth.txt), plain pairs, 7-Scenes, ScanNet "
        "export, NYU Depth V2 raw",
        description="Import a recording folder; its layout is detected. Where the folder has intrinsics (ScanNet, "
        "NYU raw) and a height source (poses: TUM groundtruth.txt, ScanNet pose/; NYU: the floor) no calibration "
        "is needed; plain pairs, 7-Scenes and TUM without groundtruth need --calibration (docs/import.md).",
    )
    pf.add_argument("source", help="recording folder")
    pf.add_argument(
        "--calibration",
        metavar="YAML",
        help="calibration file (docs/import.md); required where the folder lacks intrinsics or a height source",
    )
    pf.add_argument(
        "--camera",
        choices=("fr1", "fr2", "fr3"),
        help="TUM RGB-D: the Kinect's published colour intrinsics (instead of --calibration)",
    )
    pf.add_argument(
        "--up-axis",
        default="+z",
        choices=("+x", "-x", "+y", "-y", "+z", "-z"),
        help="up axis of the poses' world frame (default +z: TUM, ScanNet)",
    )
    pf.add_argument(
        "--pose-tolerance",
        type=float,
        default=0.02,
        metavar="S",
        help="largest colour-pose time difference, s (TUM groundtruth; default 0.02)",
    )
    pf.add_argument(
        "--floor-tolerance",
        type=float,
        default=0.05,
        metavar="M",
        help="floor fits farther than this from the recording's floor level are outliers, m (default 0.05)",
    )
    pf.add_argument(
        "--preview-every",
        type=_non_negative_int,
        default=50,
        metavar="N",
        help="a preview PNG (mask, labels) of every N-th frame in OUT/previews/ (default 50; 0 = none)",
    )
    pn = kinds.add_parser(
        "nyu",
        help="NYU Depth V2's labelled set (nyu_depth_v2_labeled.mat)",
        description="Import NYU Depth V2's labelled set (one MATLAB v7.3 file, read with h5py): colour, the raw "
        "depth (rawDepths; else the in-painted depths), each frame's scene; the calibration YAML gives NYU's "
        "intrinsics and the camera's height and attitude (docs/import.md).",
    )
    pn.add_argument("source", help="the .mat file")
    pn.add_argument("--calibration", required=True, metavar="YAML", help="calibration file (docs/import.md)")
    pb = kinds.add_parser(
        "bag",
        help="a rosbag2 (MCAP or sqlite3) with Image/CompressedImage, CameraInfo, Imu",
        description="Import a rosbag2 bag; the camera mounting comes from --robot or --z-cam.",
    )
    pb.add_argument("source", help="bag folder (or .mcap file)")
    pb.add_argument("--rgb-topic", required=True, help="colour Image or CompressedImage topic")
    pb.add_argument(
        "--depth-topic", required=True, help="depth Image topic (16UC1 mm or 32FC1 m), registered to colour"
    )
    pb.add_argument("--info-topic", required=True, help="CameraInfo topic of the colour camera")
    pb.add_argument("--imu-topic", help="optional Imu topic: per-frame pitch and roll")
    pb.add_argument("--robot", metavar="NAME|FILE", help="take the camera mounting from a robot profile")
    pb.add_argument("--z-cam", type=float, metavar="M", help="camera height above the floor, m")
    pb.add_argument("--x-cam", type=float, default=0.0, metavar="M", help="camera forward offset, m (default 0)")
    pb.add_argument("--pitch", type=float, default=0.0, metavar="RAD", help="nominal camera pitch, rad (default 0)")
    pb.add_argument("--roll", type=float, default=0.0, metavar="RAD", help="nominal camera roll, rad (default 0)")
    for q in (pf, pn, pb):
        q.add_argument("--out", required=True, metavar="DIR", help="dataset folder to write")
        _add_overwrite(q)
        q.add_argument("--scene-id", default="", help="scene id of every frame (default: the recording's name)")
        q.add_argument("--split", default="train", choices=("train", "val", "test"), help="split (default train)")
        _add_quiet(q)
    for q in (pf, pb):  # NYU's labelled frames are paired already
        q.add_argument(
            "--sync-tolerance",
            type=float,
            default=0.02,
            metavar="S",
            help="largest colour-depth time difference, s (default 0.02)",
        )
    p.set_defaults(func=_cmd_import)

    p = sub.add_parser(
        "planner",
        help="train or evaluate the DRL-DCLP planner (and the DWA baseline)",
        description="DRL-DCLP: one SAC policy for every rectangular footprint and kinematic limit set, trained "
        "in a fast batched 2D world with a curriculum (docs/planner.md).",
    )
    psub = p.add_subparsers(dest="planner_command", required=True, metavar="train|evaluate", help="what to do")
    pt = psub.add_parser(
        "train",
        help="train (or --resume) a policy into a run folder",
        description="Train with SAC; progress bar, TensorBoard logs under RUN/tb, checkpoint RUN/policy.zip at "
        "every evaluation, --resume continues.",
    )
    pt.add_argument("--out", required=True, metavar="RUN", help="run folder")
    pt.add_argument("--steps", type=int, default=300_000, help="total environment steps (default 300000)")
    pt.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    pt.add_argument("--n-envs", type=int, default=8, help="parallel environments (default 8)")
    pt.add_argument(
        "--fov-deg",
        type=float,
        default=80.0,
        help="scan field of view, degrees, 10-360 (default 80; the built-in policies: 80, 90, 360)",
    )
    pt.add_argument("--eval-every", type=int, default=20_000, help="steps between evaluations (default 20000)")
    pt.add_argument(
        "--keep-every",
        type=int,
        default=0,
        metavar="N",
        help="also keep the checkpoint every N steps as RUN/checkpoints/policy_<steps>.zip, to choose among on a "
        "validation set (evaluate --policy RUN/checkpoints/*.zip --seed S; default 0: only the latest)",
    )
    pt.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out: the same options it began with, but --steps may be raised",
    )
    _add_overwrite(pt)
    _add_quiet(pt)
    pt.add_argument(
        "--standard-first",
        action="store_true",
        help="with --low-lying / --doorway-share / --table-share: train through the curriculum in the standard "
        "worlds first, then, once its last stage passes, in the world with those obstacles (one more stage)",
    )
    pt.add_argument(
        "--near-miss",
        type=float,
        default=0.0,
        metavar="M",
        help="margin around the footprint, m: a step ending with an obstacle inside it costs --near-miss-reward "
        "(the true geometry, seen or not; default 0: the paper's reward only)",
    )
    pt.add_argument(
        "--near-miss-reward", type=float, default=-0.2, metavar="R", help="reward of a near-miss step (default -0.2)"
    )
    pt.add_argument(
        "--init-from",
        metavar="ZIP",
        help="start from another policy (e.g. one trained with another --fov-deg); fresh buffer and curriculum",
    )
    pe = psub.add_parser(
        "evaluate",
        help="success / collision / timeout on a fixed, seeded test set",
        description="Evaluate a policy (and/or DWA) on the same seeded episodes: tables per size group, v_max "
        "band and world difficulty, and trajectory pictures.",
    )
    pe.add_argument(
        "--policy",
        nargs="+",
        metavar="RUN|ZIP",
        help="run folder or policy.zip; several (e.g. RUN/checkpoints/*.zip) are compared on the same episodes in "
        "summary.md, to choose a checkpoint on a validation --seed other than the test sets' (default: DWA only)",
    )
    pe.add_argument("--dwa", action="store_true", help="also evaluate the DWA baseline")
    pe.add_argument("--fov-deg", type=float, default=80.0, help="scan field of view the policy was trained with")
    pe.add_argument("--per-cell", type=int, default=10, help="episodes per (size group, difficulty) (default 10)")
    pe.add_argument("--seed", type=int, default=12345, help="test-set seed (default 12345)")
    pe.add_argument(
        "--out",
        default="runs/planner-eval",
        metavar="DIR",
        help="where tables and pictures go (default runs/planner-eval)",
    )
    _add_overwrite(pe)
    _add_quiet(pe)
    pe.add_argument(
        "--subgoal",
        action="store_true",
        help="the stall recoveries of the deployed planner: a stalled or held robot is given subgoals over its "
        "scan memory where the straight line to the goal is blocked, and first turned in place toward them "
        "(agninav.planner.subgoal; on in deployment and the benchmark, off in this 2D evaluation by default)",
    )
    for world_options in (pt, pe):
        world_options.add_argument(
            "--low-lying",
            action="store_true",
            help="worlds also hold cables and low boxes that the scan loses nearer ahead than a blind range drawn "
            "per episode (0.3-1.5 m; a forward camera does not see the floor just ahead)",
        )
        world_options.add_argument(
            "--doorway-share",
            type=float,
            default=0.0,
            metavar="P",
            help="share of episodes whose world also gets a wall across the start-goal line with one opening "
            "15-40 cm wider than the robot (default 0)",
        )
        world_options.add_argument(
            "--table-share",
            type=float,
            default=0.0,
            metavar="P",
            help="share of episodes whose world also gets a table's four legs on the start-goal line, 20 cm "
            "narrower to 60 cm wider apart than the robot: posts to pass between or drive around (default 0)",
        )
        world_options.add_argument(
            "--shield",
            action="store_true",
            help="commands pass the safety shield: one that could not stop short of the scan or the scan memory "
            "is replaced by the nearest one that can (docs/planner.md; deployed with --backup, and behind a "
            "camera --seen-only too)",
        )
        world_options.add_argument(
            "--backup",
            action="store_true",
            help="with --shield: a robot held where only a stop is safe backs up 15 cm, slowly, through what the "
            "scan memory shows free (deployed; without --seen-only behind a camera, the benchmark's "
            "agninav-blind-backup)",
        )
        world_options.add_argument(
            "--seen-only",
            nargs="?",
            const="recovering",
            default="never",
            choices=("never", "recovering", "always"),  # agninav.planner.shield.SEEN_RULES, not imported for --help
            help="with --shield: when commands must keep the footprint over floor the scans showed free in the "
            "last 5 m driven, at most 60 s (what a forward camera never saw may hold an obstacle; "
            "agninav.planner.seen): never (default), recovering (during a back-up and 3 s after it; the value "
            "when the flag is given alone, deployed behind a camera) or always",
        )
    p.set_defaults(func=_cmd_planner)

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
    _add_rule(p, "--labels", "label rule (default colmin; centerrow: the label ablation; --labels: the old name)")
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
    _add_device(p, "train")
    _add_quiet(p)
    p.add_argument("--resume", action="store_true", help="continue the run in --out (the same options it began with)")
    _add_overwrite(p)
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
        type=_floats,
        default=(0.30, 0.45, 0.60, 0.75, 0.85),
        metavar="M,M,...",
        help="heights to evaluate, m (default 0.30,0.45,0.60,0.75,0.85)",
    )
    ep.add_argument(
        "--limit-frames", "--limit", dest="limit", type=int, default=0, help="evaluate only the first N frames"
    )
    _add_rule(ep, None, "for a depth-baseline model: depth -> scan rule (depth-colmin or depth-centerrow)")
    ep.add_argument(
        "--motion",
        default="true",
        choices=("true", "none", "shuffled"),
        help="for a multi-frame model: the drives' own odometry (default), none (the single-frame answer), or "
        "shuffled (another drive's: the ablation that shows the gain comes from motion)",
    )
    ep.add_argument("--seed", type=int, default=0, help="seed of --motion shuffled (default 0)")
    ep.add_argument("--out", default="runs/perception-eval", metavar="DIR", help="where the table and picture go")
    _add_overwrite(ep)
    _add_device(ep, "run a PyTorch model (an .onnx one runs on onnxruntime's CPU provider)")
    _add_quiet(ep)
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
    _add_overwrite(p, "replace an existing output file")
    p.set_defaults(func=_cmd_export)

    p = sub.add_parser(
        "ros",
        help="ROS 2: the scan node (camera in, /scan out) and perception on recorded bags",
        description="ROS 2 tools, no ROS installation needed (docs/ros.md).",
    )
    ros_sub = p.add_subparsers(dest="ros_command", required=True, metavar="node|bag", help="what to do")
    pb = ros_sub.add_parser(
        "bag",
        help="run perception on a rosbag2 and write a new bag (for --distro) with /scan added",
        description="Read a rosbag2 (MCAP or sqlite3) with a camera topic (+ CameraInfo, + Imu for robots that "
        "rectify), run I2S on every image and write a bag for --distro holding every input message plus "
        "/scan (sensor_msgs/LaserScan, base_link) and /agninav/debug_image. Unusable images are logged, counted "
        "and skipped.",
    )
    pb.add_argument("bag", help="the input bag folder or file")
    pb.add_argument("--out", required=True, metavar="DIR", help="the output bag folder")
    _add_overwrite(pb, "replace an existing output bag (never the input)")
    pb.add_argument("--robot", default="dmr1", metavar="NAME|FILE", help="robot profile (default dmr1)")
    pb.add_argument("--model", default="default", help="I2S model: run folder, .onnx or default (built-in)")
    pb.add_argument("--image-topic", required=True, help="sensor_msgs Image or CompressedImage topic")
    pb.add_argument("--info-topic", help="CameraInfo topic (default: the profile's intrinsics)")
    pb.add_argument("--imu-topic", help="Imu topic (used when the profile rectifies with the IMU)")
    pb.add_argument("--no-debug", action="store_true", help="do not write /agninav/debug_image")
    pb.add_argument(
        "--distro",
        default="humble",
        choices=("humble", "iron", "jazzy", "kilted", "rolling"),
        help="the ROS 2 distribution to write for: humble = sqlite3, version 8; iron = MCAP, 8; later = MCAP, 9 "
        "(default humble; docs/ros.md)",
    )
    _add_quiet(pb)
    pb.set_defaults(func=_cmd_ros_bag)
    pn = ros_sub.add_parser(
        "node",
        help="the I2S scan node: camera in, sensor_msgs/LaserScan on /scan out",
        description="Subscribe Image (or CompressedImage), CameraInfo and Imu; publish LaserScan on /scan in the "
        "base frame (reliable, keep last 10), a drop-in for a planar LiDAR. An rclpy node where ROS 2 is "
        "installed, else CycloneDDS with ROS 2's DDS types (a ROS 2 system with rmw_cyclonedds_cpp sees it). "
        "A watchdog publishes NaN scans when images stop. docs/ros.md.",
    )
    pn.add_argument("--robot", default="dmr1", metavar="NAME|FILE", help="robot profile (default dmr1)")
    pn.add_argument("--model", default="default", help="I2S model: run folder, .onnx or default (built-in)")
    pn.add_argument("--params", metavar="YAML", help="ROS 2 parameter file (agninav_scan: ros__parameters: ...)")
    pn.add_argument("--transport", default="auto", choices=("auto", "rclpy", "dds"), help="middleware (default auto)")
    pn.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0")), help="DDS domain")
    pn.add_argument("--duration", type=float, default=math.inf, help="stop after this many seconds (default never)")
    pn.set_defaults(func=_cmd_ros_node)

    p = sub.add_parser(
        "benchmark",
        help="closed-loop trials of perception + planner for DMR1-DMR5 in held-out MuJoCo scenes",
        description="Every robot drives the same held-out routes with every method (docs/benchmark.md): "
        "success / collision / other with 95 % bootstrap intervals, perception errors on the frames of the "
        "trials, per-stage latency, a trajectory gallery per robot. Trials run in worker processes (or on "
        "Ray); results are appended per trial, --resume continues an interrupted run.",
    )
    p.add_argument(
        "--robots",
        default="dmr1,dmr2,dmr3,dmr4,dmr5",
        help="comma-separated robots or profile YAMLs (default all five)",
    )
    p.add_argument(
        "--methods",
        help="comma-separated methods (default agninav,depth-colmin,depth-centerrow,gt-depth-colmin,lidar-2d,"
        "agninav-dwa); ablations i2s-centerrow-labels, i2s-single-height, i2s-scan-only, i2s-static need "
        "--model; controls mismatch-hmax, mismatch-footprint; orbslam3-dwa (ORB-SLAM3 on a pre-built map + DWA) needs "
        "the GPL extra: pip install -e '.[orbslam]'",
    )
    p.add_argument("--trials", type=int, default=0, help="routes per robot (default 40 wheeled, 20 legged)")
    p.add_argument("--seed", type=int, default=0, help="route and noise seed (default 0)")
    p.add_argument("--workers", type=int, default=2, help="parallel trials (default 2)")
    p.add_argument("--backend", default="process", choices=("process", "ray"), help="where trials run")
    p.add_argument("--faults", action="store_true", help="inject frame drops, blur, exposure and IMU faults")
    p.add_argument("--quick", action="store_true", help="one 15 s trial per robot and method (a pipeline check)")
    p.add_argument("--model", action="append", metavar="METHOD=MODEL", help="perception model of a method")
    p.add_argument("--policy", metavar="ZIP", help="DRL-DCLP policy (default: built-in for the camera FOV)")
    p.add_argument(
        "--runtime",
        default="onnxruntime",
        choices=("onnxruntime", "pytorch"),
        help="perception runtime (default onnxruntime: models exported once into OUT/onnx/)",
    )
    p.add_argument(
        "--resume", action="store_true", help="continue the benchmark in --out (the same options it began with)"
    )
    _add_overwrite(p)
    p.add_argument("--out", default="runs/benchmark", metavar="DIR", help="output folder (default runs/benchmark)")
    _add_quiet(p)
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
    _add_overwrite(p, "replace an existing output file")
    p.set_defaults(func=_cmd_compare)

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
    _add_overwrite(p, "replace an existing output file")
    p.set_defaults(func=_cmd_diagnose)

    p = sub.add_parser(
        "demo",
        help="run the most complete pipeline on built-in data (what `make demo` runs)",
        description="Sample room -> labels for DMR1-DMR5 and the center-row baseline -> pictures; a small "
        "synthetic dataset; the built-in I2S on it; then each robot drives a held-out route with the built-in "
        "models (outcomes, trajectory gallery, one MCAP bag per robot).",
    )
    p.add_argument("--out", default="runs/demo", metavar="DIR", help="output folder (default runs/demo)")
    _add_overwrite(p)
    p.add_argument("--seed", type=int, default=0, help="image-noise seed (default 0)")
    p.add_argument("--steps", type=int, default=500, help="closed-loop steps per robot at 10 Hz (default 500)")
    p.set_defaults(func=_cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``agninav`` console script."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO, format="%(levelname)s %(name)s: %(message)s"
    )
    logging.getLogger("OpenGL").setLevel(logging.WARNING)  # PyOpenGL (under MuJoCo) logs accelerator hints
    try:
        return args.func(args)
    except (AgniNavError, OSError) as exc:  # OSError: a refusal the checks could not foresee (disk full, ...)
        print(f"agninav {_command_name(args)}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        from tqdm import tqdm

        for bar in list(tqdm._instances):  # end the progress bars first, so that the last line is ours
            bar.close()
        print(f"agninav {_command_name(args)}: interrupted; {_progress_after_interrupt(args, argv)}", file=sys.stderr)
        return 130


def _command_name(args: argparse.Namespace) -> str:
    """``planner evaluate``, ``ros bag``, ``synth``: the command and sub-command that ran."""
    words = [args.command]
    for attr in ("planner_command", "evaluate_command", "ros_command", "source_kind", "robot_command"):
        if getattr(args, attr, None):
            words.append(getattr(args, attr))
    return " ".join(words)


def _resume_command(argv: list[str] | None) -> str:
    words = [w for w in (sys.argv[1:] if argv is None else argv) if w != "--overwrite"]
    return shlex.join(["agninav", *words, *([] if "--resume" in words else ["--resume"])])


def _progress_after_interrupt(args: argparse.Namespace, argv: list[str] | None) -> str:
    """What an interrupted command had done, read from its output, and how to go on."""
    out = Path(getattr(args, "out", None) or ".")
    done = total = None
    unit = ""
    if args.command == "synth" and args.out:
        done, total, unit = len(list((out / "frames").glob("*.json"))), args.scenes * args.frames_per_scene, "frames"
    elif args.command == "train":
        history = out / "history.yaml"
        done, total, unit = (
            len(yaml.safe_load(history.read_text()) or []) if history.is_file() else 0,
            args.epochs,
            "epochs",
        )
    elif args.command == "planner" and args.planner_command == "train":
        state = out / "curriculum.json"
        done = json.loads(state.read_text())["num_timesteps"] if state.is_file() else 0
        total, unit = args.steps, "steps"
    elif args.command == "benchmark":
        from agninav.config import load_robot
        from agninav.evaluate.benchmark import read_results

        config = _benchmark_config(args)
        done, unit = len(read_results(out / "results.jsonl")), "trials"
        total = len(config.methods) * sum(config.trials_for(load_robot(r)) for r in config.robots)
    if done is None:
        return "nothing to resume: run the command again"
    of = f" of {total}" if total is not None else ""
    return f"{done}{of} {unit} done; resume with: {_resume_command(argv)}"


if __name__ == "__main__":
    sys.exit(main())
