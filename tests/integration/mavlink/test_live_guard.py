"""The live loop's edge guard on a real link (simulated vehicle in a thread, pymavlink over UDP):
no AGL -> no descent; a camera stall > 1 s mid-descent -> the descent pauses, then resumes."""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

from safeland.behavior.tree import LandingTree
from safeland.camera.source import CameraFrame
from safeland.core.config import SafelandConfig
from safeland.core.decision import Phase
from safeland.core.pipeline import LandingPipeline
from safeland.drive.live import LiveLoop, run_headless
from safeland.mavlink.commands import MAV_CMD, CommandLong
from safeland.mavlink.link import MavlinkLink
from safeland.segmentation.truth import TruthSegmenter
from safeland.sim.camera import SimCamera, open_sim_camera
from safeland.sim.mavlink_vehicle import MavlinkVehicle

from .support import free_udp_port, wait_for


class StallableCamera:
    """The real `sim:` camera, with a switch that withholds its frames (a frozen stream)."""

    has_truth = True

    def __init__(self, inner: SimCamera) -> None:
        self.inner = inner
        self.uri = inner.uri
        self.T_body_cam = inner.T_body_cam
        self.stalled = threading.Event()

    def start(self) -> None:
        self.inner.start()

    def close(self) -> None:
        self.inner.close()

    def __enter__(self) -> StallableCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def wait_frame(self, after_seq: int, timeout_s: float) -> CameraFrame | None:
        if self.stalled.is_set():
            time.sleep(timeout_s)
            return None
        return self.inner.wait_frame(after_seq, timeout_s)


def _rate(name: str, interval_us: float) -> CommandLong:
    from pymavlink.dialects.v20 import ardupilotmega as mav2

    msg_id = float(getattr(mav2, f"MAVLINK_MSG_ID_{name}"))
    return CommandLong(
        MAV_CMD.SET_MESSAGE_INTERVAL, (msg_id, interval_us, 0, 0, 0, 0, 0), label=f"test {name}"
    )


def test_no_agl_no_descent_and_camera_stall_pauses_the_descent() -> None:
    port = free_udp_port()
    veh = MavlinkVehicle(f"udpin:127.0.0.1:{port}", autopilot="px4", n_people=0, start_alt_m=16)
    vstop = threading.Event()
    vt = threading.Thread(target=veh.run, args=(vstop,), daemon=True)
    vt.start()
    link = MavlinkLink(f"udpout:127.0.0.1:{port}")
    cam: StallableCamera | None = None
    lstop = threading.Event()
    lt: threading.Thread | None = None
    try:
        link.connect(5.0)
        # the vehicle stops sending every AGL source
        for name in ("DISTANCE_SENSOR", "ALTITUDE"):
            link.send_command_long(_rate(name, -1.0))
        assert wait_for(lambda: link.telemetry().agl_m is None, 3.0)
        cfg = SafelandConfig()
        cam = StallableCamera(open_sim_camera("sim:", link, cfg.camera))  # type: ignore[arg-type]
        cam.start()
        pipe = LandingPipeline(cfg, segmenter=TruthSegmenter(), behavior=LandingTree(cfg))
        loop = LiveLoop(link, cam, pipe, exit_when_landed=True, log=lambda s: None)  # type: ignore[arg-type]
        result: dict[str, Any] = {}

        def drive() -> None:
            result["stats"] = run_headless(loop, stop=lstop, max_s=60)

        lt = threading.Thread(target=drive, daemon=True)
        lt.start()
        t0 = time.monotonic()
        z_min = 16.0

        def agl_guard_seen() -> bool:
            return any("no height above ground" in e.get("reason", "") for e in list(loop.events))

        # at least 4 s without AGL (longer when the machine is slow to start the loop)
        while time.monotonic() - t0 < 4.0 or (not agl_guard_seen() and time.monotonic() - t0 < 15):
            z_min = min(z_min, float(veh.model.T_world_body[2, 3]))
            time.sleep(0.05)
        assert z_min > 15.5, "descended without any height above ground"
        assert agl_guard_seen()
        # AGL back: the landing goes on
        for name in ("DISTANCE_SENSOR", "ALTITUDE"):
            link.send_command_long(_rate(name, 0.0))

        def descending() -> bool:
            z = float(veh.model.T_world_body[2, 3])
            return 6.0 < z < 12.0 and veh.velocity_enu[2] < -0.5

        assert wait_for(descending, 40.0)
        assert loop.latest_decision is not None and loop.latest_decision.phase is Phase.DESCEND
        cam.stalled.set()
        t_stall = time.monotonic()
        samples: list[tuple[float, float, float]] = []
        while time.monotonic() - t_stall < 3.0:
            samples.append(
                (
                    time.monotonic() - t_stall,
                    float(veh.model.T_world_body[2, 3]),
                    float(veh.velocity_enu[2]),
                )
            )
            time.sleep(0.02)
        cam.stalled.clear()
        late = [s for s in samples if s[0] >= 2.2]

        assert late and all(abs(vz) < 0.2 for _t, _z, vz in late), samples[::10]
        assert max(z for _t, z, _v in late) - min(z for _t, z, _v in late) < 0.2
        stall_ev = [e for e in list(loop.events) if "camera stalled" in e.get("reason", "")]
        assert stall_ev, [e.get("reason") for e in list(loop.events)][-10:]
        # the stream is back: the descent resumes and the vehicle lands
        assert wait_for(lambda: loop.landed, 40.0)
        assert float(np.asarray(veh.model.T_world_body)[2, 3]) < 0.1
    finally:
        lstop.set()
        if lt is not None:
            lt.join(timeout=5)
        if cam is not None:
            cam.close()
        link.close()
        vstop.set()
        vt.join(timeout=5)
