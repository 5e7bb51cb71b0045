"""`safeland sim-vehicle`: the simulated vehicle and its people on MAVLink (PX4 or ArduPilot)."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the `sim-vehicle` command."""
    p = sub.add_parser(
        "sim-vehicle",
        help="a simulated PX4 / ArduPilot vehicle (and its people) on a MAVLink link",
        description="Runs the simulator's kinematic vehicle behind real MAVLink with the chosen "
        "autopilot's rules, until interrupted. Point `safeland live` (or QGroundControl, "
        "MAVProxy) at it.",
    )
    p.add_argument(
        "--mavlink",
        required=True,
        metavar="URI",
        help="pymavlink URI, e.g. udpin:127.0.0.1:14540 (the vehicle listens)",
    )
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    p.add_argument("--seed", type=int, default=0, help="world and people seed")
    p.add_argument("--scene", default="industrial", help="industrial, urban or rural")
    p.add_argument(
        "--people",
        type=int,
        default=3,
        metavar="K",
        help="people in the world; the first one intrudes into the landing zone",
    )
    p.add_argument(
        "--start-alt",
        type=float,
        default=20.0,
        metavar="M",
        help="start height above the origin, metres (airborne, armed, holding)",
    )
    p.add_argument("--mavlink-version", type=int, choices=(1, 2), default=2)
    p.add_argument("--system-id", type=int, default=1)
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="stop after S seconds (default: run until interrupted)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the simulated vehicle until SIGINT / SIGTERM or --duration."""
    from safeland.core.errors import InvalidInputError
    from safeland.sim.mavlink_vehicle import MavlinkVehicle
    from safeland.sim.world import SCENES

    if args.scene not in SCENES:
        raise InvalidInputError(f"sim-vehicle: unknown scene {args.scene!r}; one of {SCENES}")
    if args.people < 0:
        raise InvalidInputError("sim-vehicle: --people must be >= 0")
    if not (0.5 <= args.start_alt <= 500.0):
        raise InvalidInputError("sim-vehicle: --start-alt must be in [0.5, 500] m")
    stop = threading.Event()

    def _stop(_sig: int, _frm: Any) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    veh = MavlinkVehicle(
        args.mavlink,
        autopilot=args.autopilot,
        seed=args.seed,
        scene=args.scene,
        start_alt_m=args.start_alt,
        n_people=args.people,
        system_id=args.system_id,
        mavlink_version=args.mavlink_version,
    )
    veh.open()
    print(
        f"sim-vehicle: {args.autopilot} (system {args.system_id}, MAVLink {args.mavlink_version}) "
        f"on {args.mavlink}, seed {args.seed}, scene {args.scene}, start {args.start_alt:g} m",
        file=sys.stderr,
        flush=True,
    )
    veh.run(stop, duration_s=args.duration)
    print(f"sim-vehicle: stopped; modes {' -> '.join(veh.modes_seen)}", file=sys.stderr)
    for i, person in enumerate(getattr(veh.people, "people", ())):
        for line in getattr(person, "log", ()):
            print(f"sim-vehicle: person {i} ({person.kind}) at {line}", file=sys.stderr)
    return 0
