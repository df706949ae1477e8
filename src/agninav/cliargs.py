"""Options and argument types shared by the ``agninav`` sub-commands (each package's ``cli`` module registers
its own; :mod:`agninav.cli` puts them together)."""

from __future__ import annotations

import argparse
import ast
import contextlib
import importlib.util
import inspect
import math
import re
from dataclasses import MISSING, dataclass, fields
from pathlib import Path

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


@dataclass(frozen=True)
class ConfigField:
    """A field of a config dataclass as its source declares it."""

    name: str
    annotation: str
    """The annotation's source text, e.g. ``tuple[float, ...]``."""
    default: object
    """The default when it is a literal; :data:`dataclasses.MISSING` when there is none or it is computed."""
    doc: str
    """The attribute docstring (the string literal after the field), cleaned; empty when it has none."""


def config_fields(module: str, class_name: str) -> dict[str, ConfigField]:
    """The fields of the dataclass ``class_name`` of ``module``, read from its source without importing it.

    The commands' options are generated from the config dataclasses, so that a default, a type or a meaning is
    written once. The modules that hold those dataclasses import PyTorch or MuJoCo, which would make every
    ``agninav ... --help`` take seconds; their source is read instead (with :mod:`ast`: field names, annotations,
    literal defaults and attribute docstrings, which Sphinx and tyro read too). ``tests/test_cli.py`` checks the
    result against the imported classes.
    """
    spec = importlib.util.find_spec(module)
    if spec is None or not spec.origin:
        raise ImportError(f"no module {module}")
    tree = ast.parse(Path(spec.origin).read_text(encoding="utf-8"))
    body = next(
        (n.body for n in tree.body if isinstance(n, ast.ClassDef) and n.name == class_name),
        None,
    )
    if body is None:
        raise ImportError(f"{module} has no class {class_name}")
    found = {}
    for node, after in zip(body, [*body[1:], None], strict=True):
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        default = MISSING
        if node.value is not None:
            with contextlib.suppress(ValueError):  # field(default_factory=...), a module constant: not a literal
                default = ast.literal_eval(node.value)
        doc = ""
        if isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str):
            doc = inspect.cleandoc(after.value.value)
        name = node.target.id
        found[name] = ConfigField(name, ast.unparse(node.annotation), default, doc)
    return found


_OPTION_TYPES = {"int": int, "float": float, "str": str, "tuple[float, ...]": floats, "tuple[str, ...]": comma_names}


def add_config_options(
    parser: argparse.ArgumentParser,
    module: str,
    class_name: str,
    options: dict[str, dict | None],
    docs_from: tuple[tuple[str, str], ...] = (),
) -> None:
    """Add an option per field named in ``options``, its type, default and help from the dataclass.

    ``options`` maps a field name to ``None`` (the option ``--field-name``) or to ``add_argument`` arguments that
    replace the generated ones, plus ``flags`` (the option's names). A ``bool`` field whose default is False is a
    flag; a field without a literal default is left out of the parsed options when not given (``None``), so that
    the dataclass's own default applies (:func:`config_from_args`). The help is the field's attribute docstring
    (or that of the same field of a ``docs_from`` class, ``(module, class)``), with the fields it names in double
    backquotes written as their options, and the default appended. Dest names are the field names.
    """
    declared = config_fields(module, class_name)
    shared = [config_fields(m, c) for m, c in docs_from]
    flags = {name: (spec or {}).get("flags", ("--" + name.replace("_", "-"),)) for name, spec in options.items()}

    def option_text(match: re.Match) -> str:
        name = match.group(1)
        return flags[name][0] if name in flags else name

    for name, spec in options.items():
        spec = dict(spec or {})
        spec.pop("flags", None)
        if name not in declared:
            raise KeyError(f"{module}.{class_name} has no field {name}")
        field_ = declared[name]
        doc = field_.doc or next((s[name].doc for s in shared if name in s and s[name].doc), "")
        help_text = spec.pop("help", None) or _plain_text(re.sub(r"``(\w+)``", option_text, doc))
        if field_.annotation == "bool" and field_.default is False:
            spec.setdefault("action", "store_true")
        else:
            if field_.annotation not in _OPTION_TYPES and "type" not in spec:
                raise TypeError(f"{module}.{class_name}.{name}: no option type for {field_.annotation}")
            spec.setdefault("type", _OPTION_TYPES.get(field_.annotation))
            if spec["type"] is int:
                spec.setdefault("metavar", "N")
            spec.setdefault("default", None if field_.default is MISSING else field_.default)
            shown = spec["default"]
            if shown not in (None, "", ()) and not spec.get("required"):
                shown = ",".join(map(_number, shown)) if isinstance(shown, tuple) else _number(shown)
                help_text = f"{help_text.removesuffix('.')} (default {shown})"
        help_text = help_text.removesuffix(".")
        if not help_text:
            raise ValueError(f"{module}.{class_name}.{name}: no attribute docstring to be its --help")
        parser.add_argument(*flags[name], dest=name, help=help_text.replace("%", "%%"), **spec)


def _plain_text(doc: str) -> str:
    """An attribute docstring as one line of --help: Sphinx roles reduced to their target's text, literals
    unquoted, the first word in lower case as argparse's own help is (unless it is a name like H_max or I2S)."""
    doc = re.sub(r":\w+:`~?([\w.]+?)(\(\))?`", lambda m: m.group(1), doc)
    doc = re.sub(r"``(.+?)``", r"\1", " ".join(doc.split()))
    first = doc.split(" ", 1)[0]
    word = first[1:].replace("-", "")
    return doc[:1].lower() + doc[1:] if word.isalpha() and word.islower() else doc


def _number(value) -> str:
    """A default as --help shows it: 80 rather than 80.0, 1e-05 rather than 1.0000000000000001e-05."""
    return f"{value:g}" if isinstance(value, float) else str(value)


def config_from_args(cls: type, args: argparse.Namespace, **given):
    """The config dataclass ``cls`` of a command's parsed options (:func:`add_config_options`), ``given``
    replacing or adding fields; an option left at ``None`` takes the dataclass's default."""
    values = {f.name: getattr(args, f.name) for f in fields(cls) if getattr(args, f.name, None) is not None}
    return cls(**{**values, **given})


def options_table(parser: argparse.ArgumentParser) -> str:
    """A command's options as the markdown table of its docs page: option, type, default, meaning (its --help).

    The pages carry these tables after a ``<!-- options: agninav COMMAND -->`` line, up to the next blank line;
    ``scripts/docs_options.py`` writes them and ``tests/test_docs.py`` checks them, so that a page says what the
    parser does.
    """
    rows = [("option", "type", "default", "meaning"), ("---",) * 4]
    for action in parser._actions:
        if not action.option_strings or action.dest in ("help", "verbose"):
            continue
        names = [f"`{n}`" for n in action.option_strings]
        if action.nargs != 0:
            metavar = action.metavar or (
                "{" + ",".join(action.choices) + "}" if action.choices else action.dest.upper()
            )
            names[0] = f"`{action.option_strings[0]} {metavar}`"
        meaning = re.sub(r" \(default [^()]*\)$", "", (action.help or "").replace("%%", "%"))
        rows.append((", ".join(names), _type_name(action), _default_text(action), meaning))
    return "\n".join("| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |" for row in rows)


def _type_name(action: argparse.Action) -> str:
    if action.nargs == 0:
        return "flag"
    if action.choices:
        return "choice"
    names = {int: "int", float: "float", floats: "numbers", comma_names: "names"}
    kind = names.get(action.type, "text")
    return f"{kind}, repeatable" if isinstance(action, argparse._AppendAction) else kind


def _default_text(action: argparse.Action) -> str:
    if action.required:
        return "(required)"
    if action.nargs == 0:
        return "off"
    if action.default in (None, "", ()):
        return "-"
    if isinstance(action.default, tuple):
        return ",".join(map(_number, action.default))
    return _number(action.default)


OPTIONS_MARKER = re.compile(r"^<!-- options: agninav ([\w -]+?) -->\n((?:\|.*\n)*)", re.MULTILINE)
"""A docs page's place for a command's options table: the marker line and the table after it."""


def update_option_tables(markdown: str, parser: argparse.ArgumentParser) -> str:
    """``markdown`` with the table after each ``<!-- options: agninav COMMAND -->`` line made by
    :func:`options_table` from ``parser`` (the ``agninav`` parser)."""

    def table(match: re.Match) -> str:
        return f"{match.group(0).splitlines()[0]}\n{options_table(sub_parser(parser, *match.group(1).split()))}\n"

    return OPTIONS_MARKER.sub(table, markdown)


def sub_parser(parser: argparse.ArgumentParser, *words: str) -> argparse.ArgumentParser:
    """The parser of the sub-command ``words`` of ``parser`` (``"planner", "train"``: ``agninav planner train``)."""
    for word in words:
        parser = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[word]
    return parser
