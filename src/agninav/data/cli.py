"""The dataset commands: ``agninav labels``, ``agninav sample`` and ``agninav import``."""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from agninav.cliargs import (
    CLI_ONLY,
    add_overwrite,
    add_quiet,
    add_rule,
    non_negative_int,
)
from agninav.errors import AgniNavError
from agninav.output import check_output_path, job_options, output_dir


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``labels``, ``sample``, ``import`` on the ``agninav`` command's sub-parsers."""
    from agninav.labels import LabelParams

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
    add_rule(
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
    add_overwrite(p, "replace an existing label file and its pictures")
    p.add_argument("--plot", action="store_true", help="also write one PNG per frame (scan over image, top-down)")
    p.add_argument("--plot-dir", metavar="DIR", help="where the PNGs go (default: beside the label file)")
    p.add_argument("--strict", action="store_true", help="fail on a frame without any valid depth")
    add_quiet(p)
    p.set_defaults(func=_cmd_labels)
    p = sub.add_parser(
        "sample",
        help="write the built-in sample dataset",
        description="Write the built-in sample room (exact ray casting), one frame per robot camera.",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="dataset folder to create")
    add_overwrite(p)
    p.add_argument("--robots", default="dmr1,dmr2,dmr3,dmr4,dmr5", help="comma-separated profiles (default: all five)")
    p.add_argument("--seed", type=int, default=0, help="image-noise seed (default 0)")
    p.set_defaults(func=_cmd_sample)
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
        type=non_negative_int,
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
        add_overwrite(q)
        q.add_argument("--scene-id", default="", help="scene id of every frame (default: the recording's name)")
        q.add_argument("--split", default="train", choices=("train", "val", "test"), help="split (default train)")
        add_quiet(q)
    for q in (pf, pb):  # NYU's labelled frames are paired already
        q.add_argument(
            "--sync-tolerance",
            type=float,
            default=0.02,
            metavar="S",
            help="largest colour-depth time difference, s (default 0.02)",
        )
    p.set_defaults(func=_cmd_import)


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
