"""The demo page in real Chromium through deploy/nginx.conf (Debian nginx, TLS, a certificate the
test makes): the page loads over https, its websocket over wss, a viewer without the PIN gets
the public status view, the PIN unlocks the full page through the proxy."""

from __future__ import annotations

import shutil
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.browser.conftest import map_colour_pixels, open_page, phase, unlock_with_pin, wait_until
from tests.conftest import need
from tests.integration.mavlink.support import SAFELAND, Procs, wait_for
from tests.integration.security.test_nginx_proxy import certificate, nginx  # noqa: F401
from webui.map_panel import MAP_ANCHOR_ID

pytestmark = pytest.mark.browser
PIN = "8215-3390-7741"


def _listening(port: int) -> bool:
    try:
        socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
    except OSError:
        return False
    return True


@pytest.fixture
def proxied_demo(tmp_path: Path, nginx: tuple[int, int]) -> Iterator[tuple[str, Procs]]:  # noqa: F811
    """`safeland demo` on the proxy's upstream port, behind nginx; its https URL."""
    need(shutil.which("nginx") is not None, "nginx missing (apt-get install nginx)")
    tls_port, upstream = nginx
    procs = Procs(tmp_path)
    procs.start(
        [*SAFELAND, "demo", "--no-browser", "--port", str(upstream), "--behind-proxy"]
        + ["--operator-pin", PIN, "--people", "2"],
        "demo",
    )
    try:
        # until the demo listens nginx answers 502, and a page opened then never shows a phase
        assert wait_for(lambda: _listening(upstream), 90, 0.2), procs.procs[0].output()[-2000:]
        yield f"https://localhost:{tls_port}/", procs
    finally:
        procs.stop_all()


def _has_map(page: Any) -> bool:
    return page.locator(f"div:has(> #{MAP_ANCHOR_ID}) + div img").count() > 0


def test_demo_page_through_the_tls_proxy(
    proxied_demo: tuple[str, Procs],
    browser: Any,
    certificate: Path,  # noqa: F811
) -> None:
    url, procs = proxied_demo
    # the test's own certificate: Chromium is told to accept it, as a browser told to trust it
    ctx = browser.new_context(viewport={"width": 1100, "height": 750}, ignore_https_errors=True)
    try:
        page = ctx.new_page()
        page.set_default_timeout(30_000)
        sockets: list[str] = []
        page.on("websocket", lambda ws: sockets.append(ws.url))
        open_page(page, url)
        assert page.url.startswith("https://")
        assert sockets and all(s.startswith("wss://") for s in sockets), sockets
        # behind the proxy a viewer without the PIN gets the status view: the phase, no map
        assert phase(page) != ""
        time.sleep(2.0)
        assert not _has_map(page), "the map reached a viewer without the PIN"
        unlock_with_pin(page, PIN)
        # a flight that landed while the page came up through the proxy is restarted
        if phase(page) in ("LANDING", "LANDED"):
            page.locator("button:has-text('New landing')").click(timeout=60_000)
        wait_until(lambda: _has_map(page) and map_colour_pixels(page) > 1000, 60, "the map")
        assert PIN not in procs.procs[0].output(), "a PIN given by the operator is never printed"
    finally:
        ctx.close()
