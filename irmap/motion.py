"""The mapper's motion error model: how uncertain a move is.

A move is an increment u = (dx_m, dy_m, dtheta_rad) in the robot's frame at its start, or a
drive at forward speed v and turn rate omega for dt (an arc, :func:`irmap_robot.geometry.
velocity_increment`). Its error is a random walk: each variance grows linearly with the
distance driven d, the angle turned |dtheta| and the time taken dt,

    var_forward = forward_m2_per_m d + forward_m2_per_s dt + forward_m2
    var_lateral = lateral_m2_per_m d + lateral_m2_per_s dt + lateral_m2
    var_heading = heading_rad2_per_m d + heading_rad2_per_rad |dtheta| + heading_rad2_per_s dt + heading_rad2

so that a straight path cut into n moves has the covariance of the same path in one move,
however often ``move()`` is called (a model whose standard deviation is proportional to the
move, as a rig's per-move odometry error often is, shrinks as 1/n when the moves get
shorter). The per-second terms are constant in time: they grow while the robot stands still
(a gyro's drift, wheels creeping); the last three are per move, for a rig whose odometry has
a per-reading jitter.

>>> m = MotionNoise(forward_m2_per_m=1e-4)
>>> one = m.covariance((1.0, 0.0, 0.0))
>>> bool(np.isclose(10 * m.covariance((0.1, 0.0, 0.0))[0, 0], one[0, 0]))
True
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from irmap_robot.geometry import velocity_increment

__all__ = ["MotionNoise"]


@dataclass(frozen=True)
class MotionNoise:
    """Variance rates of a move's error (see the module's docstring); all >= 0."""

    forward_m2_per_m: float = 0.0
    lateral_m2_per_m: float = 0.0
    heading_rad2_per_m: float = 0.0
    heading_rad2_per_rad: float = 0.0
    forward_m2_per_s: float = 0.0
    lateral_m2_per_s: float = 0.0
    heading_rad2_per_s: float = 0.0
    forward_m2: float = 0.0
    lateral_m2: float = 0.0
    heading_rad2: float = 0.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"MotionNoise.{f.name}: expected a finite value >= 0, got {v!r}")

    def covariance(self, u, dt_s: float = 0.0) -> np.ndarray:
        """(3, 3) covariance (robot frame at the move's start) of the move ``u`` taking ``dt_s``;
        each variance floored at 1e-18."""
        d, turn = math.hypot(u[0], u[1]), abs(u[2])
        var = np.array([self.forward_m2_per_m * d + self.forward_m2_per_s * dt_s + self.forward_m2,
                        self.lateral_m2_per_m * d + self.lateral_m2_per_s * dt_s + self.lateral_m2,
                        self.heading_rad2_per_m * d + self.heading_rad2_per_rad * turn
                        + self.heading_rad2_per_s * dt_s + self.heading_rad2])
        return np.diag(np.maximum(var, 1e-18))

    def drive(self, v_m_s: float, omega_rad_s: float, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The move (3,) of a drive at (v, omega) for dt, and its covariance (3, 3)."""
        u = velocity_increment(v_m_s, omega_rad_s, dt_s)
        return u, self.covariance(u, dt_s)
