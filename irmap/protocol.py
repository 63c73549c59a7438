"""The papers' experimental protocols on the simulated rig.

- reference scans: each type at azimuth 0, from 15 cm to its maximum detectable range in
  2.5 cm steps, on the one-sensor rig (paper A) or the two-sensor rig (paper B);
- paper A's test set: 120 scans, 30 per type, one sensor, random range and azimuth;
- paper B's test set: 160 scans, 40 per type, two sensors, -60..60 deg in 0.15 deg steps, at
  random ranges and azimuths for which the whole pattern falls inside the window;
- ``paper-a-hard`` and ``paper-b-hard``: the same targets as paper A's and paper B's test sets
  of the same seed, with the nuisances a real rig adds between calibration and test
  (:class:`Nuisances`: target yaw, per-face reflectivity, gain drift, a table zero offset,
  more positioning jitter and noise, a varying specular lobe). References stay clean.

A :class:`Lab` holds the sensor, the targets and the protocol settings, and caches what it
derives from them (each type's maximum detectable range).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from irmap_robot.config import ConfigError, Section, default_config_path, load_yaml
from irmap_robot.sensor import SensorConfig, load_sensor_config
from irmap_robot.simulator import Simulator
from irmap_robot.turntable import SENSOR_NAMES
from irmap_robot.material import Material
from irmap_robot.world import TARGET_TYPES, TargetSet, World, load_targets, target_world

from .dataset import ScanSet
from .features import central_reading, maxima

__all__ = ["Grid", "Nuisances", "NuisanceDraw", "ProtocolConfig", "load_protocol_config",
           "protocol_config_from_section", "Lab", "STREAMS", "PROTOCOLS", "protocol_sensors"]

# Independent random streams per dataset kind: default_rng([seed, stream]). A hard protocol
# draws its targets from its paper's stream (the same targets, seed for seed) and its
# nuisances from default_rng([seed, stream, NUISANCE_STREAM]).
STREAMS = {"references-single": 1, "references-dual": 2, "paper-a": 3, "paper-b": 4}
NUISANCE_STREAM = 17
PROTOCOLS = ("paper-a", "paper-b", "paper-a-hard", "paper-b-hard")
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


def protocol_sensors(name: str) -> int:
    """The number of sensors of a protocol's rig: 1 for paper A's, 2 for paper B's."""
    if name not in PROTOCOLS:
        raise ConfigError(f"unknown protocol {name!r}; expected one of {', '.join(PROTOCOLS)}")
    return 1 if name.startswith("paper-a") else 2


@dataclass(frozen=True)
class Nuisances:
    """What a test scan may differ by from the references, each drawn uniformly per scan.

    target_yaw_rad : corners and edges turned about their vertex by up to +- this
    reflectivity_fraction : each face's reflectivity x [1 - f, 1 + f], faces independently
    gain_drift_fraction : the electronics' gain x [1 - f, 1 + f]
    table_offset_rad : the table's zero off by up to +- this (it records the commanded angle)
    jitter_rad : positioning error's sigma, in quadrature with the turntable's own
    noise_factor_max : the sample noise x [1, this]
    specular_strength_fraction, specular_width_fraction : the lobe's strength and angular
        width x [1 - f, 1 + f] (shininess / width^2)
    """

    target_yaw_rad: float = 0.0
    reflectivity_fraction: float = 0.0
    gain_drift_fraction: float = 0.0
    table_offset_rad: float = 0.0
    jitter_rad: float = 0.0
    noise_factor_max: float = 1.0
    specular_strength_fraction: float = 0.0
    specular_width_fraction: float = 0.0

    @property
    def off(self) -> bool:
        return self == Nuisances()

    def as_dict(self) -> dict:
        """The keys in the YAML's units (for dataset metadata)."""
        return {"target_yaw_deg": round(math.degrees(self.target_yaw_rad), 9),
                "reflectivity_fraction": self.reflectivity_fraction,
                "gain_drift_fraction": self.gain_drift_fraction,
                "table_offset_deg": round(math.degrees(self.table_offset_rad), 9),
                "jitter_deg": round(math.degrees(self.jitter_rad), 9),
                "noise_factor_max": self.noise_factor_max,
                "specular_strength_fraction": self.specular_strength_fraction,
                "specular_width_fraction": self.specular_width_fraction}

    def draw(self, kind: str, rng: np.random.Generator) -> "NuisanceDraw":
        """One scan's nuisances for a target of ``kind``; always the same number of draws
        from ``rng``, whichever are off, so that the streams stay aligned."""
        u = rng.uniform(-1.0, 1.0, size=10)
        turns = kind in ("corner", "edge")
        return NuisanceDraw(
            yaw_rad=float(u[0] * self.target_yaw_rad) if turns else 0.0,
            face_reflectivity=tuple(float(1 + x * self.reflectivity_fraction) for x in u[1:5]),
            gain=float(1 + u[5] * self.gain_drift_fraction),
            table_offset_rad=float(u[6] * self.table_offset_rad),
            noise_factor=float(1 + 0.5 * (u[7] + 1) * (self.noise_factor_max - 1)),
            specular_strength=float(1 + u[8] * self.specular_strength_fraction),
            specular_width=float(1 + u[9] * self.specular_width_fraction))


@dataclass(frozen=True)
class NuisanceDraw:
    """One test scan's nuisances (see :class:`Nuisances`); the identity draw by default.

    face_reflectivity : (4,) factors of the target's faces in the order its world lists them
    (a plane uses the first, a corner two, an edge four, a cylinder the first)."""

    yaw_rad: float = 0.0
    face_reflectivity: tuple = (1.0, 1.0, 1.0, 1.0)
    gain: float = 1.0
    table_offset_rad: float = 0.0
    noise_factor: float = 1.0
    specular_strength: float = 1.0
    specular_width: float = 1.0

    def as_dict(self) -> dict:
        return {"yaw_deg": math.degrees(self.yaw_rad), "face_reflectivity": list(self.face_reflectivity),
                "gain": self.gain, "table_offset_deg": math.degrees(self.table_offset_rad),
                "noise_factor": self.noise_factor, "specular_strength": self.specular_strength,
                "specular_width": self.specular_width}


def nuisance_world(kind: str, range_m: float, azimuth_rad: float, targets: TargetSet, draw: NuisanceDraw,
                   reflectivity: float = 1.0) -> World:
    """The target world of :func:`~irmap_robot.world.target_world`, with ``draw``'s yaw, its
    per-face reflectivities and its specular lobe (``reflectivity`` scales every face)."""
    world = target_world(kind, range_m, azimuth_rad, targets, reflectivity, orientation_rad=draw.yaw_rad)
    n_faces = world.seg_start_m.shape[0] + world.circle_center_m.shape[0]
    base = world.materials[0]
    lobe_s = base.specular * draw.specular_strength
    lobe_n = base.shininess / draw.specular_width ** 2
    mats = tuple(Material(f"{base.name}#{i}", base.diffuse * f, lobe_s * f, lobe_n)
                 for i, f in enumerate(draw.face_reflectivity[:max(n_faces, 1)]))
    n_seg = world.seg_start_m.shape[0]
    return replace(world, materials=mats, seg_material=np.arange(n_seg, dtype=int),
                   circle_material=np.arange(world.circle_center_m.shape[0], dtype=int))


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
    nuisances: dict = None          # protocol name -> Nuisances (every one of PROTOCOLS)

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
    cfg = replace(cfg, nuisances=_nuisances(root.section("nuisances")))
    root.done()
    return cfg


def _nuisances(s: Section) -> dict:
    out = {}
    for name in PROTOCOLS:
        n = s.section(name)
        out[name] = Nuisances(
            n.angle("target_yaw_deg", minimum=0.0, maximum=45.0),
            n.number("reflectivity_fraction", minimum=0.0, maximum=0.9),
            n.number("gain_drift_fraction", minimum=0.0, maximum=0.9),
            n.angle("table_offset_deg", minimum=0.0, maximum=10.0),
            n.angle("jitter_deg", minimum=0.0, maximum=5.0),
            n.number("noise_factor_max", minimum=1.0, maximum=100.0),
            n.number("specular_strength_fraction", minimum=0.0, maximum=0.9),
            n.number("specular_width_fraction", minimum=0.0, maximum=0.9))
        n.done()
    s.done()
    if not (out["paper-a"].off and out["paper-b"].off):
        raise s.error("paper-a" if not out["paper-a"].off else "paper-b",
                      "the papers' own protocols have every nuisance off (use paper-a-hard / paper-b-hard)")
    return out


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

    def _scan(self, kind, range_m, azimuth_rad, n_sensors, angles, rng, reflectivity=1.0,
              draw: "NuisanceDraw | None" = None, nuisances: "Nuisances | None" = None):
        if draw is None:
            world = target_world(kind, range_m, azimuth_rad, self.targets, reflectivity)
            return Simulator(self.sensor, world, n_sensors, rng=rng).scan(angles)
        world = nuisance_world(kind, range_m, azimuth_rad, self.targets, draw, reflectivity)
        sensor = self.nuisance_sensor(draw, nuisances)
        # the table stands at commanded + offset and records the commanded angle
        reading = Simulator(sensor, world, n_sensors, rng=rng).scan(angles + draw.table_offset_rad)
        return type(reading)(angles, reading.intensity_v, reading.intensity_std_v)

    def nuisance_sensor(self, draw: NuisanceDraw, nuisances: Nuisances) -> SensorConfig:
        """The sensor with ``draw``'s gain and noise and ``nuisances``' extra jitter."""
        e = self.sensor.electronics
        el = replace(e, gain_v_m2=e.gain_v_m2 * draw.gain, noise_sigma_v=e.noise_sigma_v * draw.noise_factor)
        out = replace(self.sensor, electronics=el, jitter_rad=math.hypot(self.sensor.jitter_rad, nuisances.jitter_rad))
        out.__dict__["fan"] = self.sensor.fan          # the beam is the same: its fan is not made again
        return out

    # -- the forward model, for the Cramer-Rao bound ------------------------------------------
    def bound_problem(self, kind: str, range_m: float, azimuth_rad: float, n_sensors: int, angles: np.ndarray,
                      draw: "NuisanceDraw | None" = None, nuisances: "Nuisances | None" = None,
                      reflectivity: float = 1.0) -> dict:
        """What :func:`irmap.limits.scan_bounds` needs for one test scan: the mean readings as
        a function of the parameters (range, azimuth, then each nuisance that is on), the
        parameters' true values, finite-difference steps and prior variances (a uniform
        spread of +-f as a Gaussian of its variance, f^2 / 3), the readings' variances, and
        ``positions``, the mask (p,) of the angles the model reads.

        The mean is the simulator's (the beam, the materials, the electronics) with the
        rails' effect on noisy samples, E[clip(v + n)], taken analytically; positions far
        from any return (no reading within 3 degrees) are left out: they carry nothing."""
        from scipy.special import ndtr

        nz = nuisances or Nuisances()
        draw = draw or NuisanceDraw()
        angles = np.asarray(angles, float)
        e = self.sensor.electronics
        sigma = e.noise_sigma_v * draw.noise_factor
        quiet = replace(self.sensor, jitter_rad=0.0)
        quiet.__dict__["fan"] = self.sensor.fan
        n_faces = {"plane": 1, "corner": 2, "edge": 4, "cylinder": 1}[kind]
        names = ["range_m", "azimuth_rad"]
        x = [range_m, azimuth_rad]
        steps = [1e-3, math.radians(0.05)]
        prior = [math.inf, math.inf]

        def add(name, value, step, spread):
            if spread > 0:
                names.append(name)
                x.append(value)
                steps.append(step)
                prior.append(spread ** 2 / 3.0)

        add("gain", draw.gain, 0.005, nz.gain_drift_fraction)
        add("table_offset_rad", draw.table_offset_rad, math.radians(0.05), nz.table_offset_rad)
        if kind in ("corner", "edge"):
            add("yaw_rad", draw.yaw_rad, math.radians(0.2), nz.target_yaw_rad)
        for i in range(n_faces):
            add(f"face_{i}", draw.face_reflectivity[i], 0.005, nz.reflectivity_fraction)
        add("specular_strength", draw.specular_strength, 0.02, nz.specular_strength_fraction)
        add("specular_width", draw.specular_width, 0.01, nz.specular_width_fraction)

        def unpack(v):
            d = dict(zip(names, v))
            faces = list(draw.face_reflectivity)
            for i in range(n_faces):
                faces[i] = d.get(f"face_{i}", faces[i])
            return d, NuisanceDraw(d.get("yaw_rad", draw.yaw_rad), tuple(faces), d.get("gain", draw.gain),
                                   d.get("table_offset_rad", draw.table_offset_rad), draw.noise_factor,
                                   d.get("specular_strength", draw.specular_strength),
                                   d.get("specular_width", draw.specular_width))

        def mean_at(v, at):
            d, dr = unpack(v)
            world = nuisance_world(kind, float(d["range_m"]), float(d["azimuth_rad"]), self.targets, dr, reflectivity)
            power = Simulator(quiet, world, n_sensors).return_power(at + dr.table_offset_rad)
            clean = e.gain_v_m2 * dr.gain * power + e.offset_v
            if sigma == 0:
                return np.clip(clean, e.floor_v, e.saturation_v)
            # E[clip(c + n, lo, hi)] for n ~ N(0, sigma^2)
            lo, hi = (e.floor_v - clean) / sigma, (e.saturation_v - clean) / sigma
            pdf = lambda z: np.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)
            return (e.floor_v * ndtr(lo) + e.saturation_v * (1 - ndtr(hi))
                    + clean * (ndtr(hi) - ndtr(lo)) + sigma * (pdf(lo) - pdf(hi)))

        x = np.array(x, float)
        full = mean_at(x, angles)
        lit = (full > 1e-3).any(axis=0)
        reach = int(math.ceil(math.radians(3.0) / max(float(np.median(np.diff(angles))), 1e-9)))
        keep = np.convolve(lit.astype(float), np.ones(2 * reach + 1), mode="same") > 0
        at = angles[keep]

        jitter = math.hypot(self.sensor.jitter_rad, nz.jitter_rad)
        slope = np.gradient(full, angles, axis=-1)[:, keep]
        variance = (sigma ** 2 + e.lsb_v ** 2 / 12.0) / e.samples_per_position + (slope * jitter) ** 2
        return {"model": lambda v: mean_at(v, at), "x": x, "steps": np.array(steps), "prior_var": np.array(prior),
                "variance": variance.ravel(), "names": tuple(names), "positions": keep}

    def bounds(self, scans: ScanSet, progress: str = "bounds") -> np.ndarray:
        """The Cramer-Rao bound's standard deviations ``(n, 2)`` of range (m) and azimuth
        (rad) of every scan of a test set this lab simulated, from the truth and the
        nuisances its metadata records (:meth:`bound_problem`, :func:`irmap.limits.scan_bounds`)."""
        from .limits import scan_bounds

        meta = scans.meta
        if meta.get("protocol") not in PROTOCOLS or "nuisances" not in meta:
            raise ConfigError(f"{scans.source or 'dataset'}: not a test set of {', '.join(PROTOCOLS)} "
                              f"with its nuisances recorded: no bound can be computed")
        nz = _nuisances_from_meta(meta["nuisances"])
        draws = meta.get("nuisance_draws")
        refl_spread = bool(meta.get("reflectivity_spread"))
        out = np.empty((scans.n_scans, 2))
        for i in range(scans.n_scans):
            kind = str(scans.truth_type[i])
            draw = None if not draws else _draw_from_meta(draws[i])
            refl = float(scans.truth_reflectivity[i]) if (refl_spread and draw is None) else 1.0
            if refl_spread and draw is not None:       # the spread's factor over the faces' own
                n = {"plane": 1, "corner": 2, "edge": 4, "cylinder": 1}[kind]
                refl = float(scans.truth_reflectivity[i]) / float(np.mean(draw.face_reflectivity[:n]))
            pb = self.bound_problem(kind, float(scans.truth_range_m[i]), float(scans.truth_azimuth_rad[i]),
                                    scans.n_sensors, scans.scan_angle_rad, draw, nz, refl)
            cov = scan_bounds(pb["model"], pb["x"], pb["steps"], pb["prior_var"], pb["variance"])
            out[i] = np.sqrt(np.diag(cov)[:2])
            self.progress(i + 1, scans.n_scans, progress)
        return out

    def _assemble(self, rows, angles, n_sensors, meta, orientation=None) -> ScanSet:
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
            meta=meta, truth_orientation_rad=None if orientation is None else np.array(orientation))

    def test_set(self, protocol: str, seed: int = 0, reflectivity_spread: float = 0.0) -> ScanSet:
        """The test set of ``protocol`` (one of :data:`PROTOCOLS`)."""
        n = protocol_sensors(protocol)
        make = self.paper_a if n == 1 else self.paper_b
        return make(seed, reflectivity_spread, protocol=protocol)

    def nuisances(self, protocol: str) -> Nuisances:
        protocol_sensors(protocol)
        return (self.protocol.nuisances or {}).get(protocol, Nuisances())

    def _nuisance_setup(self, protocol: str, base: str, seed: int):
        nz = self.nuisances(protocol)
        if protocol_sensors(protocol) != protocol_sensors(base):
            raise ConfigError(f"{protocol} is not a variant of {base}")
        rng = None if nz.off else np.random.default_rng([seed, STREAMS[base], NUISANCE_STREAM])
        return nz, rng

    def _nuisance_meta(self, nz: Nuisances, draws: list) -> dict:
        out = {"nuisances": nz.as_dict(),
               "nuisance_rule": "each drawn per test scan, uniformly within +-its value (noise: x[1, max]); "
                                "references clean"}
        if draws and any(d is not None for d in draws):
            out["nuisance_draws"] = [d.as_dict() for d in draws]
        return out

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

    def paper_a(self, seed: int = 0, reflectivity_spread: float = 0.0, protocol: str = "paper-a") -> ScanSet:
        """Paper A's test set: random range in [15 cm, max] and azimuth in [-45, 45] deg;
        ``protocol="paper-a-hard"``: the same targets with its nuisances."""
        p = self.protocol
        nz, nrng = self._nuisance_setup(protocol, "paper-a", seed)
        draws = []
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
                draw = None if nrng is None else nz.draw(kind, nrng)
                draws.append(draw)
                rows.append((kind, r, az, _truth_reflectivity(refl, kind, draw),
                             self._scan(kind, r, az, 1, angles, rng, refl, draw, nz)))
                drawn.append(r)
                self.progress(len(rows), total, "paper-a")
            ranges_used[kind] = [round(min(drawn) * 100, 2), round(max(drawn) * 100, 2)]
        meta = self._meta(protocol, seed, 1, ranges_cm=ranges_used,
                          range_rule="uniform in [range_min, max range]",
                          azimuth_deg=[math.degrees(p.a_azimuth_min_rad), math.degrees(p.a_azimuth_max_rad)],
                          reflectivity_spread=reflectivity_spread, **self._nuisance_meta(nz, draws), **self.limits(1))
        return self._assemble(rows, angles, 1, meta, _orientations(draws))

    def paper_b(self, seed: int = 0, reflectivity_spread: float = 0.0, protocol: str = "paper-b") -> ScanSet:
        """Paper B's test set: two sensors; the range is drawn in [15 cm, max], then the
        azimuth among those that keep the whole pattern inside the window;
        ``protocol="paper-b-hard"``: the same targets with its nuisances."""
        p = self.protocol
        nz, nrng = self._nuisance_setup(protocol, "paper-b", seed)
        draws = []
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
                draw = None if nrng is None else nz.draw(kind, nrng)
                draws.append(draw)
                rows.append((kind, r, az, _truth_reflectivity(refl, kind, draw),
                             self._scan(kind, r, az, 2, angles, rng, refl, draw, nz)))
                r_all.append(r)
                az_lo_all.append(az_lo)
                az_hi_all.append(az_hi)
                n += 1
                self.progress(len(rows), total, "paper-b")
            ranges_used[kind] = [round(min(r_all) * 100, 2), round(max(r_all) * 100, 2)]
            azimuths_used[kind] = [round(math.degrees(min(az_lo_all)), 2), round(math.degrees(max(az_hi_all)), 2)]
        meta = self._meta(protocol, seed, 2, ranges_cm=ranges_used, azimuth_deg=azimuths_used,
                          range_rule="uniform in [range_min, max range], redrawn while the pattern cannot fit the window",
                          reflectivity_spread=reflectivity_spread, **self._nuisance_meta(nz, draws), **self.limits(2))
        return self._assemble(rows, angles, 2, meta, _orientations(draws))


def _truth_reflectivity(refl: float, kind: str, draw: "NuisanceDraw | None") -> float:
    """The reflectivity recorded as truth: the spread's factor times the mean of the faces'
    (the faces a target of ``kind`` has)."""
    if draw is None:
        return refl
    n = {"plane": 1, "corner": 2, "edge": 4, "cylinder": 1}[kind]
    return refl * float(np.mean(draw.face_reflectivity[:n]))


def _nuisances_from_meta(d: dict) -> Nuisances:
    return Nuisances(math.radians(d["target_yaw_deg"]), d["reflectivity_fraction"], d["gain_drift_fraction"],
                     math.radians(d["table_offset_deg"]), math.radians(d["jitter_deg"]), d["noise_factor_max"],
                     d["specular_strength_fraction"], d["specular_width_fraction"])


def _draw_from_meta(d: dict) -> NuisanceDraw:
    return NuisanceDraw(math.radians(d["yaw_deg"]), tuple(d["face_reflectivity"]), d["gain"],
                        math.radians(d["table_offset_deg"]), d["noise_factor"], d["specular_strength"],
                        d["specular_width"])


def _orientations(draws: list) -> list | None:
    return None if all(d is None for d in draws) else [0.0 if d is None else d.yaw_rad for d in draws]
