"""`safeland ...`: the composition root. Turns every `SafelandError` into one line and exit 2.

Bad input never ends in a traceback: argument errors are one line (no usage dump), numeric
options shared by several commands (`--seed`, `--port`, ...) are range-checked here for every
command, and a file the OS refuses (unreadable, a folder, a full disk) or that is not text where
text is expected is one line, exit 2, like a `SafelandError`.
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys
from collections.abc import Sequence
from typing import NoReturn

from safeland import __version__
from safeland.cli.commands import COMMAND_MODULES
from safeland.core.errors import ConfigError, SafelandError

__all__ = ["build_parser", "check_common_args", "main"]

#: option (argparse dest) -> inclusive range; checked for every command that has the option
COMMON_RANGES: dict[str, tuple[float, float]] = {
    "seed": (0, 2**31 - 1),
    "port": (0, 65535),
    "trials": (1, 1_000_000),
    "workers": (1, 1024),
    "frames": (1, 1_000_000),
    "threads": (1, 256),
    "batch": (1, 4096),
    "crop": (16, 8192),
    "sim_images": (0, 10_000_000),
    "system_id": (1, 255),
    "connect_timeout": (0.1, 3600.0),
    "minutes": (0.0, 100_000.0),
}


class _OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (`safeland: error: ...`) and exit 2."""

    def error(self, message: str) -> NoReturn:
        print(f"safeland: error: {self.prog.removeprefix('safeland ')}: {message}", file=sys.stderr)
        sys.exit(2)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every registered command."""
    parser = _OneLineParser(
        prog="safeland",
        description="SafeLand ground station: safe autonomous landing, simulator, replay, live.",
    )
    parser.add_argument("--version", action="version", version=f"safeland {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def _num(v: float) -> str:
    return str(int(v)) if float(v).is_integer() else f"{v:g}"


def check_common_args(args: argparse.Namespace) -> None:
    """Range-check the numeric options several commands share (see `COMMON_RANGES`).

    Raises:
        ConfigError: one line naming the option, e.g. a negative `--seed`.
    """
    for dest, (lo, hi) in COMMON_RANGES.items():
        value = getattr(args, dest, None)
        if value is None or isinstance(value, bool) or not isinstance(value, (int, float)):
            continue
        if not (math.isfinite(value) and lo <= value <= hi):
            flag = "--" + dest.replace("_", "-")
            raise ConfigError(f"{flag}: must be in {_num(lo)}..{_num(hi)}, got {value!r}")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `safeland` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        check_common_args(args)
        return int(args.func(args) or 0)
    except SafelandError as err:
        print(f"safeland: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("safeland: interrupted", file=sys.stderr)
        return 130
    except OSError as err:  # a file or socket the OS refused that no check above named
        where = f"{err.filename}: " if getattr(err, "filename", None) else ""
        print(f"safeland: error: {where}{err.strerror or err}", file=sys.stderr)
        return 2
    except UnicodeDecodeError as err:
        print(f"safeland: error: not UTF-8 text where text was expected ({err})", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
