"""The `sim:` camera: renders the simulator's world live from the MAVLink pose.

`sim:` (optionally `sim:seed=3,scene=urban,fps=10,width=640,height=480,hfov=60,noise=3`) renders
the world from the live pose with the people the simulated vehicle reports. The world's seed and
scene default to what the simulated vehicle announces, the field of view to the simulator's
default (90 degrees; `hfov=` changes it, `[sim]` does not: the scheme gets only `[camera]`).
Registered with
`safeland.camera.source.register_scheme` when `safeland.sim` is imported.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from safeland.camera.source import CameraFrame, CameraSource, _ThreadedSource
from safeland.core.camera import PinholeCamera
from safeland.core.config import SIM_CAMERA_HFOV_DEG, CameraConfig
from safeland.core.errors import InvalidInputError
from safeland.core.geometry import T_body_cam_nadir
from safeland.mavlink.link import MavlinkLink
from safeland.sim.mavlink_truth import SimTruthDecoder
from safeland.sim.render import render
from safeland.sim.world import SCENES, World

__all__ = ["SimCamera", "SimCameraSpec", "open_sim_camera"]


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
    MAVLink); people positions come from the vehicle's DEBUG_FLOAT_ARRAY "sim_people" (decoded by
    `truth`, a hook on the link). No pose
    (link lost, NaN telemetry) means no frame: the camera stalls, like a real one would be useless.
    """

    has_truth = True

    def __init__(
        self,
        uri: str,
        link: MavlinkLink,
        truth: SimTruthDecoder,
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
        # the simulator's default lens unless the URI names one ([camera]: size, distortion)
        hfov_deg = self.spec.hfov_deg or SIM_CAMERA_HFOV_DEG
        self.camera = PinholeCamera.from_hfov(w, h, hfov_deg, tuple(cfg.distortion))
        self.T_body_cam = (
            T_body_cam if T_body_cam is not None else T_body_cam_nadir(cfg.mount_pitch_deg)
        )
        self._link = link
        self._truth = truth
        self._world: Any = None
        self._world_key: tuple[int, str] | None = None
        self._rng = np.random.default_rng(self.spec.seed or 0)
        #: wall time spent rendering the latest frames, seconds
        self.render_s: deque[float] = deque(maxlen=1000)

    def _world_for(self) -> Any:
        truth = self._truth.truth()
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
        people = self._truth.truth().people_xy_m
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


def open_sim_camera(uri: str, link: object, config: CameraConfig | None) -> CameraSource:
    """The `sim:` scheme: a `SimCamera` on `link`, with a truth decoder hooked onto it.

    Raises:
        InvalidInputError: bad `sim:` options, or no MAVLink link to take the pose from.
    """
    if not isinstance(link, MavlinkLink):
        raise InvalidInputError("camera: sim: renders from the MAVLink pose; it needs a link")
    truth = SimTruthDecoder()
    link.add_message_hook(truth)
    return SimCamera(uri, link, truth, config=config)  # type: ignore[return-value]
