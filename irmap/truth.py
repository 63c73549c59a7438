"""The ground-truth feature map of a simulated world: what a perfect mapper would find.

Walls are lines (collinear segments, such as a panel on a painted wall, are one line);
corners and edges are the 90° vertices of the room and the pillars, told apart by the side
the robot is on (a room's convex vertex is a concave corner to a robot inside it, a pillar's
is a convex edge); cylinders are circles.

>>> from shapely.geometry import Polygon
>>> from irmap_robot.material import Material
>>> from irmap_robot.world import World

from .measurement import flip_line
>>> paint = Material("paint", 1.0, 0.0, 1.0)
>>> t = features(World.from_shapes([(Polygon([(0, 0), (4, 0), (4, 3), (0, 3)]), paint)]), (1.0, 1.0))
>>> len(t.walls), len(t.points), sorted({p.type for p in t.points})
(4, 4, ['corner'])
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from shapely.geometry import Point

from irmap_robot.geometry import wrap
from irmap_robot.world import World

from .measurement import flip_line

__all__ = ["TrueWall", "TruePoint", "Truth", "features", "line_of"]

_SAME_PHI_RAD = math.radians(0.5)
_SAME_RHO_M = 0.01
_RIGHT_ANGLE_TOL_RAD = math.radians(1.0)


@dataclass(frozen=True)
class TrueWall:
    """A wall line x cos(phi) + y sin(phi) = rho (rho >= 0), world frame, the segments
    ((2,), (2,)) lying on it and their material names."""

    rho_m: float
    phi_rad: float
    segments: tuple
    materials: tuple = ()


@dataclass(frozen=True)
class TruePoint:
    """A corner, edge or cylinder: position (2,) in the world frame; radius_m for a cylinder;
    the name of its material."""

    type: str
    position_m: np.ndarray
    radius_m: float = 0.0
    material: str = ""


@dataclass(frozen=True)
class Truth:
    walls: tuple[TrueWall, ...]
    points: tuple[TruePoint, ...]

    def segments(self) -> list[tuple[np.ndarray, np.ndarray]]:
        return [s for w in self.walls for s in w.segments]


def line_of(a, b) -> tuple[float, float]:
    """(rho, phi) of the line through a and b, rho >= 0."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    phi = math.atan2(d[0], -d[1])            # a normal of the segment
    rho = a[0] * math.cos(phi) + a[1] * math.sin(phi)
    if rho < 0:
        rho, phi, _ = flip_line(rho, phi)
    return float(rho), float(wrap(phi))


def features(world: World, free_point) -> Truth:
    """The features of ``world`` as seen from the free space containing ``free_point`` (2,)."""
    walls: list[list] = []
    names = [m.name for m in world.materials]
    for a, b, k in zip(world.seg_start_m, world.seg_end_m, world.seg_material):
        rho, phi = line_of(a, b)
        for w in walls:
            if abs(wrap(w[1] - phi)) < _SAME_PHI_RAD and abs(w[0] - rho) < _SAME_RHO_M:
                w[2].append((a.copy(), b.copy()))
                w[3].append(names[k])
                break
        else:
            walls.append([rho, phi, [(a.copy(), b.copy())], [names[k]]])
    points = []
    here = Point(*free_point)
    for j, poly in enumerate(world.polygons):
        inside = poly.contains(here)
        owner = np.nonzero(world.seg_polygon == j)[0]
        material = names[world.seg_material[owner[0]]] if owner.size else ""
        for ring in [poly.exterior, *poly.interiors]:
            xy = np.asarray(ring.coords)[:-1]
            n = len(xy)
            for i in range(n):
                p, q, r = xy[i - 1], xy[i], xy[(i + 1) % n]
                u, v = q - p, r - q
                turn = math.atan2(u[0] * v[1] - u[1] * v[0], u @ v)     # > 0: convex vertex (interior left)
                if abs(abs(turn) - math.pi / 2) > _RIGHT_ANGLE_TOL_RAD:
                    continue
                convex = turn > 0
                kind = "corner" if convex == inside else "edge"
                points.append(TruePoint(kind, q.copy(), 0.0, material))
    for c, rad, k in zip(world.circle_center_m, world.circle_radius_m, world.circle_material):
        points.append(TruePoint("cylinder", c.copy(), float(rad), names[k]))
    return Truth(tuple(TrueWall(w[0], w[1], tuple(w[2]), tuple(w[3])) for w in walls), tuple(points))
