"""The landmark models: batched forms equal scalar ones, frames change as sightings do."""

import math

import numpy as np
import pytest

from irmap.landmarks import LANDMARK_TYPES, compatible, is_wall, model
from irmap_robot.geometry import compose, wrap


@pytest.mark.parametrize("kind", ["plane", "corner", "cylinder"])
def test_a_landmark_moved_to_another_frame_is_seen_alike_from_the_same_place(kind):
    """A landmark of frame B, moved into frame A (B's pose in A given), predicts from a robot
    pose composed into A the sighting it predicts in B; its covariance is carried by the
    transform's Jacobian (checked against finite differences)."""
    m = model(kind)
    rng = np.random.default_rng(1)
    for _ in range(20):
        pose, robot = rng.uniform([-2, -2, -3], [2, 2, 3]), rng.uniform([-1, -1, -3], [1, 1, 3])
        mean = np.array([rng.uniform(0.5, 3), rng.uniform(-3, 3)])
        a = rng.normal(size=(2, 2)) * 0.01
        cov = a @ a.T
        zb = m.predict(robot, mean, (0.05, 0.0), 0.03)
        ma, ca = m.transform(mean, cov, pose)
        za = m.predict(compose(pose, robot), ma, (0.05, 0.0), 0.03)
        np.testing.assert_allclose([za[0], wrap(za[1] - zb[1])], [zb[0], 0.0], atol=1e-12)
        eps, j = 1e-6, np.empty((2, 2))
        for k in range(2):
            d = np.zeros(2)
            d[k] = eps
            j[:, k] = m.difference(m.transform(mean + d, cov, pose)[0], m.transform(mean - d, cov, pose)[0]) / (2 * eps)
        np.testing.assert_allclose(ca, j @ cov @ j.T, rtol=1e-6, atol=1e-14)


def test_the_registry_knows_every_type_and_refuses_others():
    assert all(model(t) is not None for t in LANDMARK_TYPES)
    assert [is_wall(t) for t in LANDMARK_TYPES] == [True, False, False, False, False]
    assert compatible("edge") == ("edge", "cylinder")
    with pytest.raises(ValueError, match="unknown landmark type 'door'"):
        model("door")


def test_a_wall_written_either_way_is_the_same_line():
    wall = model("plane")
    cov = np.array([[1e-4, 2e-5], [2e-5, 1e-6]])
    mean, c = wall.canonical(np.array([-1.5, 0.3]), cov)
    assert mean[0] == pytest.approx(1.5) and mean[1] == pytest.approx(0.3 - math.pi)
    assert c[0, 1] == pytest.approx(-2e-5)
    np.testing.assert_allclose(wall.difference(np.array([-1.5, 0.3]), mean), 0.0, atol=1e-15)
