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


#: image rows `prepare_likelihood` handles at once (longer contiguous runs per class plane)
_LIK_ROWS = 8
#: the least float32 above 1e30 (float64): `x >= _BIG` is `x > 1e30` for a float32 x, compared
#: in float32 (no conversion to float64 in the vector loop)
_BIG = np.float32(1e30)


@njit(cache=True, nogil=True)
def prepare_likelihood(probs, person_rule, out):
    """Softmax (C, h, w) -> likelihood (h, w, C): NaN -> 0, negative -> 0, +inf -> 1, and the
    conservative person rule where the argmax (first maximum, as np.argmax) is person:
    person_rule 1 ("literal") sets L[person] = 1; 2 ("certain") also zeroes the other classes.

    `_LIK_ROWS` image rows at a time: sanitised class-major into a buffer (`_clean_run`, which
    vectorises across pixels), the person rule there, then the (C, n) -> (n, C) transpose, 8
    pixels by 20 classes at a time in vector registers (`_transpose_8x20`) where C == NC (a
    plain loop moves them one float at a time, and was half the kernel's time). It only
    selects and moves values, so they are the per-pixel loops' bit for bit. probs and out must
    be C-contiguous.
    """
    C = probs.shape[0]
    h = probs.shape[1]
    w = probs.shape[2]
    m = _LIK_ROWS * w
    flat = probs.reshape(C, h * w)
    oflat = out.reshape(-1)
    buf = np.empty(C * m, dtype=np.float32)  # (C, m): class k of the run's pixel u at k*m + u
    lmax = np.empty((2, m), dtype=np.float32)
    amax = np.empty((2, m), dtype=np.int32)
    for v0 in range(0, h, _LIK_ROWS):
        b = v0 * w
        n = min(_LIK_ROWS, h - v0) * w
        lmax[0, :n] = np.float32(-1.0)
        amax[0, :n] = 0
        for k in range(C):
            p = k & 1
            _clean_run(
                flat[k, b : b + n],
                buf[k * m : k * m + n],
                lmax[p, :n],
                lmax[1 - p, :n],
                amax[p, :n],
                amax[1 - p, :n],
                np.int32(k),
            )
        if person_rule > 0:
            _person_rule_run(buf, m, amax[C & 1], n, person_rule)
        u = 0
        if C == NC:
            while u + 8 <= n:
                _transpose_8x20(buf, u, m, oflat, (b + u) * NC)  # type: ignore[call-arg]
                u += 8
        for uu in range(u, n):
            o = (b + uu) * C
            for k in range(C):
                oflat[o + k] = buf[k * m + uu]


@njit(cache=True, nogil=True)
def _clean_run(src, dst, lmax_in, lmax_out, amax_in, amax_out, k):
    """One class plane's run of pixels: sanitised values into dst, running maximum and first
    argmax (a strict > keeps the first class) from (lmax_in, amax_in) into (lmax_out, amax_out).
    Separate in and out buffers (the caller swaps them per class): updating one in place
    compiles to masked loads and stores, which are slow on x86."""
    for u in range(src.shape[0]):
        lv = src[u]
        lv = np.float32(0.0) if (lv != lv or lv < 0) else lv
        lv = np.float32(1.0) if lv >= _BIG else lv
        dst[u] = lv
        mv = lmax_in[u]
        gt = lv > mv
        lmax_out[u] = lv if gt else mv
        amax_out[u] = k if gt else amax_in[u]


@njit(cache=True, nogil=True)
def _person_rule_run(buf, m, amax, n, person_rule):
    """The person rule on the class-major buffer (class k of pixel u at k*m + u)."""
    C = buf.shape[0] // m
    hits = 0
    for u in range(n):
        hits += amax[u] == PERSON
    if hits == 0:
        return
    for u in range(n):
        if amax[u] == PERSON and buf[PERSON * m + u] > 0:
            if person_rule == 2:
                for k in range(C):
                    buf[k * m + u] = 0.0
            buf[PERSON * m + u] = 1.0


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


def _transpose8(builder, vs):
    """8 vectors of 8 lanes -> their 8 columns (unpack, shuffle, 128-bit permute stages)."""

    def shuf(a, b, mask):
        return builder.shuffle_vector(a, b, ir.Constant(ir.VectorType(_I32, 8), mask))

    lo, hi = [0, 8, 1, 9, 4, 12, 5, 13], [2, 10, 3, 11, 6, 14, 7, 15]
    t = []
    for i in range(0, 8, 2):
        t += [shuf(vs[i], vs[i + 1], lo), shuf(vs[i], vs[i + 1], hi)]
    lo2, hi2 = [0, 1, 8, 9, 4, 5, 12, 13], [2, 3, 10, 11, 6, 7, 14, 15]
    s = []
    for i in (0, 4):
        s += [
            shuf(t[i], t[i + 2], lo2),
            shuf(t[i], t[i + 2], hi2),
            shuf(t[i + 1], t[i + 3], lo2),
            shuf(t[i + 1], t[i + 3], hi2),
        ]
    lo4, hi4 = [0, 1, 2, 3, 8, 9, 10, 11], [4, 5, 6, 7, 12, 13, 14, 15]
    cols = [shuf(s[i], s[i + 4], lo4) for i in range(4)]
    cols += [shuf(s[i], s[i + 4], hi4) for i in range(4)]
    return cols


@intrinsic
def _transpose_8x20(typingctx, src, sbase, sstride, dst, dbase):
    """dst[dbase + 20 p + k] = src[sbase + k sstride + p] for 8 pixels p and 20 classes k: 20
    vector loads, shuffles, 24 vector stores (numba's loops move them one float at a time)."""
    sig = types.none(src, sbase, sstride, dst, dbase)
    v8 = ir.VectorType(_F32, 8)

    def codegen(context, builder, signature, args):
        src_v, sbase_v, sstride_v, dst_v, dbase_v = args
        sp = builder.gep(
            context.make_array(signature.args[0])(context, builder, src_v).data, [sbase_v]
        )
        dp = builder.gep(
            context.make_array(signature.args[3])(context, builder, dst_v).data, [dbase_v]
        )
        rows = []
        for k in range(NC):
            q = builder.gep(sp, [builder.mul(sstride_v, ir.Constant(sstride_v.type, k))])
            rows.append(builder.load(builder.bitcast(q, v8.as_pointer()), align=4))
        zero = ir.Constant(v8, [0.0] * 8)
        c0 = _transpose8(builder, rows[0:8])
        c1 = _transpose8(builder, rows[8:16])
        c2 = _transpose8(builder, rows[16:20] + [zero] * 4)
        for p in range(8):
            _store(builder, c0[p], dp, NC * p)
            _store(builder, c1[p], dp, NC * p + 8)
            _store(builder, _lanes(builder, c2[p], 0, 4), dp, NC * p + 16)
        return context.get_dummy_value()

    return sig, codegen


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
def classify_unroll_window(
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
    r_lo,
    r_hi,
    c_lo,
    c_hi,
    out_cls,
    out_obs,
):
    """`classify_unroll` on map rows [r_lo, r_hi) x columns [c_lo, c_hi) only; every other cell
    is written UNKNOWN / not observed (the caller vouches that they hold no evidence)."""
    n = best.shape[0]
    a32 = np.float32(alpha)
    thr = np.float32(threshold)
    s0 = ring_cols[0]
    split = n - s0
    a1 = min(c_hi, split)  # map columns [c_lo, a1) read ring columns s0 + c
    b0 = max(c_lo, split)  # map columns [b0, c_hi) read ring columns c - split
    for r in range(n):
        if r < r_lo or r >= r_hi or c_hi <= c_lo:
            out_cls[r, :] = np.uint8(UNKNOWN)
            out_obs[r, :] = False
            continue
        out_cls[r, :c_lo] = np.uint8(UNKNOWN)
        out_obs[r, :c_lo] = False
        out_cls[r, c_hi:] = np.uint8(UNKNOWN)
        out_obs[r, c_hi:] = False
        rr = ring_rows[r]
        if a1 > c_lo:
            _classify_run(
                best[rr, s0 + c_lo : s0 + a1],
                best_cls[rr, s0 + c_lo : s0 + a1],
                person[rr, s0 + c_lo : s0 + a1],
                last_obs[rr, s0 + c_lo : s0 + a1],
                observed[rr, s0 + c_lo : s0 + a1],
                out_cls[r, c_lo:a1],
                out_obs[r, c_lo:a1],
                frame_index,
                a32,
                thr,
            )
        if c_hi > b0:
            _classify_run(
                best[rr, b0 - split : c_hi - split],
                best_cls[rr, b0 - split : c_hi - split],
                person[rr, b0 - split : c_hi - split],
                last_obs[rr, b0 - split : c_hi - split],
                observed[rr, b0 - split : c_hi - split],
                out_cls[r, b0:c_hi],
                out_obs[r, b0:c_hi],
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
def uniform_blocks(words, y0, factor, per_block, rep, word_ok, uniform):
    """Which blocks of the block row starting at image row `y0` hold one id: uniform[c].

    `words` are the ids read as unsigned words (`per_block` words to a block row), `rep` the
    word of all ids 1 (0x0101...). A block is of one id when each of its words is its first id
    times `rep` and they all equal its first word; a whole block row is tested a word at a time
    (loops the compiler vectorises), `word_ok` (n_words,) being scratch. Shared by the truth
    block fractions and the noisy segmenter's block labels.
    """
    top = words[y0]
    n_words = word_ok.shape[0]
    low = np.uint64(255)
    for j in range(n_words):
        t = np.uint64(top[j])
        word_ok[j] = t == (t & low) * rep
    for y in range(y0 + 1, y0 + factor):
        row = words[y]
        for j in range(n_words):
            word_ok[j] &= row[j] == top[j]
    if per_block == 1:
        for c in range(uniform.shape[0]):
            uniform[c] = word_ok[c]
    else:
        for c in range(uniform.shape[0]):
            j0 = c * per_block
            u = True
            for j in range(j0, j0 + per_block):
                u &= word_ok[j] & (top[j] == top[j0])
            uniform[c] = u


@njit(cache=True, nogil=True)
def block_fractions(ids, words, factor, per_block, rep, dynamic_priority, out):
    """Class ids (H, W) -> class fractions over factor x factor blocks, written to out (C, h, w).

    Ids >= C (unlabelled) count for nothing. `dynamic_priority` lists dynamic classes, most
    important first; a block holding any pixel of one of them becomes that class with
    probability 1 (empty list: plain fractions).

    `words` is the same memory as `ids` (cropped to the block grid, C-contiguous) read as
    unsigned words of `per_block` words to a block row each (a word holds a power of two ids,
    at most 8, dividing `factor`), `rep` the word of all ids 1 (0x0101...). Most blocks of a
    rendered frame hold one id: a block is of one id when each of its words is its first id
    times `rep` and they all equal its first word, tested for a whole block row at once, a
    word at a time (loops the compiler vectorises). Each fraction plane row is then written
    once, contiguously (1 where the block is of that class, else 0), in place of zeroing all of
    `out` and scattering the ones; only the other (mixed) blocks count their ids.
    """
    C = out.shape[0]
    h = out.shape[1]
    w = out.shape[2]
    n_words = w * per_block
    cnt = np.zeros(256, dtype=np.int32)  # per-id counts of a mixed block, reset after each
    word_ok = np.empty(n_words, dtype=np.bool_)  # scratch of uniform_blocks
    uniform = np.empty(w, dtype=np.bool_)
    lab = np.empty(w, dtype=np.int32)  # the block's id when it holds one, else -1
    oflat = out.reshape(-1)
    low = np.uint64(255)
    for r in range(h):
        y0 = r * factor
        top = words[y0]
        uniform_blocks(words, y0, factor, per_block, rep, word_ok, uniform)
        for c in range(w):
            j0 = c * per_block
            lab[c] = np.int32(np.uint64(top[j0]) & low) if uniform[c] else np.int32(-1)
        # one class (dynamic or not) fills the block: fraction 1 (an id >= C: all 0)
        # (flat indices: a row view per plane would cost a reference count update each)
        for k in range(C):
            o = (k * h + r) * w
            for c in range(w):
                oflat[o + c] = np.float32(1.0) if lab[c] == k else np.float32(0.0)
        for c in range(w):
            if lab[c] >= 0:
                continue
            if factor == 4:  # the usual factor, as a constant: loops the compiler unrolls
                _mixed_block(ids, y0, c * 4, 4, dynamic_priority, cnt, out, r, c)
            else:
                _mixed_block(ids, y0, c * factor, factor, dynamic_priority, cnt, out, r, c)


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
        for k in range(C):  # no branch: a count of 0 writes the 0.0 already there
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
    # membership by table (one load a cell; the loop over `watched` per cell cost 4x as much)
    is_watched = np.zeros(256, dtype=np.bool_)
    for x in watched:
        is_watched[x] = True
    for r in range(r0, r1):
        rr = (j0 + r) % n
        crow = classes[r]
        orow = observed[r]
        for c in range(c0, c1):
            if is_watched[crow[c]] and orow[c]:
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
def class_bounds(classes, ids, out):
    """Bounding box of each class of `ids` in a (h, w) uint8 class map, one pass over the map:
    out[k] = (first row, last row + 1, first col, last col + 1) of ids[k], or (0, 0, 0, 0)
    when absent (what `np.flatnonzero((classes == id).any(axis=1 / 0))` bounds)."""
    h = classes.shape[0]
    w = classes.shape[1]
    slot = np.full(256, -1, dtype=np.int64)
    for k in range(ids.shape[0]):
        slot[ids[k]] = k
        out[k, 0] = h
        out[k, 1] = 0
        out[k, 2] = w
        out[k, 3] = 0
    for r in range(h):
        row = classes[r]
        for c in range(w):
            k = slot[row[c]]
            if k >= 0:
                if r < out[k, 0]:
                    out[k, 0] = r
                out[k, 1] = r + 1
                if c < out[k, 2]:
                    out[k, 2] = c
                if c + 1 > out[k, 3]:
                    out[k, 3] = c + 1
    for k in range(ids.shape[0]):
        if out[k, 1] == 0:
            out[k, 0] = 0
            out[k, 2] = 0
            out[k, 3] = 0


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


@njit(cache=True, nogil=True)
def zone_check(
    classes,
    r0,
    r1,
    c0,
    c1,
    oy,
    ox,
    cell,
    x_m,
    y_m,
    rs2,
    ro2,
    dyn_t,
    safe_t,
    near_t,
    ring_on,
    s_rows,
    s_cols,
    s_sec,
    has_still,
    stand_on,
    thr,
    out,
):
    """`safeland.core.spots.check_zone` over the block rows [r0, r1) x cols [c0, c1) in one pass.

    out (int64[8]) <- unsafe, dynamic, unknown, dynamic class (-1: none), near cells, flat
    index of the nearest dynamic or ring cell in the block (-1: none), recent; returns that
    cell's squared distance. The distances are the numpy reference's (same operation order)."""
    h = r1 - r0
    w = c1 - c0
    sec = np.full((h, w), np.float32(-1.0))
    if has_still:
        for i in range(s_rows.shape[0]):
            r = s_rows[i]
            c = s_cols[i]
            if r >= r0 and r < r1 and c >= c0 and c < c1:
                sec[r - r0, c - c0] = s_sec[i]
    xs = np.empty(w)
    for j in range(w):
        xs[j] = ox + (np.float64(c0 + j) + 0.5) * cell - x_m
    ring = np.zeros((h, w), np.uint8)
    counts = np.zeros(256, np.int64)
    unsafe = 0
    dyn = 0
    unknown = 0
    recent = 0
    n_ring = 0
    best = np.inf
    best_k = -1
    for i in range(h):
        y = oy + (np.float64(r0 + i) + 0.5) * cell - y_m
        y2 = y * y
        for j in range(w):
            x = xs[j]
            d2 = y2 + x * x
            v = classes[r0 + i, c0 + j]
            if d2 <= rs2:
                if v == 255:
                    unknown += 1
                elif not safe_t[v]:
                    unsafe += 1
                if dyn_t[v]:
                    dyn += 1
                    counts[v] += 1
                    if d2 < best:
                        best = d2
                        best_k = i * w + j
                if sec[i, j] >= 0.0:
                    recent += 1
            elif ring_on and d2 <= ro2 and near_t[v]:
                ring[i, j] = 1
                n_ring += 1
    if n_ring > 0 and stand_on:
        # blobs (8-connected) of watched cells holding a cell seen still for thr or longer
        seen = np.zeros((h, w), np.uint8)
        stack = np.empty(h * w, np.int64)
        for i in range(h):
            for j in range(w):
                if seen[i, j] or not near_t[classes[r0 + i, c0 + j]] or not sec[i, j] >= thr:
                    continue
                seen[i, j] = 1
                top = 0
                stack[top] = i * w + j
                top += 1
                while top > 0:
                    top -= 1
                    k = stack[top]
                    a = k // w
                    b = k - a * w
                    for da in range(-1, 2):
                        aa = a + da
                        if aa < 0 or aa >= h:
                            continue
                        for db in range(-1, 2):
                            bb = b + db
                            if bb < 0 or bb >= w or seen[aa, bb]:
                                continue
                            if near_t[classes[r0 + aa, c0 + bb]]:
                                seen[aa, bb] = 1
                                stack[top] = aa * w + bb
                                top += 1
        for i in range(h):
            for j in range(w):
                if ring[i, j] and seen[i, j]:
                    ring[i, j] = 0
                    n_ring -= 1
    if n_ring > 0:
        for i in range(h):
            y = oy + (np.float64(r0 + i) + 0.5) * cell - y_m
            y2 = y * y
            for j in range(w):
                if ring[i, j]:
                    x = xs[j]
                    d2 = y2 + x * x
                    k = i * w + j
                    if d2 < best or (d2 == best and k < best_k):
                        best = d2
                        best_k = k
    dyn_cls = -1
    top_n = 0
    for v in range(256):
        if counts[v] > top_n:
            top_n = counts[v]
            dyn_cls = v
    out[0] = unsafe
    out[1] = dyn
    out[2] = unknown
    out[3] = dyn_cls
    out[4] = n_ring
    out[5] = best_k
    out[6] = recent
    return best
