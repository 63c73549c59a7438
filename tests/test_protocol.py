"""The papers' protocols: counts, grids, ranges, azimuths, seeds."""

import math

import numpy as np
import pytest

from irmap.features import maxima
from irmap_robot.world import TARGET_TYPES

DEG = math.pi / 180


@pytest.mark.parametrize("n_sensors", [1, 2])
def test_references_cover_15_cm_to_each_maximum_range_at_azimuth_0(lab, n_sensors):
    refs = lab.references(n_sensors, seed=0)
    assert refs.n_sensors == n_sensors
    assert refs.scan_angle_rad.size == (1601 if n_sensors == 1 else 801)
    assert np.all(refs.truth_azimuth_rad == 0.0)
    for kind in TARGET_TYPES:
        r = refs.truth_range_m[refs.truth_type == kind]
        top = lab.max_range_m(kind, n_sensors)
        assert r[0] == pytest.approx(0.15)
        assert np.allclose(np.diff(r), 0.025)
        assert r[-1] <= top < r[-1] + 0.025
    assert refs.meta["seed"] == 0 and refs.meta["rig"] == ("single" if n_sensors == 1 else "dual")
    assert set(refs.meta["max_range_cm"]) == set(TARGET_TYPES)


def test_reference_step_is_configurable(lab):
    refs = lab.references(1, seed=0, step_m=0.10)
    r = refs.truth_range_m[refs.truth_type == "plane"]
    assert np.allclose(np.diff(r), 0.10)


def test_paper_a_draws_ranges_and_azimuths_in_the_protocol(small_lab):
    ds = small_lab.paper_a(seed=4)
    assert ds.n_scans == 12 and ds.n_sensors == 1
    for kind in TARGET_TYPES:
        m = ds.truth_type == kind
        assert m.sum() == 3
        assert np.all((ds.truth_range_m[m] >= 0.15) & (ds.truth_range_m[m] <= small_lab.max_range_m(kind, 1)))
    assert np.all(np.abs(ds.truth_azimuth_rad) <= 45 * DEG)
    assert ds.meta["seed"] == 4


def test_paper_b_keeps_every_pattern_inside_the_window(small_lab):
    ds = small_lab.paper_b(seed=5)
    assert ds.n_scans == 12 and ds.n_sensors == 2
    a = ds.scan_angle_rad
    assert a.size == 801 and a[0] == pytest.approx(-60 * DEG) and a[-1] == pytest.approx(60 * DEG)
    assert np.allclose(np.diff(a), 0.15 * DEG)
    for i in range(ds.n_scans):
        want = 2 if ds.truth_type[i] == "corner" else 1
        for v in ds.intensity_v[i]:
            pk = maxima(v, 0.1 * v.max())
            assert pk.size == want
            assert pk.min() > 0 and pk.max() < a.size - 1     # every maximum inside, with a flank
            assert v[0] < 0.9 * v[pk[0]] and v[-1] < 0.9 * v[pk[-1]]
    assert set(ds.meta["azimuth_deg"]) == set(TARGET_TYPES)


def test_same_seed_same_data_other_seed_other_data(small_lab):
    a, b, c = small_lab.paper_a(seed=7), small_lab.paper_a(seed=7), small_lab.paper_a(seed=8)
    np.testing.assert_array_equal(a.intensity_v, b.intensity_v)
    np.testing.assert_array_equal(a.truth_range_m, b.truth_range_m)
    assert not np.array_equal(a.truth_range_m, c.truth_range_m)


def test_reflectivity_spread_scales_the_targets(small_lab):
    ds = small_lab.paper_a(seed=1, reflectivity_spread=0.2)
    assert np.all(np.abs(ds.truth_reflectivity - 1) <= 0.2) and np.ptp(ds.truth_reflectivity) > 0
