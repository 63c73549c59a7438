"""Paper B (Aytaç & Barshan): two sensors, decision rules, no templates.

In order: a double-humped scan is a corner (azimuth: the mean of the two sensors' dips); a
pair whose maxima lie less than 6.75 deg apart is a plane; otherwise the ratio of the
intensity where the two scans cross to the maximum intensity separates edges (above 0.65)
from cylinders; scans that do not cross are undecided. Azimuth: the mean of the two maxima's
angles. Range: linear interpolation on the type's central-intensity curve, calibrated on
two-sensor references.

Paper B's thresholds were "empirically determined" on its rig; by default they are determined
the same way here, from the two-sensor references given (``RuleThresholds.learned``), and the
published 6.75 deg and 0.65 remain available as ``thresholds="paper"``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..detection import UNDECIDED
from ..features import intersection, peak
from ..references import ReferenceLibrary
from .base import Estimate, SensorSummary, scan_centre, summarize

__all__ = ["Rules", "RuleThresholds"]


@dataclass(frozen=True)
class RuleThresholds:
    """Paper B's two thresholds; the defaults are the values it published."""

    plane_max_separation_rad: float = math.radians(6.75)
    edge_min_ratio: float = 0.65

    @classmethod
    def learned(cls, lib: ReferenceLibrary) -> "RuleThresholds":
        """The thresholds "empirically determined", as paper B did, but from the reference
        set at hand: each one splits its two groups of references with the fewest errors,
        at the middle of the widest such gap."""
        angles = lib.angles_rad
        sep, ratio = {}, {}
        for kind in ("plane", "edge", "cylinder"):
            r = lib[kind]
            s_, q_ = [], []
            for scan in r.scans:
                (al, il), (ar, ir) = peak(angles, scan[0]), peak(angles, scan[1])
                s_.append(abs(al - ar))
                cross = intersection(angles, scan[0], scan[1], al, ar)
                q_.append(cross[1] / (0.5 * (il + ir)) if cross else np.nan)
            sep[kind], ratio[kind] = np.array(s_), np.array(q_)
        plane = _split(sep["plane"], np.concatenate([sep["edge"], sep["cylinder"]]))
        edge = _split(ratio["cylinder"], ratio["edge"])
        return cls(plane, edge)


def _split(low: np.ndarray, high: np.ndarray) -> float:
    """Threshold with ``low`` below and ``high`` above, fewest misplaced, widest margin."""
    low, high = low[np.isfinite(low)], high[np.isfinite(high)]
    values = np.unique(np.concatenate([low, high]))
    cands = 0.5 * (values[1:] + values[:-1]) if values.size > 1 else values
    errors = np.array([(low >= c).sum() + (high <= c).sum() for c in cands])
    best = np.nonzero(errors == errors.min())[0]
    gaps = np.array([np.min(np.abs(values - cands[i])) for i in best])
    return float(cands[best[np.argmax(gaps)]])


class Rules:
    """``thresholds="learned"`` (from the references) or ``"paper"`` (6.75 deg, 0.65), or
    a :class:`RuleThresholds`."""

    name = "rules"

    def __init__(self, thresholds: "RuleThresholds | str" = "learned"):
        self.thresholds = thresholds

    def thresholds_for(self, lib: ReferenceLibrary) -> RuleThresholds:
        if isinstance(self.thresholds, RuleThresholds):
            return self.thresholds
        if self.thresholds == "paper":
            return RuleThresholds()
        key = ("rules", "thresholds")
        if key not in lib.derived:
            lib.derived[key] = RuleThresholds.learned(lib)
        return lib.derived[key]

    def decide(self, angles: np.ndarray, scan: np.ndarray, noise_v: float,
               thresholds: RuleThresholds = RuleThresholds(),
               summary: list[SensorSummary] | None = None) -> tuple[str, float]:
        """The rules' type and azimuth for a pair ``scan (2, p)``."""
        if scan.shape[0] != 2:
            raise ValueError("the rules need a two-sensor scan")
        left, right = summary or summarize(angles, scan, noise_v)
        if left.double_humped and right.double_humped:
            return "corner", 0.5 * (left.centre_rad + right.centre_rad)
        azimuth = 0.5 * (left.peak_rad + right.peak_rad)
        if abs(left.peak_rad - right.peak_rad) < thresholds.plane_max_separation_rad:
            return "plane", azimuth
        cross = intersection(angles, scan[0], scan[1], left.peak_rad, right.peak_rad)
        if cross is None:
            return UNDECIDED, azimuth
        ratio = cross[1] / (0.5 * (left.peak_v + right.peak_v))
        return ("edge" if ratio > thresholds.edge_min_ratio else "cylinder"), azimuth

    def estimate(self, lib: ReferenceLibrary, angles: np.ndarray, scan: np.ndarray,
                 summary: list[SensorSummary] | None = None) -> Estimate:
        summary = summary or summarize(angles, scan, lib.noise_v)
        kind, azimuth = self.decide(angles, scan, lib.noise_v, self.thresholds_for(lib), summary)
        if kind == UNDECIDED:
            return Estimate(kind, math.nan, azimuth)
        _, level, _ = scan_centre(angles, scan, lib.noise_v, summary=summary)
        saturated = level >= lib.saturation_v - lib.saturation_tol_v
        r = lib[kind]
        if saturated and r.saturated.any():       # the curve is flat there: the saturated span's middle
            range_m = float(np.mean(r.range_m[r.saturated]))
        else:
            range_m = lib.range_from_central(kind, level)
        return Estimate(kind, range_m, azimuth, None, saturated)
