"""Options and argument types shared by the ``agninav`` sub-commands (each package's ``cli`` module registers
its own; :mod:`agninav.cli` puts them together)."""

from __future__ import annotations

import argparse
import math

CLI_ONLY = ("func", "quiet", "verbose")
"""Parsed arguments that do not change what a command produces (left out of its job record)."""


def floats(text: str) -> tuple[float, ...]:
    """Argument type of ``M,M,...`` options: comma-separated numbers."""
    try:
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


LABEL_RULES = ("colmin", "centerrow")
"""The column rules, one spelling for every command (``--rule``): the paper's column-min, or the center-row
baseline of depthimage_to_laserscan."""


def add_rule(parser: argparse.ArgumentParser, old_name: str | None, help_text: str) -> None:
    """The --rule option; ``old_name`` is the option's earlier name, still accepted (as is ``center-row``)."""

    def rule(text: str) -> str:
        text = "centerrow" if text == "center-row" else text
        if text not in LABEL_RULES:
            raise argparse.ArgumentTypeError(f"invalid choice: {text!r} (choose from {', '.join(LABEL_RULES)})")
        return text

    names = ("--rule",) if old_name is None else ("--rule", old_name)
    parser.add_argument(*names, dest="rule", type=rule, default="colmin", metavar="{colmin,centerrow}", help=help_text)


def non_negative_int(text: str) -> int:
    """Argument type of a count that may be 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value}: must be >= 0")
    return value


def comma_names(text: str) -> tuple[str, ...]:
    """Argument type of ``NAME,...`` options: comma-separated names, blanks dropped."""
    return tuple(v.strip() for v in text.split(",") if v.strip())


def key_values(specs: list[str] | None, option: str, example: str, convert=str) -> dict:
    """``KEY=VALUE`` options -> {KEY: convert(VALUE)}; a malformed one is a ConfigError naming the option."""
    from agninav.errors import ConfigError

    out = {}
    for spec in specs or []:
        key, sep, value = spec.partition("=")
        try:
            out[key] = convert(value)
        except ValueError:
            sep = ""
        if not (key and sep and value) or (convert is float and not math.isfinite(out[key])):
            raise ConfigError(f"{option} {spec!r}: expected KEY=VALUE, e.g. {example}")
    return out


def add_device(parser: argparse.ArgumentParser, what: str) -> None:
    """The --device option of a command that runs a PyTorch model."""
    parser.add_argument(
        "--device",
        default="auto",
        metavar="DEVICE",
        help=f"where to {what}: auto (a CUDA GPU when there is one, else the CPU), cpu, cuda or cuda:N (default auto)",
    )


def add_quiet(parser: argparse.ArgumentParser) -> None:
    """The -q flag of a command that shows a progress bar."""
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


def add_overwrite(parser: argparse.ArgumentParser, what: str = "replace what an existing --out holds") -> None:
    """The --overwrite flag of a command that writes an output (docs/cli.md)."""
    parser.add_argument(
        "--overwrite", action="store_true", help=f"{what}; without it an existing output is refused (docs/cli.md)"
    )
