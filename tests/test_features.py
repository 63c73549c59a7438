"""Scan features on synthetic scans with known answers, and under noise."""

import math

import numpy as np
import pytest

from irmap.features import central, cog, dip, humps, intersection, noise_level, peak

A = np.radians(np.linspace(-60, 60, 801))
DEG = math.pi / 180


def gauss(centre_deg, width_deg=6.0, height=4.0):
    return height * np.exp(-0.5 * ((A - centre_deg * DEG) / (width_deg * DEG)) ** 2)


def test_peak_between_grid_points_and_on_a_saturated_top():
    angle, level = peak(A, gauss(7.07))
    assert angle == pytest.approx(7.07 * DEG, abs=0.01 * DEG)
    assert level == pytest.approx(4.0, rel=0.02)
    flat = np.minimum(gauss(-12.0, 10.0, 20.0), 10.7)
    assert peak(A, flat)[0] == pytest.approx(-12.0 * DEG, abs=0.08 * DEG)
    assert humps(flat, 0.0).size == 1


def test_dip_cog_and_intersection_known_values():
    double = gauss(-40, 25) + gauss(40, 25)
    angle, level = dip(A, double, 0.0)
    assert angle == pytest.approx(0.0, abs=0.02 * DEG)
    assert level == pytest.approx(double[400], rel=0.01)
    assert cog(A, gauss(3.0)) == pytest.approx(3.0 * DEG, abs=0.01 * DEG)
    left, right = gauss(-8.0), gauss(8.0)
    cross = intersection(A, left, right, -8 * DEG, 8 * DEG)
    assert cross[0] == pytest.approx(0.0, abs=1e-9)
    assert cross[1] == pytest.approx(4.0 * math.exp(-0.5 * (8 / 6) ** 2), rel=1e-3)
    assert intersection(A, gauss(-8.0), gauss(-8.0, height=2.0), -8 * DEG, -7 * DEG) is None


@pytest.mark.parametrize("seed", range(5))
def test_hump_counting_and_noise_estimate_under_noise(seed):
    rng = np.random.default_rng(seed)
    sigma = 0.05
    noisy_double = gauss(-20, 12) + gauss(20, 12) + rng.normal(0, sigma, A.size)
    noisy_single = gauss(5, 10) + rng.normal(0, sigma, A.size)
    assert noise_level(noisy_single) == pytest.approx(sigma, rel=0.15)
    assert humps(noisy_double).size == 2
    assert humps(noisy_single).size == 1
    c = central(A, noisy_double)
    assert c.double_humped and abs(c.angle_rad) < 0.5 * DEG
    assert abs(central(A, noisy_single).angle_rad - 5 * DEG) < 0.3 * DEG


def test_parabola_vertex_matches_a_direct_least_squares_fit():
    """The closed-form normal equations give numpy's least-squares parabola."""
    from irmap.features import _vertex

    rng = np.random.default_rng(3)
    a = np.linspace(-0.3, 0.3, 41)
    v = 2.0 - 5.0 * (a - 0.04) ** 2 + rng.normal(0, 0.002, a.size)
    c2, c1, c0 = np.polyfit(a - a[20], v, 2)
    xv = -c1 / (2 * c2)
    angle, level = _vertex(a, v, 0, a.size - 1, 20, maximum=True)
    assert angle == pytest.approx(a[20] + xv, abs=1e-12)
    assert level == pytest.approx(c0 + c1 * xv + c2 * xv ** 2, abs=1e-12)
