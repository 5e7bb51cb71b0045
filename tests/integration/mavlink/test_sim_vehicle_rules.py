"""The simulated vehicle keeps each autopilot's rules (raw pymavlink on the ground side)."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

from pymavlink.dialects.v20 import ardupilotmega as mav2

from safeland.mavlink.commands import MAV_CMD
from safeland.mavlink.link import open_connection
from safeland.sim.mavlink_vehicle import MavlinkVehicle

from .support import free_udp_port, wait_for


@contextmanager
def sim(autopilot: str) -> Iterator[tuple[MavlinkVehicle, object]]:
    port = free_udp_port()
    veh = MavlinkVehicle(f"udpin:127.0.0.1:{port}", autopilot=autopilot, n_people=0)
    stop = threading.Event()
    t = threading.Thread(target=veh.run, args=(stop,), daemon=True)
    t.start()
    gcs = open_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
    try:
        assert wait_for(lambda: veh._conn is not None, 5.0)  # its socket is bound
        time.sleep(0.05)
        yield veh, gcs
    finally:
        gcs.close()
        stop.set()
        t.join(timeout=5)


def _setpoint(north: float) -> object:
    return mav2.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, 1, 0x0DF8, north, 0.0, -20.0, 0, 0, 0, 0, 0, 0, 0, 0
    )


def _drain(gcs: object, into: list[object]) -> None:
    while (m := gcs.recv_msg()) is not None:  # type: ignore[attr-defined]
        into.append(m)


def test_px4_offboard_needs_a_stream_and_falls_back_to_hold_when_it_stops() -> None:
    with sim("px4") as (veh, gcs):
        got: list[object] = []
        set_offboard = mav2.MAVLink_command_long_message(
            1, 1, MAV_CMD.DO_SET_MODE, 0, 1.0, 6.0, 0, 0, 0, 0, 0
        )
        gcs.mav.send(set_offboard)  # type: ignore[attr-defined]

        def ack_results() -> list[int]:
            _drain(gcs, got)
            return [m.result for m in got if m.get_type() == "COMMAND_ACK"]  # type: ignore[attr-defined]

        assert wait_for(lambda: ack_results() == [1], 3.0)  # TEMPORARILY_REJECTED
        for _ in range(10):  # a 20 Hz stream first
            gcs.mav.send(_setpoint(5.0))  # type: ignore[attr-defined]
            time.sleep(0.05)
        gcs.mav.send(set_offboard)  # type: ignore[attr-defined]
        assert wait_for(lambda: ack_results() == [1, 0], 3.0)  # now ACCEPTED
        assert veh.mode_name == "OFFBOARD"
        t_stop = time.monotonic()  # the stream stops here
        assert wait_for(lambda: veh.mode_name == "AUTO.LOITER", 3.0)
        assert 0.8 <= time.monotonic() - t_stop <= 1.5


def test_ardupilot_ignores_setpoints_outside_guided_and_never_acks_them() -> None:
    with sim("ardupilot") as (veh, gcs):
        got: list[object] = []
        for _ in range(20):
            gcs.mav.send(_setpoint(8.0))  # type: ignore[attr-defined]
            time.sleep(0.05)
        _drain(gcs, got)
        assert veh.mode_name == "LOITER"
        assert abs(float(veh.model.T_world_body[1, 3])) < 0.01  # did not move north
        assert not [m for m in got if m.get_type() == "COMMAND_ACK"]  # type: ignore[attr-defined]
        gcs.mav.send(
            mav2.MAVLink_command_long_message(  # type: ignore[attr-defined]
                1, 1, MAV_CMD.DO_SET_MODE, 0, 1.0, 4.0, 0, 0, 0, 0, 0
            )
        )
        assert wait_for(lambda: veh.mode_name == "GUIDED", 3.0)
        for _ in range(20):
            gcs.mav.send(_setpoint(8.0))  # type: ignore[attr-defined]
            time.sleep(0.05)
        assert wait_for(lambda: float(veh.model.T_world_body[1, 3]) > 0.5, 3.0)
        _drain(gcs, got)
        acks = [m for m in got if m.get_type() == "COMMAND_ACK"]  # type: ignore[attr-defined]
        assert [a.command for a in acks] == [MAV_CMD.DO_SET_MODE]  # the mode change only
