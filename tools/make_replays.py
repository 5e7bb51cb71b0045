"""Make the sample replays with the closed-loop simulator (`python tools/make_replays.py`).

Three flights, each an MCAP written by `safeland.recording.recorder.Recorder` (see README.md):

- clean_landing.mcap: seed 4, two people wandering nowhere near the zone: search, approach,
  descend, land.
- pause_resume.mcap: a scripted person who waits 11 m from the spot (outside the guard ring) and
  runs into the zone once the drone is below 6.5 m, arriving under the 5 m minimum radius
  altitude: the descent pauses, the person leaves after a second, the zone clears, the descent
  resumes and lands.
- abort_reroute.mcap: seed 15, the simulator's own intruder walks into the zone at about 10 m:
  abort, climb to the search altitude, reroute (searching: every known spot has the person in its
  guard ring), a new spot in view, land.

Every run is deterministic (seeded world, people and vehicle), so re-running this script gives the
same decisions. Flights start at 22 m and record 640 x 480 JPEG (quality 60) at 5 Hz with the map
grid once a second, so each file stays under 8 MB.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import numpy.typing as npt

from safeland.core.config import SafelandConfig, config_from_dict
from safeland.recording.recorder import Recorder
from safeland.sim.people import Crowd, Person
from safeland.sim.trial import ClosedLoop

HERE = Path(__file__).resolve().parent
ALTITUDE_M = 22.0
PERCEPTION_HZ = 5.0
JPEG_QUALITY = 60


class LowIntruder(Crowd):
    """One person who walks into the selected zone only below `enter_agl_m`, then leaves.

    While the drone descends onto a spot the person walks to a point `wait_m` from it (outside the
    zone); below `enter_agl_m` they walk to `inside_m` from the spot centre, stay `dwell_s`, and
    walk `leave_m` away. Deterministic: no random numbers after construction.
    """

    def __init__(
        self,
        start_xy_m: tuple[float, float],
        *,
        enter_agl_m: float = 4.0,
        wait_m: float = 3.5,
        inside_m: float = 0.6,
        dwell_s: float = 1.0,
        leave_m: float = 12.0,
        run_m_s: float = 3.0,
    ) -> None:
        super().__init__(0, np.random.default_rng(0))
        p = np.asarray(start_xy_m, dtype=np.float64)
        self.people = [Person(kind="intruder", pos=p.copy(), home=p.copy(), speed_m_s=1.5)]
        self.enter_agl_m = enter_agl_m
        self.wait_m, self.inside_m = wait_m, inside_m
        self.dwell_s, self.leave_m = dwell_s, leave_m
        self.run_m_s = run_m_s
        self.stage = "idle"
        self._zone: tuple[float, float] | None = None
        self._t_in = 0.0

    def _toward(self, p: Person, target: npt.NDArray[np.float64], speed: float, dt: float) -> bool:
        d = target - p.pos
        n = float(np.linalg.norm(d))
        if n <= speed * dt:
            p.pos = target.copy()
            return True
        p.pos = p.pos + d / n * speed * dt
        return False

    def step(
        self,
        dt_s: float,
        t_s: float,
        *,
        zone_xy_m: tuple[float, float] | None,
        descending: bool,
        agl_m: float,
        descent_speed_m_s: float = 2.0,
    ) -> None:
        p = self.people[0]
        if self.stage == "idle" and descending and zone_xy_m is not None:
            self._zone = zone_xy_m
            self.stage = "approach"
        if self.stage in ("idle", "done"):
            return
        assert self._zone is not None
        z = np.asarray(self._zone, dtype=np.float64)
        away = p.pos - z
        n = float(np.linalg.norm(away))
        u = away / n if n > 1e-6 else np.array([1.0, 0.0])
        if self.stage == "approach":
            self._toward(p, z + u * self.wait_m, 2.0, dt_s)
            if agl_m <= self.enter_agl_m:
                self.stage = "enter"
                p.log.append(f"{t_s:.2f}: walking in at {agl_m:.1f} m AGL")
        elif self.stage == "enter":
            if self._toward(p, z + u * self.inside_m, self.run_m_s, dt_s):
                self.stage, self._t_in = "dwell", t_s
                p.intrusions += 1
                p.log.append(f"{t_s:.2f}: in the zone")
        elif self.stage == "dwell":
            if t_s - self._t_in >= self.dwell_s:
                self.stage = "leave"
                self._exit = z + u * self.leave_m
        elif self.stage == "leave" and self._toward(p, self._exit, self.run_m_s, dt_s):
            self.stage = "done"
            p.log.append(f"{t_s:.2f}: left")


def _config(**sim: float) -> SafelandConfig:
    return config_from_dict(
        {"sim": {"altitude_m": ALTITUDE_M, "perception_hz": PERCEPTION_HZ, **sim}}
    )


def record(
    name: str,
    *,
    seed: int,
    people: int = 0,
    crowd: Crowd | None = None,
    out_dir: Path = HERE,
    max_time_s: float = 120.0,
    **sim: float,
) -> dict[str, object]:
    """Run one trial into `out_dir/name.mcap`; return its outcome and events."""
    cfg = _config(max_time_s=max_time_s, **sim)
    path = out_dir / f"{name}.mcap"
    meta = {"scenario": name, "seed": str(seed), "people": str(people)}
    with Recorder(path, jpeg_quality=JPEG_QUALITY, map_period_s=1.0, metadata=meta) as rec:
        loop = ClosedLoop(cfg, seed=seed, people=people, sink=rec, crowd=crowd)
        events = []
        while not loop.done:
            tick = loop.step()
            events += [(round(e.stamp_ns / 1e9, 2), e.kind, e.reason) for e in tick.events]
    size_mb = path.stat().st_size / 1e6
    return {
        "file": path.name,
        "outcome": loop.outcome,
        "t_s": round(loop.t_s, 1),
        "frames": loop.frames,
        "size_mb": round(size_mb, 2),
        "events": events,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=HERE, help="output folder")
    ap.add_argument("which", nargs="*", default=["clean_landing", "pause_resume", "abort_reroute"])
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for name in args.which:
        if name == "clean_landing":
            r = record(name, seed=4, people=2, out_dir=args.out)
        elif name == "pause_resume":
            # seed 4 selects the spot (-6.6, -5.4); the person starts 11 m east of it, outside the
            # guard ring (r_safe + guard_m = 9 m), and runs in from there once the drone is below
            # 6.5 m, reaching the zone below 5 m. A slow descent (0.6 m/s) keeps the pause's
            # overshoot small: every cell where the person was seen stays in view, so the zone
            # can clear (see README.md)
            crowd = LowIntruder((4.4, -5.4), enter_agl_m=6.5, wait_m=11.0)
            r = record(name, seed=4, crowd=crowd, out_dir=args.out, max_v_speed_m_s=0.6)
        elif name == "abort_reroute":
            r = record(name, seed=15, people=1, out_dir=args.out)
        else:
            print(f"unknown replay {name!r}", file=sys.stderr)
            return 2
        print(r)
    return 0


if __name__ == "__main__":
    sys.exit(main())
