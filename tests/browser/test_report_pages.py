"""The report pages in a real headless Chromium: offline, every image decodes, plots render.

Screenshots go to artifacts/ (ignored by git) for a person to look at.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from safeland.cli.main import main
from tests.conftest import REPO

ARTIFACTS = REPO / "artifacts"

pytestmark = pytest.mark.browser


def _open_offline(browser: Any, html: Path, shot: str) -> dict[str, Any]:
    """Load a report with every non-local request refused; return what the page shows."""
    ctx = browser.new_context(viewport={"width": 1000, "height": 900})
    try:
        page = ctx.new_page()
        page.set_default_timeout(30_000)
        outside: list[str] = []
        errors: list[str] = []

        def route(r: Any) -> None:
            url = r.request.url
            if url.startswith(("file:", "data:")):
                r.continue_()
            else:
                outside.append(url)
                r.abort()

        page.route("**/*", route)
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(html.as_uri(), wait_until="load")
        info = page.evaluate(
            """() => ({
              images: [...document.images].map(i => [i.complete, i.naturalWidth, i.naturalHeight]),
              svgs: [...document.querySelectorAll('svg')].map(s => s.getBoundingClientRect().width),
              h2: [...document.querySelectorAll('h2')].map(h => h.textContent),
              text: document.body.innerText,
            })"""
        )
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / shot), full_page=True)
        info["outside"], info["errors"] = outside, errors
        return info
    finally:
        ctx.close()


def test_flight_report_page(
    browser: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    flight = REPO / "replays" / "pause_resume.mcap"  # a sample replay: a pause and a resume
    assert flight.exists(), "sample replay missing (python tools/make_replays.py)"
    html, js = tmp_path / "report.html", tmp_path / "m.json"
    assert main(["report", str(flight), "--out", str(html), "--json", str(js)]) == 0
    capsys.readouterr()
    m = json.loads(js.read_text())
    info = _open_offline(browser, html, "report_flight.png")
    assert info["outside"] == [] and info["errors"] == []
    assert len(info["images"]) >= 3
    assert all(c and w == 280 and h == 280 for c, w, h in info["images"])
    assert len(info["svgs"]) >= 5 and all(w > 300 for w in info["svgs"][:3])
    for section in (
        "Timeline",
        "Response latency per intrusion",
        "Stage timings",
        "Map at key moments",
    ):
        assert section in info["h2"]
    assert f"{m['intrusions'][0]['latency_s']:.3f} s" in info["text"]


def test_campaign_report_page(
    browser: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    trials = [
        {
            "seed": k,
            "scene": "industrial",
            "people": 1 + k % 10,
            "outcome": "landed",
            "success": True,
            "time_to_land_s": 40.0 + 2.5 * (k % 7),
            "latencies_s": [0.2 + 0.05 * (k % 9)] * (1 + k % 2),
            "interventions": [],
            "false_positive_interventions": int(k % 3 == 0),
            "timings_ms": {"total": 30.0 + k % 5},
        }
        for k in range(40)
    ]
    rp = tmp_path / "RESULTS.json"
    rp.write_text(json.dumps({"aggregate": {"trials": 40, "wall_s": 100.0}, "trials": trials}))
    html = tmp_path / "campaign.html"
    assert main(["report", str(rp), "--out", str(html)]) == 0
    capsys.readouterr()
    info = _open_offline(browser, html, "report_campaign.png")
    assert info["outside"] == [] and info["errors"] == []
    assert len(info["svgs"]) >= 5
    assert "Beside the paper" in info["h2"]
    assert "40/40 (100.0%)" in info["text"] and "200/200" in info["text"]
