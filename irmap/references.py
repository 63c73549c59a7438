"""A reference library: what a classifier knows, learned from a reference dataset only.

Reference scans are one scan per (type, range) at azimuth 0, on any grid and range step, from
any source (our simulator, another model, a real rig). The library keeps them per type,
sorted by central intensity, so that the candidates for an observed scan are found by a
sorted search whose cost does not grow with the number of references, and it resamples them
onto the grid of the scans to classify.
"""

from __future__ import annotations

from dataclasses import dataclass
import numpy as np

from .dataset import DatasetError, ScanSet
from .detection import TARGET_TYPES
from .features import central, cog, noise_level

__all__ = ["ReferenceLibrary", "TypeReferences", "reading_noise_v"]


@dataclass(frozen=True)
class TypeReferences:
    """One type's references, sorted by increasing range.

    range_m : (k,); scans : (k, s, p) on the library's grid; central_v : (k,) central intensity
    (mean over sensors); centre_rad : (k,) centre angle (mean over sensors); cog_rad : (k,);
    saturated : (k,) bool
    """

    range_m: np.ndarray
    scans: np.ndarray
    central_v: np.ndarray
    centre_rad: np.ndarray
    cog_rad: np.ndarray
    cog_v: np.ndarray
    saturated: np.ndarray


def reading_noise_v(intensity_v: np.ndarray) -> float:
    """The noise of one reading of references ``(n, s, p)``: the median of each row's
    :func:`~irmap.features.noise_level` (rows with none left out; 0 when none has any)."""
    noise = [noise_level(v) for v in intensity_v.reshape(-1, intensity_v.shape[-1])]
    return float(np.median([n for n in noise if n > 0])) if any(n > 0 for n in noise) else 0.0


class ReferenceLibrary:
    """Reference scans of the four types.

    Parameters
    ----------
    refs : the reference dataset; every type must be present with known ranges
    saturation_v : the reading at which the sensor saturates; by default the highest reading
        of the references (a real sensor's references include saturated ones up close)
    noise_v : the noise of one reading; by default estimated from the references themselves
        (give it for references resampled from another grid, whose noise resampling changed)
    """

    def __init__(self, refs: ScanSet, saturation_v: float | None = None, noise_v: float | None = None):
        where = refs.source or refs.meta.get("protocol", "reference set")
        missing = [t for t in TARGET_TYPES if not np.any(refs.truth_type == t)]
        if missing:
            raise DatasetError(f"{where}: the reference set lacks type {missing[0]!r} (it needs all of {', '.join(TARGET_TYPES)})")
        if np.any(~np.isfinite(refs.truth_range_m)):
            raise DatasetError(f"{where}: every reference scan needs its range")
        self.refs = refs
        self.n_sensors = refs.n_sensors
        self.angles_rad = refs.scan_angle_rad
        self.saturation_v = float(refs.intensity_v.max()) if saturation_v is None else float(saturation_v)
        self.noise_v = reading_noise_v(refs.intensity_v) if noise_v is None else float(noise_v)
        self.saturation_tol_v = max(3 * self.noise_v, 1e-3 * self.saturation_v)
        self._by_type = {t: self._build(t, refs.scan_angle_rad, refs.intensity_v) for t in TARGET_TYPES}
        self._grid_cache: dict = {}
        self.derived: dict = {}       # what methods compute from this library, kept with it

    def _build(self, kind: str, angles: np.ndarray, intensity: np.ndarray) -> TypeReferences:
        idx = np.nonzero(self.refs.truth_type == kind)[0]
        idx = idx[np.argsort(self.refs.truth_range_m[idx])]
        scans = intensity[idx]
        cent = [[central(angles, v, self.noise_v) for v in scan] for scan in scans]
        central_v = np.array([np.mean([c.intensity_v for c in cs]) for cs in cent])
        centre = np.array([np.mean([c.angle_rad for c in cs]) for cs in cent])
        cogs = np.array([[cog(angles, v) for v in scan] for scan in scans])
        cog_v = np.array([np.mean([np.interp(c, angles, v) for c, v in zip(cs, scan)]) for cs, scan in zip(cogs, scans)])
        saturated = central_v >= self.saturation_v - self.saturation_tol_v
        return TypeReferences(self.refs.truth_range_m[idx], scans, central_v, centre, cogs.mean(axis=1),
                              cog_v, saturated)

    # -- access ---------------------------------------------------------------------------
    def __getitem__(self, kind: str) -> TypeReferences:
        return self._by_type[kind]

    def on_grid(self, angles_rad: np.ndarray) -> "ReferenceLibrary":
        """The same library with its scans resampled onto ``angles_rad`` (zero outside the
        references' own window); cached per grid."""
        a = np.asarray(angles_rad, dtype=float)
        if a.shape == self.angles_rad.shape and np.allclose(a, self.angles_rad, atol=1e-12):
            return self
        key = (a.size, float(a[0]), float(a[-1]))
        if key not in self._grid_cache:
            other = object.__new__(ReferenceLibrary)
            other.__dict__.update(self.__dict__)
            other.angles_rad = a
            other._grid_cache = {}
            other.derived = {}
            other._by_type = {}
            for t, r in self._by_type.items():
                scans = np.stack([[np.interp(a, self.angles_rad, v, left=0.0, right=0.0) for v in s] for s in r.scans])
                other._by_type[t] = TypeReferences(r.range_m, scans, r.central_v, r.centre_rad, r.cog_rad,
                                                   r.cog_v, r.saturated)
            self._grid_cache[key] = other
        return self._grid_cache[key]

    def without(self, kind: str, index: int) -> "ReferenceLibrary":
        """The library less one reference (for leave-one-out calibration)."""
        other = object.__new__(ReferenceLibrary)
        other.__dict__.update(self.__dict__)
        other._grid_cache = {}
        other.derived = {}
        other._by_type = dict(self._by_type)
        r = self._by_type[kind]
        keep = np.arange(r.range_m.size) != index
        other._by_type[kind] = TypeReferences(*(getattr(r, f)[keep] for f in TypeReferences.__dataclass_fields__))
        return other

    def range_step_m(self) -> float:
        steps = np.concatenate([np.diff(r.range_m) for r in self._by_type.values()])
        return float(np.median(steps)) if steps.size else 0.025

    # -- the papers' range curve and candidate search ---------------------------------------
    def bracket(self, kind: str, central_v: float, curve: str = "central") -> tuple[int, int, float]:
        """The two unsaturated references whose central intensities bracket ``central_v``
        (a sorted search) and the blend weight t of the second: I = (1 - t) I_j + t I_k.
        Beyond the farthest reference t goes negative, down to -1 (one step of extrapolation).
        ``curve="cog"`` brackets on the intensity at the centre of gravity instead."""
        r = self._by_type[kind]
        values = r.cog_v if curve == "cog" else r.central_v
        live = np.nonzero(~r.saturated)[0]
        if live.size == 0:
            j = int(np.argmin(np.abs(values - central_v)))
            return j, j, 0.0
        c = values[live]                      # falls with range: reverse for searchsorted
        order = live[::-1]
        asc = c[::-1]
        pos = int(np.searchsorted(asc, central_v))
        if order.size == 1:
            return int(order[0]), int(order[0]), 0.0
        if pos <= 0:                          # dimmer than the farthest: extrapolate one step at most
            lo, hi = order[0], order[1]
            t = (central_v - values[lo]) / (values[hi] - values[lo])
            return int(lo), int(hi), float(max(t, -1.0))
        if pos >= asc.size:                   # brighter than the nearest unsaturated one
            return int(order[-1]), int(order[-1]), 0.0
        lo, hi = order[pos - 1], order[pos]   # lo is dimmer (farther), hi brighter (nearer)
        t = (central_v - values[lo]) / (values[hi] - values[lo])
        return int(lo), int(hi), float(t)

    def nearest(self, kind: str, central_v: float) -> int:
        """The reference whose central intensity is nearest (a sorted search)."""
        lo, hi, t = self.bracket(kind, central_v)
        return hi if t >= 0.5 else lo

    def blend(self, kind: str, lo: int, hi: int, t: float) -> np.ndarray:
        """(1 - t) scan_lo + t scan_hi, with t clipped to [0, 1] (no extrapolated shapes)."""
        r = self._by_type[kind]
        t = min(max(t, 0.0), 1.0)
        return (1 - t) * r.scans[lo] + t * r.scans[hi]

    def range_from_central(self, kind: str, central_v: float, curve: str = "central") -> float:
        """Range by linear interpolation on the type's central-intensity-against-distance curve."""
        r = self._by_type[kind]
        lo, hi, t = self.bracket(kind, central_v, curve)
        return float(r.range_m[lo] + t * (r.range_m[hi] - r.range_m[lo]))

