"""Live camera sources: OpenCV URIs, and URI schemes that plug-ins register.

`open_camera(uri, ...)` returns a `CameraSource` (a context manager) whose thread keeps the newest
frame; `wait_frame(after_seq, timeout_s)` hands it over. URIs:

- `0`, `1`, ...: a V4L2 / webcam device index;
- a path to a video file (played at its own frame rate, or `fps`);
- `rtsp://...`, `http(s)://...`: a network stream (FFmpeg);
- a GStreamer pipeline (anything containing ` ! `, ending in `appsink`);
- a plug-in scheme registered with `register_scheme`: the simulator registers `sim:`
  (`safeland.sim.camera`), which renders its world from the live MAVLink pose.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from safeland.core.camera import PinholeCamera
from safeland.core.config import CameraConfig
from safeland.core.errors import InvalidInputError

__all__ = ["CameraFrame", "CameraSource", "OpenCVCamera", "open_camera", "register_scheme"]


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


#: opens a camera for a plug-in URI scheme: (uri, link, config) -> CameraSource
SchemeOpener = Callable[[str, Any, "CameraConfig | None"], CameraSource]

_SCHEMES: dict[str, SchemeOpener] = {}


def register_scheme(prefix: str, opener: SchemeOpener) -> None:
    """Open URIs that start with `prefix` (e.g. "sim:") with `opener(uri, link, config)`."""
    _SCHEMES[prefix] = opener


def open_camera(
    uri: str,
    *,
    link: object | None = None,
    config: CameraConfig | None = None,
    fps: float = 0.0,
) -> CameraSource:
    """Open a live camera URI (see the module docstring); not started yet.

    Raises:
        InvalidInputError: empty or unopenable URI, or a scheme's own refusal.
    """
    if not uri or not uri.strip():
        raise InvalidInputError("camera: empty URI")
    for prefix, opener in _SCHEMES.items():
        if uri.startswith(prefix):
            return opener(uri, link, config)
    if uri.startswith("sim:"):
        raise InvalidInputError("camera: sim: is the simulator's camera; import safeland.sim first")
    return OpenCVCamera(uri, config=config, fps=fps)  # type: ignore[return-value]
