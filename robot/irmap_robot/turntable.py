"""The rotary table: where each sensor sits and looks for a given table angle.

One sensor sits on the table's axis; two sit side by side, ``separation_m`` centre to centre,
both looking along the table's direction. Sensor 0 of a pair is the left one (on the
counter-clockwise side of the look direction), sensor 1 the right one. Table angles are
counter-clockwise from the robot's heading; poses are ``(x_m, y_m, heading_rad)`` of the
table's axis in the world frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Turntable", "SENSOR_NAMES", "parallax_rad"]

SENSOR_NAMES = {1: ("centre",), 2: ("left", "right")}


@dataclass(frozen=True)
class Turntable:
    n_sensors: int
    separation_m: float
    jitter_rad: float = 0.0

    def __post_init__(self):
        if self.n_sensors not in SENSOR_NAMES:
            raise ValueError(f"n_sensors must be 1 or 2, got {self.n_sensors}")
        if self.separation_m < 0 or self.jitter_rad < 0:
            raise ValueError("separation_m and jitter_rad must be >= 0")

    @property
    def sensor_names(self) -> tuple[str, ...]:
        return SENSOR_NAMES[self.n_sensors]

    def lateral_offsets_m(self) -> np.ndarray:
        """(n_sensors,) offset of each sensor to the left of the table's axis."""
        if self.n_sensors == 1:
            return np.zeros(1)
        h = 0.5 * self.separation_m
        return np.array([h, -h])

    def sensor_rays(self, table_angle_rad: np.ndarray, pose=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
        """Origins ``(n_sensors, p, 2)`` (world frame, m) and look directions ``(p,)`` (rad)."""
        a = np.asarray(table_angle_rad, dtype=float).reshape(-1)
        x, y, heading = (float(v) for v in pose)
        look = heading + a
        left = np.stack([-np.sin(look), np.cos(look)], axis=-1)            # (p, 2)
        lat = self.lateral_offsets_m()[:, None, None]                      # (n, 1, 1)
        origins = np.array([x, y])[None, None, :] + lat * left[None, :, :]
        return origins, look

    def jittered(self, table_angle_rad: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Angles the table really reached: commanded plus Gaussian positioning error."""
        a = np.asarray(table_angle_rad, dtype=float)
        if self.jitter_rad == 0.0:
            return a.copy()
        return a + rng.normal(0.0, self.jitter_rad, size=a.shape)


def parallax_rad(distance_m: float, separation_m: float) -> float:
    """Table-angle difference between the two sensors' views of a point at ``distance_m``
    from the axis: ``2 asin(separation / 2 / distance)``."""
    return 2.0 * math.asin(0.5 * separation_m / distance_m)
