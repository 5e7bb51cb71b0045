"""Bad input on a real UDP link (pymavlink on both sides, 127.0.0.1): garbage, bad CRCs,
MAVLink 1, unknown ids, a second GCS, NaN / out-of-range telemetry, a vehicle that never answers."""

from __future__ import annotations

import math
import os
import socket
import struct
import subprocess
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav2

from safeland.core.decision import Command, CommandKind
from safeland.core.errors import LinkError
from safeland.mavlink.commands import MAV_CMD, CommandLong
from safeland.mavlink.link import MavlinkLink, open_connection
from safeland.sim.mavlink_vehicle import MavlinkVehicle

from .support import SAFELAND, free_udp_port, wait_for


@contextmanager
def vehicle(uri: str, **kw: object) -> Iterator[MavlinkVehicle]:
    """A simulated vehicle in a thread (no people), always stopped."""
    veh = MavlinkVehicle(uri, n_people=0, **kw)  # type: ignore[arg-type]
    stop = threading.Event()
    t = threading.Thread(target=veh.run, args=(stop,), daemon=True)
    t.start()
    try:
        yield veh
    finally:
        stop.set()
        t.join(timeout=5)


@contextmanager
def link(uri: str, **kw: object) -> Iterator[MavlinkLink]:
    lk = MavlinkLink(uri, **kw)  # type: ignore[arg-type]
    try:
        yield lk
    finally:
        lk.close()


def _bad_crc_heartbeat(seq: int) -> bytes:
    m = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
    m.seq = seq
    buf = bytearray(mav2.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(m))
    buf[-1] ^= 0x5A  # corrupt the checksum
    return bytes(buf)


def test_garbage_and_bad_crc_are_counted_and_ignored() -> None:
    port = free_udp_port()
    with vehicle(f"udpout:127.0.0.1:{port}"), link(f"udpin:127.0.0.1:{port}") as lk:
        lk.connect(5.0)
        inj = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rng = np.random.default_rng(1)
        garbage_bytes = 0
        for i in range(30):
            junk = bytes(b for b in rng.integers(0, 256, 64).tolist() if b not in (0xFD, 0xFE))
            garbage_bytes += len(junk)
            inj.sendto(junk, ("127.0.0.1", port))
            inj.sendto(_bad_crc_heartbeat(i), ("127.0.0.1", port))
        inj.close()
        assert wait_for(lambda: lk.state().bad_crc >= 30, 3.0)
        st = lk.state()
        assert st.bad_crc == 30
        assert st.garbage == 30 and st.garbage_bytes == garbage_bytes
        # the link is still fine: fresh telemetry, commands still answered
        assert st.connected and lk.telemetry().T_world_body is not None
        lk.send_command_long(
            CommandLong(
                MAV_CMD.SET_MESSAGE_INTERVAL, (32.0, 50_000.0, 0, 0, 0, 0, 0), label="probe"
            )
        )
        assert wait_for(lambda: any(a.label == "probe" for a in lk.state().last_acks), 3.0)
        assert [a for a in lk.state().last_acks if a.label == "probe"][0].accepted


def test_mavlink1_vehicle_is_understood_and_answered_in_mavlink1() -> None:
    port = free_udp_port()
    with (
        vehicle(f"udpin:127.0.0.1:{port}", mavlink_version=1) as veh,
        link(f"udpout:127.0.0.1:{port}") as lk,
    ):
        st = lk.connect(5.0)
        assert st.mavlink_version == 1 and st.autopilot == "px4"
        time.sleep(0.1)
        veh.rx_versions.clear()  # before the first HEARTBEAT the GCS speaks MAVLink 2
        lk.command(Command(CommandKind.SETPOINT, 2.0, 0.0, 19.0), lk.telemetry().xyz_m)
        assert wait_for(lambda: lk.state().mode == "OFFBOARD", 5.0)
        assert veh.rx_versions == {1}
        assert wait_for(lambda: (lk.telemetry().xyz_m or (0, 0, 0))[0] > 0.5, 5.0)


def test_unknown_message_ids_are_ignored() -> None:
    port = free_udp_port()
    with vehicle(f"udpout:127.0.0.1:{port}"), link(f"udpin:127.0.0.1:{port}") as lk:
        lk.connect(5.0)
        inj = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for seq in range(5):
            payload = bytes(range(12))
            msgid = 0xABCDE  # not in any dialect
            hdr = struct.pack(
                "<BBBBBBBHB", 0xFD, len(payload), 0, 0, seq, 1, 1, msgid & 0xFFFF, msgid >> 16
            )
            inj.sendto(hdr + payload + b"\x00\x00", ("127.0.0.1", port))
        inj.close()
        assert wait_for(lambda: lk.state().unknown >= 5, 3.0)
        assert lk.state().connected


def test_second_gcs_on_the_link_is_not_the_vehicle_and_its_acks_are_not_ours() -> None:
    port = free_udp_port()
    with vehicle(f"udpin:127.0.0.1:{port}"):
        other = open_connection(f"udpout:127.0.0.1:{port}", source_system=254, source_component=190)
        stop = threading.Event()
        lk_ref: list[MavlinkLink] = []

        def other_gcs() -> None:
            n = 0
            while not stop.is_set():
                other.mav.send(mav2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
                # ask the vehicle for AUTO.LOITER: accepted, and the ACK goes to every client
                other.mav.send(
                    mav2.MAVLink_command_long_message(
                        1, 1, MAV_CMD.DO_SET_MODE, 0, 1.0, 4.0, 3.0, 0, 0, 0, 0
                    )
                )
                conn = lk_ref[0]._conn if lk_ref else None
                try:
                    ours = conn.port.getsockname()[1] if conn is not None else 0
                    if ours:  # its heartbeats also reach our socket, as on a shared radio link
                        other.port.sendto(
                            mav2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(other.mav),
                            ("127.0.0.1", ours),
                        )
                except OSError:  # our link closed at the end of the test
                    break
                n += 1
                time.sleep(0.05)
                while other.recv_msg() is not None:
                    pass

        t = threading.Thread(target=other_gcs, daemon=True)
        t.start()
        try:
            with link(f"udpout:127.0.0.1:{port}") as lk:
                lk_ref.append(lk)
                st = lk.connect(5.0)
                assert st.autopilot == "px4" and st.system_id == 1
                # OFFBOARD without a setpoint stream: the vehicle rejects OUR request, while it
                # accepts the other GCS's mode changes; the rejection must be what we record
                lk.send_command_long(
                    CommandLong(
                        MAV_CMD.DO_SET_MODE, (1.0, 6.0, 0, 0, 0, 0, 0), label="offboard-probe"
                    )
                )
                assert wait_for(
                    lambda: any(a.label == "offboard-probe" for a in lk.state().last_acks), 4.0
                )
                rec = [a for a in lk.state().last_acks if a.label == "offboard-probe"][0]
                assert rec.result_name == "TEMPORARILY_REJECTED"
                # the other GCS's heartbeats reach our socket every 50 ms: wait, do not race
                assert wait_for(lambda: lk.state().foreign > 0, 4.0)
                assert lk.state().autopilot == "px4"
        finally:
            stop.set()
            t.join(timeout=5)
            other.close()


def test_nan_and_out_of_range_telemetry_gives_no_pose_and_no_agl() -> None:
    port = free_udp_port()
    veh = open_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1)
    stop = threading.Event()
    phase = {"bad": True}

    def fake_vehicle() -> None:
        t0 = time.monotonic()
        while not stop.is_set():
            ms = int((time.monotonic() - t0) * 1000)
            veh.mav.send(mav2.MAVLink_heartbeat_message(2, 12, 129, 0, 4, 3))
            if phase["bad"]:
                veh.mav.send(
                    mav2.MAVLink_local_position_ned_message(ms, math.nan, 0.0, -10.0, 0.0, 0.0, 0.0)
                )
                veh.mav.send(
                    mav2.MAVLink_local_position_ned_message(ms, 1e7, 0.0, -10.0, 0.0, 0.0, 0.0)
                )
                veh.mav.send(
                    mav2.MAVLink_attitude_quaternion_message(
                        ms, 3.0, 0.0, 0.0, 0.0, 0, 0, 0, [0, 0, 0, 0]
                    )
                )
                veh.mav.send(
                    mav2.MAVLink_distance_sensor_message(ms, 20, 4000, 5000, 0, 0, 25, 255)
                )  # beyond max_distance
                veh.mav.send(mav2.MAVLink_altitude_message(ms * 1000, 0, 0, 0, 0, 0, math.nan))
            else:
                veh.mav.send(
                    mav2.MAVLink_local_position_ned_message(ms, 1.0, 2.0, -10.0, 0.0, 0.0, 0.0)
                )
                veh.mav.send(
                    mav2.MAVLink_attitude_quaternion_message(
                        ms, 1.0, 0.0, 0.0, 0.0, 0, 0, 0, [0, 0, 0, 0]
                    )
                )
                veh.mav.send(
                    mav2.MAVLink_distance_sensor_message(ms, 20, 4000, 1000, 0, 0, 25, 255)
                )
            while veh.recv_msg() is not None:
                pass
            time.sleep(0.03)

    t = threading.Thread(target=fake_vehicle, daemon=True)
    t.start()
    try:
        with link(f"udpout:127.0.0.1:{port}") as lk:
            lk.open()
            assert wait_for(lambda: lk.state().rejected_telemetry > 20, 5.0)
            tel = lk.telemetry()
            assert tel.T_world_body is None and tel.agl_m is None
            # the link itself is up (messages arrive); it is the data that is unusable
            assert lk.state().status == "connected"
            phase["bad"] = False
            assert wait_for(lambda: lk.telemetry().T_world_body is not None, 3.0)
            tel = lk.telemetry()
            assert tel.xyz_m == pytest.approx((2.0, 1.0, 10.0))  # NED (1, 2, -10) -> ENU
            assert tel.agl_m == pytest.approx(10.0) and tel.agl_source == "distance_sensor"
    finally:
        stop.set()
        t.join(timeout=5)
        veh.close()


def test_vehicle_that_never_answers_is_a_clear_error() -> None:
    port = free_udp_port()
    t0 = time.monotonic()
    with (
        pytest.raises(LinkError, match="no autopilot HEARTBEAT"),
        link(f"udpin:127.0.0.1:{port}") as lk,
    ):
        lk.connect(1.0)
    assert time.monotonic() - t0 < 4.0


@pytest.mark.parametrize("uri_kind", ["udpin", "udpout"])
def test_cli_exits_2_with_one_line_when_nobody_answers(uri_kind: str) -> None:
    port = free_udp_port()
    r = subprocess.run(
        [
            *SAFELAND,
            "live",
            "--mavlink",
            f"{uri_kind}:127.0.0.1:{port}",
            "--camera",
            "sim:",
            "--headless",
            "--connect-timeout",
            "1.5",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ},
    )
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("safeland: error:")]
    assert len(lines) == 1 and "no autopilot HEARTBEAT" in lines[0]
    assert "Traceback" not in r.stderr


def test_cli_exits_2_when_the_vehicle_sends_no_telemetry() -> None:
    port = free_udp_port()
    hb_only = open_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1)
    stop = threading.Event()

    def beat() -> None:
        while not stop.is_set():
            hb_only.mav.send(mav2.MAVLink_heartbeat_message(2, 3, 129, 5, 4, 3))
            while hb_only.recv_msg() is not None:
                pass
            time.sleep(0.2)

    t = threading.Thread(target=beat, daemon=True)
    t.start()
    try:
        r = subprocess.run(
            [
                *SAFELAND,
                "live",
                "--mavlink",
                f"udpout:127.0.0.1:{port}",
                "--camera",
                "sim:",
                "--headless",
                "--connect-timeout",
                "2",
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
    finally:
        stop.set()
        t.join(timeout=5)
        hb_only.close()
    assert r.returncode == 2
    assert "no LOCAL_POSITION_NED" in r.stderr and "Traceback" not in r.stderr


def test_autopilot_mismatch_is_a_clear_error() -> None:
    port = free_udp_port()
    with (
        vehicle(f"udpin:127.0.0.1:{port}"),
        pytest.raises(
            LinkError, match="--autopilot ardupilot but the vehicle's HEARTBEAT says px4"
        ),
        link(f"udpout:127.0.0.1:{port}", autopilot="ardupilot") as lk,
    ):
        lk.connect(5.0)
