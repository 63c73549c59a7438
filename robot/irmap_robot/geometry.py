"""Planar geometry shared by the rig and the host: angles and pose algebra.

A pose is ``(x_m, y_m, theta_rad)`` in the world frame; a move ``u = (dx_m, dy_m,
dtheta_rad)`` is given in the robot's frame at its start. Pure functions of numbers and
arrays, with numpy only, so that importing them imports nothing of the simulator.

>>> round(wrap(3 * 3.141592653589793), 6)
-3.141593
>>> round(difference(3.1, -3.1), 6)
-0.083185
>>> p, u = (1.0, 2.0, 0.5), (0.3, -0.1, 0.2)
>>> bool(np.allclose(between(p, compose(p, u)), u))
True
>>> bool(np.allclose(compose(p, inverse(p)), 0.0))
True
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["wrap", "difference", "compose", "compose_jacobians", "inverse", "between",
           "velocity_increment", "velocity_jacobian"]


def wrap(angle_rad):
    """Angle(s) in [-pi, pi): a float for a scalar, an array for an array."""
    out = (np.asarray(angle_rad, dtype=float) + np.pi) % (2 * np.pi) - np.pi
    return float(out) if out.ndim == 0 else out


def difference(a_rad, b_rad):
    """a - b, wrapped: the shortest signed turn from b to a."""
    return wrap(np.asarray(a_rad, dtype=float) - np.asarray(b_rad, dtype=float))


def compose(pose, u) -> np.ndarray:
    """``pose (+) u`` (3,): the pose after the move ``u`` given in the robot's frame."""
    x, y, th = (float(v) for v in pose)
    c, s = math.cos(th), math.sin(th)
    return np.array([x + u[0] * c - u[1] * s, y + u[0] * s + u[1] * c, wrap(th + u[2])])


def compose_jacobians(pose, u) -> tuple[np.ndarray, np.ndarray]:
    """d compose / d pose (3, 3) and d compose / d u (3, 3)."""
    th = pose[2]
    c, s = math.cos(th), math.sin(th)
    fx = np.array([[1.0, 0.0, -u[0] * s - u[1] * c], [0.0, 1.0, u[0] * c - u[1] * s], [0.0, 0.0, 1.0]])
    fu = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return fx, fu


def inverse(pose) -> np.ndarray:
    """``(-) pose`` (3,): the move that takes ``pose`` back to the origin, so that
    ``compose(pose, inverse(pose))`` is the origin."""
    x, y, th = (float(v) for v in pose)
    c, s = math.cos(th), math.sin(th)
    return np.array([-x * c - y * s, x * s - y * c, wrap(-th)])


def inverse_jacobian(pose) -> np.ndarray:
    """d inverse / d pose (3, 3)."""
    x, y, th = (float(v) for v in pose)
    c, s = math.cos(th), math.sin(th)
    return np.array([[-c, -s, s * x - c * y], [s, -c, c * x + s * y], [0.0, 0.0, -1.0]])


def between(a, b) -> np.ndarray:
    """``(-) a (+) b`` (3,): pose b in the frame of pose a, the move u with compose(a, u) = b."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, wrap(b[2] - a[2])])


def velocity_increment(v_m_s: float, omega_rad_s: float, dt_s: float) -> np.ndarray:
    """The move (3,) of a robot driving at a constant forward speed ``v`` and turn rate
    ``omega`` for ``dt``: an arc of radius v / omega (a straight line when omega is 0)."""
    a = omega_rad_s * dt_s
    d = v_m_s * dt_s
    if abs(a) < 1e-4:                       # the arc's series in the turn
        return np.array([d * (1.0 - a * a / 6.0), d * (a / 2.0 - a ** 3 / 24.0), a])
    return np.array([d * math.sin(a) / a, d * 2.0 * math.sin(a / 2.0) ** 2 / a, a])


def velocity_jacobian(v_m_s: float, omega_rad_s: float, dt_s: float) -> np.ndarray:
    """d velocity_increment / d (v, omega) (3, 2)."""
    a = omega_rad_s * dt_s
    if abs(a) < 1e-4:                        # sin(a)/a, (1 - cos a)/a and their derivatives, as series
        f, g, df, dg = 1.0 - a * a / 6.0, a / 2.0 - a ** 3 / 24.0, -a / 3.0, 0.5 - a * a / 8.0
    else:
        s, c = math.sin(a), math.cos(a)
        f, g = s / a, 2.0 * math.sin(a / 2.0) ** 2 / a
        df, dg = (c * a - s) / (a * a), (s * a - (1.0 - c)) / (a * a)
    d = v_m_s * dt_s
    return np.array([[dt_s * f, d * df * dt_s], [dt_s * g, d * dg * dt_s], [0.0, dt_s]])
