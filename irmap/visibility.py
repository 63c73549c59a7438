"""What a sensor at a point should see of a map: lines of sight, and the landmarks in reach.

Two users: the mapper, which drops a saved cylinder that scans should have seen and did not
(the room has changed), and the global search of localisation, which counts against a
candidate pose the landmarks its scans should have seen there and did not (so that two poses
that explain the same detections, in a room with a symmetry, are told apart by what each
should also have seen).

Only the types seen from every side within their reach are expected: cylinders (and generic
points), and a wall whose foot, the point of the line nearest the sensor, lies on its mapped
extent. Corners and edges are seen from some sides only, so their absence says nothing.

Frames: world (map) frame; sensor positions (2,), landmarks as
:class:`irmap.landmarks.LandmarkEstimate` (walls (rho_m, phi_rad), points (x_m, y_m)).

>>> import numpy as np
>>> from irmap.landmarks import LandmarkEstimate
>>> wall = LandmarkEstimate(0, "plane", np.array([1.0, 0.0]), np.eye(2) * 1e-6, 5, True, (-1.0, 1.0))
>>> [float(v) for v in np.concatenate(wall_ends(wall))]
[1.0, -1.0, 1.0, 1.0]
>>> hidden(np.zeros(2), np.array([2.0, 0.0]), [wall], [])
True
>>> hidden(np.zeros(2), np.array([0.5, 0.0]), [wall], [])
False
"""

from __future__ import annotations

import math

import numpy as np

from .landmarks import ALL_ROUND, LandmarkEstimate, is_wall

__all__ = ["wall_ends", "crosses", "hidden", "expected"]


def wall_ends(w: LandmarkEstimate) -> tuple[np.ndarray, np.ndarray]:
    """A wall's ends (2,), (2,) over its observed extent."""
    rho, phi = w.mean
    foot, along = rho * np.array([math.cos(phi), math.sin(phi)]), np.array([-math.sin(phi), math.cos(phi)])
    return foot + w.extent_m[0] * along, foot + w.extent_m[1] * along


def crosses(p, q, a, b) -> bool:
    """Whether segments pq and ab cross (touching ends aside)."""
    def side(u, v, w):
        return (v[0] - u[0]) * (w[1] - u[1]) - (v[1] - u[1]) * (w[0] - u[0])

    return side(p, q, a) * side(p, q, b) < 0 and side(a, b, p) * side(a, b, q) < 0


def hidden(s, p, walls: list[LandmarkEstimate], poles) -> bool:
    """Whether a mapped wall (with an extent) or a cylinder (``poles``: (centre (2,),
    radius_m) pairs) stands between s (2,) and p (2,)."""
    s, p = np.asarray(s, dtype=float), np.asarray(p, dtype=float)
    d = p - s
    for w in walls:
        if w.extent_m and crosses(s, p, *wall_ends(w)):
            return True
    for c, radius in poles:
        t = float(np.clip((c - s) @ d / (d @ d), 0.0, 1.0))
        if t < 1.0 and np.hypot(*(s + t * d - c)) < radius:
            return True
    return False


def expected(s, saved: list[LandmarkEstimate], reach_m: dict, sd_m: float = 0.0) -> list[int]:
    """The indices into ``saved`` of the landmarks a sensor at s (2,) should see: of a type
    seen from every side (or a wall whose foot is on its extent, ``sd_m`` inside either
    end), predicted inside its type's reach (``reach_m``: type -> (nearest, farthest) range)
    with three standard deviations to spare (``sd_m`` and the landmark's own), and with no
    other mapped wall or cylinder in between."""
    s = np.asarray(s, dtype=float)
    walls = [w for w in saved if is_wall(w.type) and w.extent_m]
    poles = [(np.asarray(lm.mean, float), lm.radius_m) for lm in saved if lm.type == "cylinder"]
    out = []
    for j, lm in enumerate(saved):
        if lm.type not in reach_m or not (lm.type in ALL_ROUND or is_wall(lm.type)):
            continue
        near, far = reach_m[lm.type]
        if is_wall(lm.type):
            if not lm.extent_m:
                continue
            rho, phi = (float(v) for v in lm.mean)
            n = np.array([math.cos(phi), math.sin(phi)])
            ahead = rho - float(n @ s)
            target = s + ahead * n                                  # the foot
            along = float(-target[0] * math.sin(phi) + target[1] * math.cos(phi))
            sd = math.hypot(sd_m, math.sqrt(lm.covariance[0, 0]))
            if not lm.extent_m[0] + 3 * sd <= along <= lm.extent_m[1] - 3 * sd:
                continue
            rng = abs(ahead)
            others = [w for w in walls if w is not lm]
            pts = poles
        else:
            target = np.asarray(lm.mean, dtype=float)
            rng = float(np.hypot(*(target - s))) - (lm.radius_m if lm.type == "cylinder" else 0.0)
            sd = math.hypot(sd_m, math.sqrt(np.trace(lm.covariance) / 2))
            others = walls
            pts = [(c, r) for c, r in poles if not np.array_equal(c, target)]
        if not (near <= rng - 3 * sd and rng + 3 * sd <= far):
            continue
        if not hidden(s, target, others, pts):
            out.append(j)
    return out
