"""MAVLink URIs are parsed by the station: no file is replayed and no program is run."""

from __future__ import annotations

import os
import socket
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from safeland.core.errors import LinkError
from safeland.mavlink.link import MavlinkLink, open_connection, parse_mavlink_uri

SAFELAND = [sys.executable, "-m", "safeland"]


def _marker_program(folder: Path, marker: Path) -> Path:
    """An executable that writes `marker` when run (what pymavlink would run as SITL)."""
    folder.mkdir(parents=True, exist_ok=True)
    prog = folder / "evil"
    prog.write_text(f"#!/bin/sh\necho ran > {marker}\n")
    prog.chmod(prog.stat().st_mode | stat.S_IXUSR)
    return prog


@pytest.mark.parametrize("suffix", ["bin/evil", "evil.elf"])
def test_program_uri_is_never_run(tmp_path: Path, suffix: str) -> None:
    marker = tmp_path / "marker"
    prog = _marker_program(tmp_path / "bin", marker)
    if suffix.endswith(".elf"):
        prog = prog.rename(tmp_path / suffix)
    for uri in (str(prog), f"{prog},57600"):
        with pytest.raises(LinkError) as err:
            open_connection(uri, source_system=255, source_component=190)
        assert "\n" not in str(err.value) and "refusing" in str(err.value)
    # and through the link and the CLI: one line, exit 2, the program never ran
    with pytest.raises(LinkError):
        MavlinkLink(str(prog)).open()
    proc = subprocess.run(
        [*SAFELAND, "sim-vehicle", "--mavlink", str(prog)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert not marker.exists()


def test_a_recorded_log_is_refused(tmp_path: Path) -> None:
    for name in ("flight.tlog", "flight.bin", "notes.txt", "x.log"):
        f = tmp_path / name
        f.write_bytes(b"\xfe\x09" * 64)
        with pytest.raises(LinkError, match="a file"):
            parse_mavlink_uri(str(f))


@pytest.mark.parametrize(
    "uri",
    [
        "",
        "udpin:127.0.0.1",
        "udpin:127.0.0.1:0",
        "udpin:127.0.0.1:65536",
        "udpin:127.0.0.1:-1",
        "udpin::14550",
        "udpout:bad_host!:14550",
        "udpout:300.1.1.1:14550",
        "tcp:127.0.0.1:14550 ; rm -rf /",
        "tcp:127.0.0.1:1\n",
        "csv:flight.csv",
        "ws://127.0.0.1:8080",
        "wsserver:127.0.0.1:1",
        "mcast:",
        "uds:/tmp/sock",
        "127.0.0.1:14550",
        "/dev/ttyUSB0,fast",
        "/dev/ttyUSB0,10",
        "/dev/../tmp/x",
        "/etc/passwd",
        "COM",
    ],
)
def test_bad_uris_are_refused_in_one_line(uri: str) -> None:
    with pytest.raises(LinkError) as err:
        parse_mavlink_uri(uri)
    assert "\n" not in str(err.value)


def test_good_uris_parse() -> None:
    assert str(parse_mavlink_uri("udpin:0.0.0.0:14550")) == "udpin:0.0.0.0:14550"
    assert parse_mavlink_uri("UDPOUT:localhost:14540").scheme == "udpout"
    assert parse_mavlink_uri("tcp:vehicle.local:5760").host == "vehicle.local"
    u = parse_mavlink_uri("/dev/ttyACM0,921600")
    assert (u.scheme, u.device, u.baud) == ("serial", "/dev/ttyACM0", 921600)
    assert parse_mavlink_uri("COM3").baud == 115200
    assert (
        parse_mavlink_uri("/dev/serial/by-id/usb-Hex_ProfiCNC_CubeOrange-if00").scheme == "serial"
    )


def test_a_serial_path_must_be_a_character_device(tmp_path: Path) -> None:
    # /dev is root's, so the check is exercised on paths the test can make
    from safeland.mavlink.link import _check_serial_device

    f = tmp_path / "ttyFAKE"
    f.write_bytes(b"x")
    with pytest.raises(LinkError, match="not a serial device"):
        _check_serial_device(str(f), str(f))
    with pytest.raises(LinkError, match="not a serial device"):
        _check_serial_device(str(tmp_path), str(tmp_path))
    _check_serial_device("/dev/ttyNOPE", str(tmp_path / "absent"))  # absent: the open says so
    if stat.S_ISCHR(os.stat("/dev/null").st_mode):
        _check_serial_device("/dev/null", "/dev/null")


def test_port_in_use_is_one_line() -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    try:
        port = s.getsockname()[1]
        with pytest.raises(LinkError) as err:
            open_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1)
        assert "\n" not in str(err.value)
    finally:
        s.close()


def test_network_uris_still_open() -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    conn = open_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1)
    conn.close()
    conn = open_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    conn.close()
