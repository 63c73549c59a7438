"""The Cramér-Rao bound: its algebra on known cases, and against a Monte Carlo of an
estimator where the bound is easy to reach (a plane, noise only)."""

import dataclasses
import math

import numpy as np
import pytest

from irmap.limits import bound_covariance, expected_abs_error, fisher_information, jacobian, scan_bounds
from irmap.protocol import Lab, Nuisances, NuisanceDraw
from irmap_robot.simulator import Simulator
from irmap_robot.world import target_world


def test_a_linear_model_has_the_least_squares_covariance():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(30, 3))
    var = rng.uniform(0.5, 2.0, 30)
    jac = jacobian(lambda x: a @ x, np.zeros(3), np.full(3, 0.1))
    np.testing.assert_allclose(jac, a.T, atol=1e-12)
    cov = bound_covariance(fisher_information(jac, var), np.full(3, np.inf))
    np.testing.assert_allclose(cov, np.linalg.inv(a.T @ np.diag(1 / var) @ a), rtol=1e-10)


def test_a_prior_adds_its_information_and_holds_what_the_data_cannot_see():
    # two parameters the data see only as their sum: the prior on the second decides the first
    jac = np.array([[1.0, 1.0, 1.0], [1.0, 1.0, 1.0]])
    cov = bound_covariance(fisher_information(jac, np.full(3, 0.03)), np.array([np.inf, 0.04]))
    assert cov[0, 0] == pytest.approx(0.01 + 0.04)          # the data's variance plus the prior's
    assert cov[1, 1] == pytest.approx(0.04)                 # the first is free: the data say nothing of it
    both = bound_covariance(fisher_information(jac, np.full(3, 0.03)), np.array([0.04, 0.04]))
    assert both[1, 1] == pytest.approx(1 / (1 / 0.04 + 1 / (0.01 + 0.04)))   # each prior informs the other
    assert np.all(np.isinf(bound_covariance(fisher_information(jac, np.full(3, 0.03)), np.full(2, np.inf))))
    assert expected_abs_error(1.0) == pytest.approx(math.sqrt(2 / math.pi))


@pytest.fixture(scope="module")
def plain_lab(sensor, targets, lab):
    """One sample per position and no table jitter: the noise alone, large enough to measure."""
    el = dataclasses.replace(sensor.electronics, samples_per_position=1)
    quiet = dataclasses.replace(sensor, electronics=el, jitter_rad=0.0)
    return Lab(quiet, targets, lab.protocol)


def _least_squares(model, x0, steps, scan, iterations=4):
    x = np.array(x0, float)
    for _ in range(iterations):                        # Gauss-Newton on the forward model itself
        jac = jacobian(model, x, steps)
        r = scan.ravel() - model(x).ravel()
        x = x + np.linalg.lstsq(jac.T, r, rcond=None)[0]
    return x


def test_the_bound_is_the_spread_of_a_least_squares_fit_of_a_plane(plain_lab):
    """Noisy scans of a plane from the simulator (noise, A/D, rails), each fitted in range
    and azimuth by least squares on the noise-free model: the fits' spread is the bound."""
    angles = np.radians(np.arange(-12.0, 12.0 + 1e-9, 0.5))
    r0, a0 = 0.55, math.radians(2.0)
    pb = plain_lab.bound_problem("plane", r0, a0, 1, angles)
    assert pb["names"] == ("range_m", "azimuth_rad")
    cov = scan_bounds(pb["model"], pb["x"], pb["steps"], pb["prior_var"], pb["variance"])
    sd = np.sqrt(np.diag(cov))
    sim = Simulator(plain_lab.sensor, target_world("plane", r0, a0, plain_lab.targets), 1, rng=np.random.default_rng(1))
    keep = pb["positions"]
    assert keep.sum() > 30
    fits = []
    for _ in range(150):
        scan = sim.scan(angles).intensity_v[:, keep]
        fits.append(_least_squares(pb["model"], pb["x"], pb["steps"], scan))
    fits = np.array(fits)
    spread = fits.std(axis=0, ddof=1)
    assert abs(fits[:, 0].mean() - r0) < 3 * sd[0] / math.sqrt(150) + 1e-4     # unbiased
    # 150 trials: the spread's own standard error is about 6 %
    assert spread[0] == pytest.approx(sd[0], rel=0.2)
    assert spread[1] == pytest.approx(sd[1], rel=0.2)
    assert 1e-4 < sd[0] < 1e-2 and math.radians(0.005) < sd[1] < math.radians(1.0)   # a real, measurable bound


def test_a_table_offset_floors_the_azimuth_at_its_prior(lab):
    angles = lab.protocol.grid(2).angles()
    nz = Nuisances(table_offset_rad=math.radians(0.3))
    pb = lab.bound_problem("cylinder", 0.3, 0.05, 2, angles, NuisanceDraw(), nz)
    assert pb["names"] == ("range_m", "azimuth_rad", "table_offset_rad")
    cov = scan_bounds(pb["model"], pb["x"], pb["steps"], pb["prior_var"], pb["variance"])
    clean = lab.bound_problem("cylinder", 0.3, 0.05, 2, angles)
    c0 = scan_bounds(clean["model"], clean["x"], clean["steps"], clean["prior_var"], clean["variance"])
    prior = math.radians(0.3) ** 2 / 3
    assert cov[1, 1] == pytest.approx(c0[1, 1] + prior, rel=0.02)     # the scan cannot see the offset
    assert cov[0, 0] == pytest.approx(c0[0, 0], rel=0.02)


def test_a_free_gain_costs_a_plane_its_range_and_two_sensors_less(lab):
    nz = Nuisances(gain_drift_fraction=0.08)
    out = {}
    for n in (1, 2):
        angles = lab.protocol.grid(n).angles()
        pb = lab.bound_problem("edge", 0.3, 0.0, n, angles, NuisanceDraw(), nz)
        known = lab.bound_problem("edge", 0.3, 0.0, n, angles)
        out[n] = [math.sqrt(scan_bounds(p["model"], p["x"], p["steps"], p["prior_var"], p["variance"])[0, 0])
                  for p in (known, pb)]
    for n in (1, 2):
        assert out[n][1] > 1.5 * out[n][0]           # the gain takes range information away
    assert out[2][1] < out[1][1]                     # the parallax gives some back


def test_the_limits_command_prints_the_bound_beside_each_method(tmp_path, capsys):
    import json

    from irmap.cli import main
    from irmap_robot.config import default_config_path

    text = default_config_path("protocols.yaml").read_text()
    small = tmp_path / "protocols.yaml"
    small.write_text(text.replace("scans_per_type: 40", "scans_per_type: 2"))
    assert main(["limits", "--protocol", "paper-b-hard", "--method", "best", "--protocols", str(small), "-q",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["protocol"] == "paper-b-hard" and out["nuisances"]["gain_drift_fraction"] == 0.08
    b = out["bound"]
    # the table offset (+-0.3 deg, sigma 0.17 deg) floors every azimuth: 0.8 sigma as a mean error
    assert all(0.13 < b[t]["azimuth_bound_deg"] < 0.2 for t in ("plane", "corner", "edge", "cylinder"))
    assert all(0 < b[t]["range_bound_cm"] < 2 for t in ("plane", "corner", "edge", "cylinder"))
    best = out["methods"]["best"]
    assert best["accuracy"] == 1.0 and best["range_ratio"] > 0.3 and best["azimuth_ratio"] >= 1.0
    assert main(["limits", "--protocol", "paper-a", "--method", "rules"]) == 2
    assert capsys.readouterr().err.strip().count("\n") == 0          # one line, no traceback
