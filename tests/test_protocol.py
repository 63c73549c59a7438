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


# -- nuisances ----------------------------------------------------------------------------
NUISANCE_KEYS = {"target_yaw_deg", "reflectivity_fraction", "gain_drift_fraction", "table_offset_deg", "jitter_deg",
                 "noise_factor_max", "specular_strength_fraction", "specular_width_fraction"}
HARD = {"target_yaw_deg": 3.0, "reflectivity_fraction": 0.12, "gain_drift_fraction": 0.08, "table_offset_deg": 0.3,
        "jitter_deg": 0.15, "noise_factor_max": 2.0, "specular_strength_fraction": 0.5, "specular_width_fraction": 0.3}


@pytest.mark.parametrize("protocol", ["paper-a", "paper-b", "paper-a-hard", "paper-b-hard"])
def test_every_test_set_records_its_nuisances_in_its_metadata(small_lab, tmp_path, protocol):
    from irmap.dataset import load, save

    ds = small_lab.test_set(protocol, seed=3)
    assert ds.meta["protocol"] == protocol
    back = load(save(ds, tmp_path / protocol))              # what a user reads from disk
    nz = back.meta["nuisances"]
    assert set(nz) == NUISANCE_KEYS
    if protocol.endswith("-hard"):
        assert nz == pytest.approx(HARD)
        draws = back.meta["nuisance_draws"]
        assert len(draws) == ds.n_scans
        gains = np.array([d["gain"] for d in draws])
        offsets = np.array([d["table_offset_deg"] for d in draws])
        noise = np.array([d["noise_factor"] for d in draws])
        faces = np.array([d["face_reflectivity"] for d in draws])
        yaw = np.array([d["yaw_deg"] for d in draws])
        assert np.all(np.abs(gains - 1) <= 0.08) and np.ptp(gains) > 0.02
        assert np.all(np.abs(offsets) <= 0.3) and np.ptp(offsets) > 0.05
        assert np.all((noise >= 1) & (noise <= 2)) and np.all(np.abs(faces - 1) <= 0.12)
        turned = np.isin(ds.truth_type, ["corner", "edge"])
        assert np.all(yaw[~turned] == 0) and np.all(np.abs(yaw[turned]) <= 3) and np.any(yaw[turned] != 0)
        np.testing.assert_allclose(back.truth_orientation_rad, np.radians(yaw))
    else:
        assert all(v == (1.0 if k == "noise_factor_max" else 0.0) for k, v in nz.items())
        assert "nuisance_draws" not in back.meta


@pytest.mark.parametrize("paper", ["paper-a", "paper-b"])
def test_a_hard_protocol_draws_the_papers_targets_and_changes_only_the_scans(small_lab, paper):
    clean, hard = small_lab.test_set(paper, seed=2), small_lab.test_set(paper + "-hard", seed=2)
    np.testing.assert_array_equal(clean.truth_type, hard.truth_type)
    np.testing.assert_array_equal(clean.truth_range_m, hard.truth_range_m)
    np.testing.assert_array_equal(clean.truth_azimuth_rad, hard.truth_azimuth_rad)
    assert np.abs(clean.intensity_v - hard.intensity_v).max() > 0.3
    again = small_lab.test_set(paper + "-hard", seed=2)
    np.testing.assert_array_equal(hard.intensity_v, again.intensity_v)      # seeded


def test_the_identity_draw_is_the_plain_target(lab):
    from irmap.protocol import NuisanceDraw, nuisance_world
    from irmap_robot.simulator import Simulator
    from irmap_robot.world import target_world

    angles = np.radians(np.arange(-40.0, 40.0, 0.5))
    for kind in TARGET_TYPES:
        plain = Simulator(lab.sensor, target_world(kind, 0.4, 0.1, lab.targets), 2).expected_v(angles)
        drawn = Simulator(lab.sensor, nuisance_world(kind, 0.4, 0.1, lab.targets, NuisanceDraw()), 2).expected_v(angles)
        np.testing.assert_allclose(drawn, plain, atol=1e-9)
        assert plain.max() > 1.0


def test_a_table_offset_is_the_target_turned_the_other_way(lab):
    from irmap.protocol import Nuisances, NuisanceDraw

    angles = np.radians(np.arange(-40.0, 40.0, 0.15))
    off = math.radians(0.3)
    draw = NuisanceDraw(table_offset_rad=off)
    a = lab._scan("edge", 0.2, 0.1, 2, angles, np.random.default_rng(5), draw=draw, nuisances=Nuisances())
    b = lab._scan("edge", 0.2, 0.1 - off, 2, angles, np.random.default_rng(5))
    np.testing.assert_allclose(a.intensity_v, b.intensity_v, atol=0.005)     # the same physics, the same draws
    np.testing.assert_array_equal(a.table_angle_rad, angles)                 # the commanded angles are recorded
    c = lab._scan("edge", 0.2, 0.1, 2, angles, np.random.default_rng(5))
    assert np.abs(a.intensity_v - c.intensity_v).max() > 0.2


def test_gain_and_face_reflectivity_scale_the_return(lab):
    from irmap.protocol import Nuisances, NuisanceDraw

    angles = np.radians(np.arange(-30.0, 30.0, 0.5))
    nz = Nuisances()
    base = lab.bound_problem("plane", 0.6, 0.0, 1, angles, NuisanceDraw(), nz)["model"](np.array([0.6, 0.0]))
    gained = lab.bound_problem("plane", 0.6, 0.0, 1, angles, NuisanceDraw(gain=1.1), nz)["model"](np.array([0.6, 0.0]))
    faced = lab.bound_problem("plane", 0.6, 0.0, 1, angles, NuisanceDraw(face_reflectivity=(1.1, 1, 1, 1)), nz)
    faced = faced["model"](np.array([0.6, 0.0]))
    offset = lab.sensor.electronics.offset_v
    top = int(np.argmax(base[0]))
    assert gained[0, top] - offset == pytest.approx(1.1 * (base[0, top] - offset), rel=1e-3)
    np.testing.assert_allclose(faced, gained, atol=1e-9)      # one face: the same as the gain


def test_nuisances_in_a_papers_protocol_are_refused_in_one_line(tmp_path):
    from irmap.protocol import load_protocol_config
    from irmap_robot.config import ConfigError, default_config_path

    text = default_config_path("protocols.yaml").read_text()
    bad = tmp_path / "p.yaml"
    bad.write_text(text.replace("  paper-a: &off\n    target_yaw_deg: 0.0", "  paper-a: &off\n    target_yaw_deg: 1.0"))
    with pytest.raises(ConfigError, match="paper-a: the papers' own protocols have every nuisance off"):
        load_protocol_config(bad)
    bad.write_text(text.replace("    gain_drift_fraction: 0.08", "    gain_drift_fraction: 0.08\n    gain_drfit: 1"))
    with pytest.raises(ConfigError, match="gain_drfit: unknown key"):
        load_protocol_config(bad)
