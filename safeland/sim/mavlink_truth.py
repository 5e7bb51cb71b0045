"""Simulator truth over MAVLink: what the simulated vehicle sends beside its telemetry.

Standard messages carry it, so any router forwards them: DEBUG_FLOAT_ARRAY named "sim_people"
holds people positions (world ENU, metres) as [count, x0, y0, x1, y1, ...] in chunks by
`array_id`; NAMED_VALUE_INT "sim_seed" and "sim_scene" announce the world. Real vehicles never send
them. `SimTruthDecoder` plugs into a `MavlinkLink` as a message hook.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["SIM_PEOPLE_NAME", "SIM_SCENE_NAME", "SIM_SEED_NAME", "SimTruth", "SimTruthDecoder"]

SIM_PEOPLE_NAME = "sim_people"
SIM_SEED_NAME = "sim_seed"
SIM_SCENE_NAME = "sim_scene"


@dataclass(frozen=True, slots=True)
class SimTruth:
    """Simulator truth the simulated vehicle sends alongside its telemetry (never by real ones).

    Attributes:
        stamp_ns: wall time of the newest people message.
        people_xy_m: (K, 2) people positions in the world (ENU), metres.
        seed: the simulator world's seed, or None before it was announced.
        scene: index into `safeland.sim.world.SCENES`, or None.
    """

    stamp_ns: int
    people_xy_m: npt.NDArray[np.float64]
    seed: int | None
    scene: int | None = None


class SimTruthDecoder:
    """Decodes the simulated vehicle's truth messages; `link.add_message_hook(decoder)`."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._people: npt.NDArray[np.float64] = np.zeros((0, 2))
        self._people_stamp_ns = 0
        self._seed: int | None = None
        self._scene: int | None = None
        self._chunks: dict[int, list[float]] = {}

    def __call__(self, msg: Any, stamp_ns: int) -> None:
        mtype = msg.get_type()
        if mtype == "DEBUG_FLOAT_ARRAY" and str(msg.name).rstrip("\x00") == SIM_PEOPLE_NAME:
            self._on_people(msg, stamp_ns)
        elif mtype == "NAMED_VALUE_INT":
            name = str(msg.name).rstrip("\x00")
            with self._lock:
                if name == SIM_SEED_NAME:
                    self._seed = int(msg.value)
                elif name == SIM_SCENE_NAME:
                    self._scene = int(msg.value)

    def truth(self) -> SimTruth:
        """People positions and world seed (empty until the vehicle sent them)."""
        with self._lock:
            return SimTruth(self._people_stamp_ns, self._people.copy(), self._seed, self._scene)

    def _on_people(self, msg: Any, stamp_ns: int) -> None:
        data = [float(v) for v in msg.data]
        idx = int(msg.array_id)
        count = int(data[0]) if data and math.isfinite(data[0]) else 0
        with self._lock:
            if idx == 0:
                self._chunks = {}
            self._chunks[idx] = data[1:]
            flat = [v for k in sorted(self._chunks) for v in self._chunks[k]]
            if len(flat) >= 2 * count:
                xy = np.asarray(flat[: 2 * count], dtype=np.float64).reshape(-1, 2)
                self._people = xy[np.all(np.isfinite(xy), axis=1)]
                self._people_stamp_ns = stamp_ns
