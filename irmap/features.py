"""Features of intensity scans: pure functions over arrays, on any angle grid.

A scan is a 1-D array of readings (V) over strictly increasing table angles (rad). Functions
that need to know what is noise take ``noise_v``, the standard deviation of one averaged
reading; :func:`noise_level` estimates it from the scan itself.

>>> import numpy as np
>>> a = np.radians(np.linspace(-30, 30, 401))
>>> v = np.exp(-0.5 * (np.degrees(a) - 5.0) ** 2 / 16)
>>> round(float(np.degrees(peak(a, v)[0])), 2)
5.0
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import find_peaks

__all__ = ["maxima", "maxima_of_rows", "noise_level", "humps", "humps_of_rows", "peak", "peak_angle", "dip", "dip_angle", "cog",
           "intersection", "central_reading", "Central", "central"]

_HUMP_FRACTION = 0.08     # a hump must stand this fraction of the scan's maximum above its saddle
_HUMP_SIGMAS = 8.0        # ... and this many noise sigmas
_COARSE_SAMPLES = 200     # humps are looked for on about this many block means


def maxima(intensity_v: np.ndarray, min_prominence_v: float) -> np.ndarray:
    """Indices of the humps' maxima: local maxima that stand ``min_prominence_v`` above the
    lowest point between them and any neighbouring maximum.

    A flat top (a saturated hump) counts once, at its middle, even when noise splits it into
    several equal plateaus. The ends of the scan count as surroundings at 0 V, so a hump cut
    by the window still counts.
    """
    return maxima_of_rows(np.asarray(intensity_v, dtype=float)[None, :], np.array([min_prominence_v]))[0]


def maxima_of_rows(rows: np.ndarray, min_prominence_v: np.ndarray) -> list[np.ndarray]:
    """:func:`maxima` of each row of ``rows (s, p)``, each with its own threshold."""
    prom = np.maximum(np.asarray(min_prominence_v, dtype=float), 1e-12)
    out = []
    for v, pr in zip(rows, prom):
        if not np.isfinite(pr):
            out.append(np.zeros(0, dtype=int))
            continue
        base = min(0.0, float(v.min()))
        # a hump reaches at least its prominence above the floor: pruning by height first
        # spares find_peaks the prominence of every noise ripple
        idx, _ = find_peaks(np.concatenate(([base], v, [base])), height=base + pr, prominence=pr)
        out.append(_merge(v, idx - 1, pr))
    return out


def _coarse_maxima(v: np.ndarray, prom: float, block: int) -> np.ndarray:
    """Humps' maxima found on block means of ``block`` samples (a hump worth counting is
    many samples wide; averaging only lowers the noise), then placed at the highest sample
    near each block."""
    n = v.size // block * block
    coarse = v[:n].reshape(-1, block).mean(axis=1)
    base = min(0.0, float(coarse.min()))
    idx, _ = find_peaks(np.concatenate(([base], coarse, [base])), height=base + prom, prominence=prom)
    fine = []
    for b in idx - 1:
        lo, hi = max(0, (b - 1) * block), min(v.size, (b + 2) * block)
        fine.append(lo + int(np.argmax(v[lo:hi])))
    return _merge(v, np.asarray(fine, dtype=int), prom)


def _merge(v: np.ndarray, idx: np.ndarray, prom: float) -> np.ndarray:
    kept: list[list[int]] = []          # runs of maxima that no deep enough dip separates
    for i in idx:
        if kept:
            j = kept[-1][-1]
            if v[j:i + 1].min() > min(v[j], v[i]) - prom:
                kept[-1].append(int(i))
                continue
        kept.append([int(i)])
    out = []
    for run in kept:
        top = max(v[k] for k in run)
        ties = [k for k in run if v[k] >= top - 1e-12]
        out.append((ties[0] + ties[-1]) // 2)
    return np.asarray(out, dtype=int)


def noise_level(intensity_v: np.ndarray) -> float:
    """Robust standard deviation of the scan's noise, from its second differences (the
    signal's own curvature is small next to sample-to-sample noise; exact zeros, where the
    output rests on its rail, are left out)."""
    v = np.asarray(intensity_v, dtype=float)
    d2 = v[2:] - 2 * v[1:-1] + v[:-2]
    live = (v[1:-1] > 0) & np.isfinite(d2)
    if live.sum() < 8:
        return 0.0
    return float(1.4826 * np.median(np.abs(d2[live] - np.median(d2[live]))) / np.sqrt(6.0))


def humps(intensity_v: np.ndarray, noise_v: float | None = None) -> np.ndarray:
    """Indices of the humps' maxima, robust to noise: a hump must rise above its saddle by
    8 % of the scan's maximum and by 8 noise sigmas."""
    return humps_of_rows(np.asarray(intensity_v, dtype=float)[None, :], noise_v)[0]


def humps_of_rows(rows: np.ndarray, noise_v: float | None = None) -> list[np.ndarray]:
    """:func:`humps` of each row of ``rows (s, p)`` (one peak search for all of them)."""
    tops = rows.max(axis=1)
    sigma = np.array([noise_level(r) for r in rows]) if noise_v is None else np.full(rows.shape[0], noise_v)
    prom = np.maximum(_HUMP_FRACTION * tops, _HUMP_SIGMAS * sigma)
    block = max(1, rows.shape[1] // _COARSE_SAMPLES)
    return [_coarse_maxima(v, pr, block) if t > 0 else np.zeros(0, dtype=int)
            for v, pr, t in zip(rows, prom, tops)]


def peak(angles_rad: np.ndarray, intensity_v: np.ndarray, level: float = 0.9,
         around: int | None = None) -> tuple[float, float]:
    """Angle and intensity of a maximum, between grid points.

    The contiguous samples around the maximum that stand above ``level`` x max are fitted
    with a parabola by least squares; its vertex gives the angle and the height, which
    averages out noise on a rounded top. A flat (saturated) top gives its middle and its
    level. ``around`` picks the maximum nearest to that index instead of the global one.
    """
    a = np.asarray(angles_rad, dtype=float)
    v = np.asarray(intensity_v, dtype=float)
    i = int(np.argmax(v)) if around is None else int(around)
    top = v[i]
    lo, hi = _run_around(v >= level * top, i)
    flat = (i > 0 and v[i - 1] >= top - 1e-9) or (i < v.size - 1 and v[i + 1] >= top - 1e-9)
    if flat:
        flat_lo, flat_hi = _run_around(v >= top - 1e-9, i)
        flat = flat_hi - flat_lo >= 2
    if flat or hi - lo < 4:                            # a plateau, or too few samples to fit
        lo, hi = (flat_lo, flat_hi) if flat else (lo, hi)
        return float(0.5 * (a[lo] + a[hi])), float(v[lo:hi + 1].mean())
    return _vertex(a, v, lo, hi, i, maximum=True)


def _vertex(a: np.ndarray, v: np.ndarray, lo: int, hi: int, i: int, maximum: bool) -> tuple[float, float]:
    """Vertex of the least-squares parabola through samples lo..hi (x measured from a[i]);
    falls back on sample i when the fit opens the wrong way."""
    x = a[lo:hi + 1] - a[i]
    y = v[lo:hi + 1]
    x2 = x * x
    s0, s1, s2, s3, s4 = float(x.size), float(x.sum()), float(x2.sum()), float(x2 @ x), float(x2 @ x2)
    t0, t1, t2 = float(y.sum()), float(x @ y), float(x2 @ y)
    # normal equations of y ~ c0 + c1 x + c2 x^2, solved by Cramer's rule
    det = s0 * (s2 * s4 - s3 * s3) - s1 * (s1 * s4 - s3 * s2) + s2 * (s1 * s3 - s2 * s2)
    if abs(det) < 1e-300:
        return float(a[i]), float(v[i])
    c0 = (t0 * (s2 * s4 - s3 * s3) - s1 * (t1 * s4 - s3 * t2) + s2 * (t1 * s3 - s2 * t2)) / det
    c1 = (s0 * (t1 * s4 - t2 * s3) - t0 * (s1 * s4 - s3 * s2) + s2 * (s1 * t2 - t1 * s2)) / det
    c2 = (s0 * (s2 * t2 - s3 * t1) - s1 * (s1 * t2 - s2 * t1) + t0 * (s1 * s3 - s2 * s2)) / det
    if (c2 >= 0) if maximum else (c2 <= 0):
        return float(a[i]), float(v[i])
    xv = min(max(-c1 / (2 * c2), float(x[0])), float(x[-1]))
    return float(a[i] + xv), float(c0 + c1 * xv + c2 * xv * xv)


def peak_angle(angles_rad: np.ndarray, intensity_v: np.ndarray, level: float = 0.9) -> float:
    """Angle of the scan's maximum (see :func:`peak`)."""
    return peak(angles_rad, intensity_v, level)[0]


def _run_around(flags: np.ndarray, i: int, window: int = 96) -> tuple[int, int]:
    """First and last index of the run of True in ``flags`` that holds index ``i`` (looked
    for near i first: most runs are short)."""
    n = flags.size
    lo_w, hi_w = max(0, i - window), min(n, i + window + 1)
    left = np.flatnonzero(~flags[lo_w:i])
    right = np.flatnonzero(~flags[i:hi_w])
    if left.size:
        lo = lo_w + int(left[-1]) + 1
    else:
        left = np.flatnonzero(~flags[:lo_w]) if lo_w else left
        lo = int(left[-1]) + 1 if left.size else 0
    if right.size:
        hi = i + int(right[0]) - 1
    else:
        right = np.flatnonzero(~flags[hi_w:]) if hi_w < n else right
        hi = hi_w + int(right[0]) - 1 if right.size else n - 1
    return lo, hi


def dip(angles_rad: np.ndarray, intensity_v: np.ndarray, noise_v: float | None = None,
        level: float = 0.15) -> tuple[float, float]:
    """Angle and intensity of the dip between a double hump's two outermost maxima: the
    vertex of a least-squares parabola through the samples within ``level`` of the
    hump-to-dip depth above the minimum."""
    v = np.asarray(intensity_v, dtype=float)
    return _dip_between(np.asarray(angles_rad, dtype=float), v, humps(v, noise_v), level)


def dip_angle(angles_rad: np.ndarray, intensity_v: np.ndarray, min_prominence_v: float,
              level: float = 0.15) -> float:
    """Angle of the dip between the two outermost maxima of prominence ``min_prominence_v``."""
    v = np.asarray(intensity_v, dtype=float)
    return _dip_between(np.asarray(angles_rad, dtype=float), v, maxima(v, min_prominence_v), level)[0]


def _dip_between(a: np.ndarray, v: np.ndarray, pk: np.ndarray, level: float) -> tuple[float, float]:
    if pk.size < 2:
        raise ValueError("a dip needs two humps")
    i = pk[0] + int(np.argmin(v[pk[0]:pk[-1] + 1]))
    thr = v[i] + level * (min(v[pk[0]], v[pk[-1]]) - v[i])
    lo, hi = _run_around(v <= thr, i)
    lo, hi = max(lo, int(pk[0])), min(hi, int(pk[-1]))
    flat_lo, flat_hi = _run_around(v <= v[i] + 1e-9, i)
    if flat_hi - flat_lo >= 2 or hi - lo < 4:          # a saturated dip, or too few samples
        lo, hi = (max(flat_lo, lo), min(flat_hi, hi)) if flat_hi - flat_lo >= 2 else (lo, hi)
        return float(0.5 * (a[lo] + a[hi])), float(v[lo:hi + 1].mean())
    return _vertex(a, v, lo, hi, i, maximum=False)


def cog(angles_rad: np.ndarray, intensity_v: np.ndarray) -> float:
    """Centre of gravity of the scan (paper A's eq. 1): sum(angle * I) / sum(I), over the
    readings above the scan's floor; a flat scan's is the middle of its window."""
    a = np.asarray(angles_rad, dtype=float)
    v = np.asarray(intensity_v, dtype=float)
    w = np.clip(v - v.min(), 0.0, None)
    if w.sum() <= 0:
        return float(0.5 * (a[0] + a[-1]))
    return float(np.sum(a * w) / np.sum(w))


def intersection(angles_rad: np.ndarray, left_v: np.ndarray, right_v: np.ndarray,
                 left_peak_rad: float, right_peak_rad: float) -> tuple[float, float] | None:
    """Where the two sensors' scans cross between their maxima: (angle, intensity), by linear
    interpolation; None when they do not cross there."""
    a = np.asarray(angles_rad, dtype=float)
    lo, hi = sorted((left_peak_rad, right_peak_rad))
    inside = np.nonzero((a >= lo) & (a <= hi))[0]
    if inside.size < 2:
        return None
    d = np.asarray(left_v, dtype=float)[inside] - np.asarray(right_v, dtype=float)[inside]
    s = np.sign(d)
    cross = np.nonzero(s[:-1] * s[1:] < 0)[0]
    zero = np.nonzero(s == 0)[0]
    if cross.size == 0 and zero.size == 0:
        return None
    if cross.size:
        # the crossing nearest the middle of the two maxima
        k = cross[np.argmin(np.abs(a[inside[cross]] - 0.5 * (lo + hi)))]
        i, j = inside[k], inside[k + 1]
        t = d[k] / (d[k] - d[k + 1])
    else:
        i = j = inside[zero[np.argmin(np.abs(a[inside[zero]] - 0.5 * (lo + hi)))]]
        t = 0.0
    angle = a[i] + t * (a[j] - a[i])
    level = float(np.interp(angle, a, left_v) + np.interp(angle, a, right_v)) / 2
    return float(angle), level


@dataclass(frozen=True)
class Central:
    """The papers' "centre" of a scan: the maximum, or the dip of a double hump."""

    angle_rad: float
    intensity_v: float
    double_humped: bool


def central(angles_rad: np.ndarray, intensity_v: np.ndarray, noise_v: float | None = None) -> Central:
    """Centre angle and central intensity, the dip when the scan is double-humped."""
    v = np.asarray(intensity_v, dtype=float)
    pk = humps(v, noise_v)
    if pk.size >= 2:
        angle, level = dip(angles_rad, v, noise_v)
        return Central(angle, level, True)
    angle, level = peak(angles_rad, v)
    return Central(angle, level, False)


def central_reading(intensity_v: np.ndarray, double_humped: bool, min_prominence_v: float) -> float:
    """The central intensity of a noise-free scan whose type is known: the maximum, or for a
    double hump the dip between the two outermost maxima (the maximum when they merged)."""
    v = np.asarray(intensity_v, dtype=float)
    if not double_humped:
        return float(v.max())
    pk = maxima(v, min_prominence_v)
    if pk.size < 2:
        return float(v.max())
    return float(v[pk[0]:pk[-1] + 1].min())
