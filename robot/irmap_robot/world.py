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

from .geometry import wrap
from .config import Section, default_config_path, load_yaml
from .material import Material, lookup, materials_from_config

__all__ = ["World", "Hits", "TARGET_TYPES", "TargetSet", "target_world", "load_targets", "targets_from_section", "load_world",
           "world_from_config"]

TARGET_TYPES = ("plane", "corner", "edge", "cylinder")
_EPS_M = 1e-9
_CHUNK_RAYS = 32768      # rays cast together: the working arrays of a chunk stay in cache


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

    def cast(self, origins_m: np.ndarray, directions_rad: np.ndarray,
             visible: np.ndarray | None = None) -> Hits:
        """Nearest hit of each ray: ``origins_m (k, 2)``, ``directions_rad (k,)``; ``visible``
        (k, n_surfaces) as in :meth:`cast_fans`."""
        o = np.asarray(origins_m, dtype=float).reshape(-1, 2)
        a = np.asarray(directions_rad, dtype=float).reshape(-1, 1)
        hits = self.cast_fans(o, a, visible)
        return Hits(*(x[:, 0] for x in (hits.distance_m, hits.cos_incidence, hits.material, hits.surface)))

    def cast_fans(self, origins_m: np.ndarray, angles_rad: np.ndarray,
                  visible: np.ndarray | None = None) -> Hits:
        """Nearest hits of fans of rays that share an origin.

        origins_m : (m, 2) one origin per fan; angles_rad : (m, r) the fan's ray angles;
        visible : (m, n_surfaces) bool, the surfaces each fan may hit: any superset of those
            its rays do hit gives the same answer. By default :meth:`visible_surfaces` over
            the fan's angular range; a caller casting many fans from the same origins within
            known bounds (the bisection of a beam's boundary) works it out once and passes it.
        Returns arrays of shape (m, r). Fans are cast in chunks of about _CHUNK_RAYS rays, so
        that the working arrays stay in cache, and each fan's rays are tested only against
        its own visible surfaces (:func:`_nearest_segments`, :func:`_nearest_circles`): the
        cost is about rays x surfaces in view, a few of the room's surfaces for a narrow beam.
        """
        o = np.asarray(origins_m, dtype=float).reshape(-1, 2)
        ang = np.asarray(angles_rad, dtype=float)
        ang = ang.reshape(o.shape[0], -1)
        m, r = ang.shape
        if not (self.n_surfaces and m and r):
            miss = np.full((m, r), -1, dtype=int)
            return Hits(np.full((m, r), np.inf), np.zeros((m, r)), miss, miss.copy())
        hits = Hits(np.empty((m, r)), np.empty((m, r)), np.empty((m, r), dtype=int), np.empty((m, r), dtype=int))
        step = max(1, _CHUNK_RAYS // r)
        for lo in range(0, m, step):
            sl = slice(lo, min(m, lo + step))
            if visible is None:
                seen = self.visible_surfaces(o[sl], ang[sl].min(axis=1), ang[sl].max(axis=1))
            else:
                seen = visible[sl]
            self._cast_chunk(o[sl], ang[sl], seen,
                             [x[sl] for x in (hits.distance_m, hits.cos_incidence, hits.material, hits.surface)])
        return hits

    def _cast_chunk(self, o: np.ndarray, ang: np.ndarray, visible: np.ndarray, out: list[np.ndarray]) -> None:
        """Fill ``out``: distance_m, cos_incidence, material, surface (as in :class:`Hits`),
        each (g, r), for the fans ``o (g, 2)``, ``ang (g, r)`` that may hit ``visible (g, n)``.
        Fans that see nothing miss, and are not cast."""
        live = np.flatnonzero(visible.any(axis=1))
        if live.size < o.shape[0]:
            for x, miss in zip(out, (np.inf, 0.0, -1, -1)):
                x.fill(miss)
            if live.size:
                part = [np.empty((live.size, ang.shape[1]), dtype=x.dtype) for x in out]
                self._cast_chunk(o[live], ang[live], visible[live], part)
                for x, y in zip(out, part):
                    x[live] = y
            return
        dist, cos_i, mat, surf = out
        n_seg = self.seg_start_m.shape[0]
        edge_m = self.seg_end_m - self.seg_start_m
        ux, uy = np.cos(ang), np.sin(ang)
        dist.fill(np.inf)
        surf.fill(-1)
        cos_num = np.zeros(ang.shape)                  # cos_incidence times the surface's scale
        if n_seg:
            _nearest_segments(o, ux, uy, visible[:, :n_seg], self.seg_start_m, edge_m, dist, surf, cos_num)
        if self.circle_center_m.shape[0]:
            _nearest_circles(o, ux, uy, visible[:, n_seg:], self.circle_center_m, self.circle_radius_m,
                             n_seg, dist, surf, cos_num)
        # the scale: a segment's length, a circle's radius; 1 for a miss (-1: the last entry)
        scale = np.concatenate([np.hypot(edge_m[:, 0], edge_m[:, 1]), self.circle_radius_m, [1.0]])
        np.divide(np.abs(cos_num), scale[surf], out=cos_i)
        mat[...] = np.append(self._surface_material(), -1)[surf]

    def bearings(self, origins_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Where every surface lies seen from each origin: ``(centre_rad, half_width_rad)``,
        each (m, n_surfaces). A polygon edge that cannot be a first hit from there (see
        :meth:`_cull_back_faces`) gets half-width -inf: no fan sees it."""
        o = np.asarray(origins_m, dtype=float).reshape(-1, 2)
        centre, half = self._bearings(o)
        self._cull_back_faces(o, half)
        return centre, half

    def visible_surfaces(self, origins_m: np.ndarray, lo_rad: np.ndarray, hi_rad: np.ndarray,
                         bearings: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """Which surfaces a ray from each origin with an angle in [lo, hi] may hit first.

        origins_m : (m, 2); lo_rad, hi_rad : (m,) the bounds of each fan;
        bearings : :meth:`bearings` of these origins, when already at hand.
        Returns (m, n_surfaces) bool: the surface lies (within 1e-9 rad) in the fan's
        angular range and, for a polygon edge, faces the origin.
        """
        centre, half = self.bearings(origins_m) if bearings is None else bearings
        mid = 0.5 * (hi_rad + lo_rad)
        spread = 0.5 * (hi_rad - lo_rad)
        gap = np.abs(wrap(centre - mid[:, None]))
        return gap <= half + spread[:, None] + 1e-9

    def _cull_back_faces(self, o: np.ndarray, half: np.ndarray) -> None:
        """Set to -inf the half-width ``half (m, n)`` of polygon edges that cannot be a ray's
        first hit on their polygon.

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
            half[:, segs] = np.where(left == inside[:, None], half[:, segs], -np.inf)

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


# -- ray casting on arrays -----------------------------------------------------------------
# A fan sees a few surfaces, and which ones differs from fan to fan. The fans are sorted by
# how many they see (most first) and their surfaces listed in a ragged table: slot q of that
# table holds the q-th visible surface of every fan that sees more than q, a prefix of the
# sorted fans. One slot is one vectorised step over (fans in the slot, rays): no ray is
# tested against a surface outside its fan's view, and no (fan, ray, surface) array is
# built. The running nearest hit is kept with a strict "<" in ascending surface order,
# segments then circles, so that a tie goes to the lowest surface index.

def _ragged(visible: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ragged table of ``visible (m, n)``.

    Returns ``fans (f,)``: the fans that see something, most surfaces first; ``counts (f,)``:
    how many each sees (non-increasing); ``table (f, counts[0])``: their surface indices in
    ascending order, padded with -1.
    """
    row, col = np.nonzero(visible)
    counts = np.bincount(row, minlength=visible.shape[0])
    fans = np.argsort(-counts, kind="stable")[:np.count_nonzero(counts)]
    table = np.full((visible.shape[0], counts.max(initial=0)), -1)
    table[row, np.arange(row.size) - (np.cumsum(counts) - counts)[row]] = col
    return fans, counts[fans], table[fans]


def _nearest_segments(o, ux, uy, visible, start_m, edge_m, dist, surf, cos_num) -> None:
    """Lower ``dist (m, r)`` to each ray's nearest segment hit, and set its index in
    ``surf (m, r)`` and u x e in ``cos_num (m, r)`` (|u x e| / |e| is the cosine of incidence).

    o : (m, 2) fan origins; ux, uy : (m, r) ray directions; visible : (m, s) bool;
    start_m, edge_m : (s, 2) each segment's start and its vector to the end. A ray at
    ``o + t u`` meets ``start + f edge`` where t = (a x e) / (u x e), f = (a x u) / (u x e)
    with ``a = start - o``; it counts for t > eps and 0 <= f <= 1.
    """
    fans, counts, table = _ragged(visible)
    if not fans.size:
        return
    of, uxf, uyf = o[fans], ux[fans], uy[fans]                      # (f, 2), (f, r)
    best, which, num = dist[fans], surf[fans], cos_num[fans]
    with np.errstate(divide="ignore", invalid="ignore"):
        for q in range(counts[0]):
            n = np.count_nonzero(counts > q)                        # the slot's fans: a prefix
            k = table[:n, q]
            ex, ey = edge_m[k, 0][:, None], edge_m[k, 1][:, None]    # (n, 1)
            ax = start_m[k, 0][:, None] - of[:n, 0:1]
            ay = start_m[k, 1][:, None] - of[:n, 1:2]
            cx, cy = uxf[:n], uyf[:n]                               # (n, r)
            denom = cx * ey - cy * ex
            t = (ax * ey - ay * ex) / denom
            f = (ax * cy - ay * cx) / denom
            closer = (t > _EPS_M) & (f >= 0.0) & (f <= 1.0) & (t < best[:n])
            np.copyto(best[:n], t, where=closer)
            np.copyto(which[:n], k[:, None], where=closer)
            np.copyto(num[:n], denom, where=closer)
    dist[fans], surf[fans], cos_num[fans] = best, which, num


def _nearest_circles(o, ux, uy, visible, centre_m, radius_m, first, dist, surf, cos_num) -> None:
    """As :func:`_nearest_segments` for circles ``centre_m (c, 2)``, ``radius_m (c,)``, circle
    j being surface ``first + j``. A ray meets a circle first at t = b - sqrt(disc), where
    disc = b**2 - |d|**2 + radius**2, b = d . u and ``d = centre - o``, if disc > 0 and
    t > eps; ``cos_num`` takes sqrt(disc) (sqrt(disc) / radius is the cosine of incidence).
    """
    fans, counts, table = _ragged(visible)
    if not fans.size:
        return
    of, uxf, uyf = o[fans], ux[fans], uy[fans]
    best, which, num = dist[fans], surf[fans], cos_num[fans]
    for q in range(counts[0]):
        n = np.count_nonzero(counts > q)
        k = table[:n, q]
        dx = centre_m[k, 0][:, None] - of[:n, 0:1]                  # (n, 1)
        dy = centre_m[k, 1][:, None] - of[:n, 1:2]
        rad = radius_m[k][:, None]
        proj = dx * uxf[:n] + dy * uyf[:n]                          # (n, r)
        disc = proj * proj - (dx * dx + dy * dy - rad * rad)
        root = np.sqrt(np.clip(disc, 0.0, None))
        t = proj - root
        closer = (disc > 0.0) & (t > _EPS_M) & (t < best[:n])
        np.copyto(best[:n], t, where=closer)
        np.copyto(which[:n], k[:, None] + first, where=closer)
        np.copyto(num[:n], root, where=closer)
    dist[fans], surf[fans], cos_num[fans] = best, which, num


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
    return targets_from_section(load_yaml(path or default_config_path("targets.yaml")))


def targets_from_section(root: Section) -> TargetSet:
    """The targets and materials of a targets YAML's top level."""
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
def world_from_config(section: Section, base_dir=None, allowed: dict | None = None) -> World:
    """A world from a ``world:`` section: ``room`` (a polygon seen from inside), ``walls``
    (polylines), ``pillars`` (polygons seen from outside) and ``cylinders``; materials
    from ``materials`` or from the targets file named by ``materials_from`` (next to
    ``base_dir``, else among irmap's defaults). ``allowed``: when given, the only names
    ``materials_from`` may take, each with the file it stands for or its targets already
    read (a replayed log's: ``{"targets.yaml": the TargetSet of its header's targets
    text}``); any other name is refused and nothing else is opened."""
    from pathlib import Path

    if section.has("materials"):
        materials = materials_from_config(section.section("materials"))
    else:
        name = section.raw("materials_from", "targets.yaml")
        if allowed is not None:
            if not isinstance(name, str) or name not in allowed:
                raise section.error("materials_from", f"may only be {', '.join(sorted(allowed))} here (no other "
                                                      f"file is opened), got {name!r}")
            given = allowed[name]
            materials = (given if isinstance(given, TargetSet) else load_targets(Path(given))).materials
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
