"""The reconnect attack on the operator PIN, replayed with a websocket client (no browser)."""

from __future__ import annotations

import time

from tests.integration.security.viser_client import PageClient, station
from webui.gate import OperatorGate
from webui.session import UnlockEvent

PIN = "8215-3390-7741"  # strong enough for a non-loopback page (>= 40 bits)


def test_reconnecting_does_not_reset_the_back_off() -> None:
    gate = OperatorGate(PIN)
    with station(gate) as (st, src):
        sent = 0
        connections = 0
        t_end = time.monotonic() + 4.0
        while time.monotonic() < t_end:  # what the issue measured: 5 guesses, reconnect, repeat
            c = PageClient(st.port)
            connections += 1
            pin_box, unlock = c.find("Operator PIN"), c.find("Unlock")
            for _k in range(5):
                c.send_update(pin_box, {"value": f"{sent:06d}"})
                c.click(unlock)
                sent += 1
            c.pump(0.05)
            c.close()
        time.sleep(0.3)  # let the last callbacks run
        checked = gate.failures_total
        assert connections >= 5 and sent >= 25
        # the first guess, then 1 s, then 2 s later: 3 PINs checked in 4 s, whatever was sent
        assert checked <= 3, (checked, sent, connections)
        assert gate.throttled_total >= sent - checked - 5  # the rest refused unchecked
        assert not gate.unlocked_clients()
        results = [e for e in src.drain() if isinstance(e, UnlockEvent)]
        assert results and all(not e.ok for e in results)
        assert {e.address for e in results} == {"127.0.0.1"}

        # the right PIN, sent while this address waits, is refused too (not even compared) ...
        c = PageClient(st.port)
        c.send_update(c.find("Operator PIN"), {"value": PIN})
        c.click(c.find("Unlock"))
        c.pump(0.3)
        assert not gate.unlocked_clients()
        c.close()


def test_after_the_wait_the_operator_gets_in_and_alerts_were_raised() -> None:
    gate = OperatorGate(PIN, base_backoff_s=0.05, max_backoff_s=0.2, alert_every=3)
    with station(gate) as (st, src):
        c = PageClient(st.port)
        box, unlock = c.find("Operator PIN"), c.find("Unlock")
        for guess in ("1", "2", "3"):
            c.send_update(box, {"value": guess})
            c.click(unlock)
            c.pump(0.3)
        c.close()
        alerts = [e for e in src.drain() if isinstance(e, UnlockEvent) and e.alert]
        assert len(alerts) == 1 and "3 wrong operator PINs" in alerts[0].alert
        c = PageClient(st.port)
        c.send_update(c.find("Operator PIN"), {"value": PIN})
        c.click(c.find("Unlock"))
        c.pump(0.5)
        assert len(gate.unlocked_clients()) == 1
        assert "Abort" in c.labels()  # this browser (only) now has the operator controls
        c.close()
