"""What every method shares: the raw estimate, shifting scans, the scan's centre."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..features import central, cog

__all__ = ["Estimate", "shift", "scan_centre"]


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


def scan_centre(angles_rad: np.ndarray, scan: np.ndarray, noise_v: float, variant: str = "maxdip") -> tuple[float, float, bool]:
    """Centre angle and central intensity of a scan ``(s, p)``, averaged over its sensors,
    and whether any sensor is double-humped. ``variant="cog"`` takes the centre of gravity
    and the intensity there instead of the maximum (dip)."""
    angles, levels, double = [], [], False
    live = [v for v in scan if v.max() > 0] or list(scan)      # a sensor that saw nothing says nothing
    for v in live:
        if v.max() <= 0:
            angles.append(0.0)
            levels.append(0.0)
            continue
        c = central(angles_rad, v, noise_v)
        double |= c.double_humped
        if variant == "cog":
            a = cog(angles_rad, v)
            angles.append(a)
            levels.append(float(np.interp(a, angles_rad, v)))
        else:
            angles.append(c.angle_rad)
            levels.append(c.intensity_v)
    return float(np.mean(angles)), float(np.mean(levels)), double
