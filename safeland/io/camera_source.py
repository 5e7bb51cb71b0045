"""Live camera sources: OpenCV URIs, and `sim:` which renders the simulator's world live.

`open_camera(uri, ...)` returns a `CameraSource` (a context manager) whose thread keeps the newest
frame; `wait_frame(after_seq, timeout_s)` hands it over. URIs:

- `0`, `1`, ...: a V4L2 / webcam device index;
- a path to a video file (played at its own frame rate, or `fps`);
- `rtsp://...`, `http(s)://...`: a network stream (FFmpeg);
- a GStreamer pipeline (anything containing ` ! `, ending in `appsink`);
- `sim:` (optionally `sim:seed=3,scene=urban,fps=10,width=640,height=480,hfov=60`): renders
  the simulator's world from the live MAVLink pose, with the people the simulated vehicle
  reports. The world's seed and scene default to what the simulated vehicle announces.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import numpy.typing as npt

from ..camera import PinholeCamera
from ..config import CameraConfig
from ..errors import InvalidInputError
from ..geometry import T_body_cam_nadir

if TYPE_CHECKING:
    from .mavlink import MavlinkLink

__all__ = ["CameraFrame", "CameraSource", "OpenCVCamera", "SimCamera", "open_camera"]


@dataclass(frozen=True, slots=True)
class CameraFrame:
    """One frame from a live source.

    Attributes:
        seq: 1, 2, ... per source.
        stamp_ns: wall time of capture (time.time_ns).
        rx_s: monotonic time of capture.
        image: BGR uint8 (H, W, 3).
        camera: intrinsics at the image size.
        T_world_body: the pose the frame was taken at, when the source knows it (`sim:`).
        agl_m: the AGL the frame was taken at, when the source knows it.
        truth_classes: simulator truth ids (H, W), `sim:` only.
        people_xy_m: simulator truth people (K, 2), `sim:` only.
    """

    seq: int
    stamp_ns: int
    rx_s: float
    image: npt.NDArray[np.uint8]
    camera: PinholeCamera
    T_world_body: npt.NDArray[np.float64] | None = None
    agl_m: float | None = None
    truth_classes: npt.NDArray[np.uint8] | None = None
    people_xy_m: npt.NDArray[np.float64] | None = None


class CameraSource(Protocol):
    """A running live camera."""

    uri: str
    #: True when the frames carry simulator truth (the truth segmenter can run)
    has_truth: bool

    def start(self) -> None: ...

    def close(self) -> None: ...

    def wait_frame(self, after_seq: int, timeout_s: float) -> CameraFrame | None: ...

    def __enter__(self) -> CameraSource: ...

    def __exit__(self, *exc: object) -> None: ...


class _ThreadedSource:
    """Shared plumbing: a capture thread, the newest frame, a condition to wait on."""

    uri: str = ""
    has_truth = False

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._latest: CameraFrame | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._seq = 0
        self.error: str | None = None
        self.frames = 0

    def __enter__(self) -> _ThreadedSource:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def start(self) -> None:
        """Start the capture thread (idempotent)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="camera", daemon=True)
            self._thread.start()

    def close(self) -> None:
        """Stop the capture thread."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
            self._thread = None
        self._release()

    def _release(self) -> None:
        pass

    def _run(self) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    def _publish(self, frame_fn: Callable[[int], CameraFrame]) -> None:
        with self._cond:
            self._seq += 1
            self._latest = frame_fn(self._seq)
            self.frames += 1
            self._cond.notify_all()

    def wait_frame(self, after_seq: int, timeout_s: float) -> CameraFrame | None:
        """The newest frame with seq > `after_seq`, waiting up to `timeout_s`; None on timeout."""
        with self._cond:
            self._cond.wait_for(
                lambda: self._latest is not None and self._latest.seq > after_seq, timeout_s
            )
            f = self._latest
            return f if f is not None and f.seq > after_seq else None


def _plain_frame(
    stamp_ns: int, rx_s: float, image: npt.NDArray[np.uint8], cam: PinholeCamera, seq: int
) -> CameraFrame:
    return CameraFrame(seq, stamp_ns, rx_s, image, cam)


def _camera_for(cfg: CameraConfig, width: int, height: int) -> PinholeCamera:
    return PinholeCamera.from_hfov(width, height, cfg.hfov_deg, tuple(cfg.distortion))


class OpenCVCamera(_ThreadedSource):
    """Any source OpenCV's VideoCapture opens: device index, file, RTSP, GStreamer pipeline.

    Intrinsics come from `CameraConfig` (hfov, distortion) at the stream's actual size.

    Raises:
        InvalidInputError: the source cannot be opened or yields no frame.
    """

    def __init__(self, uri: str, *, config: CameraConfig | None = None, fps: float = 0.0) -> None:
        super().__init__()
        import cv2

        self.uri = uri
        self._cfg = config or CameraConfig()
        text = uri.strip()
        if text.isdigit():
            cap = cv2.VideoCapture(int(text))
            self._is_file = False
        elif " ! " in text:
            cap = cv2.VideoCapture(text, cv2.CAP_GSTREAMER)
            self._is_file = False
        elif "://" in text:
            cap = cv2.VideoCapture(text, cv2.CAP_FFMPEG)
            self._is_file = False
        else:
            if not Path(text).is_file():
                raise InvalidInputError(f"camera: {text}: no such file or device")
            cap = cv2.VideoCapture(text)
            self._is_file = True
        if not cap.isOpened():
            cap.release()
            raise InvalidInputError(f"camera: OpenCV cannot open {uri!r}")
        self._cap = cap
        src_fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self._period_s = 1.0 / fps if fps > 0 else (1.0 / src_fps if src_fps > 0 else 0.1)
        self._cam: PinholeCamera | None = None

    def _release(self) -> None:
        with contextlib.suppress(Exception):
            self._cap.release()

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            ok, img = self._cap.read()
            if not ok or img is None:
                if self._is_file:
                    self.error = "end of file"
                    return
                time.sleep(0.05)
                continue
            if img.ndim == 2:
                import cv2

                img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
            h, w = img.shape[:2]
            if self._cam is None or (self._cam.width_px, self._cam.height_px) != (w, h):
                self._cam = _camera_for(self._cfg, w, h)
            cam = self._cam
            stamp, rx = time.time_ns(), time.monotonic()
            image: npt.NDArray[np.uint8] = np.ascontiguousarray(img, dtype=np.uint8)
            self._publish(partial(_plain_frame, stamp, rx, image, cam))
            if self._is_file:  # a file plays at its frame rate, not as fast as it decodes
                next_t += self._period_s
                self._stop.wait(max(0.0, next_t - time.monotonic()))


@dataclass(frozen=True, slots=True)
class SimCameraSpec:
    """Parsed `sim:key=value,...`."""

    seed: int | None = None
    scene: str | None = None
    fps: float = 10.0
    width_px: int | None = None
    height_px: int | None = None
    hfov_deg: float | None = None
    noise: float = 0.0
    extra: dict[str, str] = field(default_factory=dict)

    @classmethod
    def parse(cls, uri: str) -> SimCameraSpec:
        """`sim:` or `sim:seed=3,scene=urban,fps=10,width=640,height=480,hfov=60,noise=3`.

        Raises:
            InvalidInputError: an unknown key or a bad value.
        """
        body = uri[len("sim:") :].strip().lstrip("/")
        vals: dict[str, Any] = {}
        for item in filter(None, (p.strip() for p in body.replace(";", ",").split(","))):
            key, _, value = item.partition("=")
            try:
                if key == "seed":
                    vals["seed"] = int(value)
                elif key == "scene":
                    vals["scene"] = value
                elif key == "fps":
                    vals["fps"] = float(value)
                elif key in ("width", "height"):
                    vals[f"{key}_px"] = int(value)
                elif key == "hfov":
                    vals["hfov_deg"] = float(value)
                elif key == "noise":
                    vals["noise"] = float(value)
                else:
                    raise InvalidInputError(
                        f"camera: unknown sim: option {key!r} (seed, scene, fps, width, height, "
                        "hfov, noise)"
                    )
            except ValueError as err:
                raise InvalidInputError(f"camera: bad value in sim: option {item!r}") from err
        spec = cls(**vals)
        if not (math.isfinite(spec.fps) and 0 < spec.fps <= 100):
            raise InvalidInputError(f"camera: sim: fps must be in (0, 100], got {spec.fps}")
        return spec


class SimCamera(_ThreadedSource):
    """Renders the simulator's world from the live MAVLink pose at `fps`.

    The world comes from `seed` / `scene` (or what the simulated vehicle announces over
    MAVLink); people positions come from the vehicle's DEBUG_FLOAT_ARRAY "sim_people". No pose
    (link lost, NaN telemetry) means no frame: the camera stalls, like a real one would be useless.
    """

    has_truth = True

    def __init__(
        self,
        uri: str,
        link: MavlinkLink,
        *,
        config: CameraConfig | None = None,
        T_body_cam: npt.NDArray[np.float64] | None = None,
    ) -> None:
        super().__init__()
        self.uri = uri
        self.spec = SimCameraSpec.parse(uri)
        cfg = config or CameraConfig()
        w = self.spec.width_px or cfg.width_px
        h = self.spec.height_px or cfg.height_px
        self.camera = PinholeCamera.from_hfov(
            w, h, self.spec.hfov_deg or cfg.hfov_deg, tuple(cfg.distortion)
        )
        self.T_body_cam = (
            T_body_cam if T_body_cam is not None else T_body_cam_nadir(cfg.mount_pitch_deg)
        )
        self._link = link
        self._world: Any = None
        self._world_key: tuple[int, str] | None = None
        self._rng = np.random.default_rng(self.spec.seed or 0)
        #: wall time spent rendering the latest frames, seconds
        self.render_s: deque[float] = deque(maxlen=1000)

    def _world_for(self) -> Any:
        from ..sim.world import SCENES, World

        truth = self._link.sim_truth()
        seed = self.spec.seed if self.spec.seed is not None else truth.seed
        scene = self.spec.scene or (
            SCENES[truth.scene]
            if truth.scene is not None and 0 <= truth.scene < len(SCENES)
            else "industrial"
        )
        if seed is None:
            return None  # wait for the vehicle to announce its world
        key = (int(seed), scene)
        if key != self._world_key:
            self._world = World.generate(int(seed), scene)
            self._world_key = key
        return self._world

    def _run(self) -> None:
        from ..sim.render import render

        period = 1.0 / self.spec.fps
        next_t = time.monotonic()
        while not self._stop.is_set():
            next_t += period
            try:
                self._frame(render)
            except InvalidInputError as err:
                self.error = str(err)
            delay = next_t - time.monotonic()
            if delay < -period:
                next_t = time.monotonic()
                delay = 0.0
            self._stop.wait(max(0.0, delay))

    def _frame(self, render: Callable[..., Any]) -> None:
        world = self._world_for()
        tel = self._link.telemetry()
        if world is None or tel.T_world_body is None:
            return
        people = self._link.sim_truth().people_xy_m
        t0 = time.perf_counter()
        stamp, rx = time.time_ns(), time.monotonic()
        T_world_cam = tel.T_world_body @ self.T_body_cam
        rng = self._rng if self.spec.noise > 0 else None
        ids, bgr = render(
            world, self.camera, T_world_cam, people, rng=rng, sensor_noise=self.spec.noise
        )
        self.render_s.append(time.perf_counter() - t0)
        cam, T, agl = self.camera, tel.T_world_body, tel.agl_m
        self._publish(lambda seq: CameraFrame(seq, stamp, rx, bgr, cam, T, agl, ids, people))


def open_camera(
    uri: str,
    *,
    link: MavlinkLink | None = None,
    config: CameraConfig | None = None,
    fps: float = 0.0,
) -> CameraSource:
    """Open a live camera URI (see the module docstring); not started yet.

    Raises:
        InvalidInputError: empty or unopenable URI, bad `sim:` options, `sim:` without a link.
    """
    if not uri or not uri.strip():
        raise InvalidInputError("camera: empty URI")
    if uri.startswith("sim:"):
        if link is None:
            raise InvalidInputError("camera: sim: renders from the MAVLink pose; it needs a link")
        return SimCamera(uri, link, config=config)  # type: ignore[return-value]
    return OpenCVCamera(uri, config=config, fps=fps)  # type: ignore[return-value]
