"""``best``'s template fit, batched over scans and types (the classification path).

The model is :mod:`irmap.classify.best`'s, with a gain: type k explains a scan by

    g ((1 - t) R_j(a - theta) + t R_{j+1}(a - theta)),   r = r_j + t (r_{j+1} - r_j)

(both sensors at once), g with a Gaussian prior about 1 (fixed at 1 for a scan saturated at
its centre of gravity: a plateau does not scale). For a shift u (theta = u steps) the squared error needs only the
correlations sum o(a + u) R_j(a) of the scan with the references, which one batched matrix
product gives for every scan, shift and reference, and sums of the references' products
over the positions that the shift keeps inside the window, which are differences of running
sums kept with the library. Two stages:

1. coarse: block means of ``coarse_rad`` (0.6 degrees, 4 positions on the papers' grids),
   every shift within ``search_rad`` of the type's whole-scan cross-correlation with its
   middle candidate (following an optimum on the edge, for a type still within
   ``refine_ratio`` of the best: one out of the running keeps the cost of its first search,
   in single precision), the pairs about the one whose readings at the centre of gravity
   bracket the scan's;
2. fine: full resolution, ``fine_shifts`` either side of the coarse optimum (placed by a
   parabola through the coarse costs; the whole search for a saturated scan) and
   ``fine_pairs`` pairs about the coarse best, for every type whose coarse cost is within
   ``refine_ratio`` of the best type's; a parabola through the fine costs places the shift
   between grid points.

A type of ``split_types`` (corners) has a gain per side of its vertex: g_L on the part of
each reference left of azimuth 0, g_R on the rest (a corner's yaw and its walls'
reflectivities make its humps unequal). A scan with two humps in every sensor is fitted as
a corner only (``double_hump_corners``, :func:`double_humped`).

The costs are squared errors scaled to the whole window, as :meth:`TemplateFit.fit`'s.
The cost per scan does not grow with the number of references: each type tries a fixed
number of pairs, found by a sorted search.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..detection import TARGET_TYPES
from ..references import ReferenceLibrary

__all__ = ["BatchSettings", "fit_many", "double_humped"]

_MIN_OVERLAP = 0.5          # of the positions: a shift that keeps less inside the window is not tried
_CHUNK = 256                 # scans per batched product (the windows stay a few MB)
_RECENTRES = 3              # times a search follows an optimum on its edge


@dataclass(frozen=True)
class BatchSettings:
    """search_rad : shifts tried either side of the scan's centre of gravity;
    neighbours : pairs either side of the intensity bracket in the coarse stage;
    coarse_rad : the coarse stage's block width (decimation, at least one position);
    refine_ratio : types whose coarse cost is within this factor of the best are refined;
    gain_sigma : the gain's prior sigma in units of the fit's residual per position (None:
    gain 1); split_types : the types with a gain per side of the vertex; fine_shifts,
    fine_pairs : shifts either side of the coarse optimum and pairs about the coarse best
    refitted at full resolution; double_hump_corners : a scan with two humps in every sensor
    is fitted as a corner only."""

    search_rad: float = math.radians(4.0)
    neighbours: int = 4
    coarse_rad: float = math.radians(0.6)
    refine_ratio: float = 4.0
    gain_sigma: float | None = 0.01
    split_types: tuple = ("corner",)
    double_hump_corners: bool = True
    fine_shifts: int = 2
    fine_pairs: int = 3


class _TypeTables:
    """One type's references on a grid, in full and in block means, with the running sums of
    their products that the fits need; built once per library and decimation."""

    def __init__(self, scans: np.ndarray, range_m: np.ndarray, saturated: np.ndarray, decimation: int,
                 mid: int | None = None, cog_v: np.ndarray | None = None):
        k, s, p = scans.shape
        self.k, self.range_m = k, range_m
        self.full = _Tables(scans, mid)
        pd = p // decimation
        blocks = scans[:, :, :pd * decimation].reshape(k, s, pd, decimation).mean(axis=-1)
        # the coarse stage only places the fine one: its correlations in single precision
        self.coarse = _Tables(blocks, None if mid is None else int(round(mid / decimation)), np.float32)
        # (k,) the reading at each sensor's centre of gravity, mean over sensors (the dip of
        # a corner, the top of a single hump): falls with range; the candidates' bracket
        self.level_v = _cog_level(scans) if cog_v is None else np.asarray(cog_v, float)
        self.saturated = saturated                                  # (k,) at the rail at the centre


class _Tables:
    """References (k, s, p) flattened, and the running sums of their products; with
    ``mid`` (a position), also the references zeroed from ``mid`` on (their left part),
    for a fit with a gain per side."""

    def __init__(self, scans: np.ndarray, mid: int | None = None, dtype=np.float64):
        k, s, p = scans.shape
        self.p, self.s, self.mid = p, s, mid
        self.flat = np.ascontiguousarray(scans.reshape(k, s * p), dtype=dtype)
        if mid is not None:
            left = scans.copy()
            left[:, :, mid:] = 0.0
            # [R, R_left] side by side: one product gives both correlations
            self.both = np.ascontiguousarray(np.concatenate([self.flat, left.reshape(k, s * p)], axis=0), dtype=dtype)
        zero = np.zeros((max(k - 1, 0), 1))
        a, b = scans[:-1], scans[1:]
        # running sums over position (summed over sensors) of R_j^2, R_j R_j+1, R_j+1^2
        self.cum = np.stack([np.concatenate([zero, np.cumsum((x * y).sum(axis=1), axis=1)], axis=1)
                             for x, y in ((a, a), (a, b), (b, b))], axis=-1)     # (k - 1, p + 1, 3)


def _tables(lib: ReferenceLibrary, decimation: int, split_types: tuple) -> dict:
    key = ("best-batched", decimation, tuple(split_types))
    out = lib.derived.get(key)
    if out is None:
        sat = lib.saturation_v - lib.saturation_tol_v
        a = lib.angles_rad
        mid = int(np.searchsorted(a, 0.0)) if a[0] < 0.0 < a[-1] else None     # azimuth 0 on the grid
        out = lib.derived[key] = {kind: _TypeTables(lib[kind].scans, lib[kind].range_m,
                                                    _cog_level(lib[kind].scans) >= sat, decimation,
                                                    mid if kind in split_types else None)
                                  for kind in TARGET_TYPES}
    return out


def _cog_level(scans: np.ndarray) -> np.ndarray:
    """The reading at each sensor's centre of gravity (paper A's eq. 1, on grid indices),
    by linear interpolation, averaged over the sensors: ``scans (n, s, p)`` -> (n,)."""
    n, s, p = scans.shape
    pos = np.arange(p)
    mass = scans.sum(axis=2)
    c = np.where(mass > 0, (scans * pos).sum(axis=2) / np.where(mass > 0, mass, 1.0), 0.5 * (p - 1))
    i = np.clip(np.floor(c).astype(int), 0, p - 2)
    f = c - i
    v = np.take_along_axis(scans, i[..., None], 2)[..., 0] * (1 - f) + np.take_along_axis(scans, i[..., None] + 1, 2)[..., 0] * f
    return v.mean(axis=1)


def double_humped(rows: np.ndarray, noise_v: float, fraction: float = 0.08, sigmas: float = 8.0) -> np.ndarray:
    """Whether each row of ``rows (n, p)`` shows two humps: beside its highest point, another
    maximum that rises above the lowest reading between the two by ``fraction`` of the
    row's maximum and by ``sigmas`` noise sigmas (:func:`irmap.features.humps`' test, on the
    row's highest point and its strongest rival only). Vectorised: the lowest reading
    between each position and the top is a running minimum outwards from the top."""
    n, p = rows.shape
    top = np.argmax(rows, axis=1)
    peak = rows[np.arange(n), top]
    idx = np.arange(p)
    left = np.where(idx[None, :] <= top[:, None], rows, np.inf)[:, ::-1]
    # running minimum from the top towards the left end (reversed), and towards the right end
    lmin = np.minimum.accumulate(np.where(np.isinf(left), np.inf, left), axis=1)[:, ::-1]
    right = np.where(idx[None, :] >= top[:, None], rows, np.inf)
    rmin = np.minimum.accumulate(right, axis=1)
    between = np.where(idx[None, :] < top[:, None], lmin, rmin)          # min of the rows between b and the top
    rise = rows - between                                                # a rival's height above that valley
    rise[np.arange(n), top] = 0.0
    # the rival must be a maximum of its own: the lowest point between it and the top lies
    # strictly between them, which the rise above the valley measures
    need = np.maximum(fraction * peak, sigmas * noise_v)
    return (rise.max(axis=1) > need) & (peak > 0)


def _first_pairs(tab: _TypeTables, level: np.ndarray, saturated: np.ndarray, m: int, neighbours: int) -> np.ndarray:
    """First reference j of each scan's m consecutive pairs (j .. j + m): about the pair
    whose peak intensities bracket the scan's ``level (n,)`` (a sorted search), or, for a
    saturated scan, ending ``neighbours`` past the last saturated reference."""
    live = np.nonzero(~tab.saturated)[0]
    last = tab.k - 2
    if live.size >= 2:
        asc = tab.level_v[live][::-1]                        # ascending intensity, descending range
        pos = np.searchsorted(asc, level)                    # references brighter than the scan: asc.size - pos
        j = live[np.clip(asc.size - pos, 0, live.size - 1)] - 1   # the pair (j, j + 1) brackets it
        j = np.clip(j, 0, last)
    else:
        j = np.zeros(level.shape, dtype=int)
    top = int(np.nonzero(tab.saturated)[0].max()) if tab.saturated.any() else 0
    j = np.where(saturated, min(last, top + neighbours) - (m - 1), j - neighbours)
    return np.clip(j, 0, last - (m - 1))


def _overlap(u: np.ndarray, p: int):
    """For shifts u (any shape): the reference positions [lo, hi) whose observation a + u
    lies in the window, and the observation's [olo, ohi)."""
    lo = np.clip(-u, 0, p)
    hi = np.clip(p - u, 0, p)
    return lo, np.maximum(hi, lo), np.clip(u, 0, p), np.maximum(np.clip(p + u, 0, p), np.clip(u, 0, p))


def _solve(x0, x1, yaa, yab, ybb, oo, lam, last_pair):
    """Best blend t and gain g of model g ((1 - t) R_j + t R_{j+1}) from the sums (any
    common shape): x0, x1 = sum o R_j, sum o R_{j+1}; yaa, yab, ybb = sum R_j^2, R_j R_{j+1},
    R_{j+1}^2; oo = sum o^2; lam: the gain prior's weight (inf: g = 1; 0: free). With a = R_j
    and d = R_{j+1} - R_j the cost is quadratic in (g, g t): the free optimum's t is clipped
    to [0, 1] (to [0, 2] where ``last_pair``: one step past the farthest reference), then
    g is the best for that t. Returns (sse, t, g)."""
    xa, xd = x0, x1 - x0
    ya, yad, ydd = yaa, yab - yaa, ybb - 2 * yab + yaa
    fixed = np.isinf(lam)
    lm = np.where(fixed, 0.0, lam)
    a11 = ya + lm
    b1 = xa + lm
    det = a11 * ydd - yad * yad
    ok = det > 1e-300
    g_free = (b1 * ydd - yad * xd) / np.where(ok, det, 1.0)
    u_free = (a11 * xd - yad * b1) / np.where(ok, det, 1.0)
    t_gain = np.where(ok & (g_free > 0), u_free / np.where(g_free > 0, g_free, 1.0), 0.0)
    t_fixed = (xd - yad) / np.maximum(ydd, 1e-300)              # g = 1: sum (o - a) d / sum d^2
    t = np.where(fixed, t_fixed, t_gain)
    top = np.where(last_pair, 2.0, 1.0)
    t = np.minimum(np.maximum(t, 0.0), top)
    xm = xa + t * xd
    mm = ya + t * (2.0 * yad + t * ydd)
    g = np.where(fixed, 1.0, (xm + lm) / np.maximum(mm + lm, 1e-300))
    sse = oo - 2.0 * g * xm + g * g * mm + lm * (g - 1.0) ** 2
    return np.maximum(sse, 0.0), t, g


def _costs(x, tab: _Tables, pairs, u, oo_cum, gain_sigma, saturated, k_total, xl=None):
    """Costs of every scan, shift and pair: x (n, g, m + 1) the correlations with references
    pairs[:, 0] .. pairs[:, 0] + m, u (n, g) the shifts, oo_cum (n, p + 1) the running sum of
    the scan's squares; ``xl``, for a fit with a gain per side, the correlations with the
    references' left parts. Returns the cost scaled to the window (n, g, m), t and the gain
    (the common one)."""
    n, gcount, mp1 = x.shape
    m = mp1 - 1
    p = tab.p
    lo, hi, olo, ohi = _overlap(u, p)
    j = pairs[:, None, :m]                                           # (n, 1, m)
    c = tab.cum                                                      # (k - 1, p + 1, 3)
    y = c[j, hi[:, :, None]] - c[j, lo[:, :, None]]                  # (n, g, m, 3)
    rows = np.arange(n)[:, None]
    oo = (oo_cum[rows, ohi] - oo_cum[rows, olo])[:, :, None]         # (n, g, 1)
    count = ((hi - lo) * tab.s).astype(float)                        # (n, g)
    last = (pairs[:, None, :m] == k_total - 2)
    x0, x1 = x[..., :m], x[..., 1:]
    if gain_sigma is None:
        lam = np.full((n, 1, 1), np.inf)
    else:
        # the prior's weight, in units of the free fit's best residual per position
        free, _, _ = _solve(x0, x1, y[..., 0], y[..., 1], y[..., 2], oo, 0.0, last)
        per = np.where(count[:, :, None] >= _MIN_OVERLAP * tab.s * p, free / np.maximum(count, 1.0)[:, :, None], np.inf)
        s2 = per.reshape(n, -1).min(axis=1)
        lam = np.where(saturated, np.inf, np.maximum(s2, 1e-12) / gain_sigma ** 2)[:, None, None]
    sse, t, gain = _solve(x0, x1, y[..., 0], y[..., 1], y[..., 2], oo, lam, last)
    if xl is not None:
        mid = tab.mid
        yl = c[j, np.minimum(hi, mid)[:, :, None]] - c[j, np.minimum(lo, mid)[:, :, None]]
        sse, t = _solve_sides(xl[..., :m], xl[..., 1:], yl, x0 - xl[..., :m], x1 - xl[..., 1:], y - yl, oo, lam, t,
                              last)
    scale = np.where(count >= _MIN_OVERLAP * tab.s * p, tab.s * p / np.maximum(count, 1.0), np.inf)
    return sse * scale[:, :, None], t, gain


def _solve_sides(xl0, xl1, yl, xr0, xr1, yr, oo, lam, t, last_pair, rounds=2):
    """:func:`_solve` with a gain per side, g_L on the references' left part and g_R on the
    right, each with the prior: from the common fit's blend ``t``, the gains and the blend
    are improved in turn (each is the exact optimum given the others). Returns (sse, t)."""
    fixed = np.isinf(lam)
    lm = np.where(fixed, 0.0, lam)
    sides = [(xl0, xl1 - xl0, yl[..., 0], yl[..., 1] - yl[..., 0], yl[..., 2] - 2 * yl[..., 1] + yl[..., 0]),
             (xr0, xr1 - xr0, yr[..., 0], yr[..., 1] - yr[..., 0], yr[..., 2] - 2 * yr[..., 1] + yr[..., 0])]
    top = np.where(last_pair, 2.0, 1.0)

    def gains(t):
        out = []
        for xa, xd, ya, yad, ydd in sides:
            xm = xa + t * xd
            mm = ya + t * (2.0 * yad + t * ydd)
            out.append((np.where(fixed, 1.0, (xm + lm) / np.maximum(mm + lm, 1e-300)), xm, mm))
        return out

    for _ in range(rounds):
        g = gains(t)
        num = sum(gh * (xd - gh * yad) for (gh, _, _), (_, xd, _, yad, _) in zip(g, sides))
        den = sum(gh * gh * ydd for (gh, _, _), (_, _, _, _, ydd) in zip(g, sides))
        t = np.minimum(np.maximum(num / np.maximum(den, 1e-300), 0.0), top)
    sse = oo + 0.0
    for gh, xm, mm in gains(t):
        sse = sse - 2.0 * gh * xm + gh * gh * mm + lm * (gh - 1.0) ** 2
    return np.maximum(sse, 0.0), t


def _parabola(c_minus, c0, c_plus):
    """Vertex offset in [-0.5, 0.5] steps of a parabola through three costs (0 where flat
    or not finite)."""
    with np.errstate(invalid="ignore"):
        den = c_minus - 2 * c0 + c_plus
        ok = np.isfinite(den) & (den > 0)
        off = np.where(ok, 0.5 * (c_minus - c_plus) / np.where(ok, den, 1.0), 0.0)
    return np.clip(off, -0.5, 0.5)


def _correlate(windows, tab: _Tables, pairs):
    """Correlations (c, g, m + 1) of the windows (c, g, q) with the references ``pairs
    (c, m + 1)``, and with their left parts for a split table (else None)."""
    if tab.mid is None:
        return windows @ tab.flat[pairs].transpose(0, 2, 1), None
    k = tab.flat.shape[0]
    x = windows @ tab.both[np.concatenate([pairs, pairs + k], axis=1)].transpose(0, 2, 1)
    m1 = pairs.shape[1]
    return x[..., :m1], x[..., m1:]


def _windows(padded_sw, starts, rows):
    """Observation windows (n, g, s q) from a sliding view (n, s, L, q) of padded scans."""
    w = padded_sw[rows, :, starts]                                   # (n, g, s, q)
    return w.reshape(w.shape[0], w.shape[1], -1)


def _spectra(lib: ReferenceLibrary, tab: _TypeTables, dec: int, n_fft: int) -> np.ndarray:
    """The conjugate spectra (k, s, n_fft // 2 + 1) of a type's block-mean references."""
    key = ("best-batched-spectra", id(tab), dec, n_fft)
    out = lib.derived.get(key)
    if out is None:
        k, q = tab.coarse.flat.shape
        out = lib.derived[key] = np.conj(np.fft.rfft(tab.coarse.flat.reshape(k, tab.coarse.s, -1), n_fft))
    return out


def fit_many(lib: ReferenceLibrary, angles: np.ndarray, scans: np.ndarray, st: BatchSettings):
    """Per scan and type: cost (n, 4), range (n, 4) and azimuth (n, 4) of each type's best
    fit, and whether each scan is saturated (n,). ``scans (n, s, p)`` on ``angles (p,)``,
    the grid of ``lib`` (:meth:`ReferenceLibrary.on_grid`)."""
    out = [np.full((scans.shape[0], 4), v) for v in (np.inf, np.nan, np.nan)]
    sat = np.zeros(scans.shape[0], dtype=bool)
    for lo in range(0, scans.shape[0], _CHUNK):
        part = _fit_chunk(lib, angles, np.asarray(scans[lo:lo + _CHUNK], float), st)
        for o, q in zip(out, part[:3]):
            o[lo:lo + _CHUNK] = q
        sat[lo:lo + _CHUNK] = part[3]
    return out[0], out[1], out[2], sat


def _coarse_pass(k, t: _TypeTables, todo, centre, nc, sw, reach, pairs, bsq, saturated, st: BatchSettings, m,
                 dec, coarse_cost, best_u, best_pair):
    """One coarse search of type ``k`` for the scans ``todo``, every shift within ``nc``
    blocks of each one's ``centre``: writes their coarse cost, best shift (in positions) and
    best pair; returns the scans whose optimum lies on the search's edge, and that shift."""
    kk = TARGET_TYPES.index(k)
    if k not in best_u:
        best_u[k] = np.zeros(coarse_cost.shape[0])
        best_pair[k] = np.zeros(coarse_cost.shape[0], dtype=int)
    uc = centre[todo, None] + np.arange(-nc, nc + 1)                       # (c, g)
    wc = _windows(sw, reach + uc, todo[:, None])                           # (c, g, s pd)
    xc, xl = _correlate(wc, t.coarse, pairs[todo])                         # (c, g, m + 1) each
    cost, _, _ = _costs(xc, t.coarse, pairs[todo], uc, bsq[todo], st.gain_sigma, saturated[todo], t.k, xl)
    flat = cost.reshape(todo.size, -1)
    i = np.argmin(flat, axis=1)
    gi, ji = np.divmod(i, m)
    c = np.arange(todo.size)
    coarse_cost[todo, kk] = flat[c, i] * dec
    # the coarse optimum between block steps, from the best pair's costs
    cm = cost[c, np.maximum(gi - 1, 0), ji]
    cp = cost[c, np.minimum(gi + 1, cost.shape[1] - 1), ji]
    inner = (gi > 0) & (gi < cost.shape[1] - 1)
    off = np.where(inner, _parabola(cm, flat[c, i], cp), 0.0)
    best_u[k][todo] = (uc[c, gi] + off) * dec
    best_pair[k][todo] = pairs[todo, ji]
    edge = ~inner & np.isfinite(flat[c, i])
    return todo[edge], uc[c[edge], gi[edge]]


def _fit_chunk(lib, angles, scans, st: BatchSettings):
    n, s, p = scans.shape
    step = float(np.median(np.diff(angles)))
    dec = max(1, int(round(st.coarse_rad / step)))
    tables = _tables(lib, dec, st.split_types)
    pd = p // dec
    sat_level = lib.saturation_v - lib.saturation_tol_v
    level = _cog_level(scans)
    saturated = level >= sat_level               # the centre (a corner's dip) at the rail: gain 1

    kinds = [k for k in TARGET_TYPES if tables[k].k >= 2]
    ms = {k: min(2 * st.neighbours + 1, tables[k].k - 1) for k in kinds}
    pairs = {k: _first_pairs(tables[k], level, saturated, ms[k], st.neighbours)[:, None] + np.arange(ms[k] + 1)
             for k in kinds}

    # -- coarse: block means, every shift about each type's centre -----------------------
    blocks = scans[:, :, :pd * dec].reshape(n, s, pd, dec).mean(axis=-1)
    nc = max(1, int(math.ceil(st.search_rad / (dec * step))))
    # each type's centre: the whole-scan cross-correlation of the blocks with the type's
    # middle reference (robust where a pattern runs out of the window)
    n_fft = 1 << int(np.ceil(np.log2(2 * pd)))
    spectrum = np.fft.rfft(blocks, n_fft)                                     # (n, s, f)
    ref_spectra = np.stack([_spectra(lib, tables[k], dec, n_fft)[pairs[k][:, ms[k] // 2]] for k in kinds], axis=1)
    corr = np.fft.irfft((spectrum[:, None] * ref_spectra).sum(axis=2), n_fft, axis=-1)   # (n, types, n_fft)
    corr = np.concatenate([corr[..., -(pd - 1):], corr[..., :pd]], axis=-1)
    centres = np.argmax(corr, axis=-1) - (pd - 1)                             # (n, types), in blocks
    reach = int(np.abs(centres).max()) + nc * (_RECENTRES + 1) + 1
    padded = np.zeros((n, s, pd + 2 * reach), dtype=np.float32)
    padded[:, :, reach:reach + pd] = blocks
    sw = np.lib.stride_tricks.sliding_window_view(padded, pd, axis=-1)       # (n, s, L, pd)
    bsq = np.concatenate([np.zeros((n, 1)), np.cumsum((blocks * blocks).sum(axis=1), axis=1)], axis=1)
    coarse_cost = np.full((n, 4), np.inf)
    best_pair, best_u = {}, {}
    # two humps in every sensor: a corner (paper B's first rule; a plane, an edge or a
    # cylinder never shows two). The template fit alone can prefer a plane fitted to the
    # brighter hump of a turned corner, whose references are not turned. Those scans' other
    # types are out of the running from the start (their costs inf, below)
    excluded = np.zeros((n, 4), dtype=bool)
    if st.double_hump_corners and "corner" in kinds:
        dh = double_humped(blocks.reshape(n * s, pd), lib.noise_v).reshape(n, s).all(axis=1)
        excluded[np.ix_(np.nonzero(dh)[0], [TARGET_TYPES.index(k) for k in kinds if k != "corner"])] = True
    centre = {k: centres[:, ki].copy() for ki, k in enumerate(kinds)}
    todo = {k: np.arange(n) for k in kinds}
    for attempt in range(_RECENTRES + 1):
        edges = {}
        for k in kinds:
            if todo[k].size == 0:
                continue
            edges[k] = _coarse_pass(k, tables[k], todo[k], centre[k], nc, sw, reach, pairs[k], bsq, saturated, st,
                                    ms[k], dec, coarse_cost, best_u, best_pair)
        # follow an optimum that sits on the search's edge (a centre the correlation
        # misplaced), for the types still in the running: a type whose edge optimum costs
        # more than refine_ratio times the best type's is not refined, and a further search
        # could only make it cheaper where the correlation misplaced its centre twice
        coarse_cost[excluded] = np.inf
        floor = coarse_cost.min(axis=1)
        for k, (rows, at) in edges.items():
            keep = coarse_cost[rows, TARGET_TYPES.index(k)] <= st.refine_ratio * floor[rows]
            centre[k][rows[keep]] = at[keep]
            todo[k] = rows[keep]
        if not any(todo[k].size for k in kinds):
            break

    # -- fine: full resolution about the coarse optimum, for the types that may win -----------
    cost_out = coarse_cost.copy()
    range_out = np.full((n, 4), np.nan)
    az_out = np.full((n, 4), np.nan)
    floor = coarse_cost.min(axis=1)
    # a saturated scan's costs are flat about the plateau: its fine search spans the coarse one
    wide = max(st.fine_shifts, int(math.ceil(st.search_rad / step)))
    reach = int(max(np.abs(best_u[k]).max() for k in kinds)) + (wide + 2) * (_RECENTRES + 1)
    padded = np.zeros((n, s, p + 2 * reach))
    padded[:, :, reach:reach + p] = scans
    sw = np.lib.stride_tricks.sliding_window_view(padded, p, axis=-1)
    ssq = np.concatenate([np.zeros((n, 1)), np.cumsum((scans * scans).sum(axis=1), axis=1)], axis=1)
    for k in kinds:
        kk = TARGET_TYPES.index(k)
        t = tables[k]
        want = np.isfinite(coarse_cost[:, kk]) & (coarse_cost[:, kk] <= st.refine_ratio * floor)
        for pick, nf in ((np.nonzero(want & ~saturated)[0], st.fine_shifts), (np.nonzero(want & saturated)[0], wide)):
            mf = min(st.fine_pairs, t.k - 1)
            centre = np.rint(best_u[k][pick]).astype(int)
            for attempt in range(_RECENTRES + 1):
                if pick.size == 0:
                    break
                j0 = np.clip(best_pair[k][pick] - 1, 0, t.k - 1 - mf)
                fp = j0[:, None] + np.arange(mf + 1)                                   # (c, mf + 1)
                uf = centre[:, None] + np.arange(-nf, nf + 1)                           # (c, 2 nf + 1)
                w = _windows(sw, reach + uf, pick[:, None])
                x, xl = _correlate(w, t.full, fp)                                      # (c, 2 nf + 1, mf + 1) each
                cost, tt, _ = _costs(x, t.full, fp, uf, ssq[pick], st.gain_sigma, saturated[pick], t.k, xl)
                flat = cost.reshape(pick.size, -1)
                i = np.argmin(flat, axis=1)
                gi, ji = np.divmod(i, mf)
                c = np.arange(pick.size)
                best = flat[c, i]
                cm = cost[c, np.maximum(gi - 1, 0), ji]
                cp = cost[c, np.minimum(gi + 1, cost.shape[1] - 1), ji]
                inner = (gi > 0) & (gi < cost.shape[1] - 1)
                off = np.where(inner, _parabola(cm, best, cp), 0.0)
                j = fp[c, ji]
                blend = tt[c, gi, ji]
                cost_out[pick, kk] = best
                range_out[pick, kk] = t.range_m[j] + blend * (t.range_m[j + 1] - t.range_m[j])
                az_out[pick, kk] = (uf[c, gi] + off) * step           # the references lie at azimuth 0
                # follow an optimum on the window's edge (within the padding)
                edge = ~inner & np.isfinite(best) & (np.abs(uf[c, gi]) + 2 * nf + 2 < reach)
                if not edge.any():
                    break
                centre, pick = uf[c[edge], gi[edge]], pick[edge]
                best_pair[k][pick] = j[edge]
    return cost_out, range_out, az_out, saturated
