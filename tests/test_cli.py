"""The ``agninav`` command end to end: help texts, robots, sample data, labels with pictures, demo."""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from agninav.cli import build_parser, main
from agninav.config import to_dict
from agninav.data.format import Dataset, depth_to_millimetres
from agninav.data.labelfile import load_labels
from agninav.evaluate.stats import bootstrap_interval
from agninav.planner.dclp import default_policy_path
from agninav.planner.evaluate import OUTCOMES

COMMANDS = (
    "robots",
    "labels",
    "sample",
    "synth",
    "import",
    "planner",
    "train",
    "evaluate",
    "export",
    "benchmark",
    "table",
    "e2e",
    "robot",
    "ros",
    "demo",
)


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_explains_itself(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([command, "--help"])
    assert exit_.value.code == 0
    assert len(capsys.readouterr().out) > 200


def test_console_script_runs_without_torch():
    code = "import sys, agninav.cli, agninav.labels, agninav.scan, agninav.viz; sys.exit('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
    out = subprocess.run([sys.executable, "-m", "agninav.cli", "--help"], capture_output=True, text=True, check=True)
    assert all(c in out.stdout for c in COMMANDS)


def test_robots_lists_the_five_profiles(capsys):
    assert main(["robots"]) == 0
    out = capsys.readouterr().out
    assert all(f"| dmr{i} |" in out for i in range(1, 6))
    assert "| dmr5 | humanoid | 0.95 | 0.3 | 0.3 | 0.2 | 0.9 | 0.0 | 0.7 |" in out
    assert main(["robots", "--show", "dmr4"]) == 0
    assert "h_max: 0.6" in capsys.readouterr().out


def test_sample_then_labels_with_pictures(tmp_path, capsys):
    data = tmp_path / "data"
    assert main(["sample", "--out", str(data), "--robots", "dmr1,dmr5"]) == 0
    out = tmp_path / "labels.npz"
    assert main(["labels", str(data), "--robot", "dmr5", "--out", str(out), "--plot", "-q"]) == 0
    labels = load_labels(out)
    assert labels.frame_ids == ["dmr1", "dmr5"]
    assert labels.meta["h_max"] == 0.95 and labels.meta["strategy"] == "colmin"
    assert sorted(p.name for p in (tmp_path / "labels_plots").glob("*.png")) == ["dmr1.png", "dmr5.png"]
    assert (tmp_path / "labels_plots" / "dmr5.png").stat().st_size > 20_000
    assert main(["labels", str(data), "--rule", "centerrow", "--scan-height", "3", "-q"]) == 0
    baseline = load_labels(data / "labels_center-row_center_row3.npz")
    assert np.isnan(baseline.labels("dmr1").h_max) and baseline.meta["strategy"] == "center-row"
    # The earlier spelling still works.
    assert main(["labels", str(data), "--strategy", "center-row", "--scan-height", "2", "-q"]) == 0
    assert load_labels(data / "labels_center-row_center_row2.npz").meta["scan_height"] == 2
    assert "obstacle" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["labels", "DATA"], "give --robot NAME or --h-max"),
        (["labels", "DATA", "--h-max", "4"], "h_max = 4.0"),
        (["labels", "DATA", "--h-max", "0.5", "--r-min", "3", "--r-max", "2"], "r_max = 2.0"),
        (["labels", "NOWHERE", "--h-max", "0.5"], "no such dataset folder"),
        (["labels", "DATA", "--robot", "dmr9"], "not a built-in profile"),
        (["planner", "evaluate", "--backup"], "--backup is a rule of the shield: give --shield too"),
        (["planner", "evaluate", "--seen-only"], "--seen-only is a rule of the shield: give --shield too"),
        (["planner", "evaluate", "--policy", "NOWHERE"], "NOWHERE: no such policy file"),
    ],
)
def test_bad_input_is_a_clear_error(tmp_path, capsys, argv, needle):
    data = tmp_path / "data"
    main(["sample", "--out", str(data), "--robots", "dmr1"])
    argv = [str(data) if a == "DATA" else str(tmp_path / a) if a == "NOWHERE" else a for a in argv]
    assert main(argv) == 2
    assert needle in capsys.readouterr().err


def test_planner_evaluate_writes_the_table_the_episode_list_and_the_pictures(tmp_path, capsys):
    out = tmp_path / "eval"
    argv = ["planner", "evaluate", "--policy", str(default_policy_path(80)), "--per-cell", "1", "--seed", "7"]
    assert main([*argv, "--shield", "--backup", "--seen-only", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    world = "FOV 80 deg, safety shield with back-up, over seen floor (recovering), seed 7"
    assert f"DRL-DCLP (20 episodes, {world})" in printed
    with open(out / "drl-dclp_episodes.csv", newline="") as f:
        episodes = list(csv.DictReader(f))
    assert [int(e["index"]) for e in episodes] == list(range(20))  # 5 size groups x 4 difficulties x 1
    assert sorted({int(e["group"]) for e in episodes}) == [0, 1, 2, 3, 4]
    outcomes = [e["outcome"] for e in episodes]
    assert set(outcomes) <= {"success", "collision", "timeout"}
    table = (out / "drl-dclp.md").read_text()
    counts = [outcomes.count(o) for o in ("success", "collision", "timeout")]
    assert f"| all | 20 | {counts[0]} ({counts[0] / 20:.0%}) | {counts[1]} ({counts[1] / 20:.0%}) |" in table
    assert table in printed  # the file holds what was printed
    assert (out / "drl-dclp_trajectories.png").stat().st_size > 10_000
    assert (out / "drl-dclp_failures.png").exists() == (counts[0] < 20)


def test_planner_evaluate_compares_several_policies_on_the_same_episodes(tmp_path, capsys):
    out = tmp_path / "eval"
    policies = [str(default_policy_path(80)), str(default_policy_path(90))]
    assert main(["planner", "evaluate", "--policy", *policies, "--per-cell", "1", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    rows = (out / "summary.md").read_text().splitlines()[2:]
    assert [r.split(" | ")[0] for r in rows] == [f"| DRL-DCLP {p.removesuffix('.zip')}" for p in policies]
    assert "\n".join(rows) in printed
    for row, policy in zip(rows, policies, strict=True):  # each row is its own table's "all" row, in per cent
        (episodes,) = out.glob(f"drl-dclp_*{Path(policy).stem}_episodes.csv")
        with open(episodes, newline="") as f:
            outcomes = [e["outcome"] for e in csv.DictReader(f)]
        rates = " | ".join(f"{outcomes.count(o) / 20:.0%}" for o in OUTCOMES)
        lo, hi = bootstrap_interval([o == "success" for o in outcomes])
        assert row.endswith(f" | 20 | {rates} | {lo:.0%}-{hi:.0%} |")
        assert lo <= outcomes.count("success") / 20 <= hi


def test_demo_writes_labels_pictures_and_closed_loop_bags(tmp_path, capsys):
    from rosbags.highlevel import AnyReader

    assert main(["demo", "--out", str(tmp_path), "--steps", "30"]) == 0
    out = capsys.readouterr().out
    assert out.count("| dmr") == 15  # the label, I2S and closed-loop tables, one row per robot each
    assert "I2S accuracy on the 12 synthetic demo frames" in out and "| I2S | all |" in out
    pictures = sorted(p.name for p in (tmp_path / "pictures").glob("*.png"))
    assert "dmr5_colmin.png" in pictures and "dmr1_center_row.png" in pictures and "i2s_sweep.png" in pictures
    assert len(pictures) == 12
    assert len(load_labels(tmp_path / "labels_h0.42.npz")) == 5
    assert (tmp_path / "closed_loop" / "gallery.png").stat().st_size > 10_000
    with AnyReader([tmp_path / "closed_loop" / "bags" / "dmr4"]) as bag:
        counts = {c.topic: c.msgcount for c in bag.connections}
        scans = [bag.deserialize(raw, c.msgtype) for c, _, raw in bag.messages() if c.topic == "/scan"]
    assert counts["/scan"] == counts["/cmd_vel"] == counts["/pose"] == 30 and counts["/camera/image_raw"] == 30
    assert len(scans[0].ranges) == 64 and scans[0].header.frame_id == "base_link"


def test_parser_has_no_undocumented_options():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, p in sub.choices.items():
        for action in p._actions:
            assert action.help, f"{name} {action.option_strings or action.dest} has no help"


def test_synth_stats_and_import_from_the_command_line(tmp_path, capsys):
    data = tmp_path / "synth"
    argv = [
        "synth",
        "--out",
        str(data),
        "--scenes",
        "2",
        "--frames-per-scene",
        "3",
        "--width",
        "48",
        "--height",
        "36",
        "--workers",
        "1",
        "-q",
    ]
    assert main(argv) == 0
    assert "6 frames (6 written now" in capsys.readouterr().out
    assert main(argv) == 2  # an existing data set is not written into again
    assert "give --resume to continue it" in capsys.readouterr().err
    assert main([*argv, "--resume"]) == 0
    assert "(0 written now, 6 already there)" in capsys.readouterr().out
    assert main([*argv[:-3], "--width", "64", "-q", "--resume"]) == 2
    assert "width = 48 there, 64 now" in capsys.readouterr().err
    assert main(["synth", "stats", str(data), "-q", "--per-height", "1"]) == 0
    out = capsys.readouterr().out
    assert "| overhanging |" in out and "| 0.42 |" in out
    assert (data / "contact_sheet.png").stat().st_size > 10_000
    assert main(["synth", "--out", str(data), "--camera-heights", "0.05"]) == 2
    assert "camera height 0.05 m is impossible" in capsys.readouterr().err
    # A synthetic dataset's colour and depth, laid out as plain pairs, import like a real recording.
    src = tmp_path / "rec"
    (src / "rgb").mkdir(parents=True)
    (src / "depth").mkdir()
    frame = Dataset(data).frame(Dataset(data).frame_ids[0])
    cv2.imwrite(str(src / "rgb" / "a.png"), cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(src / "depth" / "a.png"), depth_to_millimetres(frame.depth))
    (tmp_path / "calib.yaml").write_text(yaml.safe_dump(to_dict(frame.camera)))
    assert (
        main(
            [
                "import",
                "folder",
                str(src),
                "--calibration",
                str(tmp_path / "calib.yaml"),
                "--out",
                str(tmp_path / "imported"),
                "-q",
            ]
        )
        == 0
    )
    assert "imported 1 frames" in capsys.readouterr().out
    assert (
        main(
            [
                "import",
                "bag",
                str(tmp_path / "nowhere"),
                "--rgb-topic",
                "a",
                "--depth-topic",
                "b",
                "--info-topic",
                "c",
                "--out",
                str(tmp_path / "x"),
            ]
        )
        == 2
    )
    assert "give --robot NAME|FILE or --z-cam" in capsys.readouterr().err


def test_verbose_goes_before_or_after_the_sub_command():
    parser = build_parser()
    assert parser.parse_args(["-v", "robots"]).verbose
    assert parser.parse_args(["robots", "-v"]).verbose
    assert parser.parse_args(["planner", "evaluate", "--verbose"]).verbose
    assert not parser.parse_args(["robots"]).verbose


@pytest.mark.parametrize(
    "command",
    [
        ["synth", "--out", "x"],
        ["synth", "stats", "x"],
        ["labels", "x"],
        ["import", "folder", "x", "--out", "y", "--calibration", "c.yaml"],
        ["train", "--data", "x", "--out", "y"],
        ["evaluate", "perception", "--model", "x", "--data", "y"],
        ["planner", "train", "--out", "x"],
        ["planner", "evaluate"],
        ["benchmark"],
        ["ros", "bag", "x", "--out", "y", "--image-topic", "/image"],
        ["e2e", "train", "--out", "x"],
    ],
)
def test_every_command_with_a_progress_bar_takes_quiet(command):
    assert build_parser().parse_args([*command, "-q"]).quiet


CONFIG_COMMANDS = (
    ("agninav.planner.train", "PolicyTrainArgs", ["planner", "train", "--out", "R"], {"out": "R"}),
    ("agninav.planner.env", "EnvConfig", ["planner", "evaluate"], {}),
    ("agninav.perception.train", "TrainArgs", ["train", "--data", "D", "--out", "R"], {"data": "D", "out": "R"}),
    ("agninav.sim.synth", "SynthConfig", ["synth", "--out", "D"], {"out": "D"}),
    ("agninav.evaluate.benchmark", "BenchmarkConfig", ["benchmark"], {"out": "runs/benchmark"}),
    ("agninav.baselines.e2e_train", "E2ETrainArgs", ["e2e", "train", "--out", "R"], {"out": "R"}),
)
"""The config dataclasses whose fields are generated into options, a command line of each with only what it
requires, and the fields that gives."""


@pytest.mark.parametrize(("module", "name", "argv", "given"), CONFIG_COMMANDS, ids=[c[1] for c in CONFIG_COMMANDS])
def test_options_generated_from_a_config_dataclass_have_its_defaults(module, name, argv, given):
    """The source read for --help (agninav.cliargs.config_fields) is the class Python builds, and a command line
    that gives nothing but what is required makes the dataclass's own defaults."""
    import dataclasses
    import importlib

    from agninav.cliargs import config_fields, config_from_args
    from agninav.evaluate.cli import benchmark_config

    cls = getattr(importlib.import_module(module), name)
    read = config_fields(module, name)
    assert list(read) == [f.name for f in dataclasses.fields(cls)]
    for f in dataclasses.fields(cls):
        if read[f.name].default is not dataclasses.MISSING:
            assert read[f.name].default == f.default, f.name
    args = build_parser().parse_args(argv)
    config = benchmark_config(args) if name == "BenchmarkConfig" else config_from_args(cls, args)
    if name == "EnvConfig":
        assert config == cls()
    else:
        assert config == cls(**given)


def test_generated_help_is_the_field_docstring_with_options_for_field_names():
    helps = {a.option_strings[0]: a.help for a in _sub_parser("planner", "train")._actions if a.option_strings}
    assert "--near-miss-reward" in helps["--near-miss"] and "near_miss_reward" not in helps["--near-miss"]
    assert helps["--steps"] == "total environment steps, over all parallel environments (default 300000)"
    assert not any("``" in h or ":class:" in h for h in helps.values())


def test_choices_written_for_help_are_those_the_configs_accept():
    """Choices spelled out in the parsers (their modules are not imported to build --help) equal the configs'."""
    from agninav.perception.config import INPUT_CANVASES
    from agninav.perception.train import CURRICULA, PRECISIONS
    from agninav.planner.shield import SEEN_RULES

    def choices(*words_then_option):
        *words, option = words_then_option
        return tuple(next(a for a in _sub_parser(*words)._actions if option in a.option_strings).choices)

    assert choices("train", "--curriculum") == CURRICULA
    assert choices("train", "--precision") == PRECISIONS
    assert choices("train", "--input-canvas") == INPUT_CANVASES
    assert choices("planner", "train", "--seen-only") == SEEN_RULES
    assert choices("planner", "evaluate", "--seen-only") == SEEN_RULES


def _sub_parser(*words: str) -> argparse.ArgumentParser:
    """The parser of ``agninav WORD WORD ...``."""
    from agninav.cliargs import sub_parser

    return sub_parser(build_parser(), *words)
