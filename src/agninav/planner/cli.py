"""``agninav planner train`` and ``agninav planner evaluate``: the DRL-DCLP planner and the DWA baseline."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import numpy as np

from agninav.cliargs import (
    CLI_ONLY,
    add_overwrite,
    add_quiet,
)
from agninav.errors import AgniNavError
from agninav.output import claim_output_dir, job_options


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``planner`` on the ``agninav`` command's sub-parsers."""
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
    add_overwrite(pt)
    add_quiet(pt)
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
    add_overwrite(pe)
    add_quiet(pe)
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
