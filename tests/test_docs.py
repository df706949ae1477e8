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
