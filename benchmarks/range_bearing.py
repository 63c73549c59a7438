"""Range-bearing mapping with no IR in it: clustered points, several robots, known poses and SLAM.

    python benchmarks/range_bearing.py [--seeds 0-19] [--robots 3] [--steps 160] [--long]
                                       [--mapper KEY=VALUE ...] [--json PATH]

The world: ``--clusters`` (6) clusters of 3-5 point landmarks in an 8 x 6 m area, each point
0.2 m from its nearest neighbour (no two closer than 0.18 m), cluster centres at least 1.2 m
apart. The sensor sees every landmark from 0.15 m to 4 m, all round (360 deg); a sighting is
(range_m, azimuth_rad) with range noise sd = 0.05 m * (1 + range / 3 m), bearing noise 1 deg,
and 5 % outliers whose range error is uniform in +-1 m instead. Each observation carries the
nominal Gaussian covariance diag(sd(range)^2, (1 deg)^2): the outliers are not declared.

Each robot starts at a known random pose and drives a seeded random path (a waypoint follower
at 0.25 m/s, 0.25 s a step, turning at most 60 deg/s), scanning after every step; odometry
increments carry noise of sd 2 % + 0.5 mm along, 1 % + 0.5 mm across, and 2 % of the turn +
1 deg per metre + 0.03 deg in heading, and that covariance goes to the mapper with each move.
The robots take their steps in turn. Every case sees the same sightings:

- ``known``: ``Mapper("known")``, ``set_pose(true pose, robot=k)`` before robot k's update;
- ``slam``: ``Mapper("slam")``, robots added with ``add_robot`` at their start poses,
  ``move(odometry, covariance, robot=k)`` then ``update(sightings, robot=k)``: one map;
- ``baseline``: the plain mapper of this file, known poses: an independent 2 x 2 EKF per
  landmark, nearest neighbour inside a 99 % gate with each landmark given at most one
  detection per scan, a new landmark only outside a wide gate (chi-square 40) of every
  landmark, confirmed after 3 sightings. (The gate 40 was picked on seeds 100-119: 18.4,
  the 0.9999 quantile, made 5x the duplicates; 80 left 13 of 480 landmarks unfound.)

Scored on the confirmed map (``estimates()``): a true landmark is found when a map point is
matched to it one-to-one (scipy's linear_sum_assignment, most matches first, then least
distance) within 0.1 m (half the cluster spacing); an unmatched map point within 0.1 m of a
true landmark is a duplicate, one farther than that from every true landmark a phantom. SLAM
is scored as estimated and after the rigid 2D motion (Kabsch) that best lays the matched
points on the truth. Also: the most landmarks held at once, tentative ones too, against
the true count; SLAM's joint state at its largest (rows: poses, landmarks and whatever else
the mapper keeps there) against the rows of the true map's state (3 a robot, 2 a landmark);
the median cost of one sighting (an update's time over its detections, median over
scans), and of a move; SLAM's pose NEES per robot against the true poses (3 expected; the
outliers are undeclared, so a filter that fuses them is overconfident).

``--long``: a long session of 10^5 sightings (fused detections), 12 landmarks (3 clusters of
4 in a 5 x 4 m area), two robots, known poses and SLAM; the pose NEES is evaluated at 100
evenly spaced steps per robot and its mean compared with the 95 % band of a mean of that many
independent 3-dof chi-square values. The steps of one run are correlated (a map error stays),
so that band is strict: with no outliers (``--outlier-rate 0``), single runs of 10^4
sightings on seeds 101-104 gave 2.4, 4.3, 2.4 and 3.5, averaging 3.15. With several seeds,
the Monte Carlo test as well: at each evaluation, the NEES averaged over the runs (which are
independent) against the 95 % band of a 3N-dof chi-square over N (:func:`nees_over_runs`).

The truth (landmarks, paths, noise) is simulated here with its own pose algebra, apart from
the code under test. Seeds: the world of seed s uses numpy Generators seeded [s, purpose].
Settings were chosen on seeds 100+; figures are reported on seeds 0-19.
"""

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"          # one core, before numpy loads

import argparse
import ast
import json
import math
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.stats import chi2

from irmap.mapper import Mapper, Observation

# the mapper's settings for this source, chosen on seeds 100-119 (known poses and SLAM) from
# prune_after 5, 10, 15, 20, new_chi2 20-80 and match_probability 0.5-0.95: all 480 landmarks
# in both, no duplicate, no phantom. With them goes the sensor's reach, its range limits, as a
# limit (a point in reach that a scan does not see is not there): use ``source_settings``,
# since reach_is_limit without a reach does nothing.
SOURCE_SETTINGS = {"prune_after": 15, "new_chi2": 60.0, "match_probability": 0.9, "reach_is_limit": True}

MATCH_M = 0.1                               # a map point this near a true landmark is it: half the spacing
NEES_HI_1 = float(chi2.ppf(0.975, 3))       # one step's upper 97.5 % point, 3 dof

def source_settings(sensor: "Sensor") -> dict:
    """The mapper's settings for this source: SOURCE_SETTINGS and the sensor's reach."""
    return {**SOURCE_SETTINGS, "reach_m": {"point": (sensor.min_range_m, sensor.max_range_m)}}


# -- truth: pose algebra, sensor, odometry ---------------------------------------------------------
def wrap(angle_rad):
    """Angle(s) in [-pi, pi)."""
    out = (np.asarray(angle_rad, dtype=float) + np.pi) % (2 * np.pi) - np.pi
    return float(out) if out.ndim == 0 else out


def compose(pose, u) -> np.ndarray:
    """``pose (+) u`` (3,): the pose after the move u = (dx_m, dy_m, dtheta_rad), robot frame."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array([pose[0] + u[0] * c - u[1] * s, pose[1] + u[0] * s + u[1] * c, wrap(pose[2] + u[2])])


def arc(v_m_s: float, omega_rad_s: float, dt_s: float) -> np.ndarray:
    """The move (3,) of driving at v and turning at omega for dt: an arc."""
    a, d = omega_rad_s * dt_s, v_m_s * dt_s
    if abs(a) < 1e-6:
        return np.array([d, 0.0, a])
    return np.array([d * math.sin(a) / a, d * (1.0 - math.cos(a)) / a, a])


@dataclass(frozen=True)
class Sensor:
    """A range-bearing sensor: range sd = range_sd_m * (1 + range / range_sd_scale_m); a share
    ``outlier_rate`` of the sightings has a range error uniform in +-``outlier_m`` instead."""

    max_range_m: float = 4.0
    min_range_m: float = 0.15
    range_sd_m: float = 0.05
    range_sd_scale_m: float = 3.0
    bearing_sd_rad: float = math.radians(1.0)
    outlier_rate: float = 0.05
    outlier_m: float = 1.0

    def covariance(self, range_m) -> np.ndarray:
        """The nominal covariance (k, 2, 2) of sightings at ``range_m (k,)``."""
        r = np.atleast_1d(np.asarray(range_m, dtype=float))
        out = np.zeros((r.size, 2, 2))
        out[:, 0, 0] = (self.range_sd_m * (1.0 + r / self.range_sd_scale_m)) ** 2
        out[:, 1, 1] = self.bearing_sd_rad ** 2
        return out

    def sense(self, rng, pose, landmarks_xy_m):
        """One scan from ``pose`` (3,) of ``landmarks_xy_m (n, 2)``, world frame: z (k, 2) of
        (range_m, azimuth_rad), their nominal covariances (k, 2, 2) and the index (k,) of the
        landmark each one saw, in a random order."""
        d = landmarks_xy_m - pose[:2]
        r = np.hypot(d[:, 0], d[:, 1])
        idx = np.nonzero((r >= self.min_range_m) & (r <= self.max_range_m))[0]
        idx = rng.permutation(idx)
        r = r[idx]
        b = np.arctan2(d[idx, 1], d[idx, 0]) - pose[2]
        sd = self.range_sd_m * (1.0 + r / self.range_sd_scale_m)
        rm = r + sd * rng.standard_normal(r.size)
        out = rng.random(r.size) < self.outlier_rate
        rm[out] = r[out] + rng.uniform(-self.outlier_m, self.outlier_m, int(out.sum()))
        rm = np.maximum(rm, 0.02)
        bm = wrap(b + self.bearing_sd_rad * rng.standard_normal(r.size))
        return np.stack([rm, bm], axis=1), self.covariance(rm), idx


@dataclass(frozen=True)
class Odometry:
    """Odometry noise of an increment u = (dx, dy, dtheta): sd along = along_frac |u| + along_m,
    across = across_frac |u| + across_m, heading = turn_frac |dtheta| + heading_per_m |u| +
    heading_rad (|u| the distance); independent."""

    along_frac: float = 0.02
    along_m: float = 0.0005
    across_frac: float = 0.01
    across_m: float = 0.0005
    turn_frac: float = 0.02
    heading_per_m: float = math.radians(1.0)
    heading_rad: float = math.radians(0.03)

    def covariance(self, u) -> np.ndarray:
        d = math.hypot(u[0], u[1])
        return np.diag([(self.along_frac * d + self.along_m) ** 2, (self.across_frac * d + self.across_m) ** 2,
                        (self.turn_frac * abs(u[2]) + self.heading_per_m * d + self.heading_rad) ** 2])


# -- the simulated world ---------------------------------------------------------------------------
@dataclass(frozen=True)
class WorldSpec:
    """The simulated world: ``clusters`` of ``per_cluster`` (min, max) points ``spacing_m``
    apart in an area (w, h) from the origin; ``robots``, each driving ``steps`` steps of
    ``dt_s`` at up to ``speed_m_s``, with the sensor and odometry given."""

    clusters: int = 6
    per_cluster: tuple[int, int] = (3, 5)
    area_m: tuple[float, float] = (8.0, 6.0)
    spacing_m: float = 0.2
    min_gap_m: float = 0.18
    cluster_gap_m: float = 1.2
    robots: int = 3
    steps: int = 160
    dt_s: float = 0.25
    speed_m_s: float = 0.25
    max_turn_rad_s: float = math.radians(60.0)
    sensor: Sensor = field(default_factory=Sensor)
    odometry: Odometry = field(default_factory=Odometry)


@dataclass
class RobotRun:
    """One robot's run: true poses (T + 1, 3); measured odometry (T, 3) and its covariances
    (T, 3, 3); the scan at each pose: (z (k, 2), covariance (k, 2, 2), true index (k,))."""

    poses: np.ndarray
    odometry: np.ndarray
    odometry_cov: np.ndarray
    scans: list


@dataclass
class World:
    landmarks_xy_m: np.ndarray           # (n, 2), world frame
    robots: list


def clustered_landmarks(rng, spec: WorldSpec) -> np.ndarray:
    """Landmarks (n, 2): ``spec.clusters`` clusters, each grown point by point, a new point
    ``spacing_m`` from a random point of its cluster and at least ``min_gap_m`` from all."""
    w, h = spec.area_m
    centres = []
    while len(centres) < spec.clusters:
        c = rng.uniform([0.8, 0.8], [w - 0.8, h - 0.8])
        if all(math.dist(c, o) >= spec.cluster_gap_m for o in centres):
            centres.append(c)
    pts = []
    for c in centres:
        cluster = [c]
        want = int(rng.integers(spec.per_cluster[0], spec.per_cluster[1] + 1))
        while len(cluster) < want:
            a = rng.uniform(0, 2 * math.pi)
            p = cluster[int(rng.integers(len(cluster)))] + spec.spacing_m * np.array([math.cos(a), math.sin(a)])
            if all(math.dist(p, o) >= spec.min_gap_m for o in cluster + pts):
                cluster.append(p)
        pts.extend(cluster)
    return np.array(pts)


def random_path(rng, start, spec: WorldSpec) -> tuple[np.ndarray, np.ndarray]:
    """True poses (steps + 1, 3) and increments (steps, 3) of a waypoint follower: heads for
    a random point of the area, slowing in turns, and picks another when within 0.3 m."""
    w, h = spec.area_m
    goal = rng.uniform([0.5, 0.5], [w - 0.5, h - 0.5])
    poses, moves = [np.asarray(start, dtype=float)], []
    for _ in range(spec.steps):
        p = poses[-1]
        while math.dist(p[:2], goal) < 0.3:
            goal = rng.uniform([0.5, 0.5], [w - 0.5, h - 0.5])
        err = wrap(math.atan2(goal[1] - p[1], goal[0] - p[0]) - p[2])
        omega = float(np.clip(2.0 * err, -spec.max_turn_rad_s, spec.max_turn_rad_s))
        u = arc(spec.speed_m_s * max(0.2, math.cos(err)), omega, spec.dt_s)
        moves.append(u)
        poses.append(compose(p, u))
    return np.array(poses), np.array(moves)


def simulate(seed: int, spec: WorldSpec) -> World:
    """The world of ``seed``: landmarks, and per robot its path, odometry and scans."""
    lms = clustered_landmarks(np.random.default_rng([seed, 1]), spec)
    w, h = spec.area_m
    starts = np.random.default_rng([seed, 2])
    robots = []
    for k in range(spec.robots):
        start = np.r_[starts.uniform([0.5, 0.5], [w - 0.5, h - 0.5]), starts.uniform(-math.pi, math.pi)]
        poses, moves = random_path(np.random.default_rng([seed, 3, k]), start, spec)
        noise = np.random.default_rng([seed, 4, k])
        odo, odo_cov = np.empty_like(moves), np.empty((len(moves), 3, 3))
        for t, u in enumerate(moves):
            odo[t] = noise.multivariate_normal(u, spec.odometry.covariance(u))
            odo_cov[t] = spec.odometry.covariance(odo[t])
        eyes = np.random.default_rng([seed, 5, k])
        scans = [spec.sensor.sense(eyes, p, lms) for p in poses]
        robots.append(RobotRun(poses, odo, odo_cov, scans))
    return World(lms, robots)


def observations(scan) -> list:
    """A scan as the mapper's observations: generic points, the nominal covariances."""
    z, cov, _ = scan
    return [Observation("point", float(zi[0]), float(zi[1]), ci) for zi, ci in zip(z, cov)]


# -- scoring ---------------------------------------------------------------------------------------
def assign(map_xy, true_xy, gate_m: float) -> np.ndarray:
    """One-to-one pairs (m, 2) of (map index, true index) within ``gate_m``: as many as can be
    made, then the least total distance."""
    if len(map_xy) == 0 or len(true_xy) == 0:
        return np.zeros((0, 2), dtype=int)
    d = np.hypot(*(map_xy[:, None, :] - true_xy[None, :, :]).transpose(2, 0, 1))
    cost = np.where(d <= gate_m, d, 1e6)
    rows, cols = linear_sum_assignment(cost)
    keep = d[rows, cols] <= gate_m
    return np.stack([rows[keep], cols[keep]], axis=1)


def score(map_xy, true_xy, match_m: float) -> dict:
    """found, duplicates, phantoms and the rms error of the found (see the module's text)."""
    map_xy = np.asarray(map_xy, dtype=float).reshape(-1, 2)
    pairs = assign(map_xy, true_xy, match_m)
    rest = np.setdiff1d(np.arange(len(map_xy)), pairs[:, 0])
    near = np.hypot(*(map_xy[rest, None, :] - true_xy[None, :, :]).transpose(2, 0, 1)).min(axis=1) \
        if len(rest) else np.zeros(0)
    err = map_xy[pairs[:, 0]] - true_xy[pairs[:, 1]]
    return {"found": int(len(pairs)), "duplicates": int(np.sum(near <= match_m)),
            "phantoms": int(np.sum(near > match_m)), "map": int(len(map_xy)),
            "rms_cm": float(100 * math.sqrt(np.mean(np.sum(err ** 2, axis=1)))) if len(pairs) else None}


def kabsch(src, dst) -> tuple[np.ndarray, np.ndarray]:
    """The rotation R (2, 2) and translation t (2,) minimising sum |R src_i + t - dst_i|^2."""
    ms, md = src.mean(axis=0), dst.mean(axis=0)
    u, _, vt = np.linalg.svd((src - ms).T @ (dst - md))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, d]) @ u.T
    return rot, md - rot @ ms


def align(map_xy, true_xy, match_m: float) -> tuple[np.ndarray, float, float]:
    """The map laid on the truth by the rigid motion of its matched points, refined as the
    matching gate narrows to ``match_m``; with the rotation (deg) and translation (cm)."""
    map_xy = np.asarray(map_xy, dtype=float).reshape(-1, 2)
    out, rot, t = map_xy, np.eye(2), np.zeros(2)
    for gate in (4 * match_m, 2 * match_m, match_m, match_m):
        pairs = assign(out, true_xy, gate)
        if len(pairs) < 3:
            break
        rot, t = kabsch(map_xy[pairs[:, 0]], true_xy[pairs[:, 1]])
        out = map_xy @ rot.T + t
    return out, math.degrees(math.atan2(rot[1, 0], rot[0, 0])), 100 * float(np.hypot(*t))


def nees(est, cov, true) -> float | None:
    """The pose error's e^T P^-1 e (3 dof), the heading wrapped; None while P is singular."""
    e = np.asarray(est, dtype=float) - true
    e[2] = wrap(e[2])
    if np.linalg.det(cov) <= 1e-30:
        return None
    return float(e @ np.linalg.solve(cov, e))


# -- the baseline ----------------------------------------------------------------------------------
class Baseline:
    """A plain per-landmark mapper with known poses: an independent 2 x 2 EKF per point;
    a scan's detections go by nearest neighbour (the least Mahalanobis distance first) to
    landmarks inside the gate, each landmark taking at most one detection of a scan; a
    detection outside the wide ``new_chi2`` gate of every landmark starts one; confirmed
    after ``confirm_after`` sightings."""

    def __init__(self, gate_chi2: float = float(chi2.ppf(0.99, 2)), new_chi2: float = 40.0,
                 confirm_after: int = 3):
        self.gate, self.new_gate, self.confirm_after = gate_chi2, new_chi2, confirm_after
        self.mean = np.zeros((0, 2))
        self.cov = np.zeros((0, 2, 2))
        self.sightings = np.zeros(0, dtype=int)

    def update(self, pose, z, r) -> None:
        """One scan from the known ``pose`` (3,): z (k, 2) of (range_m, azimuth_rad), r (k, 2, 2)."""
        k, n = len(z), len(self.mean)
        if k == 0:
            return
        taken = np.zeros(k, dtype=bool)
        if n:
            d = self.mean - pose[:2]
            q = np.einsum("ni,ni->n", d, d)
            rr = np.sqrt(q)
            hl = np.stack([np.stack([d[:, 0] / rr, d[:, 1] / rr], 1), np.stack([-d[:, 1] / q, d[:, 0] / q], 1)], 1)
            zh = np.stack([rr, wrap(np.arctan2(d[:, 1], d[:, 0]) - pose[2])], axis=1)       # (n, 2)
            nu = z[:, None, :] - zh[None, :, :]                                              # (k, n, 2)
            nu[..., 1] = wrap(nu[..., 1])
            s = (hl @ self.cov @ hl.transpose(0, 2, 1))[None] + r[:, None]                  # (k, n, 2, 2)
            d2 = np.einsum("kni,kni->kn", nu, np.linalg.solve(s, nu[..., None])[..., 0])
            used = np.zeros(n, dtype=bool)
            for flat in np.argsort(d2, axis=None):
                i, j = divmod(int(flat), n)
                if d2[i, j] > self.gate:
                    break
                if taken[i] or used[j]:
                    continue
                taken[i] = used[j] = True
                gain = self.cov[j] @ hl[j].T @ np.linalg.inv(s[i, j])
                ikh = np.eye(2) - gain @ hl[j]
                self.mean[j] = self.mean[j] + gain @ nu[i, j]
                self.cov[j] = ikh @ self.cov[j] @ ikh.T + gain @ r[i] @ gain.T           # Joseph form
                self.sightings[j] += 1
            new = ~taken & (d2.min(axis=1) > self.new_gate)
        else:
            new = ~taken
        for i in np.nonzero(new)[0]:
            rng_m, b = z[i]
            a = pose[2] + b
            c, sn = math.cos(a), math.sin(a)
            gz = np.array([[c, -rng_m * sn], [sn, rng_m * c]])
            self.mean = np.vstack([self.mean, pose[:2] + rng_m * np.array([c, sn])])
            self.cov = np.concatenate([self.cov, (gz @ r[i] @ gz.T)[None]])
            self.sightings = np.r_[self.sightings, 1]

    def confirmed(self) -> np.ndarray:
        return self.mean[self.sightings >= self.confirm_after]


# -- the cases -------------------------------------------------------------------------------------
def _median_us(times):
    return float(1e6 * np.median(times)) if times else None


def run_known(world: World, mapper_kw: dict) -> dict:
    rob = world.robots
    m = Mapper("known", pose=rob[0].poses[0], **mapper_kw)
    for r in rob[1:]:
        m.add_robot(r.poses[0])
    per, live = [], 0
    for t in range(len(rob[0].poses)):
        for k, r in enumerate(rob):
            m.set_pose(r.poses[t], robot=k)
            obs = observations(r.scans[t])
            t0 = time.perf_counter()
            m.update(obs, robot=k)
            if obs:
                per.append((time.perf_counter() - t0) / len(obs))
            live = max(live, len(m.landmarks))
    out = score(np.array([e.mean for e in m.estimates()]), world.landmarks_xy_m, MATCH_M)
    out.update(live_max=live, sighting_us=_median_us(per))
    return out


def run_slam(world: World, mapper_kw: dict, nees_every: int = 1) -> dict:
    """All robots in one map; the pose NEES at every ``nees_every``-th step of each robot."""
    rob = world.robots
    m = Mapper("slam", pose=rob[0].poses[0], pose_covariance=np.zeros((3, 3)), **mapper_kw)
    for r in rob[1:]:
        m.add_robot(r.poses[0], np.zeros((3, 3)))
    per, moves, rows_max, live = [], [], 0, 0
    nees_k = [[] for _ in rob]
    for t in range(len(rob[0].poses)):
        for k, r in enumerate(rob):
            if t:
                t0 = time.perf_counter()
                m.move(r.odometry[t - 1], r.odometry_cov[t - 1], robot=k)
                moves.append(time.perf_counter() - t0)
            obs = observations(r.scans[t])
            t0 = time.perf_counter()
            m.update(obs, robot=k)
            if obs:
                per.append((time.perf_counter() - t0) / len(obs))
            rows_max = max(rows_max, m.state_size)
            live = max(live, len(m.landmarks))
            if t % nees_every:
                continue
            e = nees(m.pose_of(k), m.pose_covariance_of(k), r.poses[t])
            if e is not None:
                nees_k[k].append(e)
    xy = np.array([e.mean for e in m.estimates()]).reshape(-1, 2)
    out = score(xy, world.landmarks_xy_m, MATCH_M)
    aligned, rot_deg, shift_cm = align(xy, world.landmarks_xy_m, MATCH_M)
    out["aligned"] = score(aligned, world.landmarks_xy_m, MATCH_M)
    out["aligned"].update(rotation_deg=rot_deg, translation_cm=shift_cm)
    out.update(robots=len(rob), state_rows_max=rows_max, state_rows_true=3 * len(rob) + 2 * len(world.landmarks_xy_m),
               state_landmarks_max=getattr(m, "max_state_landmarks", None), live_max=live,
               pruned=getattr(m, "pruned", None),
               sighting_us=_median_us(per), move_us=_median_us(moves),
               nees_mean=[float(np.mean(v)) if v else None for v in nees_k],
               nees_steps=int(sum(len(v) for v in nees_k)),
               nees_all_mean=float(np.mean(np.concatenate(nees_k))) if any(nees_k) else None,
               nees_over_97_5=[float(np.mean(np.array(v) > NEES_HI_1)) if v else None for v in nees_k],
               nees_series=[[float(e) for e in v] for v in nees_k])
    return out


def run_baseline(world: World, baseline_kw: dict) -> dict:
    b = Baseline(**baseline_kw)
    per, held = [], 0
    for t in range(len(world.robots[0].poses)):
        for r in world.robots:
            z, cov, _ = r.scans[t]
            t0 = time.perf_counter()
            b.update(r.poses[t], z, cov)
            if len(z):
                per.append((time.perf_counter() - t0) / len(z))
            held = max(held, len(b.mean))
    out = score(b.confirmed(), world.landmarks_xy_m, MATCH_M)
    out.update(live_max=held, sighting_us=_median_us(per))
    return out


# -- the long session ------------------------------------------------------------------------------
def truncated(world: World, sightings: int) -> World:
    """The world cut after the first round of steps by which its robots made ``sightings``."""
    per_round = np.sum([[len(s[0]) for s in r.scans] for r in world.robots], axis=0)
    end = int(np.searchsorted(np.cumsum(per_round), sightings)) + 1
    if end > len(per_round):
        raise ValueError(f"{int(per_round.sum())} sightings, {sightings} asked for")
    return World(world.landmarks_xy_m, [RobotRun(r.poses[:end], r.odometry[:end - 1], r.odometry_cov[:end - 1],
                                                 r.scans[:end]) for r in world.robots])


def long_session(seed: int, sightings: int, mapper_kw: dict, spec: WorldSpec) -> dict:
    """``sightings`` sightings of 12 landmarks (3 clusters of 4, 5 x 4 m) by two robots, known
    poses and SLAM; the pose NEES at 100 evenly spaced steps per robot."""
    lspec = WorldSpec(clusters=3, per_cluster=(4, 4), area_m=(5.0, 4.0), robots=2, sensor=spec.sensor,
                      odometry=spec.odometry, steps=sightings // 12 + 50)
    while True:
        world = simulate(seed, lspec)
        if sum(len(s[0]) for r in world.robots for s in r.scans) >= sightings:
            break
        lspec = WorldSpec(**{**lspec.__dict__, "steps": 2 * lspec.steps})
    world = truncated(world, sightings)
    steps = len(world.robots[0].poses) - 1
    out = {"seed": seed, "landmarks": int(len(world.landmarks_xy_m)), "robots": lspec.robots, "steps": steps,
           "sightings": int(sum(len(s[0]) for r in world.robots for s in r.scans))}
    t0 = time.perf_counter()
    out["known"] = run_known(world, mapper_kw)
    out["known"]["seconds"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    out["slam"] = run_slam(world, mapper_kw, nees_every=max(1, steps // 100))
    out["slam"]["seconds"] = time.perf_counter() - t0
    return out


# -- the command line ------------------------------------------------------------------------------
def seed_list(text: str) -> list[int]:
    """'0-19' or '0,3,5-7' -> the seeds."""
    out = []
    for part in text.split(","):
        a, _, b = part.strip().partition("-")
        out.extend(range(int(a), int(b) + 1) if b else [int(a)])
    return out


def mapper_argument(text: str) -> tuple[str, object]:
    """'new_chi2=40' -> ('new_chi2', 40): a Python literal (number, None, True/False)."""
    key, sep, value = text.partition("=")
    try:
        if not sep:
            raise ValueError
        return key.strip(), ast.literal_eval(value.strip())
    except (ValueError, SyntaxError):
        raise SystemExit(f"--mapper {text!r}: expected KEY=VALUE with a Python literal, e.g. new_chi2=40")


def seed_text(seeds: list[int]) -> str:
    if seeds == list(range(seeds[0], seeds[0] + len(seeds))) and len(seeds) > 1:
        return f"{seeds[0]}-{seeds[-1]}"
    return ",".join(map(str, seeds))


def _mean(rows, key):
    v = [r[key] for r in rows if r.get(key) is not None]
    return float(np.mean(v)) if v else None


def _fmt(v, spec=".1f", none="-"):
    return none if v is None else format(v, spec)


def summary(rows: list[dict], truth: list[int]) -> dict:
    """Totals over seeds of one case's per-seed figures."""
    n_true = int(sum(truth))
    out = {"found": int(sum(r["found"] for r in rows)), "true": n_true,
           "all_found_seeds": int(sum(r["found"] == t for r, t in zip(rows, truth))),
           "duplicates": int(sum(r["duplicates"] for r in rows)),
           "duplicates_max": int(max(r["duplicates"] for r in rows)),
           "phantoms": int(sum(r["phantoms"] for r in rows)), "phantoms_max": int(max(r["phantoms"] for r in rows)),
           "rms_cm": _mean(rows, "rms_cm"), "sighting_us": _mean(rows, "sighting_us"),
           "move_us": _mean(rows, "move_us"),
           "live_ratio_max": float(max(r["live_max"] / t for r, t in zip(rows, truth)))}
    if "nees_mean" in rows[0]:
        per = np.array([[np.nan if v is None else v for v in r["nees_mean"]] for r in rows])
        out["nees_mean_per_robot"] = [float(v) for v in np.nanmean(per, axis=0)]
        out["nees_mean_max"] = float(np.nanmax(per))
        out["state_rows_max"] = int(max(r["state_rows_max"] for r in rows))
        out["state_ratio_max"] = float(max(r["state_rows_max"] / r["state_rows_true"] for r in rows))
        if all(r["state_landmarks_max"] is not None for r in rows):
            out["state_landmarks_ratio_max"] = float(max(r["state_landmarks_max"] / t for r, t in zip(rows, truth)))
    return out


def print_table(sums: dict, seeds) -> None:
    print(f"{'case':<14}{'found':>10}{'all':>5}{'dup':>6}{'max':>5}{'phant':>6}{'max':>5}{'rms cm':>8}"
          f"{'live/true':>10}{'state/true':>11}{'us/sight':>9}{'move us':>8}  pose NEES per robot (3 expected)")
    for name, s in sums.items():
        nees_txt = " ".join(f"{v:.2f}" for v in s.get("nees_mean_per_robot", [])) or "-"
        print(f"{name:<14}{s['found']:>5}/{s['true']:<4}{s['all_found_seeds']:>5}{s['duplicates']:>6}"
              f"{s['duplicates_max']:>5}{s['phantoms']:>6}{s['phantoms_max']:>5}{_fmt(s['rms_cm']):>8}"
              f"{s['live_ratio_max']:>10.2f}{_fmt(s.get('state_ratio_max'), '.2f'):>11}"
              f"{_fmt(s['sighting_us'], '.0f'):>9}{_fmt(s['move_us'], '.0f'):>8}  {nees_txt}")
    print(f"found: true landmarks matched within {MATCH_M * 100:.0f} cm, summed over the {len(seeds)} seeds; "
          f"all: seeds with every landmark found;")
    print("dup, phant: duplicates and phantoms summed, and the most in one seed; "
          "rms cm: of the found, mean over seeds;")
    print("live/true: the most landmarks held at once (tentative ones too) over the true count, worst seed;")
    print("state/true: SLAM's joint state at its largest, in rows, over the rows of the true map's "
          "(3 a robot, 2 a landmark), worst seed (target <= 2);")
    print("us/sight: median update time per sighting, mean over seeds; move us: the same of a move")


def print_seed(seed: int, case: str, r: dict) -> None:
    line = (f"  seed {seed:>3} {case:<9} true {r['true']:>2} found {r['found']:>2} dup {r['duplicates']:>2} "
            f"phantoms {r['phantoms']:>2} live {r['live_max']:>3}")
    if case == "slam":
        a = r["aligned"]
        line += (f" state rows {r['state_rows_max']:>3}; aligned: found {a['found']} dup {a['duplicates']} "
                 f"phantoms {a['phantoms']}; NEES " + " ".join(_fmt(v, ".1f") for v in r["nees_mean"]))
    print(line, flush=True)


def run_cases(seeds, spec: WorldSpec, cases, mapper_kw: dict, baseline_kw: dict, per_seed: bool):
    """Every case on the world of every seed: the per-seed figures of each case, and the
    true landmark count of each world."""
    runs = {"known": lambda w: run_known(w, mapper_kw), "slam": lambda w: run_slam(w, mapper_kw),
            "baseline": lambda w: run_baseline(w, baseline_kw)}
    for c in cases:
        if c not in runs:
            raise SystemExit(f"unknown case {c!r}: known, slam or baseline")
    rows, truth = {c: [] for c in cases}, []
    for seed in seeds:
        world = simulate(seed, spec)
        truth.append(len(world.landmarks_xy_m))
        for c in cases:
            r = {**runs[c](world), "seed": seed, "true": truth[-1]}
            rows[c].append(r)
            if c == "slam":
                rows.setdefault("slam aligned", []).append({**r, **r["aligned"]})
            if per_seed:
                print_seed(seed, c, r)
    return rows, truth


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default=None, help="e.g. 0-19 or 0,3,5-7 (default 0-19; 0 with --long)")
    ap.add_argument("--robots", type=int, default=3)
    ap.add_argument("--steps", type=int, default=160, help="steps per robot")
    ap.add_argument("--clusters", type=int, default=6)
    ap.add_argument("--outlier-rate", type=float, default=0.05, help="share of sightings with a +-1 m range error")
    ap.add_argument("--long", action="store_true", help="the long session instead (10^5 sightings, 12 landmarks)")
    ap.add_argument("--sightings", type=int, default=10 ** 5, help="the long session's sightings")
    ap.add_argument("--mapper", action="append", default=[], metavar="KEY=VALUE",
                    help="a Mapper argument, e.g. new_chi2=40 or prune_after=None (repeatable; "
                         "over the benchmark's settings for this source, SOURCE_SETTINGS)")
    ap.add_argument("--baseline-new-chi2", type=float, default=40.0)
    ap.add_argument("--cases", default="known,slam,baseline", help="any of known, slam, baseline")
    ap.add_argument("--per-seed", action="store_true", help="a line per seed and case")
    ap.add_argument("--json", default=None, metavar="PATH", help="write the figures here")
    args = ap.parse_args(argv)
    for name in ("robots", "steps", "clusters", "sightings"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} must be at least 1, got {getattr(args, name)}")
    if not 0.0 <= args.outlier_rate <= 1.0:
        ap.error(f"--outlier-rate must be in [0, 1], got {args.outlier_rate}")
    seeds = seed_list(args.seeds or ("0" if args.long else "0-19"))
    spec = WorldSpec(clusters=args.clusters, robots=args.robots, steps=args.steps,
                     sensor=Sensor(outlier_rate=args.outlier_rate))
    # a source with 5 % outliers and points closer than it resolves far off (SOURCE_SETTINGS)
    mapper_kw = {**source_settings(spec.sensor), **dict(mapper_argument(a) for a in args.mapper)}
    baseline_kw = {"new_chi2": args.baseline_new_chi2}
    command = ["python benchmarks/range_bearing.py", *(sys.argv[1:] if argv is None else argv)]
    report = {"command": " ".join(command), "seeds": seeds, "git": _version(), "irmap": _irmap_dir(),
              "mapper_files": _hashes(),
              "match_m": MATCH_M, "mapper_kw": mapper_kw, "baseline_kw": baseline_kw,
              "spec": {**{k: v for k, v in spec.__dict__.items() if k not in ("sensor", "odometry")},
                       "sensor": asdict(spec.sensor), "odometry": asdict(spec.odometry)}}
    t_start = time.perf_counter()
    if args.long:
        print(f"long session, seeds {seed_text(seeds)}: {args.sightings} sightings, 12 landmarks, 2 robots, "
              f"mapper settings {mapper_kw or 'its defaults'}")
        report["long"] = []
        for seed in seeds:
            report["long"].append(long_session(seed, args.sightings, mapper_kw, spec))
            print_long(report["long"][-1])
        if len(seeds) > 1:
            report["long_nees_runs"] = nees_over_runs([r["slam"]["nees_series"] for r in report["long"]])
            print_nees_over_runs(report["long_nees_runs"])
    else:
        print(f"range-bearing mapping, seeds {seed_text(seeds)}: {args.clusters} clusters of 3-5 points "
              f"{spec.spacing_m * 100:.0f} cm apart in {spec.area_m[0]:.0f} x {spec.area_m[1]:.0f} m, "
              f"{spec.robots} robots x {spec.steps} steps, mapper settings {mapper_kw or 'its defaults'}, "
              f"baseline new gate {args.baseline_new_chi2:g}")
        rows, truth = run_cases(seeds, spec, [c for c in args.cases.split(",") if c], mapper_kw, baseline_kw,
                                args.per_seed)
        sums = {c: summary(rows[c], truth) for c in ("known", "slam", "slam aligned", "baseline") if c in rows}
        print(f"seeds {seed_text(seeds)}: {sum(truth)} true landmarks ({min(truth)}-{max(truth)} a world)")
        print_table(sums, seeds)
        if "slam" in rows:
            s = sums["slam"]
            rot = [abs(r["aligned"]["rotation_deg"]) for r in rows["slam"]]
            shift = [r["aligned"]["translation_cm"] for r in rows["slam"]]
            held = s.get("state_landmarks_ratio_max")
            print(f"slam: joint state at most {s['state_rows_max']} rows"
                  + (f", landmarks in it at most {held:.2f}x the true count" if held is not None else "")
                  + f"; alignment at most {max(rot):.2f} deg, {max(shift):.1f} cm; "
                  f"worst robot's NEES mean in a seed {s['nees_mean_max']:.2f}")
        report.update(cases=rows, summary=sums)
    _write(args.json, report)
    print(f"{time.perf_counter() - t_start:.0f} s")
    return 0


def print_long(r: dict) -> None:
    n_eval = r["slam"]["nees_steps"]
    lo, hi = (float(chi2.ppf(q, 3 * n_eval)) / n_eval for q in (0.025, 0.975))
    print(f"seed {r['seed']}: {r['sightings']} sightings over {r['steps']} steps of {r['robots']} robots, "
          f"{r['landmarks']} true landmarks")
    for name in ("known", "slam"):
        c = r[name]
        line = (f"  {name:<6} landmarks {c['map']:>3} (found {c['found']}, duplicates {c['duplicates']}, "
                f"phantoms {c['phantoms']}), live at most {c['live_max']}"
                + (f", joint state at most {c['state_rows_max']} rows (the true map's {c['state_rows_true']})"
                   if "state_rows_max" in c else "")
                + f", {_fmt(c['sighting_us'], '.0f')} us a sighting, "
                f"{c['seconds']:.0f} s")
        print(line)
    a = r["slam"]["aligned"]
    print(f"  slam aligned: found {a['found']}, duplicates {a['duplicates']}, phantoms {a['phantoms']}")
    nees_all = r["slam"]["nees_all_mean"]
    print(f"  slam pose NEES mean {nees_all:.2f} over {n_eval} steps (per robot "
          + " ".join(_fmt(v, '.2f') for v in r["slam"]["nees_mean"])
          + f"); 95 % band of a mean of {n_eval} 3-dof chi-square values: [{lo:.2f}, {hi:.2f}]"
          + (" - inside" if lo <= nees_all <= hi else " - outside"))


def nees_over_runs(series: list[list[list[float]]]) -> dict:
    """The Monte Carlo consistency test of the pose NEES (Bar-Shalom, Li and Kirubarajan,
    Estimation with Applications to Tracking and Navigation, section 5.4): ``series`` [run][robot]
    [evaluation] of independent runs; at each evaluation the NEES averaged over the N runs,
    which for a consistent filter is chi-square with 3N degrees of freedom over N, against
    that law's 95 % band. The runs are independent, so unlike the mean over one run's steps
    (which share that run's map error) the test holds at each evaluation. Returns the band,
    the share of (robot, evaluation) averages inside it, and the mean of them all."""
    n_runs = len(series)
    robots = min(len(s) for s in series)
    length = min(len(v) for s in series for v in s[:robots])
    avg = np.array([[np.mean([s[k][i] for s in series]) for i in range(length)] for k in range(robots)])
    lo, hi = (float(chi2.ppf(q, 3 * n_runs)) / n_runs for q in (0.025, 0.975))
    inside = (avg >= lo) & (avg <= hi)
    return {"runs": n_runs, "robots": robots, "evaluations": length, "band": [lo, hi],
            "inside": float(inside.mean()), "above": float((avg > hi).mean()), "below": float((avg < lo).mean()),
            "mean": float(avg.mean()), "run_means": [float(np.mean(np.concatenate([np.asarray(v[:length]) for v in s[:robots]])))
                                                     for s in series]}


def print_nees_over_runs(t: dict) -> None:
    print(f"pose NEES over the {t['runs']} runs (Monte Carlo test): at each of {t['evaluations']} evaluations of "
          f"{t['robots']} robots, the mean over the runs against its 95 % band [{t['band'][0]:.2f}, {t['band'][1]:.2f}]"
          f" (chi-square, {3 * t['runs']} dof, over {t['runs']}): inside at {100 * t['inside']:.0f} % of them "
          f"({100 * t['above']:.0f} % above, {100 * t['below']:.0f} % below; 95 % expected), mean {t['mean']:.2f}")


def _version() -> str | None:
    try:
        return subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True, text=True,
                              cwd=os.path.dirname(os.path.abspath(__file__)), timeout=5).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def _irmap_dir() -> str:
    import irmap
    return os.path.dirname(os.path.abspath(irmap.__file__))


def _hashes() -> dict:
    """sha1 (12 digits) of the mapper's modules as run: the tree may differ from the commit."""
    import hashlib
    root = _irmap_dir()
    out = {}
    for name in sorted(os.listdir(root)):
        if name in ("mapper.py", "association.py", "filters.py", "cleaning.py", "landmarks.py", "motion.py",
                    "localization.py", "merge.py"):
            with open(os.path.join(root, name), "rb") as f:
                out[name] = hashlib.sha1(f.read()).hexdigest()[:12]
    return out


def _write(path, report) -> None:
    if path:
        with open(path, "w") as f:
            json.dump(report, f, indent=1)
        print(f"figures written to {path}")


if __name__ == "__main__":
    sys.exit(main())
