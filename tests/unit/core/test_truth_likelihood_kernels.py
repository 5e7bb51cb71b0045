"""The truth segmenter's block fractions and the map's likelihood preparation equal plain numpy
computations of the same operations bit for bit, on rendered frames and on edge cases."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safeland.core import _kernels
from safeland.core.classes import DYNAMIC_CLASSES, NUM_CLASSES, Cls
from safeland.segmentation import one_hot_downsample

PERSON = int(Cls.PERSON)


def ref_fractions(ids: npt.NDArray[np.uint8], f: int, conservative: bool) -> npt.NDArray:
    """Counts per f x f block over the whole block grid, times float32(1 / f**2) in float64,
    rounded to float32; a block holding a dynamic class is that class (person first)."""
    h, w = ids.shape[0] // f, ids.shape[1] // f
    blocks = ids[: h * f, : w * f].reshape(h, f, w, f).transpose(0, 2, 1, 3).reshape(h, w, -1)
    cnt = np.stack([(blocks == k).sum(-1) for k in range(NUM_CLASSES)])
    inv = np.float64(np.float32(1.0 / (f * f)))
    ref = (cnt.astype(np.float64) * inv).astype(np.float32)
    if conservative:
        for c in reversed(DYNAMIC_CLASSES):  # the first in the list is applied last: it wins
            hit = (blocks == c).any(-1)
            ref[:, hit] = 0.0
            ref[c, hit] = 1.0
    return ref


def ref_likelihood(probs: npt.NDArray[np.float32], rule: int) -> npt.NDArray[np.float32]:
    """Sanitise (NaN, negative -> 0; above 1e30 in float64 -> 1), then where the first argmax
    is person: person := 1 (rule 1), and the others := 0 (rule 2); as (h, w, C)."""
    L = probs.copy()
    L[np.isnan(L) | (L < 0)] = 0.0
    L[L.astype(np.float64) > 1e30] = 1.0
    if rule > 0 and L.shape[0] > PERSON:
        hit = (L.argmax(axis=0) == PERSON) & (L[PERSON] > 0)
        if rule == 2:
            L[:, hit] = 0.0
        L[PERSON, hit] = 1.0
    return np.ascontiguousarray(L.transpose(1, 2, 0))


def kernel_likelihood(probs: npt.NDArray[np.float32], rule: int) -> npt.NDArray[np.float32]:
    C, h, w = probs.shape
    out = np.full((h, w, C), np.nan, dtype=np.float32)
    _kernels.prepare_likelihood(np.ascontiguousarray(probs), rule, out)
    return out


def assert_bits_equal(a: npt.NDArray, b: npt.NDArray) -> None:
    assert a.shape == b.shape and a.dtype == b.dtype == np.float32
    np.testing.assert_array_equal(a.view(np.uint32), b.view(np.uint32))


@pytest.fixture(scope="module")
def rendered_frames() -> list[npt.NDArray[np.uint8]]:
    """Truth class images of a short simulated flight (people, vehicles, unlabelled pixels)."""
    from safeland.sim.trial import ClosedLoop

    loop = ClosedLoop(seed=3, segmenter="truth")
    frames = []
    for _ in range(60):
        if loop.done:
            break
        tick = loop.step()
        if tick.frame is not None and tick.frame.truth_classes is not None:
            frames.append(tick.frame.truth_classes.copy())
    assert len(frames) >= 5
    return frames[::6]


def blocky_ids(rng: np.random.Generator, H: int, W: int, f: int, pool: list[int]) -> npt.NDArray:
    """Mostly blocks of one id (as rendered frames are), some pixels of other ids."""
    coarse = rng.choice(pool, size=(H // f + 1, W // f + 1)).astype(np.uint8)
    ids = np.repeat(np.repeat(coarse, f, axis=0), f, axis=1)[:H, :W].copy()
    spots = rng.random((H, W)) < 0.05
    ids[spots] = rng.choice(pool, size=int(spots.sum()))
    return ids


POOL = [*range(NUM_CLASSES), 20, 37, 254, 255]


def test_block_fractions_on_rendered_frames(rendered_frames):
    for ids in rendered_frames:
        for f in (1, 2, 3, 4, 8):
            for conservative in (True, False):
                got = one_hot_downsample(ids, f, conservative_dynamic=conservative)
                assert_bits_equal(got, ref_fractions(ids, f, conservative))
        odd = ids[3:, 5:]  # neither side a multiple of the block size
        assert_bits_equal(one_hot_downsample(odd, 4), ref_fractions(odd, 4, True))


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    f=st.sampled_from([1, 2, 3, 4, 5, 6, 8, 12, 16]),
    H=st.integers(1, 70),
    W=st.integers(1, 70),
    conservative=st.booleans(),
)
def test_block_fractions_edge_cases(seed, f, H, W, conservative):
    if min(H, W) < f:  # too small for one block
        return
    rng = np.random.default_rng(seed)
    ids = blocky_ids(rng, H, W, f, POOL)
    got = one_hot_downsample(ids, f, conservative_dynamic=conservative)
    assert_bits_equal(got, ref_fractions(ids, f, conservative))


def test_block_fractions_special_blocks():
    ids = np.full((16, 24), 255, np.uint8)  # all unlabelled: all fractions 0
    assert_bits_equal(one_hot_downsample(ids, 4), ref_fractions(ids, 4, True))
    ids[:4, :4] = Cls.PERSON  # a block of one dynamic class
    ids[4:8, :4] = Cls.VEHICLE
    ids[5, 1] = Cls.PERSON  # person wins a block it shares with a vehicle
    ids[8:12, 4:8] = Cls.GRASS
    ids[9, 6] = 200  # an id >= 20 in a mixed block counts for nothing
    ids[12:16, 8:12] = np.arange(16, dtype=np.uint8).reshape(4, 4)  # 16 ids in one block
    ids[0:4, 12:16] = Cls.ROAD
    ids[3, 15] = Cls.DRONE  # a dynamic pixel in the block's last byte
    for conservative in (True, False):
        got = one_hot_downsample(ids, 4, conservative_dynamic=conservative)
        assert_bits_equal(got, ref_fractions(ids, 4, conservative))
    got = one_hot_downsample(ids, 4)
    assert got[PERSON, 1, 0] == 1.0 and got[:, 1, 0].sum() == 1.0
    assert got[Cls.DRONE, 0, 3] == 1.0
    wide = np.ascontiguousarray(np.zeros((16, 40), np.uint8)[:, 3:])  # odd width and stride
    wide[2, 7] = 5
    for f in (2, 4, 8):
        assert_bits_equal(one_hot_downsample(wide, f), ref_fractions(wide, f, True))


def test_prepare_likelihood_on_rendered_softmax(rendered_frames):
    for ids in rendered_frames:
        probs = one_hot_downsample(ids, 4)
        for rule in (0, 1, 2):
            assert_bits_equal(kernel_likelihood(probs, rule), ref_likelihood(probs, rule))


SPECIAL = np.array(
    [
        np.nan,
        -np.nan,
        np.inf,
        -np.inf,
        -1.0,
        -0.0,
        0.0,
        1e-40,
        0.5,
        1.0,
        2.0,
        np.float32(1e30),
        np.nextafter(np.float32(1e30), np.float32(0)),
        np.finfo(np.float32).max,
    ],
    dtype=np.float32,
)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    C=st.sampled_from([1, 9, 10, 12, NUM_CLASSES, 23]),
    h=st.integers(1, 19),
    w=st.integers(1, 37),
    rule=st.sampled_from([0, 1, 2]),
)
def test_prepare_likelihood_edge_cases(seed, C, h, w, rule):
    rng = np.random.default_rng(seed)
    probs = rng.random((C, h, w), dtype=np.float32)
    special = rng.random((C, h, w)) < 0.3
    probs[special] = rng.choice(SPECIAL, size=int(special.sum()))
    if C > PERSON:  # pixels where person is the (first) maximum, and ties with it
        probs[PERSON, rng.random((h, w)) < 0.3] = 0.9
        tie = rng.random((h, w)) < 0.2
        probs[0, tie] = probs[PERSON, tie]
    assert_bits_equal(kernel_likelihood(probs, rule), ref_likelihood(probs, rule))


def test_prepare_likelihood_on_a_map_sized_softmax():
    rng = np.random.default_rng(7)
    probs = rng.dirichlet(np.ones(NUM_CLASSES), size=(120, 160)).astype(np.float32)
    probs = np.ascontiguousarray(probs.transpose(2, 0, 1))
    probs[PERSON, 50:60, 70:90] = 2.0
    probs[:, 0, : SPECIAL.size] = SPECIAL  # each class one special value
    probs[PERSON, 1, : SPECIAL.size] = SPECIAL  # person: special, the others ordinary
    for rule in (0, 1, 2):
        assert_bits_equal(kernel_likelihood(probs, rule), ref_likelihood(probs, rule))
