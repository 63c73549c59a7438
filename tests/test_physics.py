"""The simulated rig behaves as the papers' rig did: checked on noisy scans over several seeds.

Ranges are drawn where the scans are not saturated, except where saturation is the point.
"""

import math

import numpy as np
import pytest

from irmap.features import central_reading, dip_angle, maxima, peak_angle
from irmap_robot.simulator import Simulator
from irmap_robot.turntable import parallax_rad
from irmap_robot.world import TARGET_TYPES, target_world

SEEDS = [0, 1, 2]
DEG = math.pi / 180


def scan(lab, kind, range_m, azimuth_rad, n_sensors, angles, rng, samples=None):
    world = target_world(kind, range_m, azimuth_rad, lab.targets)
    return Simulator(lab.sensor, world, n_sensors, rng=rng).scan(angles, samples=samples).intensity_v


def n_humps(v):
    return maxima(v, 0.1 * v.max()).size


def fwhm_deg(angles, v):
    above = angles[v >= 0.5 * v.max()]
    return (above.max() - above.min()) / DEG


@pytest.mark.parametrize("seed", SEEDS)
def test_plane_one_hump_peaking_where_the_beam_is_normal(lab, wide_grid, dual_grid, seed):
    rng = np.random.default_rng(seed)
    for _ in range(4):
        r = rng.uniform(0.30, 0.70)
        az = rng.uniform(-45, 45) * DEG
        v = scan(lab, "plane", r, az, 1, wide_grid, rng)[0]
        assert n_humps(v) == 1
        assert abs(peak_angle(wide_grid, v) - az) < 0.5 * DEG
        left, right = scan(lab, "plane", r, az, 2, dual_grid, rng)
        assert n_humps(left) == n_humps(right) == 1
        assert abs(peak_angle(dual_grid, left) - peak_angle(dual_grid, right)) < 1.0 * DEG


@pytest.mark.parametrize("seed", SEEDS)
def test_corner_two_humps_dip_at_bisector_maxima_at_wall_normals(lab, wide_grid, dual_grid, seed):
    rng = np.random.default_rng(seed)
    for _ in range(4):
        r = rng.uniform(0.30, 0.55)
        az = rng.uniform(-45, 45) * DEG
        v = scan(lab, "corner", r, az, 1, wide_grid, rng)[0]
        pk = maxima(v, 0.1 * v.max())
        assert pk.size == 2
        assert abs(dip_angle(wide_grid, v, 0.1 * v.max()) - az) < 1.0 * DEG
        # the walls' normals point 45 degrees either side of the bisector
        hump = [peak_angle(wide_grid[i - 60:i + 61], v[i - 60:i + 61]) for i in pk]
        assert abs(hump[0] - (az - 45 * DEG)) < 2.0 * DEG
        assert abs(hump[1] - (az + 45 * DEG)) < 2.0 * DEG
    for _ in range(3):   # the pair: both sensors double-humped, their dips average to the bisector
        r = rng.uniform(0.40, 0.55)
        lo, hi = lab.pattern_extent_rad("corner", r, 2)     # azimuths that keep both humps in view
        az = rng.uniform(dual_grid[0] - lo, dual_grid[-1] - hi)
        pair = scan(lab, "corner", r, az, 2, dual_grid, rng)
        dips = [dip_angle(dual_grid, v, 0.1 * v.max()) for v in pair]
        assert all(n_humps(v) == 2 for v in pair)
        assert abs(np.mean(dips) - az) < 1.0 * DEG


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("kind", ["edge", "cylinder"])
def test_edge_and_cylinder_one_hump_narrower_than_a_plane(lab, wide_grid, kind, seed):
    rng = np.random.default_rng(seed)
    for _ in range(3):
        r = rng.uniform(0.25, 0.48)
        az = rng.uniform(-45, 45) * DEG
        v = scan(lab, kind, r, az, 1, wide_grid, rng)[0]
        plane = scan(lab, "plane", r, az, 1, wide_grid, rng)[0]
        assert n_humps(v) == 1
        assert fwhm_deg(wide_grid, v) < 0.8 * fwhm_deg(wide_grid, plane)


@pytest.mark.parametrize("seed", SEEDS)
def test_cylinder_pair_peaks_differ_by_the_parallax(lab, dual_grid, seed):
    rng = np.random.default_rng(seed)
    for _ in range(4):
        r = rng.uniform(0.20, 0.50)
        az = rng.uniform(-35, 35) * DEG
        left, right = scan(lab, "cylinder", r, az, 2, dual_grid, rng)
        delta = peak_angle(dual_grid, right) - peak_angle(dual_grid, left)
        axis_m = r + lab.targets.cylinder_radius_m
        assert abs(delta - parallax_rad(axis_m, lab.sensor.separation_m)) < 1.5 * DEG


@pytest.mark.parametrize("seed", SEEDS)
def test_edge_pair_peaks_differ_by_less_than_the_parallax(lab, dual_grid, seed):
    """Each sensor sees the apex from asin(5.5 cm / D) off the bisector, so the face turned
    towards it is brighter and its peak leans onto that face: the two peaks part by about
    0.7 of the parallax, still well clear of paper B's 6.75 deg plane threshold."""
    rng = np.random.default_rng(seed)
    for _ in range(4):
        r = rng.uniform(0.20, 0.50)
        az = rng.uniform(-35, 35) * DEG
        left, right = scan(lab, "edge", r, az, 2, dual_grid, rng)
        delta = peak_angle(dual_grid, right) - peak_angle(dual_grid, left)
        parallax = parallax_rad(r, lab.sensor.separation_m)
        assert 0.6 * parallax < delta < 0.85 * parallax
        assert delta > 7.5 * DEG


@pytest.mark.parametrize("n_sensors", [1, 2])
@pytest.mark.parametrize("kind", TARGET_TYPES)
def test_scan_shape_is_invariant_to_azimuth(lab, wide_grid, kind, n_sensors):
    step = wide_grid[1] - wide_grid[0]
    for shift_deg, seed in ((15.0, 0), (-30.0, 1)):
        k = int(round(shift_deg * DEG / step))
        base = slice(max(0, -k), wide_grid.size - max(0, k))
        moved = slice(max(0, k), wide_grid.size + min(0, k))
        world0 = target_world(kind, 0.35, 0.0, lab.targets)
        world1 = target_world(kind, 0.35, shift_deg * DEG, lab.targets)
        e0 = Simulator(lab.sensor, world0, n_sensors).expected_v(wide_grid)
        e1 = Simulator(lab.sensor, world1, n_sensors).expected_v(wide_grid)
        assert np.abs(e1[:, moved] - e0[:, base]).max() < 1e-6     # boundaries found to 1/256 ray cell
        s0 = Simulator(lab.sensor, world0, n_sensors, rng=seed).scan(wide_grid).intensity_v
        s1 = Simulator(lab.sensor, world1, n_sensors, rng=seed + 10).scan(wide_grid).intensity_v
        diff = s1[:, moved] - s0[:, base]
        sigma_mean = lab.sensor.electronics.noise_sigma_v / math.sqrt(lab.sensor.electronics.samples_per_position)
        assert np.sqrt(np.mean(diff ** 2)) < 2 * math.sqrt(2) * sigma_mean
        assert np.abs(diff).max() < 0.1


@pytest.mark.parametrize("n_sensors", [1, 2])
def test_central_intensity_falls_with_range_and_saturates_up_close(lab, n_sensors):
    refs = lab.references(n_sensors, seed=3)
    sat = lab.sensor.electronics.saturation_v
    lsb = lab.sensor.electronics.lsb_v
    for kind in TARGET_TYPES:
        idx = np.nonzero(refs.truth_type == kind)[0]
        assert np.all(np.diff(refs.truth_range_m[idx]) > 0)
        c = np.array([min(central_reading(v, kind == "corner", 0.02 * refs.intensity_v[i].max())
                          for v in refs.intensity_v[i]) for i in idx])
        unsaturated = c < sat - lsb
        first = int(np.argmax(unsaturated))
        assert np.all(unsaturated[first:]), f"{kind}: saturated again after {first}"
        assert np.all(np.diff(c[first:]) < 0), f"{kind}: central intensity not strictly falling"
        if kind in ("plane", "corner"):
            assert first >= 1, f"{kind}: not saturated at {refs.truth_range_m[idx[0]] * 100:.1f} cm"
            assert c[0] >= sat - lsb


def test_maximum_detectable_ranges(lab):
    for n in (1, 2):
        r = {k: lab.max_range_m(k, n) for k in TARGET_TYPES}
        assert 0.40 <= r["plane"] <= 0.80 and 0.40 <= r["corner"] <= 0.80
        assert max(r["edge"], r["cylinder"]) < min(r["plane"], r["corner"])
        # the criterion itself: the central reading crosses the floor at the reported range
        for kind, top in r.items():
            assert lab.central_v(kind, top, n) >= lab.protocol.floor_v
            assert lab.central_v(kind, top + 0.005, n) < lab.protocol.floor_v


@pytest.mark.parametrize("seed", SEEDS)
def test_single_readings_have_the_papers_noise(lab, seed):
    """One un-averaged sample has sigma 0.1 V (paper A), within 10%, through the 8-bit A/D."""
    rng = np.random.default_rng(seed)
    angles = np.zeros(2000)      # the table held still, a plane at 40 cm: a steady 3-4 V
    v = scan(lab, "plane", 0.40, 0.0, 1, angles, rng, samples=1)[0]
    assert abs(np.std(v, ddof=1) - 0.1) < 0.01
    averaged = scan(lab, "plane", 0.40, 0.0, 1, angles[:400], rng)[0]
    assert np.std(averaged, ddof=1) < 0.02      # 100 samples: sigma / 10, plus jitter


@pytest.mark.parametrize("kind", TARGET_TYPES)
def test_the_ray_fan_resolves_every_scan(lab, dual_grid, kind):
    """Integration error of the shipped fan against one twelve times finer: below half an
    A/D step everywhere (boundaries bisected, cylinder glints integrated analytically)."""
    import dataclasses

    fine = dataclasses.replace(lab.sensor, ray_step_rad=math.radians(0.02))
    world = target_world(kind, 0.40, 7 * DEG, lab.targets)
    coarse_v = Simulator(lab.sensor, world, 2).expected_v(dual_grid)
    fine_v = Simulator(fine, world, 2).expected_v(dual_grid)
    assert np.abs(coarse_v - fine_v).max() < 0.5 * lab.sensor.electronics.lsb_v
