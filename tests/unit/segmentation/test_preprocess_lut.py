"""The table-driven normalisation equals the elementwise formula bit for bit."""

from __future__ import annotations

import numpy as np

from safeland.segmentation.preprocess import Preprocessing


def test_normalize_equals_the_elementwise_formula() -> None:
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, size=(37, 53, 3), dtype=np.uint8)
    prep = Preprocessing(mean=(0.5, 0.25, 0.1), std=(0.2, 0.3, 0.4))
    ref = img[:, :, ::-1].astype(np.float32) * np.float32(1.0 / 255.0)
    ref -= np.asarray(prep.mean, dtype=np.float32)
    ref /= np.asarray(prep.std, dtype=np.float32)
    got = prep.normalize(img)
    assert got.dtype == np.float32 and got.shape == (3, 37, 53)
    assert np.array_equal(got, ref.transpose(2, 0, 1))
    assert got.flags.c_contiguous
