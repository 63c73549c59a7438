"""Merging feature maps of sessions (or robots) that started from unknown relative poses.

Two steps, both pure functions of landmark lists:

- :func:`align` finds the rigid transform ``pose = (x_m, y_m, theta_rad)`` of map b's frame
  in map a's frame (a point p_a = R(theta) p_b + (x, y)) from the landmarks the maps share.
  Hypotheses come from two sources: pairs of point landmarks (corners, edges, cylinders) of
  compatible types whose distance apart is the same in both maps (two points fix a
  transform), and one point correspondence with the heading of a pair of walls (a wall's
  direction gives theta up to a half turn). Every hypothesis is scored by how many landmarks
  of b it puts on a compatible landmark of a (points within ``inlier_m``; walls within
  ``inlier_m`` and ``inlier_deg``), so that wrong candidate matches, which explain only
  themselves, lose to the transform that explains the rest of the map (RANSAC's
  hypothesise-and-verify; every hypothesis is tried when there are at most
  ``max_hypotheses``, a seeded sample of them otherwise). The best is refined by weighted
  least squares (Gauss-Newton) on its inliers, the inliers chosen again by Mahalanobis
  distance, one to one, until they settle; the transform's covariance is the inverse of the
  information of the last solve. Too few shared landmarks, shared landmarks that do not fix
  the transform (parallel walls), or two different transforms that explain as many landmarks
  are an :class:`AlignmentError`.
- :func:`transform_map` writes b's landmarks in a's frame, the transform's uncertainty added
  to theirs (to first order: each landmark on its own, not the correlation the shared
  transform gives them), and :func:`fuse` associates them with a's (Mahalanobis distances,
  the Hungarian assignment of :mod:`irmap.association` with its two gates), fuses the matched
  pairs (information-weighted means, walls' extents joined, sightings summed), adds b's
  landmarks outside every compatible landmark's new-landmark gate and leaves out the ones in
  between (too near a landmark of a to be new, too far to be it), then cleans the result
  (:func:`irmap.cleaning.clean`). The fused mean treats the two maps' errors as independent.

:func:`merge` merges two or more maps, each into the first's frame, each aligned against the
map merged so far. :func:`check_map` is what a map must satisfy to be merged (covariances
symmetric positive definite), beyond what :func:`irmap.export.read_json` checks.

>>> import numpy as np
>>> from irmap_robot.geometry import inverse
>>> from irmap.landmarks import LandmarkEstimate
>>> cov = np.eye(2) * 1e-6
>>> a = [LandmarkEstimate(i, "corner", np.array(p, float), cov, 5, True)
...      for i, p in enumerate([(0, 0), (4, 0), (4, 3), (1, 2)])]
>>> b = transform_map(a, (-1.0, 2.0, -0.5))   # the corners in a frame whose pose in a's is the inverse
>>> al = align(a, b, min_inliers=3)
>>> bool(np.allclose(al.pose, inverse((-1.0, 2.0, -0.5)))), al.inliers
(True, 4)
>>> merged, fusion = fuse(a, transform_map(b, al.pose, al.covariance))
>>> len(merged), fusion.matched, fusion.new
(4, 4, 0)
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from irmap_robot.geometry import wrap

from .association import assign, gate_value
from .cleaning import Cleaning, clean
from .landmarks import LandmarkEstimate, compatible, is_wall, model

__all__ = ["Alignment", "Fusion", "MapMerge", "AlignmentError", "align", "transform_map", "fuse", "merge",
           "check_map", "GATE", "NEW_GATE"]

GATE = gate_value(0.99)          # an association's gate (chi-square, 2 dof), the mapper's default
NEW_GATE = gate_value(0.9999)    # a landmark is new only outside this wider gate
_WALL = model("plane")
_STEP = 1e-6                     # of the numerical Jacobians with respect to the transform


class AlignmentError(ValueError):
    """Two maps cannot be aligned: too little shared structure, or an ambiguous one."""


@dataclass(frozen=True)
class Alignment:
    """Map b's frame in map a's: pose (3,) (x_m, y_m, theta_rad), so that p_a = R p_b + t;
    covariance (3, 3) of the pose; inliers: landmarks of b matched to a's in the last solve,
    pairs ((index in a, index in b), ...) of them; hypotheses: how many were scored;
    runner_up: the most landmarks a hypothesis away from ``pose`` explained (at the
    scoring's tolerances, as ``score`` counts the best's)."""

    pose: np.ndarray
    covariance: np.ndarray
    inliers: int
    pairs: tuple
    hypotheses: int
    score: int
    runner_up: int


@dataclass(frozen=True)
class Fusion:
    """What fusing map b into map a did: matched (fused into a's landmark), new (added),
    left_out (inside a landmark's new gate but outside its match gate: neither), cleaned
    (removed by map cleaning afterwards), landmarks (in the result); pairs: ((index in a,
    index in b), ...) of the matched landmarks."""

    matched: int
    new: int
    left_out: int
    cleaned: int
    landmarks: int
    pairs: tuple = ()


@dataclass(frozen=True)
class MapMerge:
    """One map's part in a merge: its name, its alignment to the map merged before it, its fusion."""

    name: str
    alignment: Alignment
    fusion: Fusion


def check_map(landmarks: list[LandmarkEstimate], where: str) -> None:
    """A :class:`~irmap.dataset.DatasetError` naming the landmark unless every covariance is
    symmetric and positive definite (a merge weighs landmarks by their inverses). The
    numbers being finite and within reason is :func:`irmap.export.check_landmarks`'s job."""
    from .dataset import DatasetError

    for i, lm in enumerate(landmarks):
        cov = np.asarray(lm.covariance, dtype=float)
        what = f"{where}: landmarks[{i}] (id {lm.id}, {lm.type})"
        if cov.shape != (2, 2) or not np.all(np.isfinite(cov)):
            raise DatasetError(f"{what}: expected a finite 2 x 2 covariance")
        if abs(cov[0, 1] - cov[1, 0]) > 1e-9 * max(1e-12, float(np.max(np.abs(cov)))):
            raise DatasetError(f"{what}: its covariance is not symmetric")
        if np.linalg.eigvalsh(cov).min() <= 0:
            raise DatasetError(f"{what}: its covariance is not positive definite")


# ---- transforms -----------------------------------------------------------------------------

def _rot(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def _moved(lm: LandmarkEstimate, pose) -> tuple[np.ndarray, np.ndarray]:
    m = model(lm.type)
    mean, cov = m.transform(lm.mean, lm.covariance, pose)
    return m.canonical(mean, cov)


def _pose_jacobian(lm: LandmarkEstimate, pose, like=None) -> np.ndarray:
    """d (lm in a's frame) / d pose (2, 3), numerically, in the model's state difference from
    ``like`` (2,) (a wall written the way ``like`` is; default: lm moved by pose)."""
    m, pose = model(lm.type), np.asarray(pose, dtype=float)
    like = _moved(lm, pose)[0] if like is None else np.asarray(like, dtype=float)
    out = np.empty((2, 3))
    for k in range(3):
        h = np.zeros(3)
        h[k] = _STEP
        out[:, k] = (m.difference(_moved(lm, pose + h)[0], like) - m.difference(_moved(lm, pose - h)[0], like)) \
            / (2 * _STEP)
    return out


def _along(points: np.ndarray, line) -> np.ndarray:
    """Positions (n,) of points (n, 2) along a line (rho, phi): -x sin phi + y cos phi."""
    return -points[:, 0] * math.sin(line[1]) + points[:, 1] * math.cos(line[1])


def _on_line(line, along: np.ndarray) -> np.ndarray:
    """Points (n, 2) of a line (rho, phi) at positions along (n,) on it."""
    rho, phi = float(line[0]), float(line[1])
    foot = rho * np.array([math.cos(phi), math.sin(phi)])
    return foot + np.asarray(along, dtype=float)[:, None] * np.array([-math.sin(phi), math.cos(phi)])


def transform_map(landmarks: list[LandmarkEstimate], pose, pose_covariance=None) -> list[LandmarkEstimate]:
    """Landmarks of frame B written in frame A, where ``pose`` (3,) is B's pose in A: means
    and covariances by the models' ``transform``, canonical; ``pose_covariance`` (3, 3), when
    given, added through the Jacobian with respect to the pose; walls' extents and feet
    carried along their lines. Copies: nothing of the input is changed."""
    pose = np.asarray(pose, dtype=float)
    rot, t = _rot(float(pose[2])), pose[:2]
    out = []
    for lm in landmarks:
        mean, cov = _moved(lm, pose)
        if pose_covariance is not None:
            j = _pose_jacobian(lm, pose)
            cov = cov + j @ np.asarray(pose_covariance, dtype=float) @ j.T
        extent, feet = lm.extent_m, lm.feet_m
        if is_wall(lm.type):
            def carried(along):
                return _along(_on_line(lm.mean, along) @ rot.T + t, mean)
            if extent is not None:
                ends = carried(np.asarray(extent, dtype=float))
                extent = (float(ends.min()), float(ends.max()))
            if feet is not None and len(feet):
                feet = carried(np.asarray(feet, dtype=float))
        out.append(dataclasses.replace(lm, mean=mean, covariance=cov, extent_m=extent, feet_m=feet))
    return out


# ---- alignment ------------------------------------------------------------------------------

def _split(landmarks):
    points = [i for i, lm in enumerate(landmarks) if not is_wall(lm.type)]
    walls = [i for i, lm in enumerate(landmarks) if is_wall(lm.type)]
    return points, walls


def _compatible_matrix(b_types, a_types) -> np.ndarray:
    return np.array([[ta in compatible(tb) for ta in a_types] for tb in b_types], dtype=bool).reshape(
        len(b_types), len(a_types))


def _hypotheses(pa, pb, ok_pt, wa, wb, pair_tol_m, min_separation_m, same_heading_rad):
    """Candidate transforms (h, 3) from pairs of point correspondences with the same distance
    apart in both maps, and from one point correspondence with the heading a pair of walls
    gives (each way round). pa (na, 2), pb (nb, 2) points; ok_pt (nb, na) compatible types;
    wa (ma, 2), wb (mb, 2) walls (rho, phi)."""
    out = []
    na, nb = len(pa), len(pb)
    if na >= 2 and nb >= 2:
        da = np.hypot(*(pa[:, None, :] - pa[None, :, :]).transpose(2, 0, 1))
        db = np.hypot(*(pb[:, None, :] - pb[None, :, :]).transpose(2, 0, 1))
        i1, i2 = np.triu_indices(na, 1)
        keep = da[i1, i2] >= min_separation_m
        i1, i2 = i1[keep], i2[keep]
        j1, j2 = np.nonzero(~np.eye(nb, dtype=bool))
        if len(i1) and len(j1):
            same = np.abs(da[i1, i2][:, None] - db[j1, j2][None, :]) <= pair_tol_m
            same &= ok_pt[j1][:, i1].T & ok_pt[j2][:, i2].T
            ia, ib = np.nonzero(same)
            a1, a2, b1, b2 = pa[i1[ia]], pa[i2[ia]], pb[j1[ib]], pb[j2[ib]]
            va, vb = a2 - a1, b2 - b1
            theta = wrap(np.arctan2(va[:, 1], va[:, 0]) - np.arctan2(vb[:, 1], vb[:, 0]))
            out.append(_with_translation(theta, 0.5 * (a1 + a2), 0.5 * (b1 + b2)))
    if len(wa) and len(wb) and na and nb:
        thetas = wrap((wa[:, 1][:, None] - wb[:, 1][None, :]).ravel())
        thetas = _distinct_angles(np.concatenate([thetas, wrap(thetas + math.pi)]), same_heading_rad)
        jb, ia = np.nonzero(ok_pt)
        if len(jb):
            th = np.repeat(thetas, len(jb))
            out.append(_with_translation(th, np.tile(pa[ia], (len(thetas), 1)), np.tile(pb[jb], (len(thetas), 1))))
    return np.concatenate(out) if out else np.zeros((0, 3))


def _with_translation(theta: np.ndarray, at_a: np.ndarray, at_b: np.ndarray) -> np.ndarray:
    """Transforms (h, 3) of headings theta (h,) taking points at_b (h, 2) onto at_a (h, 2)."""
    c, s = np.cos(theta), np.sin(theta)
    tx = at_a[:, 0] - (c * at_b[:, 0] - s * at_b[:, 1])
    ty = at_a[:, 1] - (s * at_b[:, 0] + c * at_b[:, 1])
    return np.stack([tx, ty, theta], axis=1)


def _distinct_angles(angles: np.ndarray, tol_rad: float) -> np.ndarray:
    """One angle (the circular mean) of each cluster of angles within ``tol_rad`` of its neighbour."""
    if not len(angles):
        return angles
    a = np.sort(wrap(angles))
    groups, start = [], 0
    for k in range(1, len(a) + 1):
        if k == len(a) or a[k] - a[k - 1] > tol_rad:
            groups.append(a[start:k])
            start = k
    if len(groups) > 1 and a[0] + 2 * math.pi - a[-1] <= tol_rad:      # the cluster across +-pi
        groups[0] = np.concatenate([groups.pop(), groups[0]])
    return np.array([math.atan2(np.sin(g).mean(), np.cos(g).mean()) for g in groups])


def _scores(hyp, pa, pb, ok_pt, wa, wb, ok_w, inlier_m, inlier_rad, chunk=2000) -> np.ndarray:
    """Per hypothesis (h,), the landmarks it explains: of the points of b within inlier_m of
    a compatible point of a, and of a's points so reached, the fewer; the same of walls (their
    lines within inlier_m and inlier_rad); the two added."""
    out = np.zeros(len(hyp), dtype=int)
    for lo in range(0, len(hyp), chunk):
        h = hyp[lo:lo + chunk]
        c, s = np.cos(h[:, 2])[:, None], np.sin(h[:, 2])[:, None]
        score = np.zeros(len(h), dtype=int)
        if len(pa) and len(pb):
            x = c * pb[None, :, 0] - s * pb[None, :, 1] + h[:, 0:1]
            y = s * pb[None, :, 0] + c * pb[None, :, 1] + h[:, 1:2]
            near = np.hypot(x[:, :, None] - pa[None, None, :, 0], y[:, :, None] - pa[None, None, :, 1]) <= inlier_m
            near &= ok_pt[None]
            score += np.minimum(near.any(axis=2).sum(axis=1), near.any(axis=1).sum(axis=1))
        if len(wa) and len(wb):
            phi = wb[None, :, 1] + h[:, 2:3]
            rho = wb[None, :, 0] + np.cos(phi) * h[:, 0:1] + np.sin(phi) * h[:, 1:2]
            d = model("plane").difference(np.stack([rho, phi], axis=-1)[:, :, None, :], wa[None, None, :, :])
            drho, dphi = d[..., 0], d[..., 1]                  # the same line either way round
            near = (np.abs(drho) <= inlier_m) & (np.abs(dphi) <= inlier_rad) & ok_w[None]
            score += np.minimum(near.any(axis=2).sum(axis=1), near.any(axis=1).sum(axis=1))
        out[lo:lo + chunk] = score
    return out


def _residual(la: LandmarkEstimate, lb: LandmarkEstimate, pose, pose_covariance=None):
    """lb moved by pose, minus la (2,), in the model's difference; its covariance (2, 2) (la's,
    lb's moved, and the pose's when given); and d residual / d pose (2, 3)."""
    m = model(la.type)
    mean, cov = _moved(lb, pose)
    if is_wall(la.type):
        mean, cov = _WALL.aligned(mean, cov, la.mean)
    r = m.difference(mean, la.mean)
    j = _pose_jacobian(lb, pose, la.mean)
    s = la.covariance + cov
    if pose_covariance is not None:
        s = s + j @ pose_covariance @ j.T
    return r, s, j


def _euclidean(la: LandmarkEstimate, lb: LandmarkEstimate, pose) -> tuple[float, float]:
    """(distance m, angle rad) of lb moved by pose from la: a point's distance, or a wall's
    rho and phi differences."""
    mean, _ = _moved(lb, pose)
    if is_wall(la.type):
        d = _WALL.difference(mean, la.mean)
        return abs(float(d[0])), abs(float(d[1]))
    return float(np.hypot(*(mean - la.mean))), 0.0


def _pairs_within(a, b, pose, inlier_m, inlier_rad) -> list[tuple[int, int]]:
    """One-to-one pairs (index in a, index in b) of compatible landmarks within the scoring's
    tolerances under pose, nearest first (the Hungarian assignment on the distances)."""
    d = np.full((len(b), len(a)), np.inf)
    for j, lb in enumerate(b):
        for i, la in enumerate(a):
            if la.type in compatible(lb.type) and is_wall(la.type) == is_wall(lb.type):
                dist, ang = _euclidean(la, lb, pose)
                if dist <= inlier_m and ang <= inlier_rad:
                    d[j, i] = dist / inlier_m + ang / max(inlier_rad, 1e-12)
    cols, _ = assign(d, gate=2.0, new_gate=2.0)
    return [(i, j) for j, i in enumerate(cols) if i is not None]


def _pairs_gated(a, b, pose, pose_covariance, gate) -> list[tuple[int, int]]:
    """One-to-one pairs of compatible landmarks within the Mahalanobis gate under pose."""
    d2 = np.full((len(b), len(a)), np.inf)
    for j, lb in enumerate(b):
        for i, la in enumerate(a):
            if la.type in compatible(lb.type):
                r, s, _ = _residual(la, lb, pose, pose_covariance)
                d2[j, i] = float(r @ np.linalg.solve(s, r))
    cols, _ = assign(d2, gate=gate, new_gate=gate)
    return [(i, j) for j, i in enumerate(cols) if i is not None]


def _solve(a, b, pairs, pose, iterations: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """The pose minimising the pairs' squared Mahalanobis residuals (Gauss-Newton from
    ``pose``) and its information matrix (3, 3)."""
    pose = np.asarray(pose, dtype=float).copy()
    info = np.zeros((3, 3))
    for _ in range(iterations):
        info, grad = np.zeros((3, 3)), np.zeros(3)
        for i, j in pairs:
            r, s, jac = _residual(a[i], b[j], pose)
            w = np.linalg.inv(s)
            info += jac.T @ w @ jac
            grad += jac.T @ w @ r
        if np.linalg.cond(info) > 1e12:
            return pose, info
        step = -np.linalg.solve(info, grad)
        pose = pose + step
        pose[2] = wrap(pose[2])
        if np.all(np.abs(step) < [1e-7, 1e-7, 1e-8]):
            break
    return pose, info


def align(a: list[LandmarkEstimate], b: list[LandmarkEstimate], *, pair_tol_m: float = 0.05,
          inlier_m: float = 0.1, inlier_deg: float = 5.0, min_separation_m: float = 0.3,
          gate: float = GATE, min_inliers: int = 4, max_hypotheses: int = 50000, seed: int = 0,
          names: tuple[str, str] = ("map a", "map b")) -> Alignment:
    """The transform of map b's frame in map a's (see the module's docstring).

    a, b : landmarks in their own frames. pair_tol_m : how much two points' distance apart
    may differ between the maps for a pair hypothesis; inlier_m, inlier_deg : a hypothesis'
    scoring tolerances; min_separation_m : the shortest pair of a's points that makes a
    hypothesis; gate : the chi-square gate of the refined inliers; min_inliers : the fewest
    shared landmarks to accept. ``names`` name the maps in errors.
    """
    na, nb = names
    for name, lms in ((na, a), (nb, b)):
        if not lms:
            raise AlignmentError(f"{name} has no landmarks: nothing to align")
    pa_i, wa_i = _split(a)
    pb_i, wb_i = _split(b)
    if (len(pa_i) < 2 and not (len(pa_i) and len(wa_i))) or (len(pb_i) < 2 and not (len(pb_i) and len(wb_i))):
        few = na if (len(pa_i) < 2 and not (len(pa_i) and len(wa_i))) else nb
        n_pts, n_walls = (len(pa_i), len(wa_i)) if few == na else (len(pb_i), len(wb_i))
        raise AlignmentError(f"{few} has {n_pts} point landmark(s) and {n_walls} wall(s): an alignment needs two "
                             "points, or a point and a wall, in each map")
    pa = np.array([a[i].mean for i in pa_i]).reshape(-1, 2)
    pb = np.array([b[j].mean for j in pb_i]).reshape(-1, 2)
    wa = np.array([a[i].mean for i in wa_i]).reshape(-1, 2)
    wb = np.array([b[j].mean for j in wb_i]).reshape(-1, 2)
    ok_pt = _compatible_matrix([b[j].type for j in pb_i], [a[i].type for i in pa_i])
    ok_w = np.ones((len(wb_i), len(wa_i)), dtype=bool)
    inlier_rad = math.radians(inlier_deg)
    hyp = _hypotheses(pa, pb, ok_pt, wa, wb, pair_tol_m, min_separation_m, math.radians(0.5))
    if len(hyp) > max_hypotheses:
        hyp = hyp[np.random.default_rng(seed).choice(len(hyp), max_hypotheses, replace=False)]
    if not len(hyp):
        raise AlignmentError(f"{na} and {nb}: no pair of point landmarks is the same distance apart in both "
                             f"(within {pair_tol_m * 100:g} cm): nothing shared to align on")
    scores = _scores(hyp, pa, pb, ok_pt, wa, wb, ok_w, inlier_m, inlier_rad)
    order = np.argsort(-scores, kind="stable")
    best = hyp[order[0]]
    pairs = _pairs_within(a, b, best, inlier_m, inlier_rad)
    pose, info = _solve(a, b, pairs, best)
    for _ in range(10):
        if np.linalg.cond(info) > 1e12:
            break
        cov = np.linalg.inv(info)
        again = _pairs_gated(a, b, pose, cov, gate)
        if sorted(again) == sorted(pairs) or len(again) < 2:
            break
        pairs = again
        pose, info = _solve(a, b, pairs, pose)
    if len(pairs) < min_inliers:
        raise AlignmentError(f"{na} and {nb}: the best transform explains {len(pairs)} shared landmark(s), fewer than "
                             f"{min_inliers}: not enough shared structure to align on")
    if np.linalg.cond(info) > 1e12:
        raise AlignmentError(f"{na} and {nb}: the {len(pairs)} shared landmarks (parallel walls?) do not fix the "
                             "transform")
    # another transform: one that puts some landmark of b elsewhere (by what it does to b's
    # landmarks, not by its numbers, which depend on where b's origin is)
    where = np.array([_seen_point(lm) for lm in b])
    at = where @ _rot(float(pose[2])).T + pose[:2]
    c, s = np.cos(hyp[:, 2:3]), np.sin(hyp[:, 2:3])
    dx = c * where[None, :, 0] - s * where[None, :, 1] + hyp[:, 0:1] - at[None, :, 0]
    dy = s * where[None, :, 0] + c * where[None, :, 1] + hyp[:, 1:2] - at[None, :, 1]
    far = (np.hypot(dx, dy).max(axis=1) > 2 * inlier_m) | (np.abs(wrap(hyp[:, 2] - pose[2])) > inlier_rad)
    runner_up = int(scores[far].max()) if far.any() else 0
    score = int(scores[order[0]])
    if runner_up >= score:
        other = hyp[far][int(np.argmax(scores[far]))]
        raise AlignmentError(f"{na} and {nb}: ambiguous: transforms ({_pose_text(pose)}) and ({_pose_text(other)}) "
                             f"each explain {score} landmarks")
    return Alignment(pose, np.linalg.inv(info), len(pairs), tuple(sorted(pairs)), len(hyp), score, runner_up)


def _seen_point(lm: LandmarkEstimate) -> np.ndarray:
    """A point (2,) of the landmark where it was seen: a wall's middle, the foot of its normal
    from the origin when it has no extent."""
    if is_wall(lm.type) and lm.extent_m is not None:
        return _on_line(lm.mean, [0.5 * (lm.extent_m[0] + lm.extent_m[1])])[0]
    return model(lm.type).anchor(lm.mean)


def _pose_text(pose) -> str:
    return f"{pose[0]:+.3f} m, {pose[1]:+.3f} m, {math.degrees(pose[2]):+.2f} deg"


# ---- fusion ---------------------------------------------------------------------------------

def _with_feet(lm: LandmarkEstimate) -> LandmarkEstimate:
    """A copy, a wall's feet being its extent's ends when it has none (a map file keeps only
    the extent), so that cleaning can join walls."""
    if is_wall(lm.type) and lm.feet_m is None and lm.extent_m is not None:
        return dataclasses.replace(lm, feet_m=np.array(lm.extent_m, dtype=float))
    return dataclasses.replace(lm)


def _fused(la: LandmarkEstimate, lb: LandmarkEstimate) -> LandmarkEstimate:
    """The information-weighted fusion of la and lb (the same landmark, one frame)."""
    m = model(la.type)
    mb, pb = lb.mean, lb.covariance
    if is_wall(la.type):
        mb, pb = _WALL.aligned(mb, pb, la.mean)
    gain = la.covariance @ np.linalg.inv(la.covariance + pb)
    mean = la.mean + gain @ m.difference(mb, la.mean)
    cov = la.covariance - gain @ la.covariance
    mean, cov = m.canonical(mean, 0.5 * (cov + cov.T))
    kind, radius = (la.type, la.radius_m) if la.sightings >= lb.sightings else (lb.type, lb.radius_m)
    extent, feet = None, None
    if is_wall(la.type):       # both walls' ends and feet, carried onto the fused line
        ends, along = [], []
        for lm in (la, lb):
            for vals, acc in ((lm.extent_m, ends), (lm.feet_m, along)):
                if vals is not None and len(vals):
                    acc.append(_along(_on_line(lm.mean, np.asarray(vals, dtype=float)), mean))
        if ends:
            ends = np.concatenate(ends)
            extent = (float(ends.min()), float(ends.max()))
        feet = np.concatenate(along) if along else None
    post = la.type_posterior
    if la.type_posterior is not None and lb.type_posterior is not None:
        post = np.asarray(la.type_posterior, float) * np.asarray(lb.type_posterior, float)
        post = post / post.sum() if post.sum() > 0 else None
    elif post is None:
        post = lb.type_posterior
    return dataclasses.replace(la, type=kind, mean=mean, covariance=cov, sightings=la.sightings + lb.sightings,
                               confirmed=True, extent_m=extent, radius_m=radius or la.radius_m or lb.radius_m,
                               type_posterior=post, feet_m=feet)


def fuse(a: list[LandmarkEstimate], b_in_a: list[LandmarkEstimate], gate: float = GATE, new_gate: float = NEW_GATE,
         cleaning: Cleaning = Cleaning()) -> tuple[list[LandmarkEstimate], Fusion]:
    """Map a with map b (already in a's frame, e.g. by :func:`transform_map` with the
    transform's covariance) fused in: the confirmed landmarks of the cleaned result (a's ids
    kept, b's new landmarks numbered after a's highest) and what was done. Nothing of the
    inputs is changed."""
    a = [_with_feet(lm) for lm in a]
    b = [_with_feet(lm) for lm in b_in_a]
    d2 = np.full((len(b), len(a)), np.inf)
    for j, lb in enumerate(b):
        for i, la in enumerate(a):
            if la.type in compatible(lb.type):
                r, s, _ = _residual(la, lb, (0.0, 0.0, 0.0))
                d2[j, i] = float(r @ np.linalg.solve(s, r))
    cols, kinds = assign(d2, gate, new_gate) if len(b) else ([], [])
    out = list(a)
    next_id = max((int(lm.id) for lm in a), default=-1) + 1
    for lb, i, kind in zip(b, cols, kinds):
        if kind == "matched":
            out[i] = _fused(out[i], lb)
        elif kind == "new":
            out.append(dataclasses.replace(lb, id=next_id, confirmed=True))
            next_id += 1
    cleaned = clean(out, new_gate, cleaning)
    kept = [lm for lm in cleaned if lm.confirmed]
    return kept, Fusion(kinds.count("matched"), kinds.count("new"), kinds.count("unused"), len(cleaned) - len(kept),
                        len(kept), tuple((i, j) for j, i in enumerate(cols) if i is not None))


def merge(maps: list[list[LandmarkEstimate]], names: list[str] | None = None, gate: float = GATE,
          new_gate: float = NEW_GATE, cleaning: Cleaning = Cleaning(),
          **align_settings) -> tuple[list[LandmarkEstimate], list[MapMerge]]:
    """Two or more maps merged into the first's frame: each aligned (:func:`align`, with
    ``align_settings``) against the map merged before it and fused in (:func:`fuse`). Returns
    the merged landmarks and, per map after the first, what its merge did. ``names`` name the
    maps in errors (default "map 1", "map 2", ...)."""
    if len(maps) < 2:
        raise ValueError(f"a merge needs two maps or more, got {len(maps)}")
    names = list(names) if names is not None else [f"map {k + 1}" for k in range(len(maps))]
    merged = [_with_feet(lm) for lm in maps[0]]
    done = names[0]
    reports = []
    for k in range(1, len(maps)):
        al = align(merged, maps[k], gate=gate, names=(done, names[k]), **align_settings)
        merged, fusion = fuse(merged, transform_map(maps[k], al.pose, al.covariance), gate, new_gate, cleaning)
        reports.append(MapMerge(names[k], al, fusion))
        done = f"the merge of {', '.join(names[:k + 1])}"
    return merged, reports

