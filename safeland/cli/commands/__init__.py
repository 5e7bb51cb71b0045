"""CLI subcommands, one module each; every module exposes `register(subparsers)`.

Add a module here to add a command; `safeland.cli.main` imports them in this order. Modules
keep heavy imports inside their handlers so `safeland --help` stays fast.
"""

from __future__ import annotations

COMMAND_MODULES: tuple[str, ...] = (
    "safeland.cli.commands.config_cmd",
    "safeland.cli.commands.bench_cmd",
    "safeland.cli.commands.sim_cmd",
    "safeland.cli.commands.campaign_cmd",
    "safeland.cli.commands.demo_cmd",
    "safeland.cli.commands.segmentation_cmd",
    "safeland.cli.commands.process_cmd",
    "safeland.cli.commands.live_cmd",
    "safeland.cli.commands.sim_vehicle_cmd",
    "safeland.cli.commands.report_cmd",
    "safeland.cli.commands.export_rerun_cmd",
    "safeland.cli.commands.serve_cmd",
)
