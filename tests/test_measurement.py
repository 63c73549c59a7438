"""Measurement models: analytic Jacobians against finite differences, inverse round trips."""

import math

import numpy as np
import pytest

from irmap_robot.geometry import difference, wrap
from irmap.measurement import (cylinder_h, cylinder_inverse, cylinder_jacobians, point_h, point_inverse,
                               point_jacobians, wall_h, wall_inverse, wall_jacobians)

OFFSET = (0.12, -0.03)
EPS = 1e-6


def numeric(f, x0):
    """Central differences of f (returning (2,)) at x0; angle rows wrapped."""
    x0 = np.asarray(x0, dtype=float)
    cols = []
    for i in range(x0.size):
        dx = np.zeros_like(x0)
        dx[i] = EPS
        a, b = f(x0 + dx), f(x0 - dx)
        d = a - b
        d[1] = difference(a[1], b[1])
        cols.append(d / (2 * EPS))
    return np.stack(cols, axis=1)


def cases(seed, n=200):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        pose = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-math.pi, math.pi)])
        target = pose[:2] + rng.uniform(0.3, 1.5) * np.array([math.cos(a := rng.uniform(-math.pi, math.pi)), math.sin(a)])
        yield pose, target


@pytest.mark.parametrize("seed", [0, 1])
def test_point_jacobians_and_round_trip(seed):
    for pose, p in cases(seed):
        hx, hp = point_jacobians(pose, p, OFFSET)
        np.testing.assert_allclose(hx, numeric(lambda q: point_h(q, p, OFFSET), pose), atol=1e-6)
        np.testing.assert_allclose(hp, numeric(lambda q: point_h(pose, q, OFFSET), p), atol=1e-6)
        z = point_h(pose, p, OFFSET)
        back, gx, gz = point_inverse(pose, z, OFFSET)
        np.testing.assert_allclose(back, p, atol=1e-12)
        np.testing.assert_allclose(gx, numeric(lambda q: point_inverse(q, z, OFFSET)[0], pose), atol=1e-6)
        np.testing.assert_allclose(gz, numeric(lambda q: point_inverse(pose, q, OFFSET)[0], z), atol=1e-6)


@pytest.mark.parametrize("seed", [2, 3])
def test_cylinder_jacobians_and_round_trip(seed):
    radius = 0.048
    for pose, c in cases(seed):
        hx, hc = cylinder_jacobians(pose, c, radius, OFFSET)
        np.testing.assert_allclose(hx, numeric(lambda q: cylinder_h(q, c, radius, OFFSET), pose), atol=1e-6)
        np.testing.assert_allclose(hc, numeric(lambda q: cylinder_h(pose, q, radius, OFFSET), c), atol=1e-6)
        z = cylinder_h(pose, c, radius, OFFSET)
        np.testing.assert_allclose(cylinder_inverse(pose, z, radius, OFFSET)[0], c, atol=1e-12)


@pytest.mark.parametrize("seed", [4, 5])
def test_wall_jacobians_and_round_trip(seed):
    rng = np.random.default_rng(seed)
    for pose, _ in cases(seed):
        line = np.array([rng.uniform(0.5, 4.0), rng.uniform(-math.pi, math.pi)])
        hx, hl = wall_jacobians(pose, line, OFFSET)
        np.testing.assert_allclose(hx, numeric(lambda q: wall_h(q, line, OFFSET), pose), atol=1e-6)
        np.testing.assert_allclose(hl, numeric(lambda q: wall_h(pose, q, OFFSET), line), atol=1e-6)
        z = wall_h(pose, line, OFFSET)
        back, gx, gz = wall_inverse(pose, z, OFFSET)
        np.testing.assert_allclose(back, line, atol=1e-9)
        np.testing.assert_allclose(gx, numeric(lambda q: wall_inverse(q, z, OFFSET)[0], pose), atol=1e-6)
        np.testing.assert_allclose(gz, numeric(lambda q: wall_inverse(pose, q, OFFSET)[0], z), atol=1e-6)


def test_known_values_and_angles_at_pi():
    # a robot at the origin facing +y, table 10 cm ahead: a point 1 m further ahead
    z = point_h((0.0, 0.0, math.pi / 2), (0.0, 1.1), (0.1, 0.0))
    assert z == pytest.approx([1.0, 0.0])
    # the wall x = 2 seen from (0.5, 0) facing +x: 1.5 m straight ahead
    assert wall_h((0.5, 0.0, 0.0), (2.0, 0.0)) == pytest.approx([1.5, 0.0])
    # ... and from beyond it the normal points back
    assert wall_h((3.0, 0.0, 0.0), (2.0, 0.0)) == pytest.approx([1.0, -math.pi])
    assert wrap(math.pi) == pytest.approx(-math.pi)
    assert difference(-math.pi + 0.005, math.pi - 0.002) == pytest.approx(0.007)
