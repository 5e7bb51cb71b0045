"""`safeland report` / `export-rerun` on flights recorded with the real pipeline and recorder.

The flights (scenario.py): a person walks into the selected zone during the descent (one intrusion,
one pause); the same landing with a false person blob painted into three segmentations (one false
positive); and the clean landing, as the baseline for how long the false positive delayed it.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from safeland.cli.main import main
from safeland.recording.reader import open_flight
from tests.integration.analysis.scenario import Walker, record_landing

WALKER = Walker((9.0, 0.0), (1.5, -1.0), (1.5, -12.0), t_start_s=3.0)
BLOB_FRAMES = range(40, 43)


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, dict[str, float]]]:
    d = tmp_path_factory.mktemp("flights")
    out = {}
    for name, kw in (
        ("intrusion", {"walker": WALKER}),
        ("blob", {"blob_frames": BLOB_FRAMES}),
        ("clean", {}),
        ("no_truth", {"walker": WALKER, "write_people": False}),
    ):
        p = d / f"{name}.mcap"
        out[name] = (p, record_landing(p, **kw))  # type: ignore[arg-type]
    return out


def _report(tmp_path: Path, flight: Path, capsys: pytest.CaptureFixture[str]) -> tuple[str, dict]:
    html, js = tmp_path / "report.html", tmp_path / "metrics.json"
    assert main(["report", str(flight), "--out", str(html), "--json", str(js)]) == 0
    capsys.readouterr()
    return html.read_text(encoding="utf-8"), json.loads(js.read_text())


def _first_in_view_s(path: Path, after_s: float) -> float:
    """First frame at or after a time whose image holds the walker's centre (recorded camera)."""
    with open_flight(path, require=()) as f:
        t0 = f.start_ns
        for fr in f.frames(images=False, truth=False):
            t = (fr.stamp_ns - t0) / 1e9
            p = WALKER.at(t)
            if t + 1e-9 < after_s or p is None:
                continue
            T_cam_world = np.linalg.inv(fr.T_world_cam)
            pc = T_cam_world[:3, :3] @ np.array([p[0], p[1], 0.0]) + T_cam_world[:3, 3]
            uv, front = fr.camera.project(pc[None, :])
            w, h = fr.camera.width_px, fr.camera.height_px
            if front[0] and 0 <= uv[0, 0] <= w - 1 and 0 <= uv[0, 1] <= h - 1:
                return t
    raise AssertionError("the walker is never in view after the entry")


def _entry_time_s(spot: tuple[float, float], r_m: float = 3.0) -> float:
    """When the walker's centre first comes within r of the spot (analytic path, 1 ms steps)."""
    for k in range(0, 30000):
        t = k / 1000
        p = WALKER.at(t)
        if p is not None and math.dist(p, spot) <= r_m:
            return t
    raise AssertionError("the walker never enters the zone")


def test_intrusion_latency_matches_the_recorded_events(
    flights: dict, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, info = flights["intrusion"]
    html, m = _report(tmp_path, path, capsys)
    assert set(m) == {
        "outcome",
        "duration_s",
        "intrusions",
        "false_positives",
        "false_negatives",
        "rates_hz",
    }
    assert m["outcome"] == "landed"
    assert len(m["intrusions"]) == 1 and m["false_negatives"] == [] and m["false_positives"] == []
    it = m["intrusions"][0]
    # the events in the recording, read back with the project's reader
    with open_flight(path, require=()) as f:
        t0 = f.start_ns
        pauses = [e for e in f.recorded_events if e["kind"] == "pause"]
    assert len(pauses) == 1
    t_pause = (pauses[0]["stamp_ns"] - t0) / 1e9
    t_entry = _entry_time_s((info["spot_x_m"], info["spot_y_m"]))  # frame 0 is t = 0
    t_seen = _first_in_view_s(path, t_entry)
    assert it["response"] == "pause" and it["pre_empted"] is False
    assert it["t_s"] == pytest.approx(t_entry, abs=0.02)
    # the clock starts at the later of the entry and the first frame with the walker's centre in
    # the image (core.events); the stamps are the scripted clock's, which holds no compute time
    assert it["latency_s"] == pytest.approx(max(t_pause - max(t_entry, t_seen), 0.0), abs=0.02)
    assert it["latency_s"] == pytest.approx(
        it["detection_delay_s"] + it["processing_delay_s"], abs=2e-3
    )
    assert 0.0 <= it["detection_delay_s"] <= it["latency_s"]
    # the page shows it, offline
    assert f"{it['latency_s']:.3f} s" in html
    assert "person in the landing zone" in html
    assert not re.search(r"(src|href)\s*=\s*['\"]?(https?:|//)", html)
    assert "http" not in html  # not even an SVG namespace: nothing that could be fetched
    assert html.count("<svg") >= 4 and html.count("data:image/png;base64,") >= 3


def test_false_blob_is_one_false_positive_with_its_delay(
    flights: dict, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, m = _report(tmp_path, flights["blob"][0], capsys)
    assert m["intrusions"] == [] and m["false_negatives"] == []
    assert len(m["false_positives"]) == 1
    fp = m["false_positives"][0]
    assert fp["kind"] == "intervention"
    # the blob is painted from frame 40 (t = 4.0 s): the pause comes within a frame of it
    assert 4.0 <= fp["t_s"] <= 4.2
    delay = flights["blob"][1]["touchdown_s"] - flights["clean"][1]["touchdown_s"]
    assert delay > 0.05
    assert fp["duration_s"] == pytest.approx(delay, abs=0.11)  # one frame at 10 Hz


def test_clean_landing_has_nothing_to_report(
    flights: dict, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    html, m = _report(tmp_path, flights["clean"][0], capsys)
    assert m["outcome"] == "landed"
    assert m["intrusions"] == m["false_positives"] == m["false_negatives"] == []
    assert m["rates_hz"]["perception"] == pytest.approx(10.0, rel=0.01)
    assert m["duration_s"] == pytest.approx(flights["clean"][1]["touchdown_s"], abs=0.01)


def _rerun_cli() -> list[str]:
    exe = Path(sys.executable).with_name("rerun")
    if exe.exists():
        return [str(exe)]
    found = shutil.which("rerun")
    assert found, "the rerun CLI ships with rerun-sdk"
    return [found]


def test_export_rerun_reads_back_with_rerun_tooling(
    flights: dict, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rrd = tmp_path / "flight.rrd"
    assert main(["export-rerun", str(flights["intrusion"][0]), "--out", str(rrd)]) == 0
    assert "frames" in capsys.readouterr().out
    assert rrd.stat().st_size > 10_000
    verify = subprocess.run(
        [*_rerun_cli(), "rrd", "verify", str(rrd)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert verify.returncode == 0, verify.stderr[-2000:]
    stats = subprocess.run(
        [*_rerun_cli(), "rrd", "stats", str(rrd)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert stats.returncode == 0, stats.stderr[-2000:]
    for entity in (
        "/world/drone",
        "/world/drone/camera",
        "/segmentation",
        "/map",
        "/events",
        "/phase",
        "/world/spots/selected",
        "/world/people",
        "/metrics/latency_s",
    ):
        assert re.search(rf"^{re.escape(entity)}: \d+", stats.stdout, re.M), entity
    # and the content: the latency scalar is the report's
    printed = subprocess.run(
        [*_rerun_cli(), "rrd", "print", "-vvv", str(rrd)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert printed.returncode == 0
    # the latency row: at the pause's time on the flight timeline, with the report's value
    _, m = _report(tmp_path, flights["intrusion"][0], capsys)
    it = m["intrusions"][0]
    chunk = printed.stdout.split("- /metrics/latency_s - ", 1)[1].split("Chunk(", 1)[0]
    row = re.search(r"PT([\d.]+)S.*?\[([\d.e-]+)\]", chunk)
    assert row is not None, chunk[-1500:]
    t_row, value = float(row.group(1)), float(row.group(2))
    assert value == pytest.approx(it["latency_s"], abs=1e-3)
    with open_flight(flights["intrusion"][0], require=()) as f:
        (pause,) = [e for e in f.recorded_events if e["kind"] == "pause"]
        t_pause = (pause["stamp_ns"] - f.start_ns) / 1e9
    assert t_row == pytest.approx(t_pause, abs=0.05)
    # the intrusion itself, at its entry, with the shared record's pre_empted flag
    intr = printed.stdout.split("- /intrusions - ", 1)[1].split("Chunk(", 1)[0]
    assert "pre_empted: false" in intr and f"latency_s {it['latency_s']:.3f} s" in intr


@pytest.mark.parametrize(
    "make, expect",
    [
        (lambda d: d / "missing.mcap", "no such file"),
        (lambda d: (d / "notes.txt").write_text("hello") and d / "notes.txt", "not a recording"),
        (lambda d: (d / "empty.mcap").write_bytes(b"") == 0 and d / "empty.mcap", "empty file"),
    ],
)
def test_bad_input_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], make, expect: str
) -> None:
    path = make(tmp_path)
    for argv in (
        ["report", str(path)],
        ["export-rerun", str(path), "--out", str(tmp_path / "x.rrd")],
    ):
        assert main([*argv]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("safeland: error:") and expect in err and "\n" not in err


def test_recording_without_safeland_outputs_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from safeland.recording.recorder import Recorder

    p = tmp_path / "inputs_only.mcap"
    with Recorder(p) as rec:
        rec.write_agl(1_000, 5.0)
        rec.write_pose(1_000, np.eye(4))
    assert main(["report", str(p), "--out", str(tmp_path / "r.html")]) == 2
    err = capsys.readouterr().err.strip()
    assert "not a SafeLand flight recording" in err and "\n" not in err
    assert not (tmp_path / "r.html").exists()


def test_campaign_results_via_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    results = {
        "aggregate": {"trials": 2, "success_rate": 1.0},
        "trials": [
            {
                "seed": 0,
                "people": 2,
                "outcome": "landed",
                "success": True,
                "time_to_land_s": 40.0,
                "latencies_s": [0.4],
                "interventions": [],
                "false_positive_interventions": 0,
            },
            {
                "seed": 1,
                "people": 4,
                "outcome": "landed",
                "success": True,
                "time_to_land_s": 50.0,
                "latencies_s": [0.6, 0.8],
                "interventions": [],
                "false_positive_interventions": 1,
            },
        ],
    }
    rp = tmp_path / "RESULTS.json"
    rp.write_text(json.dumps(results))
    out, js = tmp_path / "c.html", tmp_path / "c.json"
    assert main(["report", str(rp), "--out", str(out), "--json", str(js)]) == 0
    line = capsys.readouterr().out
    assert "2/2 landed" in line
    d = json.loads(js.read_text())
    assert d["success_rate"] == 1.0 and d["response_latency_s"]["n"] == 3
    assert d["false_positive_interventions"] == 1
    rp.write_text("[1, 2]")
    assert main(["report", str(rp), "--out", str(out)]) == 2
    assert "not a campaign RESULTS.json" in capsys.readouterr().err


def test_without_truth_the_intrusion_comes_from_our_segmentation(
    flights: dict, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    html, m = _report(tmp_path, flights["no_truth"][0], capsys)
    _, with_truth = _report(tmp_path, flights["intrusion"][0], capsys)
    assert len(m["intrusions"]) == 1
    it, ref = m["intrusions"][0], with_truth["intrusions"][0]
    assert it["response"] == ref["response"] == "pause"
    assert it["detection_delay_s"] is None  # unknowable without truth
    # from the first frame our segmentation showed the person in the zone to the pause
    assert it["latency_s"] == pytest.approx(it["processing_delay_s"])
    assert it["latency_s"] == pytest.approx(ref["processing_delay_s"], abs=0.03)
    assert "no simulator truth" in html
