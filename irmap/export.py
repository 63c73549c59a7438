"""Feature maps out, for navigation: landmark JSON, GeoJSON, and a ROS 2 nav2 occupancy map.

All three read a list of :class:`~irmap.mapper.LandmarkEstimate` and write files; nothing
here feeds back into mapping.

- **Landmark JSON** (``irmap-feature-map`` version 1): every landmark with its full 2 x 2
  covariance, in the map frame, metres and radians. The other two are views of it.
- **GeoJSON.** Walls become LineStrings over their observed extent, corners and edges
  Points, cylinders Polygons. The coordinates are *local map-frame metres*, not WGS 84 as
  RFC 7946 assumes; the file says so in its ``irmap:frame`` member (nav2's route graphs do
  the same), so GIS tools should not be given it.
- **nav2.** A map_server occupancy map, PGM (P5) plus YAML, trinary: occupied 0, free 254,
  unknown 205, with ``free_thresh`` 0.196 so that unknown cells do not reload as free.
  Walls and cylinders are drawn as occupied; every other cell is unknown, since a feature
  map does not say which space is free.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import shapely
import yaml
from shapely.geometry import LineString, Point, mapping

from .mapper import LandmarkEstimate

_MAX_CELLS = 10 ** 8
MAX_COORDINATE_M = 1e7           # 10,000 km: beyond it a map-frame coordinate is no building's

__all__ = ["wall_endpoints", "to_json", "to_geojson", "occupancy", "write_nav2", "read_nav2", "write_json",
           "check_landmarks", "nav2_paths", "FREE", "OCCUPIED", "UNKNOWN", "MAX_COORDINATE_M"]

FREE, OCCUPIED, UNKNOWN = 254, 0, 205
OCCUPIED_THRESH, FREE_THRESH = 0.65, 0.196
_WALL_HALF_M = 0.1            # a wall seen once has no extent yet: show 10 cm either side


def wall_endpoints(mean, extent_m) -> np.ndarray:
    """(2, 2) end points of a wall (rho, phi) over its extent along the line (world frame).

    The extent is measured along the direction (-sin phi, cos phi) from the foot of the
    normal, as the mapper records it; a wall seen too little spans 20 cm."""
    rho, phi = mean
    foot = rho * np.array([math.cos(phi), math.sin(phi)])      # along-line coordinate 0
    along = np.array([-math.sin(phi), math.cos(phi)])
    lo, hi = extent_m if extent_m else (0.0, 0.0)
    if hi - lo < 2 * _WALL_HALF_M:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - _WALL_HALF_M, mid + _WALL_HALF_M
    return np.array([foot + lo * along, foot + hi * along])


def _geometry(lm: LandmarkEstimate, radius_m: float):
    if lm.type == "plane":
        return LineString(wall_endpoints(lm.mean, lm.extent_m))
    if lm.type == "cylinder":
        r = lm.radius_m if lm.radius_m > 0 else radius_m
        return shapely.geometry.polygon.orient(Point(*lm.mean).buffer(r, quad_segs=8), sign=1.0)
    return Point(*lm.mean)


def to_json(landmarks: list[LandmarkEstimate], radius_m: float = 0.048) -> dict:
    """The landmark map as a JSON-ready dict."""
    out = []
    for lm in landmarks:
        item = {"id": int(lm.id), "type": lm.type, "covariance": np.asarray(lm.covariance).tolist(),
                "sightings": int(lm.sightings)}
        if lm.type == "plane":
            item["line"] = {"rho_m": float(lm.mean[0]), "phi_rad": float(lm.mean[1])}
            item["endpoints_m"] = wall_endpoints(lm.mean, lm.extent_m).tolist()
        else:
            item["position_m"] = [float(v) for v in lm.mean]
            if lm.type == "cylinder":
                item["radius_m"] = float(lm.radius_m if lm.radius_m > 0 else radius_m)
        out.append(item)
    return {"format": "irmap-feature-map", "version": 1, "frame": "map",
            "units": {"length": "m", "angle": "rad"},
            "covariance": "2x2 row-major: (rho, phi) for planes, (x, y) otherwise", "landmarks": out}


def to_geojson(landmarks: list[LandmarkEstimate], radius_m: float = 0.048) -> dict:
    """A GeoJSON FeatureCollection in local map-frame metres."""
    features = []
    for lm in landmarks:
        features.append({"type": "Feature", "id": f"{lm.type}-{lm.id}",
                         "geometry": mapping(_geometry(lm, radius_m)),
                         "properties": {"type": lm.type, "id": int(lm.id), "frame": "map",
                                        "covariance": np.asarray(lm.covariance).tolist()}})
    return {"type": "FeatureCollection",
            "irmap:frame": {"id": "map", "units": "m", "axes": "x, y in the map frame; angles counter-clockwise",
                            "note": "local metric coordinates, not WGS 84 (RFC 7946 section 4)"},
            "features": features}


def occupancy(landmarks: list[LandmarkEstimate], resolution_m: float = 0.05, margin_m: float = 0.5,
              radius_m: float = 0.048) -> tuple[np.ndarray, tuple[float, float]]:
    """Grid (rows from the lowest y; -1 unknown, 100 occupied) and its lower-left origin (m)."""
    if not landmarks:
        raise ValueError("an empty map has no extent")
    shapes = [_geometry(lm, radius_m) for lm in landmarks]
    x0, y0, x1, y1 = shapely.GeometryCollection(shapes).bounds
    x0, y0 = x0 - margin_m, y0 - margin_m
    w = int(math.ceil((x1 + margin_m - x0) / resolution_m))
    h = int(math.ceil((y1 + margin_m - y0) / resolution_m))
    if w * h > _MAX_CELLS:
        raise ValueError(f"a {resolution_m * 100:g} cm grid of a {x1 - x0 + margin_m:.1f} x {y1 - y0 + margin_m:.1f} m "
                         f"map would hold {w * h:.2g} cells (at most {_MAX_CELLS:.0e})")
    grid = np.full((h, w), -1, dtype=np.int8)
    xs = x0 + (np.arange(w) + 0.5) * resolution_m
    ys = y0 + (np.arange(h) + 0.5) * resolution_m
    gx, gy = np.meshgrid(xs, ys)
    solid = shapely.union_all([s.buffer(0.5 * resolution_m) for s in shapes])
    grid[shapely.contains_xy(solid, gx, gy)] = 100
    return grid, (x0, y0)


def check_landmarks(landmarks: list[LandmarkEstimate], where: str) -> None:
    """A DatasetError naming the landmark unless every number a map file would hold is
    finite and every coordinate within :data:`MAX_COORDINATE_M` of the origin."""
    from .dataset import DatasetError

    for i, lm in enumerate(landmarks):
        what = f"{where}: landmarks[{i}] (id {lm.id}, {lm.type})"
        mean = np.asarray(lm.mean, dtype=float)
        cov = np.asarray(lm.covariance, dtype=float)
        extent = np.asarray(lm.extent_m if lm.extent_m else (0.0, 0.0), dtype=float)
        values = {"position": mean, "covariance": cov, "extent": extent, "radius": np.asarray([lm.radius_m], float)}
        for name, v in values.items():
            if not np.all(np.isfinite(v)):
                raise DatasetError(f"{what}: its {name} is not finite")
        if mean.shape != (2,) or cov.shape != (2, 2):
            raise DatasetError(f"{what}: expected a position of 2 numbers and a 2 x 2 covariance")
        far = max(abs(float(mean[0])), float(np.max(np.abs(extent))), abs(lm.radius_m)) if lm.type == "plane" \
            else max(float(np.max(np.abs(mean))), abs(lm.radius_m))
        if far > MAX_COORDINATE_M:
            raise DatasetError(f"{what}: {far:.3g} m from the origin, beyond {MAX_COORDINATE_M:g} m: not a map of a place")


def nav2_paths(path: str | Path) -> tuple[Path, Path]:
    """The image and YAML files of a nav2 map written to ``path``: the YAML is ``path``
    itself when it ends in ``.yaml`` or ``.yml``, else ``path`` + ``.yaml``; the image is
    beside it with ``.pgm`` for that suffix. Every other dot of the name is kept
    (``site.v2.yaml`` gives ``site.v2.pgm``)."""
    path = Path(path)
    if path.suffix.lower() in (".yaml", ".yml"):
        return path.with_name(path.name[: -len(path.suffix)] + ".pgm"), path
    return path.with_name(path.name + ".pgm"), path.with_name(path.name + ".yaml")


def write_nav2(path: str | Path, grid: np.ndarray, resolution_m: float, origin_m) -> tuple[Path, Path]:
    """The image (PGM) and YAML of a nav2 map_server map (trinary), named as
    :func:`nav2_paths` names them; returns both paths."""
    pgm, meta = nav2_paths(path)
    pgm.parent.mkdir(parents=True, exist_ok=True)
    img = np.full(grid.shape, UNKNOWN, dtype=np.uint8)
    img[grid == 0] = FREE
    img[grid >= 100 * OCCUPIED_THRESH] = OCCUPIED
    img = np.flipud(img)                              # image row 0 is the top of the map
    with open(pgm, "wb") as f:
        f.write(b"P5\n%d %d\n255\n" % (img.shape[1], img.shape[0]))
        f.write(img.tobytes())
    doc = {"image": pgm.name, "mode": "trinary", "resolution": float(resolution_m),
           "origin": [float(origin_m[0]), float(origin_m[1]), 0.0], "negate": 0,
           "occupied_thresh": OCCUPIED_THRESH, "free_thresh": FREE_THRESH}
    meta.write_text(yaml.safe_dump(doc, sort_keys=False, default_flow_style=None), encoding="utf-8")
    return pgm, meta


def read_nav2(yaml_path: str | Path) -> tuple[np.ndarray, float, list[float]]:
    """Load a nav2 map the way map_server does (trinary): grid (rows from the lowest y),
    resolution, origin."""
    yaml_path = Path(yaml_path)
    doc = yaml.safe_load(yaml_path.read_text(encoding="utf-8"))
    for key in ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh"):
        if key not in doc:
            raise ValueError(f"{yaml_path}: nav2 map YAML lacks {key!r}")
    data = (yaml_path.parent / doc["image"]).read_bytes()
    parts = data.split(b"\n", 3)
    if parts[0] != b"P5" or parts[2] != b"255":
        raise ValueError(f"{doc['image']}: not an 8-bit binary PGM")
    w, h = (int(v) for v in parts[1].split())
    img = np.frombuffer(parts[3][: w * h], dtype=np.uint8).reshape(h, w)
    shade = img / 255.0
    occ = shade if doc["negate"] else 1.0 - shade
    grid = np.full((h, w), -1, dtype=np.int8)
    grid[occ > doc["occupied_thresh"]] = 100
    grid[occ < doc["free_thresh"]] = 0
    return np.flipud(grid), float(doc["resolution"]), list(doc["origin"])


def write_json(path: str | Path, doc: dict) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return path


def read_json(path: str | Path) -> list[LandmarkEstimate]:
    """Landmarks back from a landmark JSON written by :func:`to_json` (every one confirmed)."""
    from .dataset import DatasetError

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise DatasetError(f"{path}: not JSON ({type(exc).__name__}: {str(exc)[:80]})") from None
    return parse_json(text, str(path))


def parse_json(text: str, path: str) -> list[LandmarkEstimate]:
    """Landmarks from the text of a landmark JSON; ``path`` names it in messages."""
    from .dataset import DatasetError

    try:
        doc = json.loads(text)
    except (ValueError, RecursionError) as exc:       # not JSON, not UTF-8, nested beyond reason
        raise DatasetError(f"{path}: not JSON ({type(exc).__name__}: {str(exc)[:80] or 'nested too deep'})") from None
    if not isinstance(doc, dict) or doc.get("format") != "irmap-feature-map":
        raise DatasetError(f"{path}: not an irmap feature map (format irmap-feature-map)")
    if doc.get("version") != 1:
        raise DatasetError(f"{path}: feature map version {doc.get('version')!r}; this irmap reads 1")
    out = []
    if "landmarks" not in doc:
        raise DatasetError(f"{path}: no landmarks list (an empty map is \"landmarks\": [])")
    items = doc["landmarks"]
    if not isinstance(items, list):
        raise DatasetError(f"{path}: landmarks: expected a list")
    for i, item in enumerate(items):
        try:
            kind = item["type"]
            if kind not in ("plane", "corner", "edge", "cylinder"):
                raise ValueError(f"unknown type {kind!r}")
            if kind == "plane":
                mean = np.array([item["line"]["rho_m"], item["line"]["phi_rad"]], float)
                ends = np.asarray(item["endpoints_m"], float)
                c, s = math.cos(mean[1]), math.sin(mean[1])
                along = sorted(float(-p[0] * s + p[1] * c) for p in ends)
                extent = (along[0], along[1])
            else:
                mean = np.asarray(item["position_m"], float).reshape(2)
                extent = None
            cov = np.asarray(item["covariance"], float).reshape(2, 2)
            radius = float(item.get("radius_m", 0.0))
            ident, seen = item["id"], item.get("sightings", 0)
            if not all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 2 ** 63 for v in (ident, seen)):
                raise ValueError("id and sightings must be non-negative integers")
            out.append(LandmarkEstimate(ident, kind, mean, cov, seen, True, extent, radius))
        except (KeyError, TypeError, ValueError, IndexError, AttributeError, OverflowError) as exc:
            raise DatasetError(f"{path}: landmarks[{i}]: malformed ({exc})") from None
    check_landmarks(out, str(path))
    return out


def write_png(landmarks: list[LandmarkEstimate], path: str | Path, truth=None, poses=None, true_poses=None) -> Path:
    """A picture of the map (see :func:`irmap.figures.map_png`)."""
    from .figures import map_png

    path = Path(path)
    if path.suffix.lower() != ".png":
        path = path.with_name(path.name + ".png")
    return map_png(landmarks, path, truth=truth, poses=poses, true_poses=true_poses)
