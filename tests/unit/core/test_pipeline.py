"""The pure pipeline: frames in, decisions out, frame time only, bad input reported."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safeland.core.camera import PinholeCamera
from safeland.core.classes import NUM_CLASSES, Cls
from safeland.core.errors import InvalidInputError, SegmentationError
from safeland.core.geometry import make_T
from safeland.core.mapping import GroundMap
from safeland.core.pipeline import Frame, LandingPipeline, map_frame
from safeland.segmentation import Segmentation, TruthSegmenter, one_hot_downsample

CAM = PinholeCamera.from_hfov(640, 480, 60.0)


def truth_image():
    t = np.full((480, 640), Cls.GRASS, np.uint8)
    t[:, :120] = Cls.ROAD
    t[300:304, 400:403] = Cls.PERSON  # a few pixels wide
    return t


def frames(n=12, z=30.0):
    for i in range(n):
        yield Frame(
            stamp_ns=1_000_000_000 + i * 100_000_000,
            camera=CAM,
            T_world_body=make_T(np.eye(3), [0.5 * i, 0.0, z]),
            agl_m=z,
            truth_classes=truth_image(),
        )


def test_step_maps_finds_a_spot_and_times_every_stage():
    p = LandingPipeline(segmenter=TruthSegmenter())
    for f in frames():
        d = p.step(f)
    assert d.perceived and d.stamp_ns == f.stamp_ns
    assert d.selected is not None and d.selected.cls == Cls.GRASS
    for k in ("segment", "register", "footprint", "fuse", "classify", "spots", "behavior", "total"):
        assert k in d.timings_ms and d.timings_ms[k] >= 0
    assert (d.snapshot.classes == Cls.PERSON).any()  # the tiny person survived 1/4 resolution
    json.dumps(d.state_json())


def test_decisions_depend_on_frame_time_only():
    def run():
        p = LandingPipeline(segmenter=TruthSegmenter())
        return [p.step(f) for f in frames(8)]

    a, b = run(), run()
    for x, y in zip(a, b):
        assert x.selected == y.selected and x.phase == y.phase
        np.testing.assert_array_equal(x.snapshot.classes, y.snapshot.classes)


def test_nan_pose_and_bad_agl_are_reported_not_mapped():
    p = LandingPipeline(segmenter=TruthSegmenter())
    good = next(frames(1))
    p.step(good)
    before = p.snapshot.classes.copy()
    T = good.T_world_body.copy()
    T[2, 3] = np.nan
    for bad in (
        Frame(good.stamp_ns + 1, CAM, T, 30.0, truth_classes=truth_image()),
        Frame(good.stamp_ns + 2, CAM, good.T_world_body, float("nan"), truth_classes=truth_image()),
        Frame(good.stamp_ns + 3, CAM, good.T_world_body, -1.0, truth_classes=truth_image()),
    ):
        d = p.step(bad)
        assert not d.perceived and d.warnings
        np.testing.assert_array_equal(p.snapshot.classes, before)
    gm = GroundMap()
    seg = Segmentation(np.zeros((NUM_CLASSES, 120, 160), np.float32), CAM.resized(160, 120))
    with pytest.raises(InvalidInputError, match="pose"):
        map_frame(gm, Frame(0, CAM, T, 30.0), seg)
    with pytest.raises(InvalidInputError, match="agl"):
        map_frame(gm, Frame(0, CAM, good.T_world_body, 0.0), seg)
    wrong = Segmentation(np.zeros((NUM_CLASSES, 100, 160), np.float32), CAM.resized(160, 120))
    with pytest.raises(InvalidInputError, match="softmax"):
        map_frame(gm, Frame(0, CAM, good.T_world_body, 30.0), wrong)


def test_truth_segmenter_is_conservative_for_small_people():
    t = np.full((8, 8), Cls.GRASS, np.uint8)
    t[0, 0] = Cls.PERSON
    t[5, 5] = 255  # unlabelled counts for nothing
    p = one_hot_downsample(t, 4)
    assert p.shape == (NUM_CLASSES, 2, 2)
    assert p[Cls.PERSON, 0, 0] == 1.0 and p[:, 0, 0].sum() == 1.0
    assert p[Cls.GRASS, 1, 1] == pytest.approx(15 / 16)
    with pytest.raises(SegmentationError):
        TruthSegmenter().segment(Frame(0, CAM, np.eye(4), 1.0))


def test_bench_mapping_json(tmp_path):
    out = tmp_path / "b.json"
    r = subprocess.run(
        [sys.executable, "-m", "safeland", "bench", "mapping", "--frames", "5", "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert r.returncode == 0, r.stderr
    m = json.loads(out.read_text())["mapping"]
    assert set(m["step_ms"]) == {"p50", "p90"}
    assert {"register", "footprint", "fuse", "classify", "spots"} <= set(m["stages_ms"])
    assert m["bound_ms"] > 0 and m["ratio_to_bound"] > 0
    assert "step" in r.stdout


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), factor=st.sampled_from([1, 2, 4]))
def test_truth_block_fractions_match_a_numpy_reference(seed, factor):
    rng = np.random.default_rng(seed)
    ids = rng.choice([Cls.GRASS, Cls.ROAD, Cls.PERSON, Cls.VEHICLE, 255], size=(16, 24)).astype(
        np.uint8
    )
    got = one_hot_downsample(ids, factor)
    h, w = 16 // factor, 24 // factor
    blocks = ids.reshape(h, factor, w, factor).transpose(0, 2, 1, 3).reshape(h, w, -1)
    ref = np.stack([(blocks == k).sum(-1) for k in range(NUM_CLASSES)]).astype(np.float32)
    ref /= factor * factor
    for c in (Cls.VEHICLE, Cls.PERSON):  # person applied last: it wins a shared block
        hit = (blocks == c).any(-1)
        ref[:, hit] = 0.0
        ref[c, hit] = 1.0
    np.testing.assert_allclose(got, ref, atol=1e-7)
    plain = one_hot_downsample(ids, factor, conservative_dynamic=False)
    assert plain.sum(axis=0).max() <= 1.0 + 1e-6
