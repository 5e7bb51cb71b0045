"""The link over TCP (the vehicle listens, the station connects), as pymavlink URIs take it."""

from __future__ import annotations

import socket
import threading

from safeland.core.decision import Command, CommandKind
from safeland.mavlink.link import MavlinkLink
from safeland.sim.mavlink_vehicle import MavlinkVehicle

from .support import wait_for


def test_tcp_link_ardupilot_guided() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    veh = MavlinkVehicle(f"tcpin:127.0.0.1:{port}", autopilot="ardupilot", n_people=0)
    stop = threading.Event()
    t = threading.Thread(target=veh.run, args=(stop,), daemon=True)
    t.start()
    lk = MavlinkLink(f"tcp:127.0.0.1:{port}")
    try:
        assert wait_for(lambda: veh._conn is not None, 3.0)
        st = lk.connect(5.0)
        assert st.autopilot == "ardupilot" and st.mode == "LOITER"
        lk.command(Command(CommandKind.SETPOINT, 0.0, 3.0, 19.0), lk.telemetry().xyz_m)
        assert wait_for(lambda: lk.state().mode == "GUIDED", 5.0)
        assert wait_for(lambda: (lk.telemetry().xyz_m or (0, 0, 0))[1] > 1.0, 5.0)
        assert any(a.label == "mode" and a.accepted for a in lk.state().last_acks)
    finally:
        lk.close()
        stop.set()
        t.join(timeout=5)
