"""Malformed websocket frames close that client with one log line, no traceback."""

from __future__ import annotations

import pytest
from websockets.exceptions import ConnectionClosed

from tests.integration.security.viser_client import PageClient, station
from webui.gate import OperatorGate


@pytest.mark.parametrize(
    "frame",
    [b"\x00\xff garbage", b"\x81\xa4type\xa7NoSuchMessage", "a text frame", b"\x80"],
)
def test_malformed_frame_closes_that_client_only(
    capfd: pytest.CaptureFixture[str], frame: bytes | str
) -> None:
    with station(OperatorGate("8215-3390-7741")) as (st, _src):
        good = PageClient(st.port)
        good.find("New landing")
        bad = PageClient(st.port)
        bad.find("New landing")
        capfd.readouterr()
        bad.ws.send(frame)
        with pytest.raises(ConnectionClosed) as closed:
            for _ in range(50):
                bad.ws.recv(timeout=0.2)
        assert closed.value.rcvd is not None and closed.value.rcvd.code == 1003
        good.pump(0.3)  # the other client is still served
        good.send_update(good.find("Seed"), {"value": 3})
        good.pump(0.2)
        err = capfd.readouterr().err
        lines = [ln for ln in err.splitlines() if "malformed" in ln]
        assert len(lines) == 1, err
        assert "Traceback" not in err
        good.close()
