"""Global localisation in a saved map: where the robot is, from a few scans and no prior pose.

The detections of the last few scans, placed in the robot's present frame by the odometry
between them, are a small local map. The robot's pose is the rigid transform that lays the
local map onto the saved one. Candidate transforms come from pairs of local points matched to
pairs of map points of compatible types and the same distance apart, and from a local wall
matched to a map wall (the heading, either way round) with a point (the position); each
candidate is scored by how many local landmarks then fall inside the association gate of a
compatible map landmark. The best is returned with its inlier count, and the runner-up's,
so that a caller can refuse an ambiguous answer (a symmetric room).

Frames: map (world) frame; local landmarks in the robot frame at the last scan; poses
(x_m, y_m, theta_rad).

>>> import numpy as np
>>> from irmap.landmarks import LandmarkEstimate, Observation, model
>>> cov = np.diag([1e-4, 1e-4])
>>> pts = [(1.0, 0.0), (0.0, 2.0), (-1.5, -0.5), (2.0, 1.5)]
>>> saved = [LandmarkEstimate(i, "corner", np.array(p), cov, 5, True) for i, p in enumerate(pts)]
>>> truth = np.array([0.3, -0.2, 1.0])
>>> r = np.diag([1e-4, 1e-4])
>>> scan = [Observation("corner", *model("corner").predict(truth, p), r) for p in pts]
>>> best = global_pose([(np.zeros(3), scan)], saved)
>>> np.round(best.pose, 6).tolist(), best.inliers
([0.3, -0.2, 1.0], 4)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from irmap_robot.geometry import compose, wrap

from .association import gate_value
from .landmarks import LANDMARK_TYPES, LandmarkEstimate, Observation, compatible, is_wall, model
from .visibility import expected

__all__ = ["PoseCandidate", "global_pose", "local_map", "pose_inliers"]

_WALL = model("plane")


@dataclass(frozen=True)
class PoseCandidate:
    """A global pose (3,), the local landmarks it lays inside a map landmark's gate (and how
    many of those are points: walls alone fit many poses), and the inliers of the best
    candidate that is not the same pose (the runner-up)."""

    pose: np.ndarray
    inliers: int
    runner_up: int
    local: int
    point_inliers: int = 0


def local_map(scans, offset_m=(0.0, 0.0), radius_m: float = 0.048) -> list[tuple]:
    """The detections of ``scans`` as landmarks in the present robot frame: (type, mean (2,),
    covariance, foot (2,)): the foot is where a wall's sighting met it (a point's own
    position). A scan is (its pose in the present robot frame (3,), [Observation]) or (pose,
    that pose's covariance (3, 3), [Observation]): the odometry's error since the scan, added
    to its detections' covariances."""
    out = []
    for scan in scans:
        rel, rel_cov, obs = scan if len(scan) == 3 else (scan[0], None, scan[1])
        for o in obs:
            if o.type not in LANDMARK_TYPES or not (math.isfinite(o.range_m) and math.isfinite(o.azimuth_rad)):
                continue
            m = model(o.type)
            rad = (radius_m if o.radius_m is None else o.radius_m) if o.type == "cylinder" else 0.0
            mean, gx, gz = m.inverse(rel, (o.range_m, o.azimuth_rad), offset_m, rad)
            cov = gz @ np.asarray(o.covariance, float) @ gz.T
            if rel_cov is not None:
                cov = cov + gx @ np.asarray(rel_cov, float) @ gx.T
            mean, cov = m.canonical(mean, cov)
            s = compose(rel, (*offset_m, 0.0))
            a = s[2] + o.azimuth_rad
            foot = s[:2] + o.range_m * np.array([math.cos(a), math.sin(a)]) if is_wall(o.type) else mean
            out.append((o.type, mean, cov, foot))
    return out


def _two_point_pose(a, b, p, q) -> np.ndarray:
    """The transform T with T(a) = p and T(b) = q (least squares for the heading)."""
    th = math.atan2(q[1] - p[1], q[0] - p[0]) - math.atan2(b[1] - a[1], b[0] - a[0])
    c, s = math.cos(th), math.sin(th)
    mid_l, mid_m = 0.5 * (np.asarray(a) + b), 0.5 * (np.asarray(p) + q)
    t = mid_m - np.array([c * mid_l[0] - s * mid_l[1], s * mid_l[0] + c * mid_l[1]])
    return np.array([t[0], t[1], wrap(th)])


def global_pose(scans, saved: list[LandmarkEstimate], offset_m=(0.0, 0.0), radius_m: float = 0.048,
                gate_probability: float = 0.999, pose_sigma_m: float = 0.02, pose_sigma_deg: float = 1.0,
                max_candidates: int = 20000, reach_m: dict | None = None, hypotheses: int = 10) -> PoseCandidate | None:
    """The robot's pose in the map of ``saved`` landmarks from ``scans`` (see :func:`local_map`),
    or None when no candidate lays two local landmarks on the map. ``pose_sigma_*``: the
    slack given to a candidate pose when scoring it (a candidate comes from two or three
    noisy detections, so it is only near the truth).

    With ``reach_m`` (type -> (nearest, farthest) range), the ``hypotheses`` best distinct
    candidates are refined and scored again, less one for each landmark a scan should have
    seen from there (:func:`irmap.visibility.expected`) and did not: in a room with a
    symmetry, two poses explain the same few detections, and what else each should have
    seen tells them apart. ``inliers`` and ``runner_up`` are then those net scores."""
    per_scan = [local_map([scan], offset_m, radius_m) for scan in scans]
    local = [item for items in per_scan for item in items]
    if len(local) < 2 or not saved:
        return None
    gate = gate_value(gate_probability)
    l_pts = [(t, m, c) for t, m, c, _ in local if not is_wall(t)]
    l_walls = [(t, m, c) for t, m, c, _ in local if is_wall(t)]
    m_pts = [lm for lm in saved if not is_wall(lm.type)]
    m_walls = [lm for lm in saved if is_wall(lm.type)]
    cands = []
    # pairs of points, the same distance apart (within 3 sigma of both, plus 3 cm)
    if len(l_pts) >= 2 and len(m_pts) >= 2:
        mxy = np.array([lm.mean for lm in m_pts])
        md = np.hypot(*(mxy[:, None, :] - mxy[None, :, :]).transpose(2, 0, 1))
        for i in range(len(l_pts)):
            for j in range(i + 1, len(l_pts)):
                (ti, a, ca), (tj, b, cb) = l_pts[i], l_pts[j]
                d = float(np.hypot(*(a - b)))
                if d < 0.1:
                    continue
                tol = 3.0 * math.sqrt(np.trace(ca) + np.trace(cb)) + 0.03
                for k in range(len(m_pts)):
                    if m_pts[k].type not in compatible(ti):
                        continue
                    for l in np.nonzero(np.abs(md[k] - d) < tol)[0]:
                        if l != k and m_pts[l].type in compatible(tj):
                            cands.append(_two_point_pose(a, b, mxy[k], mxy[l]))
                if len(cands) > max_candidates:
                    break
    # a wall (heading, either way round) with a point (position)
    for tw, wl, _ in l_walls:
        for mw in m_walls:
            for flip in (0.0, math.pi):
                th = wrap(mw.mean[1] - wl[1] + flip)
                c, s = math.cos(th), math.sin(th)
                rot = np.array([[c, -s], [s, c]])
                for tp, p, _ in l_pts:
                    rp = rot @ p
                    for lm in m_pts:
                        if lm.type in compatible(tp):
                            t = lm.mean - rp
                            cands.append(np.array([t[0], t[1], th]))
    if not cands:
        return None
    cands = np.array(cands[:max_candidates])
    slack_rad = math.radians(pose_sigma_deg)
    score = _inliers(cands, local, saved, gate, pose_sigma_m, slack_rad)
    order = np.argsort(-score, kind="stable")
    points = [item for item in local if not is_wall(item[0])]

    def on_points(pose):
        return int(_inliers(pose[None, :], points, saved, gate, pose_sigma_m, slack_rad)[0]) if points else 0

    if reach_m is None:
        best = cands[order[0]]
        runner = _runner_up(cands, score, best)
        best = _refine(best, local, saved, gate)
        return PoseCandidate(best, int(score[order[0]]), runner, len(local), on_points(best))
    tops = []
    for i in order:
        if all(_distinct(cands[i:i + 1], t)[0] for t in tops):
            tops.append(cands[i])
            if len(tops) == hypotheses:
                break
    tops = [_refine(t, local, saved, gate) for t in tops]
    tops = np.array(tops)
    net = _inliers(tops, local, saved, gate, pose_sigma_m, slack_rad) \
        - np.array([_missed(t, scans, per_scan, saved, offset_m, reach_m, gate, pose_sigma_m, slack_rad) for t in tops])
    k = int(np.argmax(net))
    return PoseCandidate(tops[k], int(net[k]), _runner_up(tops, net, tops[k]), len(local), on_points(tops[k]))


def _distinct(poses: np.ndarray, pose) -> np.ndarray:
    """Which poses (k, 3) are not the same as ``pose``: 30 cm or 10 deg from it."""
    return (np.hypot(poses[:, 0] - pose[0], poses[:, 1] - pose[1]) > 0.3) | \
        (np.abs(wrap(poses[:, 2] - pose[2])) > math.radians(10.0))


def _runner_up(poses: np.ndarray, score: np.ndarray, best) -> int:
    """The best score of the poses that are not the same as ``best``."""
    far = _distinct(poses, best)
    return int(score[far].max()) if far.any() else 0


def _missed(pose, scans, per_scan, saved, offset_m, reach_m, gate, slack_m, slack_rad) -> int:
    """How many landmarks the scans, laid at ``pose`` (see :func:`local_map`), should have seen
    (:func:`irmap.visibility.expected`) and have no detection of; ``per_scan``: each scan's
    local map."""
    out = 0
    for scan, items in zip(scans, per_scan):
        rel, rel_cov = (scan[0], scan[1]) if len(scan) == 3 else (scan[0], None)
        at = compose(pose, rel)
        s = compose(at, (*offset_m, 0.0))[:2]
        sd = slack_m if rel_cov is None else math.hypot(slack_m, math.sqrt(max(np.trace(rel_cov[:2, :2]), 0.0) / 2))
        want = expected(s, saved, reach_m, sd)
        for j in want:
            if not items or _inliers(pose[None, :], items, [saved[j]], gate, slack_m, slack_rad)[0] == 0:
                out += 1
    return out


def pose_inliers(pose, scans, saved: list[LandmarkEstimate], offset_m=(0.0, 0.0), radius_m: float = 0.048,
                 gate_probability: float = 0.999, pose_sigma_m: float = 0.02, pose_sigma_deg: float = 1.0) -> int:
    """How many detections of ``scans`` the pose (3,) lays inside a compatible saved landmark's
    gate, scored as :func:`global_pose` scores its candidates."""
    local = local_map(scans, offset_m, radius_m)
    if not local:
        return 0
    return int(_inliers(np.asarray(pose, float)[None, :], local, saved, gate_value(gate_probability), pose_sigma_m,
                        math.radians(pose_sigma_deg))[0])


def _inliers(poses: np.ndarray, local, saved, gate: float, slack_m: float, slack_rad: float) -> np.ndarray:
    """How many local landmarks each pose (k, 3) lays inside a compatible saved landmark's gate
    (a wall's sighting also within 30 cm of the saved wall's extent, so that a pose slid along
    a wall does not explain it)."""
    k = len(poses)
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    score = np.zeros(k, dtype=int)
    for t, mean, cov, foot in local:
        near = [lm for lm in saved if lm.type in compatible(t)]
        if not near:
            continue
        if is_wall(t):
            phi = wrap(mean[1] + poses[:, 2])
            rho = mean[0] + np.cos(phi) * poses[:, 0] + np.sin(phi) * poses[:, 1]
            hit = np.zeros(k, dtype=bool)
            for lm in near:
                d = _WALL.difference(np.stack([rho, phi], axis=-1), lm.mean)      # either way round
                drho, dphi = d[:, 0], d[:, 1]
                var_rho = cov[0, 0] + lm.covariance[0, 0] + slack_m ** 2
                var_phi = cov[1, 1] + lm.covariance[1, 1] + slack_rad ** 2
                inside = drho ** 2 / var_rho + dphi ** 2 / var_phi <= gate
                if lm.extent_m is not None:
                    fx = c * foot[0] - s * foot[1] + poses[:, 0]
                    fy = s * foot[0] + c * foot[1] + poses[:, 1]
                    along = -fx * math.sin(lm.mean[1]) + fy * math.cos(lm.mean[1])
                    inside &= (along > lm.extent_m[0] - 0.3) & (along < lm.extent_m[1] + 0.3)
                hit |= inside
            score += hit
        else:
            x = c * mean[0] - s * mean[1] + poses[:, 0]
            y = s * mean[0] + c * mean[1] + poses[:, 1]
            xy = np.array([lm.mean for lm in near])
            var = np.array([np.trace(lm.covariance) / 2 for lm in near]) + np.trace(cov) / 2 + slack_m ** 2 \
                + (slack_rad * math.hypot(*mean)) ** 2
            d2 = ((x[:, None] - xy[None, :, 0]) ** 2 + (y[:, None] - xy[None, :, 1]) ** 2) / var[None, :]
            score += (d2 <= gate).any(axis=1)
    return score


def _refine(pose: np.ndarray, local, saved, gate: float, rounds: int = 3) -> np.ndarray:
    """Least squares on the inlier points (and walls' headings) of ``pose``."""
    for _ in range(rounds):
        c, s = math.cos(pose[2]), math.sin(pose[2])
        a, b, headings = [], [], []
        for t, mean, cov, _ in local:
            if is_wall(t):
                phi = wrap(mean[1] + pose[2])
                for lm in saved:
                    if is_wall(lm.type):
                        d = float(_WALL.difference((0.0, phi), (0.0, lm.mean[1]))[1])
                        if abs(d) < math.radians(5.0):
                            headings.append(d)
                continue
            p = np.array([c * mean[0] - s * mean[1], s * mean[0] + c * mean[1]]) + pose[:2]
            best = min((lm for lm in saved if not is_wall(lm.type) and lm.type in compatible(t)),
                       key=lambda lm: float(np.hypot(*(lm.mean - p))), default=None)
            if best is not None and np.hypot(*(best.mean - p)) < 0.1:
                a.append(mean)
                b.append(best.mean)
        if len(a) < 2:
            if headings:
                pose = pose.copy()
                pose[2] = wrap(pose[2] - float(np.mean(headings)))
            return pose
        a, b = np.array(a), np.array(b)
        ma, mb = a.mean(axis=0), b.mean(axis=0)
        h = (a - ma).T @ (b - mb)
        th = math.atan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
        c, s = math.cos(th), math.sin(th)
        t = mb - np.array([c * ma[0] - s * ma[1], s * ma[0] + c * ma[1]])
        pose = np.array([t[0], t[1], wrap(th)])
    return pose
