"""A face of finite width: a wall's references seen through the face's ends.

A plane reference is a wall that fills the beam at every table angle. A pillar's face, or any
wall narrower than the hump its references make, is seen only between its two ends: as the
beam crosses an end, the share of its light that still falls on the face drops from 1 to 0
over the beam's width. So the face's return, sensor by sensor, is the plane reference at the
face's range and normal, times a window that rises at one end and falls at the other::

    v_k(theta) = W_k(theta) * R(theta - phi; r)_k,
    W_k(theta) = Phi((theta - a_k) / sigma) * Phi((b_k - theta) / sigma)

with ``R`` the plane references blended between neighbouring ranges (as
:class:`~irmap.classify.best.TemplateFit` blends them), ``Phi`` the normal distribution
function, ``a_k``, ``b_k`` the table angles at which sensor k's beam centre crosses the ends,
and ``sigma`` the beam's width. The share is the beam's own when the face's light varies
little across the beam (a beam of a few degrees: the references' hump is tens of degrees
wide); the beam's width is fitted, bounded by what the references allow
(:func:`beam_width_bound_rad`).

A pillar stands in front of a wall. Where that wall is in the sensor's reach (a bright or
wide beam), the light past the face's ends is the wall's, not nothing, and the return has
no cliffs: the beam's share off the face falls on the wall behind. That wall is parallel to
the face (a pillar's face to the wall it stands off), so its return is the references at a
farther range ``r_b`` and the same normal::

    v_k(theta) = W_k(theta) R(theta - phi; r)_k + (1 - W_k(theta)) R(theta - phi; r_b)_k

:func:`fit_face` fits (r, phi, a_k, b_k, sigma) to one return, and (r, phi, a_k, b_k, sigma,
r_b) as well, keeping the closer fit: a coarse search over the normal's bearing and the
reference pairs with the ends where the readings halve, then least squares on all of them.
Frames as the detector's: angles in the window, the return's centre at 0, counter-clockwise.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.optimize import least_squares
from scipy.special import ndtr

__all__ = ["FaceFit", "beam_width_bound_rad", "fit_face", "point_widths", "range_blend", "wider_than_a_point"]

_HALF_WIDTH_SIGMAS = math.sqrt(2.0 * math.log(2.0))   # a Gaussian's half width at half height, in sigmas
_CLIFF_SIGMAS = 2.0 * 0.8416                          # its 20 % to 80 % rise, in sigmas


class FaceFit(NamedTuple):
    """A face's fit: the residual RMS (V) over the mask, the face's range (m) and normal's
    bearing (rad, in the window), their covariance (2, 2), the ends ``(s, 2)`` (rad, in the
    window: where each sensor's beam crosses them), the beam's width sigma (rad), the range
    of the wall behind (m; None where the model without it fitted as well or better) and the covariance of every
    parameter ``(q, q)``, in the order (r, phi, a_0, b_0, ..., ln sigma[, r_b])."""

    rms_v: float
    range_m: float
    azimuth_rad: float
    covariance: np.ndarray
    ends_rad: np.ndarray
    beam_rad: float
    background_m: float | None = None
    parameter_covariance: np.ndarray | None = None


def _half_height_widths(window_rad: np.ndarray, refs_v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every hump of ``refs_v (..., w)`` on ``window_rad (w,)`` that reads above zero: its peak
    (V) and its width (rad) at half that peak."""
    step = float(window_rad[1] - window_rad[0])
    rows = refs_v.reshape(-1, refs_v.shape[-1])
    peaks = rows.max(axis=1)
    keep = peaks > 0
    return peaks[keep], np.count_nonzero(rows[keep] >= 0.5 * peaks[keep, None], axis=1) * step


def beam_width_bound_rad(window_rad: np.ndarray, refs: list[tuple[np.ndarray, float]]) -> float:
    """The widest beam (sigma, rad) that the point references allow: 1.5 times the
    narrowest, over ``refs`` (each a type's references ``(n, s, w)`` on ``window_rad (w,)``
    with its saturation level, V), of the brightest unsaturated hump's width, as a Gaussian's
    sigma from its width at half height. A point's return is the beam swept across it,
    widened by the point's own extent, so its hump is at least as wide as the beam; but a
    sensor whose output has an offset below zero (the built-in one's, -0.85 V) cuts a faint
    hump's skirts off, so only a bright one shows the beam's whole width. On the matrix's
    rigs the brightest pole's sigma is 1.0-1.3 times the simulated beam's (1.4 on the 1 deg
    scans of coarse-matte)."""
    best = math.inf
    for scans, saturation_v in refs:
        rows = scans.reshape(scans.shape[0], -1, scans.shape[-1])      # (n, s, w)
        peaks = rows.max(axis=-1)                                       # (n, s)
        live = np.nonzero((peaks.max(axis=1) < saturation_v) & (peaks.min(axis=1) > 0))[0]
        if live.size == 0:
            continue
        j = int(live[np.argmax(peaks[live].max(axis=1))])               # the brightest unsaturated
        _, widths = _half_height_widths(window_rad, rows[j])
        best = min(best, float(widths.min()) / (2.0 * _HALF_WIDTH_SIGMAS))
    return 1.5 * best if math.isfinite(best) else 0.0


def point_widths(window_rad: np.ndarray, refs_v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What a point's hump can look like: the peaks (V, ascending) of the point references
    ``refs_v (..., w)`` on ``window_rad (w,)``, sensor by sensor, and the widest half-height
    width (rad) among the humps no brighter than each. A point's return is narrow only at
    a distance: near, bright and saturated, an edge's hump is wider than a far wall's face,
    so a face is told from a point by its width at its own brightness
    (:func:`wider_than_a_point`)."""
    peaks, widths = _half_height_widths(window_rad, refs_v)
    order = np.argsort(peaks, kind="stable")
    return peaks[order], np.maximum.accumulate(widths[order])


def wider_than_a_point(ends_rad: np.ndarray, peaks_v: np.ndarray, widths: tuple[np.ndarray, np.ndarray]) -> bool:
    """Whether every sensor's face, between its ends ``ends_rad (s, 2)`` with its highest
    reading ``peaks_v (s,)``, is wider than any point reference's hump of no more than that
    brightness (``widths``: :func:`point_widths`). A hump narrower than that may be a point
    (an edge or a pole farther than its references reach), whose light a window over a
    wall's references mimics just as well."""
    peaks, widest = widths
    if peaks.size == 0:
        return True
    i = np.searchsorted(peaks, peaks_v, side="right") - 1
    bound = np.where(i >= 0, widest[np.clip(i, 0, None)], 0.0)
    return bool(np.all(ends_rad[:, 1] - ends_rad[:, 0] > bound))


def _crossings(window_rad: np.ndarray, v: np.ndarray, on: np.ndarray, fraction: float):
    """The angles (lo, hi) at which row ``v`` falls below ``fraction`` of its highest masked
    reading on either side of it, by linear interpolation; None where it does not."""
    vm = np.where(on, v, -np.inf)
    i = int(np.argmax(vm))
    level = fraction * float(vm[i])
    below = np.nonzero(~on | (v < level))[0]
    left, right = below[below < i], below[below > i]
    if left.size == 0 or right.size == 0 or not on[left[-1]] or not on[right[0]]:
        return None
    lo, hi = int(left[-1]), int(right[0])
    step = float(window_rad[1] - window_rad[0])
    a = window_rad[lo] + step * (level - v[lo]) / (v[lo + 1] - v[lo])
    b = window_rad[hi] - step * (level - v[hi]) / (v[hi - 1] - v[hi])
    return float(a), float(b)


def fit_face(window_rad: np.ndarray, scan_v: np.ndarray, mask: np.ndarray, refs_v: np.ndarray,
             range_m: np.ndarray, saturation_v: float, beam_bound_rad: float) -> FaceFit | None:
    """The best face (see the module) for ``scan_v (s, w)`` on ``mask (s, w)``, from the plane
    references ``refs_v (n, s, w)`` at ``range_m (n,)`` on ``window_rad (w,)`` (evenly
    spaced, 0 at the centre), clipped at ``saturation_v``; the beam no wider than
    ``beam_bound_rad``. The normal is searched between the face's ends (where its readings
    halve), and the normal and ends move by at most half the face's width.

    None where a sensor's return does not fall to half its height inside the mask on both
    sides (no ends to see), or nothing is left to fit."""
    n, s, w = refs_v.shape
    step = float(window_rad[1] - window_rad[0])
    if beam_bound_rad <= step or n < 2:
        return None
    halves, rises = [], []
    for k in range(s):
        half = _crossings(window_rad, scan_v[k], mask[k], 0.5)
        inner, outer = _crossings(window_rad, scan_v[k], mask[k], 0.8), _crossings(window_rad, scan_v[k], mask[k], 0.2)
        if half is None or inner is None or outer is None:
            return None
        halves.append(half)
        rises += [inner[0] - outer[0], outer[1] - inner[1]]
    ends0 = np.array(halves)                                                  # (s, 2)
    beam0 = min(max(float(np.median(rises)) / _CLIFF_SIGMAS, 1.5 * step), 0.9 * beam_bound_rad)
    cols = [np.nonzero(mask[k])[0] for k in range(s)]
    obs = [scan_v[k, c] for k, c in enumerate(cols)]

    # coarse: the normal's bearing every half beam between the ends, the ends at the half levels
    middle = float(ends0.mean())
    search_rad = 0.5 * float(np.mean(ends0[:, 1] - ends0[:, 0]))
    stride = max(1, int(0.5 * beam0 / step))                    # half a beam: the refinement does the rest
    shifts = np.arange(round((middle - search_rad) / step), round((middle + search_rad) / step) + 1, stride)
    num = np.zeros((n - 1, shifts.size))
    den, rr = np.zeros_like(num), np.zeros_like(num)
    padded = np.concatenate([np.zeros((n, s, w)), refs_v, np.zeros((n, s, w))], axis=-1)
    for k in range(s):
        win = ndtr((window_rad[cols[k]] - ends0[k, 0]) / beam0) * ndtr((ends0[k, 1] - window_rad[cols[k]]) / beam0)
        ref = padded[:, k, w + cols[k][None, :] - shifts[:, None]] * win   # (n, g, c)
        d = np.diff(ref, axis=0)
        r = obs[k] - ref[:-1]
        num += np.einsum("pgc,pgc->pg", d, r)
        den += np.einsum("pgc,pgc->pg", d, d)
        rr += np.einsum("pgc,pgc->pg", r, r)
    t = np.clip(num / np.maximum(den, 1e-12), 0.0, 1.0)
    cost = rr - 2.0 * t * num + t * t * den
    j, g = np.unravel_index(int(np.argmin(cost)), cost.shape)
    r0 = float(range_m[j] + t[j, g] * (range_m[j + 1] - range_m[j]))
    phi0 = float(shifts[g] * step)

    slopes = np.gradient(refs_v, step, axis=-1)                                # d R / d theta (n, s, w)

    observed = np.concatenate(obs)
    splits = np.cumsum([c.size for c in cols])[:-1]
    x0 = np.r_[r0, phi0, ends0.ravel(), math.log(beam0)]
    lo = np.r_[range_m[0], phi0 - search_rad, ends0.ravel() - search_rad, math.log(0.5 * step)]
    hi = np.r_[range_m[-1], phi0 + search_rad, ends0.ravel() + search_rad, math.log(beam_bound_rad)]
    x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
    best = _least_squares(x0, lo, hi, False, observed, splits, window_rad, cols, refs_v, slopes, range_m, saturation_v)
    if best is not None and r0 < range_m[-2]:
        # the wall behind: farther than the face, from twice its range (a pillar stands off
        # its wall by less than it stands from the table, or that wall is out of reach)
        start = np.r_[best[1], min(2.0 * float(best[1][0]), 0.5 * float(range_m[-2] + range_m[-1]))]
        low, high = np.r_[lo, range_m[0]], np.r_[hi, range_m[-1]]
        behind = _least_squares(np.clip(start, low + 1e-9, high - 1e-9), low, high, True, observed, splits, window_rad,
                                cols, refs_v, slopes, range_m, saturation_v)
        if behind is not None and behind[1][-1] > behind[1][0] and behind[0] < best[0]:
            best = behind
    if best is None:
        return None
    ss, x, cov, background = best
    ln_sigma = x[-2] if background else x[-1]
    return FaceFit(math.sqrt(ss / observed.size), float(x[0]), float(x[1]), cov[:2, :2], x[2:2 + 2 * s].reshape(s, 2),
                   math.exp(float(ln_sigma)), float(x[-1]) if background else None, cov)


def _least_squares(x0, lo, hi, background: bool, observed, splits, window_rad, cols, refs_v, slopes, range_m,
                   saturation_v):
    """The face model's least-squares fit from ``x0`` within [lo, hi]: (sum of squares, the
    parameters, their covariance, background), or None where the fit does not tell its
    parameters apart."""
    last: dict = {}

    def at(p):
        """The model's readings and Jacobian at ``p``, once for least_squares' two calls there."""
        key = p.tobytes()
        if key not in last:
            out = model(p, window_rad, cols, refs_v, slopes, range_m, saturation_v, background)
            last.clear()
            last[key] = np.concatenate([v for v, _ in out]), np.concatenate([j for _, j in out])
        return last[key]

    fit = least_squares(lambda p: at(p)[0] - observed, x0, jac=lambda p: at(p)[1], bounds=(lo, hi), x_scale="jac")
    res = fit.fun
    m = res.size
    if m <= x0.size:
        return None
    J = fit.jac
    info = J.T @ J
    if not np.all(np.isfinite(info)) or np.linalg.cond(info) > 1e12:
        return None
    ss = float(res @ res)
    # a misfit is smooth, not white: the residual's correlation from one position to the next
    # thins the independent samples, as (1 + rho) / (1 - rho) (as TemplateFit.covariance does)
    lagged = sum(float(q[1:] @ q[:-1]) for q in np.split(res, splits))
    rho = min(max(lagged / ss, 0.0), 0.999) if ss > 0 else 0.0
    cov = ss / (m - x0.size) * (1.0 + rho) / (1.0 - rho) * np.linalg.inv(info)
    return ss, fit.x, cov, background


def range_blend(range_m: np.ndarray, r: float) -> tuple[int, float, float]:
    """The reference pair (i, i + 1) about range ``r``, the blend f of the farther one and the
    pair's gap (m)."""
    i = int(np.clip(np.searchsorted(range_m, r) - 1, 0, range_m.size - 2))
    gap = float(range_m[i + 1] - range_m[i])
    return i, (r - range_m[i]) / gap, gap


def _reference_at(u, window_rad, refs_v, slopes, k, i, f):
    """Sensor k's references i and i + 1 at the window angles ``u``, their blend ``f`` of the
    farther one, and the blend's slope (d / d theta): (R_i, R_i+1, R, dR) each like ``u``."""
    ra, rb = (np.interp(u, window_rad, refs_v[q, k], left=0.0, right=0.0) for q in (i, i + 1))
    slope = np.interp(u, window_rad, slopes[i, k] * (1.0 - f) + slopes[i + 1, k] * f, left=0.0, right=0.0)
    return ra, rb, ra * (1.0 - f) + rb * f, slope


def model(p: np.ndarray, window_rad: np.ndarray, cols: list, refs_v: np.ndarray, slopes: np.ndarray,
          range_m: np.ndarray, saturation_v: float, background: bool = False) -> list[tuple[np.ndarray, np.ndarray]]:
    """The face model (see the module) at ``p = (r, phi, a_0, b_0, ..., ln sigma[, r_b])``
    (``r_b`` with ``background``: the wall behind), sensor by sensor on its positions
    ``cols[k]`` of ``window_rad``: (readings (c_k,), their derivatives in every parameter
    (c_k, len(p))), clipped at ``saturation_v`` (no derivative there). ``slopes`` is
    d refs_v / d theta, as ``refs_v (n, s, w)`` at ``range_m (n,)``."""
    r, phi = p[0], p[1]
    sigma = math.exp(p[-2] if background else p[-1])
    s_col = p.size - 2 if background else p.size - 1                     # ln sigma's column
    i, f, gap = range_blend(range_m, r)
    if background:
        ib, fb, gap_b = range_blend(range_m, p[-1])
    out = []
    for k, c in enumerate(cols):
        x = window_rad[c]
        lo_k, hi_k = (x - p[2 + 2 * k]) / sigma, (p[3 + 2 * k] - x) / sigma
        up, down = ndtr(lo_k), ndtr(hi_k)
        win = up * down
        ra, rb, ref, slope = _reference_at(x - phi, window_rad, refs_v, slopes, k, i, f)
        jac = np.zeros((x.size, p.size))
        jac[:, 0] = win * (rb - ra) / gap
        jac[:, 1] = -win * slope
        edge = ref                                        # what the window's move trades: face for behind
        value = win * ref
        if background:
            ba, bb, behind, slope_b = _reference_at(x - phi, window_rad, refs_v, slopes, k, ib, fb)
            value = value + (1.0 - win) * behind
            edge = ref - behind
            jac[:, 1] -= (1.0 - win) * slope_b
            jac[:, -1] = (1.0 - win) * (bb - ba) / gap_b
        live = value < saturation_v                                            # clipped: no derivative
        pdf_lo, pdf_hi = np.exp(-0.5 * lo_k ** 2), np.exp(-0.5 * hi_k ** 2)
        jac[:, 2 + 2 * k] = -pdf_lo * down * edge / (sigma * math.sqrt(2 * math.pi))
        jac[:, 3 + 2 * k] = up * pdf_hi * edge / (sigma * math.sqrt(2 * math.pi))
        jac[:, s_col] = -(pdf_lo * lo_k * down + up * pdf_hi * hi_k) * edge / math.sqrt(2 * math.pi)
        jac[~live] = 0.0
        out.append((np.minimum(value, saturation_v), jac))
    return out
