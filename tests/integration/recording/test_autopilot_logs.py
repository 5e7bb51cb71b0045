"""Real autopilot logs (../shared/data/logs): readers, review and messages, checked against pyulog
and pymavlink read directly; cut, emptied and corrupted copies made here in tmp_path."""

from __future__ import annotations

import functools
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from safeland.analysis.telemetry_review import review_log, telemetry_report_html
from safeland.cli.main import main
from safeland.core.errors import RecordingError
from safeland.recording.autopilot_log import HEIGHT_HOME, read_autopilot_log
from safeland.recording.sniff import READABLE_FORMATS, sniff
from tests.conftest import SHARED, need

ULOG = "px4_sample_log_small.ulg"
ULOG_TAGGED = "px4_tagged_default_params.ulg"
TLOG = "ardupilot_vtol.tlog"
BIN = "arducopter_log171.bin"
BIN_SMALL = "ardupilot_pymavlink_test.bin"


@pytest.fixture(scope="module")
def logs() -> Path:
    d = SHARED / "data" / "logs"
    need(d.is_dir(), f"real flight logs not found at {d}")
    return d


# -- reference readers ------------------------------------------------------------------------
@functools.lru_cache(maxsize=4)
def _mav_all(path: Path) -> list:
    """Every message, read by pymavlink on its own (cached per path: the shared logs)."""
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(str(path), robust_parsing=True)
    out = []
    while True:
        msg = m.recv_match()
        if msg is None:
            return out
        out.append(msg)


def _dedup(xs: list[str]) -> list[str]:
    out: list[str] = []
    for x in xs:
        if not out or out[-1] != x:
            out.append(x)
    return out


def _tlog_records(data: bytes) -> list[tuple[int, int]]:
    """(offset, length) of each 8-byte-stamp + frame record of a tlog."""
    out, i = [], 0
    while i + 10 <= len(data):
        b = data[i + 8]
        n = 6 + data[i + 9] + 2 if b == 0xFE else 10 + data[i + 9] + 2
        if b == 0xFD and data[i + 10] & 1:
            n += 13
        out.append((i, 8 + n))
        i += 8 + n
    return out


# -- readers vs the reference readers ---------------------------------------------------------
def test_ulog_matches_pyulog(logs: Path) -> None:
    from pyulog import ULog

    u = ULog(str(logs / ULOG))
    log = read_autopilot_log(logs / ULOG)
    assert log.format == "ulog" and log.autopilot == "px4"
    t0 = u.start_timestamp
    ld = u.get_dataset("vehicle_land_detected").data
    landed = ld["landed"].astype(bool)
    rising = [i for i in range(1, len(landed)) if landed[i] and not landed[i - 1]]
    want = [round((ld["timestamp"][i] - t0) / 1e6, 3) for i in rising]
    assert [round(e.t_s, 3) for e in log.touchdowns] == want and want
    st = u.get_dataset("vehicle_status").data
    assert [m.mode for m in log.modes][0] == "MANUAL"
    assert len(log.modes) == len(_dedup([str(x) for x in st["nav_state"]]))
    lp = u.get_dataset("vehicle_local_position").data
    assert log.pose_t_s.size == len(lp["timestamp"])
    # ENU: x east = NED y, z up = -NED z
    np.testing.assert_allclose(log.xyz_m[:, 0], lp["y"], atol=1e-6)
    np.testing.assert_allclose(log.xyz_m[:, 2], -lp["z"], atol=1e-6)
    # the header's last timestamp is one stray sample ~20 minutes late; the data end is not
    assert (u.last_timestamp - t0) / 1e6 > 1000
    (stray,) = [d for d in u.data_list if d.data["timestamp"].max() > u.start_timestamp + 60e6]
    assert stray.name == "mission" and len(stray.data["timestamp"]) == 1
    data_end = max(d.data["timestamp"].max() for d in u.data_list if d is not stray)
    assert log.duration_s == pytest.approx((data_end - t0) / 1e6, abs=0.5)
    assert log.duration_s < 30
    texts = [m.text for m in log.messages]
    assert any("Landing detected" in t for t in texts)
    assert [m.message for m in u.logged_messages] == texts[: len(u.logged_messages)]


def test_tlog_matches_pymavlink(logs: Path) -> None:
    from pymavlink import mavutil

    msgs = _mav_all(logs / TLOG)
    t0 = msgs[0]._timestamp
    log = read_autopilot_log(logs / TLOG)
    assert log.format == "tlog" and log.autopilot == "ardupilot"
    assert log.pose_t_s.size == sum(m.get_type() == "LOCAL_POSITION_NED" for m in msgs) == 807
    hb = [m for m in msgs if m.get_type() == "HEARTBEAT" and m.type != 6]
    assert [m.mode for m in log.modes] == _dedup([mavutil.mode_string_v10(m) for m in hb])
    texts = [m for m in msgs if m.get_type() == "STATUSTEXT"]
    assert [m.text for m in log.messages] == [m.text for m in texts]
    land = next(m for m in texts if m.text.startswith("Land complete"))
    (td,) = log.touchdowns
    assert td.t_s == pytest.approx(land._timestamp - t0, abs=1e-3)
    assert log.duration_s == pytest.approx(msgs[-1]._timestamp - t0, abs=1e-3)
    assert log.start_unix_s == pytest.approx(t0)
    assert log.bad_packets == 0
    assert log.height_source == "terrain"
    # it touches down 5.6 m above home, 0 m above terrain: the review says which it is
    r = review_log(log)
    (row,) = r.touchdowns
    assert row["height_source"] == "terrain" and abs(row["height_m"]) < 0.1
    before = log.height_above_home_m[log.height_t_s < td.t_s][-1]
    assert before == pytest.approx(5.57, abs=0.05)


def test_dataflash_matches_pymavlink(logs: Path) -> None:
    from pymavlink import mavutil

    msgs = _mav_all(logs / BIN)
    stamped = [m for m in msgs if {"TimeUS", "TimeMS"} & set(m.get_fieldnames())]
    t0 = stamped[0]._timestamp
    log = read_autopilot_log(logs / BIN)
    assert log.format == "dataflash" and log.autopilot == "ardupilot"
    mapping = mavutil.mode_mapping_bynumber(mavutil.mavlink.MAV_TYPE_QUADROTOR)
    modes = _dedup([mapping[m.ModeNum] for m in msgs if m.get_type() == "MODE"])
    assert [m.mode for m in log.modes] == modes == ["LOITER", "ACRO"]
    assert log.modes[1].t_s == pytest.approx(
        [m for m in msgs if m.get_type() == "MODE"][-1]._timestamp - t0, abs=1e-3
    )
    armed = next(m for m in msgs if m.get_type() == "EV" and m.Id == 10)
    assert log.armed[0].t0_s == pytest.approx(armed._timestamp - t0, abs=1e-3)
    assert log.pose_t_s.size == sum(m.get_type() == "EKF1" for m in msgs)
    assert log.duration_s == pytest.approx(stamped[-1]._timestamp - t0, abs=0.1)
    assert [m.text for m in log.messages] == [m.Message for m in msgs if m.get_type() == "MSG"]
    # no rangefinder or terrain: every height says it is above home, not AGL
    assert log.height_source == HEIGHT_HOME
    errs = [m for m in msgs if m.get_type() == "ERR"]
    assert [f.text for f in log.failsafes] == ["EKFCHECK error 2", "EKFCHECK resolved"]
    assert len(errs) == 2


def test_small_dataflash_and_tagged_ulog_no_flight(logs: Path) -> None:
    r = review_log(read_autopilot_log(logs / BIN_SMALL))
    assert r.duration_s == pytest.approx(1.05, abs=0.05) and not r.flight
    assert "never left the ground" in r.no_flight_reason
    r2 = review_log(read_autopilot_log(logs / ULOG_TAGGED))
    assert not r2.flight and r2.no_flight_reason == "never armed"
    assert r2.duration_s == pytest.approx(10.77, abs=0.1)


@pytest.mark.parametrize("name", [ULOG, ULOG_TAGGED, TLOG, BIN, BIN_SMALL])
def test_report_json_and_html(logs: Path, tmp_path: Path, name: str) -> None:
    out, js = tmp_path / "r.html", tmp_path / "r.json"
    assert main(["report", str(logs / name), "--out", str(out), "--json", str(js)]) == 0
    d = json.loads(js.read_text())
    for key in (
        "format", "vehicle", "duration_s", "height_source", "modes", "armed", "touchdowns",
        "descents", "link_gaps", "messages", "bad_packets", "flight",
    ):  # fmt: skip
        assert key in d, key
    html = out.read_text()
    assert "http://" not in html and "https://" not in html and "<svg" in html
    assert "no camera in this log: telemetry review only" in html
    if not d["flight"]:
        assert "No flight" in html
    if d["height_source"] == HEIGHT_HOME:
        assert "not AGL" in html


def test_tlog_link_gaps_by_the_station_rules(logs: Path) -> None:
    from safeland.mavlink.link import LinkLimits

    log = read_autopilot_log(logs / TLOG)
    r = review_log(log)
    tel = [g for g in r.link_gaps if g["kind"] == "telemetry"]
    d = np.diff(log.telemetry_t_s)
    assert len(tel) == int((d > LinkLimits().telemetry_timeout_s).sum()) > 0
    assert all(g["duration_s"] > 0.5 and "hold" in g["station_would"] for g in tel)
    hb = [g for g in r.link_gaps if g["kind"] == "heartbeat"]
    assert len(hb) == int((np.diff(log.heartbeat_t_s) > 2.5).sum())


# -- damaged copies ---------------------------------------------------------------------------
def test_dataflash_cut_mid_record_keeps_everything_before(logs: Path, tmp_path: Path) -> None:
    data = (logs / BIN).read_bytes()
    cut = tmp_path / "cut.bin"
    cut.write_bytes(data[: len(data) // 2 + 37])
    ref = _mav_all(cut)
    log = read_autopilot_log(cut)
    assert log.pose_t_s.size == sum(m.get_type() == "EKF1" for m in ref) > 500
    assert any("cut mid-record" in p for p in log.problems)
    assert log.modes[0].mode == "LOITER"
    assert main(["report", str(cut), "--out", str(tmp_path / "c.html")]) == 0


def test_tlog_bad_crcs_counted_and_reading_goes_on(logs: Path, tmp_path: Path) -> None:
    data = bytearray((logs / TLOG).read_bytes())
    recs = _tlog_records(bytes(data))
    lpn = [(o, n) for o, n in recs if data[o + 8] == 0xFE and data[o + 13] == 32]
    for o, _n in lpn[100:105]:  # one payload byte of five LOCAL_POSITION_NED frames
        data[o + 8 + 6 + 3] ^= 0xFF
    bad = tmp_path / "bad.tlog"
    bad.write_bytes(bytes(data))
    log = read_autopilot_log(bad)
    assert log.bad_packets == 5
    assert log.pose_t_s.size == 807 - 5
    assert len(log.modes) == len(read_autopilot_log(logs / TLOG).modes)


def test_tlog_cut_mid_frame(logs: Path, tmp_path: Path) -> None:
    data = (logs / TLOG).read_bytes()
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(data[: len(data) // 3 + 5])
    ref = _mav_all(cut)
    log = read_autopilot_log(cut)
    assert log.pose_t_s.size == sum(m.get_type() == "LOCAL_POSITION_NED" for m in ref) > 100


def test_tlog_without_position_reviews_what_is_there(logs: Path, tmp_path: Path) -> None:
    data = (logs / TLOG).read_bytes()
    keep = [
        data[o : o + n] for o, n in _tlog_records(data) if data[o + 13] not in (32, 33, 30)
    ]  # no LOCAL_POSITION_NED, GLOBAL_POSITION_INT, ATTITUDE
    p = tmp_path / "nopos.tlog"
    p.write_bytes(b"".join(keep))
    log = read_autopilot_log(p)
    assert not log.has_position
    assert any("no position" in x for x in log.problems)
    r = review_log(log)
    assert len(r.modes) == 4 and r.touchdowns and r.touchdowns[0]["x_m"] is None
    html = telemetry_report_html(r, log)
    assert "no position in this log" in html


def test_empty_and_header_only_ulog(logs: Path, tmp_path: Path) -> None:
    empty = tmp_path / "empty.ulg"
    empty.write_bytes(b"")
    with pytest.raises(RecordingError, match="empty file"):
        read_autopilot_log(empty)
    head = tmp_path / "head.ulg"
    head.write_bytes((logs / ULOG).read_bytes()[:16])
    try:
        log = read_autopilot_log(head)
    except RecordingError as err:
        assert "ULog" in str(err)
    else:
        r = review_log(log)
        assert not r.flight and log.problems
    cut = tmp_path / "cut.ulg"
    cut.write_bytes((logs / ULOG).read_bytes()[:600_000])
    log = read_autopilot_log(cut)
    assert log.format == "ulog" and log.duration_s > 0


# -- messages ---------------------------------------------------------------------------------
@pytest.mark.parametrize("cmd", ["process", "export-rerun"])
@pytest.mark.parametrize(("name", "what"), [(ULOG, "PX4 ULog"), (TLOG, "MAVLink tlog"),
                                            (BIN, "ArduPilot DataFlash")])  # fmt: skip
def test_flight_commands_name_the_log_format(
    logs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], cmd: str, name: str, what: str
) -> None:
    src = tmp_path / "renamed.mcap"  # the extension lies; the content decides
    shutil.copy(logs / name, src)
    args = [cmd, str(src)] + (["--out", str(tmp_path / "x.rrd")] if cmd == "export-rerun" else [])
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert what in err and "safeland report" in err
    assert all(f in err for f in READABLE_FORMATS)


def test_live_refuses_a_recorded_log(logs: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["live", "--mavlink", str(logs / TLOG), "--camera", "sim:", "--headless"])
    assert rc == 2
    err = capsys.readouterr().err
    assert f"{logs / TLOG} is a recorded log (MAVLink tlog): review it with `safeland replay" in err


def test_sniff_names_every_real_log(logs: Path) -> None:
    kinds = {n: sniff(logs / n).kind for n in (ULOG, ULOG_TAGGED, TLOG, BIN, BIN_SMALL)}
    assert kinds == {ULOG: "ulog", ULOG_TAGGED: "ulog", TLOG: "tlog", BIN: "dataflash",
                     BIN_SMALL: "dataflash"}  # fmt: skip
