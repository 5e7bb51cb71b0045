"""Host / Origin allow-list, a cap on clients, stalled clients dropped, no plain non-loopback."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest
from websockets.exceptions import InvalidStatus

from safeland.core.errors import ConfigError
from tests.integration.security.viser_client import PageClient, station
from webui.gate import OperatorGate
from webui.network import NetworkPolicy

PIN = "8215-3390-7741"


def _status(port: int, headers: dict[str, str]) -> int:
    try:
        PageClient(port, headers=headers).close()
    except InvalidStatus as err:
        return int(err.response.status_code)
    return 101


def test_host_and_origin_allow_list() -> None:
    with station(OperatorGate(PIN)) as (st, _):
        assert _status(st.port, {}) == 101
        assert _status(st.port, {"Origin": f"http://127.0.0.1:{st.port}"}) == 101
        assert _status(st.port, {"Origin": f"http://localhost:{st.port}"}) == 101
        # the issue: Origin http://evil.example and Host evil.example were accepted
        assert _status(st.port, {"Origin": "http://evil.example"}) == 403
        assert _status(st.port, {"Host": "evil.example"}) == 403
        assert _status(st.port, {"Origin": "null"}) == 403
        assert st.gatekeeper.refused == 3
    policy = NetworkPolicy(allowed_hosts=("station.example.org",))
    with station(OperatorGate(PIN), policy=policy) as (st, _):
        assert _status(st.port, {"Origin": "https://station.example.org"}) == 101
        assert _status(st.port, {"Origin": "https://evil.example"}) == 403


def test_plain_http_page_over_the_network_is_refused() -> None:
    from webui.app import check_network_bind

    with pytest.raises(ConfigError, match="behind-proxy"):
        check_network_bind("0.0.0.0", behind_proxy=False)
    check_network_bind("0.0.0.0", behind_proxy=True)
    check_network_bind("127.0.0.1", behind_proxy=False)


def test_max_clients() -> None:
    with station(OperatorGate(PIN), policy=NetworkPolicy(max_clients=2)) as (st, _):
        a, b = PageClient(st.port), PageClient(st.port)
        assert _status(st.port, {}) == 503
        a.close()
        time.sleep(0.3)
        c = PageClient(st.port)  # a slot freed
        b.close()
        c.close()


def _stalled_websocket(port: int) -> socket.socket:
    """A websocket that completes the handshake and then never reads."""
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.connect(("127.0.0.1", port))
    s.sendall(
        (
            f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
            "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
            "Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: viser-v"
            f"{__import__('viser').__version__}\r\n\r\n"
        ).encode()
    )
    head = b""
    while b"\r\n\r\n" not in head:
        head += s.recv(1)
    assert b" 101 " in head.split(b"\r\n")[0], head
    return s


def test_a_client_that_never_reads_is_dropped(capfd: pytest.CaptureFixture[str]) -> None:
    policy = NetworkPolicy(stall_s=1.0, write_limit_bytes=64 * 1024)
    with station(OperatorGate(PIN), policy=policy) as (st, _):
        stalled = _stalled_websocket(st.port)
        reader = PageClient(st.port)
        rng = np.random.default_rng(0)
        t_end = time.monotonic() + 20.0
        while st.gatekeeper.dropped_stalled == 0 and time.monotonic() < t_end:
            pts = rng.random((40_000, 3), dtype=np.float32)  # ~0.5 MB a message
            st.server.scene.add_point_cloud("/flood", points=pts, colors=(255, 0, 0))
            st.server.flush()
            reader.pump(0.05)  # the reading client keeps up
            time.sleep(0.05)
        assert st.gatekeeper.dropped_stalled == 1
        assert "not reading" in capfd.readouterr().err
        reader.pump(0.2)
        reader.close()
        stalled.close()
