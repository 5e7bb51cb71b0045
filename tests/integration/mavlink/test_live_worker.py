"""The live loop's segmentation worker on a real link (simulated vehicle in a thread, pymavlink over
UDP), a real video file through OpenCV and the shipped model: the newest frame only, each frame
mapped with the pose of its arrival (not of the moment the worker got to it), a hung segmenter
holds the vehicle, a failed one ends the loop and every thread stops."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from safeland.behavior.tree import LandingTree
from safeland.camera.source import OpenCVCamera
from safeland.core.config import SafelandConfig, SegmentationConfig
from safeland.core.pipeline import Frame, LandingPipeline
from safeland.core.segmenter import Segmentation
from safeland.drive.live import LiveLoop, LiveStats, run_headless
from safeland.mavlink.link import MavlinkLink
from safeland.segmentation.factory import make_segmenter
from safeland.sim.mavlink_vehicle import MavlinkVehicle

from .support import free_udp_port, wait_for


class GatedModel:
    """The shipped model with an extra delay per frame (a slower computer), a gate that can
    hold it mid-frame (a hung accelerator) and a switch that makes it raise."""

    name = "model"

    def __init__(self, delay_s: float) -> None:
        self.inner = make_segmenter(SegmentationConfig(backend="model", threads=1))
        self.delay_s = delay_s
        self.gate = threading.Event()
        self.gate.set()
        self.fail = threading.Event()
        self.threads: set[str] = set()
        #: (frame stamp_ns, wall ns when segmentation began, frame position xyz)
        self.seen: list[tuple[int, int, np.ndarray]] = []

    def segment(self, frame: Frame) -> Segmentation:
        self.threads.add(threading.current_thread().name)
        self.seen.append((frame.stamp_ns, time.time_ns(), frame.T_world_body[:3, 3].copy()))
        if self.fail.is_set():
            raise RuntimeError("accelerator fault")
        self.gate.wait(10.0)
        time.sleep(self.delay_s)
        return self.inner.segment(frame)


def _video(path: Path, fps: float, seconds: float) -> Path:
    """A textured 320 x 240 video (moving noise, so no two frames are alike)."""
    rng = np.random.default_rng(0)
    base = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    base = cv2.GaussianBlur(base, (9, 9), 3)
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (320, 240))
    for i in range(int(fps * seconds)):
        x = (7 * i) % 320
        out.write(np.ascontiguousarray(base[i % 240 : i % 240 + 240, x : x + 320]))
    out.release()
    return path


class Flight:
    """A vehicle thread, a connected link, a started video camera and a live loop driven by
    `run_headless` in a thread; `close()` stops all of them."""

    def __init__(self, video: Path, model: GatedModel) -> None:
        port = free_udp_port()
        self.veh = MavlinkVehicle(
            f"udpin:127.0.0.1:{port}", autopilot="px4", n_people=0, start_alt_m=16
        )
        self._vstop = threading.Event()
        self._vt = threading.Thread(target=self.veh.run, args=(self._vstop,), daemon=True)
        self._vt.start()
        self.link = MavlinkLink(f"udpout:127.0.0.1:{port}")
        self.camera: OpenCVCamera | None = None
        self.stop = threading.Event()
        self.result: dict[str, Any] = {}
        self._lt: threading.Thread | None = None
        #: (wall ns, true vehicle position) sampled from the simulator at 200 Hz
        self.truth: list[tuple[int, np.ndarray]] = []
        self._sampler = threading.Thread(target=self._sample, daemon=True)
        try:
            self.link.connect(5.0)
            cfg = SafelandConfig()
            self.camera = OpenCVCamera(str(video), config=cfg.camera)
            self.camera.start()
            pipe = LandingPipeline(cfg, segmenter=model, behavior=LandingTree(cfg))  # type: ignore[arg-type]
            self.loop = LiveLoop(self.link, self.camera, pipe, log=lambda s: None)
            self._sampler.start()
            self._lt = threading.Thread(target=self._drive, daemon=True)
            self._lt.start()
        except BaseException:
            self.close()
            raise

    def _sample(self) -> None:
        while not self._vstop.is_set():
            self.truth.append(
                (time.time_ns(), np.asarray(self.veh.model.T_world_body)[:3, 3].copy())
            )
            time.sleep(0.005)

    def _drive(self) -> None:
        try:
            self.result["stats"] = run_headless(self.loop, stop=self.stop, max_s=60)
        except Exception as err:  # the test looks at it
            self.result["error"] = err

    def true_xyz(self, t_ns: int) -> np.ndarray:
        ts = np.array([t for t, _ in self.truth], dtype=np.float64)
        xyz = np.array([p for _, p in self.truth])
        return np.array([np.interp(float(t_ns), ts, xyz[:, k]) for k in range(3)])

    def finished(self, timeout_s: float) -> bool:
        if self._lt is not None:
            self._lt.join(timeout_s)
        return self._lt is None or not self._lt.is_alive()

    def close(self) -> None:
        self.stop.set()
        self.finished(10.0)
        if self.camera is not None:
            self.camera.close()
        self.link.close()
        self._vstop.set()
        self._vt.join(timeout=5)
        if self._sampler.is_alive():
            self._sampler.join(timeout=5)


def _commands(loop: LiveLoop) -> list[dict[str, Any]]:
    return [e for e in list(loop.events) if e.get("source") == "command"]


def test_newest_frame_only_with_the_pose_of_its_arrival(tmp_path: Path) -> None:
    # a 4 fps camera and a segmentation slower than its period (350 ms against 250 ms, so
    # frames are dropped however fast the machine): when the worker is free again, the newest
    # frame has waited up to 250 ms, while the vehicle searched on at 3 m/s
    model = GatedModel(delay_s=0.35)
    fl = Flight(_video(tmp_path / "cam.mp4", fps=4.0, seconds=40), model)
    try:
        assert wait_for(lambda: len(model.seen) >= 30, 40.0), len(model.seen)
        fl.stop.set()
        assert fl.finished(10.0)
        stats: LiveStats = fl.result["stats"]
    finally:
        fl.close()
    assert model.threads == {"live-segment"}  # never on the loop's thread
    assert fl.camera is not None
    # every frame the camera delivered was mapped or counted as dropped; no backlog
    assert stats.frames_dropped > 0
    assert stats.frames + stats.frames_dropped >= fl.camera.frames - 3
    assert stats.frame_age_ms_p50 < 1000.0, stats
    assert stats.segment_ms_p50 >= 350.0
    # the CPU figure leaves out the waiting (here the 350 ms sleep): what the model itself costs
    assert stats.segment_cpu_ms_p50 < stats.segment_ms_p50 - 150.0, stats
    assert 0.0 < stats.cpu_cores < 16.0, stats
    errs, at_pickup = [], []
    for stamp_ns, began_ns, xyz in model.seen[3:]:
        true_then = fl.true_xyz(stamp_ns)
        if (
            began_ns - stamp_ns < 120e6
            or np.linalg.norm(fl.true_xyz(stamp_ns + 50_000_000)[:2] - true_then[:2]) < 0.05
        ):
            continue  # picked up at once, or the vehicle held still: nothing to tell apart
        errs.append(float(np.linalg.norm(xyz[:2] - true_then[:2])))
        at_pickup.append(float(np.linalg.norm(fl.true_xyz(began_ns)[:2] - true_then[:2])))
    assert len(errs) >= 5, (len(errs), len(model.seen))
    # the frame's pose is where the camera was (one 30 Hz pose period at 3 m/s is 0.1 m);
    # pairing it with the telemetry of the moment the worker took it would be off by this much
    assert np.median(errs) < 0.5 * np.median(at_pickup), (errs, at_pickup)
    assert max(errs) < 0.5, errs


def test_hung_segmenter_holds_failed_segmenter_stops_the_loop(tmp_path: Path) -> None:
    model = GatedModel(delay_s=0.0)
    fl = Flight(_video(tmp_path / "cam.mp4", fps=10.0, seconds=40), model)
    try:
        assert wait_for(lambda: fl.loop.stats().frames >= 10, 30.0)
        assert wait_for(
            lambda: bool(_commands(fl.loop)) and _commands(fl.loop)[-1]["kind"] == "setpoint", 10.0
        ), _commands(fl.loop)[-3:]
        model.gate.clear()  # the next frame hangs in the segmenter
        t_hang = time.time_ns()
        time.sleep(3.0)
        frames_hung = fl.loop.stats().frames
        held = [c for c in _commands(fl.loop) if c["stamp_ns"] > t_hang]
        stale = [
            e
            for e in list(fl.loop.events)
            if e.get("kind") == "watchdog" and "perception stale" in e.get("reason", "")
        ]
        assert held and held[-1]["kind"] == "hold", held
        assert stale and stale[-1]["stamp_ns"] - t_hang < 1.8e9, stale[-1:]
        time.sleep(0.5)
        assert fl.loop.stats().frames == frames_hung  # nothing mapped while it hangs
        # the segmenter fails: the loop's thread raises it and every thread of the loop stops
        model.fail.set()
        model.gate.set()
        assert fl.finished(15.0)
    finally:
        model.gate.set()
        fl.close()
    err = fl.result.get("error")
    assert isinstance(err, RuntimeError) and "accelerator fault" in str(err), fl.result
    names = {t.name for t in threading.enumerate()}
    assert not names & {"live-segment", "live-telemetry"}, names


@pytest.fixture(autouse=True)
def _no_thread_left() -> Any:
    yield
    assert wait_for(
        lambda: not {t.name for t in threading.enumerate()} & {"live-segment", "live-telemetry"},
        5.0,
    )
