"""CLI subcommands, one module each; every module exposes `register(subparsers)`.

Add a module here to add a command; `safeland.cli` imports them in this order. Modules keep heavy
imports inside their handlers so `safeland --help` stays fast.
"""

from __future__ import annotations

COMMAND_MODULES: tuple[str, ...] = (
    "safeland.commands.config_cmd",
    "safeland.commands.bench_cmd",
    "safeland.commands.sim_cmd",
    "safeland.commands.campaign_cmd",
    "safeland.commands.demo_cmd",
    "safeland.commands.segmentation_cmd",
    "safeland.commands.process_cmd",
    "safeland.commands.live_cmd",
    "safeland.commands.sim_vehicle_cmd",
    "safeland.commands.report_cmd",
    "safeland.commands.export_rerun_cmd",
)
