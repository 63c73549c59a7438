"""The 2-D world the sensor scans: walls, polygons (rooms, pillars) and cylinders.

Targets are 120 cm tall and the beam is narrow in elevation, so the scene is a horizontal
cross-section: every surface is a segment or a circle, with a material. Geometry is
described and checked with shapely (a room is a polygon seen from inside, so its 90° vertices
are concave corners; a pillar is a polygon seen from outside, its vertices convex edges), then
flattened into arrays for vectorised ray casting. A ray stops at its nearest hit, which gives
occlusion between objects; surfaces reflect on both sides.

Frames: world coordinates in metres, angles counter-clockwise from +x in radians.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon

from .angles import wrap
from .config import Section, default_config_path, load_yaml
from .material import Material, lookup, materials_from_config

__all__ = ["World", "Hits", "TARGET_TYPES", "TargetSet", "target_world", "load_targets", "load_world",
           "world_from_config"]

TARGET_TYPES = ("plane", "corner", "edge", "cylinder")
_EPS_M = 1e-9
_CHUNK_RAYS = 65536


@dataclass(frozen=True)
class Hits:
    """Where rays stopped; every array has the shape of the rays given.

    distance_m : path length to the hit, ``inf`` for a miss
    cos_incidence : cosine between the ray and the surface normal, 0 for a miss
    material : index into ``World.materials``, -1 for a miss
    surface : which surface was hit (segments first, then circles), -1 for a miss
    """

    distance_m: np.ndarray
    cos_incidence: np.ndarray
    material: np.ndarray
    surface: np.ndarray


@dataclass(frozen=True)
class World:
    """Segments and circles with materials, ready for ray casting.

    seg_start_m, seg_end_m : (s, 2) segment end points, world frame
    seg_material : (s,) material index
    seg_polygon : (s,) index into ``polygons`` of the polygon whose boundary holds the
        segment (its interior on the segment's left), -1 for an open wall
    circle_center_m : (c, 2); circle_radius_m : (c,); circle_material : (c,)
    materials : the materials the indices refer to
    """

    seg_start_m: np.ndarray
    seg_end_m: np.ndarray
    seg_material: np.ndarray
    circle_center_m: np.ndarray
    circle_radius_m: np.ndarray
    circle_material: np.ndarray
    materials: tuple[Material, ...]
    seg_polygon: np.ndarray = None
    polygons: tuple = ()

    # -- construction -------------------------------------------------------------------
    @classmethod
    def from_shapes(cls, shapes: Iterable[tuple[object, Material]]) -> "World":
        """Build from ``(geometry, material)`` pairs.

        A geometry is a shapely ``LineString`` (a wall, open or closed), a ``Polygon``
        (room or pillar: every ring is a reflecting boundary) or a ``Point`` buffered into a
        cylinder by passing ``(Point, radius_m)`` as the geometry.
        """
        materials: list[Material] = []
        index: dict[Material, int] = {}
        starts, ends, seg_mat, seg_poly, centers, radii, circ_mat = [], [], [], [], [], [], []
        polygons = []

        def mat_index(m: Material) -> int:
            if m not in index:
                index[m] = len(materials)
                materials.append(m)
            return index[m]

        for geom, material in shapes:
            k = mat_index(material)
            if isinstance(geom, tuple) and len(geom) == 2 and isinstance(geom[0], Point):
                centre, radius = geom
                if not radius > 0:
                    raise ValueError(f"cylinder radius must be > 0, got {radius}")
                centers.append((centre.x, centre.y))
                radii.append(float(radius))
                circ_mat.append(k)
                continue
            if isinstance(geom, Polygon):
                if not geom.is_valid:
                    raise ValueError(f"invalid polygon: {shapely.is_valid_reason(geom)}")
                geom = shapely.geometry.polygon.orient(geom, sign=1.0)   # interior on the left
                owner = len(polygons)
                polygons.append(geom)
                rings = [geom.exterior, *geom.interiors]
            elif isinstance(geom, LineString):
                if geom.length <= 0:
                    raise ValueError("a wall must have non-zero length")
                owner = -1
                rings = [geom]
            else:
                raise TypeError(f"unsupported geometry {type(geom).__name__}")
            for ring in rings:
                xy = np.asarray(ring.coords, dtype=float)
                for a, b in zip(xy[:-1], xy[1:]):
                    if np.hypot(*(b - a)) > _EPS_M:
                        starts.append(a)
                        ends.append(b)
                        seg_mat.append(k)
                        seg_poly.append(owner)

        def arr(values, shape):
            return np.asarray(values, dtype=float).reshape(shape)

        return cls(
            seg_start_m=arr(starts, (-1, 2)), seg_end_m=arr(ends, (-1, 2)),
            seg_material=np.asarray(seg_mat, dtype=int),
            circle_center_m=arr(centers, (-1, 2)), circle_radius_m=arr(radii, (-1,)),
            circle_material=np.asarray(circ_mat, dtype=int),
            materials=tuple(materials),
            seg_polygon=np.asarray(seg_poly, dtype=int),
            polygons=tuple(polygons),
        )

    def material_table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(diffuse, specular, shininess), each (n_materials + 1,), the last row for a miss."""
        d = np.array([m.diffuse for m in self.materials] + [0.0])
        s = np.array([m.specular for m in self.materials] + [0.0])
        n = np.array([m.shininess for m in self.materials] + [1.0])
        return d, s, n

    # -- ray casting --------------------------------------------------------------------
    @property
    def n_surfaces(self) -> int:
        return self.seg_start_m.shape[0] + self.circle_center_m.shape[0]

    def cast(self, origins_m: np.ndarray, directions_rad: np.ndarray) -> Hits:
        """Nearest hit of each ray: ``origins_m (k, 2)``, ``directions_rad (k,)``."""
        o = np.asarray(origins_m, dtype=float).reshape(-1, 2)
        a = np.asarray(directions_rad, dtype=float).reshape(-1, 1)
        hits = self.cast_fans(o, a)
        return Hits(*(x[:, 0] for x in (hits.distance_m, hits.cos_incidence, hits.material, hits.surface)))

    def cast_fans(self, origins_m: np.ndarray, angles_rad: np.ndarray) -> Hits:
        """Nearest hits of fans of rays that share an origin.

        origins_m : (m, 2) one origin per fan; angles_rad : (m, r) the fan's ray angles.
        Returns arrays of shape (m, r). Fans are processed in chunks; a surface is tested
        only against the chunks whose fans can see it (angular overlap), which keeps the cost
        near the number of surfaces actually in view.
        """
        o = np.asarray(origins_m, dtype=float).reshape(-1, 2)
        ang = np.asarray(angles_rad, dtype=float)
        ang = ang.reshape(o.shape[0], -1)
        m, r = ang.shape
        dist = np.full((m, r), np.inf)
        cos_i = np.zeros((m, r))
        surf = np.full((m, r), -1, dtype=int)
        if self.n_surfaces and m:
            centre, half = self._bearings(o)                          # (m, n_surfaces)
            mid = 0.5 * (ang.max(axis=1) + ang.min(axis=1))
            spread = 0.5 * (ang.max(axis=1) - ang.min(axis=1))
            gap = np.abs(wrap(centre - mid[:, None]))
            visible = gap <= half + spread[:, None] + 1e-9            # (m, n_surfaces)
            self._cull_back_faces(o, visible)
            step = max(1, _CHUNK_RAYS // max(r, 1))
            for lo in range(0, m, step):
                sl = slice(lo, min(m, lo + step))
                cols = np.nonzero(visible[sl].any(axis=0))[0]
                if cols.size:
                    self._cast_block(o[sl], ang[sl], cols, dist[sl], cos_i[sl], surf[sl])
        mat = np.where(surf >= 0, self._surface_material()[np.maximum(surf, 0)], -1)
        return Hits(dist, cos_i, mat, surf)

    def _cull_back_faces(self, o: np.ndarray, visible: np.ndarray) -> None:
        """Drop polygon edges that cannot be a ray's first hit on their polygon.

        A ray from outside a polygon first crosses its boundary inwards, so it meets an edge
        from the edge's exterior side; from inside it meets one from the interior side. An
        edge whose half-plane puts the origin on the other side is never the first hit.
        """
        for k, poly in enumerate(self.polygons):
            segs = np.nonzero(self.seg_polygon == k)[0]
            inside = shapely.contains_xy(poly, o[:, 0], o[:, 1])             # (m,)
            a, e = self.seg_start_m[segs], self.seg_end_m[segs] - self.seg_start_m[segs]
            left = (e[None, :, 0] * (o[:, None, 1] - a[None, :, 1])
                    - e[None, :, 1] * (o[:, None, 0] - a[None, :, 0])) > 0   # origin on interior side
            visible[:, segs] &= left == inside[:, None]

    def _surface_material(self) -> np.ndarray:
        return np.concatenate([self.seg_material, self.circle_material]).astype(int)

    def _bearings(self, o: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Angular centre and half-width of every surface seen from each origin: (m, n)."""
        parts_c, parts_h = [], []
        if self.seg_start_m.shape[0]:
            da = self.seg_start_m[None, :, :] - o[:, None, :]
            db = self.seg_end_m[None, :, :] - o[:, None, :]
            ba = np.arctan2(da[..., 1], da[..., 0])
            span = wrap(np.arctan2(db[..., 1], db[..., 0]) - ba)
            parts_c.append(ba + 0.5 * span)
            parts_h.append(0.5 * np.abs(span))
        if self.circle_center_m.shape[0]:
            dc = self.circle_center_m[None, :, :] - o[:, None, :]
            dn = np.hypot(dc[..., 0], dc[..., 1])
            parts_c.append(np.arctan2(dc[..., 1], dc[..., 0]))
            ratio = np.clip(self.circle_radius_m[None, :] / np.maximum(dn, 1e-12), 0.0, 1.0)
            parts_h.append(np.where(dn > self.circle_radius_m[None, :], np.arcsin(ratio), np.pi))
        return np.concatenate(parts_c, axis=1), np.concatenate(parts_h, axis=1)

    def _cast_block(self, o, ang, cols, dist, cos_i, surf):
        """Test the fans ``o (g, 2)``, ``ang (g, r)`` against the surfaces ``cols``."""
        n_seg = self.seg_start_m.shape[0]
        ux, uy = np.cos(ang)[:, :, None], np.sin(ang)[:, :, None]       # (g, r, 1)
        seg = cols[cols < n_seg]
        if seg.size:
            a, b = self.seg_start_m[seg], self.seg_end_m[seg]
            ex, ey = (b - a)[:, 0], (b - a)[:, 1]                          # (s,)
            ax = a[None, :, 0] - o[:, 0:1]                                 # (g, s)
            ay = a[None, :, 1] - o[:, 1:2]
            tnum = (ax * ey - ay * ex)[:, None, :]                         # (g, 1, s): per fan
            denom = ux * ey - uy * ex                                      # (g, r, s)
            snum = ax[:, None, :] * uy - ay[:, None, :] * ux
            with np.errstate(divide="ignore", invalid="ignore"):
                t = tnum / denom
                sfrac = snum / denom
            t = np.where((t > _EPS_M) & (sfrac >= 0.0) & (sfrac <= 1.0), t, np.inf)
            j = np.argmin(t, axis=2)                                       # (g, r)
            tj = np.take_along_axis(t, j[..., None], axis=2)[..., 0]
            hit = tj < dist
            length = np.hypot(ex, ey)
            c = np.abs(ux[..., 0] * ey[j] - uy[..., 0] * ex[j]) / length[j]
            dist[hit], cos_i[hit], surf[hit] = tj[hit], c[hit], seg[j][hit]
        circ = cols[cols >= n_seg] - n_seg
        if circ.size:
            cx = (self.circle_center_m[circ, 0][None, :] - o[:, 0:1])[:, None, :]   # (g, 1, c)
            cy = (self.circle_center_m[circ, 1][None, :] - o[:, 1:2])[:, None, :]
            rad = self.circle_radius_m[circ]
            bproj = cx * ux + cy * uy
            disc = bproj * bproj - (cx * cx + cy * cy - rad * rad)
            root = np.sqrt(np.clip(disc, 0.0, None))
            t = np.where((disc > 0.0) & (bproj - root > _EPS_M), bproj - root, np.inf)
            j = np.argmin(t, axis=2)
            tj = np.take_along_axis(t, j[..., None], axis=2)[..., 0]
            hit = tj < dist
            c = np.take_along_axis(root, j[..., None], axis=2)[..., 0] / rad[j]
            dist[hit], cos_i[hit], surf[hit] = tj[hit], c[hit], (circ[j] + n_seg)[hit]


# -- the papers' four target primitives ----------------------------------------------------
@dataclass(frozen=True)
class TargetSet:
    """The four primitives: sizes in metres and the material of each.

    plane_width_m, corner_wall_m (each wall), edge_face_m (each face), cylinder_radius_m;
    material : type -> Material; materials : every material the file defines, by name
    """

    plane_width_m: float
    corner_wall_m: float
    edge_face_m: float
    cylinder_radius_m: float
    material: dict[str, Material]
    materials: dict[str, Material]
    source: str = "defaults"


def load_targets(path=None) -> TargetSet:
    """Read a targets YAML (the shipped ``targets.yaml`` when ``path`` is None)."""
    root = load_yaml(path or default_config_path("targets.yaml"))
    materials = materials_from_config(root.section("materials"))
    t = root.section("targets")
    sizes = {}
    material = {}
    for kind, key in (("plane", "width_cm"), ("corner", "wall_length_cm"),
                      ("edge", "face_length_cm"), ("cylinder", "radius_cm")):
        s = t.section(kind)
        sizes[kind] = s.length(key, minimum=0.0, exclusive_minimum=True)
        material[kind] = lookup(materials, s.string("material"), s, "material")
        s.done()
    t.done()
    root.done()
    return TargetSet(sizes["plane"], sizes["corner"], sizes["edge"], sizes["cylinder"],
                     material, materials, source=root._where)


def _rot(v: np.ndarray, angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def target_world(kind: str, range_m: float, azimuth_rad: float, targets: TargetSet,
                 reflectivity: float = 1.0, origin_m: Sequence[float] = (0.0, 0.0),
                 orientation_rad: float = 0.0) -> World:
    """A world holding one primitive, facing ``origin_m`` (the turntable's axis).

    ``reflectivity`` scales the material (1 = as in the targets file). Range conventions
    (also those of the datasets): plane, perpendicular distance; corner, distance to the
    vertex; edge, distance to the apex; cylinder, distance to the nearest point of its
    surface (the axis is one radius farther). ``orientation_rad`` turns a corner or an edge
    about its vertex, counter-clockwise, away from facing the axis along its bisector.
    """
    if kind not in TARGET_TYPES:
        raise ValueError(f"unknown target type {kind!r}; expected one of {', '.join(TARGET_TYPES)}")
    if not (math.isfinite(range_m) and range_m > 0):
        raise ValueError(f"range must be a positive finite number of metres, got {range_m!r}")
    if not math.isfinite(azimuth_rad):
        raise ValueError(f"azimuth must be finite, got {azimuth_rad!r}")
    if not (math.isfinite(reflectivity) and reflectivity > 0):
        raise ValueError(f"reflectivity must be a positive factor, got {reflectivity!r}")
    material = targets.material[kind]
    if reflectivity != 1.0:
        material = material.scaled(reflectivity)
    o = np.asarray(origin_m, dtype=float)
    u = np.array([math.cos(azimuth_rad), math.sin(azimuth_rad)])
    if kind == "plane":
        centre = o + range_m * u
        half = 0.5 * targets.plane_width_m * _rot(u, math.pi / 2)
        geom = LineString([centre - half, centre + half])
    elif kind == "corner":
        v = o + range_m * u
        w = targets.corner_wall_m
        b = _rot(u, orientation_rad)
        geom = LineString([v + w * _rot(-b, math.pi / 4), v, v + w * _rot(-b, -math.pi / 4)])
    elif kind == "edge":
        v = o + range_m * u
        f = targets.edge_face_m
        b = _rot(u, orientation_rad)
        geom = Polygon([v, v + f * _rot(b, -math.pi / 4), v + f * math.sqrt(2) * b, v + f * _rot(b, math.pi / 4)])
    else:
        a = targets.cylinder_radius_m
        geom = (Point(*(o + (range_m + a) * u)), a)
    return World.from_shapes([(geom, material)])


# -- worlds from configuration -------------------------------------------------------------
def world_from_config(section: Section, base_dir=None) -> World:
    """A world from a ``world:`` section: ``room`` (a polygon seen from inside), ``walls``
    (polylines), ``pillars`` (polygons seen from outside) and ``cylinders``; materials
    from ``materials`` or from the targets file named by ``materials_from``."""
    from pathlib import Path

    if section.has("materials"):
        materials = materials_from_config(section.section("materials"))
    else:
        name = section.string("materials_from", "targets.yaml")
        path = Path(base_dir or ".") / name
        if not path.exists():
            path = default_config_path(name)
        materials = load_targets(path).materials
    shapes = []

    def polygon(s: Section, what: str):
        pts = s.points("points_cm", minimum=3)
        poly = Polygon(pts)
        if not poly.is_valid:
            raise s.error("points_cm", f"not a valid {what} polygon: {shapely.is_valid_reason(poly)}")
        return poly

    if section.has("room"):
        s = section.section("room")
        shapes.append((polygon(s, "room"), lookup(materials, s.string("material"), s, "material")))
        s.done()
    for key, kind in (("walls", "wall"), ("pillars", "pillar"), ("cylinders", "cylinder")):
        items = section.raw(key, [])
        if not isinstance(items, list):
            raise section.error(key, f"expected a list of {kind}s")
        for i, item in enumerate(items):
            if not isinstance(item, dict):
                raise section.error(f"{key}[{i}]", f"expected a mapping describing a {kind}")
            s = Section(item, section._where, f"{section._path}.{key}[{i}]" if section._path else f"{key}[{i}]")
            material = lookup(materials, s.string("material"), s, "material")
            if kind == "wall":
                line = LineString(s.points("points_cm", minimum=2))
                if line.length <= 0:
                    raise s.error("points_cm", "a wall needs a non-zero length")
                shapes.append((line, material))
            elif kind == "pillar":
                shapes.append((polygon(s, "pillar"), material))
            else:
                c = s.points_one("centre_cm")
                r = s.length("radius_cm", minimum=0.0, exclusive_minimum=True)
                shapes.append(((Point(*c), r), material))
            s.done()
    section.done()
    if not shapes:
        raise section.error("room", "the world holds nothing")
    return World.from_shapes(shapes)


def load_world(path) -> World:
    """The ``world:`` section of a room config (e.g. ``configs/room.yaml``)."""
    from pathlib import Path

    root = load_yaml(path)
    return world_from_config(root.section("world"), base_dir=Path(path).parent)
