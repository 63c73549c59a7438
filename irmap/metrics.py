"""A session's map against the ground truth: recall, precision, types, errors.

- A true feature is *within reach* when at least ``min_sightings`` of the session's true
  table poses see it in range and in line of sight: a wall when the foot of its normal lies
  on one of its segments no farther than the plane references of its material reach; a
  corner, an edge or a cylinder when it is no farther than its type's references of its
  material (and radius) reach. A surface the references do not know is out of reach.
- A confirmed wall landmark matches the true wall nearest to it within 5 cm and 5°; a
  point landmark (corner, edge, cylinder) the true point nearest to it within 5 cm. A true
  feature matched twice counts once: the second landmark is a duplicate, a false positive,
  as is a landmark that matches nothing (a phantom).
- recall: matched features within reach / features within reach; precision: matching
  landmarks / confirmed landmarks; type accuracy: matches of the right (fused) type.
- Errors of matched landmarks: point RMS (cm), wall rho and phi mean absolute errors, the
  mean landmark NEES (2 dof: 2 expected); and the same errors for single detections, placed
  with the poses the mapper had when they came (what fusion is to beat: the same pose
  knowledge) and with the true poses (the detector's error alone).
- An error with nothing to measure it on (no matched point landmark, no matched wall, no
  matched single detection of that kind) is None, not 0: ``null`` in ``metrics.json`` and
  ``n/a`` in the printed tables (:func:`format_metric`).
"""

from __future__ import annotations

import math

import numpy as np

from irmap_robot.geometry import wrap
from irmap_robot.world import TARGET_TYPES, World

from .landmarks import LandmarkEstimate, is_wall, model
from .truth import Truth, TrueWall

__all__ = ["evaluate", "in_reach", "wall_error", "single_errors", "format_metric"]

_WALL = model("plane")
_MATCH_M = 0.05
_MATCH_PHI_RAD = math.radians(5.0)


def wall_error(rho: float, phi: float, wall: TrueWall) -> tuple[float, float]:
    """(|d rho| m, |d phi| rad) between a line and a true wall, taking (rho, phi) and
    (-rho, phi + pi) as the same line."""
    d = _WALL.difference((rho, phi), (wall.rho_m, wall.phi_rad))
    return float(abs(d[0])), float(abs(d[1]))


def _visible(world: World, origin, target, slack_m: float = 0.01) -> bool:
    d = np.asarray(target) - origin
    dist = float(np.hypot(*d))
    hit = world.cast(np.asarray(origin)[None, :], np.array([math.atan2(d[1], d[0])]))
    return bool(hit.distance_m[0] >= dist - slack_m)


def in_reach(truth: Truth, world: World, table_poses: np.ndarray, reach_m, min_sightings: int) -> dict:
    """Which true features are within reach: {("wall", i) | ("point", i): bool}.
    ``reach_m(type, material, radius_m)``: how far the references of that surface reach (m)."""
    wall_reach = [max((reach_m("plane", m, 0.0) for m in w.materials), default=0.0) for w in truth.walls]
    point_reach = [reach_m(p.type, p.material, p.radius_m) for p in truth.points]
    counts: dict = {}
    for pose in table_poses:
        o = np.asarray(pose[:2], float)
        for i, w in enumerate(truth.walls):
            n = np.array([math.cos(w.phi_rad), math.sin(w.phi_rad)])
            dist = w.rho_m - o @ n
            foot = o + dist * n
            if abs(dist) > wall_reach[i]:
                continue
            on = any(np.dot(foot - a, b - a) >= 0 and np.dot(foot - b, a - b) >= 0 for a, b in w.segments)
            if on and _visible(world, o, foot):
                counts[("wall", i)] = counts.get(("wall", i), 0) + 1
        for i, p in enumerate(truth.points):
            d = p.position_m - o
            dist = float(np.hypot(*d)) - p.radius_m
            if dist > point_reach[i]:
                continue
            target = o + d * (dist / max(dist + p.radius_m, 1e-9))
            if _visible(world, o, target):
                counts[("point", i)] = counts.get(("point", i), 0) + 1
    keys = [("wall", i) for i in range(len(truth.walls))] + [("point", i) for i in range(len(truth.points))]
    return {k: counts.get(k, 0) >= min_sightings for k in keys}


def _fused_type(lm: LandmarkEstimate) -> str:
    if lm.type_posterior is None or lm.type == "point":
        return lm.type
    if is_wall(lm.type):
        return lm.type
    # a point landmark's type among the point types its detections voted for
    p = np.asarray(lm.type_posterior, float).copy()
    p[TARGET_TYPES.index("plane")] = 0.0
    return TARGET_TYPES[int(np.argmax(p))] if p.sum() > 0 else lm.type


def evaluate(landmarks: list[LandmarkEstimate], truth: Truth, reach: dict, final_pose=None, true_final_pose=None,
             single: list | None = None, single_true_pose: list | None = None) -> dict:
    """The metrics of a map (confirmed landmarks). ``reach`` from :func:`in_reach`;
    ``single``: (type, world position (2,) or (rho, phi)) of single detections placed with
    the poses the mapper had, for the single-scan errors (``single_*``) that the fused ones
    are to beat; ``single_true_pose``: the same placed with the true poses, for the
    detector's own error (``single_true_pose_*``)."""
    confirmed = [lm for lm in landmarks if lm.confirmed]
    matched: dict = {}
    tp, point_err, rho_err, phi_err, right_type, nees = 0, [], [], [], 0, []
    for lm in confirmed:
        key, err = None, None
        if is_wall(lm.type):
            best = min(((wall_error(lm.mean[0], lm.mean[1], w), i) for i, w in enumerate(truth.walls)),
                       key=lambda e: e[0][0] + e[0][1], default=None)
            if best and best[0][0] <= _MATCH_M and best[0][1] <= _MATCH_PHI_RAD:
                key, err = ("wall", best[1]), best[0]
        else:
            best = min(((float(np.hypot(*(lm.mean - p.position_m))), i) for i, p in enumerate(truth.points)),
                       default=None)
            if best and best[0] <= _MATCH_M:
                key, err = ("point", best[1]), best[0]
        if key is None or key in matched:
            continue
        matched[key] = lm
        tp += 1
        true_type = "plane" if key[0] == "wall" else truth.points[key[1]].type
        right_type += _fused_type(lm) == true_type
        if key[0] == "wall":
            rho_err.append(err[0])
            phi_err.append(err[1])
            w = truth.walls[key[1]]
            mean, cov = _WALL.aligned(lm.mean, lm.covariance, (w.rho_m, w.phi_rad))
            e = _WALL.difference(mean, (w.rho_m, w.phi_rad))
        else:
            point_err.append(err)
            e = lm.mean - truth.points[key[1]].position_m
            cov = lm.covariance
        if np.linalg.det(cov) > 0:
            nees.append(float(e @ np.linalg.solve(cov, e)))
    wanted = [k for k, ok in reach.items() if ok]
    out = {
        "features_in_reach": len(wanted),
        "landmarks": len(confirmed),
        "recall": (sum(k in matched for k in wanted) / len(wanted)) if wanted else 1.0,
        "precision": (tp / len(confirmed)) if confirmed else 1.0,
        "type_accuracy": (right_type / tp) if tp else 1.0,
        "point_rmse_cm": _scaled(_rms(point_err), _cm),
        "wall_rho_mae_cm": _scaled(_mean(rho_err), _cm),
        "wall_phi_mae_deg": _scaled(_mean(phi_err), math.degrees),
        "missed": sorted(f"{k[0]} {k[1]}" for k in wanted if k not in matched),
        "landmark_nees_mean": float(np.mean(nees)) if nees else None,
    }
    if final_pose is not None and true_final_pose is not None:
        out["final_pose_error_cm"] = float(np.hypot(*(np.asarray(final_pose[:2]) - true_final_pose[:2]))) * 100
        out["final_heading_error_deg"] = abs(math.degrees(wrap(final_pose[2] - true_final_pose[2])))
    for prefix, placed in (("single", single), ("single_true_pose", single_true_pose)):
        if placed is not None:
            point, rho, phi = single_errors(placed, truth)
            out[f"{prefix}_point_rmse_cm"] = _scaled(point, _cm)
            out[f"{prefix}_wall_rho_mae_cm"] = _scaled(rho, _cm)
            out[f"{prefix}_wall_phi_mae_deg"] = _scaled(phi, math.degrees)
    return out


def single_errors(single: list, truth: Truth) -> tuple[float | None, float | None, float | None]:
    """The errors of single detections ``(type, world position (2,) or (rho, phi))`` matched
    to the nearest true feature (as the map's landmarks are): points' RMS (m), walls' mean
    rho (m) and phi (rad) errors; None for a kind with no matched detection."""
    sp, sr, sphi = [], [], []
    for kind, value in single:
        if kind == "plane":
            e = min((wall_error(value[0], value[1], w) for w in truth.walls), key=lambda e: e[0] + e[1],
                    default=(math.inf, math.inf))
            if e[0] <= _MATCH_M and e[1] <= _MATCH_PHI_RAD:
                sr.append(e[0])
                sphi.append(e[1])
        elif kind in TARGET_TYPES:
            e = min((float(np.hypot(*(value - p.position_m))) for p in truth.points), default=math.inf)
            if e <= _MATCH_M:
                sp.append(e)
    return _rms(sp), _mean(sr), _mean(sphi)


def format_metric(value: float | None, unit: str = "", spec: str = ".2f") -> str:
    """A metric as a printed table shows it: the value in ``spec`` and its unit, or ``n/a``
    when it is None (nothing to measure it on).

    >>> format_metric(1.234, "cm"), format_metric(None, "cm"), format_metric(0.5)
    ('1.23 cm', 'n/a', '0.50')
    """
    if value is None:
        return "n/a"
    return f"{value:{spec}} {unit}" if unit else f"{value:{spec}}"


def _rms(v) -> float | None:
    return float(math.sqrt(np.mean(np.square(v)))) if len(v) else None


def _mean(v) -> float | None:
    return float(np.mean(v)) if len(v) else None


def _cm(value_m: float) -> float:
    return value_m * 100


def _scaled(value: float | None, unit) -> float | None:
    """``unit(value)`` (metres to cm, radians to degrees), None staying None."""
    return None if value is None else unit(value)
