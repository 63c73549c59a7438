"""Feature mapping with EKF landmarks (filterpy 2.0's ExtendedKalmanFilter).

The mapper takes a stream of (odometry increment or pose, detections) from any source and
keeps a map of landmarks with covariances:

- ``mode="slam"`` (the default): the robot's pose and every landmark in one filter; odometry
  increments move the pose, detections correct pose and map together;
- ``mode="known"``: poses come from an external localisation; each landmark has its own
  small filter.

Landmarks are walls (rho, phi), points (corners, edges, or the generic ``"point"`` of
non-IR sources) and cylinders (centre, of a known radius); models in
:mod:`irmap.measurement`. A detection is associated with the landmark of a compatible type
(the same, or one of the known confusions) nearest in Mahalanobis distance inside the
chi-square gate; one outside every landmark's wider "new" gate starts a landmark, and one
in between is left unused rather than risk a duplicate. A landmark is confirmed after
``confirm_after`` sightings. Every update keeps its normalised innovation squared (NIS).

Any source will do: here a range-bearing sensor that sees a generic point from a robot
driving 10 cm at a time (SLAM mode; odometry with its covariance, detections with theirs):

>>> import numpy as np
>>> from irmap.measurement import point_h
>>> m = Mapper("slam", pose=(0.0, 0.0, 0.0), pose_covariance=np.zeros((3, 3)))
>>> r = np.diag([0.005 ** 2, 0.01 ** 2])
>>> for k in range(4):
...     if k:
...         m.move((0.1, 0.0, 0.0), np.diag([1e-6, 1e-6, 1e-6]))
...     z = point_h(m.pose, (1.0, 0.5))           # the true pose here: odometry without error
...     _ = m.update([Observation("point", z[0], z[1], r)])
>>> [(lm.type, np.round(lm.mean, 3).tolist(), lm.sightings) for lm in m.estimates()]
[('point', [1.0, 0.5], 4)]

filterpy facts this module relies on (checked against filterpy 2.0.0): its ``predict`` is linear, so the
motion model is applied here and the filter's x and P set; the state grows by resizing x, P
and the private identity ``_I``; z and h(x) are column vectors; the azimuth residual is
wrapped by the ``residual`` hook, and angles in the state are wrapped after each update.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from scipy.stats import chi2

from . import measurement as mm
from irmap_robot.angles import wrap
from irmap_robot.rig import compose

__all__ = ["Observation", "LandmarkEstimate", "Mapper", "LANDMARK_TYPES", "compose", "compose_jacobians"]

LANDMARK_TYPES = ("plane", "corner", "edge", "cylinder", "point")
# which landmark types a detection of a type may be associated with (the known confusions)
_COMPATIBLE = {"plane": ("plane",), "corner": ("corner",), "edge": ("edge", "cylinder"),
               "cylinder": ("cylinder", "edge"), "point": ("point",)}


@dataclass(frozen=True)
class Observation:
    """One detection, in the turntable's frame.

    type : one of ``LANDMARK_TYPES``; range_m, azimuth_rad : from the table's axis, the
    azimuth counter-clockwise from the robot's heading; covariance : (2, 2) of (range_m,
    azimuth_rad)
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
    (None for generic points)."""

    id: int
    type: str
    mean: np.ndarray
    covariance: np.ndarray
    sightings: int
    confirmed: bool
    extent_m: tuple[float, float] | None = None
    radius_m: float = 0.0
    type_posterior: np.ndarray | None = None


class _Feet:
    """A wall's feet: where along its line each sighting fell, appended in amortised O(1) and
    read as one array, so that a wall seen thousands of times costs the map no more a step."""

    def __init__(self):
        self._buf = np.empty(16)
        self._n = 0

    def append(self, along_m: float) -> None:
        if self._n == self._buf.size:
            self._buf = np.concatenate([self._buf, np.empty(self._buf.size)])
        self._buf[self._n] = along_m
        self._n += 1

    def __len__(self) -> int:
        return self._n

    @property
    def values(self) -> np.ndarray:
        return self._buf[:self._n]


@dataclass
class _Landmark:
    id: int
    type: str
    slot: int                      # SLAM: index of the first state row; known mode: -1
    sightings: int = 1
    ekf: ExtendedKalmanFilter | None = None
    extent: _Feet = field(default_factory=_Feet)
    radius_m: float = 0.0
    log_posterior: np.ndarray | None = None


def compose_jacobians(pose, u) -> tuple[np.ndarray, np.ndarray]:
    """d compose / d pose (3, 3) and d compose / d u (3, 3)."""
    th = pose[2]
    c, s = math.cos(th), math.sin(th)
    fx = np.array([[1.0, 0.0, -u[0] * s - u[1] * c], [0.0, 1.0, u[0] * c - u[1] * s], [0.0, 0.0, 1.0]])
    fu = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return fx, fu


def _sparse_update(f: ExtendedKalmanFilter, z, h, hx, r, idx) -> None:
    """filterpy's EKF update (Joseph form) for an H whose only non-zero columns are ``idx``,
    in O(n^2): with PHt = P H^T, S = H P H^T + R, K = PHt S^-1,

        (I - KH) P (I - KH)^T + K R K^T = P - K PHt^T - PHt K^T + K S K^T,

    kept symmetric. Sets x, P and filterpy's y, S, SI, K, z as its own update does."""
    hs = h[:, idx]                                        # (2, 5)
    pht = f.P[:, idx] @ hs.T                              # (n, 2)
    S = hs @ pht[idx] + r
    SI = np.linalg.inv(S)
    K = pht @ SI
    y = _residual(z, hx)
    f.x = f.x + K @ y
    P = f.P - K @ pht.T - pht @ K.T + K @ S @ K.T
    f.P = 0.5 * (P + P.T)
    f.y, f.S, f.SI, f.K, f.z = y, S, SI, K, z.copy()


def _residual(a, b):
    d = a - b
    d[1, 0] = wrap(d[1, 0])
    return d


class Mapper:
    """EKF feature mapper.

    Parameters
    ----------
    mode : "slam" or "known"
    pose : (3,) initial pose (x_m, y_m, theta_rad); pose_covariance : (3, 3)
    offset_m : the turntable's axis in the robot frame (forward, left)
    cylinder_radius_m : radius of cylinder landmarks
    gate_probability : chi-square probability of the association gate (2 dof)
    new_probability : a detection starts a landmark only outside this wider gate
    confirm_after : sightings that confirm a landmark
    """

    def __init__(self, mode: str = "slam", pose=(0.0, 0.0, 0.0), pose_covariance=None,
                 offset_m=(0.0, 0.0), cylinder_radius_m: float = 0.048, gate_probability: float = 0.99,
                 new_probability: float = 0.9999, confirm_after: int = 3):
        if mode not in ("slam", "known"):
            raise ValueError(f"mode must be slam or known, got {mode!r}")
        self.mode = mode
        self.offset_m = tuple(float(v) for v in offset_m)
        self.radius_m = float(cylinder_radius_m)
        self.gate = float(chi2.ppf(gate_probability, 2))
        self.new_gate = float(chi2.ppf(new_probability, 2))
        self.confirm_after = int(confirm_after)
        # filterpy's update forms I - KH as a dense n x n matrix, O(n^3); beyond this many
        # states the same Joseph-form update is applied factored, O(n^2) (_sparse_update)
        self.dense_update_max_states = 203
        self.landmarks: list[_Landmark] = []
        self.nis: list[float] = []
        self.unused = 0
        p0 = np.zeros((3, 3)) if pose_covariance is None else np.asarray(pose_covariance, dtype=float)
        self._pose = np.asarray(pose, dtype=float).copy()
        self._pose_cov = p0.copy()
        if mode == "slam":
            self.ekf = ExtendedKalmanFilter(dim_x=3, dim_z=2)
            self.ekf.x = self._pose.reshape(3, 1).copy()
            self.ekf.P = p0.copy()

    # -- the pose -----------------------------------------------------------------------------
    @property
    def pose(self) -> np.ndarray:
        return self.ekf.x[:3, 0].copy() if self.mode == "slam" else self._pose.copy()

    @property
    def pose_covariance(self) -> np.ndarray:
        return self.ekf.P[:3, :3].copy() if self.mode == "slam" else self._pose_cov.copy()

    def move(self, u, u_covariance) -> None:
        """SLAM: an odometry increment u = (dx, dy, dtheta) in the robot frame with its (3, 3)
        covariance; the landmarks stay, their correlations with the pose are carried."""
        if self.mode != "slam":
            raise ValueError("move() is for SLAM mode; in known mode give poses with set_pose()")
        f = self.ekf
        pose = f.x[:3, 0]
        fx, fu = compose_jacobians(pose, u)
        f.x[:3, 0] = compose(pose, u)
        n = f.x.shape[0]
        big_f = np.eye(n)
        big_f[:3, :3] = fx
        q = np.zeros((n, n))
        q[:3, :3] = fu @ np.asarray(u_covariance, dtype=float) @ fu.T
        f.P = big_f @ f.P @ big_f.T + q

    def set_pose(self, pose, covariance=None) -> None:
        """Known mode: the pose from an external localisation."""
        if self.mode != "known":
            raise ValueError("set_pose() is for known-poses mode")
        self._pose = np.asarray(pose, dtype=float).copy()
        self._pose_cov = np.zeros((3, 3)) if covariance is None else np.asarray(covariance, dtype=float)

    # -- measurement models per landmark type ------------------------------------------------
    def _h(self, lm, pose, mean):
        o = self.offset_m
        if lm.type == "plane":
            return mm.wall_h(pose, mean, o)
        if lm.type == "cylinder":
            return mm.cylinder_h(pose, mean, lm.radius_m, o)
        return mm.point_h(pose, mean, o)

    def _jac(self, lm, pose, mean):
        o = self.offset_m
        if lm.type == "plane":
            return mm.wall_jacobians(pose, mean, o)
        if lm.type == "cylinder":
            return mm.cylinder_jacobians(pose, mean, lm.radius_m, o)
        return mm.point_jacobians(pose, mean, o)

    def _inverse(self, kind, radius_m, pose, z):
        o = self.offset_m
        if kind == "plane":
            return mm.wall_inverse(pose, z, o)
        if kind == "cylinder":
            return mm.cylinder_inverse(pose, z, radius_m, o)
        return mm.point_inverse(pose, z, o)

    # -- updates ------------------------------------------------------------------------------
    def update(self, observations: list[Observation]) -> list[int | None]:
        """Fuse one scan's detections; returns the landmark id each was given (None: unused)."""
        out = []
        for obs in observations:
            if obs.type == "undecided":        # a classifier that could not tell: nothing to map
                out.append(None)
                self.unused += 1
                continue
            if obs.type not in LANDMARK_TYPES:
                raise ValueError(f"unknown landmark type {obs.type!r}")
            if not (math.isfinite(obs.range_m) and math.isfinite(obs.azimuth_rad)):
                out.append(None)
                self.unused += 1
                continue
            out.append(self._one(obs))
        return out

    def _mean_cov(self, lm: _Landmark) -> tuple[np.ndarray, np.ndarray]:
        if self.mode == "slam":
            s = lm.slot
            return self.ekf.x[s:s + 2, 0].copy(), self.ekf.P[s:s + 2, s:s + 2].copy()
        return lm.ekf.x[:, 0].copy(), lm.ekf.P.copy()

    def _point_distances(self, lms: list[_Landmark], z: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Squared Mahalanobis distances (k,) of z to point-like landmarks (corners, edges,
        cylinders, points), all at once: the models of :mod:`irmap.measurement`, batched."""
        pose = self.pose
        s, st = mm.sensor_position(pose, self.offset_m)
        radius = np.array([lm.radius_m if lm.type == "cylinder" else 0.0 for lm in lms])
        mean = self._means(lms)
        d = mean - s
        q = np.einsum("ki,ki->k", d, d)
        rr = np.sqrt(q)
        hp = np.stack([np.stack([d[:, 0] / rr, d[:, 1] / rr], axis=1),
                       np.stack([-d[:, 1] / q, d[:, 0] / q], axis=1)], axis=1)          # (k, 2, 2)
        hx = np.empty((len(lms), 2, 3))
        hx[:, :, :2] = -hp
        hx[:, 0, 2] = -(d @ st) / rr
        hx[:, 1, 2] = (d[:, 1] * st[0] - d[:, 0] * st[1]) / q - 1.0
        nu = np.stack([z[0] - (rr - radius), wrap(z[1] - (np.arctan2(d[:, 1], d[:, 0]) - pose[2]))], axis=1)
        return self._distances(lms, hx, hp, nu, r)

    def _wall_distances(self, lms: list[_Landmark], z: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Squared Mahalanobis distances (k,) of z to walls, all at once: the model of
        :func:`irmap.measurement.wall_h`, batched."""
        pose = self.pose
        s, st = mm.sensor_position(pose, self.offset_m)
        mean = self._means(lms)
        c, sn = np.cos(mean[:, 1]), np.sin(mean[:, 1])
        ahead = mean[:, 0] - (s[0] * c + s[1] * sn)
        sign = np.where(ahead >= 0, 1.0, -1.0)
        k = len(lms)
        hx = np.zeros((k, 2, 3))
        hx[:, 0, 0], hx[:, 0, 1], hx[:, 0, 2] = -sign * c, -sign * sn, -sign * (st[0] * c + st[1] * sn)
        hx[:, 1, 2] = -1.0
        hl = np.zeros((k, 2, 2))
        hl[:, 0, 0], hl[:, 0, 1], hl[:, 1, 1] = sign, sign * (s[0] * sn - s[1] * c), 1.0
        normal = np.where(ahead >= 0, mean[:, 1], mean[:, 1] + math.pi) - pose[2]
        nu = np.stack([z[0] - np.abs(ahead), wrap(z[1] - normal)], axis=1)
        return self._distances(lms, hx, hl, nu, r)

    def _means(self, lms: list[_Landmark]) -> np.ndarray:
        """The landmarks' means (k, 2)."""
        if self.mode == "slam":
            slots = np.array([lm.slot for lm in lms])
            return self.ekf.x[np.stack([slots, slots + 1], axis=1), 0]
        return np.stack([lm.ekf.x[:, 0] for lm in lms])

    def _distances(self, lms: list[_Landmark], hx: np.ndarray, hl: np.ndarray, nu: np.ndarray,
                   r: np.ndarray) -> np.ndarray:
        """nu^T S^-1 nu (k,) for innovations ``nu (k, 2)`` with the Jacobians ``hx (k, 2, 3)``
        (pose) and ``hl (k, 2, 2)`` (landmark), S = H P H^T + r with the pose's and each
        landmark's covariances and (SLAM) their correlations."""
        if self.mode == "slam":
            slots = np.array([lm.slot for lm in lms])
            P = self.ekf.P
            two = np.arange(2)
            pll = P[slots[:, None, None] + two[None, :, None], slots[:, None, None] + two[None, None, :]]
            ppl = P[np.arange(3)[None, :, None], slots[:, None, None] + two[None, None, :]]   # (k, 3, 2)
            cross = hx @ ppl @ hl.transpose(0, 2, 1)
            S = hx @ P[:3, :3] @ hx.transpose(0, 2, 1) + cross + cross.transpose(0, 2, 1) \
                + hl @ pll @ hl.transpose(0, 2, 1)
        else:
            pll = np.stack([lm.ekf.P for lm in lms])
            S = hl @ pll @ hl.transpose(0, 2, 1) + hx @ self._pose_cov @ hx.transpose(0, 2, 1)
        S = S + r
        return np.einsum("ki,ki->k", nu, np.linalg.solve(S, nu[:, :, None])[:, :, 0])

    def _one(self, obs: Observation) -> int | None:
        z = np.array([obs.range_m, obs.azimuth_rad])
        r = np.asarray(obs.covariance, dtype=float)
        best, best_d2 = None, math.inf
        cands = [lm for lm in self.landmarks if lm.type in _COMPATIBLE[obs.type]]
        points = [lm for lm in cands if lm.type != "plane"]
        walls = [lm for lm in cands if lm.type == "plane"]
        for group, distances in ((points, self._point_distances), (walls, self._wall_distances)):
            if group:
                d2 = distances(group, z, r)
                k = int(np.argmin(d2))
                if d2[k] < best_d2:
                    best, best_d2 = group[k], float(d2[k])
        if best is not None and best_d2 <= self.gate:
            self._correct(best, z, r)
            self.nis.append(best_d2)
            best.sightings += 1
            if best.log_posterior is not None and obs.posterior is not None:
                best.log_posterior += np.log(np.clip(np.asarray(obs.posterior, float), 1e-12, 1.0))
            return best.id
        if best is not None and best_d2 <= self.new_gate:
            self.unused += 1           # too close to a landmark to be new, too far to be it
            return None
        radius = self.radius_m if obs.radius_m is None else float(obs.radius_m)
        lm_id = self._add(obs.type, radius, z, r)
        if obs.posterior is not None:
            self.landmarks[lm_id].log_posterior = np.log(np.clip(np.asarray(obs.posterior, float), 1e-12, 1.0))
        return lm_id

    def _correct(self, lm: _Landmark, z: np.ndarray, r: np.ndarray) -> None:
        kind = lm.type
        if self.mode == "slam":
            f = self.ekf
            n = f.x.shape[0]
            s = lm.slot

            def jac(x):
                hx, hl = self._jac(lm, x[:3, 0], x[s:s + 2, 0])
                h = np.zeros((2, n))
                h[:, :3], h[:, s:s + 2] = hx, hl
                return h

            def hfun(x):
                return self._h(lm, x[:3, 0], x[s:s + 2, 0]).reshape(2, 1)

            if n <= self.dense_update_max_states:
                f.update(z.reshape(2, 1), jac, hfun, R=r, residual=_residual)
            else:
                _sparse_update(f, z.reshape(2, 1), jac(f.x), hfun(f.x), r, np.r_[0:3, s:s + 2])
            f.x[2, 0] = wrap(f.x[2, 0])
            if kind == "plane":
                f.x[s + 1, 0] = wrap(f.x[s + 1, 0])
        else:
            pose, pcov = self._pose, self._pose_cov
            f = lm.ekf

            def jac(x):
                return self._jac(lm, pose, x[:, 0])[1]

            def hfun(x):
                return self._h(lm, pose, x[:, 0]).reshape(2, 1)

            hx = self._jac(lm, pose, f.x[:, 0])[0]
            f.update(z.reshape(2, 1), jac, hfun, R=r + hx @ pcov @ hx.T, residual=_residual)
            if kind == "plane":
                f.x[1, 0] = wrap(f.x[1, 0])
        if kind == "plane":
            lm.extent.append(self._along(lm, z))

    def _along(self, lm: _Landmark, z) -> float:
        """Where along a wall's line a detection's foot point lies."""
        pose = self.pose
        s, _ = mm.sensor_position(pose, self.offset_m)
        a = pose[2] + z[1]
        foot = s + z[0] * np.array([math.cos(a), math.sin(a)])
        mean, _ = self._mean_cov(lm)
        return float(-foot[0] * math.sin(mean[1]) + foot[1] * math.cos(mean[1]))

    def _add(self, kind: str, radius_m: float, z: np.ndarray, r: np.ndarray) -> int:
        pose = self.pose
        mean, gx, gz = self._inverse(kind, radius_m, pose, z)
        lm_id = len(self.landmarks)
        if self.mode == "slam":
            f = self.ekf
            n = f.x.shape[0]
            p = f.P
            pxx = p[:3, :3]
            cov = gx @ pxx @ gx.T + gz @ r @ gz.T
            cross = gx @ p[:3, :]                          # (2, n): with pose and every landmark
            big = np.zeros((n + 2, n + 2))
            big[:n, :n] = p
            big[n:, :n] = cross
            big[:n, n:] = cross.T
            big[n:, n:] = cov
            f.x = np.vstack([f.x, mean.reshape(2, 1)])
            f.P = big
            f._I = np.eye(n + 2)
            f.F = np.eye(n + 2)
            f.Q = np.zeros((n + 2, n + 2))
            f.dim_x = n + 2
            lm = _Landmark(lm_id, kind, n, radius_m=radius_m if kind == "cylinder" else 0.0)
        else:
            f = ExtendedKalmanFilter(dim_x=2, dim_z=2)
            f.x = mean.reshape(2, 1)
            f.P = gx @ self._pose_cov @ gx.T + gz @ r @ gz.T
            lm = _Landmark(lm_id, kind, -1, ekf=f, radius_m=radius_m if kind == "cylinder" else 0.0)
        self.landmarks.append(lm)
        if kind == "plane":
            lm.extent.append(self._along(lm, z))
        return lm_id

    # -- the map ------------------------------------------------------------------------------
    def estimates(self, confirmed_only: bool = True) -> list[LandmarkEstimate]:
        """The map. A landmark is confirmed after ``confirm_after`` sightings, except
        - an edge that lies on a confirmed wall's line with the wall seen on both sides of it:
          the wall goes on there, so what looked like its end was a change of surface (a steel
          panel turns dark at an oblique view), not a convex edge;
        - a point within the new-landmark gate of a compatible point seen more often: one
          landmark made twice by detections that straddled the gate (no duplicates);
        - a wall whose line is within the new-landmark gate of one seen more often, for the same
          reason (the other keeps both extents). The filter keeps both landmarks."""
        out = []
        for lm in self.landmarks:
            mean, cov = self._mean_cov(lm)
            feet = lm.extent.values
            extent = (float(feet.min()), float(feet.max())) if feet.size else None
            post = None
            if lm.log_posterior is not None:
                q = np.exp(lm.log_posterior - lm.log_posterior.max())
                post = q / q.sum()
            out.append(LandmarkEstimate(lm.id, lm.type, mean, cov, lm.sightings, lm.sightings >= self.confirm_after,
                                        extent, lm.radius_m, post))
        # walls first: an edge inside a merged wall's feet is inside the wall
        feet = self._one_line_once(out, {lm.id: lm.extent.values for lm in self.landmarks if lm.type == "plane"})
        walls = [(w, feet[w.id]) for w in out if w.type == "plane" and w.confirmed and len(feet[w.id])]
        for lm in out:
            if lm.type == "edge" and lm.confirmed and any(_inside_wall(lm.mean, w, seen) for w, seen in walls):
                lm.confirmed = False
        # two confirmed points of a type that the new-landmark gate cannot tell apart are one
        # landmark seen twice: the map keeps the one seen more often
        points = sorted((lm for lm in out if lm.confirmed and lm.type != "plane"), key=lambda lm: -lm.sightings)
        if len(points) > 1:
            xy = np.array([lm.mean for lm in points])
            near = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1)) < _SAME_POINT_M
        for i, a in enumerate(points):
            for j in np.nonzero(near[i, :i])[0] if i else ():
                b = points[j]
                if b.confirmed and b.type in _COMPATIBLE[a.type]:
                    d = a.mean - b.mean
                    if float(d @ np.linalg.solve(a.covariance + b.covariance, d)) <= self.new_gate:
                        a.confirmed = False
                        break
        return [lm for lm in out if lm.confirmed] if confirmed_only else out

    def _one_line_once(self, out: list[LandmarkEstimate], feet: dict) -> dict:
        """Two confirmed walls of ``out`` whose lines the new-landmark gate cannot tell apart are
        one line seen twice (its sightings straddled the gate): the map keeps the one seen more
        often, with the extent of both. ``feet``: wall id -> positions along its line of its
        sightings (as ``extent_m`` measures them); returns the same with each kept wall's holding
        the feet of the walls merged into it."""
        feet = dict(feet)
        walls = sorted((lm for lm in out if lm.confirmed and lm.type == "plane"), key=lambda lm: -lm.sightings)
        for i, b in enumerate(walls):
            for a in walls[:i]:
                if not a.confirmed:
                    continue
                rho, phi, cov, along = b.mean[0], b.mean[1], b.covariance, feet[b.id]
                if abs(wrap(phi - a.mean[1])) > math.pi / 2:           # the same line, written the other way:
                    rho, phi = -rho, phi + math.pi                    # (-rho, phi + pi), whose rho-phi
                    cov = cov * np.array([[1.0, -1.0], [-1.0, 1.0]])   # covariance changes sign, and so
                    along = -along                                    # does the position along it
                d = np.array([rho - a.mean[0], wrap(phi - a.mean[1])])
                if abs(d[0]) > _SAME_LINE_M or abs(d[1]) > _SAME_LINE_RAD:
                    continue
                if float(d @ np.linalg.solve(a.covariance + cov, d)) <= self.new_gate:
                    b.confirmed = False
                    feet[a.id] = np.concatenate([feet[a.id], along])
                    if feet[a.id].size:
                        a.extent_m = (float(feet[a.id].min()), float(feet[a.id].max()))
                    break
        return feet


_SAME_POINT_M = 0.25      # farther apart than this, two points are never one landmark seen twice
_SAME_LINE_M, _SAME_LINE_RAD = 0.05, math.radians(5.0)     # nor two walls' lines


def _inside_wall(p, wall: LandmarkEstimate, seen, line_m: float = 0.02, gap_m: float = 0.05,
                 reach_m: float = 0.3) -> bool:
    """Whether point p (2,) lies on the wall's line with feet of the wall's detections
    ``seen`` (positions along the line, an array) on both sides of it, more than ``gap_m`` and less
    than ``reach_m`` away: the wall goes on through p."""
    rho, phi = wall.mean
    c, s = math.cos(phi), math.sin(phi)
    if abs(p[0] * c + p[1] * s - rho) >= line_m:
        return False
    a = -p[0] * s + p[1] * c
    d = seen - a
    return bool(np.any((d > gap_m) & (d < reach_m)) and np.any((d < -gap_m) & (d > -reach_m)))
