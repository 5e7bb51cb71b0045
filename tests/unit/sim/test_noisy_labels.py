"""The noisy segmenter's labels straight from the ids equal those of its block fractions."""

from __future__ import annotations

import numpy as np
import pytest

from safeland.core.classes import NUM_CLASSES, Cls
from safeland.sim import _noise_kernels
from safeland.sim.segmenters import NoisySegmenter, _label_people_ground, block_fractions


def _from_fractions(ids: np.ndarray, f: int) -> tuple[np.ndarray, np.ndarray]:
    frac = block_fractions(ids, f, conservative_dynamic=False)
    person = frac[Cls.PERSON] > 0
    labels = np.empty(frac.shape[1:], dtype=np.intp)
    _noise_kernels.argmax_chw(frac, labels)
    _label_people_ground(frac, person, labels)
    return labels, person


def _ids(rng: np.random.Generator, kind: int) -> np.ndarray:
    H, W = int(rng.integers(20, 110)), int(rng.integers(20, 110))
    if kind == 0:  # regions with speckle, unlabelled ids among them
        coarse = rng.integers(0, NUM_CLASSES, size=(H // 8 + 1, W // 8 + 1)).astype(np.uint8)
        ids = np.kron(coarse, np.ones((8, 8), np.uint8))[:H, :W].copy()
        m = rng.random((H, W)) < rng.uniform(0.0, 0.3)
        ids[m] = rng.integers(0, 256, size=int(m.sum())).astype(np.uint8)
        return ids
    if kind == 1:  # few classes and many ties, people everywhere
        return rng.choice(np.array([Cls.PERSON, 3, 5, 250], np.uint8), size=(H, W))
    return rng.integers(0, NUM_CLASSES + 2, size=(H, W)).astype(np.uint8)


@pytest.mark.parametrize("factor", [2, 4])
def test_labels_from_ids_equal_the_fractions_path(factor: int) -> None:
    rng = np.random.default_rng(factor)
    seg = NoisySegmenter(downsample=factor)
    compared = 0
    for i in range(300):
        ids = _ids(rng, i % 3)
        if min(ids.shape) // factor < 5:
            continue
        want_labels, want_person = _from_fractions(ids, factor)
        labels, person = seg._labels(ids)
        assert np.array_equal(person, want_person), i
        assert np.array_equal(labels, want_labels), i
        compared += 1
    assert compared > 250


def test_small_or_odd_inputs_take_the_fractions_path() -> None:
    rng = np.random.default_rng(1)
    for factor, shape in ((3, (40, 40)), (4, (16, 40))):  # not a power of two; under 5 blocks
        ids = rng.integers(0, NUM_CLASSES, size=shape).astype(np.uint8)
        labels, person = NoisySegmenter(downsample=factor)._labels(ids)
        want_labels, want_person = _from_fractions(ids, factor)
        assert np.array_equal(labels, want_labels) and np.array_equal(person, want_person)
