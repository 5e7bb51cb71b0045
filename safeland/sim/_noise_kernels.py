"""Compiled array loops of the noisy segmenter (numba). Pure array functions, no state.

numpy's `argmax(axis=0)` on a (C, h, w) array and the copy of a (h, w, C) transpose into
(C, h, w) both walk memory with a large stride, element by element; these loops walk it
contiguously. They only select or move values, so the results equal numpy's bit for bit.
`block_labels` tests blocks for one id a machine word (up to 8 ids) at a time, a block row at
once, instead of id by id: most blocks are of one id. `active_channels` finds the score
channels that differ somewhere in a frame, so that only those go through the blur (the others
are one value all over); `scatter_planes` writes the blurred scores, those constant planes and
the person overrides straight into (C, h, w), in place of a transpose and a masked assignment.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from safeland.core._kernels import uniform_blocks  # the word-at-a-time one-id block test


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
def _reflect101(i, n):
    """OpenCV's BORDER_REFLECT_101 index (..., 2, 1 | 0, 1, ..., n-1 | n-2, ...): its
    borderInterpolate, which folds until the index lands inside (tiny images included)."""
    if n == 1:
        return 0
    while i < 0 or i >= n:
        i = -i if i < 0 else 2 * n - 2 - i
    return i


@njit(cache=True, nogil=True)
def label_people_ground(values, person, labels):
    """At each pixel where values[person] > 0, labels := the most common other class around it:
    `cv2.blur(values as (h, w, C) with the person channel zeroed, (5, 5)).argmax(axis=-1)`, but
    only at those pixels (a few per frame instead of all of them).

    The window sums are exact in float64, as OpenCV's box filter keeps them (float64 running sums
    of float32 values), and each mean is rounded once to float32, as OpenCV does; so the first
    maximum is the same class.
    """
    C = values.shape[0]
    h = values.shape[1]
    w = values.shape[2]
    radius = 2
    scale = 1.0 / 25.0
    for r in range(h):
        for c in range(w):
            if not values[person, r, c] > 0:
                continue
            best = np.float32(-1.0)
            arg = 0
            for k in range(C):
                s = 0.0
                if k != person:
                    for dy in range(-radius, radius + 1):
                        y = _reflect101(r + dy, h)
                        for dx in range(-radius, radius + 1):
                            s += values[k, y, _reflect101(c + dx, w)]
                mean = np.float32(s * scale)
                if mean > best:
                    best = mean
                    arg = k
            labels[r, c] = arg


@njit(cache=True, nogil=True)
def take_rows(table, labels, out):
    """out[r, c] = table[labels[r, c]]: `table[labels]` for a (K, C) table and (h, w) labels,
    into (h, w, C), without numpy's generic fancy-index machinery."""
    h = labels.shape[0]
    w = labels.shape[1]
    C = table.shape[1]
    for r in range(h):
        for c in range(w):
            src = table[labels[r, c]]
            dst = out[r, c]
            for k in range(C):
                dst[k] = src[k]


@njit(cache=True, nogil=True, inline="always")
def _first_max(cnt, n_classes):
    """The first class of the largest count among cnt[:n_classes] (np.argmax's tie rule)."""
    best = cnt[0]
    arg = 0
    for k in range(1, n_classes):
        if cnt[k] > best:
            best = cnt[k]
            arg = k
    return arg


@njit(cache=True, nogil=True)
def block_labels(ids, words, factor, per_block, rep, n_classes, person, labels, has_person):
    """Class ids (H, W) -> the first most common class of each factor x factor block (ids >=
    n_classes count for nothing; a block of none is class 0) and whether it holds a person
    pixel: `argmax_chw` of the block fractions and `fractions[person] > 0`, from integer counts
    (the fractions are counts times one scale, so they order the classes the same way), without
    writing the (C, h, w) fractions. At the person blocks, `labels` then takes the first most
    common other class over the 5 x 5 blocks around (BORDER_REFLECT_101), as
    `label_people_ground` does with the fractions' window sums (equal for a power-of-two factor,
    whose fractions are exact: their sums then tie exactly where the counts do). The block grid
    must be at least 5 x 5.

    `words` is the same memory as `ids` (cropped to the block grid) read as unsigned words of
    min(factor, 8) ids, `per_block` = factor // ids per word of them to a block row, `rep` the
    word of all ids 1 (0x0101...). A block is of one id when each of its words is its first id
    times `rep` and they all equal its first word: one block row's words are tested together
    (a loop the compiler vectorizes), and only the other blocks count their ids."""
    h = labels.shape[0]
    w = labels.shape[1]
    n_words = w * per_block
    cnt = np.zeros(256, dtype=np.int64)
    word_ok = np.empty(n_words, dtype=np.bool_)  # scratch of uniform_blocks
    uniform = np.empty(w, dtype=np.bool_)
    low = np.uint64(255)
    n_person = 0
    for r in range(h):
        y0 = r * factor
        top = words[y0]
        lrow = labels[r]
        prow = has_person[r]
        uniform_blocks(words, y0, factor, per_block, rep, word_ok, uniform)
        for c in range(w):  # as if every block were of its first id
            v0 = np.intp(np.uint64(top[c * per_block]) & low)
            lrow[c] = v0 if v0 < n_classes else 0
            prow[c] = v0 == person
        for c in range(w):  # the others: count
            if uniform[c]:
                continue
            x0 = c * factor
            for y in range(y0, y0 + factor):
                for x in range(x0, x0 + factor):
                    cnt[ids[y, x]] += 1
            lrow[c] = _first_max(cnt, n_classes)
            prow[c] = cnt[person] > 0
            for y in range(y0, y0 + factor):
                for x in range(x0, x0 + factor):
                    cnt[ids[y, x]] = 0
        for c in range(w):
            n_person += prow[c]
    if n_person == 0:
        return 0
    radius = 2
    for r in range(h):
        for c in range(w):
            if not has_person[r, c]:
                continue
            for dy in range(-radius, radius + 1):
                y0 = _reflect101(r + dy, h) * factor
                for dx in range(-radius, radius + 1):
                    x0 = _reflect101(c + dx, w) * factor
                    for y in range(y0, y0 + factor):
                        for x in range(x0, x0 + factor):
                            cnt[ids[y, x]] += 1
            cnt[person] = 0
            labels[r, c] = _first_max(cnt, n_classes)
            cnt[:] = 0
    return n_person


@njit(cache=True, nogil=True)
def active_channels(table, labels, src_of):
    """Which score channels vary over a frame of `table[labels]` scores: src_of[k] := the rank of
    channel k among those where two labels present in `labels` score differently, -1 where all
    present labels score the same (the channel is then one value all over). Returns how many
    vary."""
    K = table.shape[0]
    C = table.shape[1]
    h = labels.shape[0]
    w = labels.shape[1]
    present = np.zeros(K, dtype=np.bool_)
    for r in range(h):
        for c in range(w):
            present[labels[r, c]] = True
    n = 0
    for k in range(C):
        src_of[k] = -1
        first = -1
        for lab in range(K):
            if not present[lab]:
                continue
            if first < 0:
                first = lab
            elif table[lab, k] != table[first, k]:
                src_of[k] = n
                n += 1
                break
    return n


@njit(cache=True, nogil=True)
def scatter_planes(src, src_of, fill, comp, shown, value, out):
    """out (C, h, w) := plane k of the scores: src[:, :, src_of[k]] ((h, w, n) scores) where
    src_of[k] >= 0, else fill[k] all over; then out[:, r, c] := value where shown[comp[r, c]]
    (comp: a label image, shown: per label). The transpose
    `np.ascontiguousarray(src[..., src_of].transpose(2, 0, 1))` with the constant planes and the
    masked assignment `out[:, shown[comp]] = value[:, None]`, one image row at a time."""
    C = out.shape[0]
    h = out.shape[1]
    w = out.shape[2]
    for r in range(h):
        srow = src[r]
        for k in range(C):
            orow = out[k, r]
            j = src_of[k]
            if j >= 0:
                for c in range(w):
                    orow[c] = srow[c, j]
            else:
                v = fill[k]
                for c in range(w):
                    orow[c] = v
        crow = comp[r]
        for c in range(w):
            if shown[crow[c]]:
                for k in range(C):
                    out[k, r, c] = value[k]
