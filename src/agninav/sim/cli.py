"""``agninav synth``: synthetic RGB-D datasets from procedural MuJoCo scenes, and ``synth stats``."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from agninav.cliargs import (
    add_overwrite,
    add_quiet,
    comma_names,
    floats,
)
from agninav.errors import AgniNavError


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``synth`` on the ``agninav`` command's sub-parsers."""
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
    add_overwrite(p)
    p.add_argument("--scenes", type=int, default=20, help="number of scenes (default 20)")
    p.add_argument("--frames-per-scene", type=int, default=10, help="frames per scene (default 10)")
    p.add_argument(
        "--camera-heights",
        type=floats,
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
    p.add_argument("--layouts", type=comma_names, metavar="NAME,...", help="layouts to draw from (default: all)")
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
    add_quiet(p)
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
    add_quiet(ps)
    p.set_defaults(func=_cmd_synth)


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
