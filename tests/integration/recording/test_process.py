"""`safeland process`: summary keys, --out self-contained and re-processable, segmenter modes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from safeland.cli.main import main
from safeland.recording.reader import open_flight

from .conftest import Recorded

KEYS = {
    "frames",
    "frames_skipped",
    "duration_s",
    "wall_s",
    "realtime_factor",
    "phases",
    "selected_spots",
    "interventions",
}


def test_process_json_out_and_recorded(
    tmp_path: Path, recorded_flight: Recorded, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out.mcap"
    summary_path = tmp_path / "s.json"
    rc = main(
        [
            "process",
            "--no-progress",
            str(recorded_flight.path),
            "--segmenter",
            "truth",
            "--out",
            str(out),
            "--json",
            str(summary_path),
        ]
    )
    assert rc == 0, capsys.readouterr().err
    s = json.loads(summary_path.read_text())
    assert set(s) >= KEYS
    assert s["frames"] == len(recorded_flight.frames) and s["frames_skipped"] == 0
    assert s["duration_s"] == pytest.approx(
        (recorded_flight.frames[-1].stamp_ns - recorded_flight.frames[0].stamp_ns) / 1e9, abs=1e-3
    )
    assert s["realtime_factor"] > 0
    assert s["phases"][0]["t_s"] == 0.0
    for sp in s["selected_spots"]:
        assert set(sp) == {"t_s", "x_m", "y_m", "clearance_m", "class"}
    # the recording holds our earlier decisions (PerceptionOnly): compared stamp by stamp
    assert s["comparison"]["states_compared"] == len(recorded_flight.frames)
    # --out is self-contained: inputs copied, our old outputs kept under /recorded
    with open_flight(out) as flight:
        assert flight.roles["camera"] == "/camera/image/compressed"
        assert "/recorded/safeland/state" in flight.types
        assert len(list(flight.frames(images=False))) == len(recorded_flight.frames)
        assert flight.counts["/safeland/state"] == len(recorded_flight.frames)
    # re-processing the output with the same segmenter reproduces its decisions exactly
    s2_path = tmp_path / "s2.json"
    assert (
        main(["process", "--no-progress", str(out), "--segmenter", "truth", "--json", str(s2_path)])
        == 0
    )
    s2 = json.loads(s2_path.read_text())
    cmp = s2["comparison"]
    assert cmp["states_compared"] == len(recorded_flight.frames)
    assert cmp["phase_mismatches"] == 0 and cmp["spot_mismatches"] == 0
    assert s2["phases"] == s["phases"] and s2["selected_spots"] == s["selected_spots"]
    # --segmenter recorded reuses the stored segmentation
    s3_path = tmp_path / "s3.json"
    assert (
        main(
            [
                "process",
                "--no-progress",
                str(out),
                "--segmenter",
                "recorded",
                "--json",
                str(s3_path),
            ]
        )
        == 0
    )
    s3 = json.loads(s3_path.read_text())
    assert s3["diagnostics"]["segmenter"] == "recorded" and s3["frames"] == s["frames"]
    capsys.readouterr()


def test_process_bad_topic_and_missing_truth(
    tmp_path: Path, recorded_flight: Recorded, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["process", "--no-progress", str(recorded_flight.path), "--topic", "pose"]) == 2
    assert "expected ROLE=/topic" in capsys.readouterr().err
    assert (
        main(["process", "--no-progress", str(recorded_flight.path), "--topic", "camera=/nope"])
        == 2
    )
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no such topic" in err
    size = recorded_flight.path.stat().st_size
    assert (
        main(
            [
                "process",
                "--no-progress",
                str(recorded_flight.path),
                "--out",
                str(recorded_flight.path),
            ]
        )
        == 2
    )
    assert "would overwrite" in capsys.readouterr().err
    assert recorded_flight.path.stat().st_size == size
