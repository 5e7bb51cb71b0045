"""Compiled inner loops of the ground map (numba). Pure array functions, no state.

`fuse_footprint` does projection, lazy-decay prior, Bayes update with the person rule, EMA and the
per-cell summaries in one pass over the footprint's cells, so each cell's 20 values are read and
written once. `classify_unroll` turns the summaries into the filtered class map in map coordinates.
The reference semantics are `safeland.core.mapping.fuse_observed` / `decay_unobserved` /
`filtered_classes`; tests hold the kernels to them.

The per-cell class arithmetic is explicit SIMD (`_fuse_cell`, LLVM vector IR through a numba
intrinsic): numba turns its SLP vectoriser off and fully unrolls a 20-trip loop before the loop
vectoriser sees it, so a plain per-class loop compiles to ~600 scalar instructions per cell. The
intrinsic's operations carry no fast-math flags, so its rounding is fixed by the IR (sums in a
fixed tree order, explicit FMAs): the same on every x86 CPU, whatever its vector width.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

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
    rowbuf = np.empty((C, w), dtype=np.float32)
    lmax = np.empty(w, dtype=np.float32)
    amax = np.empty(w, dtype=np.int32)
    for v in range(h):
        _clean_row(probs, v, rowbuf, lmax, amax)
        orow = out[v]
        for u in range(w):
            for k in range(C):
                orow[u, k] = rowbuf[k, u]
        if person_rule > 0:
            for u in range(w):
                if amax[u] == PERSON and orow[u, PERSON] > 0:
                    if person_rule == 2:
                        for k in range(C):
                            orow[u, k] = 0.0
                    orow[u, PERSON] = 1.0


@njit(cache=True, nogil=True)
def _clean_row(probs, v, rowbuf, lmax, amax):
    """Image row v, class-major (vectorises across pixels): sanitised values into rowbuf (C, w),
    running maximum and first argmax per pixel into lmax / amax."""
    C = probs.shape[0]
    w = probs.shape[2]
    for u in range(w):
        lmax[u] = np.float32(-1.0)
        amax[u] = 0
    for k in range(C):
        src = probs[k, v]
        dst = rowbuf[k]
        for u in range(w):
            lv = src[u]
            lv = np.float32(0.0) if (lv != lv or lv < 0) else lv
            lv = np.float32(1.0) if lv > 1e30 else lv
            dst[u] = lv
            gt = lv > lmax[u]
            lmax[u] = lv if gt else lmax[u]
            amax[u] = k if gt else amax[u]


# -- explicit SIMD for one cell's 20 classes (16 + 4 lanes) -------------------------------------
_F32 = ir.FloatType()
_F64 = ir.DoubleType()
_I32 = ir.IntType(32)
_I64 = ir.IntType(64)
_V16 = ir.VectorType(_F32, 16)
_V4 = ir.VectorType(_F32, 4)


def _splat(builder, x, vt):
    undef = ir.Constant(vt, ir.Undefined)
    v = builder.insert_element(undef, x, ir.Constant(_I32, 0))
    return builder.shuffle_vector(
        v, undef, ir.Constant(ir.VectorType(_I32, vt.count), [0] * vt.count)
    )


def _lanes(builder, v, lo, n):
    mask = ir.Constant(ir.VectorType(_I32, n), list(range(lo, lo + n)))
    return builder.shuffle_vector(v, ir.Constant(v.type, ir.Undefined), mask)


def _fma(builder, a, b, c):
    vt = a.type
    fnty = ir.FunctionType(vt, [vt, vt, vt])
    fn = cgutils.get_or_insert_function(builder.module, fnty, f"llvm.fma.v{vt.count}f32")
    return builder.call(fn, [a, b, c])


def _vmax(builder, a, b):
    return builder.select(builder.fcmp_ordered(">", a, b), a, b)


def _vmin(builder, a, b):
    return builder.select(builder.fcmp_ordered("<", a, b), a, b)


def _reduce20(builder, op, a, b):
    """op over 16 + 4 lanes in a fixed tree: halves of a, then with b, then pairs."""
    t = op(builder, _lanes(builder, a, 0, 8), _lanes(builder, a, 8, 8))
    t = op(builder, _lanes(builder, t, 0, 4), _lanes(builder, t, 4, 4))
    t = op(builder, t, b)
    t = op(builder, _lanes(builder, t, 0, 2), _lanes(builder, t, 2, 2))
    return op(
        builder,
        builder.extract_element(t, ir.Constant(_I32, 0)),
        builder.extract_element(t, ir.Constant(_I32, 1)),
    )


def _vadd(builder, a, b):
    return builder.fadd(a, b)


def _sum20(builder, a, b):
    """Sum of a 16-lane and a 4-lane vector (vector trees)."""
    return _reduce20(builder, _vadd, a, b)


def _load(builder, p, off, vt):
    q = builder.gep(p, [ir.Constant(_I64, off)])
    return builder.load(builder.bitcast(q, vt.as_pointer()), align=4)


def _store(builder, v, p, off):
    q = builder.gep(p, [ir.Constant(_I64, off)])
    builder.store(v, builder.bitcast(q, v.type.as_pointer()), align=4)


@intrinsic
def _fuse_cell(typingctx, vals, vbase, lik, lbase, dec, a32, one_m_a, keep, floor_c, uniform):
    """One cell's update, `vals[vbase:vbase+20]` in place from `lik[lbase:lbase+20]`:
    Q = max(v - dec, 0) (person not decayed); s = sum Q; (ga, gb) = (keep / s, floor_c) if
    s > eps else (0, uniform); L = lik * fma(Q, ga, gb); scale = one_m_a / sum L if > eps else 0;
    v' = min(fma(L, scale, a32 * Q), 1). Returns (best non-person value, its class (first
    maximum), person value). Needs NC == 20 and PERSON < 16."""
    ret = types.Tuple((types.float32, types.int64, types.float32))
    sig = ret(vals, vbase, lik, lbase, dec, a32, one_m_a, keep, floor_c, uniform)

    def codegen(context, builder, signature, args):
        vals_v, vbase_v, lik_v, lbase_v, dec_v, a_v, oma_v, keep_v, floor_v, unif_v = args
        vp = builder.gep(
            context.make_array(signature.args[0])(context, builder, vals_v).data, [vbase_v]
        )
        lp = builder.gep(
            context.make_array(signature.args[2])(context, builder, lik_v).data, [lbase_v]
        )
        eps = ir.Constant(_F64, _EPS)
        zero = ir.Constant(_F32, 0.0)
        v0 = _load(builder, vp, 0, _V16)
        v1 = _load(builder, vp, 16, _V4)
        decay_mask = ir.Constant(_V16, [0.0 if k == PERSON else 1.0 for k in range(16)])
        q0 = _vmax(
            builder,
            builder.fsub(v0, builder.fmul(_splat(builder, dec_v, _V16), decay_mask)),
            ir.Constant(_V16, [0.0] * 16),
        )
        q1 = _vmax(
            builder, builder.fsub(v1, _splat(builder, dec_v, _V4)), ir.Constant(_V4, [0.0] * 4)
        )
        s = builder.fpext(_sum20(builder, q0, q1), _F64)
        pos = builder.fcmp_ordered(">", s, eps)
        ga = builder.select(pos, builder.fptrunc(builder.fdiv(keep_v, s), _F32), zero)
        gb = builder.select(pos, floor_v, unif_v)
        L0 = builder.fmul(
            _load(builder, lp, 0, _V16),
            _fma(builder, q0, _splat(builder, ga, _V16), _splat(builder, gb, _V16)),
        )
        L1 = builder.fmul(
            _load(builder, lp, 16, _V4),
            _fma(builder, q1, _splat(builder, ga, _V4), _splat(builder, gb, _V4)),
        )
        norm = _sum20(builder, L0, L1)
        npos = builder.fcmp_ordered(">", builder.fpext(norm, _F64), eps)
        scale = builder.select(npos, builder.fdiv(oma_v, norm), zero)
        o0 = _fma(
            builder,
            L0,
            _splat(builder, scale, _V16),
            builder.fmul(_splat(builder, a_v, _V16), q0),
        )
        o1 = _fma(
            builder,
            L1,
            _splat(builder, scale, _V4),
            builder.fmul(_splat(builder, a_v, _V4), q1),
        )
        o0 = _vmin(builder, o0, ir.Constant(_V16, [1.0] * 16))
        o1 = _vmin(builder, o1, ir.Constant(_V4, [1.0] * 4))
        _store(builder, o0, vp, 0)
        _store(builder, o1, vp, 16)
        # best non-person value (all values >= 0 > -1) and the first class holding it
        is_person = ir.Constant(ir.VectorType(ir.IntType(1), 16), [k == PERSON for k in range(16)])
        m0 = builder.select(is_person, ir.Constant(_V16, [-1.0] * 16), o0)
        bv = _reduce20(builder, _vmax, m0, o1)
        eq0 = builder.fcmp_ordered("==", m0, _splat(builder, bv, _V16))
        eq1 = builder.fcmp_ordered("==", o1, _splat(builder, bv, _V4))
        bits = builder.or_(
            builder.zext(builder.bitcast(eq0, ir.IntType(16)), _I32),
            builder.shl(
                builder.zext(builder.bitcast(eq1, ir.IntType(4)), _I32), ir.Constant(_I32, 16)
            ),
        )
        cttz = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(_I32, [_I32, ir.IntType(1)]), "llvm.cttz.i32"
        )
        bc = builder.zext(builder.call(cttz, [bits, ir.Constant(ir.IntType(1), 0)]), _I64)
        pv = builder.extract_element(o0, ir.Constant(_I32, PERSON))
        return context.make_tuple(builder, signature.return_type, [bv, bc, pv])

    return sig, codegen


@njit(cache=True, nogil=True, fastmath=False)
def _cell_update(vflat, vbase, lflat, lbase, dec, a32, one_m_a, keep, floor_c, uniform):
    """`_fuse_cell` outside fast-math (a callee inherits its caller's flags unless set)."""
    # (mypy sees the intrinsic's typing signature, which has the typing context first)
    return _fuse_cell(vflat, vbase, lflat, lbase, dec, a32, one_m_a, keep, floor_c, uniform)  # type: ignore[call-arg]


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
    h = lik.shape[0]
    w = lik.shape[1]
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    has_dist = k1 != 0.0 or k2 != 0.0 or p1 != 0.0 or p2 != 0.0 or k3 != 0.0
    vflat = values.reshape(-1)
    lflat = lik.reshape(-1)
    a32 = np.float32(alpha)
    one_m_a = np.float32(1.0 - alpha)
    floor_c = np.float32(prior_floor / NC)
    keep = 1.0 - prior_floor
    uniform = np.float32(1.0 / NC)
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
            bv, bc, pv = _cell_update(
                vflat,
                (rr * n + cc) * NC,
                lflat,
                (v * w + u) * NC,
                dec,
                a32,
                one_m_a,
                keep,
                floor_c,
                uniform,
            )
            best[rr, cc] = bv
            best_cls[rr, cc] = bc
            person[rr, cc] = pv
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
    """Filtered classes (person wins ties; UNKNOWN below threshold), written in map coordinates.

    `ring_cols` is the rotation `(i0 + arange(N)) % N`, so each map row is two contiguous runs
    of its ring row (contiguous slices vectorise; the gather did not).
    """
    n = best.shape[0]
    a32 = np.float32(alpha)
    thr = np.float32(threshold)
    s0 = ring_cols[0]
    split = n - s0  # map column where the ring row wraps to ring column 0
    for r in range(n):
        rr = ring_rows[r]
        _classify_run(
            best[rr, s0:],
            best_cls[rr, s0:],
            person[rr, s0:],
            last_obs[rr, s0:],
            observed[rr, s0:],
            out_cls[r, :split],
            out_obs[r, :split],
            frame_index,
            a32,
            thr,
        )
        _classify_run(
            best[rr],
            best_cls[rr],
            person[rr],
            last_obs[rr],
            observed[rr],
            out_cls[r, split:],
            out_obs[r, split:],
            frame_index,
            a32,
            thr,
        )


@njit(cache=True, nogil=True)
def _classify_run(
    best, best_cls, person, last_obs, observed, out_cls, out_obs, frame_index, a32, thr
):
    for c in range(out_cls.shape[0]):
        eff = best[c] - a32 * np.float32(frame_index - last_obs[c])
        p = person[c]
        k = best_cls[c] if eff >= thr else np.uint8(UNKNOWN)
        out_cls[c] = np.uint8(PERSON) if (p >= eff and p >= thr) else k
        out_obs[c] = observed[c]


@njit(cache=True, nogil=True)
def block_fractions(ids, factor, dynamic_priority, out):
    """Class ids (H, W) -> class fractions over factor x factor blocks, written to out (C, h, w).

    Ids >= C (unlabelled) count for nothing. `dynamic_priority` lists dynamic classes, most
    important first; a block holding any pixel of one of them becomes that class with
    probability 1 (empty list: plain fractions).

    Most blocks of a rendered frame hold one class, so those skip the histogram; and `out` is
    zeroed once, so a block writes only its non-zero fractions (half the time of writing all 20).
    """
    h = out.shape[1]
    w = out.shape[2]
    out[:] = 0.0
    cnt = np.zeros(256, dtype=np.int32)  # per-id counts of a mixed block, reset after each
    for r in range(h):
        y0 = r * factor
        for c in range(w):
            x0 = c * factor
            v0 = ids[y0, x0]
            if _block_uniform(ids, y0, x0, factor, v0):
                # one class (dynamic or not) fills the block: fraction 1 (no class: all 0)
                if v0 < out.shape[0]:
                    out[v0, r, c] = 1.0
            else:
                _mixed_block(ids, y0, x0, factor, dynamic_priority, cnt, out, r, c)


@njit(cache=True, nogil=True, inline="always")
def _block_uniform(ids, y0, x0, factor, v0):
    for y in range(y0, y0 + factor):
        for x in range(x0, x0 + factor):
            if ids[y, x] != v0:
                return False
    return True


@njit(cache=True, nogil=True, inline="always")
def _mixed_block(ids, y0, x0, factor, dynamic_priority, cnt, out, r, c):
    """One block of several ids into `out[:, r, c]` (zeroed): the dynamic winner, or fractions.
    `cnt` (256 zeros) is the caller's buffer, all zero again on return."""
    C = out.shape[0]
    for y in range(y0, y0 + factor):
        for x in range(x0, x0 + factor):
            cnt[ids[y, x]] += 1
    winner = -1
    for i in range(dynamic_priority.shape[0]):
        if cnt[dynamic_priority[i]] > 0:
            winner = dynamic_priority[i]
            break
    if winner >= 0:
        out[winner, r, c] = 1.0
    else:
        inv = np.float32(1.0 / (factor * factor))
        for k in range(C):
            if cnt[k] > 0:
                out[k, r, c] = cnt[k] * inv
    for y in range(y0, y0 + factor):  # only the ids this block touched
        for x in range(x0, x0 + factor):
            cnt[ids[y, x]] = 0


@njit(cache=True, nogil=True)
def track_still(
    classes,
    observed,
    r0,
    r1,
    c0,
    c1,
    i0,
    j0,
    watched,
    first,
    last,
    active,
    now_ns,
    grace_ns,
):
    """Follow the cells of the `watched` classes (the standing time of `MapSnapshot.still`).

    In the footprint block (map coordinates r0:r1, c0:c1 of `classes` / `observed`) an observed
    hit keeps its first sighting (or starts one) and moves its latest to now. Then every
    followed cell (`active`, flat ring indices, plus the new ones) is kept unless it was cleared
    (first < 0: it left the map) or it lies in the block, observed clear for longer than
    `grace_ns`. Returns the kept cells: (flat ring indices, map rows, map cols, standing
    seconds).
    """
    n = first.shape[0]
    cap = active.shape[0] + max(r1 - r0, 0) * max(c1 - c0, 0)
    active_out = np.empty(cap, dtype=np.int64)
    m = 0
    for k in range(active.shape[0]):
        active_out[m] = active[k]
        m += 1
    for r in range(r0, r1):
        rr = (j0 + r) % n
        for c in range(c0, c1):
            v = classes[r, c]
            hit = False
            for x in watched:
                hit |= v == x
            if hit and observed[r, c]:
                cc = (i0 + c) % n
                if first[rr, cc] < 0:
                    first[rr, cc] = now_ns
                    active_out[m] = rr * n + cc
                    m += 1
                last[rr, cc] = now_ns
    out_rows = np.empty(m, dtype=np.int32)
    out_cols = np.empty(m, dtype=np.int32)
    out_secs = np.empty(m, dtype=np.float32)
    kept = 0
    for k in range(m):
        f = active_out[k]
        rr = f // n
        cc = f - rr * n
        if first[rr, cc] < 0:
            continue
        r = (rr - j0) % n
        c = (cc - i0) % n
        if r0 <= r < r1 and c0 <= c < c1 and observed[r, c] and now_ns - last[rr, cc] > grace_ns:
            first[rr, cc] = -1
            continue
        active_out[kept] = f
        out_rows[kept] = r
        out_cols[kept] = c
        out_secs[kept] = (last[rr, cc] - first[rr, cc]) / 1e9
        kept += 1
    return (
        active_out[:kept].copy(),
        out_rows[:kept].copy(),
        out_cols[:kept].copy(),
        out_secs[:kept].copy(),
    )


@njit(cache=True, nogil=True)
def segment_maxima(labels, n_labels, clearance, good):
    """Per connected segment (`labels` 1..n_labels-1) its good cell of largest clearance; of equal
    ones the last in row-major order, as a stable lexsort by (label, clearance) picks.

    Returns rows, cols and clearances of the segments that have a good cell, by label.
    """
    best_val = np.full(n_labels, -np.inf, dtype=np.float32)
    best_idx = np.full(n_labels, -1, dtype=np.int64)
    h = clearance.shape[0]
    w = clearance.shape[1]
    for r in range(h):
        for c in range(w):
            if good[r, c]:
                lab = labels[r, c]
                v = clearance[r, c]
                if v >= best_val[lab]:
                    best_val[lab] = v
                    best_idx[lab] = r * w + c
    k = 0
    for lab in range(n_labels):
        if best_idx[lab] >= 0:
            k += 1
    rows = np.empty(k, dtype=np.int64)
    cols = np.empty(k, dtype=np.int64)
    vals = np.empty(k, dtype=np.float32)
    k = 0
    for lab in range(n_labels):
        i = best_idx[lab]
        if i >= 0:
            rows[k] = i // w
            cols[k] = i % w
            vals[k] = best_val[lab]
            k += 1
    return rows, cols, vals


@njit(cache=True, nogil=True)
def clearance_from_distance(dt, mask, cell_m, out):
    """Distance transform (h+2, w+2) of the padded mask -> clearance (h, w) in metres, 0 outside
    the mask: sqrt(rint(d * d)) snapped (OpenCV's last bits vary), minus half a cell, times
    cell_m (float32), clamped at 0. float32 throughout, as the numpy expressions it replaces."""
    h = out.shape[0]
    w = out.shape[1]
    half = np.float32(0.5)
    zero = np.float32(0.0)
    for r in range(h):
        for c in range(w):
            if mask[r, c]:
                d = dt[r + 1, c + 1]
                d = np.sqrt(np.rint(d * d))
                v = (d - half) * cell_m
                out[r, c] = v if v > zero else zero
            else:
                out[r, c] = zero
