"""Splitting a wide scan into target returns.

A full turn of the table in a room sees several targets. Each sensor's scan is cut into
humps: maxima standing out of the noise, each owning the positions from the valley (or the
noise floor) on its left to the one on its right. The humps of the two sensors of a pair
are then matched into returns: the same target seen by the left sensor a little before
the right one (by up to the parallax of the closest target), at a similar height. Two
returns that meet at a valley which stays above the noise floor in both sensors touch: the
surfaces are continuous there, as the two walls of a corner are; that is how the
detector keeps a corner's two humps together.

Scans here are circular when they cover a full turn (``circular=True``): index arithmetic
wraps. Shapes: a scan is ``(n_sensors, p)``; masks are boolean of the same shape.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import find_peaks

__all__ = ["Hump", "Return", "humps", "returns"]


@dataclass(frozen=True)
class Hump:
    """A maximum of one sensor's scan and the positions it owns.

    peak, lo, hi : indices (lo..hi inclusive, wrapping when circular); lo_valley,
    hi_valley : whether each end is a valley shared with a neighbouring hump (True) or the
    noise floor (False); height_v : the reading at the peak
    """

    peak: int
    lo: int
    hi: int
    lo_valley: bool
    hi_valley: bool
    height_v: float


@dataclass(frozen=True)
class Return:
    """One target's return: a hump per sensor. With two sensors, a hump the other sensor has
    no partner for is left out (a target only one sensor sees cannot be judged by parallax).

    centre : index of the return's centre (the middle of its peaks); mask : (s, p) the
    positions that belong to it
    """

    centre: int
    humps: tuple
    mask: np.ndarray


def _span(lo: int, hi: int, p: int, circular: bool) -> np.ndarray:
    if not circular or lo <= hi:
        return np.arange(lo, hi + 1)
    return np.r_[lo:p, 0:hi + 1]


def humps(v: np.ndarray, floor_v: float, prominence_v: float, circular: bool,
          smooth: int = 3) -> list[Hump]:
    """The humps of one sensor's scan ``v (p,)``: maxima above ``floor_v`` with at least
    ``prominence_v`` (or a tenth of their height) over the valleys beside them."""
    p = v.size
    k = np.ones(smooth) / smooth
    if circular:
        pad = p // 2
        ext = np.concatenate([v[-pad:], v, v[:pad]])
        s = np.convolve(ext, k, mode="same")
    else:
        pad = 0
        s = np.convolve(np.concatenate([[0.0], v, [0.0]]), k, mode="same")[1:-1]
        ext = v
    idx, props = find_peaks(s, height=floor_v, prominence=prominence_v)
    keep = props["prominences"] >= 0.1 * s[idx]
    idx = idx[keep]
    if circular:
        idx = np.unique((idx[(idx >= pad) & (idx < pad + p)] - pad) % p)
        s = s[pad:pad + p]
    if idx.size == 0:
        return []
    above = s >= floor_v
    out = []
    n = idx.size
    for i, pk in enumerate(idx):
        ends = []
        for direction in (-1, +1):
            k = i + direction
            nb = idx[k % n] if (circular or 0 <= k < n) else None
            # the positions walked from the peak: on until the reading drops below the floor
            # or the neighbour's peak is reached (a valley between them)
            if circular:                     # once round, back to the peak itself at most
                seq = (pk + direction * np.arange(1, p + 1)) % p
            else:
                seq = np.arange(pk + 1, p) if direction > 0 else np.arange(pk - 1, -1, -1)
            below = np.flatnonzero(~above[seq])
            stop = int(below[0]) if below.size else seq.size
            at_nb = seq.size if nb is None else int(((nb - pk) * direction - 1) % p)
            valley = at_nb < stop
            path = seq[:min(stop, at_nb)]
            end = pk
            if valley and path.size:
                low = s[path]
                end = int(path[low == low.min()].min())          # the valley's lowest point
            elif path.size:
                end = int(path[-1])
            ends.append((int(end), valley))
        (lo, lo_v), (hi, hi_v) = ends
        out.append(Hump(int(pk), lo, hi, lo_v, hi_v, float(v[pk])))
    return out


def returns(scan_v: np.ndarray, step_rad: float, floor_v: float, prominence_v: float,
            max_parallax_rad: float, circular: bool) -> list[Return]:
    """The target returns of a scan ``(s, p)``: each sensor's humps, paired for two sensors
    (left sensor first, the right one up to ``max_parallax_rad`` later, heights within a
    factor of 3)."""
    s, p = scan_v.shape
    per = [humps(row, floor_v, prominence_v, circular) for row in scan_v]
    if s == 1:
        out = []
        for h in per[0]:
            m = np.zeros((1, p), bool)
            m[0, _span(h.lo, h.hi, p, circular)] = True
            out.append(Return(h.peak, (h,), m))
        return out
    left, right = per
    max_lag = int(math.ceil(max_parallax_rad / step_rad))
    slack = int(math.ceil(math.radians(3.0) / step_rad))
    pairs = []
    for i, a in enumerate(left):
        for j, b in enumerate(right):
            lag = b.peak - a.peak
            if circular:
                lag = (lag + p // 2) % p - p // 2
            if -slack <= lag <= max_lag + slack:
                ratio = max(a.height_v, b.height_v) / max(min(a.height_v, b.height_v), 1e-9)
                if ratio <= 3.0:
                    pairs.append((abs(lag - max_lag / 2) + 50 * math.log(ratio), i, j, lag))
    pairs.sort()
    used_l, used_r, out = set(), set(), []
    for _, i, j, lag in pairs:
        if i in used_l or j in used_r:
            continue
        used_l.add(i)
        used_r.add(j)
        a, b = left[i], right[j]
        m = np.zeros((2, p), bool)
        m[0, _span(a.lo, a.hi, p, circular)] = True
        m[1, _span(b.lo, b.hi, p, circular)] = True
        centre = (a.peak + lag // 2) % p if circular else a.peak + lag // 2
        out.append(Return(int(centre), (a, b), m))
    out.sort(key=lambda r: r.centre)
    return out
