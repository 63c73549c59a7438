"""Measurement models of the four landmark types, seen from a turntable on a robot.

A detection is z = (range_m, azimuth_rad), measured from the turntable's axis, the azimuth
counter-clockwise from the robot's heading. The robot's pose is (x_m, y_m, theta_rad) in the
world frame; the table's axis sits at ``offset_m = (forward, left)`` in the robot frame.

Each model gives the prediction h, its Jacobians with respect to the pose (2, 3) and the
landmark, and the inverse g (a landmark from a pose and a detection) with its Jacobians with
respect to the pose and to z, so that a new landmark's covariance is
G_x P_pose G_x^T + G_z R G_z^T, correlated with the pose through G_x P_pose.

- point (corner, edge): p = (p_x, p_y), range to the point;
- wall: the line x cos(phi) + y sin(phi) = rho (rho >= 0), range and azimuth of its normal;
- cylinder: centre c = (c_x, c_y) of a known radius; range to the nearest surface.
"""

from __future__ import annotations

import math

import numpy as np

from irmap_robot.geometry import wrap

__all__ = ["sensor_position", "flip_line", "point_h", "point_jacobians", "point_inverse",
           "wall_h", "wall_jacobians", "wall_inverse",
           "cylinder_h", "cylinder_jacobians", "cylinder_inverse"]


def sensor_position(pose, offset_m=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """The table axis in the world frame, s (2,), and ds/dtheta (2,)."""
    x, y, th = pose
    ox, oy = offset_m
    c, s = math.cos(th), math.sin(th)
    return (np.array([x + ox * c - oy * s, y + ox * s + oy * c]),
            np.array([-ox * s - oy * c, ox * c - oy * s]))


def flip_line(rho, phi, covariance=None):
    """The same line written the other way: (rho, phi) -> (-rho, phi + pi), phi wrapped; with a
    (2, 2) covariance of (rho, phi), whose off-diagonal changes sign with rho. The one place
    where a wall's two forms meet: every other module asks this function.

    >>> flip_line(1.0, 0.5)[:2]
    (-1.0, -2.641592653589793)
    """
    out = (-rho, wrap(phi + math.pi))
    if covariance is None:
        return out + (None,)
    return out + (np.asarray(covariance, dtype=float) * np.array([[1.0, -1.0], [-1.0, 1.0]]),)


# -- points (corners, edges) -------------------------------------------------------------------
def point_h(pose, p, offset_m=(0.0, 0.0)) -> np.ndarray:
    s, _ = sensor_position(pose, offset_m)
    d = np.asarray(p, dtype=float) - s
    return np.array([math.hypot(d[0], d[1]), wrap(math.atan2(d[1], d[0]) - pose[2])])


def point_jacobians(pose, p, offset_m=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """dh/dpose (2, 3) and dh/dp (2, 2)."""
    s, st = sensor_position(pose, offset_m)
    d = np.asarray(p, dtype=float) - s
    q = float(d @ d)
    r = math.sqrt(q)
    hp = np.array([[d[0] / r, d[1] / r], [-d[1] / q, d[0] / q]])
    hx = np.empty((2, 3))
    hx[:, :2] = -hp
    hx[0, 2] = -(d @ st) / r
    hx[1, 2] = (d[1] * st[0] - d[0] * st[1]) / q - 1.0
    return hx, hp


def point_inverse(pose, z, offset_m=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """p (2,), dp/dpose (2, 3), dp/dz (2, 2)."""
    s, st = sensor_position(pose, offset_m)
    r, b = z
    a = pose[2] + b
    c, sn = math.cos(a), math.sin(a)
    p = s + r * np.array([c, sn])
    gx = np.array([[1.0, 0.0, st[0] - r * sn], [0.0, 1.0, st[1] + r * c]])
    gz = np.array([[c, -r * sn], [sn, r * c]])
    return p, gx, gz


# -- cylinders ---------------------------------------------------------------------------------
def cylinder_h(pose, c, radius_m, offset_m=(0.0, 0.0)) -> np.ndarray:
    z = point_h(pose, c, offset_m)
    z[0] -= radius_m
    return z


def cylinder_jacobians(pose, c, radius_m, offset_m=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """dh/dpose (2, 3) and dh/dc (2, 2) (the radius is fixed)."""
    return point_jacobians(pose, c, offset_m)


def cylinder_inverse(pose, z, radius_m, offset_m=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return point_inverse(pose, (z[0] + radius_m, z[1]), offset_m)


# -- walls -------------------------------------------------------------------------------------
def wall_h(pose, line, offset_m=(0.0, 0.0)) -> np.ndarray:
    """Range and azimuth of the wall's normal from the table axis."""
    rho, phi = line
    s, _ = sensor_position(pose, offset_m)
    d = rho - (s[0] * math.cos(phi) + s[1] * math.sin(phi))
    if d < 0:                                 # seen from the side its normal points away from
        d, phi, _ = flip_line(d, phi)
    return np.array([d, wrap(phi - pose[2])])


def wall_jacobians(pose, line, offset_m=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """dh/dpose (2, 3) and dh/d(rho, phi) (2, 2)."""
    rho, phi = line
    s, st = sensor_position(pose, offset_m)
    c, sn = math.cos(phi), math.sin(phi)
    sign = 1.0 if rho - (s[0] * c + s[1] * sn) >= 0 else -1.0
    hx = np.array([[-sign * c, -sign * sn, -sign * (st[0] * c + st[1] * sn)], [0.0, 0.0, -1.0]])
    hl = np.array([[sign, sign * (s[0] * sn - s[1] * c)], [0.0, 1.0]])
    return hx, hl


def wall_inverse(pose, z, offset_m=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rho, phi) (2,), d/dpose (2, 3), d/dz (2, 2); rho >= 0."""
    r, b = z
    s, st = sensor_position(pose, offset_m)
    phi = wrap(pose[2] + b)
    c, sn = math.cos(phi), math.sin(phi)
    rho = r + s[0] * c + s[1] * sn
    k = -s[0] * sn + s[1] * c
    gx = np.array([[c, sn, st[0] * c + st[1] * sn + k], [0.0, 0.0, 1.0]])
    gz = np.array([[1.0, k], [0.0, 1.0]])
    if rho < 0:
        rho, phi, _ = flip_line(rho, phi)
        gx[0] *= -1
        gz[0] *= -1
    return np.array([rho, phi]), gx, gz
