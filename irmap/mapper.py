"""Feature mapping with EKF landmarks, from any range-bearing source.

The mapper takes a stream of (move or pose, one scan's detections) and keeps a map of
landmarks with covariances. Its parts, each in its own module:

- the landmark models (:mod:`irmap.landmarks`): walls (rho, phi), points (corners, edges,
  the generic ``"point"``) and cylinders (centre, of a known radius);
- association (:mod:`irmap.association`): each scan's detections are gated (chi-square
  gates, as values or probabilities) and assigned jointly, so that no two detections of one
  scan share a landmark; a detection outside every compatible landmark's wider "new" gate
  starts one, and one in between is left unused rather than risk a duplicate;
- the filter back ends (:mod:`irmap.filters`): ``mode="slam"``, one joint EKF holding a pose
  block per robot and the confirmed landmarks; ``mode="known"``, poses given from outside
  (an external localisation) and a small filter per landmark;
- map cleaning (:mod:`irmap.cleaning`), a pure function from the landmarks to the map.

A landmark is *tentative* until its ``confirm_after``-th sighting. Tentative landmarks have
filters of their own (the pose taken as given, its covariance added to the sighting's) and
are kept out of SLAM's joint state: a phantom seen once costs the joint filter nothing and
never moves the pose. What their sightings need is kept instead: each sighting's z and R, and
a clone of the pose it was made from (a 3-row block of the joint state, shared by every
sighting of that scan and dropped when none needs it). On confirmation a landmark joins the
joint state from its first sighting and its clone, and its other sightings are fused against
theirs: the joint filter ends as if the landmark had been in it from the start, without
having carried it. A tentative landmark seen once and not again within ``prune_after`` scans
is dropped (one sighting is what an outlier or a phantom makes); one seen twice or more is
kept until it is confirmed, however much later: a feature seen twice at a session's start and
once more at its end closes the loop.

Any source will do: here a range-bearing sensor that sees a generic point from a robot
driving 10 cm at a time (SLAM; odometry with its covariance, detections with theirs):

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
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from irmap_robot.geometry import compose, compose_jacobians, velocity_increment, wrap

from .association import assign, gate_value
from .cleaning import Cleaning, clean
from .filters import JointFilter, LandmarkFilters
from .landmarks import LANDMARK_TYPES, LandmarkEstimate, LandmarkModel, Observation, compatible, model
from .motion import MotionNoise

__all__ = ["Observation", "LandmarkEstimate", "Mapper", "LANDMARK_TYPES", "compose", "compose_jacobians"]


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
    model: LandmarkModel
    first_scan: int
    radius_m: float = 0.0
    sightings: int = 1
    joint: int | None = None       # SLAM, confirmed: the first row of its block in the joint state
    loose: int | None = None       # otherwise: its slot in the independent filters
    extent: _Feet = field(default_factory=_Feet)
    log_posterior: np.ndarray | None = None
    sights: list = field(default_factory=list)    # SLAM, tentative: (clone key, z (2,), r (2, 2))


@dataclass
class _Robot:
    pose: np.ndarray               # known mode: the pose given; SLAM: unused (the state holds it)
    covariance: np.ndarray
    row: int = -1                  # SLAM: the first row of its pose block


class Mapper:
    """EKF feature mapper (see the module's docstring).

    Parameters
    ----------
    mode : "slam" or "known"
    pose : (3,) robot 0's initial pose (x_m, y_m, theta_rad); pose_covariance : (3, 3)
    offset_m : the turntable's axis in the robot frame (forward, left), the same for every robot
    cylinder_radius_m : radius of cylinder landmarks (a detection may give its own)
    gate_probability, gate_chi2 : the association gate, as a probability or a chi-square value
        (2 dof; the value wins when both are given)
    new_probability, new_chi2 : a detection starts a landmark only outside this wider gate
    confirm_after : sightings that confirm a landmark
    prune_after : scans after its only sighting by which a tentative landmark must be seen
        again, else it is dropped (None: never)
    cleaning : the distances of map cleaning (:class:`irmap.cleaning.Cleaning`)
    motion_noise : the error model of moves given without a covariance (:class:`irmap.motion.MotionNoise`)
    """

    def __init__(self, mode: str = "slam", pose=(0.0, 0.0, 0.0), pose_covariance=None,
                 offset_m=(0.0, 0.0), cylinder_radius_m: float = 0.048, gate_probability: float = 0.99,
                 new_probability: float = 0.9999, confirm_after: int = 3, gate_chi2: float | None = None,
                 new_chi2: float | None = None, prune_after: int | None = 10,
                 cleaning: Cleaning = Cleaning(), motion_noise: MotionNoise | None = None,
                 dense_update_max_states: int = 63):
        if mode not in ("slam", "known"):
            raise ValueError(f"mode must be slam or known, got {mode!r}")
        self.mode = mode
        self.offset_m = tuple(float(v) for v in offset_m)
        self.radius_m = float(cylinder_radius_m)
        self.gate = gate_value(gate_probability, gate_chi2)
        self.new_gate = gate_value(new_probability, new_chi2)
        if self.new_gate < self.gate:
            raise ValueError(f"the new-landmark gate ({self.new_gate:.3g}) must be no narrower than "
                             f"the association gate ({self.gate:.3g})")
        self.confirm_after = int(confirm_after)
        if self.confirm_after < 1:
            raise ValueError(f"confirm_after must be at least 1, got {confirm_after!r}")
        if prune_after is not None and int(prune_after) < 1:
            raise ValueError(f"prune_after must be at least 1 (or None), got {prune_after!r}")
        self.prune_after = None if prune_after is None else int(prune_after)
        self.cleaning = cleaning
        self.motion_noise = motion_noise
        self.landmarks: list[_Landmark] = []       # the live ones, in the order they were made
        self.nis: list[float] = []
        self.unused = 0
        self.pruned = 0
        self.max_state_landmarks = 0
        self.max_state_size = 0
        self._clones: dict[tuple[int, int], int] = {}    # (scan, robot) -> first row of the pose clone
        self._clone_uses: dict[tuple[int, int], int] = {}
        self._next_id = 0
        self._scan = 0
        self._loose = LandmarkFilters()
        self._joint = JointFilter(dense_max=dense_update_max_states) if mode == "slam" else None
        self._robots: list[_Robot] = []
        self.add_robot(pose, pose_covariance)

    # -- robots and their poses ---------------------------------------------------------------
    def add_robot(self, pose, covariance=None) -> int:
        """Another robot mapping into the same map, starting at ``pose`` (3,) with
        ``covariance`` (3, 3) (zero if None), uncorrelated with what is mapped; returns its
        index for :meth:`move`, :meth:`set_pose` and :meth:`update`."""
        pose = np.asarray(pose, dtype=float).copy()
        cov = np.zeros((3, 3)) if covariance is None else np.asarray(covariance, dtype=float).copy()
        if pose.shape != (3,) or cov.shape != (3, 3):
            raise ValueError(f"a pose is (3,) and its covariance (3, 3), got {pose.shape} and {cov.shape}")
        robot = _Robot(pose, cov)
        if self._joint is not None:
            robot.row = self._joint.add_pose(pose, cov)
        self._robots.append(robot)
        return len(self._robots) - 1

    @property
    def robots(self) -> int:
        """How many robots map together."""
        return len(self._robots)

    def _robot(self, robot: int) -> _Robot:
        if not 0 <= robot < len(self._robots):
            raise ValueError(f"no robot {robot!r}: this mapper has {len(self._robots)} (add_robot() adds one)")
        return self._robots[robot]

    def pose_of(self, robot: int = 0) -> np.ndarray:
        r = self._robot(robot)
        return self._joint.block(r.row, 3)[0] if self._joint is not None else r.pose.copy()

    def pose_covariance_of(self, robot: int = 0) -> np.ndarray:
        r = self._robot(robot)
        return self._joint.block(r.row, 3)[1] if self._joint is not None else r.covariance.copy()

    @property
    def pose(self) -> np.ndarray:
        """Robot 0's pose (3,)."""
        return self.pose_of(0)

    @property
    def pose_covariance(self) -> np.ndarray:
        """Robot 0's pose covariance (3, 3)."""
        return self.pose_covariance_of(0)

    @property
    def state_size(self) -> int:
        """Rows of SLAM's joint state (poses and confirmed landmarks); 0 with known poses."""
        return 0 if self._joint is None else self._joint.n

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """SLAM: the joint state's mean (n,) and covariance (n, n), copies; robots' pose blocks,
        confirmed landmarks and pose clones in the order they joined."""
        if self._joint is None:
            raise ValueError("joint_state() is for SLAM mode")
        return self._joint.x.copy(), self._joint.P.copy()

    def move(self, u, covariance=None, robot: int = 0, dt_s: float = 0.0) -> None:
        """SLAM: move a robot by u = (dx, dy, dtheta) in its frame, with the (3, 3) covariance
        of its error (the ``motion_noise`` model's for a move taking ``dt_s`` if None); the
        landmarks stay, their correlations with the pose are carried."""
        if self._joint is None:
            raise ValueError("move() is for SLAM mode; in known mode give poses with set_pose()")
        u = np.asarray(u, dtype=float)
        if covariance is None:
            if self.motion_noise is None:
                raise ValueError("move() without a covariance needs the mapper's motion_noise")
            covariance = self.motion_noise.covariance(u, dt_s)
        self._joint.move(self._robot(robot).row, u, covariance)

    def drive(self, v_m_s: float, omega_rad_s: float, dt_s: float, covariance=None, robot: int = 0) -> None:
        """SLAM: a drive at forward speed v and turn rate omega for dt (an arc), with the
        covariance (3, 3) of the move's error, or the ``motion_noise`` model's."""
        self.move(velocity_increment(v_m_s, omega_rad_s, dt_s), covariance, robot, dt_s)

    def set_pose(self, pose, covariance=None, robot: int = 0) -> None:
        """Known mode: a robot's pose from an external localisation."""
        if self._joint is not None:
            raise ValueError("set_pose() is for known-poses mode")
        r = self._robot(robot)
        r.pose = np.asarray(pose, dtype=float).copy()
        r.covariance = np.zeros((3, 3)) if covariance is None else np.asarray(covariance, dtype=float).copy()

    # -- one scan -----------------------------------------------------------------------------
    def update(self, observations: list[Observation], robot: int = 0) -> list[int | None]:
        """Fuse one scan's detections, seen by ``robot``; returns the landmark id each was
        given (None: unused)."""
        self._robot(robot)
        out: list[int | None] = [None] * len(observations)
        good = []
        for i, obs in enumerate(observations):
            if obs.type == "undecided":        # a classifier that could not tell: nothing to map
                self.unused += 1
                continue
            if obs.type not in LANDMARK_TYPES:
                raise ValueError(f"unknown landmark type {obs.type!r}")
            if not (math.isfinite(obs.range_m) and math.isfinite(obs.azimuth_rad)):
                self.unused += 1
                continue
            good.append(i)
        if good:
            obs = [observations[i] for i in good]
            for i, lm_id in zip(good, self._fuse(obs, robot)):
                out[i] = lm_id
        self._scan += 1
        self._prune()
        return out

    def _fuse(self, obs: list[Observation], robot: int) -> list[int | None]:
        z = np.array([[o.range_m, o.azimuth_rad] for o in obs])
        r = np.array([np.asarray(o.covariance, dtype=float) for o in obs])
        lms = self.landmarks
        pred = self._predicted(lms, robot) if lms else None
        d2 = self._distances(z, r, obs, pred) if lms else np.zeros((len(obs), 0))
        cols, kinds = assign(d2, self.gate, self.new_gate)
        ids: list[int | None] = [None] * len(obs)
        loose = []
        for i, (c, kind) in enumerate(zip(cols, kinds)):
            if kind != "matched":
                continue
            lm = lms[c]
            self.nis.append(float(d2[i, c]))
            lm.sightings += 1
            if obs[i].posterior is not None and lm.log_posterior is not None:
                lm.log_posterior += np.log(np.clip(np.asarray(obs[i].posterior, float), 1e-12, 1.0))
            ids[i] = lm.id
            if lm.joint is not None:
                self._joint.update(self._robot(robot).row, lm.joint, z[i], self._predictor(lm), lm.model.angle, r[i])
                self._foot(lm, z[i], robot)
            elif self._joint is not None and lm.sightings >= self.confirm_after:
                self._promote(lm, z[i], r[i], robot)
                self._foot(lm, z[i], robot)
            else:
                loose.append(i)
        if loose:
            # with known poses nothing has moved since the prediction: it is used again
            again = pred if self._joint is None else None
            self._loose_update([lms[cols[i]] for i in loose], z[loose], r[loose], robot,
                               None if again is None else [cols[i] for i in loose], again)
            for i in loose:
                self._sighted(lms[cols[i]], z[i], r[i], robot)
                self._foot(lms[cols[i]], z[i], robot)
        for i, kind in enumerate(kinds):
            if kind == "new":
                ids[i] = self._add(obs[i], z[i], r[i], robot)
            elif kind == "unused":
                self.unused += 1
        return ids

    def _predictor(self, lm: _Landmark):
        o, rad, m = self.offset_m, lm.radius_m, lm.model

        def predict(pose, mean):
            hx, hl = m.jacobians(pose, mean, o, rad)
            return m.predict(pose, mean, o, rad), hx, hl

        return predict

    def _block(self, lm: _Landmark) -> tuple[np.ndarray, np.ndarray]:
        return self._joint.block(lm.joint) if lm.joint is not None else self._loose.block(lm.loose)

    def _predicted(self, lms: list[_Landmark], robot: int):
        """For landmarks ``lms``: predicted sightings (k, 2) from the robot, H P H^T (k, 2, 2)
        (landmark, pose and, in SLAM's joint state, their correlations), dz/dmean (k, 2, 2) and
        dz/dpose (k, 2, 3)."""
        pose, pcov = self.pose_of(robot), self.pose_covariance_of(robot)
        k = len(lms)
        zhat, hpht, hls, hxs = np.empty((k, 2)), np.empty((k, 2, 2)), np.empty((k, 2, 2)), np.empty((k, 2, 3))
        groups: dict[int, list[int]] = {}
        for j, lm in enumerate(lms):
            groups.setdefault(id(lm.model), []).append(j)
        jx = self._joint.x if self._joint is not None else None
        for js in groups.values():
            m = lms[js[0]].model
            part = [lms[j] for j in js]
            joint = np.array([lm.joint is not None for lm in part])
            means = np.array([jx[lm.joint:lm.joint + 2] if lm.joint is not None else self._loose.mean[lm.loose]
                              for lm in part])
            zh, hx, hl = m.predict_batch(pose, means, self.offset_m, np.array([lm.radius_m for lm in part]))
            s = np.empty((len(js), 2, 2))
            if joint.any():
                slots = np.array([lm.joint for lm in part if lm.joint is not None])
                s[joint] = self._joint.innovation_covariances(self._robot(robot).row, slots, hx[joint], hl[joint])
            if not joint.all():
                cl = self._loose.cov[[lm.loose for lm in part if lm.joint is None]]
                hxl, hll = hx[~joint], hl[~joint]
                s[~joint] = hll @ cl @ hll.transpose(0, 2, 1) + hxl @ pcov @ hxl.transpose(0, 2, 1)
            zhat[js], hpht[js], hls[js], hxs[js] = zh, s, hl, hx
        return zhat, hpht, hls, hxs

    def _distances(self, z: np.ndarray, r: np.ndarray, obs: list[Observation], predicted) -> np.ndarray:
        """Squared Mahalanobis distances (n_obs, n_landmarks), inf for incompatible types;
        ``predicted``: :meth:`_predicted` of the landmarks."""
        lms = self.landmarks
        zhat, hpht = predicted[0], predicted[1]
        nu = z[:, None, :] - zhat[None, :, :]                              # (n, k, 2)
        nu[..., 1] = wrap(nu[..., 1])
        S = hpht[None, :, :, :] + r[:, None, :, :]                          # (n, k, 2, 2)
        a, b, c, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 0], S[..., 1, 1]
        d2 = (d * nu[..., 0] ** 2 - (b + c) * nu[..., 0] * nu[..., 1] + a * nu[..., 1] ** 2) / (a * d - b * c)
        types = [lm.type for lm in lms]
        for i, o in enumerate(obs):
            ok = compatible(o.type)
            d2[i, [t not in ok for t in types]] = np.inf
        return d2

    def _loose_update(self, lms: list[_Landmark], z: np.ndarray, r: np.ndarray, robot: int,
                      cols: list[int] | None = None, predicted=None) -> None:
        """Correct landmarks with filters of their own (distinct, one sighting each), the
        robot's pose taken as given: its covariance added to each sighting's. ``predicted``:
        :meth:`_predicted` of ``self.landmarks`` at this pose (``cols``: where ``lms`` are
        in it), if made."""
        pose, pcov = self.pose_of(robot), self.pose_covariance_of(robot)
        angles = np.array([-1 if lm.model.angle is None else lm.model.angle for lm in lms])
        slots = np.array([lm.loose for lm in lms])
        if predicted is not None:
            zh, _, hl, hx = (a[cols] for a in predicted)
            nu = z - zh
            nu[:, 1] = wrap(nu[:, 1])
            self._loose.update(slots, nu, hl, r + hx @ pcov @ hx.transpose(0, 2, 1), angles)
            return
        nu, hls, rs = np.empty((len(lms), 2)), np.empty((len(lms), 2, 2)), np.empty((len(lms), 2, 2))
        groups: dict[int, list[int]] = {}
        for j, lm in enumerate(lms):
            groups.setdefault(id(lm.model), []).append(j)
        for js in groups.values():
            part = [lms[j] for j in js]
            zh, hx, hl = part[0].model.predict_batch(pose, self._loose.mean[[lm.loose for lm in part]], self.offset_m,
                                                     np.array([lm.radius_m for lm in part]))
            d = z[js] - zh
            d[:, 1] = wrap(d[:, 1])
            nu[js], hls[js], rs[js] = d, hl, r[js] + hx @ pcov @ hx.transpose(0, 2, 1)
        self._loose.update(slots, nu, hls, rs, angles)

    def _initial(self, lm_type: str, radius_m: float, z, r, robot: int):
        """A landmark from one sighting: mean (2,), its covariance (2, 2) and its Jacobian
        with respect to the robot's pose (2, 3)."""
        pose, pcov = self.pose_of(robot), self.pose_covariance_of(robot)
        mean, gx, gz = model(lm_type).inverse(pose, z, self.offset_m, radius_m)
        return mean, gx @ pcov @ gx.T + gz @ r @ gz.T, gx

    def _add(self, o: Observation, z, r, robot: int) -> int:
        radius = (self.radius_m if o.radius_m is None else float(o.radius_m)) if o.type == "cylinder" else 0.0
        lm = _Landmark(self._next_id, o.type, model(o.type), self._scan, radius_m=radius)
        self._next_id += 1
        if o.posterior is not None:
            lm.log_posterior = np.log(np.clip(np.asarray(o.posterior, float), 1e-12, 1.0))
        self.landmarks.append(lm)
        if self._joint is not None and self.confirm_after <= 1:
            self._promote(lm, z, r, robot)
        else:
            mean, cov, _ = self._initial(o.type, radius, z, r, robot)
            lm.loose = self._loose.add(mean, cov)
            self._sighted(lm, z, r, robot)
        self._foot(lm, z, robot)
        return lm.id

    def _sighted(self, lm: _Landmark, z, r, robot: int) -> None:
        """SLAM: keep a tentative landmark's sighting, and the pose clone it needs."""
        if self._joint is None:
            return
        key = (self._scan, robot)
        if key not in self._clones:
            self._clones[key] = self._joint.clone(self._robot(robot).row)
            self._clone_uses[key] = 0
            self.max_state_size = max(self.max_state_size, self._joint.n)
        self._clone_uses[key] += 1
        lm.sights.append((key, np.array(z, dtype=float), np.array(r, dtype=float)))

    def _release(self, lm: _Landmark) -> None:
        """A landmark's sightings are no longer needed: drop the pose clones no one else needs."""
        for key, _, _ in lm.sights:
            self._clone_uses[key] -= 1
            if self._clone_uses[key] == 0:
                del self._clone_uses[key]
                row = self._clones.pop(key)
                self._joint.remove(row, 3)
                for other in self.landmarks:
                    if other.joint is not None and other.joint > row:
                        other.joint -= 3
                for rb in self._robots:
                    if rb.row > row:
                        rb.row -= 3
                for k, v in self._clones.items():
                    if v > row:
                        self._clones[k] = v - 3
        lm.sights = []

    def _promote(self, lm: _Landmark, z, r, robot: int) -> None:
        """A landmark joins SLAM's joint state: from its first sighting, made from the pose
        clone kept for it, with its full correlation with the state; then its other kept
        sightings against their clones, and the sighting z, r of now (robot's pose)."""
        j = self._joint
        if lm.sights:
            key, z0, r0 = lm.sights[0]
            row0 = self._clones[key]
        else:
            row0, z0, r0 = self._robot(robot).row, z, r
        pose0, pcov0 = j.block(row0, 3)
        mean, gx, gz = lm.model.inverse(pose0, z0, self.offset_m, lm.radius_m)
        mean, _ = lm.model.canonical(mean)
        cov = gx @ pcov0 @ gx.T + gz @ r0 @ gz.T
        cross = gx @ j.P[row0:row0 + 3, :]                 # (2, n): with every pose and landmark
        if lm.loose is not None:
            self._loose.remove(lm.loose)
            lm.loose = None
        lm.joint = j.add_landmark(mean, cov, cross)
        if lm.sights:
            predict = self._predictor(lm)
            for key, zk, rk in lm.sights[1:]:
                j.update(self._clones[key], lm.joint, zk, predict, lm.model.angle, rk)
            j.update(self._robot(robot).row, lm.joint, np.asarray(z, float), predict, lm.model.angle, r)
        self.max_state_size = max(self.max_state_size, j.n)
        self._release(lm)
        self.max_state_landmarks = max(self.max_state_landmarks, sum(m.joint is not None for m in self.landmarks))

    def _foot(self, lm: _Landmark, z, robot: int) -> None:
        """A wall's sighting: where along its line its foot point lies."""
        if lm.model.angle is None:
            return
        pose = self.pose_of(robot)
        s = compose(pose, (*self.offset_m, 0.0))[:2]
        a = pose[2] + z[1]
        foot = s + z[0] * np.array([math.cos(a), math.sin(a)])
        phi = self._block(lm)[0][1]
        lm.extent.append(float(-foot[0] * math.sin(phi) + foot[1] * math.cos(phi)))

    def _prune(self) -> None:
        if self.prune_after is None:
            return
        keep = []
        for lm in self.landmarks:
            if lm.sightings == 1 < self.confirm_after and self._scan - lm.first_scan >= self.prune_after:
                self._loose.remove(lm.loose)
                if lm.sights:
                    self._release(lm)
                self.pruned += 1
            else:
                keep.append(lm)
        self.landmarks = keep

    # -- the map ------------------------------------------------------------------------------
    def landmark_estimates(self) -> list[LandmarkEstimate]:
        """Every live landmark as the filters have it (tentative ones with ``confirmed``
        False), uncleaned."""
        out = []
        for lm in self.landmarks:
            mean, cov = self._block(lm)
            feet = lm.extent.values.copy() if lm.model.angle is not None else None
            extent = (float(feet.min()), float(feet.max())) if feet is not None and feet.size else None
            post = None
            if lm.log_posterior is not None:
                q = np.exp(lm.log_posterior - lm.log_posterior.max())
                post = q / q.sum()
            out.append(LandmarkEstimate(lm.id, lm.type, mean, cov, lm.sightings, lm.sightings >= self.confirm_after,
                                        extent, lm.radius_m, post, feet))
        return out

    def estimates(self, confirmed_only: bool = True) -> list[LandmarkEstimate]:
        """The map: :meth:`landmark_estimates` cleaned (:func:`irmap.cleaning.clean`), only the
        confirmed landmarks unless ``confirmed_only`` is False."""
        out = clean(self.landmark_estimates(), self.new_gate, self.cleaning)
        return [lm for lm in out if lm.confirmed] if confirmed_only else out
