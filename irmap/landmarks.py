"""Landmark models: one object per kind of landmark, in one registry.

A landmark's state is two numbers in the world frame: a wall's line (rho_m, phi_rad) with
rho >= 0 in its canonical form, a point's position (x_m, y_m) (corners, edges and the generic
``"point"`` of non-IR sources), a cylinder's centre (x_m, y_m) of a known radius. A sighting
is z = (range_m, azimuth_rad) from a turntable at ``offset_m`` (forward, left) on a robot at
pose (x_m, y_m, theta_rad); the scalar models are those of :mod:`irmap.measurement`.

Each model gives

- ``predict(pose, mean, offset_m, radius_m)`` -> z (2,), and ``jacobians`` -> dz/dpose (2, 3),
  dz/dmean (2, 2);
- ``predict_batch(pose, means (k, 2), offset_m, radii (k,))`` -> z (k, 2), dz/dpose (k, 2, 3),
  dz/dmean (k, 2, 2), equal to the scalar forms row by row;
- ``inverse(pose, z, offset_m, radius_m)`` -> mean (2,), dmean/dpose (2, 3), dmean/dz (2, 2);
- ``canonical(mean, covariance)``: the one way of writing the landmark (a wall with rho >= 0,
  its angle wrapped), and ``difference(a, b)``: a - b in the state, the same landmark written
  either way being 0 apart;
- ``anchor(mean)`` (2,): a world point of the landmark (a wall's foot of the normal from the
  origin), for drawing and distances.

Which landmark types a detection may be associated with (its own, or a known confusion of the
classifier) is :func:`compatible`.

>>> import numpy as np
>>> m = model("plane")
>>> z = m.predict((0.0, 0.0, 0.0), (2.0, 0.0))
>>> [round(float(v), 6) for v in z]
[2.0, 0.0]
>>> bool(np.allclose(m.difference(np.array([2.0, 0.0]), np.array([-2.0, np.pi])), 0.0))
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from irmap_robot.geometry import wrap

from . import measurement as mm

__all__ = ["Observation", "LandmarkEstimate", "LandmarkModel", "WallModel", "PointModel", "CylinderModel", "LANDMARK_TYPES", "ALL_ROUND",
           "model", "compatible", "is_wall", "angle_index"]

LANDMARK_TYPES = ("plane", "corner", "edge", "cylinder", "point")
# the types a sensor sees from every side: within its reach, not seeing one says it is not there
# (a wall, corner or edge is seen from some sides only)
ALL_ROUND = ("cylinder", "point")
# which landmark types a detection of a type may be associated with (the known confusions)
_COMPATIBLE = {"plane": ("plane",), "corner": ("corner",), "edge": ("edge", "cylinder"),
               "cylinder": ("cylinder", "edge"), "point": ("point",)}


@dataclass(frozen=True)
class Observation:
    """One sighting, in the turntable's frame.

    type : one of ``LANDMARK_TYPES`` (or ``"undecided"``: nothing to map); range_m,
    azimuth_rad : from the table's axis, the azimuth counter-clockwise from the robot's
    heading; covariance : (2, 2) of (range_m, azimuth_rad)
    """

    type: str
    range_m: float
    azimuth_rad: float
    covariance: np.ndarray
    posterior: np.ndarray | None = None     # (4,) over TARGET_TYPES, when the source gives one
    radius_m: float | None = None           # a cylinder's radius (the mapper's default if None)


@dataclass
class LandmarkEstimate:
    """A landmark of the map. mean : (2,) (rho, phi) for a wall, (x, y) otherwise, world
    frame; covariance : (2, 2); extent_m : a wall's observed span along its line (min, max),
    measured as -x sin(phi) + y cos(phi) of the foot points; radius_m : a cylinder's;
    type_posterior : (4,) over TARGET_TYPES, the product of its detections' posteriors
    (None for generic points); feet_m : a wall's foot points along its line, one per sighting
    (what ``extent_m`` spans)."""

    id: int
    type: str
    mean: np.ndarray
    covariance: np.ndarray
    sightings: int
    confirmed: bool
    extent_m: tuple[float, float] | None = None
    radius_m: float = 0.0
    type_posterior: np.ndarray | None = None
    feet_m: np.ndarray | None = None


class LandmarkModel:
    """The interface; see the module's docstring. ``angle`` is the index of the state's angle
    (wrapped after each update), or None."""

    kind = ""
    angle: int | None = None

    def predict(self, pose, mean, offset_m=(0.0, 0.0), radius_m: float = 0.0) -> np.ndarray:
        raise NotImplementedError

    def jacobians(self, pose, mean, offset_m=(0.0, 0.0), radius_m: float = 0.0):
        raise NotImplementedError

    def inverse(self, pose, z, offset_m=(0.0, 0.0), radius_m: float = 0.0):
        raise NotImplementedError

    def predict_batch(self, pose, means, offset_m=(0.0, 0.0), radii=None):
        raise NotImplementedError

    def canonical(self, mean, covariance=None):
        return np.asarray(mean, dtype=float).copy(), None if covariance is None else np.asarray(covariance, float)

    def transform(self, mean, covariance, pose):
        """The landmark (mean (2,), covariance (2, 2)) of a frame B given in frame A, where
        ``pose`` (3,) is B's origin and heading in A: a point p_A = R p_B + t."""
        c, s = math.cos(pose[2]), math.sin(pose[2])
        rot = np.array([[c, -s], [s, c]])
        return rot @ np.asarray(mean, dtype=float) + np.asarray(pose[:2], dtype=float), rot @ covariance @ rot.T

    def difference(self, a, b) -> np.ndarray:
        return np.asarray(a, dtype=float) - np.asarray(b, dtype=float)

    def anchor(self, mean) -> np.ndarray:
        return np.asarray(mean, dtype=float).copy()


class PointModel(LandmarkModel):
    """A point (x_m, y_m) seen at its range and bearing; a cylinder is one of these whose range
    is to its surface, ``radius_m`` short of its centre."""

    kind = "point"

    def predict(self, pose, mean, offset_m=(0.0, 0.0), radius_m: float = 0.0) -> np.ndarray:
        z = mm.point_h(pose, mean, offset_m)
        z[0] -= radius_m
        return z

    def jacobians(self, pose, mean, offset_m=(0.0, 0.0), radius_m: float = 0.0):
        return mm.point_jacobians(pose, mean, offset_m)

    def inverse(self, pose, z, offset_m=(0.0, 0.0), radius_m: float = 0.0):
        return mm.point_inverse(pose, (z[0] + radius_m, z[1]), offset_m)

    def predict_batch(self, pose, means, offset_m=(0.0, 0.0), radii=None):
        s, st = mm.sensor_position(pose, offset_m)
        d = np.asarray(means, dtype=float) - s
        dx, dy = d[:, 0], d[:, 1]
        q = dx * dx + dy * dy
        rr = np.sqrt(q)
        k = len(d)
        hl = np.empty((k, 2, 2))
        hl[:, 0, 0], hl[:, 0, 1], hl[:, 1, 0], hl[:, 1, 1] = dx / rr, dy / rr, -dy / q, dx / q
        hx = np.empty((k, 2, 3))
        hx[:, :, :2] = -hl
        hx[:, 0, 2] = -(dx * st[0] + dy * st[1]) / rr
        hx[:, 1, 2] = (dy * st[0] - dx * st[1]) / q - 1.0
        z = np.empty((k, 2))
        z[:, 0] = rr if radii is None else rr - np.asarray(radii, dtype=float)
        z[:, 1] = wrap(np.arctan2(dy, dx) - pose[2])
        return z, hx, hl


class CylinderModel(PointModel):
    kind = "cylinder"


class WallModel(LandmarkModel):
    """A wall's line x cos(phi) + y sin(phi) = rho, seen along its normal from either side."""

    kind = "wall"
    angle = 1

    def predict(self, pose, mean, offset_m=(0.0, 0.0), radius_m: float = 0.0) -> np.ndarray:
        return mm.wall_h(pose, mean, offset_m)

    def jacobians(self, pose, mean, offset_m=(0.0, 0.0), radius_m: float = 0.0):
        return mm.wall_jacobians(pose, mean, offset_m)

    def inverse(self, pose, z, offset_m=(0.0, 0.0), radius_m: float = 0.0):
        return mm.wall_inverse(pose, z, offset_m)

    def predict_batch(self, pose, means, offset_m=(0.0, 0.0), radii=None):
        s, st = mm.sensor_position(pose, offset_m)
        means = np.asarray(means, dtype=float)
        c, sn = np.cos(means[:, 1]), np.sin(means[:, 1])
        ahead = means[:, 0] - (s[0] * c + s[1] * sn)
        sign = np.where(ahead >= 0, 1.0, -1.0)
        k = len(means)
        hx = np.zeros((k, 2, 3))
        hx[:, 0, 0], hx[:, 0, 1], hx[:, 0, 2] = -sign * c, -sign * sn, -sign * (st[0] * c + st[1] * sn)
        hx[:, 1, 2] = -1.0
        hl = np.zeros((k, 2, 2))
        hl[:, 0, 0], hl[:, 0, 1], hl[:, 1, 1] = sign, sign * (s[0] * sn - s[1] * c), 1.0
        _, facing, _ = mm.flip_line(0.0, means[:, 1])
        normal = np.where(ahead >= 0, means[:, 1], facing) - pose[2]
        return np.stack([np.abs(ahead), wrap(normal)], axis=1), hx, hl

    def transform(self, mean, covariance, pose):
        """A line of frame B in frame A (B's pose in A is ``pose``): phi_A = phi_B + theta,
        rho_A = rho_B + n_A . t, canonical (rho >= 0), the covariance carried by the Jacobian."""
        phi = float(mean[1]) + float(pose[2])
        n, dn = np.array([math.cos(phi), math.sin(phi)]), np.array([-math.sin(phi), math.cos(phi)])
        t = np.asarray(pose[:2], dtype=float)
        j = np.array([[1.0, float(dn @ t)], [0.0, 1.0]])
        return self.canonical(np.array([float(mean[0]) + float(n @ t), phi]), j @ covariance @ j.T)

    def canonical(self, mean, covariance=None):
        rho, phi = float(mean[0]), wrap(float(mean[1]))
        cov = None if covariance is None else np.asarray(covariance, dtype=float)
        if rho < 0:
            rho, phi, cov = mm.flip_line(rho, phi, cov)
        return np.array([rho, phi]), cov

    def difference(self, a, b) -> np.ndarray:
        """a - b, with a written the way b is (the same line, either way round, is 0 apart).
        a (..., 2) and b (..., 2) broadcast: many lines at once."""
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        rho, phi = a[..., 0], a[..., 1]
        flip = np.abs(wrap(phi - b[..., 1])) > math.pi / 2
        f_rho, f_phi, _ = mm.flip_line(rho, phi)
        rho, phi = np.where(flip, f_rho, rho), np.where(flip, f_phi, phi)
        return np.stack([rho - b[..., 0], wrap(phi - b[..., 1])], axis=-1)

    def aligned(self, a, cov, b):
        """Line a (2,) and its covariance (2, 2), written the way line b is."""
        if abs(wrap(float(a[1]) - float(b[1]))) > math.pi / 2:
            rho, phi, cov = mm.flip_line(float(a[0]), float(a[1]), cov)
            return np.array([rho, phi]), cov
        return np.asarray(a, dtype=float), cov

    def anchor(self, mean) -> np.ndarray:
        rho, phi = float(mean[0]), float(mean[1])
        return np.array([rho * math.cos(phi), rho * math.sin(phi)])


_WALL, _POINT, _CYLINDER = WallModel(), PointModel(), CylinderModel()
_MODELS = {"plane": _WALL, "corner": _POINT, "edge": _POINT, "point": _POINT, "cylinder": _CYLINDER}


def model(landmark_type: str) -> LandmarkModel:
    """The model of a landmark type (one of ``LANDMARK_TYPES``)."""
    try:
        return _MODELS[landmark_type]
    except KeyError:
        raise ValueError(f"unknown landmark type {landmark_type!r} (expected one of {', '.join(LANDMARK_TYPES)})") from None


def compatible(detection_type: str) -> tuple[str, ...]:
    """The landmark types a detection of ``detection_type`` may be associated with."""
    return _COMPATIBLE[detection_type]


def is_wall(landmark_type: str) -> bool:
    """Whether landmarks of this type are lines (walls) rather than points."""
    return model(landmark_type) is _WALL


def angle_index(landmark_type: str) -> int | None:
    """The index of the state's angle for this type (wrapped after updates), or None."""
    return model(landmark_type).angle
