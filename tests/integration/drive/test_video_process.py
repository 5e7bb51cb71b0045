"""`safeland process LOG --video VIDEO`: a simulated flight written as a real tlog + MP4.

The flight (`videoflight.fly`) lands under `ColourSegmenter`, a segmenter that reads the image,
so the re-run decides from the MP4's decoded frames and the tlog's poses and heights alone.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from safeland.cli.main import main
from safeland.core.errors import RecordingError, SafelandError
from safeland.drive.video_run import process_video
from safeland.recording.reader import open_flight
from safeland.recording.recorder import Recorder
from safeland.recording.timesync import MIN_SHARPNESS
from safeland.recording.video import (
    load_camera_info,
    open_telemetry,
    probe_video,
    sync_video,
    video_frames,
)
from tests.integration.drive.videoflight import (
    FPS,
    LOG_LEAD_S,
    UNIX0_S,
    ColourSegmenter,
    SimFlight,
    fly,
    small_config,
    write_tlog,
)

FRAME_S = 1.0 / FPS


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> SimFlight:
    return fly(tmp_path_factory.mktemp("videoflight"))


def _run(sim: SimFlight, log: Path, video: Path, **kw: Any) -> dict[str, Any]:
    lines: list[str] = []
    s = process_video(
        log,
        video,
        segmenter=ColourSegmenter(),
        config=small_config(),
        progress=False,
        log=lines.append,
        **kw,
    )
    s["_lines"] = lines
    return s


def _assert_decides_like_the_simulator(sim: SimFlight, s: dict[str, Any]) -> None:
    got = [(p["t_s"], p["phase"]) for p in s["phases"]]
    assert [p for _, p in got] == [p for _, p in sim.phases]
    for (t, _), (t_sim, _) in zip(got, sim.phases, strict=True):
        assert abs(t - t_sim) < FRAME_S
    sim_kinds = [k for _, k in sim.events if k in ("pause", "abort", "reroute")]
    assert [i["kind"] for i in s["interventions"]] == sim_kinds
    assert sim.outcome == "landed" and got[-1][1] == "LANDED"


def test_auto_sync_recovers_the_offset_and_the_rerun_decides_as_the_simulator(
    sim: SimFlight, tmp_path: Path
) -> None:
    out = tmp_path / "rerun.mcap"
    s = _run(sim, sim.tlog, sim.video, sync="auto", out=out)
    sync = s["sync"]
    assert sync["method"] == "auto"
    assert abs(sync["offset_s"] - sim.offset_s) < FRAME_S
    assert sync["sharpness"] >= MIN_SHARPNESS
    assert "image scale rate vs -vz/AGL" in sync["signals"]
    assert s["frames"] == sim.frames and s["frames_skipped"] == 0
    assert any("configured camera" in line for line in s["_lines"])
    _assert_decides_like_the_simulator(sim, s)

    # the MCAP is a recording like any other: frames, ENU poses interpolated to them, decisions
    assert out.is_file() and not list(tmp_path.glob(".*.part"))
    track = open_telemetry(sim.tlog)
    with open_flight(out) as flight:
        assert {"camera", "pose", "agl"} <= set(flight.roles)
        frames = list(flight.frames())
        assert len(frames) == sim.frames
        for fr in frames[::15]:
            T = track.pose.at(fr.stamp_ns)
            assert T is not None
            assert np.allclose(fr.T_world_body, T, atol=1e-3)
            assert fr.image is not None and fr.image.shape == (120, 160, 3)
        phases = [st.get("phase") for st in flight.recorded_states]
        assert phases[-1] == "LANDED"
    rep, rrd = tmp_path / "report.json", tmp_path / "rerun.rrd"
    assert main(["report", str(out), "--json", str(rep), "--out", str(tmp_path / "r.html")]) == 0
    assert json.loads(rep.read_text())["outcome"] == "landed"
    assert main(["export-rerun", "--out", str(rrd), str(out)]) == 0
    assert rrd.stat().st_size > 0


def test_the_cli_syncs_a_cut_video_and_reports_sync_in_json(
    sim: SimFlight, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    js = tmp_path / "s.json"
    rc = main(
        ["process", str(sim.tlog), "--video", str(sim.cut_video), "--sync", "auto"]
        + ["--json", str(js), "--no-progress"]
    )
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    s = json.loads(js.read_text())
    assert set(s["sync"]) >= {"method", "offset_s", "sharpness"}
    assert s["sync"]["method"] == "auto"
    assert abs(s["sync"]["offset_s"] - sim.cut_offset_s) < FRAME_S
    assert {"frames", "phases", "interventions", "diagnostics"} <= set(s)
    assert "sync auto: offset" in cap.err and "sharpness" in cap.err
    assert "the configured camera" in cap.err
    assert f"sync auto offset {s['sync']['offset_s']:+.3f} s" in cap.out


def test_trigger_sync_comes_first_then_a_given_offset(sim: SimFlight, tmp_path: Path) -> None:
    video = probe_video(sim.cut_video)
    n = sum(1 for _ in video_frames(video))
    log = tmp_path / "triggers.tlog"
    write_tlog(log, sim.samples, triggers_t_s=[sim.cut_offset_s + k * FRAME_S for k in range(n)])
    track = open_telemetry(log)
    assert len(track.triggers_t_s) == n
    s = sync_video(track, video)
    assert s.method == "trigger" and abs(s.offset_s - sim.cut_offset_s) < 0.002
    assert sync_video(track, video, "offset", 1.25).offset_s == 1.25
    with pytest.raises(SafelandError, match="--sync trigger: the log has 0 camera"):
        sync_video(open_telemetry(sim.tlog), video, "trigger")


def _ros_yaml(path: Path, w: int, h: int, fx: float) -> Path:
    path.write_text(
        f"image_width: {w}\nimage_height: {h}\ncamera_name: down\n"
        f"camera_matrix:\n  rows: 3\n  cols: 3\n  data: [{fx}, 0, 80.5, 0, {fx}, 60.5, 0, 0, 1]\n"
        "distortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n"
        "  data: [0, 0, 0, 0, 0]\n"
    )
    return path


def _opencv(path: Path, w: int, h: int, fx: float) -> Path:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", w)
    fs.write("image_height", h)
    fs.write("camera_matrix", np.array([[fx, 0, 79.0], [0, fx, 59.0], [0, 0, 1]]))
    fs.write("distortion_coefficients", np.zeros((1, 5)))
    fs.release()
    return path


def test_camera_info_files(sim: SimFlight, tmp_path: Path) -> None:
    for path in (
        _ros_yaml(tmp_path / "cam.yaml", 160, 120, 150.0),
        _opencv(tmp_path / "cv.yml", 160, 120, 150.0),
        _opencv(tmp_path / "cv.xml", 160, 120, 150.0),
    ):
        cam = load_camera_info(path, 160, 120)
        assert (cam.width_px, cam.height_px, cam.fx, cam.fy) == (160, 120, 150.0, 150.0), path
    out = tmp_path / "cam.mcap"
    yaml_path = tmp_path / "cam.yaml"
    s = _run(
        sim, sim.tlog, sim.video, camera_info=yaml_path, sync=f"offset={sim.offset_s}", out=out
    )
    assert s["camera"]["source"] == str(yaml_path) and s["camera"]["fx"] == 150.0
    assert any(line.startswith(f"camera: {yaml_path}") for line in s["_lines"])
    with open_flight(out) as flight:
        fr = next(iter(flight.frames()))
        assert fr.camera.fx == pytest.approx(150.0)


def test_a_recording_or_rosbag2_with_pose_and_agl_but_no_camera(
    sim: SimFlight, tmp_path: Path
) -> None:
    rec_path = tmp_path / "telemetry.mcap"
    base_ns = int(UNIX0_S * 1e9)
    lead_t = np.arange(0.04, LOG_LEAD_S, 0.04)
    _t0, T0, agl0 = sim.samples[0]
    rows = [(float(t), T0, agl0) for t in lead_t]
    rows += [(t_ns / 1e9 + LOG_LEAD_S, T, agl) for t_ns, T, agl in sim.samples]
    with Recorder(rec_path) as rec:
        for t, T, agl in rows:
            stamp = base_ns + int(round(t * 1e9))
            rec.write_pose(stamp, T)
            rec.write_agl(stamp, agl)
    s = _run(sim, rec_path, sim.video, sync="auto")
    assert s["log"]["kind"] == "recording"
    # the recording's t_s = 0 is its first message, the first hover pose at log t = 0.04 s
    assert abs(s["sync"]["offset_s"] - (sim.offset_s - lead_t[0])) < FRAME_S
    assert [p["phase"] for p in s["phases"]] == [p for _, p in sim.phases]
    # the same file as a rosbag2 folder (MCAP storage) gives the same telemetry and offset
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "bag_0.mcap").write_bytes(rec_path.read_bytes())
    (bag / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n"
        "  relative_file_paths: [bag_0.mcap]\n"
    )
    track = open_telemetry(bag)
    assert track.kind == "recording" and track.agl_source == "Range topic"
    sync = sync_video(track, probe_video(sim.video), "auto")
    assert abs(sync.offset_s - s["sync"]["offset_s"]) < 1e-3


def _refused(args: list[str], capsys: pytest.CaptureFixture[str], named: Path) -> str:
    rc = main(["process", "--no-progress", *args])
    lines = capsys.readouterr().err.strip().splitlines()
    assert rc == 2, lines
    # what it said before (the camera, the sync) and then the error, in one line
    errors = [ln for ln in lines if ln.startswith("safeland: error: ")]
    assert len(errors) == 1 and lines[-1] == errors[0], lines
    assert "Traceback" not in "\n".join(lines)
    assert str(named) in errors[0], errors
    return errors[0]


def test_bad_input_is_one_line_exit_2_and_nothing_written(
    sim: SimFlight, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out.mcap"
    log, video = str(sim.tlog), str(sim.video)
    o = ["--out", str(out)]

    bad = tmp_path / "bad.mp4"
    bad.write_bytes(np.random.default_rng(0).integers(0, 256, 50_000, np.uint8).tobytes())
    assert "does not decode" in _refused([log, "--video", str(bad), *o], capsys, bad)

    err = _refused([log, "--video", video, "--sync", "offset=100", *o], capsys, sim.video)
    assert "does not overlap" in err

    zero = _ros_yaml(tmp_path / "zero.yaml", 160, 120, 0.0)
    err = _refused([log, "--video", video, "--camera-info", str(zero), *o], capsys, zero)
    assert "focal length must be positive" in err
    big = _ros_yaml(tmp_path / "big.yaml", 640, 480, 500.0)
    err = _refused([log, "--video", video, "--camera-info", str(big), *o], capsys, big)
    assert "640x480" in err and "160x120" in err

    nopos = tmp_path / "nopos.tlog"
    write_tlog(nopos, sim.samples, position=False)
    assert "no position" in _refused([str(nopos), "--video", video, *o], capsys, nopos)

    # a log that neither climbs, sinks nor turns: nothing to correlate, refused as a flat peak
    hover = tmp_path / "hover.tlog"
    _t, T0, agl0 = sim.samples[0]
    write_tlog(hover, [(t, T0, agl0) for t, _T, _a in sim.samples])
    err = _refused([str(hover), "--video", video, "--sync", "auto", *o], capsys, sim.video)
    assert "flat correlation peak" in err

    err = _refused([log, "--video", video, "--sync", "trigger", *o], capsys, sim.tlog)
    assert "camera trigger" in err
    rc = main(["process", log, "--video", video, "--sync", "later"])
    assert rc == 2 and "--sync 'later'" in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.glob(".*.part"))


class _FailsAfter:
    """A segmenter that gives up on its 20th frame (a model that dies mid-flight)."""

    name = "fails"

    def __init__(self) -> None:
        self.inner = ColourSegmenter()
        self.n = 0

    def segment(self, frame: Any) -> Any:
        self.n += 1
        if self.n == 20:
            raise RecordingError("segmenter died")
        return self.inner.segment(frame)


def test_a_run_that_fails_half_way_leaves_no_file(sim: SimFlight, tmp_path: Path) -> None:
    out = tmp_path / "half.mcap"
    with pytest.raises(RecordingError, match="segmenter died"):
        process_video(
            sim.tlog,
            sim.cut_video,
            sync=f"offset={sim.cut_offset_s}",
            segmenter=_FailsAfter(),
            config=small_config(),
            out=out,
            progress=False,
        )
    assert not out.exists() and list(tmp_path.iterdir()) == []


def _turning_flight(tmp: Path, yaw: Any, t_v0: float, name: str) -> tuple[Path, Path]:
    """Hover at 15 m turning by `yaw(t)`: a tlog of 16 s and a rendered 11 s MP4 from t_v0."""
    from safeland.core.camera import PinholeCamera
    from safeland.core.geometry import T_body_cam_nadir, make_T, rot_from_euler
    from safeland.sim.render import render
    from safeland.sim.world import World

    world = World.generate(3, "rural", size_m=120.0, res_m=0.1)
    cam = PinholeCamera.from_hfov(160, 120, 60.0)

    def pose(t: float) -> np.ndarray:
        return make_T(rot_from_euler(0.0, 0.0, float(yaw(t))), [5.0, -3.0, 15.0])

    log, video = tmp / f"{name}.tlog", tmp / f"{name}.mp4"
    write_tlog(log, [(int(round(t * 1e9)), pose(t), 15.0) for t in np.arange(0.0, 16.0, 0.04)])
    vw = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (160, 120))
    for k in range(110):
        T_world_cam = pose(t_v0 + k * FRAME_S) @ T_body_cam_nadir(0.0)
        vw.write(render(world, cam, T_world_cam, rng=np.random.default_rng(k))[1])
    vw.release()
    return log, video


def test_auto_sync_by_image_rotation_against_the_yaw_rate(tmp_path: Path) -> None:
    log, video = _turning_flight(
        tmp_path, lambda t: 0.5 * np.sin(0.9 * t) + 0.3 * np.sin(2.3 * t + 1.0), 2.3, "turns"
    )
    s = sync_video(open_telemetry(log), probe_video(video), "auto")
    assert s.signals == ("image rotation vs yaw rate",)
    assert abs(s.offset_s - (2.3 + LOG_LEAD_S)) < FRAME_S
    assert s.sharpness is not None and s.sharpness >= MIN_SHARPNESS


def test_a_flat_peak_is_refused(tmp_path: Path) -> None:
    # turning back and forth every 2.5 s: every period matches as well as the true one
    log, video = _turning_flight(tmp_path, lambda t: 0.5 * np.sin(2 * np.pi * t / 2.5), 2.3, "p")
    with pytest.raises(
        SafelandError, match=r"flat correlation peak \(peak [0-9.]+, sharpness 0\.0"
    ):
        sync_video(open_telemetry(log), probe_video(video), "auto")
