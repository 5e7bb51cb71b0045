"""`safeland live`: the ground station on a live MAVLink vehicle and a camera stream."""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
import threading
from pathlib import Path
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the `live` command."""
    p = sub.add_parser(
        "live",
        help="fly a live MAVLink vehicle (PX4 offboard / ArduPilot GUIDED) from a camera stream",
        description="Connects to a PX4 or ArduPilot vehicle over MAVLink, runs the landing "
        "pipeline on the camera stream and commands the vehicle; link loss, camera stalls and "
        "missing AGL hold the descent.",
    )
    p.add_argument(
        "--mavlink",
        required=True,
        metavar="URI",
        help="pymavlink URI: udpin:0.0.0.0:14550, udpout:HOST:PORT, tcp:HOST:PORT, "
        "/dev/ttyACM0,57600",
    )
    p.add_argument(
        "--camera",
        required=True,
        metavar="URI",
        help="device index, video file, rtsp://..., a GStreamer pipeline, or sim: "
        "(renders the simulator's world from the live pose)",
    )
    p.add_argument("--autopilot", choices=("auto", "px4", "ardupilot"), default="auto")
    p.add_argument("--record", metavar="OUT.mcap", help="record the session to MCAP")
    p.add_argument("--headless", action="store_true", help="no web page")
    p.add_argument("--exit-when-landed", action="store_true", help="exit 0 after touchdown")
    p.add_argument("--config", metavar="FILE", help="TOML file over the defaults")
    p.add_argument(
        "--connect-timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="give up (exit 2) when no autopilot answers within S seconds",
    )
    p.add_argument(
        "--max-s",
        type=float,
        default=None,
        metavar="S",
        help="stop after S seconds (exit 1 if --exit-when-landed and not landed)",
    )
    p.add_argument("--json", metavar="OUT.json", help="write the run's figures (latency, rates)")
    p.add_argument("--host", default="127.0.0.1", help="web page host (not --headless)")
    p.add_argument("--port", type=int, default=8080, help="web page port (not --headless)")
    p.add_argument("--no-browser", action="store_true", help="do not open a browser")
    p.set_defaults(func=run)


def _warm_up(cfg: Any) -> None:
    """One throwaway frame through a pipeline, so the map kernels are compiled before the
    first live frame (the first fuse otherwise stalls the loop for a second)."""
    import numpy as np

    from safeland.core.camera import PinholeCamera
    from safeland.core.classes import Cls
    from safeland.core.geometry import make_T
    from safeland.core.pipeline import Frame, LandingPipeline

    cam = PinholeCamera.from_hfov(160, 120, cfg.camera.hfov_deg)
    probs = np.zeros((20, 120, 160), np.float32)
    probs[int(Cls.GRASS)] = 1.0
    pipe = LandingPipeline(cfg)
    for i in range(2):
        pipe.step(
            Frame(
                stamp_ns=i * 100_000_000,
                camera=cam,
                T_world_body=make_T(np.eye(3), [0.3 * i, 0.0, 15.0]),
                agl_m=15.0,
                softmax=probs,
                softmax_camera=cam,
            )
        )


def run(args: argparse.Namespace) -> int:
    """Connect, run the live loop, clean up, report."""
    from safeland.camera.source import open_camera
    from safeland.core.config import load_config
    from safeland.core.errors import InvalidInputError
    from safeland.drive.assembly import build_pipeline
    from safeland.drive.live import LiveLoop, run_headless
    from safeland.mavlink.link import MavlinkLink

    def log(s: str) -> None:
        print(f"safeland live: {s}", file=sys.stderr, flush=True)

    if not (args.connect_timeout > 0):
        raise InvalidInputError("live: --connect-timeout must be positive")
    if Path(args.mavlink).is_file():  # a recorded log is not a link (pymavlink would replay it)
        from safeland.recording.sniff import sniff

        seen = sniff(args.mavlink)
        if seen.is_log:
            what = {"ulog": "PX4 ULog", "tlog": "MAVLink tlog"}.get(seen.kind, "DataFlash")
            raise InvalidInputError(
                f"{args.mavlink} is a recorded log ({what}): review it with "
                f"`safeland replay {args.mavlink}` (or `safeland report`)"
            )
    cfg = load_config(args.config)
    stop = threading.Event()

    def _stop(_sig: int, _frm: Any) -> None:
        stop.set()

    with contextlib.suppress(ValueError):  # not in the main thread (tests calling main())
        signal.signal(signal.SIGTERM, _stop)
    _warm_up(cfg)
    link = MavlinkLink(args.mavlink, autopilot=args.autopilot)
    camera = None
    recorder = None
    tlog = None
    if args.record:  # the raw MAVLink received, beside the MCAP, as QGroundControl writes it
        from safeland.recording.tlog import TlogWriter

        tlog = TlogWriter(Path(args.record).with_suffix(".tlog"))
        link.add_raw_hook(tlog.write)
    try:
        # a bad camera is an error before any vehicle is touched
        if args.camera.startswith("sim:"):
            import safeland.sim  # noqa: F401  (registers the sim: camera scheme)
        camera = open_camera(args.camera, link=link, config=cfg.camera)
        state = link.connect(args.connect_timeout)
        log(
            f"connected: {state.autopilot} system {state.system_id}, mode {state.mode}, "
            f"MAVLink {state.mavlink_version}"
        )
        camera.start()
        # the configured segmenter; a truth-based one needs a camera with truth (sim:)
        pipeline = build_pipeline(cfg, source="live", has_truth=camera.has_truth, log=log)
        if args.record:
            from safeland.recording.recorder import Recorder

            recorder = Recorder(
                args.record,
                metadata={
                    "mode": "live",
                    "mavlink": args.mavlink,
                    "camera": args.camera,
                    "autopilot": state.autopilot,
                },
            )
        loop = LiveLoop(
            link,
            camera,
            pipeline,
            recorder=recorder,
            exit_when_landed=args.exit_when_landed,
            log=log,
        )
        if args.headless:
            stats = run_headless(loop, stop=stop, max_s=args.max_s)
        else:
            from webui.live import serve

            serve(
                loop,
                config=cfg,
                host=args.host,
                port=args.port,
                open_browser=not args.no_browser,
                stop=stop,
                max_s=args.max_s,
            )
            stats = loop.stats()
    finally:
        if camera is not None:
            camera.close()
        link.close()
        if tlog is not None:
            tlog.close()
        if recorder is not None:
            recorder.close()
    final = link.state()
    summary = {"stats": stats.to_json(), "link": final.to_json(), "events": list(loop.events)}
    log(
        f"{stats.frames} frames at {stats.frame_hz:.1f} Hz ({stats.frames_dropped} dropped; "
        f"segmentation p50 {stats.segment_ms_p50:.0f} ms, {stats.segment_cpu_ms_p50:.0f} ms CPU; "
        f"frame->decision p50 {stats.frame_age_ms_p50:.0f} ms; process CPU "
        f"{stats.cpu_cores:.2f} cores); telemetry->decision latency p50 "
        f"{stats.latency_ms_p50:.1f} ms p95 {stats.latency_ms_p95:.1f} ms; "
        f"link losses {stats.link_losses}; bad CRC {final.bad_crc}, garbage {final.garbage}; "
        f"{'landed' if stats.landed else 'not landed'}"
    )
    if args.json:
        out = Path(args.json)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(summary, indent=1, default=str), encoding="utf-8")
    if args.exit_when_landed and not stats.landed:
        log("stopped before touchdown")
        return 1
    return 0
