"""Map cleaning: from the filter's landmarks to the map shown and exported, as a pure function.

The filter keeps every landmark it made; the map leaves some out (``confirmed = False``):

- two confirmed walls whose lines the new-landmark gate cannot tell apart are one line made
  twice (its sightings straddled the gate): the map keeps the one seen more often, with the
  feet and extent of both. Only lines within ``same_line_m`` and ``same_line_deg`` of each
  other are compared;
- an edge that lies on a confirmed wall's line (within ``on_line_m``), with the wall's feet on
  both sides of it (farther than ``gap_m``, nearer than ``reach_m``): the wall goes on there, so
  what looked like its end was a change of surface (a steel panel turns dark at an oblique
  view), not a convex edge;
- two confirmed points of compatible types within the new-landmark gate of each other, and
  nearer than ``same_point_m``: one landmark made twice; the one seen more often stays;
- a confirmed point inside a confirmed cylinder (its centre nearer to the cylinder's centre
  than the sum of their radii, a corner's or edge's being 0): solids do not overlap, so it is
  the cylinder made twice, whatever the gate says (a wide beam that sees the wall behind a
  table leg from one side reads it 3 cm long there, with a range sigma of 3 mm); the one
  seen more often stays.

The distances are a :class:`Cleaning`, a config's ``mapping.cleaning:`` section
(docs/mapping.md); the gate is the mapper's new-landmark gate (a chi-square value).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from irmap_robot.geometry import wrap

from .landmarks import LandmarkEstimate, compatible, is_wall, model

__all__ = ["Cleaning", "clean", "inside_wall"]


@dataclass(frozen=True)
class Cleaning:
    """The distances of map cleaning (see the module's docstring), in metres and degrees."""

    same_point_m: float = 0.25
    same_line_m: float = 0.05
    same_line_deg: float = 5.0
    on_line_m: float = 0.02
    gap_m: float = 0.05
    reach_m: float = 0.3

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"cleaning.{f.name}: expected a number >= 0, got {v!r}")


def clean(landmarks: list[LandmarkEstimate], new_gate: float, cleaning: Cleaning = Cleaning()) -> list[LandmarkEstimate]:
    """The map: copies of ``landmarks`` (their ``confirmed`` as the filter has it) with the
    rules of the module applied; walls first, since an edge inside a merged wall's feet is
    inside the wall. Nothing of the input is changed."""
    out = [dataclasses.replace(lm) for lm in landmarks]
    _one_line_once(out, new_gate, cleaning)
    walls = [w for w in out if is_wall(w.type) and w.confirmed and w.feet_m is not None and len(w.feet_m)]
    for lm in out:
        if lm.type == "edge" and lm.confirmed and any(inside_wall(lm.mean, w, cleaning) for w in walls):
            lm.confirmed = False
    _one_point_once(out, new_gate, cleaning)
    return out


def _one_point_once(out: list[LandmarkEstimate], new_gate: float, c: Cleaning) -> None:
    points = sorted((lm for lm in out if lm.confirmed and not is_wall(lm.type)), key=lambda lm: -lm.sightings)
    if len(points) < 2:
        return
    xy = np.array([lm.mean for lm in points])
    apart = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    radius = np.array([lm.radius_m if lm.type == "cylinder" else 0.0 for lm in points])
    overlap = (apart < radius[:, None] + radius[None, :]) & ((radius[:, None] > 0) | (radius[None, :] > 0))
    near = apart < c.same_point_m
    for i, a in enumerate(points):
        if any(points[j].confirmed for j in np.nonzero(overlap[i, :i])[0]):
            a.confirmed = False
            continue
        for j in np.nonzero(near[i, :i])[0]:
            b = points[j]
            if b.confirmed and b.type in compatible(a.type):
                d = a.mean - b.mean
                if float(d @ np.linalg.solve(a.covariance + b.covariance, d)) <= new_gate:
                    a.confirmed = False
                    break


def _one_line_once(out: list[LandmarkEstimate], new_gate: float, c: Cleaning) -> None:
    wall = model("plane")
    walls = sorted((lm for lm in out if lm.confirmed and is_wall(lm.type)), key=lambda lm: -lm.sightings)
    for i, b in enumerate(walls):
        for a in walls[:i]:
            if not a.confirmed:
                continue
            mean, cov = wall.aligned(b.mean, b.covariance, a.mean)
            d = wall.difference(mean, a.mean)
            if abs(d[0]) > c.same_line_m or abs(d[1]) > math.radians(c.same_line_deg):
                continue
            if float(d @ np.linalg.solve(a.covariance + cov, d)) <= new_gate:
                b.confirmed = False
                if b.feet_m is not None:
                    flipped = abs(wrap(float(b.mean[1]) - float(a.mean[1]))) > math.pi / 2
                    along = -b.feet_m if flipped else b.feet_m     # written the other way: along turns
                    a.feet_m = along.copy() if a.feet_m is None else np.concatenate([a.feet_m, along])
                    if a.feet_m.size:
                        a.extent_m = (float(a.feet_m.min()), float(a.feet_m.max()))
                break


def inside_wall(p, wall: LandmarkEstimate, c: Cleaning = Cleaning()) -> bool:
    """Whether point p (2,) lies on the wall's line with the wall's feet (positions along the
    line) on both sides of it, more than ``gap_m`` and less than ``reach_m`` away: the wall goes
    on through p."""
    rho, phi = wall.mean
    cs, sn = math.cos(phi), math.sin(phi)
    if abs(p[0] * cs + p[1] * sn - rho) >= c.on_line_m:
        return False
    a = -p[0] * sn + p[1] * cs
    d = wall.feet_m - a
    return bool(np.any((d > c.gap_m) & (d < c.reach_m)) and np.any((d < -c.gap_m) & (d > -c.reach_m)))
