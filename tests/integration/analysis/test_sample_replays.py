"""`safeland report` on the sample replays (replays/*.mcap, recorded by the closed-loop simulator
with the real tree): the intrusion and its latency agree with the recording's own events and truth,
read here with the mcap library's ROS 2 decoder (independent of `safeland.recording`)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from safeland.analysis.load import load_flight_streams
from safeland.cli.main import main
from tests.conftest import REPO

REPLAYS = REPO / "replays"


def _replay(name: str) -> Path:
    p = REPLAYS / name
    if not p.exists():
        pytest.fail(f"sample replay missing: {p} (python tools/make_replays.py)")
    return p


def _read(
    path: Path,
) -> tuple[list[dict], list[tuple[int, list[tuple[float, float]]]], dict[int, dict]]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    events, people, states = [], [], {}
    topics = ["/safeland/events", "/sim/people", "/safeland/state"]
    with open(path, "rb") as f:
        decoded = list(
            make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=topics
            )
        )
    for _, channel, _, msg in decoded:
        if channel.topic == "/safeland/events":
            events.append(json.loads(msg.data))
        elif channel.topic == "/safeland/state":
            d = json.loads(msg.data)
            states[int(d["stamp_ns"])] = d
        else:
            stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
            people.append((stamp, [(p.position.x, p.position.y) for p in msg.poses]))
    people.sort()
    return events, people, states


def _report(tmp_path: Path, flight: Path, capsys: pytest.CaptureFixture[str]) -> tuple[str, dict]:
    html, js = tmp_path / "r.html", tmp_path / "m.json"
    assert main(["report", str(flight), "--out", str(html), "--json", str(js)]) == 0
    capsys.readouterr()
    return html.read_text(encoding="utf-8"), json.loads(js.read_text())


def test_pause_resume_intrusion_matches_the_recording(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _replay("pause_resume.mcap")
    html, m = _report(tmp_path, path, capsys)
    events, people, _ = _read(path)
    pauses = [e for e in events if e["kind"] == "pause" and e.get("source") != "operator"]
    assert len(pauses) == 1
    pause = pauses[0]
    spot = (pause["spot"]["x_m"], pause["spot"]["y_m"])
    # the truth entry: the person's centre crossing r_safe = 3 m, linear between the two frames
    prev = None
    entry_ns = None
    who = -1  # the person who entered
    for stamp, xy in people:
        dists = [math.dist(p, spot) for p in xy]
        d = min(dists, default=math.inf)
        who = dists.index(d) if dists else -1
        if d <= 3.0 and stamp <= pause["stamp_ns"]:
            if prev is not None and prev[1] > 3.0:
                a = (prev[1] - 3.0) / (prev[1] - d)
                entry_ns = int(prev[0] + a * (stamp - prev[0]))
            else:
                entry_ns = stamp
            break
        prev = (stamp, d)
    assert entry_ns is not None
    t_start = min(s for s, _ in people)
    # the clock starts at the later of the entry and the first frame with the person in view
    # (docs/method.md §7); a simulated flight adds no compute time (sim time stands still)
    streams = load_flight_streams(path)
    seen_ns = [
        f.stamp_ns
        for f in streams.frames
        if f.people_in_view is not None and bool(f.people_in_view[who]) and f.stamp_ns >= entry_ns
    ]
    assert seen_ns, "the person is never in view during the intrusion"
    start_ns = max(entry_ns, seen_ns[0])
    want_latency_s = max(0.0, (pause["stamp_ns"] - start_ns) / 1e9)
    assert m["outcome"] == "landed"
    assert len(m["intrusions"]) == 1 and m["false_negatives"] == [] and m["false_positives"] == []
    it = m["intrusions"][0]
    assert it["response"] == "pause"
    assert it["t_s"] == pytest.approx((entry_ns - t_start) / 1e9, abs=2e-3)
    assert it["latency_s"] == pytest.approx(want_latency_s, abs=2e-3)
    assert it["pre_empted"] is False
    assert it["detection_delay_s"] + it["processing_delay_s"] == pytest.approx(
        it["latency_s"], abs=2e-3
    )
    assert it["latency_s"] < 1.0  # the paper's sub-second response
    assert "resume" in html and f"{it['latency_s']:.3f} s" in html


def test_abort_reroute_times_the_intrusion_that_caused_the_abort(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _replay("abort_reroute.mcap")
    html, m = _report(tmp_path, path, capsys)
    events, people, _ = _read(path)
    aborts = [e for e in events if e["kind"] == "abort" and e.get("source") != "operator"]
    assert len(aborts) == 1
    assert m["outcome"] == "landed"
    assert m["false_positives"] == [] and m["false_negatives"] == []
    # the intruder crossed r_safe at about 10 m AGL and the very next frame aborted
    (it,) = m["intrusions"]
    assert it["response"] == "abort"
    t_start = min(s for s, _ in people)
    assert it["t_s"] + it["latency_s"] <= (aborts[0]["stamp_ns"] - t_start) / 1e9 + 0.25
    assert 0.0 < it["latency_s"] <= 0.2 + 0.05  # one 5 Hz frame plus the compute time
    assert "reroute" in html and f"{it['latency_s']:.3f} s" in html


def test_clean_landing_reports_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _, m = _report(tmp_path, _replay("clean_landing.mcap"), capsys)
    assert m["outcome"] == "landed"
    assert m["intrusions"] == m["false_positives"] == m["false_negatives"] == []
    assert m["rates_hz"]["camera"] == pytest.approx(5.0, rel=0.02)


def test_truncated_replay_still_reports_and_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = _replay("pause_resume.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])  # as if the recorder died mid-flight
    html, js = tmp_path / "r.html", tmp_path / "m.json"
    assert main(["report", str(cut), "--out", str(html), "--json", str(js)]) == 0
    err = capsys.readouterr().err
    assert "truncated" in err
    m = json.loads(js.read_text())
    assert m["outcome"] == "not_landed" and 5.0 < m["duration_s"] < 41.0
    assert "truncated" in html.read_text(encoding="utf-8")
