"""The one assembly: which segmenter each source and choice gets, and the pipeline it builds."""

from __future__ import annotations

import numpy as np
import pytest

from safeland.behavior.tree import LandingTree
from safeland.core.camera import PinholeCamera
from safeland.core.classes import Cls
from safeland.core.config import SafelandConfig, SegmentationConfig
from safeland.core.errors import SafelandError, SegmentationError
from safeland.core.geometry import make_T
from safeland.core.pipeline import Frame, LandingPipeline
from safeland.drive.assembly import (
    build_pipeline,
    build_segmenter,
    landing_tree,
    resolve_segmenter,
)
from safeland.segmentation import TruthSegmenter

CFG = SafelandConfig()
CAM = PinholeCamera.from_hfov(320, 240, 60.0)


def _cfg(backend: str) -> SafelandConfig:
    return SafelandConfig(segmentation=SegmentationConfig(backend=backend))


@pytest.mark.parametrize(
    ("source", "has_truth", "expected"),
    [
        ("sim", None, "truth"),
        ("recording", True, "truth"),
        ("recording", False, "model"),
        ("live", None, "model"),
        ("live", True, "truth"),
    ],
)
def test_auto_is_truth_where_the_frames_carry_it(source, has_truth, expected) -> None:  # type: ignore[no-untyped-def]
    assert resolve_segmenter("auto", CFG, source=source, has_truth=has_truth) == expected


def test_the_configured_truth_backend_falls_back_to_the_model_and_says_so() -> None:
    said: list[str] = []
    for backend in ("truth", "noisy"):
        got = resolve_segmenter(None, _cfg(backend), source="live", log=said.append)
        assert got == "model"
    assert len(said) == 2 and all("needs simulator truth" in s for s in said)
    # with truth it stays what is configured, and nothing is said
    assert resolve_segmenter(None, _cfg("noisy"), source="sim", log=said.append) == "noisy"
    assert resolve_segmenter(None, _cfg("onnx"), source="live", log=said.append) == "onnx"
    assert len(said) == 2


@pytest.mark.parametrize(
    ("segmenter", "source", "kwargs", "match"),
    [
        ("truth", "recording", {"has_truth": False}, "no simulator truth"),
        ("noisy", "live", {}, "no simulator truth"),
        ("recorded", "recording", {"has_recorded": False}, "no recorded segmentation"),
        ("recorded", "sim", {"has_recorded": True}, "no recorded segmentation"),
        ("bogus", "sim", {}, "one of auto, recorded, truth"),
        ("auto", "camera", {}, "one of sim, recording, live"),
    ],
)
def test_what_cannot_run_is_one_line(segmenter, source, kwargs, match) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(SegmentationError, match=match) as err:
        resolve_segmenter(segmenter, CFG, source=source, **kwargs)
    assert isinstance(err.value, SafelandError) and "\n" not in str(err.value)


def test_names_go_through_the_factory_and_instances_pass_through() -> None:
    seg = build_segmenter(CFG, "truth", source="sim")
    assert isinstance(seg, TruthSegmenter) and seg.downsample == 4
    mine = TruthSegmenter(downsample=2)
    assert build_segmenter(CFG, mine, source="live") is mine  # no truth check on an instance
    assert build_segmenter(CFG, "recorded", source="recording", has_recorded=True) is None


def _frames(n: int = 6):  # type: ignore[no-untyped-def]
    t = np.full((240, 320), Cls.GRASS, np.uint8)
    t[:, :60] = Cls.ROAD
    for i in range(n):
        yield Frame(
            stamp_ns=i * 100_000_000,
            camera=CAM,
            T_world_body=make_T(np.eye(3), [0.3 * i, 0.0, 30.0]),
            agl_m=30.0,
            truth_classes=t,
        )


def test_build_pipeline_is_the_landing_tree_over_the_picked_segmenter() -> None:
    pipe = build_pipeline(CFG, source="sim")
    tree = landing_tree(pipe)
    assert isinstance(tree, LandingTree) and isinstance(pipe.segmenter, TruthSegmenter)
    by_hand = LandingPipeline(
        CFG, segmenter=TruthSegmenter(downsample=4), behavior=LandingTree(CFG)
    )
    for f in _frames():
        a, b = pipe.step(f), by_hand.step(f)
        assert a.phase is b.phase and a.selected == b.selected and a.command == b.command
        assert np.array_equal(a.snapshot.classes, b.snapshot.classes)
    assert a.selected is not None  # the grass field was found: the comparison was not vacuous
    tree.close()
    with pytest.raises(TypeError, match="not a LandingTree"):
        landing_tree(LandingPipeline(CFG))
