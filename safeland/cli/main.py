"""`safeland ...`: the composition root. Turns every `SafelandError` into one line and exit 2."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from safeland import __version__
from safeland.cli.commands import COMMAND_MODULES
from safeland.core.errors import SafelandError

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every registered command."""
    parser = argparse.ArgumentParser(
        prog="safeland",
        description="SafeLand ground station: safe autonomous landing, simulator, replay, live.",
    )
    parser.add_argument("--version", action="version", version=f"safeland {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `safeland` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args.func(args) or 0)
    except SafelandError as err:
        print(f"safeland: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("safeland: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
