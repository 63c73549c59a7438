"""What every method shares: the raw estimate, shifting scans, the scan's centre."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..features import _dip_between, cog, humps_of_rows, peak

__all__ = ["Estimate", "shift", "scan_centre", "summarize", "summarize_many", "estimate_many", "SensorSummary"]


@dataclass(frozen=True)
class Estimate:
    """A method's raw answer before calibration.

    type : a target type or ``"undecided"``; range_m, azimuth_rad : NaN when unknown
    scores : (4,) per type, higher is better, on a scale that calibration turns into a
        posterior (None for methods that only decide, such as the rules)
    saturated : whether the scan was treated as saturated
    """

    type: str
    range_m: float
    azimuth_rad: float
    scores: np.ndarray | None = None
    saturated: bool = False


def shift(angles_rad: np.ndarray, scan: np.ndarray, by_rad: float) -> np.ndarray:
    """``scan (s, p)`` moved by ``by_rad`` along the grid (zero where it leaves the window):
    out(a) = scan(a - by)."""
    return np.stack([np.interp(angles_rad - by_rad, angles_rad, v, left=0.0, right=0.0) for v in scan])


@dataclass(frozen=True)
class SensorSummary:
    """One sensor's scan, summarised once: its humps, its centre (the dip of a double hump,
    else the maximum) and its maximum."""

    humps: np.ndarray
    centre_rad: float
    central_v: float
    peak_rad: float
    peak_v: float

    @property
    def double_humped(self) -> bool:
        return self.humps.size >= 2


def summarize(angles_rad: np.ndarray, scan: np.ndarray, noise_v: float) -> list[SensorSummary]:
    """A :class:`SensorSummary` per sensor of ``scan (s, p)``; a sensor that saw nothing
    summarises as zeros at the window's middle."""
    return summarize_many(angles_rad, scan[None], noise_v)[0]


def summarize_many(angles_rad: np.ndarray, scans: np.ndarray, noise_v: float) -> list[list[SensorSummary]]:
    """:func:`summarize` for every scan of ``scans (n, s, p)``, with one hump search for all."""
    n, s, p = scans.shape
    found = humps_of_rows(scans.reshape(n * s, p), noise_v)
    mid = float(0.5 * (angles_rad[0] + angles_rad[-1]))
    out = []
    for i in range(n):
        row = []
        for k in range(s):
            v, pk = scans[i, k], found[i * s + k]
            if v.max() <= 0:
                row.append(SensorSummary(np.zeros(0, dtype=int), mid, 0.0, mid, 0.0))
                continue
            pa, pv = peak(angles_rad, v)
            ca, cv = _dip_between(angles_rad, v, pk, 0.15) if pk.size >= 2 else (pa, pv)
            row.append(SensorSummary(pk, ca, cv, pa, pv))
        out.append(row)
    return out


def estimate_many(method, lib, angles_rad: np.ndarray, scans: np.ndarray) -> list["Estimate"]:
    """Every scan's estimate, the per-scan summaries computed in one pass."""
    summaries = summarize_many(angles_rad, scans, lib.noise_v)
    return [method.estimate(lib, angles_rad, s, summary=m) for s, m in zip(scans, summaries)]


def scan_centre(angles_rad: np.ndarray, scan: np.ndarray, noise_v: float, variant: str = "maxdip",
                summary: list[SensorSummary] | None = None) -> tuple[float, float, bool]:
    """Centre angle and central intensity of a scan ``(s, p)``, averaged over the sensors that
    saw something, and whether any sensor is double-humped. ``variant="cog"`` takes the
    centre of gravity and the intensity there instead of the maximum (dip)."""
    summary = summary or summarize(angles_rad, scan, noise_v)
    live = [(v, m) for v, m in zip(scan, summary) if m.peak_v > 0] or list(zip(scan, summary))
    if variant == "cog":
        angles = [cog(angles_rad, v) for v, _ in live]
        levels = [float(np.interp(a, angles_rad, v)) for a, (v, _) in zip(angles, live)]
    else:
        angles = [m.centre_rad for _, m in live]
        levels = [m.central_v for _, m in live]
    return float(np.mean(angles)), float(np.mean(levels)), any(m.double_humped for m in summary)
