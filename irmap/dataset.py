"""Scan datasets: many scans on one angle grid, with their ground truth when known.

On disk a dataset is two files side by side (``docs/formats.md`` is the specification):
``NAME.npz`` holds the arrays, ``NAME.json`` the metadata. Simulated protocols write it, a
real capture (`irmap calibrate`, from a serial rig) writes it, and classification
reads it.

Arrays (SI units, rows are scans):

- ``scan_angle_rad`` : (p,) table angles, strictly increasing, counter-clockwise
- ``intensity_v`` : (n, s, p) mean reading of each sensor at each position
- ``intensity_std_v`` : (n, s, p) optional, standard deviation of the samples averaged
- ``truth_type`` : (n,) ``plane|corner|edge|cylinder``, or ``""`` when unknown
- ``truth_range_m`` : (n,) NaN when unknown; ``truth_azimuth_rad`` : (n,) NaN when unknown
- ``truth_reflectivity`` : (n,) optional, the target's reflectivity relative to the reference
- ``truth_orientation_rad`` : (n,) optional, how far a corner or an edge is turned about its
  vertex, counter-clockwise, from facing the table along its bisector (0: not turned)
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from irmap_robot.world import TARGET_TYPES

__all__ = ["ScanSet", "DatasetError", "save", "load", "FORMAT_NAME", "FORMAT_VERSION"]

FORMAT_NAME = "irmap-scanset"
FORMAT_VERSION = 1


MAX_ARRAY_BYTES = 2 ** 31     # 2 GiB of arrays at most (a quarter of a million two-sensor scans of 500)
_ARRAYS = ("scan_angle_rad", "intensity_v", "intensity_std_v", "truth_type", "truth_range_m", "truth_azimuth_rad",
           "truth_reflectivity", "truth_orientation_rad")


class DatasetError(ValueError):
    """A dataset file is missing, corrupt or inconsistent."""


@dataclass(frozen=True)
class ScanSet:
    """Scans on one grid. Shapes: n scans, s sensors (1 or 2), p table positions."""

    scan_angle_rad: np.ndarray
    intensity_v: np.ndarray
    truth_type: np.ndarray
    truth_range_m: np.ndarray
    truth_azimuth_rad: np.ndarray
    sensor_names: tuple[str, ...] = ("centre",)
    separation_m: float = 0.0
    intensity_std_v: np.ndarray | None = None
    truth_reflectivity: np.ndarray | None = None
    meta: dict = field(default_factory=dict)
    source: str = ""               # the file it was read from, for messages (not stored)
    truth_orientation_rad: np.ndarray | None = None     # last: the fields before it stay positional

    def __post_init__(self):
        _check(self, "ScanSet")

    @property
    def n_scans(self) -> int:
        return self.intensity_v.shape[0]

    @property
    def n_sensors(self) -> int:
        return self.intensity_v.shape[1]

    def select(self, index) -> "ScanSet":
        """The scans at ``index`` (a slice, mask or integer array), as a new set."""
        idx = np.arange(self.n_scans)[index]

        def pick(a):
            return None if a is None else a[idx]

        return ScanSet(self.scan_angle_rad, self.intensity_v[idx], self.truth_type[idx],
                       self.truth_range_m[idx], self.truth_azimuth_rad[idx], self.sensor_names,
                       self.separation_m, pick(self.intensity_std_v), pick(self.truth_reflectivity),
                       dict(self.meta), self.source, pick(self.truth_orientation_rad))


_OPTIONAL = ("intensity_std_v", "truth_reflectivity", "truth_orientation_rad")   # arrays a dataset may lack


_FLOATS = ("scan_angle_rad", "intensity_v", "intensity_std_v")          # real floats: radians, volts
_NUMBERS = ("truth_range_m", "truth_azimuth_rad", "truth_reflectivity", "truth_orientation_rad")


def _check_dtype(where: str, name: str, v) -> None:
    """A DatasetError naming ``name`` unless the array ``v`` holds what the format says:
    real floats for the angles and readings (volts, so not integer millivolts or ADC counts),
    real numbers for the truth, text for ``truth_type``."""
    if v is None:
        return
    v = np.asarray(v)
    kind = v.dtype
    if v.size == 0:                    # an empty array's dtype says nothing
        return
    if name == "truth_type":
        if kind.kind not in "US":
            raise DatasetError(f"{where}: truth_type must hold text labels, got dtype {kind}")
        return
    if kind.kind == "c":
        raise DatasetError(f"{where}: {name} must hold real numbers, got complex values (dtype {kind})")
    if name in _FLOATS:
        unit = "volts" if name.startswith("intensity") else "radians"
        if kind.kind in "iu":
            raise DatasetError(f"{where}: {name} must hold floats in {unit}, got integers (dtype {kind}: "
                               f"{'millivolts or ADC counts? ' if unit == 'volts' else ''}convert them to {unit})")
        if kind.kind != "f":
            raise DatasetError(f"{where}: {name} must hold floats in {unit}, got dtype {kind}")
    elif kind.kind not in "fiu":
        raise DatasetError(f"{where}: {name} must hold numbers, got dtype {kind}")


def _check(ds: ScanSet, where: str) -> None:
    for name in (*_FLOATS, *_NUMBERS, "truth_type"):
        _check_dtype(where, name, getattr(ds, name))
    a = np.asarray(ds.scan_angle_rad)
    x = np.asarray(ds.intensity_v)
    if a.ndim != 1 or a.size < 3:
        raise DatasetError(f"{where}: scan_angle_rad must be a 1-D grid of at least 3 angles, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise DatasetError(f"{where}: scan_angle_rad[{int(np.argmin(np.isfinite(a)))}] is not finite")
    if np.any(np.diff(a) <= 0):
        raise DatasetError(f"{where}: scan_angle_rad must be strictly increasing (fails at index {int(np.argmax(np.diff(a) <= 0)) + 1})")
    if x.ndim != 3 or x.shape[2] != a.size or x.shape[1] not in (1, 2):
        raise DatasetError(f"{where}: intensity_v must have shape (n_scans, 1 or 2 sensors, {a.size}), got {x.shape}")
    if x.shape[0] == 0:
        raise DatasetError(f"{where}: holds no scans")
    bad = ~np.isfinite(x)
    if bad.any():
        i, j, k = (int(v[0]) for v in np.nonzero(bad))
        raise DatasetError(f"{where}: intensity_v is not finite at scan {i}, sensor {j}, position {k} "
                           f"({math.degrees(a[k]):.2f} deg)")
    n = x.shape[0]
    for name in ("truth_type", "truth_range_m", "truth_azimuth_rad"):
        v = np.asarray(getattr(ds, name))
        if v.shape != (n,):
            raise DatasetError(f"{where}: {name} must have shape ({n},), got {v.shape}")
    for name in _OPTIONAL:
        v = getattr(ds, name)
        want = x.shape if name == "intensity_std_v" else (n,)
        if v is None:
            continue
        v = np.asarray(v)
        if v.shape != want:
            raise DatasetError(f"{where}: {name} must have shape {want}, got {v.shape}")
        if name == "truth_orientation_rad":
            if not np.issubdtype(v.dtype, np.number):
                raise DatasetError(f"{where}: {name} must hold numbers, got dtype {v.dtype}")
            if not np.all(np.isfinite(v)):
                raise DatasetError(f"{where}: {name} is not finite at scan {int(np.argmin(np.isfinite(v)))}")
    labels = set(np.unique(np.asarray(ds.truth_type)).tolist()) - set(TARGET_TYPES) - {""}
    if labels:
        raise DatasetError(f"{where}: truth_type holds unknown label {sorted(labels)[0]!r} "
                           f"(expected {', '.join(TARGET_TYPES)} or empty)")
    if len(ds.sensor_names) != x.shape[1]:
        raise DatasetError(f"{where}: {x.shape[1]} sensors but sensor_names {list(ds.sensor_names)}")
    r = np.asarray(ds.truth_range_m, dtype=float)
    if np.any(r[np.isfinite(r)] <= 0):
        raise DatasetError(f"{where}: truth_range_m must be positive (scan {int(np.argmax(r <= 0))})")


def _paths(path: str | Path) -> tuple[Path, Path]:
    p = Path(path)
    stem = p.with_suffix("") if p.suffix in (".npz", ".json") else p
    # appended, not replaced: a dot inside the name (site.v2, r2.5cm) stays in it
    return stem.with_name(stem.name + ".npz"), stem.with_name(stem.name + ".json")


def save(ds: ScanSet, path: str | Path) -> Path:
    """Write ``NAME.npz`` and ``NAME.json`` (each atomically); return the .npz path."""
    npz, sidecar = _paths(path)
    npz.parent.mkdir(parents=True, exist_ok=True)
    arrays = {
        "scan_angle_rad": np.asarray(ds.scan_angle_rad, dtype=float),
        "intensity_v": np.asarray(ds.intensity_v, dtype=float),
        "truth_type": np.asarray(ds.truth_type, dtype="U8"),
        "truth_range_m": np.asarray(ds.truth_range_m, dtype=float),
        "truth_azimuth_rad": np.asarray(ds.truth_azimuth_rad, dtype=float),
    }
    if ds.intensity_std_v is not None:
        arrays["intensity_std_v"] = np.asarray(ds.intensity_std_v, dtype=float)
    if ds.truth_reflectivity is not None:
        arrays["truth_reflectivity"] = np.asarray(ds.truth_reflectivity, dtype=float)
    if ds.truth_orientation_rad is not None:
        arrays["truth_orientation_rad"] = np.asarray(ds.truth_orientation_rad, dtype=float)
    header = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "n_scans": ds.n_scans,
        "n_sensors": ds.n_sensors,
        "n_positions": int(ds.scan_angle_rad.size),
        "sensor_names": list(ds.sensor_names),
        "separation_m": ds.separation_m,
        "units": {"angle": "rad", "range": "m", "intensity": "V"},
        "meta": ds.meta,
    }
    tmp = npz.with_name(npz.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)
    os.replace(tmp, npz)
    tmp = sidecar.with_name(sidecar.name + ".tmp")
    tmp.write_text(json.dumps(header, indent=2, default=_json_default) + "\n", encoding="utf-8")
    os.replace(tmp, sidecar)
    return npz


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def load(path: str | Path) -> ScanSet:
    """Read and validate a dataset from its .npz (or .json, or the shared stem)."""
    npz, sidecar = _paths(path)
    try:
        header = json.loads(sidecar.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DatasetError(f"{sidecar}: missing (a dataset is NAME.npz with NAME.json beside it)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{sidecar}: not a readable JSON sidecar: {exc}") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
        raise DatasetError(f"{sidecar}: not an {FORMAT_NAME} sidecar (format key is {header.get('format') if isinstance(header, dict) else None!r})")
    version = header.get("version")
    if type(version) is not int or version != FORMAT_VERSION:
        raise DatasetError(f"{sidecar}: format version {version!r} is not supported (this irmap reads {FORMAT_VERSION})")
    if not isinstance(header.get("meta", {}), dict):
        raise DatasetError(f"{sidecar}: meta must be a JSON object")
    try:
        with np.load(npz, allow_pickle=False) as z:
            # the arrays' sizes once decompressed, checked before any is read (a small archive
            # may hold a huge one); only the format's arrays are read
            size = sum(i.file_size for i in z.zip.infolist())
            if size > MAX_ARRAY_BYTES:
                raise DatasetError(f"{npz}: its arrays hold {size:,} bytes once decompressed, more than "
                                   f"{MAX_ARRAY_BYTES:,}: not a dataset irmap reads")
            arrays = {k: z[k] for k in z.files if k in _ARRAYS}
    except DatasetError:
        raise
    except FileNotFoundError:
        raise DatasetError(f"{npz}: missing") from None
    except Exception as exc:  # zipfile, pickle and format errors all mean a corrupt file
        raise DatasetError(f"{npz}: corrupt or not an .npz archive ({type(exc).__name__}: {exc})") from None
    for key in ("scan_angle_rad", "intensity_v", "truth_type", "truth_range_m", "truth_azimuth_rad"):
        if key not in arrays:
            raise DatasetError(f"{npz}: array {key!r} is missing")
    names = header.get("sensor_names")
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise DatasetError(f"{sidecar}: sensor_names must be a list of names")
    sep = header.get("separation_m", 0.0)
    if isinstance(sep, bool) or not isinstance(sep, (int, float)) or not 0.0 <= sep <= 10.0:
        raise DatasetError(f"{sidecar}: separation_m must be a distance in metres (0 to 10), got {sep!r}")
    for key in (*_FLOATS, *_NUMBERS, "truth_type"):
        _check_dtype(str(npz), key, arrays.get(key))          # before any conversion hides it
    try:
        ds = ScanSet.__new__(ScanSet)
        fields = dict(
            scan_angle_rad=arrays["scan_angle_rad"].astype(float),
            intensity_v=arrays["intensity_v"].astype(float),
            truth_type=arrays["truth_type"].astype(str),
            truth_range_m=arrays["truth_range_m"].astype(float),
            truth_azimuth_rad=arrays["truth_azimuth_rad"].astype(float),
            sensor_names=tuple(names),
            separation_m=float(sep),
            intensity_std_v=arrays.get("intensity_std_v"),
            truth_reflectivity=arrays.get("truth_reflectivity"),
            truth_orientation_rad=arrays.get("truth_orientation_rad"),
            meta=header.get("meta", {}),
            source=str(npz),
        )
        for k, v in fields.items():
            object.__setattr__(ds, k, v)
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"{npz}: {exc}") from None
    _check(ds, str(npz))
    return ds
