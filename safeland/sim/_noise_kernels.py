"""Compiled array loops of the noisy segmenter (numba). Pure array functions, no state.

numpy's `argmax(axis=0)` on a (C, h, w) array and the copy of a (h, w, C) transpose into
(C, h, w) both walk memory with a large stride, element by element; these loops walk it
contiguously. Both only select or move values, so the results equal numpy's bit for bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def argmax_chw(values, out):
    """First maximum over axis 0, as `values.argmax(axis=0)` (values hold no NaN): (C, h, w)
    float32 -> out (h, w) int64."""
    C = values.shape[0]
    h = values.shape[1]
    w = values.shape[2]
    best = np.empty(w, dtype=np.float32)
    for r in range(h):
        orow = out[r]
        src = values[0, r]
        for c in range(w):
            best[c] = src[c]
            orow[c] = 0
        for k in range(1, C):
            src = values[k, r]
            for c in range(w):
                gt = src[c] > best[c]  # strict: a tie keeps the first class
                best[c] = src[c] if gt else best[c]
                orow[c] = k if gt else orow[c]


@njit(cache=True, nogil=True)
def hwc_to_chw(src, out):
    """Copy (h, w, C) into (C, h, w): `out[:] = src.transpose(2, 0, 1)`, one image row at a time
    so both the reads and the C write streams stay in cache."""
    h = src.shape[0]
    w = src.shape[1]
    C = src.shape[2]
    for r in range(h):
        srow = src[r]
        for k in range(C):
            orow = out[k, r]
            for c in range(w):
                orow[c] = srow[c, k]
