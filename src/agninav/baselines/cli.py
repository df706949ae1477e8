"""``agninav e2e train``: the end-to-end baseline policy, by imitation with DAgger (agninav.baselines.e2e_train)."""

from __future__ import annotations

import argparse

from agninav.cliargs import add_config_options, add_overwrite, add_quiet, config_from_args


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``e2e`` on the ``agninav`` command's sub-parsers."""
    p = sub.add_parser(
        "e2e",
        help="train the end-to-end baseline (image to velocity) by imitating DRL-DCLP with DAgger",
        description="The benchmark's e2e method (docs/benchmark.md): a CNN from the RGB image, goal and velocity "
        "to (v, w), trained on one robot by imitation of DRL-DCLP on perfect depth with DAgger rounds in the "
        "MuJoCo closed loop, in training scenes. Progress bars; --resume continues an interrupted run.",
    )
    esub = p.add_subparsers(dest="e2e_command", required=True, metavar="train", help="what to do")
    pt = esub.add_parser(
        "train",
        help="collect drives and train, round by round, into a run folder",
        description="Round 0: the expert drives and is imitated; each later round the learner drives (mixed with "
        "the expert by --beta) and the expert labels what it saw; after each round the learner trains on all "
        "data so far. Writes RUN/model.safetensors, config.yaml, history.yaml, MODEL_CARD.md; use it with "
        "`agninav benchmark --methods e2e --model e2e=RUN`.",
    )
    add_config_options(
        pt,
        "agninav.baselines.e2e_train",
        "E2ETrainArgs",
        {
            "out": {"required": True, "metavar": "RUN"},
            "robot": {"metavar": "NAME|FILE"},
            "encoder": {"metavar": "cnn|MODEL"},
            "rounds": None,
            "routes_per_round": None,
            "beta": {"metavar": "P"},
            "record_every": None,
            "max_steps": None,
            "epochs": None,
            "batch_size": None,
            "lr": {"metavar": "LR"},
            "seed": None,
            "workers": None,
            "resume": None,
        },
    )
    add_overwrite(pt)
    add_quiet(pt)
    p.set_defaults(func=_cmd_e2e)


def _cmd_e2e(args: argparse.Namespace) -> int:
    from agninav.baselines.e2e_train import E2ETrainArgs, train_e2e

    run = train_e2e(config_from_args(E2ETrainArgs, args), progress=not args.quiet)
    print(f"policy: {run / 'model.safetensors'}; rounds: {run / 'history.yaml'}; card: {run / 'MODEL_CARD.md'}")
    return 0
