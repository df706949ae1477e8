"""``agninav synth``: synthetic RGB-D datasets from procedural MuJoCo scenes, and ``synth stats``."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from agninav.cliargs import add_config_options, add_overwrite, add_quiet, config_from_args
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
    add_config_options(
        p,
        "agninav.sim.synth",
        "SynthConfig",
        {
            "out": {"metavar": "DIR"},
            "scenes": None,
            "frames_per_scene": None,
            "camera_heights": {"metavar": "M,M,..."},
            "seed": None,
            "width": None,
            "height": None,
            "hfov_deg": {"metavar": "DEG"},
            "pitch_deg": {"metavar": "DEG"},
            "pitch_std_deg": {"metavar": "DEG"},
            "roll_std_deg": {"metavar": "DEG"},
            "layouts": {"metavar": "NAME,..."},
            "val_fraction": {"metavar": "F"},
            "test_fraction": {"metavar": "F"},
            "workers": None,
            "motion_blur": None,
            "shadow_size": None,
            "sequence_length": {"metavar": "T"},
            "sequence_dt_s": {"metavar": "S"},
            "odometry_noise": {"metavar": "F"},
        },
    )
    p.add_argument(
        "--resume", action="store_true", help="finish an interrupted run in --out (the same options it began with)"
    )
    add_overwrite(p)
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
    counts = synthesize(
        config_from_args(SynthConfig, args), resume=args.resume, overwrite=args.overwrite, progress=not args.quiet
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
