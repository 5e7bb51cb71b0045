"""`safeland demo`: the closed-loop simulator in the browser; also the test harness's builder."""

from __future__ import annotations

import sys
import threading
import webbrowser
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Protocol

from safeland.core.config import SafelandConfig
from safeland.core.errors import ConfigError
from safeland.core.segmenter import Segmenter
from safeland.drive.assembly import TRUTH_BACKENDS, build_segmenter
from safeland.segmentation.backends import shipped_model_dir
from safeland.sim.trial import ClosedLoop
from safeland.sim.world import SCENES
from webui.app import GroundStation, check_bind_host
from webui.gate import OperatorGate, generate_pin
from webui.recording import recorder_factory
from webui.session import DemoSettings, Loop, Session

__all__ = [
    "DemoApp",
    "build_demo",
    "camera_every",
    "demo_choices",
    "loop_factory",
    "serve_forever",
]


def demo_choices() -> dict[str, tuple[str, ...]]:
    """Segmenters and scenes the demo offers (what this installation can run)."""
    segs = ["truth", "noisy"]
    if shipped_model_dir().exists():
        segs.insert(0, "model")
    return {"segmenter": tuple(segs), "scene": tuple(SCENES)}


def loop_factory(
    config: SafelandConfig, *, perception_hz: float = 10.0
) -> Callable[[DemoSettings], Loop]:
    """Builds the simulator's closed loop (`safeland.sim.trial.ClosedLoop`) for a demo landing.

    The loop assembles its pipeline (`safeland.drive.assembly.build_pipeline`); the model is
    built by the same assembly once, on its first use, and shared by later landings.
    """
    models: dict[str, Segmenter] = {}

    def segmenter(name: str) -> str | Segmenter:
        if name in TRUTH_BACKENDS:
            return name  # "truth" | "noisy": built per landing (the noisy one seeded by it)
        if name not in models:  # load a model once, on its first use
            seg = build_segmenter(config, name, source="sim")
            if seg is None:
                raise ConfigError(f"--segmenter: {name!r} is not a segmenter the demo can run")
            models[name] = seg
        return models[name]

    def make(s: DemoSettings) -> Loop:
        return ClosedLoop(
            config,
            seed=s.seed,
            scene=s.scene,
            people=s.people,
            segmenter=segmenter(s.segmenter),
            perception_hz=perception_hz,
            sink=None,  # the session records each tick itself (one recorder per landing)
        )

    return make


#: segmenters that read the simulator's truth classes, not the camera image
TRUTH_SEGMENTERS = ("truth", "noisy")


def camera_every(settings: DemoSettings, perception_hz: float, *, camera_hz: float = 5.0) -> int:
    """Render the simulated camera on every n-th frame: at the camera panel's rate when only
    the panel shows the image (a truth-based segmenter), else every frame (the model)."""
    if settings.segmenter not in TRUTH_SEGMENTERS:
        return 1
    return max(1, int(round(perception_hz / camera_hz)))


@dataclass
class DemoApp:
    """A running demo: the session thread and the page."""

    session: Session
    station: GroundStation
    pin: str

    def stop(self) -> None:
        """Stop the page, then the session (closing its recorder)."""
        self.station.stop()
        self.session.stop()


def build_demo(
    *,
    config: SafelandConfig | None = None,
    host: str = "127.0.0.1",
    port: int = 8080,
    settings: DemoSettings | None = None,
    pin: str = "",
    record: str | Path | None = None,
    perception_hz: float = 10.0,
) -> DemoApp:
    """Start a demo session and its page (both threads running); `pin=""` disables operators."""
    check_bind_host(host, pin)
    cfg = config or SafelandConfig()
    gate = OperatorGate(pin)
    choices = demo_choices()
    s0 = settings or DemoSettings(scene=choices["scene"][0])
    if not s0.scene:
        s0 = replace(s0, scene=choices["scene"][0])
    if s0.scene not in choices["scene"]:
        raise ConfigError(
            f"--scene: unknown scene {s0.scene!r}; one of {', '.join(choices['scene'])}"
        )
    if s0.segmenter not in choices["segmenter"]:
        raise ConfigError(
            f"--segmenter: {s0.segmenter!r} not available; one of {', '.join(choices['segmenter'])}"
        )
    session = Session(
        loop_factory(cfg, perception_hz=perception_hz),
        s0,
        config=cfg,
        gate=gate,
        perception_hz=perception_hz,
        recorder_factory=None if record is None else recorder_factory(record),
        mode="demo",
        camera_every=lambda s: camera_every(s, perception_hz),
    )
    session.start()  # opens the first recording: a bad --record fails before the page exists
    try:
        station = GroundStation(
            session, gate, host=host, port=port, title="closed-loop demo", demo_choices=choices
        )
    except BaseException:
        session.stop()
        raise
    station.start()
    return DemoApp(session, station, pin)


class _Running(Protocol):
    """A running page (demo or replay)."""

    @property
    def station(self) -> GroundStation: ...

    def stop(self) -> None: ...


def serve_forever(app: _Running, *, open_browser: bool, announce: str = "") -> int:
    """Print the URL, optionally open a browser, and run until Ctrl-C."""
    url = app.station.url
    print(f"safeland: page at {url}", file=sys.stderr)
    if announce:
        print(announce, file=sys.stderr)
    if open_browser:
        threading.Thread(target=webbrowser.open, args=(url,), daemon=True).start()
    stop = threading.Event()
    try:
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        print("safeland: stopping", file=sys.stderr)
    finally:
        app.stop()
    return 0


def pin_from(arg: str | None, env: dict[str, str]) -> tuple[str, bool]:
    """The operator PIN from the flag or SAFELAND_OPERATOR_PIN; generates one when neither.

    Returns:
        (pin, generated).
    """
    if arg:
        return arg, False
    if env.get("SAFELAND_OPERATOR_PIN"):
        return env["SAFELAND_OPERATOR_PIN"], False
    return generate_pin(), True
