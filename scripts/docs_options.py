"""Write (or with --check, check) the options tables of the docs pages from the ``agninav`` parser.

A page marks a table with a line ``<!-- options: agninav COMMAND -->``; the table after it is replaced by the
command's options as ``agninav COMMAND --help`` gives them (``agninav.cliargs.options_table``). Run it after
changing an option or a config field's docstring: ``.venv/bin/python scripts/docs_options.py``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from agninav.cli import build_parser
from agninav.cliargs import update_option_tables

PAGES = sorted((Path(__file__).resolve().parents[1] / "docs").glob("*.md"))


def main() -> int:
    cli = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    cli.add_argument("--check", action="store_true", help="only say which pages are out of date (exit 1 if any)")
    args = cli.parse_args()
    parser = build_parser()
    stale = []
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        updated = update_option_tables(text, parser)
        if updated != text:
            stale.append(page.name)
            if not args.check:
                page.write_text(updated, encoding="utf-8")
    verb = "out of date" if args.check else "updated"
    print(f"{verb}: {', '.join(stale)}" if stale else "every options table is up to date")
    return 1 if stale and args.check else 0


if __name__ == "__main__":
    sys.exit(main())
