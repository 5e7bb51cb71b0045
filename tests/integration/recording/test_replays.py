"""Each sample replay in replays/ processes to what its README says, reproducing its decisions."""

from __future__ import annotations

from pathlib import Path

import pytest

from safeland.drive.offline import process_flight
from safeland.recording.reader import open_flight

REPLAYS = Path(__file__).resolve().parents[3] / "replays"
#: the last phase: LANDED, or LANDING when the touchdown frame has no valid AGL (see below)
TOUCHDOWN = ("LANDING", "LANDED")


def _process(name: str) -> dict:  # type: ignore[type-arg]
    path = REPLAYS / f"{name}.mcap"
    if not path.is_file():
        pytest.fail(f"{path} missing: run python tools/make_replays.py")
    assert path.stat().st_size < 8_000_000
    s = process_flight(path, segmenter="truth", progress=False)
    assert s["frames"] > 0
    # at most the touchdown frame: a Range of 0 m is below its min_range, so no valid AGL
    assert s["frames_skipped"] <= 1
    assert set(s["diagnostics"]["skipped_by_reason"]) <= {"no_agl"}
    # the pipeline reproduces the simulator's own decisions frame by frame, except that the
    # touchdown (LANDED) comes from the simulator's telemetry ticks between frames, which the
    # recording does not hold: there our tree is still LANDING
    cmp = s["comparison"]
    assert cmp["states_compared"] >= s["frames"]
    assert cmp["spot_mismatches"] == 0
    assert cmp["phase_mismatches"] <= 1
    for d in cmp["first"]:
        assert (d["recorded_phase"], d["phase"]) == ("LANDED", "LANDING")
    return s


def _phases(s: dict) -> list[str]:  # type: ignore[type-arg]
    return [p["phase"] for p in s["phases"]]


def test_clean_landing() -> None:
    s = _process("clean_landing")
    assert s["interventions"] == []
    assert "LANDING" in _phases(s) and _phases(s)[-1] in TOUCHDOWN
    assert "PAUSED" not in _phases(s) and "ABORT_CLIMB" not in _phases(s)


def test_pause_below_5m_then_resume() -> None:
    s = _process("pause_resume")
    ph = _phases(s)
    i = ph.index("PAUSED")
    assert ph[i + 1] == "DESCEND" and ph[-1] in TOUCHDOWN
    assert "ABORT_CLIMB" not in ph
    (pause,) = [iv for iv in s["interventions"] if iv["kind"] == "pause"]
    with open_flight(REPLAYS / "pause_resume.mcap") as flight:
        agl = flight.agl_at(flight.start_ns + int(pause["t_s"] * 1e9))
        kinds = [e["kind"] for e in flight.recorded_events]
    assert agl is not None and agl < 5.0
    assert kinds.index("pause") < kinds.index("resume")


def test_abort_at_altitude_then_reroute() -> None:
    s = _process("abort_reroute")
    kinds = [iv["kind"] for iv in s["interventions"]]
    assert "abort" in kinds and "reroute" in kinds and kinds.index("abort") < kinds.index("reroute")
    ph = _phases(s)
    assert "ABORT_CLIMB" in ph and ph[-1] in TOUCHDOWN
    abort = next(iv for iv in s["interventions"] if iv["kind"] == "abort")
    with open_flight(REPLAYS / "abort_reroute.mcap") as flight:
        agl = flight.agl_at(flight.start_ns + int(abort["t_s"] * 1e9))
    assert agl is not None and agl > 5.0
    assert len(s["selected_spots"]) >= 2  # rerouted to another spot
