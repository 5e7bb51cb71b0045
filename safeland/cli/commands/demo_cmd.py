"""`safeland demo` and `safeland replay FLIGHT`: the ground-station page (webui, lazily)."""

from __future__ import annotations

import argparse
import os
import sys

from safeland.core.errors import ConfigError


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the `demo` and `replay` commands."""
    p = sub.add_parser("demo", help="closed-loop simulated landing in the browser")
    _serve_args(p)
    p.add_argument("--seed", type=int, default=0, help="world and people seed")
    p.add_argument("--people", type=int, default=3, help="number of walking people")
    p.add_argument("--scene", default="", help="procedural scene (default: the first one)")
    p.add_argument("--segmenter", default="truth", help="truth | noisy | model")
    p.add_argument("--no-browser", action="store_true", help="do not open a browser")
    p.add_argument(
        "--operator-pin",
        metavar="PIN",
        help="operator PIN (else SAFELAND_OPERATOR_PIN, else one is generated)",
    )
    p.add_argument("--record", metavar="OUT.mcap", help="record the flight and operator actions")
    p.add_argument("--config", metavar="FILE", help="TOML file over the defaults")
    p.set_defaults(func=run_demo)

    r = sub.add_parser("replay", help="review a recorded flight in the browser")
    r.add_argument("flight", metavar="FLIGHT", help=".mcap file, rosbag2 folder or ROS 1 .bag")
    _serve_args(r)
    r.add_argument("--speed", type=float, default=1.0, help="playback speed (0.25 .. 16)")
    r.add_argument("--config", metavar="FILE", help="TOML file over the defaults")
    r.add_argument("--no-browser", action="store_true", help="do not open a browser")
    r.add_argument(
        "--autopilot-log",
        metavar="LOG",
        help="a ULog / DataFlash / tlog of the same flight: its modes, offboard exits, failsafes, "
        "land detection and messages beside the pipeline's decisions (aligned as report does)",
    )
    r.set_defaults(func=run_replay)


def _serve_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--host", default="127.0.0.1", help="bind address (default loopback only)")
    p.add_argument("--port", type=int, default=8080, help="port (0 = any free port)")
    p.add_argument(
        "--max-clients", type=int, default=16, help="websockets open at once (default 16)"
    )
    p.add_argument(
        "--allow-host",
        action="append",
        default=[],
        metavar="NAME",
        help="a host name accepted in Host / Origin beyond the bind address and localhost",
    )
    p.add_argument(
        "--behind-proxy",
        action="store_true",
        help="the page sits behind a TLS reverse proxy (deploy/nginx.conf): allow a "
        "non-loopback --host and name clients by the proxy's X-Real-IP",
    )
    p.add_argument(
        "--public-view",
        choices=("full", "status", "none"),
        default="status",
        help="what a viewer without the operator PIN is sent when the page is reachable from a "
        "network (non-loopback --host or --behind-proxy): full, status (the phase; no camera, "
        "no positions, no map; the default) or none (the PIN box only)",
    )


def _check_port(host: str, port: int) -> None:
    """Range, and refuse a port in use before any flight is loaded (viser would move on)."""
    if not 0 <= port <= 65535:
        raise ConfigError(f"--port: must be in 0..65535, got {port}")
    from webui.app import check_port_free

    check_port_free(host, port)


def _network(args: argparse.Namespace) -> None:
    """The page's network policy, set once for this process (max clients, hosts, proxy)."""
    from webui.network import NetworkPolicy, set_default_policy

    set_default_policy(
        NetworkPolicy(
            max_clients=args.max_clients,
            allowed_hosts=tuple(args.allow_host),
            behind_proxy=args.behind_proxy,
            public_view=args.public_view,
        )
    )


def run_demo(args: argparse.Namespace) -> int:
    """Serve the closed-loop demo until Ctrl-C."""
    from safeland.core.config import load_config

    _check_port(args.host, args.port)
    _network(args)
    if not 0 <= args.people <= 50:
        raise ConfigError(f"--people: must be in 0..50, got {args.people}")
    from webui.app import check_bind_host
    from webui.demo import build_demo, pin_from, serve_forever
    from webui.session import DemoSettings

    given = args.operator_pin or os.environ.get("SAFELAND_OPERATOR_PIN", "")
    check_bind_host(args.host, given)
    pin, generated = pin_from(args.operator_pin, dict(os.environ))
    cfg = load_config(args.config)
    app = build_demo(
        config=cfg,
        host=args.host,
        port=args.port,
        pin=pin,
        record=args.record,
        settings=DemoSettings(
            seed=args.seed, scene=args.scene, people=args.people, segmenter=args.segmenter
        ),
    )
    note = (
        f"safeland: operator PIN {pin} (generated; set --operator-pin or SAFELAND_OPERATOR_PIN)"
        if generated
        else "safeland: operator PIN set (not printed)"
    )
    return serve_forever(app, open_browser=not args.no_browser, announce=note)


def run_replay(args: argparse.Namespace) -> int:
    """Serve the replay page until Ctrl-C."""
    from safeland.core.config import load_config

    _check_port(args.host, args.port)
    _network(args)
    if not 0.25 <= args.speed <= 16:
        raise ConfigError(f"--speed: must be in 0.25..16, got {args.speed}")
    from webui.app import check_bind_host
    from webui.demo import serve_forever
    from webui.replay import build_replay

    check_bind_host(args.host, "")
    from safeland.recording.sniff import sniff

    if sniff(args.flight).is_log:  # a ULog / DataFlash / tlog: the telemetry review page
        if args.autopilot_log:
            raise ConfigError(
                f"--autopilot-log: {args.flight} is itself an autopilot log; give a camera "
                "recording (.mcap, rosbag2 folder, ROS 1 .bag) as FLIGHT"
            )
        from webui.log_replay import build_log_replay

        log_app = build_log_replay(args.flight, host=args.host, port=args.port, speed=args.speed)
        return serve_forever(log_app, open_browser=not args.no_browser)
    cfg = load_config(args.config)
    autopilot = None
    if args.autopilot_log:  # aligned before the pipeline runs: a refusal comes at once
        from webui.autopilot_panel import AutopilotView

        autopilot = AutopilotView.load(args.flight, args.autopilot_log, cfg)
        name = autopilot.log.path.name
        print(f"autopilot log {name}: {autopilot.alignment.line()}", file=sys.stderr)
        sys.stderr.flush()
    app = build_replay(
        args.flight,
        config=cfg,
        host=args.host,
        port=args.port,
        speed=args.speed,
        autopilot=autopilot,
    )
    return serve_forever(app, open_browser=not args.no_browser)
