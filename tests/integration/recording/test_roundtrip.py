"""Write -> read round trip of every input role and every output, with our reader and rosbags'."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from safeland.core.classes import UNKNOWN
from safeland.core.decision import Event
from safeland.recording.reader import open_flight
from safeland.recording.recorder import TOPICS, Recorder

from .conftest import Recorded


def _messages(path: Path) -> dict[str, list[object]]:
    out: dict[str, list[object]] = {}
    with AnyReader([path]) as r:
        for conn, _t, raw in r.messages():
            out.setdefault(conn.topic, []).append(r.deserialize(raw, conn.msgtype))
    return out


def test_inputs_round_trip(recorded_flight: Recorded) -> None:
    with open_flight(recorded_flight.path) as flight:
        roles = flight.roles
        frames = list(flight.frames(segmentation=True))
        assert not flight.skipped and not flight.dropped
    assert roles["camera"] == TOPICS["camera"][0]
    assert roles["camera_info"] == TOPICS["camera_info"][0]
    assert roles["pose"] == TOPICS["pose"][0]
    assert roles["agl"] == TOPICS["agl"][0]
    assert roles["truth"] == TOPICS["truth"][0]
    assert roles["people"] == TOPICS["people"][0]
    assert roles["segmentation"] == TOPICS["segmentation"][0]
    assert roles["state"] == TOPICS["state"][0]
    assert len(frames) == len(recorded_flight.frames)
    for src, got, dec in zip(recorded_flight.frames, frames, recorded_flight.decisions):
        assert got.stamp_ns == src.stamp_ns
        np.testing.assert_allclose(got.T_world_body, src.T_world_body, atol=1e-9)
        assert got.agl_m == pytest.approx(src.agl_m, abs=1e-5)  # Range is float32
        assert got.camera == src.camera
        np.testing.assert_array_equal(got.truth_classes, src.truth_classes)
        assert got.image is not None and got.image.shape == src.image.shape
        # JPEG at quality 90: small mean error
        assert np.abs(got.image.astype(int) - src.image.astype(int)).mean() < 6
        np.testing.assert_allclose(got.people_xy_m, src.people_xy_m)
        assert got.softmax is not None and dec.seg_classes is not None
        np.testing.assert_array_equal(got.softmax.argmax(axis=0), dec.seg_classes)


def test_outputs_round_trip_with_rosbags(recorded_flight: Recorded) -> None:
    msgs = _messages(recorded_flight.path)
    decisions = recorded_flight.decisions
    states = [json.loads(m.data) for m in msgs[TOPICS["state"][0]]]  # type: ignore[attr-defined]
    assert states == [json.loads(json.dumps(d.state_json())) for d in decisions]
    # spots: one MarkerArray per perceived frame, selected marker at the selected spot
    spots = msgs[TOPICS["spots"][0]]
    assert len(spots) == len(decisions)
    for arr, d in zip(spots, decisions):
        by_ns: dict[str, list[object]] = {}
        for mk in arr.markers:  # type: ignore[attr-defined]
            by_ns.setdefault(mk.ns, []).append(mk)
        assert len(by_ns.get("candidates", [])) == len(d.candidates)
        assert len(by_ns.get("history", [])) == len(d.history)
        if d.selected is not None:
            (sel,) = by_ns["selected"]
            assert sel.pose.position.x == pytest.approx(d.selected.x_m)  # type: ignore[attr-defined]
            assert sel.pose.position.y == pytest.approx(d.selected.y_m)  # type: ignore[attr-defined]
    # the map grid holds the snapshot's class ids, cropped to the known cells
    grids = msgs[TOPICS["map"][0]]
    assert 0 < len(grids) < len(decisions)  # rate-limited to map_period_s
    by_stamp = {d.stamp_ns: d for d in decisions}
    for g in grids:
        stamp = g.timestamp.sec * 1_000_000_000 + g.timestamp.nanosec  # type: ignore[attr-defined]
        snap = by_stamp[stamp].snapshot
        assert snap is not None
        cells = np.asarray(g.data).reshape(-1, g.column_count, g.cell_stride)  # type: ignore[attr-defined]
        assert [f.name for f in g.fields] == ["class", "red", "green", "blue", "alpha"]  # type: ignore[attr-defined]
        c0 = round((g.pose.position.x - snap.origin_xy_m[0]) / snap.cell_m)  # type: ignore[attr-defined]
        r0 = round((g.pose.position.y - snap.origin_xy_m[1]) / snap.cell_m)  # type: ignore[attr-defined]
        h, w = cells.shape[:2]
        np.testing.assert_array_equal(cells[..., 0], snap.classes[r0 : r0 + h, c0 : c0 + w])
        outside = snap.classes.copy()
        outside[r0 : r0 + h, c0 : c0 + w] = UNKNOWN
        assert (outside == UNKNOWN).all()
        assert ((cells[..., 4] > 0) == (cells[..., 0] != UNKNOWN)).all()
    # segmentation, truth, people and TF are readable by rosbags too
    assert len(msgs[TOPICS["segmentation"][0]]) == len(decisions)
    assert len(msgs[TOPICS["truth"][0]]) == len(decisions)
    assert len(msgs[TOPICS["tf"][0]]) == len(decisions)


def test_events_setpoints_operator_and_link(tmp_path: Path, recorded_flight: Recorded) -> None:
    from dataclasses import replace

    from safeland.core.decision import Command, CommandKind

    path = tmp_path / "events.mcap"
    d0 = recorded_flight.decisions[0]
    ev = Event(d0.stamp_ns, "pause", "person in zone", {"spot": {"x_m": 1.0, "y_m": 2.0}})
    d = replace(d0, command=Command(CommandKind.SETPOINT, 1.5, -2.0, 12.0, 0.5), events=(ev,))
    with Recorder(path) as rec:
        rec.write_decision(d)
        rec.write_operator_command(d0.stamp_ns + 1, "abort", client="c1", reason="button")
        rec.write_link_event(d0.stamp_ns + 2, "lost", reason="no heartbeat 2 s")
    msgs = _messages(path)
    events = [json.loads(m.data) for m in msgs[TOPICS["events"][0]]]  # type: ignore[attr-defined]
    assert events[0] == json.loads(json.dumps(ev.to_json()))
    assert events[1]["kind"] == "operator" and events[1]["command"] == "abort"
    assert events[1]["client"] == "c1"
    assert events[2]["kind"] == "link" and events[2]["status"] == "lost"
    (sp,) = msgs[TOPICS["setpoint"][0]]
    p = sp.pose.position  # type: ignore[attr-defined]
    assert (p.x, p.y, p.z) == (1.5, -2.0, 12.0)
    # our reader lists them as recorded events (no camera required for that)
    with open_flight(path, require=()) as flight:
        assert [e["kind"] for e in flight.recorded_events] == ["pause", "operator", "link"]
