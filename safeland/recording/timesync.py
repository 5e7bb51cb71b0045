"""Cross-correlation of two time series on a common grid: the lag, the peak and its sharpness.

The one rule for putting two clocks on one timeline when they share no clock: resample both tracks
at `hz`, z-score them, take the Pearson correlation over the overlap at every lag (`ncc`), and
take the best lag with sub-sample (parabolic) refinement. Its sharpness is the peak minus the best
correlation more than `away_s` from it; a peak under `MIN_PEAK` or a sharpness under
`MIN_SHARPNESS` is a flat peak and refused (`correlation_peak` raises).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from safeland.core.errors import SafelandError

__all__ = [
    "AWAY_S",
    "MIN_PEAK",
    "MIN_SHARPNESS",
    "CorrelationPeak",
    "correlation_peak",
    "ncc",
    "smooth",
    "zscore",
]

FloatArray = npt.NDArray[np.float64]
#: a peak lower than this, or less than MIN_SHARPNESS above the best value AWAY_S away, is flat
MIN_PEAK = 0.5
MIN_SHARPNESS = 0.05
AWAY_S = 2.0


def zscore(x: FloatArray) -> FloatArray:
    """(x - mean) / std (a flat track stays flat)."""
    s = float(np.std(x))
    return (x - float(np.mean(x))) / (s if s > 1e-9 else 1.0)


def smooth(x: FloatArray, k: int) -> FloatArray:
    """Moving mean over k samples, the ends padded with their own values (no edge spikes)."""
    if k <= 1:
        return np.asarray(x, dtype=np.float64)
    pad = np.pad(x, (k // 2, k - 1 - k // 2), mode="edge")
    return np.convolve(pad, np.ones(k) / k, mode="valid")


def ncc(
    a: FloatArray,
    b: FloatArray,
    min_overlap: int,
    *,
    by_overlap: bool = False,
    wa: FloatArray | None = None,
    wb: FloatArray | None = None,
) -> FloatArray:
    """Pearson correlation over the overlap at every lag k (a[i + k] with b[i]); -inf where
    the overlap is under `min_overlap` samples or flat. Index i is lag i - (len(b) - 1).

    `wa`, `wb`: 0 / 1 masks (samples that count); the overlap is what both masks keep.
    `by_overlap`: each lag's correlation times the share of `b` (its kept samples) it overlaps,
    so a lag where only part of `b` lies inside `a` cannot win by matching that part alone (a
    smooth track, like a descent's -vz / AGL, matches a shifted piece of itself almost as well
    as the whole).
    """
    from scipy.signal import fftconvolve

    def corr(x: FloatArray, y: FloatArray) -> FloatArray:
        return np.asarray(fftconvolve(x, y[::-1], mode="full"))

    ma = np.ones_like(a) if wa is None else np.asarray(wa, dtype=np.float64)
    mb = np.ones_like(b) if wb is None else np.asarray(wb, dtype=np.float64)
    a, b = a * ma, b * mb
    n = np.rint(corr(ma, mb))
    sab, sa, sb = corr(a, b), corr(a, mb), corr(ma, b)
    sa2, sb2 = corr(a * a, mb), corr(ma, b * b)
    nn = np.maximum(n, 1)
    cov = sab - sa * sb / nn
    va = np.maximum(sa2 - sa * sa / nn, 0.0)
    vb = np.maximum(sb2 - sb * sb / nn, 0.0)
    den = np.sqrt(va * vb)
    ok = (n >= min_overlap) & (den > 1e-9 * nn)
    r = cov / np.where(ok, den, 1.0)
    if by_overlap:
        r = r * (n / max(1.0, float(mb.sum())))
    return np.where(ok, r, -np.inf)


@dataclass(frozen=True, slots=True)
class CorrelationPeak:
    """The best lag of an `ncc` curve.

    Attributes:
        lag: samples, sub-sample refined (a[i + lag] matches b[i]).
        peak: the correlation there.
        sharpness: the peak minus the best correlation more than `away_s` from it.
    """

    lag: float
    peak: float
    sharpness: float

    def offset_s(self, a_t0_s: float, b_t0_s: float, hz: float) -> float:
        """`t_a - t_b` at the match, for grids starting at `a_t0_s` / `b_t0_s`."""
        return float(a_t0_s + self.lag / hz - b_t0_s)


def correlation_peak(
    c: FloatArray,
    n_b: int,
    hz: float,
    *,
    what: str,
    away_s: float = AWAY_S,
    min_peak: float = MIN_PEAK,
    min_sharpness: float = MIN_SHARPNESS,
) -> CorrelationPeak:
    """The peak of `c = ncc(a, b, ...)` (b of `n_b` samples) at `hz`, refusing a flat one.

    Raises:
        SafelandError: the tracks never overlap enough, or a flat peak (message starts with
            `what`, gives the peak, its sharpness and its lag in seconds).
    """
    i = int(np.argmax(c))
    peak = float(c[i])
    if not math.isfinite(peak):
        raise SafelandError(f"{what}: the tracks never overlap enough")
    frac = 0.0
    if 0 < i < c.size - 1 and math.isfinite(c[i - 1]) and math.isfinite(c[i + 1]):
        den = c[i - 1] - 2 * c[i] + c[i + 1]
        if den < 0:
            frac = float(0.5 * (c[i - 1] - c[i + 1]) / den)
    away = int(round(away_s * hz))
    rest = np.concatenate([c[: max(0, i - away)], c[i + away + 1 :]])
    rest = rest[np.isfinite(rest)]
    sharp = peak - float(rest.max()) if rest.size else peak
    lag = (i + frac) - (n_b - 1)
    if peak < min_peak or sharp < min_sharpness:
        raise SafelandError(
            f"{what}: flat correlation peak (peak {peak:.2f}, sharpness {sharp:.3f} at "
            f"{lag / hz:+.2f} s)"
        )
    return CorrelationPeak(lag, peak, sharp)
