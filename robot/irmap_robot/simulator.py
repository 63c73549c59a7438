"""The simulated rig: a turntable carrying one or two IR sensors, scanning a world.

Physics, per table position and sensor: the beam is a fan of rays (emitter pattern times
detector acceptance); each ray stops at the nearest surface, where the material returns
f(i) (Lambertian plus optional Phong lobe) towards the co-located detector; the return falls
as 1/d**2 (the spreading out is offset by the growing lit area, the spreading back is not);
the fan-weighted sum goes through the electronics (gain, offset, rails, noise, A/D,
averaging). The vertical is uniform: targets are taller than the beam.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .geometry import wrap
from .material import return_strength
from .sensor import SensorConfig
from .turntable import Turntable
from .world import World

__all__ = ["Simulator", "ScanReading", "return_power"]


@dataclass(frozen=True)
class ScanReading:
    """One scan as the rig records it.

    table_angle_rad : (p,) commanded table angles
    intensity_v : (n_sensors, p) mean of the samples at each position
    intensity_std_v : (n_sensors, p) their standard deviation
    """

    table_angle_rad: np.ndarray
    intensity_v: np.ndarray
    intensity_std_v: np.ndarray


_BISECTIONS = 8      # a surface boundary inside a ray cell is located to 1/256 of the cell
_CHUNK_RAYS = 32768  # rays taken together by _per_ray


def return_power(world: World, origins_m: np.ndarray, look_rad: np.ndarray, sensor: SensorConfig) -> np.ndarray:
    """Noise-free two-way return of each sensor at each table position.

    origins_m : (n_sensors, p, 2) sensor positions, world frame; look_rad : (p,) look angles.
    Returns (n_sensors, p), in 1/m**2: the beam-weighted mean of f(i) / d**2.

    The fan is integrated with the trapezoid rule, except in the cells where neighbouring rays
    meet different surfaces (an edge's apex, a wall's end, an occluding pillar): there the
    boundary is found by bisection and each side is weighted by the part of the cell it
    covers. Without this the reading would step each time a boundary crossed a ray.
    """
    fan = sensor.fan
    n, p, _ = origins_m.shape
    m = n * p
    origins = origins_m.reshape(m, 2)
    angles = (np.broadcast_to(look_rad, (n, p)).reshape(m, 1) + fan.offsets_rad[None, :])
    view = world.bearings(origins)                # every cast below starts from these origins
    # the fan's offsets ascend: its first and last rays bound it
    hits = world.cast_fans(origins, angles, world.visible_surfaces(origins, angles[:, 0], angles[:, -1], view))
    g = _per_ray(world, hits)
    power = g @ fan.weights
    change = hits.surface[:, 1:] != hits.surface[:, :-1]
    fi, ki = np.nonzero(change)
    if fi.size:
        step = fan.offsets_rad[1] - fan.offsets_rad[0]
        cell_o, cell_rad = origins[fi], angles[fi, ki]
        # every ray below lies in its cell: what each cell can see is worked out once
        seen = world.visible_surfaces(cell_o, cell_rad, cell_rad + step, (view[0][fi], view[1][fi]))
        lo, hi = np.zeros(fi.size), np.ones(fi.size)
        left_surface = hits.surface[fi, ki]
        for _ in range(_BISECTIONS):
            mid = 0.5 * (lo + hi)
            h = world.cast(cell_o, cell_rad + mid * step, seen)
            same = h.surface == left_surface
            lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
        tau = 0.5 * (lo + hi)
        # each side of the boundary by its own trapezoid, ending on the last bisection ray
        ends = _per_ray(world, world.cast_fans(cell_o, cell_rad[:, None] + np.stack([lo, hi], axis=1) * step, seen))
        g_left, g_right = ends[:, 0], ends[:, 1]
        cell = fan.weights.copy()
        cell[[0, -1]] *= 2.0                      # the full (unhalved) trapezoid weights
        wk, wk1 = cell[ki], cell[ki + 1]
        wt = wk + tau * (wk1 - wk)
        split = 0.5 * tau * (wk * g[fi, ki] + wt * g_left) + 0.5 * (1 - tau) * (wt * g_right + wk1 * g[fi, ki + 1])
        np.add.at(power, fi, split - 0.5 * (wk * g[fi, ki] + wk1 * g[fi, ki + 1]))
    power = np.clip(power, 0.0, None).reshape(n, p)
    return power + glint_power(world, origins_m, look_rad, sensor, view)


def _per_ray(world: World, hits) -> np.ndarray:
    """f(i) / d**2 of every ray; circles return only their diffuse part here (their
    specular glint is integrated in :func:`glint_power`); 0 for a miss. Rays are taken
    _CHUNK_RAYS at a time, so that the temporaries stay in cache."""
    diffuse, specular, shininess = world.material_table()
    mat = np.concatenate([world.seg_material, world.circle_material]).astype(int)
    diffuse, shininess = diffuse[mat], shininess[mat]              # per surface: (n_surfaces,)
    specular = np.where(np.arange(mat.size) < world.seg_start_m.shape[0], specular[mat], 0.0)
    surf, cos_i = hits.surface.reshape(-1), hits.cos_incidence.reshape(-1)
    dist = hits.distance_m.reshape(-1)
    out = np.zeros(surf.size)
    for lo in range(0, surf.size, _CHUNK_RAYS):
        b = slice(lo, lo + _CHUNK_RAYS)
        hit = surf[b] >= 0
        if not hit.all():                         # a miss returns nothing: take the hits only
            b = lo + np.flatnonzero(hit)
        s = surf[b]
        out[b] = return_strength(cos_i[b], diffuse[s], specular[s], shininess[s]) / np.square(dist[b])
    return out.reshape(hits.surface.shape)


@lru_cache(maxsize=64)
def _lobe_integral(shininess: float) -> float:
    """Integral of max(cos 2i, 0)**shininess over the incidence angle i (radians)."""
    i = np.linspace(-np.pi / 4, np.pi / 4, 20001)
    return float(np.trapezoid(np.cos(2 * i) ** shininess, i))


def glint_power(world: World, origins_m: np.ndarray, look_rad: np.ndarray, sensor: SensorConfig,
                bearings: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """The specular return of cylinders, integrated analytically: ``(n_sensors, p)``.

    A cylinder of radius a whose axis is D away meets the ray towards its axis at normal
    incidence; nearby rays meet it at i ~ (D / a) * (angle off that ray), so the Phong lobe
    spans a sliver of the beam (0.2 deg at 50 cm) that no practical ray fan resolves. Its
    integral over ray angle is specular * (a / D) * L(shininess) / (D - a)**2, weighted by
    the two-way beam towards the axis; the glint counts only when nothing hides that point.
    ``bearings``: :meth:`World.bearings` of ``origins_m.reshape(-1, 2)``, when at hand.
    """
    n, p, _ = origins_m.shape
    out = np.zeros((n, p))
    c = world.circle_center_m
    if c.shape[0] == 0:
        return out
    specular = np.array([world.materials[k].specular for k in world.circle_material])
    shininess = np.array([world.materials[k].shininess for k in world.circle_material])
    lobes = np.array([_lobe_integral(float(s)) if sp > 0 else 0.0 for s, sp in zip(shininess, specular)])
    fan = sensor.fan
    density_norm = np.sum(sensor.emitter.gain(fan.offsets_rad) * sensor.detector.gain(fan.offsets_rad)) * (
        fan.offsets_rad[1] - fan.offsets_rad[0])
    o = origins_m.reshape(-1, 2)
    look = np.broadcast_to(look_rad, (n, p)).reshape(-1)
    n_seg = world.seg_start_m.shape[0]
    for j in np.nonzero(lobes > 0)[0]:
        d = c[j][None, :] - o
        dist = np.hypot(d[:, 0], d[:, 1])
        a = world.circle_radius_m[j]
        bearing = np.arctan2(d[:, 1], d[:, 0])
        off = wrap(bearing - look)
        w = sensor.emitter.gain(off) * sensor.detector.gain(off) / density_norm
        live = (w > 1e-6) & (dist > a) & (np.abs(off) <= fan.offsets_rad[-1])
        if not live.any():
            continue
        idx = np.nonzero(live)[0]
        visible = None if bearings is None else world.visible_surfaces(
            o[idx], bearing[idx], bearing[idx], (bearings[0][idx], bearings[1][idx]))
        seen = world.cast(o[idx], bearing[idx], visible).surface == n_seg + j
        idx = idx[seen]
        dd = dist[idx]
        out.reshape(-1)[idx] += w[idx] * specular[j] * (a / dd) * lobes[j] / np.square(dd - a)
    return out


class Simulator:
    """A turntable rig in a world, with its own seeded random generator.

    Parameters
    ----------
    sensor : the sensor description (``load_sensor_config``)
    world : what is scanned
    n_sensors : 1 (on the axis) or 2 (side by side, ``sensor.separation_m`` apart)
    rng : the generator for noise and table jitter, or a seed for a new one
    """

    def __init__(self, sensor: SensorConfig, world: World, n_sensors: int = 1,
                 rng: np.random.Generator | int = 0):
        self.sensor = sensor
        self.world = world
        self.table = Turntable(n_sensors, sensor.separation_m, sensor.jitter_rad)
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)

    @property
    def sensor_names(self) -> tuple[str, ...]:
        return self.table.sensor_names

    def return_power(self, table_angle_rad: np.ndarray, pose=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Noise-free return ``(n_sensors, p)`` at exact table angles ``(p,)``."""
        origins, look = self.table.sensor_rays(table_angle_rad, pose)
        return return_power(self.world, origins, look, self.sensor)

    def expected_v(self, table_angle_rad: np.ndarray, pose=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Noise-free output voltage ``(n_sensors, p)``: what an infinite average would read."""
        return self.sensor.electronics.analog_v(self.return_power(table_angle_rad, pose))

    def scan(self, table_angle_rad: np.ndarray, pose=(0.0, 0.0, 0.0), samples: int | None = None) -> ScanReading:
        """Step the table through ``table_angle_rad`` and read every sensor at each position."""
        commanded = np.asarray(table_angle_rad, dtype=float).reshape(-1)
        actual = self.table.jittered(commanded, self.rng)
        power = self.return_power(actual, pose)
        mean, std = self.sensor.electronics.read(power, self.rng, samples)
        return ScanReading(commanded, mean, std)
