"""Compiled inner loops of the ground map (numba). Pure array functions, no state.

`fuse_footprint` does projection, lazy-decay prior, Bayes update with the person rule, EMA and the
per-cell summaries in one pass over the footprint's cells, so each cell's 20 values are read and
written once. `classify_unroll` turns the summaries into the filtered class map in map coordinates.
The reference semantics are `safeland.mapping.fuse_observed` / `decay_unobserved` /
`filtered_classes`; tests hold the kernels to them.
"""

from __future__ import annotations

import numpy as np
from numba import njit

PERSON = 9
#: class count as a compile-time constant, so the per-class loops unroll and vectorise
NC = 20
UNKNOWN = 255
_EPS = 1e-12


@njit(cache=True, nogil=True)
def prepare_likelihood(probs, person_rule, out):
    """Softmax (C, h, w) -> likelihood (h, w, C): NaN -> 0, negative -> 0, +inf -> 1, and the
    conservative person rule where the argmax (first maximum, as np.argmax) is person:
    person_rule 1 ("literal") sets L[person] = 1; 2 ("certain") also zeroes the other classes."""
    C = probs.shape[0]
    h = probs.shape[1]
    w = probs.shape[2]
    for v in range(h):
        for u in range(w):
            lmax = np.float32(-1.0)
            amax = 0
            for k in range(C):
                lv = probs[k, v, u]
                if lv != lv or lv < 0:
                    lv = np.float32(0.0)
                elif lv > 1e30:
                    lv = np.float32(1.0)
                out[v, u, k] = lv
                if lv > lmax:
                    lmax = lv
                    amax = k
            if person_rule > 0 and amax == PERSON and out[v, u, PERSON] > 0:
                if person_rule == 2:
                    for k in range(C):
                        out[v, u, k] = 0.0
                out[v, u, PERSON] = 1.0


@njit(cache=True, nogil=True, fastmath=True)
def fuse_footprint(
    values,  # (N, N, C) float32, ring coordinates
    best,  # (N, N) float32
    best_cls,  # (N, N) uint8
    person,  # (N, N) float32
    last_obs,  # (N, N) int32
    observed,  # (N, N) bool
    lik,  # (h, w, C) float32 likelihood from prepare_likelihood
    r0,
    r1,
    c0,
    c1,  # block in map coordinates
    i0,
    j0,
    cell_m,  # origin (world cell index) and cell size
    Rcw,  # (3, 3) float64 rotation of T_cam_world
    tcw,  # (3,) float64 translation of T_cam_world with z_ground folded in
    fx,
    fy,
    cx,
    cy,
    dist,  # intrinsics, plumb_bob (5,)
    cam_x,
    cam_y,
    max_range2,
    frame_index,
    alpha,
    prior_floor,
):
    n = values.shape[0]
    C = NC
    h = lik.shape[0]
    w = lik.shape[1]
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    has_dist = k1 != 0.0 or k2 != 0.0 or p1 != 0.0 or p2 != 0.0 or k3 != 0.0
    L = np.empty(NC, dtype=np.float32)
    Q = np.empty(NC, dtype=np.float32)
    vflat = values.reshape(-1)
    lflat = lik.reshape(-1)
    a32 = np.float32(alpha)
    one_m_a = np.float32(1.0 - alpha)
    floor_c = np.float32(prior_floor / C)
    count = 0
    c_ring = (i0 + c0) % n
    for r in range(r0, r1):
        y = (j0 + r + 0.5) * cell_m
        rr = (j0 + r) % n
        dy2 = (y - cam_y) * (y - cam_y)
        for c in range(c0, c1):
            x = (i0 + c + 0.5) * cell_m
            if (x - cam_x) * (x - cam_x) + dy2 > max_range2:
                continue
            Z = Rcw[2, 0] * x + Rcw[2, 1] * y + tcw[2]
            if Z <= 1e-6:
                continue
            X = Rcw[0, 0] * x + Rcw[0, 1] * y + tcw[0]
            Y = Rcw[1, 0] * x + Rcw[1, 1] * y + tcw[1]
            xn = X / Z
            yn = Y / Z
            if has_dist:
                r2 = xn * xn + yn * yn
                rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
                xd = xn * rad + 2.0 * p1 * xn * yn + p2 * (r2 + 2.0 * xn * xn)
                yd = yn * rad + p1 * (r2 + 2.0 * yn * yn) + 2.0 * p2 * xn * yn
                xn, yn = xd, yd
            uf = np.rint(xn * fx + cx)
            vf = np.rint(yn * fy + cy)
            if uf < 0 or vf < 0 or uf >= w or vf >= h:
                continue
            u = int(uf)
            v = int(vf)
            cc = c_ring + (c - c0)
            if cc >= n:
                cc -= n
            # prior: stored values with the lazy linear decay (person does not decay)
            # unobserved frames since the last observation (none when seen in the previous frame)
            dec = np.float32(alpha * max(frame_index - 1 - last_obs[rr, cc], 0))
            base = (rr * n + cc) * NC
            lbase = (v * w + u) * NC
            for k in range(C):
                Q[k] = max(vflat[base + k] - dec, np.float32(0.0))
            Q[PERSON] = vflat[base + PERSON]
            s = np.float32(0.0)
            for k in range(C):
                s += Q[k]
            if s > _EPS:
                ga = np.float32((1.0 - prior_floor) / s)
                gb = floor_c
            else:
                ga = np.float32(0.0)
                gb = np.float32(1.0 / C)
            for k in range(C):
                L[k] = lflat[lbase + k] * (Q[k] * ga + gb)
            norm = np.float32(0.0)
            for k in range(C):
                norm += L[k]
            scale = np.float32(one_m_a / norm) if norm > _EPS else np.float32(0.0)
            for k in range(C):
                L[k] = min(L[k] * scale + a32 * Q[k], np.float32(1.0))
                vflat[base + k] = L[k]
            bv = np.float32(-1.0)
            bc = 0
            for k in range(C):
                if k != PERSON and L[k] > bv:
                    bv = L[k]
                    bc = k
            best[rr, cc] = bv
            best_cls[rr, cc] = bc
            person[rr, cc] = L[PERSON]
            last_obs[rr, cc] = frame_index
            observed[rr, cc] = True
            count += 1
    return count


@njit(cache=True, nogil=True)
def classify_unroll(
    best,
    best_cls,
    person,
    last_obs,
    observed,
    ring_rows,
    ring_cols,
    frame_index,
    alpha,
    threshold,
    out_cls,
    out_obs,
):
    """Filtered classes (person wins ties; UNKNOWN below threshold), written in map coordinates."""
    n = best.shape[0]
    a32 = np.float32(alpha)
    thr = np.float32(threshold)
    for r in range(n):
        rr = ring_rows[r]
        for c in range(n):
            cc = ring_cols[c]
            eff = best[rr, cc] - a32 * np.float32(frame_index - last_obs[rr, cc])
            p = person[rr, cc]
            if p >= eff and p >= thr:
                out_cls[r, c] = PERSON
            elif eff >= thr:
                out_cls[r, c] = best_cls[rr, cc]
            else:
                out_cls[r, c] = UNKNOWN
            out_obs[r, c] = observed[rr, cc]


@njit(cache=True, nogil=True)
def block_fractions(ids, factor, dynamic_priority, out):
    """Class ids (H, W) -> class fractions over factor x factor blocks, written to out (C, h, w).

    Ids >= C (unlabelled) count for nothing. `dynamic_priority` lists dynamic classes, most
    important first; a block holding any pixel of one of them becomes that class with
    probability 1 (empty list: plain fractions).
    """
    C = out.shape[0]
    h = out.shape[1]
    w = out.shape[2]
    cnt = np.zeros(256, dtype=np.int32)
    inv = np.float32(1.0 / (factor * factor))
    for r in range(h):
        for c in range(w):
            for k in range(C):
                cnt[k] = 0
            for y in range(r * factor, (r + 1) * factor):
                for x in range(c * factor, (c + 1) * factor):
                    cnt[ids[y, x]] += 1
            winner = -1
            for i in range(dynamic_priority.shape[0]):
                if cnt[dynamic_priority[i]] > 0:
                    winner = dynamic_priority[i]
                    break
            if winner >= 0:
                for k in range(C):
                    out[k, r, c] = 0.0
                out[winner, r, c] = 1.0
            else:
                for k in range(C):
                    out[k, r, c] = cnt[k] * inv
