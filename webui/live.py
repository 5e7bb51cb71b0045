"""The page for `safeland live`: the same ground-station page over a `safeland.drive.live.LiveLoop`.

`safeland live` (the MAVLink command) builds the loop and calls `serve`; the session steps the
loop (each step waits for the next camera frame), the page draws, operator commands go back
through `LiveLoop.submit`. The PIN comes from SAFELAND_OPERATOR_PIN, else one is generated.
"""

from __future__ import annotations

import os
import sys
import threading
import time
import webbrowser
from typing import Any

from safeland.core.config import SafelandConfig
from webui.app import GroundStation, check_bind_host
from webui.gate import OperatorGate, generate_pin
from webui.session import DemoSettings, Session

__all__ = ["serve"]


def serve(
    loop: Any,
    *,
    config: SafelandConfig,
    host: str = "127.0.0.1",
    port: int = 8080,
    open_browser: bool = True,
    stop: threading.Event | None = None,
    max_s: float | None = None,
    pin: str | None = None,
) -> None:
    """Run the live loop behind the page until `stop`, the loop is done, or `max_s`.

    Raises:
        ConfigError: a non-loopback host without an operator PIN.
    """
    given = pin if pin is not None else os.environ.get("SAFELAND_OPERATOR_PIN", "")
    check_bind_host(host, given)
    the_pin = given or generate_pin()
    gate = OperatorGate(the_pin)
    session = Session(
        lambda _settings: loop,
        DemoSettings(),
        config=config,
        gate=gate,
        mode="live",
        paced=False,
        # the live loop records frames and decisions; the session adds operator commands
        recorder_factory=lambda _n: getattr(loop, "recorder", None),
        record_ticks=False,
    )
    stop = stop or threading.Event()
    loop.start()
    station: GroundStation | None = None
    try:
        session.start()
        station = GroundStation(session, gate, host=host, port=port, title="live")
        station.start()
        print(f"safeland live: page at {station.url}", file=sys.stderr, flush=True)
        if given:
            print("safeland live: operator PIN set (SAFELAND_OPERATOR_PIN)", file=sys.stderr)
        else:
            print(
                f"safeland live: operator PIN {the_pin} (generated; set SAFELAND_OPERATOR_PIN)",
                file=sys.stderr,
                flush=True,
            )
        if open_browser:
            threading.Thread(target=webbrowser.open, args=(station.url,), daemon=True).start()
        t_end = float("inf") if max_s is None else time.monotonic() + max_s
        while not stop.is_set() and not loop.done and time.monotonic() < t_end:
            stop.wait(0.25)
    except KeyboardInterrupt:
        print("safeland live: stopping", file=sys.stderr)
    finally:
        if station is not None:
            station.stop()
        session.stop()
        loop.stop()
