"""``agninav planner train`` and ``agninav planner evaluate``: the DRL-DCLP planner and the DWA baseline."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import numpy as np

from agninav.cliargs import CLI_ONLY, add_config_options, add_overwrite, add_quiet, config_from_args
from agninav.errors import AgniNavError
from agninav.output import claim_output_dir, job_options

ENV_CONFIG = ("agninav.planner.env", "EnvConfig")
WORLD_OPTIONS = {
    "low_lying": None,
    "doorway_share": {"metavar": "P"},
    "table_share": {"metavar": "P"},
    "shield": None,
    "shield_backup": {"flags": ("--backup",)},
    "shield_seen_only": {
        "flags": ("--seen-only",),
        "nargs": "?",
        "const": "recovering",
        "choices": ("never", "recovering", "always"),  # agninav.planner.shield.SEEN_RULES, not imported for --help
    },
}
"""The options of the 2D world (:class:`agninav.planner.env.EnvConfig`) that train and evaluate share."""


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
    add_config_options(
        pt,
        "agninav.planner.train",
        "PolicyTrainArgs",
        {
            "out": {"required": True, "metavar": "RUN"},
            "steps": None,
            "seed": None,
            "n_envs": None,
            "fov_deg": {"metavar": "DEG"},
            "eval_every": None,
            "eval_per_cell": None,
            "keep_every": {"metavar": "N"},
            "resume": None,
            "standard_first": None,
            "near_miss_m": {"flags": ("--near-miss",), "metavar": "M"},
            "near_miss_reward": {"metavar": "R"},
            "init_from": {"metavar": "ZIP"},
            **WORLD_OPTIONS,
        },
        docs_from=(ENV_CONFIG,),
    )
    add_overwrite(pt)
    add_quiet(pt)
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
    add_config_options(
        pe,
        *ENV_CONFIG,
        {"fov_deg": {"metavar": "DEG", "help": "scan field of view the policy was trained with, degrees"}}
        | WORLD_OPTIONS,
    )
    p.set_defaults(func=_cmd_planner)


def _cmd_planner(args: argparse.Namespace) -> int:
    for option, given in (("--backup", args.shield_backup), ("--seen-only", args.shield_seen_only != "never")):
        if given and not args.shield:
            raise AgniNavError(f"{option} is a rule of the shield: give --shield too")
    if args.planner_command == "train":
        from agninav.planner.train import PolicyTrainArgs, train

        run_dir = train(config_from_args(PolicyTrainArgs, args), progress=not args.quiet)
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

    config = config_from_args(EnvConfig, args)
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
        world += " with back-up" if args.shield_backup else ""
        world += f", over seen floor ({args.shield_seen_only})" if args.shield_seen_only != "never" else ""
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
