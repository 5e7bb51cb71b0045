"""Fixtures: synthetic flights recorded by our own Recorder (real MCAP files in tmp folders)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

from safeland.core.decision import Decision
from safeland.core.pipeline import Frame, LandingPipeline
from safeland.recording.recorder import Recorder
from safeland.segmentation import TruthSegmenter

from .flightgen import World, flight_frames


@dataclass
class Recorded:
    path: Path
    frames: list[Frame]
    decisions: list[Decision]


def record(path: Path, frames: list[Frame], **kwargs: object) -> Recorded:
    """Run the pipeline (PerceptionOnly) on the frames and record inputs and outputs."""
    pipe = LandingPipeline(segmenter=TruthSegmenter())
    decisions = []
    with Recorder(path, **kwargs) as rec:  # type: ignore[arg-type]
        for f in frames:
            d = pipe.step(f)
            decisions.append(d)
            rec.write_frame(f)
            rec.write_people(f.stamp_ns, f.people_xy_m)
            rec.write_decision(d)
    return Recorded(path, frames, decisions)


@pytest.fixture(scope="session")
def synthetic_frames() -> list[Frame]:
    return flight_frames(n=24, world=World(people_xy_m=[(3.0, 4.0)]))


@pytest.fixture(scope="session")
def recorded_flight(
    tmp_path_factory: pytest.TempPathFactory, synthetic_frames: list[Frame]
) -> Recorded:
    return record(tmp_path_factory.mktemp("flight") / "flight.mcap", synthetic_frames)
