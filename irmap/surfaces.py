"""The surfaces a room detector knows: one reference library per surface variant, simulated
from the config's materials or read from the reference datasets a rig's ``irmap calibrate``
wrote, all on the session's window and scan step.

A simulated variant is scanned the papers' way on the session's sensor and targets (and
cached on disk by the hash of everything it depends on). A reference dataset is one surface:
every type at azimuth 0 over its ranges, and, where the dataset holds edges turned off their
bisector (``truth_orientation_rad``), one more variant per turn. A dataset on another grid is
resampled onto the window (linear interpolation; zero beyond its grid, which is allowed only
where its references have fallen to nothing there).

:func:`build_detector` makes the session's :class:`~irmap.detector.Detector` from them;
:func:`embedded` and :func:`from_embedded` carry the datasets in a session log, so that a
replay elsewhere maps with the very same references.
"""

from __future__ import annotations

import base64
import dataclasses
import hashlib
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from irmap_robot.world import TARGET_TYPES

from .config import ReferenceFile, SessionConfig
from .dataset import DatasetError, ScanSet, load, save
from .detector import Detector, Variant
from .protocol import Grid, Lab
from .references import ReferenceLibrary, reading_noise_v

__all__ = ["variant_references", "window_grid", "read_reference_file", "file_variants", "libraries",
           "build_detector", "embedded", "from_embedded", "ReferenceSet", "cylinder_radius"]

MAX_RADIUS_M = 10.0          # a cylinder's radius beyond this is no table leg or pipe


@dataclasses.dataclass(frozen=True)
class ReferenceSet:
    """A reference dataset as a session used it: its surface name, the content hash of its two
    files (sha256 of the .npz bytes, then the .json bytes), the files' bytes (for the log),
    where it was read from (for messages only), its cylinder's radius, and the dataset read
    from those bytes."""

    surface: str
    sha256: str
    npz: bytes
    sidecar: bytes
    path: str
    cylinder_radius_m: float | None
    dataset: ScanSet


def window_grid(cfg: SessionConfig) -> Grid:
    """The detector's window: table angles either side of a return's centre, on the scan's step."""
    step = math.radians(cfg.scan.step_mdeg / 1000.0)
    half = int(round(cfg.window_rad / step))
    return Grid(-half * step, half * step, step)


# -- simulated variants ---------------------------------------------------------------------------
def variant_references(sensor, targets, protocol, variant: Variant, window: Grid, n_sensors: int, seed: int,
                       base: ScanSet | None = None) -> ScanSet:
    """Reference scans of the four types made of ``variant``, simulated on the table angles
    ``window`` (for an oriented variant, ``base``'s, the unturned variant's, with its edges
    turned by the orientation, on the same ranges)."""
    from irmap_robot.simulator import Simulator
    from irmap_robot.world import target_world

    if variant.material not in targets.materials:
        raise KeyError(variant.material)
    m = targets.materials[variant.material]
    t = dataclasses.replace(targets, material={k: m for k in TARGET_TYPES},
                            cylinder_radius_m=variant.cylinder_radius_m)
    p = dataclasses.replace(protocol, grid_single=window, grid_dual=window)
    refs = base if base is not None else Lab(sensor, t, p).references(n_sensors, seed)
    if not variant.edge_orientation_rad:
        return refs
    rng = np.random.default_rng([seed, 7])
    intensity, std = refs.intensity_v.copy(), refs.intensity_std_v.copy()
    for i in np.nonzero(refs.truth_type == "edge")[0]:
        world = target_world("edge", float(refs.truth_range_m[i]), 0.0, t, orientation_rad=variant.edge_orientation_rad)
        r = Simulator(sensor, world, n_sensors, rng=rng).scan(refs.scan_angle_rad)
        intensity[i], std[i] = r.intensity_v, r.intensity_std_v
    return dataclasses.replace(refs, intensity_v=intensity, intensity_std_v=std,
                               meta={**refs.meta, "edge_orientation_deg": math.degrees(variant.edge_orientation_rad)})


def _cache_dir() -> Path:
    base = os.environ.get("IRMAP_CACHE") or os.path.join(os.environ.get("XDG_CACHE_HOME") or
                                                         os.path.join(Path.home(), ".cache"), "irmap")
    return Path(base)


def _simulated(cfg: SessionConfig, window: Grid, progress=None) -> dict[Variant, ReferenceLibrary]:
    half = (window.n - 1) // 2
    libs: dict[Variant, ReferenceLibrary] = {}
    for i, v in enumerate(cfg.variants):
        key = hashlib.sha256(json.dumps([cfg.files.get("sensor"), cfg.files.get("targets"), cfg.files.get("protocols"),
                                         v.material, v.cylinder_radius_m, v.edge_orientation_rad, half,
                                         window.step_rad, cfg.n_sensors, cfg.reference_seed, 2]).encode()).hexdigest()
        path = _cache_dir() / "references" / f"{key[:24]}.npz"       # a hash, never a name from a config
        refs = None
        if path.exists():
            try:
                refs = load(path)
            except Exception:          # a damaged cache entry is rebuilt
                refs = None
        if refs is None:
            base = next((lib.refs for u, lib in libs.items() if not u.edge_orientation_rad
                         and (u.material, u.cylinder_radius_m) == (v.material, v.cylinder_radius_m)), None)
            refs = variant_references(cfg.sensor, cfg.targets, cfg.protocol, v, window, cfg.n_sensors,
                                      cfg.reference_seed, base if v.edge_orientation_rad else None)
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                save(refs, path)
            except OSError:
                pass
        libs[v] = ReferenceLibrary(refs)
        if progress:
            progress(i + 1, len(cfg.variants), "references")
    return libs


# -- reference datasets ---------------------------------------------------------------------------
def read_reference_file(ref: ReferenceFile) -> ReferenceSet:
    """The dataset ``ref`` names, read and hashed (a :class:`ReferenceSet`); DatasetError
    naming the file when it cannot be read."""
    npz = Path(ref.path)
    if npz.suffix != ".npz":
        npz = npz.with_name(npz.name + ".npz")          # a dot inside the name stays in it
    sidecar = npz.with_name(npz.stem + ".json")
    try:
        a, b = npz.read_bytes(), sidecar.read_bytes()
    except FileNotFoundError as exc:
        raise DatasetError(f"{exc.filename}: no such reference file") from None
    except OSError as exc:
        raise DatasetError(f"{npz}: cannot be read ({exc.strerror})") from None
    ds = load(npz)                                    # validated: shape, finite, labels
    surface = ref.surface or ds.meta.get("surface") or npz.stem
    radius = ref.cylinder_radius_m
    if radius is None and ds.meta.get("cylinder_radius_m") is not None:
        radius = cylinder_radius(ds.meta["cylinder_radius_m"], f"{sidecar}: meta.cylinder_radius_m")
    digest = hashlib.sha256(a + b).hexdigest()
    return ReferenceSet(str(surface), digest, a, b, str(npz), radius, ds)


def cylinder_radius(value, where: str) -> float:
    """``value`` as a cylinder's radius in metres: a number in (0, MAX_RADIUS_M); else
    DatasetError naming ``where``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value < MAX_RADIUS_M:
        raise DatasetError(f"{where}: expected a cylinder's radius in metres, in (0, {MAX_RADIUS_M:g}), got {value!r}")
    return float(value)


def _dataset(npz: bytes, sidecar: bytes, where: str) -> ScanSet:
    """The :class:`ScanSet` of a dataset's two files' bytes, ``where`` naming it in messages."""
    with tempfile.TemporaryDirectory() as tmp:
        stem = Path(tmp) / "references"
        stem.with_suffix(".npz").write_bytes(npz)
        stem.with_suffix(".json").write_bytes(sidecar)
        try:
            ds = load(stem.with_suffix(".npz"))
        except DatasetError as exc:          # named as the user knows it, not by the temporary copy
            message = str(exc)
            for suffix in (".npz", ".json"):
                message = message.replace(str(stem) + suffix, where)
            raise DatasetError(message) from None
    return dataclasses.replace(ds, source=where)


def _resampled(ds: ScanSet, window: Grid, floor_v: float, where: str, window_deg: float) -> ScanSet:
    """``ds`` on the window's angles: linear interpolation, zero beyond its own grid, which
    must then have fallen to ``floor_v`` or below at its ends (else DatasetError: too narrow)."""
    a = window.angles()
    lo, hi = float(ds.scan_angle_rad[0]), float(ds.scan_angle_rad[-1])
    tol = 1e-9
    for side, edge, beyond in (("low", 0, a[0] < lo - tol), ("high", -1, a[-1] > hi + tol)):
        if not beyond:
            continue
        ends = ds.intensity_v[:, :, edge]                    # (n, s)
        i = int(np.argmax(ends.max(axis=1)))
        if float(ends[i].max()) > floor_v:
            raise DatasetError(
                f"{where}: grid too narrow: its {ds.truth_type[i]} at {ds.truth_range_m[i] * 100:.1f} cm still reads "
                f"{float(ends[i].max()):.2f} V at its grid's {side} end ({math.degrees(ds.scan_angle_rad[edge]):+.1f} deg), "
                f"inside the detector's window of +-{window_deg:g} deg (references.window_deg): calibrate with "
                f"--half-width-deg {window_deg:g} or more")
    same = a.size == ds.scan_angle_rad.size and np.allclose(a, ds.scan_angle_rad, atol=1e-9)
    if same:
        return ds

    def on(x):
        flat = x.reshape(-1, x.shape[-1])
        out = np.stack([np.interp(a, ds.scan_angle_rad, row, left=0.0, right=0.0) for row in flat])
        return out.reshape(*x.shape[:-1], a.size)

    return dataclasses.replace(ds, scan_angle_rad=a, intensity_v=on(ds.intensity_v),
                               intensity_std_v=None if ds.intensity_std_v is None else on(ds.intensity_std_v))


def _library(ds: ScanSet, window: Grid, floor_v: float, where: str, window_deg: float) -> ReferenceLibrary:
    """The library of ``ds`` on the window, with the noise of its readings on its own grid."""
    return ReferenceLibrary(_resampled(ds, window, floor_v, where, window_deg), noise_v=reading_noise_v(ds.intensity_v))


def file_variants(rs: ReferenceSet, window: Grid, n_sensors: int, window_deg: float,
                  floor_sigmas: float = 5.0) -> dict[Variant, ReferenceLibrary]:
    """The variants of one reference dataset on the window: the surface unturned (all four
    types), and one edge variant per turn it holds. DatasetError naming the file for a
    dataset that cannot serve this session (its grid may be narrower than the window only
    where its references have fallen to the detector's floor, ``floor_sigmas`` of its noise)."""
    ds = rs.dataset
    where = rs.path
    if ds.n_sensors != n_sensors:
        raise DatasetError(f"{where}: wrong sensors: the references hold {ds.n_sensors} sensor(s), "
                           f"the session's rig {n_sensors}")
    if n_sensors == 2 and not ds.separation_m > 0:
        raise DatasetError(f"{where}: a two-sensor reference set needs separation_m > 0")
    turn = np.zeros(ds.n_scans) if ds.truth_orientation_rad is None else np.asarray(ds.truth_orientation_rad, float)
    plain = ds.select(turn == 0)
    missing = [t for t in TARGET_TYPES if not np.any(plain.truth_type == t)]
    if missing:
        raise DatasetError(f"{where}: missing type: no {missing[0]} reference (a surface needs all of "
                           f"{', '.join(TARGET_TYPES)}, at azimuth 0 and unturned)")
    radius = rs.cylinder_radius_m
    if radius is None:
        raise DatasetError(f"{where}: no cylinder radius: the dataset's meta lacks cylinder_radius_m (calibrate "
                           "with --cylinder-radius-cm, or give cylinder_radius_cm beside its path in references.datasets)")
    # each variant's noise is that of its own references, on the dataset's own grid (resampling changes it)
    floor = floor_sigmas * reading_noise_v(plain.intensity_v)
    out = {Variant(rs.surface, radius): _library(plain, window, floor, where, window_deg)}
    for yaw in sorted(set(turn[turn != 0].tolist())):
        edges = ds.select(turn == yaw)
        if np.any(edges.truth_type != "edge"):
            raise DatasetError(f"{where}: only edges may be turned (truth_orientation_rad), found a "
                               f"{edges.truth_type[edges.truth_type != 'edge'][0]}")
        keep = plain.select(plain.truth_type != "edge")
        merged = ScanSet(plain.scan_angle_rad, np.concatenate([keep.intensity_v, edges.intensity_v]),
                         np.concatenate([keep.truth_type, edges.truth_type]),
                         np.concatenate([keep.truth_range_m, edges.truth_range_m]),
                         np.zeros(keep.n_scans + edges.n_scans), plain.sensor_names, plain.separation_m,
                         None if keep.intensity_std_v is None or edges.intensity_std_v is None
                         else np.concatenate([keep.intensity_std_v, edges.intensity_std_v]),
                         None, {**plain.meta, "edge_orientation_deg": math.degrees(yaw)}, where)
        out[Variant(rs.surface, radius, float(yaw))] = _library(merged, window, floor, where, window_deg)
    return out


def libraries(cfg: SessionConfig, sets: list[ReferenceSet] | None = None, progress=None) -> dict[Variant, ReferenceLibrary]:
    """Every variant's library for the session ``cfg``: its simulated variants, then the
    reference datasets ``sets`` (by default those its config names, read from disk)."""
    window = window_grid(cfg)
    sets = [read_reference_file(r) for r in cfg.datasets] if sets is None else sets
    libs = _simulated(cfg, window, progress)
    for rs in sets:
        for v, lib in file_variants(rs, window, cfg.n_sensors, math.degrees(cfg.window_rad),
                                    cfg.detector.floor_sigmas).items():
            if v in libs:
                raise DatasetError(f"{rs.path}: surface {v.name} is already known (from another dataset or "
                                   "references.variants): give each surface one name")
            libs[v] = lib
    if not libs:
        raise DatasetError(f"{cfg.source}: references: no surface to detect with (give variants, datasets or --refs)")
    seps = {round(float(lib.refs.separation_m), 6) for lib in libs.values() if lib.n_sensors == 2}
    if len(seps) > 1:
        raise DatasetError(f"{cfg.source}: the references disagree on the sensors' separation "
                           f"({', '.join(f'{s * 100:g} cm' for s in sorted(seps))})")
    return libs


def build_detector(cfg: SessionConfig, progress=None, sets: list[ReferenceSet] | None = None) -> Detector:
    """The room detector of a session: its surfaces' libraries (:func:`libraries`), its
    ``detector:`` settings and its covariance factors."""
    return Detector(libraries(cfg, sets, progress), cfg.detector, spread=cfg.sigma_scale)


# -- in a session log -----------------------------------------------------------------------------
def embedded(rs: ReferenceSet) -> dict:
    """A session log's ``references`` record of a reference set: its files' bytes in base64."""
    return {"record": "references", "surface": rs.surface, "sha256": rs.sha256, "name": Path(rs.path).name,
            "cylinder_radius_m": rs.cylinder_radius_m,
            "npz_b64": base64.b64encode(rs.npz).decode("ascii"), "json_b64": base64.b64encode(rs.sidecar).decode("ascii")}


def from_embedded(rec: dict, where: str) -> ReferenceSet:
    """The :class:`ReferenceSet` of a log's ``references`` record, its hash checked."""
    try:
        a = base64.b64decode(rec["npz_b64"], validate=True)
        b = base64.b64decode(rec["json_b64"], validate=True)
        surface, digest = str(rec["surface"]), str(rec["sha256"])
        radius = rec.get("cylinder_radius_m")
        radius = None if radius is None else cylinder_radius(radius, f"{where}: references {surface!r}")
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetError(f"{where}: a references record is damaged ({exc})") from None
    if hashlib.sha256(a + b).hexdigest() != digest:
        raise DatasetError(f"{where}: the references of surface {surface!r} do not match their hash")
    path = f"{where} (references {rec.get('name', surface)!s})"
    return ReferenceSet(surface, digest, a, b, path, radius, _dataset(a, b, path))
