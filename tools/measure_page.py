"""Measure the page's figures in real browsers: update rate, pipeline-to-browser latency,
bandwidth per client, and the pipeline rate with and without browsers connected.

    .venv/bin/python -m tools.measure_page --browsers 3 --seconds 20 --json out.json

How: a demo runs in this process. Each snapshot carries `wall_ns` (time.time_ns() when the
pipeline finished the frame); the page shows it in `#sl-stamp`, drawn in the same atomic viser
update as the map image. In each headless chromium page a MutationObserver notes Date.now() when
the stamp changes (same machine clock), so latency = arrival - wall_ns; it also notes when the
page has decoded each new map PNG into its texture (`map_decoded_ms_*`: what the 3D view shows
on its next frame), and when the 2D operator map's new image is decoded in its `<img>` and the
next animation frame (its paint) has come (`map2d_ms_*`: decision to pixels). Bandwidth: the
bytes the server sent on each page's websocket (Linux `ss -ti`, bytes acknowledged). The pipeline
rate is the session's frames per second of wall-clock time: with no browser, with N stalled
websocket clients that never read, and with N browsers connected.

Per page it also reports the main thread's long tasks (> 50 ms; `main_thread_long_task_frac` is
their share of the wall clock), the 3D canvas's backing size (`canvas_px`; viser lowers the
pixel ratio when frames are slow) and the page's WebGL draw calls per second
(`webgl_draws_per_s`: 0 while the 3D view is off). Under software WebGL each 3D frame is one
such task: a fraction near 1 means the page is bound by drawing, not by the data path.
`--view auto` (the default) measures the page as a browser gets it: a software-rendered one starts
with the 3D view off (`view` and `webgl_renderer` per page say what it found); `--view 3d` forces
it on (`?view=3d`). `--view auto,3d` measures one after the other on the same demo (fresh pages
for each, one set at a time) and sums each up under `by_view`:

    .venv/bin/python -m tools.measure_page --browsers 1 --seconds 20 --view auto,3d
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from webui.demo import build_demo, demo_choices
from webui.session import DemoSettings, NewLanding

CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]

_OBSERVER_JS = """() => {
  window.__sl = [];
  const seen = new Set();
  const note = () => {
    const e = document.getElementById('sl-stamp');
    if (!e) return;
    const seq = e.dataset.seq;
    if (seen.has(seq)) return;
    seen.add(seq);
    window.__sl.push([Date.now(), Number(seq), Number(e.dataset.wallNs)]);
  };
  new MutationObserver(note).observe(document.body, {subtree: true, childList: true});
  note();
  // The map itself: viser decodes the map PNG (the only PNG on the page) from a blob URL into
  // a texture. Note when each decode finishes, tagged with the stamp shown when the URL was made.
  window.__slmap = [];
  // WebGL draw calls (three.js calls them through the prototype each time): none while the
  // 3D view is hidden, since viser then stops rendering.
  window.__sldraws = 0;
  for (const C of [WebGLRenderingContext, WebGL2RenderingContext]) {
    for (const f of ['drawArrays', 'drawElements', 'drawArraysInstanced',
                     'drawElementsInstanced', 'drawRangeElements']) {
      const o = C.prototype[f];
      if (!o) continue;
      C.prototype[f] = function (...a) { window.__sldraws++; return o.apply(this, a); };
    }
  }
  // Main-thread tasks over 50 ms (a software-rendered 3D frame blocks the thread this way).
  window.__sllt = [];
  new PerformanceObserver((list) => {
    for (const e of list.getEntries()) window.__sllt.push(e.duration);
  }).observe({entryTypes: ['longtask']});
  const tags = new Map();
  // The 2D map: the <img> that follows the map anchor in the panel (any image blob may be it).
  window.__slmap2d = [];
  const tags2d = new Map();
  const mapImg = () => document.querySelector('div:has(> #sl-map2d-anchor) + div img');
  const createURL = URL.createObjectURL.bind(URL);
  URL.createObjectURL = (obj) => {
    const url = createURL(obj);
    const e = document.getElementById('sl-stamp');
    if (obj && obj.type === 'image/png' && e) {
      tags.set(url, [Number(e.dataset.seq), Number(e.dataset.wallNs)]);
    }
    if (obj && String(obj.type).startsWith('image/') && e) {
      tags2d.set(url, [Number(e.dataset.seq), Number(e.dataset.wallNs)]);
      if (tags2d.size > 200) tags2d.delete(tags2d.keys().next().value);
    }
    return url;
  };
  const src = Object.getOwnPropertyDescriptor(HTMLImageElement.prototype, 'src');
  Object.defineProperty(HTMLImageElement.prototype, 'src', {
    configurable: true,
    get() { return src.get.call(this); },
    set(v) {
      const tag = tags.get(v);
      if (tag) {
        tags.delete(v);
        this.addEventListener('load', () => {
          const m = mapImg();  // a PNG of the 2D map is not the 3D map's texture
          if (!(m && m.src === v)) window.__slmap.push([Date.now(), tag[0], tag[1]]);
        }, {once: true});
      }
      src.set.call(this, v);
    },
  });
  // When the 2D map's <img> gets a new image: decoded, then the next animation frame (the
  // paint that shows it): "pixels", tagged with the stamp shown when its blob URL was made.
  new MutationObserver((muts) => {
    const m = mapImg();
    if (!m) return;
    for (const mu of muts) {
      if (mu.target !== m) continue;
      const tag = tags2d.get(m.src);
      if (!tag) continue;
      tags2d.delete(m.src);
      m.decode().then(() => requestAnimationFrame(
        () => window.__slmap2d.push([Date.now(), tag[0], tag[1]]))).catch(() => {});
    }
  }).observe(document.body, {subtree: true, attributes: true, attributeFilter: ['src']});
}"""


_RESET_JS = (
    "() => { window.__sl = []; window.__slmap = []; window.__slmap2d = []; window.__sllt = [];"
    " window.__sldraws = 0; }"
)


def _tcp_bytes_sent(port: int) -> dict[str, int]:
    """Bytes the server acknowledged-sent per peer on `port` (Linux `ss -ti`), {} without ss."""
    import re
    import subprocess

    try:
        out = subprocess.run(
            ["ss", "-tinH", "state", "established", f"( sport = :{port} )"],
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        ).stdout
    except (OSError, subprocess.TimeoutExpired):
        return {}
    res: dict[str, int] = {}
    peer = None
    for line in out.splitlines():
        if not line.startswith((" ", "\t")):
            parts = line.split()
            peer = parts[3] if len(parts) >= 4 else None
            continue
        m = re.search(r"bytes_acked:(\d+)", line)
        if peer and m:
            res[peer] = int(m.group(1))
    return res


def _rate(times: list[float], t0: float, t1: float) -> float:
    n = sum(1 for t in times if t0 <= t <= t1)
    return n / (t1 - t0) if t1 > t0 else 0.0


def _stalled_clients(port: int, n: int, stop: threading.Event) -> threading.Thread:
    """`n` websocket clients that connect as viser clients and then never read (a browser that
    froze or vanished without closing): the server must not slow the pipeline for them."""
    import asyncio

    import msgspec
    import viser
    import websockets

    camera = {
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

    async def one() -> None:
        async with websockets.connect(
            f"ws://127.0.0.1:{port}/",
            subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
            max_queue=1,
            max_size=None,
            close_timeout=1.0,  # the server's reply to our close waits behind what we never read
        ) as ws:
            await ws.send(msgspec.msgpack.encode(camera))
            while not stop.is_set():  # never recv(): the TCP window fills and stays full
                await asyncio.sleep(0.2)

    async def all_() -> None:
        await asyncio.gather(*(one() for _ in range(n)))

    t = threading.Thread(target=lambda: asyncio.run(all_()), daemon=True)
    t.start()
    return t


def _pct(v: list[float], q: float) -> float | None:
    return float(np.percentile(v, q)) if v else None


def _measure_pages(
    app: Any,
    b: Any,
    view: str,
    browsers: int,
    seconds: float,
    viewport: tuple[int, int],
    hide_3d: bool,
    clients: list[dict[str, Any]],
) -> tuple[float, float]:
    """Open `browsers` pages with `view`, measure them for `seconds`, append one row per page
    to `clients`, close them; returns the (monotonic) start and end of the measurement."""
    contexts: list[Any] = []
    pages: list[Any] = []
    for _ in range(browsers):
        ctx = b.new_context(viewport={"width": viewport[0], "height": viewport[1]})
        contexts.append(ctx)
        page = ctx.new_page()
        query = "" if view == "auto" else f"?view={view}"
        page.goto(app.station.url + query, wait_until="domcontentloaded")
        # attached, not "visible": the stamp is replaced 10 times a second (a page can take a
        # minute to come up on a loaded 2-core machine)
        page.wait_for_selector("#sl-stamp", state="attached", timeout=180_000)
        # the page's own decision about the 3D view (read from its WebGL renderer)
        page.wait_for_function("() => !!document.documentElement.dataset.slView", timeout=180_000)
        if hide_3d:  # diagnosis: the canvas hidden, the 3D view still drawn into it
            page.add_style_tag(content="canvas { display: none !important; }")
        page.evaluate(_OBSERVER_JS)
        pages.append(page)
    print(f"measure_page: view {view}: {len(pages)} page(s) up, measuring", file=sys.stderr)
    time.sleep(2.0)
    for page in pages:
        page.evaluate(_RESET_JS)
    tcp0 = _tcp_bytes_sent(app.station.port)
    w0 = time.time()
    t2 = time.monotonic()
    time.sleep(seconds)
    t3 = time.monotonic()
    w1 = time.time()
    tcp1 = _tcp_bytes_sent(app.station.port)
    sent = sorted((tcp1[k] - tcp0.get(k, 0) for k in tcp1), reverse=True)[
        : len(pages)
    ]  # the websockets (the HTTP connections carry almost nothing)
    rows_out = []
    for page in pages:
        rows = page.evaluate("() => window.__sl")
        lat = [arr - wall / 1e6 for arr, _seq, wall in rows]
        maps = page.evaluate("() => window.__slmap")
        map_lat = [arr - wall / 1e6 for arr, _seq, wall in maps]
        maps2d = page.evaluate("() => window.__slmap2d")
        map2d_lat = [arr - wall / 1e6 for arr, _seq, wall in maps2d]
        shown = page.evaluate(
            "() => [document.documentElement.dataset.slView || null,"
            " document.documentElement.dataset.slRenderer || null]"
        )
        long_ms = page.evaluate("() => window.__sllt")
        draws = int(page.evaluate("() => window.__sldraws"))
        # the 3D canvas's backing size: viser lowers its pixel ratio when frames are slow
        canvas = page.evaluate(
            "() => [...document.querySelectorAll('canvas')]"
            ".map(c => [c.width, c.height]).sort((a, b) => b[0] * b[1] - a[0] * a[1])[0]"
            " || null"
        )
        rows_out.append(
            {
                "updates": len(rows),
                "update_hz": len(rows) / (w1 - w0),
                "latency_ms_p50": _pct(lat, 50),
                "latency_ms_p95": _pct(lat, 95),
                "latency_ms_max": float(max(lat)) if lat else None,
                # the new map PNG decoded into its texture (drawn on the next frame);
                # the map changes on most frames, not all, so fewer samples than updates
                "map_decoded": len(maps),
                "map_decoded_ms_p50": _pct(map_lat, 50),
                "map_decoded_ms_p95": _pct(map_lat, 95),
                # the 2D map's new image decoded and its paint frame reached:
                # decision (the pipeline's wall clock) to pixels
                "map2d_updates": len(maps2d),
                "map2d_hz": len(maps2d) / (w1 - w0),
                "map2d_ms_p50": _pct(map2d_lat, 50),
                "map2d_ms_p95": _pct(map2d_lat, 95),
                "map2d_ms_max": float(max(map2d_lat)) if map2d_lat else None,
                "view": shown[0],
                "webgl_renderer": shown[1],
                "mbit_s": None,
                "long_tasks": len(long_ms),
                "long_task_ms_p50": float(np.median(long_ms)) if long_ms else None,
                "main_thread_long_task_frac": sum(long_ms) / 1e3 / (w1 - w0),
                "canvas_px": canvas,
                "webgl_draws_per_s": draws / (w1 - w0),
            }
        )
    for i, nbytes in enumerate(sent):
        if i < len(rows_out):
            rows_out[i]["mbit_s"] = nbytes * 8 / 1e6 / (w1 - w0)
    for ctx in contexts:
        ctx.close()
    clients.extend(rows_out)
    return t2, t3


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The pages of one view summed up: the mean of their rates and percentiles (None where a
    page had no sample), the views the pages chose."""

    def mean(key: str) -> float | None:
        v = [r[key] for r in rows if r.get(key) is not None]
        return float(np.mean(v)) if v else None

    keys = (
        "update_hz", "latency_ms_p50", "latency_ms_p95", "map2d_hz", "map2d_ms_p50",
        "map2d_ms_p95", "map2d_ms_max", "main_thread_long_task_frac", "webgl_draws_per_s",
        "mbit_s",
    )  # fmt: skip
    return {"pages": len(rows), "view": sorted({str(r["view"]) for r in rows})} | {
        k: mean(k) for k in keys
    }


def measure(
    *,
    browsers: int,
    seconds: float,
    settings: DemoSettings,
    chromium: str,
    stalled: int = 3,
    viewport: tuple[int, int] = (1280, 800),
    hide_3d: bool = False,
    view: str | Sequence[str] = "auto",
    warmup_s: float = 3.0,
) -> dict[str, Any]:
    """Run the demo, connect `browsers` pages for `seconds`, return the figures.

    `warmup_s`: wait this long before each measurement without pages (first frames, kernels).

    `view`: "auto" (the page decides: no 3D view in a software-rendered browser), "2d" or "3d"
    (the page's `?view=` override), or several, measured one after the other on the same demo
    (`by_view` sums each up)."""
    views = [view] if isinstance(view, str) else list(view)
    for v in views:
        if v not in ("auto", "2d", "3d"):
            raise ValueError(f"measure: view must be auto, 2d or 3d, got {v!r}")
    if not views:
        raise ValueError("measure: no view to measure")
    from playwright.sync_api import sync_playwright

    load_start = os.getloadavg()
    app = build_demo(port=0, pin="", settings=settings)
    restarts = [0]
    watching = threading.Event()

    def restart_when_landed() -> None:  # keep frames flowing for the whole measurement
        while not watching.wait(0.5):
            loop = app.session.loop
            if loop is not None and loop.done:
                restarts[0] += 1
                app.session.commands.put(NewLanding(settings))
                time.sleep(2.0)

    threading.Thread(target=restart_when_landed, daemon=True).start()
    try:
        time.sleep(warmup_s)
        t0 = time.monotonic()
        time.sleep(seconds)
        t1 = time.monotonic()
        steps = list(app.session.step_times)
        alone_hz = _rate(steps, t0, t1)
        step_ms_alone = 1e3 * float(np.median(list(app.session.step_wall_s)[-int(seconds * 5) :]))
        stalled_hz, stalled_connected = None, 0
        if stalled:
            stop_stalled = threading.Event()
            th = _stalled_clients(app.station.port, stalled, stop_stalled)
            time.sleep(warmup_s)
            ts0 = time.monotonic()
            time.sleep(seconds)
            stalled_hz = _rate(list(app.session.step_times), ts0, time.monotonic())
            stalled_connected = len(app.station.client_ids())
            stop_stalled.set()
            th.join(timeout=5.0)
        clients: list[dict[str, Any]] = []
        by_view: dict[str, dict[str, Any]] = {}
        with sync_playwright() as p:
            b = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
            for v in views:
                n0 = len(clients)
                t2, t3 = _measure_pages(app, b, v, browsers, seconds, viewport, hide_3d, clients)
                steps = list(app.session.step_times)
                with_hz = _rate(steps, t2, t3)
                fresh = list(app.session.step_wall_s)[-int(seconds * 5) :] or [float("nan")]
                mine = clients[n0:]
                for c in mine:
                    c["view_asked"] = v
                by_view[v] = _summary(mine) | {
                    "pipeline_hz_with_browsers": with_hz,
                    "loop_step_ms_median_with_browsers": 1e3 * float(np.median(fresh)),
                }
            b.close()
        draw_ms = 1e3 * float(np.median(app.station.draw_wall_s[-200:] or [0.0]))
    finally:
        watching.set()
        app.stop()
    return {
        "loop": type(app.session.loop).__name__,
        "settings": vars(settings) if hasattr(settings, "__dict__") else str(settings),
        "seconds": seconds,
        "browsers": browsers,
        "pipeline_hz_no_browser": alone_hz,
        "pipeline_hz_with_browsers": by_view[views[0]]["pipeline_hz_with_browsers"],
        "pipeline_hz_with_stalled_clients": stalled_hz,
        "stalled_clients": stalled,
        "stalled_clients_connected": stalled_connected,
        "viewport": list(viewport),
        "hide_3d": hide_3d,
        "views": views,
        "by_view": by_view,
        "loop_step_ms_median_no_browser": step_ms_alone,
        "loop_step_ms_median_with_browsers": by_view[views[0]]["loop_step_ms_median_with_browsers"],
        "draw_ms_median": draw_ms,
        "new_landings": restarts[0],
        "clients": clients,
        "loadavg_start": list(load_start),
        "loadavg_end": list(os.getloadavg()),
    }


def main(argv: list[str] | None = None) -> int:
    """Command line of the measurement."""
    ap = argparse.ArgumentParser(prog="python -m tools.measure_page", description=__doc__)
    ap.add_argument("--browsers", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--people", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--segmenter", default="truth")
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    ap.add_argument("--stalled", type=int, default=3, help="websocket clients that never read")
    ap.add_argument("--viewport", default="1280x800", help="browser viewport WxH")
    ap.add_argument(
        "--hide-3d",
        action="store_true",
        help="diagnosis: hide only the canvas element (three.js still draws into it; --view 2d "
        "is the page's own 3D-off, which stops the drawing)",
    )
    ap.add_argument(
        "--view",
        default="auto",
        help="the page's 3D view: auto (off in a software-rendered browser), 2d or 3d (the "
        "page's ?view=), or several comma-separated (auto,3d), measured one after the other",
    )
    ap.add_argument("--json", metavar="OUT.json")
    args = ap.parse_args(argv)
    views = [v.strip() for v in str(args.view).split(",") if v.strip()]
    bad = [v for v in views if v not in ("auto", "2d", "3d")]
    if bad or not views:
        print(
            f"measure_page: --view {args.view}: each view must be auto, 2d or 3d", file=sys.stderr
        )
        return 2
    settings = DemoSettings(
        seed=args.seed,
        scene=demo_choices()["scene"][0],
        people=args.people,
        segmenter=args.segmenter,
    )
    w, h = (int(v) for v in args.viewport.lower().split("x"))
    out = measure(
        browsers=args.browsers,
        seconds=args.seconds,
        settings=settings,
        chromium=args.chromium,
        stalled=args.stalled,
        viewport=(w, h),
        hide_3d=args.hide_3d,
        view=views,
    )
    text = json.dumps(out, indent=1, default=str)
    print(text)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
