"""The papers' experimental protocols on the simulated rig.

- reference scans: each type at azimuth 0, from 15 cm to its maximum detectable range in
  2.5 cm steps, on the one-sensor rig (paper A) or the two-sensor rig (paper B);
- paper A's test set: 120 scans, 30 per type, one sensor, random range and azimuth;
- paper B's test set: 160 scans, 40 per type, two sensors, -60..60 deg in 0.15 deg steps, at
  random ranges and azimuths for which the whole pattern falls inside the window.

A :class:`Lab` holds the sensor, the targets and the protocol settings, and caches what it
derives from them (each type's maximum detectable range).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from irmap_robot.config import ConfigError, Section, default_config_path, load_yaml
from irmap_robot.sensor import SensorConfig, load_sensor_config
from irmap_robot.simulator import Simulator
from irmap_robot.turntable import SENSOR_NAMES
from irmap_robot.world import TARGET_TYPES, TargetSet, load_targets, target_world

from .dataset import ScanSet
from .features import central_reading, maxima

__all__ = ["Grid", "ProtocolConfig", "load_protocol_config", "protocol_config_from_section", "Lab", "STREAMS"]

# Independent random streams per dataset kind: default_rng([seed, stream]).
STREAMS = {"references-single": 1, "references-dual": 2, "paper-a": 3, "paper-b": 4}
_PROMINENCE_FRACTION = 0.02     # of the scan's maximum, for maxima of noise-free scans
_RANGE_TOLERANCE_M = 1e-4


@dataclass(frozen=True)
class Grid:
    """Table angles from ``min_rad`` to ``max_rad`` in ``step_rad`` steps (both ends included)."""

    min_rad: float
    max_rad: float
    step_rad: float

    @property
    def n(self) -> int:
        return int(round((self.max_rad - self.min_rad) / self.step_rad)) + 1

    def angles(self) -> np.ndarray:
        return np.linspace(self.min_rad, self.max_rad, self.n)


@dataclass(frozen=True)
class ProtocolConfig:
    """The protocols' settings, from ``configs/protocols.yaml`` (none defaulted here)."""

    floor_v: float
    search_max_m: float
    ref_start_m: float
    ref_step_m: float
    grid_single: Grid
    grid_dual: Grid
    a_per_type: int
    a_range_min_m: float
    a_azimuth_min_rad: float
    a_azimuth_max_rad: float
    b_per_type: int
    b_range_min_m: float
    b_flank_fraction: float
    b_margin_rad: float

    def grid(self, n_sensors: int) -> Grid:
        return self.grid_single if n_sensors == 1 else self.grid_dual


def _grid(s: Section) -> Grid:
    g = Grid(s.angle("min_deg", minimum=-180.0, maximum=180.0), s.angle("max_deg", minimum=-180.0, maximum=180.0),
             s.angle("step_deg", minimum=0.0, maximum=10.0, exclusive_minimum=True))
    if not g.max_rad > g.min_rad:
        raise s.error("max_deg", "must be above min_deg")
    s.done()
    return g


def load_protocol_config(path: str | Path | None = None) -> ProtocolConfig:
    """Read a protocols YAML (the shipped ``protocols.yaml`` when ``path`` is None)."""
    return protocol_config_from_section(load_yaml(path or default_config_path("protocols.yaml")))


def protocol_config_from_section(root: Section) -> ProtocolConfig:
    """The protocols config of a protocols YAML's top level."""
    d = root.section("detection")
    floor_v = d.number("floor_v", minimum=0.0, exclusive_minimum=True)
    search_max = d.length("search_max_cm", minimum=20.0)
    d.done()
    r = root.section("references")
    start = r.length("start_cm", minimum=1.0)
    step = r.length("step_cm", minimum=0.0, exclusive_minimum=True)
    r.done()
    g = root.section("grids")
    single, dual = _grid(g.section("single")), _grid(g.section("dual"))
    g.done()
    a = root.section("paper_a")
    a_n = a.integer("scans_per_type", minimum=1)
    a_rmin = a.length("range_min_cm", minimum=1.0)
    a_lo, a_hi = a.angle("azimuth_min_deg", minimum=-90.0, maximum=90.0), a.angle("azimuth_max_deg", minimum=-90.0, maximum=90.0)
    if a_hi < a_lo:
        raise a.error("azimuth_max_deg", "must not be below azimuth_min_deg")
    a.done()
    b = root.section("paper_b")
    cfg = ProtocolConfig(
        floor_v, search_max, start, step, single, dual, a_n, a_rmin, a_lo, a_hi,
        b.integer("scans_per_type", minimum=1), b.length("range_min_cm", minimum=1.0),
        b.number("flank_fraction", minimum=0.0, maximum=1.0, exclusive_minimum=True),
        b.angle("margin_deg", minimum=0.0, maximum=30.0))
    b.done()
    root.done()
    return cfg


class Lab:
    """The papers' laboratory: one sensor model, the four targets, the protocol settings.

    Parameters
    ----------
    sensor, targets, protocol : loaded configurations (the shipped defaults when None)
    progress : optional callback ``(done, total, label)`` for long runs
    """

    def __init__(self, sensor: SensorConfig | None = None, targets: TargetSet | None = None,
                 protocol: ProtocolConfig | None = None,
                 progress: Callable[[int, int, str], None] | None = None):
        self.sensor = sensor or load_sensor_config()
        self.targets = targets or load_targets()
        self.protocol = protocol or load_protocol_config()
        self.progress = progress or (lambda done, total, label: None)
        self.max_range_m = lru_cache(maxsize=None)(self._max_range_m)
        self._extent_at = lru_cache(maxsize=None)(self._extent_at_node)

    # -- noise-free physics -------------------------------------------------------------
    def expected_v(self, kind: str, range_m: float, azimuth_rad: float, n_sensors: int,
                   angles_rad: np.ndarray, reflectivity: float = 1.0) -> np.ndarray:
        """Noise-free readings ``(n_sensors, p)`` of one target at exact table angles."""
        world = target_world(kind, range_m, azimuth_rad, self.targets, reflectivity)
        return Simulator(self.sensor, world, n_sensors).expected_v(angles_rad)

    def central_v(self, kind: str, range_m: float, n_sensors: int) -> float:
        """Noise-free central reading at azimuth 0: the weaker sensor's, for a pair."""
        angles = np.radians(np.arange(-75.0, 75.0 + 1e-9, 0.25))
        v = self.expected_v(kind, range_m, 0.0, n_sensors, angles)
        prom = _PROMINENCE_FRACTION * max(float(v.max()), 1e-9)
        return min(central_reading(row, kind == "corner", prom) for row in v)

    def _max_range_m(self, kind: str, n_sensors: int) -> float:
        """Farthest range whose noise-free central reading reaches ``floor_v`` (bisection:
        the central reading falls monotonically with range)."""
        floor = self.protocol.floor_v
        lo, hi = self.protocol.ref_start_m, self.protocol.search_max_m
        if self.central_v(kind, lo, n_sensors) < floor:
            raise ConfigError(f"{kind}: central reading below detection.floor_v even at {lo * 100:.1f} cm")
        if self.central_v(kind, hi, n_sensors) >= floor:
            return hi
        while hi - lo > _RANGE_TOLERANCE_M:
            mid = 0.5 * (lo + hi)
            if self.central_v(kind, mid, n_sensors) >= floor:
                lo = mid
            else:
                hi = mid
        return lo

    def _extent_at_node(self, kind: str, range_m: float, n_sensors: int) -> tuple[float, float]:
        angles = np.radians(np.arange(-160.0, 160.0 + 1e-9, 0.5))
        v = self.expected_v(kind, range_m, 0.0, n_sensors, angles)
        frac, margin = self.protocol.b_flank_fraction, self.protocol.b_margin_rad
        lo, hi = np.inf, -np.inf
        for row in v:
            pk = maxima(row, _PROMINENCE_FRACTION * max(float(row.max()), 1e-9))
            if pk.size == 0:
                return -np.inf, np.inf          # nothing returns: no azimuth shows the pattern
            left, right = pk[0], pk[-1]
            i = left
            while i > 0 and row[i] >= frac * row[left]:
                i -= 1
            j = right
            while j < row.size - 1 and row[j] >= frac * row[right]:
                j += 1
            lo, hi = min(lo, angles[i]), max(hi, angles[j])
        return lo - margin, hi + margin

    def pattern_extent_rad(self, kind: str, range_m: float, n_sensors: int) -> tuple[float, float]:
        """Table angles that a target at azimuth 0 needs inside the window: every sensor's
        maxima and, beyond the outermost, the flank down to ``flank_fraction``, plus margin.

        Computed on the reference ranges and taken, between two of them, as the wider of the
        two (patterns narrow with range), so a drawn target never exceeds the window.
        """
        p = self.protocol
        k = (range_m - p.ref_start_m) / p.ref_step_m
        nodes = {math.floor(k + 1e-9), math.ceil(k - 1e-9)}
        ext = [self._extent_at(kind, round(max(p.ref_start_m + i * p.ref_step_m, 0.01), 6), n_sensors) for i in nodes]
        return min(e[0] for e in ext), max(e[1] for e in ext)

    # -- datasets -----------------------------------------------------------------------
    def _meta(self, protocol: str, seed: int, n_sensors: int, **extra) -> dict:
        return {"protocol": protocol, "seed": seed, "rig": "single" if n_sensors == 1 else "dual",
                "simulator": {"sensor": self.sensor.as_dict(), "sensor_config": self.sensor.source,
                              "targets_config": self.targets.source},
                "range_convention": "plane: perpendicular; corner: vertex; edge: apex; cylinder: nearest surface",
                **extra}

    def _scan(self, kind, range_m, azimuth_rad, n_sensors, angles, rng, reflectivity=1.0):
        world = target_world(kind, range_m, azimuth_rad, self.targets, reflectivity)
        return Simulator(self.sensor, world, n_sensors, rng=rng).scan(angles)

    def _assemble(self, rows, angles, n_sensors, meta) -> ScanSet:
        kinds, ranges, azimuths, refl, readings = zip(*rows)
        return ScanSet(
            scan_angle_rad=angles,
            intensity_v=np.stack([r.intensity_v for r in readings]),
            intensity_std_v=np.stack([r.intensity_std_v for r in readings]),
            truth_type=np.array(kinds, dtype="U8"),
            truth_range_m=np.array(ranges), truth_azimuth_rad=np.array(azimuths),
            truth_reflectivity=np.array(refl),
            sensor_names=SENSOR_NAMES[n_sensors],
            separation_m=self.sensor.separation_m if n_sensors == 2 else 0.0,
            meta=meta)

    def references(self, n_sensors: int, seed: int = 0, step_m: float | None = None) -> ScanSet:
        """Reference scans of every type at azimuth 0, 15 cm to its maximum range."""
        step = step_m or self.protocol.ref_step_m
        name = "references-single" if n_sensors == 1 else "references-dual"
        rng = np.random.default_rng([seed, STREAMS[name]])
        angles = self.protocol.grid(n_sensors).angles()
        plan = []
        for kind in TARGET_TYPES:
            top = self.max_range_m(kind, n_sensors)
            k = int(math.floor((top - self.protocol.ref_start_m) / step + 1e-9))
            plan += [(kind, round(self.protocol.ref_start_m + i * step, 6)) for i in range(k + 1)]
        rows = []
        for i, (kind, r) in enumerate(plan):
            rows.append((kind, r, 0.0, 1.0, self._scan(kind, r, 0.0, n_sensors, angles, rng)))
            self.progress(i + 1, len(plan), name)
        meta = self._meta(name, seed, n_sensors, step_cm=step * 100, **self.limits(n_sensors))
        return self._assemble(rows, angles, n_sensors, meta)

    def limits(self, n_sensors: int) -> dict:
        """Each type's maximum detectable range, and the criterion, for metadata and tables."""
        return {"max_range_cm": {k: round(self.max_range_m(k, n_sensors) * 100, 2) for k in TARGET_TYPES},
                "detection_floor_v": self.protocol.floor_v}

    def paper_a(self, seed: int = 0, reflectivity_spread: float = 0.0) -> ScanSet:
        """Paper A's test set: random range in [15 cm, max] and azimuth in [-45, 45] deg."""
        p = self.protocol
        rng = np.random.default_rng([seed, STREAMS["paper-a"]])
        angles = p.grid_single.angles()
        rows, total = [], p.a_per_type * len(TARGET_TYPES)
        ranges_used = {}
        for kind in TARGET_TYPES:
            top = self.max_range_m(kind, 1)
            drawn = []
            for _ in range(p.a_per_type):
                r = float(rng.uniform(p.a_range_min_m, top))
                az = float(rng.uniform(p.a_azimuth_min_rad, p.a_azimuth_max_rad))
                refl = float(rng.uniform(1 - reflectivity_spread, 1 + reflectivity_spread)) if reflectivity_spread else 1.0
                rows.append((kind, r, az, refl, self._scan(kind, r, az, 1, angles, rng, refl)))
                drawn.append(r)
                self.progress(len(rows), total, "paper-a")
            ranges_used[kind] = [round(min(drawn) * 100, 2), round(max(drawn) * 100, 2)]
        meta = self._meta("paper-a", seed, 1, ranges_cm=ranges_used,
                          range_rule="uniform in [range_min, max range]",
                          azimuth_deg=[math.degrees(p.a_azimuth_min_rad), math.degrees(p.a_azimuth_max_rad)],
                          reflectivity_spread=reflectivity_spread, **self.limits(1))
        return self._assemble(rows, angles, 1, meta)

    def paper_b(self, seed: int = 0, reflectivity_spread: float = 0.0) -> ScanSet:
        """Paper B's test set: two sensors; the range is drawn in [15 cm, max], then the
        azimuth among those that keep the whole pattern inside the window."""
        p = self.protocol
        rng = np.random.default_rng([seed, STREAMS["paper-b"]])
        grid = p.grid_dual
        angles = grid.angles()
        rows, total = [], p.b_per_type * len(TARGET_TYPES)
        ranges_used, azimuths_used = {}, {}
        for kind in TARGET_TYPES:
            top = self.max_range_m(kind, 2)
            az_lo_all, az_hi_all, r_all = [], [], []
            n, attempts = 0, 0
            while n < p.b_per_type:
                attempts += 1
                if attempts > 100 * p.b_per_type:
                    raise ConfigError(f"paper-b: a {kind}'s pattern does not fit the scan window at any range tried")
                r = float(rng.uniform(p.b_range_min_m, top))
                lo, hi = self.pattern_extent_rad(kind, r, 2)
                az_lo, az_hi = grid.min_rad - lo, grid.max_rad - hi
                if az_hi < az_lo:
                    continue   # this range's pattern is wider than the window: draw again
                az = float(rng.uniform(az_lo, az_hi))
                refl = float(rng.uniform(1 - reflectivity_spread, 1 + reflectivity_spread)) if reflectivity_spread else 1.0
                rows.append((kind, r, az, refl, self._scan(kind, r, az, 2, angles, rng, refl)))
                r_all.append(r)
                az_lo_all.append(az_lo)
                az_hi_all.append(az_hi)
                n += 1
                self.progress(len(rows), total, "paper-b")
            ranges_used[kind] = [round(min(r_all) * 100, 2), round(max(r_all) * 100, 2)]
            azimuths_used[kind] = [round(math.degrees(min(az_lo_all)), 2), round(math.degrees(max(az_hi_all)), 2)]
        meta = self._meta("paper-b", seed, 2, ranges_cm=ranges_used, azimuth_deg=azimuths_used,
                          range_rule="uniform in [range_min, max range], redrawn while the pattern cannot fit the window",
                          reflectivity_spread=reflectivity_spread, **self.limits(2))
        return self._assemble(rows, angles, 2, meta)
