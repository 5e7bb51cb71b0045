"""Real-browser fixtures: Debian chromium driven by Playwright (sync API), servers on loopback.

Under CI=true a missing chromium or Playwright fails the tests; locally they skip with a reason.
Every server a test starts is stopped by its fixture; every wait is bounded.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.conftest import REPO, need

CHROMIUM = os.environ.get("SAFELAND_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
ARTIFACTS = REPO / "artifacts"
PIN = "pin-4321"  # letters and a dash: no port number or stamp in the output can contain it

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """One headless chromium per test module (closed before the next module's own may start:
    two sync Playwright instances cannot run at once in one thread)."""
    need(Path(CHROMIUM).exists(), f"chromium not found at {CHROMIUM} (apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        need(False, "playwright is not installed (pip install playwright)")
        raise
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def new_page(browser: Any) -> Iterator[Callable[[], Any]]:
    """Pages in fresh browser contexts (separate clients); closed after the test."""
    contexts: list[Any] = []

    def make() -> Any:
        ctx = browser.new_context(viewport={"width": 1100, "height": 750})
        contexts.append(ctx)
        page = ctx.new_page()
        page.set_default_timeout(30_000)
        return page

    yield make
    for ctx in contexts:
        ctx.close()


def open_page(page: Any, url: str) -> None:
    """Load the page and wait until the GUI shows a phase from the session."""
    page.goto(url, wait_until="domcontentloaded")
    page.wait_for_function(
        "() => { const e = document.getElementById('sl-phase');"
        " return e && e.dataset.phase && e.dataset.phase.length > 0; }",
        timeout=45_000,
    )


def open_page_3d(page: Any, url: str) -> None:
    """`open_page` with the 3D view forced on (`?view=3d`; software WebGL starts without it),
    waiting until the page has turned it on and the 3D canvas is in the window."""
    open_page(page, url + "?view=3d")
    page.wait_for_function(
        "() => { if (document.documentElement.dataset.slView !== '3d') return false;"
        " const c = document.querySelector('canvas[data-engine]');"
        " const r = c && c.getBoundingClientRect();"
        " return !!r && r.left >= 0 && r.width > 100 && r.height > 100; }",
        timeout=45_000,
    )


def pin_box(page: Any) -> Any:
    """The per-client PIN text box (viser labels it with a sibling, not a <label>)."""
    return page.locator(
        "xpath=//p[normalize-space()='Operator PIN']"
        "/ancestor::div[contains(@class,'mantine-Flex-root')][1]//input"
    )


def unlock_with_pin(page: Any, pin: str) -> None:
    """Type the PIN into a page served by another process, press Unlock and wait for the
    operator's Pause button (the box syncs its value to the server asynchronously)."""
    pin_box(page).fill(pin)
    time.sleep(1.0)
    page.locator("button:has-text('Unlock')").click(timeout=60_000)
    page.locator("button:has-text('Pause')").wait_for(timeout=30_000)


def phase(page: Any) -> str:
    """The phase the page shows."""
    return str(page.locator("#sl-phase").first.get_attribute("data-phase") or "")


def wait_until(cond: Callable[[], bool], timeout_s: float, what: str) -> None:
    """Poll `cond` until true, else fail with `what`."""
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if cond():
            return
        time.sleep(0.1)
    pytest.fail(f"timed out after {timeout_s:.0f} s waiting for {what}")


def canvas_pixels(page: Any) -> np.ndarray:
    """Screenshot of the 3D canvas (three.js marks it data-engine) as an (H, W, 3) uint8 array."""
    import cv2

    png = page.locator("canvas[data-engine]").first.screenshot()
    img = cv2.imdecode(np.frombuffer(png, dtype=np.uint8), cv2.IMREAD_COLOR)
    return np.asarray(img[:, :, ::-1])


def class_colour_pixels(rgb: np.ndarray, tol: int = 12) -> int:
    """Pixels within `tol` of any class colour of the palette except near-greys and black."""
    from safeland.core.classes import PALETTE_RGB

    px = rgb.reshape(-1, 3).astype(np.int16)
    count = 0
    for c in PALETTE_RGB.astype(np.int16):
        if int(c.max()) - int(c.min()) < 40:  # greys look like the background and grid
            continue
        count += int((np.abs(px - c).max(axis=1) <= tol).sum())
    return count


#: A tiny msgpack encoder for forging viser messages from the page (maps, strings, numbers,
#: arrays, booleans, null): what a hostile browser could send over its own websocket.
MSGPACK_JS = r"""
function mpEncode(v) {
  const out = [];
  const te = new TextEncoder();
  function u8(x) { out.push(x & 255); }
  function be(n, x) { for (let i = n - 1; i >= 0; i--) u8(Math.floor(x / 2 ** (8 * i))); }
  function enc(x) {
    if (x === null || x === undefined) { u8(0xc0); }
    else if (x === true) { u8(0xc3); } else if (x === false) { u8(0xc2); }
    else if (typeof x === 'number') {
      if (Number.isInteger(x) && x >= 0 && x < 128) { u8(x); }
      else if (Number.isInteger(x) && x >= 0 && x < 65536) { u8(0xcd); be(2, x); }
      else { u8(0xcb); const b = new DataView(new ArrayBuffer(8)); b.setFloat64(0, x);
             for (let i = 0; i < 8; i++) u8(b.getUint8(i)); }
    } else if (typeof x === 'string') {
      const s = te.encode(x);
      if (s.length < 32) u8(0xa0 | s.length); else { u8(0xd9); u8(s.length); }
      for (const c of s) u8(c);
    } else if (Array.isArray(x)) {
      u8(0x90 | x.length); for (const e of x) enc(e);
    } else {
      const ks = Object.keys(x); u8(0x80 | ks.length);
      for (const k of ks) { enc(k); enc(x[k]); }
    }
  }
  enc(v);
  return new Uint8Array(out);
}
"""


#: viser counts a websocket as a client after its first camera message
CAMERA_MESSAGE = {
    "type": "ViewerCameraMessage",
    "wxyz": [1.0, 0.0, 0.0, 0.0],
    "position": [0.0, 0.0, 60.0],
    "fov": 1.0,
    "near": 0.1,
    "far": 1000.0,
    "image_height": 480,
    "image_width": 640,
    "look_at": [0.0, 0.0, 0.0],
    "up_direction": [0.0, 0.0, 1.0],
}


def map_colour_pixels(page: Any) -> int:
    """Pixels of the page's 2D operator map image within a class colour."""
    import cv2

    from webui.map_panel import MAP_ANCHOR_ID

    png = page.locator(f"div:has(> #{MAP_ANCHOR_ID}) + div img").first.screenshot()
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    return class_colour_pixels(np.asarray(img[:, :, ::-1]))


def forge(page: Any, version: str, messages: list[dict[str, Any]]) -> bool:
    """Open a second websocket from the page and send raw viser messages; True once sent."""
    js = (
        "async ([version, msgs]) => {"
        + MSGPACK_JS
        + """
      const url = location.href.replace(/^http/, 'ws');
      const ws = new WebSocket(url, ['viser-v' + version]);
      await new Promise((ok, bad) => { ws.onopen = ok; ws.onerror = bad;
                    setTimeout(() => bad('websocket did not open in 30 s'), 30000); });
      for (const m of msgs) { ws.send(mpEncode(m)); await new Promise(r => setTimeout(r, 400)); }
      await new Promise(r => setTimeout(r, 1500));
      ws.close();
      return true;
    }"""
    )
    return bool(page.evaluate(js, [version, messages]))
