"""`safeland serve [--data DIR]`: the review server (flight library, upload, compare, fleet)."""

from __future__ import annotations

import argparse
import os
import sys

from safeland.core.errors import ConfigError


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the `serve` command."""
    p = sub.add_parser(
        "serve",
        help="review server: every flight under DIR in the browser, upload, compare, fleet report",
        description="A page listing every flight under DIR (recordings, autopilot logs, campaign "
        "RESULTS.json) from an incremental SQLite index (DIR/.safeland-library.sqlite); upload "
        "flights from the browser (checked with the same readers, stored under DIR/uploads with "
        "a generated name), open one (replay, telemetry review, campaign report), compare two "
        "or more, and the fleet report.",
    )
    p.add_argument("--data", metavar="DIR", default="flights", help="library folder (created)")
    p.add_argument("--host", default="127.0.0.1", help="bind address (default loopback only)")
    p.add_argument("--port", type=int, default=8080, help="port (0 = any free port)")
    p.add_argument(
        "--max-upload-mb", type=float, default=512.0, help="upload size limit, MB (default 512)"
    )
    p.add_argument(
        "--upload-token",
        metavar="T",
        help="uploads need this token (or SAFELAND_UPLOAD_TOKEN); required on a non-loopback host",
    )
    p.add_argument(
        "--rescan-s", type=float, default=30.0, help="rescan DIR this often, s (0: on request)"
    )
    p.add_argument(
        "--behind-proxy",
        action="store_true",
        help="the page sits behind a TLS reverse proxy (deploy/nginx.conf): allow a "
        "non-loopback --host",
    )
    p.add_argument("--no-browser", action="store_true", help="do not open a browser")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Serve the library until Ctrl-C."""
    if not 0 <= args.port <= 65535:
        raise ConfigError(f"--port: must be in 0..65535, got {args.port}")
    if not 0 <= args.rescan_s <= 86_400:
        raise ConfigError(f"--rescan-s: must be in 0..86400, got {args.rescan_s}")
    token = args.upload_token or os.environ.get("SAFELAND_UPLOAD_TOKEN", "")
    from webui.library import build_library, check_upload_host
    from webui.network import NetworkPolicy, set_default_policy

    # before anything binds or reads
    check_upload_host(args.host, token, behind_proxy=args.behind_proxy)
    set_default_policy(NetworkPolicy(behind_proxy=args.behind_proxy))
    from webui.demo import serve_forever

    app = build_library(
        args.data,
        host=args.host,
        port=args.port,
        max_upload_mb=args.max_upload_mb,
        upload_token=token,
        rescan_s=args.rescan_s,
        log=lambda line: print(line, file=sys.stderr, flush=True),
    )
    note = f"safeland: library {args.data}" + (" (uploads need the token)" if token else "")
    return serve_forever(app, open_browser=not args.no_browser, announce=note)  # type: ignore[arg-type]
