"""The global search of localisation and what a sensor should see: known answers on small maps."""

import math

import numpy as np

from irmap.landmarks import LandmarkEstimate, Observation, model
from irmap.localization import global_pose, local_map
from irmap.mapper import _Kept
from irmap.visibility import expected
from irmap_robot.geometry import between, compose

R = np.diag([0.003 ** 2, math.radians(0.5) ** 2])
COV = np.diag([1e-6, 1e-6])


def _point(i, kind, xy, radius=0.0):
    return LandmarkEstimate(i, kind, np.array(xy, float), COV, 9, True, radius_m=radius)


def _seen(pose, landmarks):
    """Exact detections (range, bearing) of ``landmarks`` from ``pose``, no table offset."""
    out = []
    for lm in landmarks:
        m = model(lm.type)
        z = m.predict(np.asarray(pose, float), lm.mean, (0.0, 0.0), lm.radius_m)
        out.append(Observation(lm.type, float(z[0]), float(z[1]), R))
    return out


def test_what_a_pose_should_have_seen_tells_two_poses_of_a_symmetric_map_apart():
    """Two triangles of corners 3 m apart, the same shape; a cylinder beside the second only.
    From the first, both poses explain the three corners; only with the sensor's reach does
    the search know that the second pose would have seen the cylinder, so it is not that."""
    tri = [(0.0, 0.0), (0.6, 0.0), (0.1, 0.25)]                # sides 0.6, 0.27, 0.56 m: no symmetry
    saved = [_point(i, "corner", p) for i, p in enumerate(tri)]
    saved += [_point(3 + i, "corner", (x + 3.0, y)) for i, (x, y) in enumerate(tri)]
    saved.append(_point(6, "cylinder", (3.2, 1.0), 0.048))
    truth = np.array([0.2, 0.6, 0.3])
    scans = [(np.zeros(3), _seen(truth, saved[:3]))] * 2
    blind = global_pose(scans, saved)
    assert blind.runner_up == blind.inliers == 6                          # either triangle: a tie
    reach = {"corner": (0.0, 1.0), "cylinder": (0.0, 1.0)}
    found = global_pose(scans, saved, reach_m=reach)
    assert np.allclose(found.pose, truth, atol=1e-6)
    assert found.inliers == 6 and found.runner_up <= 4                     # the other: 6 less 2 misses


def test_expected_landmarks_are_in_reach_on_their_wall_and_not_behind_another():
    wall = LandmarkEstimate(0, "plane", np.array([1.0, 0.0]), COV, 9, True, (-0.5, 0.5))     # x = 1, |y| <= 0.5
    near_pole = _point(1, "cylinder", (0.0, 0.6), 0.05)
    behind = _point(2, "cylinder", (1.5, 0.0), 0.05)
    saved = [wall, near_pole, behind]
    reach = {"plane": (0.0, 1.2), "cylinder": (0.0, 1.2)}
    assert expected((0.0, 0.0), saved, reach) == [0, 1]                   # the third is behind the wall
    assert expected((0.0, 0.0), saved, {"plane": (0.0, 0.9), "cylinder": (0.0, 1.2)}) == [1]   # wall 1 m off
    assert expected((0.0, 0.45), saved, reach, sd_m=0.02) == [1]          # its foot 5 cm from an end
    assert expected((0.0, 0.45), saved, reach) == [0, 1]


def test_a_kept_scan_is_carried_by_the_moves_and_its_covariance_is_the_moves_composed():
    """A scan kept three moves ago: where it was, seen from now, is the odometry's answer, and
    its covariance matches a Monte Carlo of the noisy moves (2 % on each entry's scale)."""
    moves = [np.array(u) for u in ((0.12, 0.01, 0.2), (0.1, 0.0, -0.4), (0.15, -0.02, 0.1))]
    q = np.diag([0.004 ** 2, 0.002 ** 2, math.radians(1.0) ** 2])
    kept = _Kept([])
    pose = np.array([0.3, -0.2, 0.4])
    for u in moves:
        kept.moved(u, q)
        pose = compose(pose, u)
    rel, cov = kept.in_present_frame()
    assert np.allclose(rel, between(pose, (0.3, -0.2, 0.4)), atol=1e-12)
    rng = np.random.default_rng(0)
    now = np.zeros((20000, 3))
    for u in moves:                                  # compose, for every draw at once
        v = u + rng.multivariate_normal(np.zeros(3), q, size=len(now))
        c, s = np.cos(now[:, 2]), np.sin(now[:, 2])
        now = np.stack([now[:, 0] + c * v[:, 0] - s * v[:, 1], now[:, 1] + s * v[:, 0] + c * v[:, 1],
                        now[:, 2] + v[:, 2]], axis=1)
    c, s = np.cos(now[:, 2]), np.sin(now[:, 2])       # between(now, origin)
    draws = np.stack([-c * now[:, 0] - s * now[:, 1], s * now[:, 0] - c * now[:, 1], -now[:, 2]], axis=1)
    mc = np.cov(draws.T)
    scale = np.sqrt(np.outer(np.diag(mc), np.diag(mc)))
    assert np.all(np.abs(cov - mc) < 0.05 * scale)


def test_a_scans_odometry_error_widens_its_local_landmarks():
    """A point seen from a scan whose pose in the present frame is uncertain: its covariance in
    the local map is the detection's plus the pose's, through the inverse model's Jacobian."""
    rel = np.array([-0.3, 0.1, 0.2])
    obs = [Observation("corner", 0.5, 0.3, R)]
    (_, mean0, cov0, _), = local_map([(rel, obs)])
    rel_cov = np.diag([0.01 ** 2, 0.02 ** 2, math.radians(2.0) ** 2])
    (_, mean1, cov1, _), = local_map([(rel, rel_cov, obs)])
    assert np.allclose(mean0, mean1)
    _, gx, _ = model("corner").inverse(rel, (0.5, 0.3))
    assert np.allclose(cov1 - cov0, gx @ rel_cov @ gx.T, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(cov1 - cov0) >= -1e-15) and np.trace(cov1) > 10 * np.trace(cov0)
