"""irmap's own method: fit every type's references to the whole scan, in range and azimuth.

The papers compare a scan with one reference per type. Here each type's reference scans are
a one-parameter family in range, and a target rotated about the table's axis gives the same
scan shifted (the papers' azimuth invariance), so a type explains a scan by

    model(a; r, theta) = (1 - t) R_j(a - theta) + t R_{j+1}(a - theta),  r = r_j + t (r_{j+1} - r_j)

with both sensors at once for a pair. For every type the blend t is solved in closed form
for each shift theta on a grid around the scan's centre, refined between grid points; the
type with the smallest squared error wins. It uses everything the rig gives: the whole shape
of each scan, the absolute intensity, saturation (a saturated reference fits a saturated
scan) and, for a pair, the parallax between the sensors (it is in the references). Nothing
is tuned to a particular physics: all it knows comes from the reference set.
"""

from __future__ import annotations

import math

import numpy as np

from ..detection import TARGET_TYPES, UNDECIDED
from ..references import ReferenceLibrary
from .base import Estimate, scan_centre

__all__ = ["TemplateFit"]

_RECENTRES = 6


class TemplateFit:
    name = "best"

    def __init__(self, search_rad: float = math.radians(4.0), neighbours: int = 4):
        self.search_rad = search_rad          # shifts tried either side of the scan's centre
        self.neighbours = neighbours          # reference pairs tried either side of the intensity bracket

    def estimate(self, lib: ReferenceLibrary, angles: np.ndarray, scan: np.ndarray, summary=None,
                 mask: np.ndarray | None = None, types=TARGET_TYPES) -> Estimate:
        """The best type for ``scan (s, p)``; ``mask (s, p)``: the positions to compare (all by
        default), ``types``: the types to try (the others score -inf)."""
        costs, ranges, azimuths, saturated = self.fit(lib, angles, scan, summary, mask, types)
        k = int(np.argmin(costs))
        if not np.isfinite(costs[k]):
            return Estimate(UNDECIDED, math.nan, math.nan, None, saturated)
        scores = -costs / max(float(costs[k]), 1e-12)
        return Estimate(TARGET_TYPES[k], float(ranges[k]), float(azimuths[k]), scores, saturated)

    def fit(self, lib: ReferenceLibrary, angles: np.ndarray, scan: np.ndarray, summary=None,
            mask: np.ndarray | None = None, types=TARGET_TYPES):
        """Per type (4,): the squared error of the best fit (scaled to the whole window, inf
        for a type not tried), its range and azimuth; and whether the scan is saturated."""
        _, level, _ = scan_centre(angles, scan, lib.noise_v, summary=summary)
        saturated = level >= lib.saturation_v - lib.saturation_tol_v
        step = float(np.median(np.diff(angles)))
        n_shift = max(2, int(math.ceil(self.search_rad / step)))
        offsets = step * np.arange(-n_shift, n_shift + 1)
        valid = None if mask is None else np.asarray(mask, dtype=float)
        costs, ranges, azimuths = np.full(4, np.inf), np.full(4, np.nan), np.full(4, np.nan)
        for k, kind in enumerate(TARGET_TYPES):
            r = lib[kind]
            if kind not in types or r.range_m.size < 2:
                continue
            pairs = self._pairs(lib, kind, level, saturated)
            # start from the whole-scan cross-correlation with this type's likeliest reference:
            # robust where a pattern runs out of the window, where the centre is ambiguous
            centre = _lag_rad(scan, r.scans[pairs[len(pairs) // 2]], step)
            for _ in range(_RECENTRES):          # follow the optimum if it sits on the window's edge
                thetas = centre + offsets
                shifted, m = _shifted(angles, scan, thetas, valid)          # (g, s, p), (g, s|1, p)
                cost, j, t, g = _fit(shifted, m, r.scans, pairs)
                if 0 < g < thetas.size - 1:
                    break
                centre = thetas[g]
            theta = _refine(thetas, cost[:, j], g)
            costs[k] = cost[g, j]
            ranges[k] = r.range_m[pairs[j]] + t * (r.range_m[pairs[j] + 1] - r.range_m[pairs[j]])
            azimuths[k] = theta
        return costs, ranges, azimuths, saturated

    def _pairs(self, lib: ReferenceLibrary, kind: str, level: float, saturated: bool) -> np.ndarray:
        """First indices j of the (j, j + 1) reference pairs worth fitting."""
        r = lib[kind]
        last = r.range_m.size - 2
        if saturated:
            top = int(np.nonzero(r.saturated)[0].max()) if r.saturated.any() else 0
            lo, hi = 0, min(last, top + self.neighbours)
        else:
            a, b, _ = lib.bracket(kind, level)
            j = min(a, b)
            lo, hi = max(0, j - self.neighbours), min(last, j + self.neighbours)
        return np.arange(lo, hi + 1)


def _lag_rad(scan: np.ndarray, ref: np.ndarray, step: float) -> float:
    """Shift of ``scan (s, p)`` against ``ref (s, p)`` maximising their cross-correlation."""
    p = scan.shape[-1]
    n = 1 << int(np.ceil(np.log2(2 * p)))
    corr = np.fft.irfft((np.fft.rfft(scan, n) * np.conj(np.fft.rfft(ref, n))).sum(axis=0), n)
    corr = np.concatenate([corr[-(p - 1):], corr[:p]])
    return float((int(np.argmax(corr)) - (p - 1)) * step)


def _shifted(angles, scan, thetas, valid=None):
    """The scan read at a + theta for each theta: (g, s, p), and where that lies inside the
    window (and inside ``valid (s, p)``, when given): (g, 1, p), or (g, s, p) with ``valid``."""
    src = angles[None, :] + thetas[:, None]                           # (g, p)
    out = np.stack([np.interp(src.ravel(), angles, v, left=0.0, right=0.0).reshape(src.shape) for v in scan], axis=1)
    mask = ((src >= angles[0]) & (src <= angles[-1]))[:, None, :].astype(float)
    if valid is not None:
        inside = np.stack([np.interp(src.ravel(), angles, v, left=0.0, right=0.0).reshape(src.shape) for v in valid],
                          axis=1)
        mask = mask * (inside > 0.999)
    return out, mask


def _fit(obs, mask, refs, pairs):
    """Best blend of each reference pair at each shift.

    obs (g, s, p), mask (g, 1, p) or (g, s, p), refs (k, s, p), pairs (m,). Returns the cost
    (g, m) (squared error scaled to the full window), and the best pair j, its blend t, its
    shift g.
    """
    a = refs[pairs]                                                    # (m, s, p)
    d = refs[pairs + 1] - a
    e = obs[:, None] - a[None]                                         # (g, m, s, p)
    w = mask[:, None]                                                  # (g, 1, 1, p)
    ew = e * w
    num = np.einsum("gmsp,msp->gm", ew, d)
    den = np.einsum("gsp,msp->gm", np.broadcast_to(mask, obs.shape), d * d)
    # blends stay between the pair, except past the farthest reference: one step beyond
    upper = np.where(pairs == refs.shape[0] - 2, 2.0, 1.0)[None, :]
    t = np.clip(np.divide(num, den, out=np.zeros_like(num), where=den > 0), 0.0, upper)
    sse = np.einsum("gmsp,gmsp->gm", ew, e) - 2 * t * num + t * t * den
    valid = np.broadcast_to(mask, obs.shape).sum(axis=(1, 2))           # (g,)
    cost = sse * (obs.shape[1] * obs.shape[2] / np.maximum(valid, 1.0))[:, None]
    g, j = np.unravel_index(int(np.argmin(cost)), cost.shape)
    return cost, int(j), float(t[g, j]), int(g)


def _refine(thetas, cost, g):
    """The shift between grid points: a parabola through the best pair's costs ``(g,)``."""
    if 0 < g < thetas.size - 1:
        a, b, c = cost[g - 1], cost[g], cost[g + 1]
        den = a - 2 * b + c
        if den > 0:
            return float(thetas[g] + 0.5 * (a - c) / den * (thetas[1] - thetas[0]))
    return float(thetas[g])
