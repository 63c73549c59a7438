"""Shapes to draw, as arrays: covariance ellipses, circles, wall segments, the table's axis;
and one colour per landmark type.

Pure functions shared by the Rerun view (:mod:`irmap.viewer`) and the matplotlib map
(:func:`irmap.figures.map_png`), so both draw the same thing. All coordinates are metres in the
world frame unless a docstring says otherwise.

>>> e = ellipses_m(np.array([[1.0, 2.0]]), np.array([np.diag([0.04, 0.01])]), k_sigma=1.0, n=4)
>>> e.shape
(1, 5, 2)
>>> np.ptp(e[0], axis=0).round(6).tolist()     # 1-sigma: 0.2 m along x, 0.1 m along y
[0.4, 0.2]
"""

from __future__ import annotations

import math

import numpy as np

from .export import wall_endpoints

__all__ = ["TYPE_COLORS", "TRUTH_COLOR", "PATH_COLOR", "TRUE_PATH_COLOR", "k_sigma", "ellipses_m",
           "circles_m", "wall_segments_m", "table_axis_m"]

# RGB 0-255, colour-blind-safe (Okabe-Ito); truth is a muted grey under everything
TYPE_COLORS = {"plane": (0, 114, 178), "corner": (213, 94, 0), "edge": (230, 159, 0),
               "cylinder": (0, 158, 115), "point": (204, 121, 167), "undecided": (120, 120, 120)}
TRUTH_COLOR = (170, 170, 170)
PATH_COLOR = (40, 40, 40)
TRUE_PATH_COLOR = (86, 180, 233)


def k_sigma(probability: float = 0.95) -> float:
    """The Mahalanobis radius holding ``probability`` of a 2-D Gaussian: sqrt(-2 ln(1 - p))
    (the chi-square quantile with 2 degrees of freedom has this closed form).

    >>> round(k_sigma(0.95) ** 2, 4)
    5.9915
    """
    if not 0.0 < probability < 1.0:
        raise ValueError(f"probability must be in (0, 1), got {probability}")
    return math.sqrt(-2.0 * math.log1p(-probability))


def ellipses_m(means_m, covariances, k_sigma: float = k_sigma(0.95), n: int = 48) -> np.ndarray:
    """Closed polylines of the ellipses (x - mean)^T C^-1 (x - mean) = k^2.

    means_m : (m, 2); covariances : (m, 2, 2), symmetric positive semi-definite, m^2.
    Returns (m, n + 1, 2), the first point repeated at the end.
    """
    means = np.asarray(means_m, dtype=float).reshape(-1, 2)
    covs = np.asarray(covariances, dtype=float).reshape(-1, 2, 2)
    w, v = np.linalg.eigh(0.5 * (covs + covs.transpose(0, 2, 1)))          # (m, 2), (m, 2, 2)
    t = np.linspace(0.0, 2.0 * np.pi, n + 1)
    unit = np.stack([np.cos(t), np.sin(t)])                                 # (2, n + 1)
    axes = v * (k_sigma * np.sqrt(np.clip(w, 0.0, None)))[:, None, :]       # columns scaled
    return means[:, None, :] + np.einsum("mij,jk->mki", axes, unit)


def circles_m(centers_m, radii_m, n: int = 48) -> np.ndarray:
    """Closed polylines of circles: centers_m (m, 2), radii_m (m,) or a scalar -> (m, n + 1, 2)."""
    c = np.asarray(centers_m, dtype=float).reshape(-1, 2)
    r = np.broadcast_to(np.asarray(radii_m, dtype=float), (c.shape[0],))
    t = np.linspace(0.0, 2.0 * np.pi, n + 1)
    return c[:, None, :] + r[:, None, None] * np.stack([np.cos(t), np.sin(t)], axis=-1)[None]


def wall_segments_m(lines, extents_m) -> np.ndarray:
    """(m, 2, 2) end points of walls: lines (m, 2) of (rho_m, phi_rad), extents_m m of (min, max)
    along the line, measured as -x sin(phi) + y cos(phi) (or None: seen too little, 20 cm)."""
    return np.array([wall_endpoints(line, ext) for line, ext in zip(lines, extents_m)]).reshape(-1, 2, 2)


def table_axis_m(pose, table_offset_m) -> np.ndarray:
    """(2,) the turntable's axis in the world frame, for a robot pose (x_m, y_m, heading_rad)
    and the axis at table_offset_m (forward, left) in the robot frame.

    >>> table_axis_m((1.0, 2.0, math.pi / 2), (0.1, 0.0)).round(6).tolist()
    [1.0, 2.1]
    """
    x, y, th = (float(v) for v in pose)
    f, l = (float(v) for v in table_offset_m)
    c, s = math.cos(th), math.sin(th)
    return np.array([x + f * c - l * s, y + f * s + l * c])
