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
having carried it. A tentative landmark seen once and not again within ``forget_after`` scans
lets its sighting's clone go (one sighting is what an outlier or a phantom makes, and the
joint state must not grow with them); one seen twice or more keeps everything until it is
confirmed, however much later: a feature seen twice at a session's start and once more at
its end closes the loop. With ``prune_after`` set, a tentative landmark not confirmed within
that many scans of its first sighting is dropped: a source with outliers sets it (two
outliers and a third make a phantom, given time). An IR room sees a pillar face from afar
once every 20-40 scans, so the rooms do not set it.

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

from irmap_robot.geometry import compose, compose_jacobians, inverse, inverse_jacobian, velocity_increment, wrap

from .association import assign, gate_value
from .cleaning import Cleaning, clean
from .filters import JointFilter, LandmarkFilters
from .landmarks import ALL_ROUND, LANDMARK_TYPES, LandmarkEstimate, LandmarkModel, Observation, compatible, model
from .motion import MotionNoise
from .visibility import hidden, wall_ends

__all__ = ["Observation", "LandmarkEstimate", "Mapper", "LANDMARK_TYPES", "compose", "compose_jacobians"]


class _Feet:
    """A wall's feet: the points (world frame, m) where its sightings met its line, appended
    in amortised O(1), so that a wall seen thousands of times costs the map no more a step.
    They are kept as points, not as positions along the line, because a position along
    depends on which way round the line is written (phi or phi + pi), and a wall through the
    origin (rho near 0) may be written either way between two reads."""

    def __init__(self):
        self._buf = np.empty((16, 2))
        self._n = 0

    def append(self, foot_m) -> None:
        if self._n == len(self._buf):
            self._buf = np.concatenate([self._buf, np.empty_like(self._buf)])
        self._buf[self._n] = foot_m
        self._n += 1

    def __len__(self) -> int:
        return self._n

    def along(self, phi_rad: float) -> np.ndarray:
        """The feet's positions (n,) along a line of normal angle phi: -x sin phi + y cos phi."""
        pts = self._buf[:self._n]
        return -pts[:, 0] * math.sin(phi_rad) + pts[:, 1] * math.cos(phi_rad)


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
    fixed: bool = False            # a saved map's landmark held fixed (localisation)
    saved: bool = False            # from a saved map
    misses: int = 0                # scans in a row that should have seen it and did not (see reach_m)
    sights: list = field(default_factory=list)    # SLAM, tentative: (clone key, z (2,), r (2, 2))


@dataclass
class _Robot:
    pose: np.ndarray               # known mode: the pose given; SLAM: unused (the state holds it)
    covariance: np.ndarray
    row: int = -1                  # SLAM: the first row of its pose block


@dataclass
class _Kept:
    """Localisation: a scan kept for the global search, with where the robot is now as seen
    from that scan: ``now`` (3,), the odometry since it, and ``covariance`` (3, 3), the moves'
    errors carried through their composition."""
    observations: list
    now: np.ndarray = field(default_factory=lambda: np.zeros(3))
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))

    def moved(self, u, cov) -> None:
        fx, fu = compose_jacobians(self.now, u)
        self.now = compose(self.now, u)
        self.covariance = fx @ self.covariance @ fx.T + fu @ cov @ fu.T

    def in_present_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """The scan's pose (3,) in the present robot frame and its covariance (3, 3)."""
        j = inverse_jacobian(self.now)
        return inverse(self.now), j @ self.covariance @ j.T


class Mapper:
    """EKF feature mapper (see the module's docstring).

    Parameters
    ----------
    mode : "slam", "known" or "localize" (the pose tracked in the fixed map of ``landmarks``;
        lost when ``lost_after`` scans in a row match none of their two or more detections,
        and while lost searched for in the map from the scans since the first of those, at
        most ``lost_window`` of them, laid together by the odometry between them)
    pose : (3,) robot 0's initial pose (x_m, y_m, theta_rad); pose_covariance : (3, 3)
    offset_m : the turntable's axis in the robot frame (forward, left), the same for every robot
    cylinder_radius_m : radius of cylinder landmarks (a detection may give its own)
    gate_probability, gate_chi2 : the association gate, as a probability or a chi-square value
        (2 dof; the value wins when both are given)
    new_probability, new_chi2 : a detection starts a landmark only outside this wider gate of
        every landmark that no other detection of the scan was fused into
    match_probability : a detection is fused only when its match has at least this share of
        the likelihood among the landmarks it gates with (None, the default: always; see
        :func:`irmap.association.assign`)
    confirm_after : sightings that confirm a landmark
    prune_after : scans after its first sighting by which a tentative landmark must be
        confirmed, else it is dropped (None, the default: never; a source with outliers sets it)
    forget_after : scans after which a tentative landmark seen once lets its sighting's pose
        clone go: its sighting still gates, but no longer counts in the joint state
    cleaning : the distances of map cleaning (:class:`irmap.cleaning.Cleaning`)
    motion_noise : the error model of moves given without a covariance (:class:`irmap.motion.MotionNoise`)
    landmarks : a saved map (:class:`LandmarkEstimate`, e.g. from :func:`irmap.export.read_json`):
        in SLAM, the prior the session starts from (its landmarks confirmed, in the joint state
        with their covariances, refined and added to); in localize mode, the fixed map
    reach_m, gone_after : per type, how far the sensor sees it: a range, or a (nearest,
        farthest) pair. A saved map's landmark of a type seen from every side (``ALL_ROUND``:
        cylinders, generic points) that ``gone_after`` scans in a row should have seen and did
        not is gone: it is dropped (the room has changed). A scan should have seen it when it
        is predicted inside its type's reach by three standard deviations of the prediction,
        with no mapped wall or cylinder in between; it did not when no detection was fused
        into it and none left unfused (ambiguous, or too near another landmark to be new)
        lies inside its gate. Other types are seen from some sides only, so their absence
        says nothing. No ``reach_m``: nothing is dropped; nor in localize mode, whose map is
        fixed (a robot that does not know it is lost would drop what it is not looking at).
    reach_is_limit : ``reach_m`` is the sensor's own limit (a range-bearing sensor's range
        limits), not where a detector's references end: every landmark of those types is
        watched as a saved one is (one unseen in reach is a phantom, or a landmark made of two
        true ones), and a sighting outside its type's reach starts no landmark (it may still
        be one already mapped: its noise took it across). False (the default) for the IR
        rooms, whose detector still classifies a little beyond its references.
    """

    def __init__(self, mode: str = "slam", pose=(0.0, 0.0, 0.0), pose_covariance=None,
                 offset_m=(0.0, 0.0), cylinder_radius_m: float = 0.048, gate_probability: float = 0.99,
                 new_probability: float = 0.9999, confirm_after: int = 3, gate_chi2: float | None = None,
                 new_chi2: float | None = None, prune_after: int | None = None, forget_after: int = 100,
                 cleaning: Cleaning = Cleaning(), motion_noise: MotionNoise | None = None,
                 dense_update_max_states: int = 63, landmarks: list[LandmarkEstimate] | None = None,
                 lost_window: int = 20, lost_after: int = 2, relocalise_min_inliers: int = 4,
                 reach_m: dict | None = None, gone_after: int = 4, reach_is_limit: bool = False,
                 match_probability: float | None = None):
        if mode not in ("slam", "known", "localize"):
            raise ValueError(f"mode must be slam, known or localize, got {mode!r}")
        if mode == "localize" and not landmarks:
            raise ValueError("localize mode needs a saved map (landmarks)")
        self.mode = mode
        self.offset_m = tuple(float(v) for v in offset_m)
        self.radius_m = float(cylinder_radius_m)
        self.gate = gate_value(gate_probability, gate_chi2)
        self.new_gate = gate_value(new_probability, new_chi2)
        if self.new_gate < self.gate:
            raise ValueError(f"the new-landmark gate ({self.new_gate:.3g}) must be no narrower than "
                             f"the association gate ({self.gate:.3g})")
        if match_probability is not None and not (0.0 < match_probability < 1.0):
            raise ValueError(f"match_probability must be in (0, 1) (or None), got {match_probability!r}")
        self.match_probability = match_probability
        self.confirm_after = int(confirm_after)
        if self.confirm_after < 1:
            raise ValueError(f"confirm_after must be at least 1, got {confirm_after!r}")
        if prune_after is not None and int(prune_after) < 1:
            raise ValueError(f"prune_after must be at least 1 (or None), got {prune_after!r}")
        self.prune_after = None if prune_after is None else int(prune_after)
        if int(forget_after) < 1:
            raise ValueError(f"forget_after must be at least 1, got {forget_after!r}")
        self.forget_after = int(forget_after)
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
        self._joint = JointFilter(dense_max=dense_update_max_states) if mode != "known" else None
        self._robots: list[_Robot] = []
        # localisation: the scans kept for a search, per robot, and how it went
        self.lost_window, self.lost_after = int(lost_window), int(lost_after)
        if self.lost_after < 1 or self.lost_window < self.lost_after:
            raise ValueError(f"lost_after must be at least 1 and lost_window at least lost_after, "
                             f"got {lost_after!r} and {lost_window!r}")
        self.relocalise_min_inliers = int(relocalise_min_inliers)
        self.status = "tracking"
        self.relocalisations: list[tuple[int, np.ndarray, int]] = []
        self.lost_scans = 0
        self._misses = 0
        self._kept: dict[int, list[_Kept]] = {}
        self._odometry: list[np.ndarray] = []
        self.reach_m = {}                    # type -> (nearest, farthest) range (m)
        for t, reach in (reach_m or {}).items():
            pair = (0.0, reach) if np.ndim(reach) == 0 else tuple(reach) if np.shape(reach) == (2,) else None
            if pair is None or not 0.0 <= float(pair[0]) <= float(pair[1]):
                raise ValueError(f"reach_m[{t!r}]: expected a range or a (nearest, farthest) pair, got {reach!r}")
            self.reach_m[t] = (float(pair[0]), float(pair[1]))
        self.gone_after = int(gone_after)
        self.reach_is_limit = bool(reach_is_limit)
        self.gone: list[int] = []
        self.add_robot(pose, pose_covariance)
        for lm in landmarks or ():
            self._add_saved(lm)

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
        self._odometry.append(np.zeros(3))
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
        self._odometry[robot] = compose(self._odometry[robot], u)
        for kept in self._kept.get(robot, ()):
            kept.moved(u, np.asarray(covariance, dtype=float))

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
            ids = self._fuse(obs, robot)
            if self.mode == "localize" and self._lost(obs, ids, robot):
                ids = self._fuse(obs, robot)                 # relocalised: this scan again
            for i, lm_id in zip(good, ids):
                out[i] = lm_id
        self._scan += 1
        self._prune()
        return out

    def _fuse(self, obs: list[Observation], robot: int) -> list[int | None]:
        z = np.array([[o.range_m, o.azimuth_rad] for o in obs])
        r = np.array([np.asarray(o.covariance, dtype=float) for o in obs])
        lms = self.landmarks
        pred = self._predicted(lms, robot) if lms else None
        d2, log_det = self._distances(z, r, obs, pred, with_log_det=True) if lms else (np.zeros((len(obs), 0)), None)
        cols, kinds = assign(d2, self.gate, self.new_gate, log_det, self.match_probability)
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
            if lm.fixed:
                self._fixed_update(lm, z[i], r[i], robot)
            elif lm.joint is not None:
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
        if pred is not None and any(t in self.reach_m for t in ALL_ROUND):
            self._absent(lms, pred, d2, cols, kinds, robot)
        for i, kind in enumerate(kinds):
            if kind == "new" and self.mode != "localize" and self._may_start(obs[i]):
                ids[i] = self._add(obs[i], z[i], r[i], robot)
            elif kind != "matched":
                self.unused += 1
        return ids

    # -- saved maps ---------------------------------------------------------------------------
    def _add_saved(self, saved: LandmarkEstimate) -> None:
        """A saved map's landmark: fixed (localize) or a confirmed landmark of the joint state,
        uncorrelated with the rest (SLAM; a map file holds no correlations)."""
        if saved.type not in LANDMARK_TYPES:
            raise ValueError(f"saved landmark {saved.id}: unknown type {saved.type!r}")
        m = model(saved.type)
        mean, cov = m.canonical(np.asarray(saved.mean, float), np.asarray(saved.covariance, float))
        if any(other.id == saved.id for other in self.landmarks):
            raise ValueError(f"saved landmark id {saved.id} twice")
        lm = _Landmark(int(saved.id), saved.type, m, self._scan,            # the map's own ids kept
                       radius_m=(saved.radius_m or self.radius_m) if saved.type == "cylinder" else 0.0,
                       sightings=max(int(saved.sightings), self.confirm_after))
        self._next_id = max(self._next_id, lm.id + 1)
        if saved.type_posterior is not None:
            lm.log_posterior = np.log(np.clip(np.asarray(saved.type_posterior, float), 1e-12, 1.0))
        if m.angle is not None and saved.extent_m is not None:       # its ends, on the line as saved
            for end in wall_ends(saved):
                lm.extent.append(end)
        lm.saved = True
        if self.mode == "localize":
            lm.fixed = True
            lm.loose = self._loose.add(mean, cov)
        elif self._joint is not None:
            lm.joint = self._joint.add_landmark(mean, cov, np.zeros((2, self._joint.n)))
        else:
            lm.loose = self._loose.add(mean, cov)
        self.landmarks.append(lm)

    def _may_start(self, obs: Observation) -> bool:
        """Whether a detection may start a landmark: not outside a limiting reach."""
        if not self.reach_is_limit or obs.type not in self.reach_m:
            return True
        near, far = self.reach_m[obs.type]
        return near <= obs.range_m <= far

    def _absent(self, lms: list[_Landmark], predicted, d2: np.ndarray, cols: list[int | None],
                kinds: list[str], robot: int) -> None:
        """Landmarks this scan should have seen and did not: their misses grow, and one missed
        ``gone_after`` scans in a row is dropped (see ``reach_m``). ``predicted``:
        :meth:`_predicted` of ``lms``; ``d2`` (n_obs, n_landmarks),
        ``cols`` and ``kinds``: the scan's distances and assignment (:func:`assign`). A
        landmark a detection was fused into has its count set back to 0; one with an unfused
        detection inside its gate (it may have been that) is left as it was."""
        fused = {c for c, kind in zip(cols, kinds) if kind == "matched"}
        for j in fused:
            lms[j].misses = 0
        # in reach of its type (none: an empty one) and no unfused detection in its gate
        empty = (np.inf, -np.inf)                          # a type with no reach: never in it
        near, far = np.array([self.reach_m.get(lm.type, empty) for lm in lms]).T
        zhat, sd = predicted[0][:, 0], 3.0 * np.sqrt(predicted[1][:, 0, 0])
        unfused = [i for i, kind in enumerate(kinds) if kind != "matched"]
        unseen = (zhat - sd >= near) & (zhat + sd <= far)
        if unfused:
            unseen &= ~(d2[unfused] <= self.gate).any(axis=0)
        missed = [j for j in np.flatnonzero(unseen).tolist()
                  if j not in fused and lms[j].type in ALL_ROUND and (lms[j].saved or self.reach_is_limit)
                  and not lms[j].fixed]          # localisation's map is fixed: a lost robot misses what it sees
        if not missed:
            return
        walls = [e for e in self.landmark_estimates() if e.type == "plane" and e.confirmed and e.extent_m] \
            if any(lm.type == "plane" for lm in lms) else []
        poles = [(other, self._block(other)[0]) for other in lms if other.type == "cylinder"]
        s = compose(self.pose_of(robot), (*self.offset_m, 0.0))[:2] if walls or poles else None
        gone = []
        for j in missed:
            lm = lms[j]
            if s is not None and hidden(s, self._block(lm)[0], walls, [(c, o.radius_m) for o, c in poles if o is not lm]):
                continue
            lm.misses += 1
            if lm.misses >= self.gone_after:
                gone.append(lm)
        for lm in gone:
            self._drop(lm)
            self.gone.append(lm.id)

    def _drop(self, lm: _Landmark) -> None:
        """Remove a landmark from the map and the filters (from the joint state, its block
        marginalised out)."""
        if lm.joint is not None:
            self._remove_rows(lm.joint, 2)
            lm.joint = None
        elif lm.loose is not None:
            self._loose.remove(lm.loose)
        if lm.sights:
            self._release(lm)
        self.landmarks = [other for other in self.landmarks if other is not lm]

    def _remove_rows(self, row: int, k: int) -> None:
        """Drop k rows of the joint state at ``row``; every block after it moves up."""
        self._joint.remove(row, k)
        for other in self.landmarks:
            if other.joint is not None and other.joint > row:
                other.joint -= k
        for rb in self._robots:
            if rb.row > row:
                rb.row -= k
        for key, v in self._clones.items():
            if v > row:
                self._clones[key] = v - k

    def _fixed_update(self, lm: _Landmark, z, r, robot: int) -> None:
        """Localisation: a sighting of a fixed landmark corrects the pose only."""
        pose = self.pose_of(robot)
        mean, cov = self._loose.block(lm.loose)
        h = lm.model.predict(pose, mean, self.offset_m, lm.radius_m)
        hx, hl = lm.model.jacobians(pose, mean, self.offset_m, lm.radius_m)
        self._joint.update_pose(self._robot(robot).row, np.asarray(z, float), h, hx, r + hl @ cov @ hl.T)

    def _lost(self, obs: list[Observation], ids: list[int | None], robot: int) -> bool:
        """Localisation: keep the scan. After ``lost_after`` scans in a row whose two or more
        detections matched nothing the robot is lost; while lost, the map is searched for its
        pose (:meth:`_relocalise`) from the scans since the first of that run (those before
        it may be from before a kidnap), at most ``lost_window`` of them. Returns whether it
        was relocalised. (Searching while tracking, to catch a kidnapped robot whose filter
        goes on fitting a wrong pose to the one wall it sees, made false jumps in the room:
        walls alone fit many poses.)"""
        kept = self._kept.setdefault(robot, [])
        kept.append(_Kept(obs))
        matched = sum(i is not None for i in ids)
        self._misses = self._misses + 1 if len(obs) >= 2 and matched == 0 else 0
        if self.status != "lost" and self._misses >= self.lost_after:
            self.status = "lost"
            del kept[:-self._misses]
        del kept[:-(self.lost_window if self.status == "lost" else self.lost_after)]
        if self.status != "lost":
            return False
        self.lost_scans += 1
        return self._relocalise(robot)

    def _relocalise(self, robot: int) -> bool:
        """Search the map for the pose that explains the kept scans. Taken when it explains
        at least ``relocalise_min_inliers`` of their detections, two more than any other
        pose, and two distinct point features."""
        from .localization import global_pose

        scans = [(*k.in_present_frame(), k.observations) for k in self._kept[robot]]
        saved = [e for e in self.landmark_estimates() if e.confirmed]
        cand = global_pose(scans, saved, self.offset_m, self.radius_m, reach_m=self.reach_m or None)
        if cand is None or cand.inliers < self.relocalise_min_inliers or cand.inliers < cand.runner_up + 2 \
                or cand.point_inliers < 2:
            return False
        self._joint.set_pose(self._robot(robot).row, cand.pose,
                             np.diag([0.03 ** 2, 0.03 ** 2, math.radians(2.0) ** 2]))
        self.relocalisations.append((self._scan, cand.pose.copy(), cand.inliers))
        self.status, self._misses = "tracking", 0
        del self._kept[robot][:-self.lost_after]
        return True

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
        with_pose = bool(pcov.any())                          # a known pose may come with none
        groups: dict[int, list[int]] = {}
        for j, lm in enumerate(lms):
            groups.setdefault(id(lm.model), []).append(j)
        if len(groups) == 1:                                  # one kind of landmark: no scatter
            return self._predicted_group(lms, pose, pcov, with_pose, robot)
        k = len(lms)
        zhat, hpht, hls, hxs = np.empty((k, 2)), np.empty((k, 2, 2)), np.empty((k, 2, 2)), np.empty((k, 2, 3))
        for js in groups.values():
            zh, s, hl, hx = self._predicted_group([lms[j] for j in js], pose, pcov, with_pose, robot)
            zhat[js], hpht[js], hls[js], hxs[js] = zh, s, hl, hx
        return zhat, hpht, hls, hxs

    def _predicted_group(self, part: list[_Landmark], pose, pcov, with_pose: bool, robot: int):
        """:meth:`_predicted` for landmarks of one model."""
        m = part[0].model
        radii = np.array([lm.radius_m for lm in part])
        if self._joint is None:                               # known poses: every landmark its own filter
            slots = [lm.loose for lm in part]
            zh, hx, hl = m.predict_batch(pose, self._loose.mean[slots], self.offset_m, radii)
            s = hl @ self._loose.cov[slots] @ hl.transpose(0, 2, 1)
            if with_pose:
                s += hx @ pcov @ hx.transpose(0, 2, 1)
            return zh, s, hl, hx
        jx = self._joint.x
        joint = np.array([lm.joint is not None for lm in part])
        if joint.any():
            means = np.array([jx[lm.joint:lm.joint + 2] if lm.joint is not None else self._loose.mean[lm.loose]
                              for lm in part])
        else:
            means = self._loose.mean[[lm.loose for lm in part]]
        zh, hx, hl = m.predict_batch(pose, means, self.offset_m, radii)
        s = np.empty((len(part), 2, 2))
        if joint.any():
            slots = np.array([lm.joint for lm in part if lm.joint is not None])
            s[joint] = self._joint.innovation_covariances(self._robot(robot).row, slots, hx[joint], hl[joint])
        if not joint.all():
            cl = self._loose.cov[[lm.loose for lm in part if lm.joint is None]]
            hxl, hll = hx[~joint], hl[~joint]
            s[~joint] = hll @ cl @ hll.transpose(0, 2, 1)
            if with_pose:
                s[~joint] += hxl @ pcov @ hxl.transpose(0, 2, 1)
        return zh, s, hl, hx

    def _distances(self, z: np.ndarray, r: np.ndarray, obs: list[Observation], predicted, with_log_det=False):
        """Squared Mahalanobis distances (n_obs, n_landmarks), inf for incompatible types;
        ``predicted``: :meth:`_predicted` of the landmarks. With ``with_log_det``, also
        ln |S| of each pair."""
        lms = self.landmarks
        zhat, hpht = predicted[0], predicted[1]
        nu = z[:, None, :] - zhat[None, :, :]                              # (n, k, 2)
        nu[..., 1] = wrap(nu[..., 1])
        S = hpht[None, :, :, :] + r[:, None, :, :]                          # (n, k, 2, 2)
        a, b, c, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 0], S[..., 1, 1]
        det = a * d - b * c
        d2 = (d * nu[..., 0] ** 2 - (b + c) * nu[..., 0] * nu[..., 1] + a * nu[..., 1] ** 2) / det
        types = [lm.type for lm in lms]
        kinds = set(types)
        # an observation type -> the landmarks it cannot be (none: every landmark's type is compatible)
        refused = {t: [kind not in compatible(t) for kind in types] for t in {o.type for o in obs}
                   if not kinds <= set(compatible(t))}
        if refused:
            none = [False] * len(types)
            d2[np.array([refused.get(o.type, none) for o in obs])] = np.inf
        return (d2, np.log(det)) if with_log_det else d2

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
            at = np.asarray(cols)
            zh, hl, hx = predicted[0][at], predicted[2][at], predicted[3][at]
            nu = z - zh
            nu[:, 1] = wrap(nu[:, 1])
            self._loose.update(slots, nu, hl, r + hx @ pcov @ hx.transpose(0, 2, 1) if pcov.any() else r, angles)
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
            if key is None:                # a sighting whose clone was let go
                continue
            self._clone_uses[key] -= 1
            if self._clone_uses[key] == 0:
                del self._clone_uses[key]
                self._remove_rows(self._clones.pop(key), 3)
        lm.sights = []

    def _promote(self, lm: _Landmark, z, r, robot: int) -> None:
        """A landmark joins SLAM's joint state: from its first sighting, made from the pose
        clone kept for it, with its full correlation with the state; then its other kept
        sightings against their clones, and the sighting z, r of now (robot's pose)."""
        j = self._joint
        kept = [sight for sight in lm.sights if sight[0] is not None]     # those with their pose clone
        if kept:
            key, z0, r0 = kept[0]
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
        if kept:
            predict = self._predictor(lm)
            for key, zk, rk in kept[1:]:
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
        lm.extent.append(s + z[0] * np.array([math.cos(a), math.sin(a)]))

    def _prune(self) -> None:
        """Tentative landmarks: one seen once lets its sighting's pose clone go after
        ``forget_after`` scans (the joint state stays small; the landmark is still there to
        associate with); with ``prune_after`` set, one not confirmed within that many scans of
        its first sighting is dropped."""
        if self.prune_after is None and self._joint is None:
            return                                  # known poses keep no sightings, and nothing is pruned
        keep = []
        for lm in self.landmarks:
            once = lm.sightings == 1 < self.confirm_after
            age = self._scan - lm.first_scan
            if lm.sightings < self.confirm_after and self.prune_after is not None and age >= self.prune_after:
                self._loose.remove(lm.loose)
                self._release(lm)
                self.pruned += 1
                continue
            if once and age >= self.forget_after and lm.sights and lm.sights[0][0] is not None:
                z, r = lm.sights[0][1], lm.sights[0][2]
                self._release(lm)
                lm.sights = [(None, z, r)]
            keep.append(lm)
        self.landmarks = keep

    # -- the map ------------------------------------------------------------------------------
    def landmark_estimates(self) -> list[LandmarkEstimate]:
        """Every live landmark as the filters have it (tentative ones with ``confirmed``
        False), uncleaned."""
        out = []
        for lm in self.landmarks:
            mean, cov = self._block(lm)
            feet = lm.extent.along(float(mean[1])) if lm.model.angle is not None else None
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
