"""Features of intensity scans: pure functions over arrays, on any angle grid.

Scans are 1-D arrays of readings (V) over increasing table angles (rad).
"""

from __future__ import annotations

import numpy as np
from scipy.signal import find_peaks

__all__ = ["maxima", "central_reading", "peak_angle", "dip_angle"]


def maxima(intensity_v: np.ndarray, min_prominence_v: float) -> np.ndarray:
    """Indices of the humps' maxima: local maxima that stand ``min_prominence_v`` above the
    lowest point between them and any neighbouring maximum.

    A flat top (a saturated hump) counts once, at its middle, even when noise splits it into
    several equal plateaus. The ends of the scan count as surroundings at 0 V, so a hump cut
    by the window still counts.
    """
    v = np.asarray(intensity_v, dtype=float)
    prom = max(min_prominence_v, 1e-12)
    base = min(0.0, float(v.min()))
    idx, _ = find_peaks(np.concatenate(([base], v, [base])), prominence=prom)
    kept: list[list[int]] = []          # runs of maxima that no deep enough dip separates
    for i in idx - 1:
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


def central_reading(intensity_v: np.ndarray, double_humped: bool, min_prominence_v: float) -> float:
    """The papers' central intensity: the maximum, or for a double hump the dip between the
    two outermost maxima (the maximum when the humps have merged)."""
    v = np.asarray(intensity_v, dtype=float)
    if not double_humped:
        return float(v.max())
    pk = maxima(v, min_prominence_v)
    if pk.size < 2:
        return float(v.max())
    return float(v[pk[0]:pk[-1] + 1].min())


def peak_angle(angles_rad: np.ndarray, intensity_v: np.ndarray, level: float = 0.95) -> float:
    """Angle of the scan's maximum, robust to noise on a rounded or saturated top.

    The centroid, weighted by height above ``level`` x max, of the contiguous samples around
    the largest reading that stand above that level; a flat (saturated) top gives its middle.
    """
    a = np.asarray(angles_rad, dtype=float)
    v = np.asarray(intensity_v, dtype=float)
    i = int(np.argmax(v))
    thr = level * v[i]
    lo, hi = i, i
    while lo > 0 and v[lo - 1] >= thr:
        lo -= 1
    while hi < v.size - 1 and v[hi + 1] >= thr:
        hi += 1
    w = v[lo:hi + 1] - thr + 1e-12
    return float(np.sum(a[lo:hi + 1] * w) / np.sum(w))


def dip_angle(angles_rad: np.ndarray, intensity_v: np.ndarray, min_prominence_v: float,
              level: float = 0.05) -> float:
    """Angle of the dip between a double hump's two outermost maxima: the centroid of the
    samples within ``level`` of the hump-to-dip depth above the minimum, around it."""
    a = np.asarray(angles_rad, dtype=float)
    v = np.asarray(intensity_v, dtype=float)
    pk = maxima(v, min_prominence_v)
    if pk.size < 2:
        raise ValueError("dip_angle needs two maxima")
    seg = v[pk[0]:pk[-1] + 1]
    i = pk[0] + int(np.argmin(seg))
    thr = v[i] + level * (min(v[pk[0]], v[pk[-1]]) - v[i])
    lo, hi = i, i
    while lo > pk[0] and v[lo - 1] <= thr:
        lo -= 1
    while hi < pk[-1] and v[hi + 1] <= thr:
        hi += 1
    w = thr - v[lo:hi + 1] + 1e-12
    return float(np.sum(a[lo:hi + 1] * w) / np.sum(w))
