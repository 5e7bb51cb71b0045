"""`safeland config`: print the effective configuration as TOML."""

from __future__ import annotations

import argparse
import sys

from safeland.core.config import load_config, to_toml


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the `config` command."""
    p = sub.add_parser("config", help="print the effective configuration as TOML")
    p.add_argument("--config", metavar="FILE", help="TOML file over the defaults")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Print the config."""
    cfg = load_config(args.config)
    sys.stdout.write(to_toml(cfg))
    return 0
