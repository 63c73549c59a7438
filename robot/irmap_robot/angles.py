"""Angles: wrapping and differences, in one place.

>>> round(wrap(3 * 3.141592653589793), 6)
-3.141593
>>> round(difference(3.1, -3.1), 6)
-0.083185
"""

from __future__ import annotations

import numpy as np

__all__ = ["wrap", "difference"]


def wrap(angle_rad):
    """Angle(s) in [-pi, pi): a float for a scalar, an array for an array."""
    out = (np.asarray(angle_rad, dtype=float) + np.pi) % (2 * np.pi) - np.pi
    return float(out) if out.ndim == 0 else out


def difference(a_rad, b_rad):
    """a - b, wrapped: the shortest signed turn from b to a."""
    return wrap(np.asarray(a_rad, dtype=float) - np.asarray(b_rad, dtype=float))

