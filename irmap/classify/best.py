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
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..detection import TARGET_TYPES, UNDECIDED
from ..references import ReferenceLibrary
from .base import Estimate, scan_centre

__all__ = ["TemplateFit", "Prepared", "FitDetail"]

_RECENTRES = 6
_MIN_OVERLAP = 0.5       # of the mask that a shift must keep inside the window to be tried


class TemplateFit:
    name = "best"

    def __init__(self, search_rad: float = math.radians(4.0), neighbours: int = 4, gain_sigma: float | None = None,
                 batched: bool = False):
        self.search_rad = search_rad          # shifts tried either side of the scan's centre
        self.neighbours = neighbours          # reference pairs tried either side of the intensity bracket
        # the scan's gain relative to the references' (drift, reflectivity) as an unknown with
        # a Gaussian prior of this sigma, in units of the fit's residual per position (see
        # fit()); None: the gain is the references' (fit()'s default, the room detector's)
        self.gain_sigma = gain_sigma
        # estimate() of a whole scan by the batched fit (irmap.classify.batched), as
        # estimate_many() does, so that calibration and classification agree
        self.batched = batched

    def estimate(self, lib: ReferenceLibrary, angles: np.ndarray, scan: np.ndarray, summary=None,
                 mask: np.ndarray | None = None, types=TARGET_TYPES) -> Estimate:
        """The best type for ``scan (s, p)``; ``mask (s, p)``: the positions to compare (all by
        default), ``types``: the types to try (the others score -inf)."""
        if self.batched and mask is None and tuple(types) == TARGET_TYPES:
            return self.estimate_many(lib, angles, np.asarray(scan, float)[None])[0]
        return _estimate(*self.fit(lib, angles, scan, summary, mask, types, gain_sigma=self.gain_sigma))

    def estimate_many(self, lib: ReferenceLibrary, angles: np.ndarray, scans: np.ndarray) -> list[Estimate]:
        """:meth:`estimate` of every scan of ``scans (n, s, p)``, batched over scans and
        types (:mod:`irmap.classify.batched`); ``angles`` is the library's grid."""
        from .batched import BatchSettings, fit_many

        st = BatchSettings(self.search_rad, self.neighbours, gain_sigma=self.gain_sigma)
        costs, ranges, azimuths, saturated = fit_many(lib, np.asarray(angles, float), np.asarray(scans, float), st)
        return [_estimate(c, r, a, bool(sat)) for c, r, a, sat in zip(costs, ranges, azimuths, saturated)]

    def prepare(self, angles: np.ndarray, scan: np.ndarray, noise_v: float, summary=None,
                mask: np.ndarray | None = None) -> "Prepared":
        """What every library's :meth:`fit` of ``scan (s, p)`` under ``mask`` shares."""
        _, level, _ = scan_centre(angles, scan, noise_v, summary=summary)
        step = float(np.median(np.diff(angles)))
        n_shift = max(2, int(math.ceil(self.search_rad / step)))
        p = scan.shape[-1]
        n_fft = 1 << int(np.ceil(np.log2(2 * p)))
        return Prepared(level, step, n_shift, _Shifts(scan, mask, n_shift * (_RECENTRES + 1)),
                        np.fft.rfft(scan, n_fft), n_fft)

    def fit(self, lib: ReferenceLibrary, angles: np.ndarray, scan: np.ndarray, summary=None,
            mask: np.ndarray | None = None, types=TARGET_TYPES, prepared: "Prepared | None" = None,
            details: dict | None = None, gain_sigma: float | None = None):
        """Per type (4,): the squared error of the best fit (scaled to the whole window, inf
        for a type not tried), its range and azimuth; and whether the scan is saturated.
        ``prepared``: :meth:`prepare`'s result for this scan and mask, when several libraries
        fit the same window; ``details``, when given, gets each type's best fit as
        ``{type index: FitDetail}`` (for :meth:`covariance`). ``gain_sigma``: fit a gain g
        with the target, model g ((1 - t) R_j + t R_{j+1}), with a Gaussian prior of this
        sigma about 1, in units of the free fit's best residual per position (the scan's
        noise, jitter and the references' misfit alike), so that the prior weighs against
        the squared error as a likelihood of that noise would (None: g = 1; a saturated scan
        is always fitted with g = 1, a plateau does not scale)."""
        pr = prepared or self.prepare(angles, scan, lib.noise_v, summary, mask)
        level, step, n_shift, shifts, p = pr.level_v, pr.step_rad, pr.n_shift, pr.shifts, scan.shape[-1]
        saturated = level >= lib.saturation_v - lib.saturation_tol_v
        prior = None
        if gain_sigma is not None and not saturated:
            prior = 1.0 / gain_sigma ** 2
        costs, ranges, azimuths = np.full(4, np.inf), np.full(4, np.nan), np.full(4, np.nan)
        tried = []
        for k, kind in enumerate(TARGET_TYPES):
            r = lib[kind]
            if kind not in types or r.range_m.size < 2:
                continue
            pairs = self._pairs(lib, kind, level, saturated)
            products = lib.derived.get(("best", kind))
            if products is None:
                products = lib.derived[("best", kind)] = _products(r.scans)
            tried.append((k, r, pairs, products, _spectrum(lib, kind, int(pairs[len(pairs) // 2]), pr.n_fft)))
        if not tried:
            return costs, ranges, azimuths, saturated
        # start from the whole-scan cross-correlation with each type's likeliest reference:
        # robust where a pattern runs out of the window, where the centre is ambiguous
        centres = _lags(pr.spectrum, np.stack([t[4] for t in tried]), p)
        for (k, r, pairs, products, _), centre in zip(tried, centres):
            for _ in range(_RECENTRES):          # follow the optimum if it sits on the window's edge
                first = centre - n_shift
                cost, j, t, g = _fit(*shifts.window(first, 2 * n_shift + 1), r.scans, pairs, products, prior)
                if 0 < g < 2 * n_shift:
                    break
                centre = first + g
            thetas = step * (first + np.arange(2 * n_shift + 1))
            theta = _refine(thetas, cost[:, j], g)
            costs[k] = cost[g, j]
            ranges[k] = r.range_m[pairs[j]] + t * (r.range_m[pairs[j] + 1] - r.range_m[pairs[j]])
            azimuths[k] = theta
            if details is not None:
                details[k] = FitDetail(int(pairs[j]), t, first + g)
        return costs, ranges, azimuths, saturated

    def covariance(self, lib: ReferenceLibrary, kind: str, detail: "FitDetail", prepared: "Prepared") -> np.ndarray | None:
        """The covariance (2, 2) of a fit's (range_m, azimuth_rad), from the fit itself: the
        least-squares estimate's sigma^2 (J^T J)^-1, with J the model's derivatives in range
        and azimuth over the compared positions and sigma^2 the residual's variance, inflated
        by the residual's correlation from one position to the next, rho, as (1 + rho) /
        (1 - rho) (fewer independent samples than positions: a misfit is smooth, not white);
        None where J cannot tell range from azimuth, or fewer than three positions leave no
        residual to speak of (a mask of a position or two). The
        residual is the one at the nearest whole shift, which makes the azimuth's a little
        conservative. ``detail``: the type's entry of :meth:`fit`'s ``details``; the mask
        must be 0 or 1."""
        j, t, shift = detail
        r = lib[kind]
        a = r.scans[j]
        d = r.scans[j + 1] - a
        model = a + t * d                                              # (s, p), in the window's frame
        sh = prepared.shifts
        row = min(max(sh.pad + shift, 0), sh.o.shape[1] - 1)
        w, o = sh.w[:, row, :], sh.o[:, row, :]                        # the scan read at this shift
        jr = d / (r.range_m[j + 1] - r.range_m[j])                     # d model / d range
        ja = -np.gradient(model, prepared.step_rad, axis=1)            # d model / d azimuth
        n = float(w.sum())
        info = np.array([[np.sum(w * jr * jr), np.sum(w * jr * ja)], [np.sum(w * jr * ja), np.sum(w * ja * ja)]])
        if n < 3 or not np.all(np.isfinite(info)) or np.linalg.cond(info) > 1e12:
            return None                        # too few positions for two parameters and a residual
        res = w * (o - model)                  # zero off the mask, so neighbours outside it add nothing
        ss = float((res * res).sum())
        rho = min(max(float((res[:, 1:] * res[:, :-1]).sum()) / ss, 0.0), 0.999) if ss > 0 else 0.0
        return ss / n * (1.0 + rho) / (1.0 - rho) * np.linalg.inv(info)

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


def _spectrum(lib: ReferenceLibrary, kind: str, j: int, n: int) -> np.ndarray:
    """The conjugate spectrum (s, n // 2 + 1) of reference j of ``kind``, kept with the library."""
    key = ("best-spectrum", kind, j, n)
    out = lib.derived.get(key)
    if out is None:
        out = lib.derived[key] = np.conj(np.fft.rfft(lib[kind].scans[j], n))
    return out


def _lags(spectrum: np.ndarray, ref_spectra: np.ndarray, p: int) -> list[int]:
    """Shifts in grid steps of a scan against references, all (s, p), maximising their
    cross-correlation, from the scan's spectrum and the references' conjugate ones
    ``(t, s, n // 2 + 1)``: t shifts."""
    n = 2 * (spectrum.shape[-1] - 1)
    corr = np.fft.irfft((spectrum[None] * ref_spectra).sum(axis=1), n, axis=-1)
    corr = np.concatenate([corr[:, -(p - 1):], corr[:, :p]], axis=1)
    return [int(i) - (p - 1) for i in np.argmax(corr, axis=1)]


class FitDetail(NamedTuple):
    """Where a type's best fit lies: the first reference j of its pair (j, j + 1), the blend
    t between them, and the shift in whole grid steps."""

    pair: int
    blend: float
    shift_steps: int


@dataclass(frozen=True)
class Prepared:
    """A window's fit inputs shared by every library: its central intensity, the grid step,
    the shifts tried either side, the padded sliding windows, and its spectrum."""

    level_v: float
    step_rad: float
    n_shift: int
    shifts: "_Shifts"
    spectrum: np.ndarray
    n_fft: int


class _Shifts:
    """A scan ``(s, p)`` read at a + u * step for whole shifts u, with where that lies inside
    the window and inside ``mask (s, p)`` (all of it when None): zero padding and sliding
    windows, computed once for every type and shift tried."""

    def __init__(self, scan: np.ndarray, mask: np.ndarray | None, reach: int):
        s, p = scan.shape
        self.p, self.pad = p, p + reach + 1
        w = np.zeros((s, p + 2 * self.pad))
        w[:, self.pad:self.pad + p] = 1.0 if mask is None else mask
        o = np.zeros_like(w)
        o[:, self.pad:self.pad + p] = scan
        o *= w
        self.w = np.lib.stride_tricks.sliding_window_view(w, p, axis=1)        # (s, n, p)
        self.o = np.lib.stride_tricks.sliding_window_view(o, p, axis=1)
        zero = np.zeros((1,))
        self.oo = np.concatenate([zero, np.cumsum((o * o).sum(axis=0))])       # running sums
        self.count = np.concatenate([zero, np.cumsum(w.sum(axis=0))])
        self.total = float(w.sum())
        on = [np.nonzero(row)[0] for row in w]
        self.support = [(int(i[0]), int(i[-1])) if i.size else None for i in on]   # per sensor, padded
        # a mask that is one run of positions a sensor (a return's) needs no product with
        # the mask: its sums of the references are differences of their running sums
        self.runs = all(i.size == 0 or i[-1] - i[0] + 1 == i.size for i in on) and bool(np.all((w == 0) | (w == 1)))
        self._made: dict = {}                  # windows by (first, g): types and variants share them

    def window(self, first: int, g: int):
        """For shifts first, first + 1, ... (g of them): the masked scan and the mask, both
        (g, c), on the positions of (s p) that any of the shifts reaches inside the mask (the
        others hold zeros in both and add nothing): ``spans``, a run (start in (s p),
        length) per sensor, laid end to end; the sum of the masked scan's squares and the
        mask's count, both (g,); and, for a mask of runs, where each shift's run of each
        sensor starts and ends in (s p), ``bounds (2, n, g)`` (else None, and for runs the
        mask is (g, 0): not needed). A shift that keeps
        less than half of the mask inside the window counts 0: it is not tried (an empty
        overlap would fit perfectly)."""
        made = self._made.get((first, g))
        if made is None:
            made = self._made[(first, g)] = self._window(first, g)
        return made

    def _window(self, first: int, g: int):
        lo = min(max(self.pad + first, 0), self.o.shape[1] - g)
        rows = slice(lo, lo + g)
        o, w, spans, starts, stops = [], [], [], [], []
        r = np.arange(lo, lo + g)
        for k, reach in enumerate(self.support):
            if reach is None:
                continue
            c0, c1 = max(reach[0] - (lo + g - 1), 0), min(reach[1] - lo + 1, self.p)
            if c0 < c1:
                o.append(self.o[k, rows, c0:c1])
                if not self.runs:              # runs need no mask: bounds say where it lies
                    w.append(self.w[k, rows, c0:c1])
                spans.append((k * self.p + c0, c1 - c0))
                if self.runs:
                    a = np.minimum(np.maximum(reach[0] - r, 0), self.p)
                    starts.append(k * self.p + a)
                    stops.append(k * self.p + np.maximum(np.minimum(reach[1] - r + 1, self.p), a))
        o = np.concatenate(o, axis=1) if o else np.zeros((g, 0))
        w = np.concatenate(w, axis=1) if w else np.zeros((g, 0))
        bounds = np.array([starts, stops], dtype=int).reshape(2, len(starts), g) if self.runs else None
        count = self.count[r + self.p] - self.count[r]
        count[count < _MIN_OVERLAP * self.total] = 0.0
        return o, w, self.oo[r + self.p] - self.oo[r], count, spans, bounds


def _products(refs):
    """What :func:`_fit` needs of a type's references ``(k, s, p)``, per pair (j, j + 1) with
    a = r_j and d = r_{j+1} - r_j, flattened over (s p): [a, d] as (k - 1, 2, s p), so that
    a run of pairs is one matrix without a copy, and the running sums of [a², a d, d²] over
    (s p), (k - 1, 3, s p + 1), starting at 0."""
    k = refs.shape[0]
    a = refs[:-1].reshape(k - 1, -1)
    d = refs[1:].reshape(k - 1, -1) - a
    squares = np.stack([a * a, a * d, d * d], axis=1)
    return np.stack([a, d], axis=1), np.concatenate([np.zeros((k - 1, 3, 1)), np.cumsum(squares, axis=-1)], axis=-1)


def _fit(o, w, oo, count, spans, bounds, refs, pairs, products=None, gain_prior=None):
    """Best blend of each reference pair at each shift.

    o (g, c): the masked observation at each shift on the runs ``spans`` of (s p);
    ``bounds``: where the mask's runs lie at each shift, or None, and then w (g, c) is the
    mask (:meth:`_Shifts.window`); oo, count (g,): the sums of o^2 and w (a count of 0: a shift
    not tried, cost inf); refs (k, s, p), pairs (m,). Returns the cost (g, m) (squared
    error scaled to the full window), and the best pair j, its blend t, its shift g.

    The squared error sum w (o - a - t d)^2 expands into correlations of the observation and
    the mask with the references: one matrix product a run of positions (read in place: no
    copy of the references) for the observation's, and for the mask's, differences of the
    references' running sums (a mask of runs) or a matrix product as well.
    """
    first, m = int(pairs[0]), len(pairs)                               # pairs run consecutively
    oad, running = products or _products(refs)
    pick = running[first:first + m]                                    # (m, 3, s p + 1)
    g, q = o.shape[0], refs[0].size
    x, at = np.zeros((g, 2 * m)), 0
    y = np.zeros((g, 3 * m)) if bounds is None else None
    for start, n in spans:
        run = slice(start, start + n)
        x += o[:, at:at + n] @ oad[first:first + m, :, run].reshape(2 * m, n).T       # sum o a, sum o d
        if bounds is None:                                                          # sum w a², w a d, w d²
            y += w[:, at:at + n] @ np.diff(pick[:, :, start:start + n + 1], axis=-1).reshape(3 * m, n).T
        at += n
    x = x.reshape(g, m, 2)
    if bounds is None:
        y = y.reshape(g, m, 3)
    else:
        y = (pick[:, :, bounds[1]] - pick[:, :, bounds[0]]).sum(axis=2).transpose(2, 0, 1)   # (g, m, 3)
    if gain_prior is None:
        num = x[..., 1] - y[..., 1]                                        # sum w (o - a) d
        den = y[..., 2]                                                    # sum w d^2
        ee = oo[:, None] - 2.0 * x[..., 0] + y[..., 0]                     # sum w (o - a)^2
        ratio = np.maximum(num / np.maximum(den, 1e-300), 0.0)             # (np.clip costs more, here)
        t = np.minimum(ratio, 1.0)
        if first + m == refs.shape[0] - 1:
            # past the farthest reference the blend may go one step beyond it
            t[:, -1] = np.minimum(ratio[:, -1], 2.0)
        sse = np.maximum(ee - t * (2.0 * num - t * den), 0.0)
    else:
        # the prior's weight: 1 / sigma_g^2 in units of the fit's own residual variance per
        # position (the free-gain fit's best), which holds the scan's noise, its jitter and
        # the references' misfit alike
        last = first + m == refs.shape[0] - 1
        free, _ = _gain_fit(x, y, oo, 0.0, last)
        live = count > 0
        s2 = float(np.min(free[live] / count[live, None])) if live.any() else 0.0
        sse, t = _gain_fit(x, y, oo, gain_prior * max(s2, 1e-12), last)
    cost = np.where(count[:, None] > 0, sse * (q / np.maximum(count, 1.0))[:, None], np.inf)
    gi, j = divmod(int(np.argmin(cost)), m)
    return cost, j, float(t[gi, j]), gi


def _gain_fit(x, y, oo, lam, last):
    """The blend t and gain g minimising sum w (o - g (a + t d))^2 + lam (g - 1)^2 at every
    shift and pair: x (g, m, 2) the sums o a, o d; y (g, m, 3) the sums a², a d, d²; oo (g,).
    Jointly, with u = g t, the cost is quadratic in (g, u): the free optimum's t = u / g is
    clipped to [0, 1] ([0, 2] for the farthest pair, ``last``), then g is the best for that
    t. Returns the cost (g, m) and t (g, m)."""
    xa, xd = x[..., 0], x[..., 1]
    yaa, yad, ydd = y[..., 0], y[..., 1], y[..., 2]
    a11 = yaa + lam
    b1 = xa + lam
    det = a11 * ydd - yad * yad
    gain = (b1 * ydd - yad * xd) / np.where(det > 0, det, 1.0)
    u = (a11 * xd - yad * b1) / np.where(det > 0, det, 1.0)
    ratio = np.where((det > 0) & (gain > 0), u / np.where(gain > 0, gain, 1.0), 0.0)
    t = np.minimum(np.maximum(ratio, 0.0), 1.0)
    if last:
        t[:, -1] = np.minimum(np.maximum(ratio[:, -1], 0.0), 2.0)
    xm = xa + t * xd                                                   # sum o m, m = a + t d
    mm = yaa + t * (2.0 * yad + t * ydd)                               # sum m^2
    gain = (xm + lam) / np.maximum(mm + lam, 1e-300)
    sse = oo[:, None] - 2.0 * gain * xm + gain * gain * mm + lam * (gain - 1.0) ** 2
    return np.maximum(sse, 0.0), t


def _estimate(costs, ranges, azimuths, saturated) -> Estimate:
    """The estimate from a fit's per-type costs, ranges and azimuths (4,): the cheapest type,
    scored by each type's cost against it (undecided when no type fits)."""
    k = int(np.argmin(costs))
    if not np.isfinite(costs[k]):
        return Estimate(UNDECIDED, math.nan, math.nan, None, saturated)
    return Estimate(TARGET_TYPES[k], float(ranges[k]), float(azimuths[k]), -costs / max(float(costs[k]), 1e-12),
                    saturated)


def _refine(thetas, cost, g):
    """The shift between grid points: a parabola through the best pair's costs ``(g,)``; the
    grid point itself beside a shift not tried (cost inf)."""
    if 0 < g < thetas.size - 1:
        a, b, c = cost[g - 1], cost[g], cost[g + 1]
        den = a - 2 * b + c
        if den > 0 and math.isfinite(den):
            return float(thetas[g] + 0.5 * (a - c) / den * (thetas[1] - thetas[0]))
    return float(thetas[g])
