"""The ``agninav`` command: the top-level parser, the robot-profile and demo commands, and the sub-commands each
stage's package registers (``agninav.<package>.cli``). Each sub-command parses its options and calls one library
function."""

from __future__ import annotations

import argparse
import json
import logging
import shlex
import sys
from pathlib import Path
from typing import NoReturn

import yaml

from agninav import __version__
from agninav.baselines import cli as baselines_cli
from agninav.cliargs import add_overwrite, key_values
from agninav.data import cli as data_cli
from agninav.errors import AgniNavError
from agninav.evaluate import cli as evaluate_cli
from agninav.output import check_output_path
from agninav.perception import cli as perception_cli
from agninav.planner import cli as planner_cli
from agninav.ros import cli as ros_cli
from agninav.sim import cli as sim_cli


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


def _cmd_robot_from_urdf(args: argparse.Namespace) -> int:
    from agninav.config import save_yaml
    from agninav.urdf import embodiment_from_urdf, profile_from_urdf

    joints = key_values(args.joint, "--joint", "hip_fl=0.3", float)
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


def _cmd_demo(args: argparse.Namespace) -> int:
    from agninav.demo import run_demo

    lines = run_demo(args.out, seed=args.seed, closed_loop_steps=args.steps, overwrite=args.overwrite)
    print("\n".join(lines))
    print(f"\noutputs in {args.out}/ (dataset/, pictures/, labels_h0.42.npz, synth/, closed_loop/)")
    return 0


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
    add_overwrite(pu, "replace an existing output file")
    pu.set_defaults(func=_cmd_robot_from_urdf)
    for package in (data_cli, sim_cli, planner_cli, perception_cli, ros_cli, baselines_cli, evaluate_cli):
        package.add_parsers(sub)

    p = sub.add_parser(
        "demo",
        help="run the most complete pipeline on built-in data (what `make demo` runs)",
        description="Sample room -> labels for DMR1-DMR5 and the center-row baseline -> pictures; a small "
        "synthetic dataset; the built-in I2S on it; then each robot drives a held-out route with the built-in "
        "models (outcomes, trajectory gallery, one MCAP bag per robot).",
    )
    p.add_argument("--out", default="runs/demo", metavar="DIR", help="output folder (default runs/demo)")
    add_overwrite(p)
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
    elif args.command == "e2e":
        history = out / "history.yaml"
        done = len(yaml.safe_load(history.read_text()) or []) if history.is_file() else 0
        total, unit = args.rounds, "rounds"
    elif args.command == "benchmark":
        from agninav.config import load_robot
        from agninav.evaluate.benchmark import read_results

        config = evaluate_cli.benchmark_config(args)
        done, unit = len(read_results(out / "results.jsonl")), "trials"
        total = len(config.methods) * sum(config.trials_for(load_robot(r)) for r in config.robots)
    if done is None:
        return "nothing to resume: run the command again"
    of = f" of {total}" if total is not None else ""
    return f"{done}{of} {unit} done; resume with: {_resume_command(argv)}"


if __name__ == "__main__":
    sys.exit(main())
