"""A simulated landing as a MAVLink tlog (real pymavlink encoding) plus an MP4 (cv2, mp4v).

`fly(tmp, ...)` flies one short closed-loop landing (no people, 160 x 120 camera, from 20 m) with
`ColourSegmenter` (nearest class colour of the simulator's palette, static classes only: a
segmenter that reads the image, so the video's frames decide), records every telemetry pose the
tree saw, and writes them as a PX4-like tlog (LOCAL_POSITION_NED, ATTITUDE_QUATERNION,
DISTANCE_SENSOR, HEARTBEAT) whose t_s = 0 is `LOG_LEAD_S` before the simulation's t = 0 (hovering
at the first pose until then), the frames as an MP4 (first frame at log t = LOG_LEAD_S, not a whole
number of frames) and again from frame `skip` on (first frame at log t = skip / 10 + LOG_LEAD_S).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from safeland.core.camera import PinholeCamera
from safeland.core.classes import DYNAMIC_CLASSES, NUM_CLASSES
from safeland.core.config import SafelandConfig
from safeland.core.geometry import enu_flu_to_ned_frd, quat_from_rot
from safeland.core.segmenter import Segmentation
from safeland.segmentation.truth import one_hot_downsample
from safeland.sim.render import BGR_BY_CLASS
from safeland.sim.trial import ClosedLoop

#: the tlog starts this long before the simulation's t = 0 (so no offset is a whole frame)
LOG_LEAD_S = 0.537
UNIX0_S = 1_760_000_000.0
FPS = 10


def small_config() -> SafelandConfig:
    cfg = SafelandConfig()
    # the configured camera is the one that filmed the video: the simulator's lens, here the
    # 60 degrees it had when these flights' sync and decision timings were checked
    camera = replace(cfg.camera, width_px=160, height_px=120, hfov_deg=60.0)
    return replace(cfg, camera=camera, sim=replace(cfg.sim, camera_hfov_deg=60.0))


class ColourSegmenter:
    """Class of the nearest simulator base colour (static classes only), as class fractions at
    half resolution: a segmenter that reads the image. Brightness and chromaticity both count
    (the renderer's texture scales brightness), after a light blur against the texture."""

    name = "colour"

    def __init__(self) -> None:
        static = [c for c in range(NUM_CLASSES) if c not in DYNAMIC_CLASSES and c != 19]
        self.ids = np.asarray(static, dtype=np.uint8)
        self.feats = self._features(BGR_BY_CLASS[self.ids].astype(np.float32))

    @staticmethod
    def _features(bgr: np.ndarray) -> np.ndarray:
        chroma = bgr / (bgr.sum(-1, keepdims=True) + 1.0)
        return np.concatenate([bgr / 255.0, 3.0 * chroma], -1)

    def segment(self, frame: Any) -> Segmentation:
        img = cv2.GaussianBlur(frame.image.astype(np.float32), (0, 0), 1.0)
        f = self._features(img)
        d = ((f[:, :, None, :] - self.feats[None, None]) ** 2).sum(-1)
        ids = self.ids[np.argmin(d, axis=-1)]
        probs = one_hot_downsample(ids, 2, conservative_dynamic=False)
        cam: PinholeCamera = frame.camera.resized(probs.shape[2], probs.shape[1])
        return Segmentation(probs, cam)


class _Recording(ClosedLoop):
    """The closed loop, keeping every telemetry sample (t_ns, T_world_body, agl) it reports."""

    def __init__(self, *a: Any, **kw: Any) -> None:
        super().__init__(*a, **kw)
        self.samples: list[tuple[int, np.ndarray, float]] = []

    def _telemetry(self) -> tuple[np.ndarray, float]:
        T, agl = super()._telemetry()
        if not self.samples or self.samples[-1][0] != self.t_ns:
            self.samples.append((self.t_ns, T.copy(), float(agl)))
        return T, agl


@dataclass
class SimFlight:
    tlog: Path
    #: every frame (first at log t = LOG_LEAD_S) and the frames from `skip` on
    video: Path
    offset_s: float
    cut_video: Path
    cut_offset_s: float
    frames: int
    #: (t_s on the log's clock, phase) and (t_s, kind) of the simulator's own decisions
    phases: list[tuple[float, str]]
    events: list[tuple[float, str]]
    outcome: str
    camera: PinholeCamera
    #: every telemetry sample the tree saw: (sim t_ns, T_world_body, agl_m)
    samples: list[tuple[int, np.ndarray, float]]


def write_tlog(
    path: Path,
    samples: list[tuple[int, np.ndarray, float]],
    *,
    triggers_t_s: Sequence[float] = (),
    position: bool = True,
) -> None:
    """The samples as a tlog on the log's clock (sim t + LOG_LEAD_S), hovering at the first pose
    from log t = 0.04 s until the simulation starts; `triggers_t_s`: CAMERA_IMAGE_CAPTURED at
    those log times; `position` False: no LOCAL_POSITION_NED (a log without position)."""
    from pymavlink.dialects.v20 import common as mav2

    mav = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
    recs: list[tuple[float, int, bytes]] = []

    def put(t: float, m: Any) -> None:
        recs.append((t, len(recs), m.pack(mav)))

    t_end = samples[-1][0] / 1e9 + LOG_LEAD_S
    for t in np.arange(0.0, t_end, 1.0):
        put(float(t), mav.heartbeat_encode(2, 12, 129, (6 << 16), 4))
    prev = None
    _t0, T0, agl0 = samples[0]
    lead = [
        (int(round((t - LOG_LEAD_S) * 1e9)), T0, agl0) for t in np.arange(0.04, LOG_LEAD_S, 0.04)
    ]
    for t_ns, T, agl in (*lead, *samples):
        t = t_ns / 1e9 + LOG_LEAD_S
        ms = int(round(t * 1e3))
        p_ned, R_ned_frd = enu_flu_to_ned_frd(T)
        v = np.zeros(3) if prev is None else (p_ned - prev[1]) / max(t - prev[0], 1e-3)
        prev = (t, p_ned)
        if position:
            put(t, mav.local_position_ned_encode(ms, *map(float, p_ned), *map(float, v)))
        put(t, mav.attitude_quaternion_encode(ms, *map(float, quat_from_rot(R_ned_frd)), 0, 0, 0))
        put(t, mav.distance_sensor_encode(ms, 1, 4000, int(round(agl * 100)), 0, 0, 25, 0))
    for k, t in enumerate(triggers_t_s):
        ms = int(round(t * 1e3))
        q = [1.0, 0.0, 0.0, 0.0]
        put(t, mav.camera_image_captured_encode(ms, 0, 0, 0, 0, 0, 0, q, k, 1, b""))
    out = bytearray()
    for t, _k, raw in sorted(recs):
        out.extend(struct.pack(">Q", int(round((UNIX0_S + t) * 1e6))) + raw)
    path.write_bytes(bytes(out))


def fly(tmp: Path, *, skip: int = 3, seed: int = 2, altitude_m: float = 20.0) -> SimFlight:
    """Fly, write the tlog, the whole video and the video cut to start at frame `skip`."""
    cfg = small_config()
    loop = _Recording(
        cfg, seed=seed, people=0, segmenter=ColourSegmenter(), altitude_m=altitude_m, yaw_rad=0.4
    )
    fourcc = cv2.VideoWriter_fourcc(*"mp4v")
    video, cut = tmp / "flight.mp4", tmp / "cut.mp4"
    writer = cv2.VideoWriter(str(video), fourcc, FPS, (160, 120))
    cut_writer = cv2.VideoWriter(str(cut), fourcc, FPS, (160, 120))
    assert writer.isOpened() and cut_writer.isOpened()
    phases: list[tuple[float, str]] = []
    events: list[tuple[float, str]] = []
    last = None
    k = 0
    try:
        for tick in loop:
            for d in (*tick.telemetry, tick.decision):
                t = d.stamp_ns / 1e9 + LOG_LEAD_S
                if d.phase != last:
                    phases.append((t, d.phase.value))
                    last = d.phase
                events.extend((e.stamp_ns / 1e9 + LOG_LEAD_S, e.kind) for e in d.events)
            writer.write(tick.frame.image)
            if k >= skip:
                cut_writer.write(tick.frame.image)
            k += 1
    finally:
        writer.release()
        cut_writer.release()
        loop.close()
    tlog = tmp / "flight.tlog"
    write_tlog(tlog, loop.samples)
    assert loop.result is not None
    return SimFlight(
        tlog,
        video,
        LOG_LEAD_S,
        cut,
        skip / FPS + LOG_LEAD_S,
        k,
        phases,
        events,
        loop.result.outcome,
        loop.camera,
        loop.samples,
    )
