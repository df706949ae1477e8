"""The documentation states the same defaults and robot values as the code."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from agninav.config import BUILTIN_ROBOTS, load_robot
from agninav.labels import LabelParams

DOCS = Path(__file__).parents[1] / "docs"


@pytest.mark.parametrize("name", ["r_min", "r_max", "eta_d", "eta_o"])
def test_label_parameter_defaults_match_the_code(name):
    row = re.search(rf"^\| `{name}` \| ([^|]+) \|", (DOCS / "labels.md").read_text(), re.MULTILINE)
    assert row is not None, f"docs/labels.md has no row for {name}"
    assert float(row.group(1)) == getattr(LabelParams(), name)


@pytest.mark.parametrize("name", BUILTIN_ROBOTS)
def test_robot_table_matches_the_profiles(name):
    r = load_robot(name)
    e, k, m = r.embodiment, r.kinematics, r.camera.mount
    row = re.search(rf"^\| {name} \|(.+)$", (DOCS / "robots.md").read_text(), re.MULTILINE)
    assert row is not None
    cells = [c.strip() for c in row.group(1).split("|")]
    numbers = [float(c) for c in cells[1:12]]
    assert numbers == [
        e.h_max,
        e.l1,
        e.l2,
        e.half_width,
        m.z_cam,
        m.x_cam,
        k.v_max,
        k.w_max,
        k.a_max,
        k.alpha_max,
        r.camera.intrinsics.fx,
    ]


def test_benchmark_methods_table_lists_every_method():
    from agninav.evaluate.methods import METHODS

    section = (DOCS / "benchmark.md").read_text().split("## Methods")[1].split("\n## ")[0]
    listed = re.findall(r"^\| `([a-z0-9-]+)` \|", section, re.MULTILINE)
    assert listed == list(METHODS)


def test_ros_parameter_example_is_the_node_defaults(tmp_path):
    pytest.importorskip("cyclonedds")
    from agninav.ros.node import NodeParams, load_params

    block = re.search(r"```yaml\n(agninav_scan:.*?)```", (DOCS / "ros.md").read_text(), re.DOTALL)
    assert block is not None
    path = tmp_path / "params.yaml"
    path.write_text(block.group(1))
    assert load_params(path) == NodeParams()


def _documented_commands() -> list[tuple[str, str]]:
    """(file, command line) of every ``agninav ...`` line in the shell blocks of README.md and docs/*.md, with
    continuation lines joined and comments dropped."""
    commands = []
    for path in [DOCS.parent / "README.md", *sorted(DOCS.glob("*.md"))]:
        for block in re.findall(r"```(?:bash|sh|console)?\n(.*?)```", path.read_text(), re.DOTALL):
            for line in re.sub(r"\\\n\s*", " ", block).splitlines():
                line = line.split(" #")[0].strip()
                found = re.match(r"^(?:\$ )?(?:[A-Z_]+=\S+ )*(?:\S*/)?agninav ([a-z].*)$", line)
                if found and not re.match(r"^[a-z ]+:", found.group(1)):  # not a log line ("agninav synth: ...")
                    commands.append((path.name, found.group(1)))
    return commands


def test_every_documented_command_parses():
    """A flag renamed or a choice dropped in the CLI breaks the docs' blocks; this catches it without running them."""
    import shlex

    from agninav.cli import build_parser

    commands = _documented_commands()
    assert len(commands) > 35  # the README's chain and every page's quick start
    parser = build_parser()
    failures = []
    for name, line in commands:
        try:
            parser.parse_args(shlex.split(line))
        except SystemExit:
            failures.append(f"{name}: agninav {line}")
    assert not failures, "documented commands the CLI refuses:\n" + "\n".join(failures)


README_REDUCED = {"--scenes": "24", "--frames-per-scene": "1", "--epochs": "1"}
"""Sizes of the README's chain reduced for the test (the same commands, fewer scenes, frames and epochs)."""
README_COVERED_ELSEWHERE = ("planner", "benchmark", "diagnose", "ros")
"""Commands of the chain that run for minutes; their own tests run them (test_planner, test_closed_loop,
test_diagnose, test_ros_node)."""


@pytest.mark.slow
def test_the_readme_chain_runs_in_order_on_a_fresh_folder(tmp_path, monkeypatch):
    """The README's first block, as written but smaller, in order, in an empty working directory: a flag or a
    default that no longer fits the next command (a synth resolution the built-in network cannot take) fails."""
    import shlex

    pytest.importorskip("mujoco")
    from agninav.cli import main

    use = (DOCS.parent / "README.md").read_text().split("## Use", 1)[1]
    block = re.search(r"```bash\n(.*?)```", use, re.DOTALL).group(1)
    lines = [line.split(" #")[0].strip() for line in re.sub(r"\\\n\s*", " ", block).splitlines()]
    commands = [shlex.split(line.removeprefix(".venv/bin/agninav ")) for line in lines if line]
    monkeypatch.chdir(tmp_path)
    ran = []
    for words in commands:
        if words[0] in README_COVERED_ELSEWHERE:
            continue
        words = [README_REDUCED.get(prev, word) for prev, word in zip(["", *words], words, strict=False)]
        assert main(words) == 0, f"agninav {shlex.join(words)}"
        ran.append(words[0])
    assert ran[:3] == ["robots", "sample", "labels"] and "train" in ran and "export" in ran
    assert (tmp_path / "runs" / "i2s" / "model.onnx").is_file()


def test_options_tables_are_what_the_parser_says():
    """Each page's table after `<!-- options: agninav COMMAND -->` is the command's options as --help gives them;
    `scripts/docs_options.py` rewrites them."""
    from agninav.cli import build_parser
    from agninav.cliargs import OPTIONS_MARKER, update_option_tables

    parser = build_parser()
    marked = []
    for page in sorted(DOCS.glob("*.md")):
        text = page.read_text(encoding="utf-8")
        marked += [m.group(1) for m in OPTIONS_MARKER.finditer(text)]
        assert update_option_tables(text, parser) == text, f"{page.name}: run scripts/docs_options.py"
    assert sorted(marked) == sorted(
        [
            "benchmark",
            "e2e train",
            "evaluate perception",
            "export",
            "planner evaluate",
            "planner train",
            "synth",
            "train",
        ]
    )
