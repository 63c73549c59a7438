"""The EKF mapper on synthetic detections: known truth in, map out, in both modes."""

import math

import numpy as np
import pytest

from irmap import measurement as mm
from irmap_robot.angles import wrap
from irmap.mapper import Mapper, Observation, compose, compose_jacobians

OFFSET = (0.05, 0.0)
R = np.diag([0.003 ** 2, math.radians(0.5) ** 2])
U_COV = np.diag([0.004 ** 2, 0.004 ** 2, math.radians(0.5) ** 2])

WALLS = [(2.0, 0.0), (1.5, math.pi / 2), (2.0, math.pi), (1.5, -math.pi / 2)]   # a 4 m x 3 m room
POINTS = [("corner", (2.0, 1.5)), ("corner", (-2.0, -1.5)), ("edge", (0.8, 0.6)), ("edge", (-0.6, 0.7)),
          ("cylinder", (0.9, -0.7)), ("cylinder", (-1.0, -0.2))]


def observe(pose, rng, reach=1.3):
    """Noisy detections of every landmark within reach, from the exact models."""
    out = []
    for rho, phi in WALLS:
        z = mm.wall_h(pose, (rho, phi), OFFSET)
        if z[0] < reach:
            out.append(("plane", (rho, phi), z))
    for kind, p in POINTS:
        z = mm.cylinder_h(pose, p, 0.048, OFFSET) if kind == "cylinder" else mm.point_h(pose, p, OFFSET)
        if z[0] < reach:
            out.append((kind, p, z))
    obs = []
    for kind, truth, z in out:
        noisy = z + rng.multivariate_normal([0, 0], R)
        obs.append((Observation(kind, noisy[0], wrap(noisy[1]), R), kind, truth))
    return obs


def trajectory(n=60):
    """A loop around the room's middle: (pose, increment) pairs."""
    poses = [np.array([1.0 * math.cos(t), 0.7 * math.sin(t), wrap(t + math.pi / 2)])
             for t in np.linspace(0, 2 * math.pi, n)]
    incs = []
    for a, b in zip(poses[:-1], poses[1:]):
        c, s = math.cos(a[2]), math.sin(a[2])
        d = b[:2] - a[:2]
        incs.append(np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], wrap(b[2] - a[2])]))
    return poses, incs


def run(mode, seed):
    rng = np.random.default_rng(seed)
    poses, incs = trajectory()
    m = Mapper(mode, pose=poses[0], pose_covariance=np.diag([1e-8, 1e-8, 1e-8]), offset_m=OFFSET)
    truth_of = {}
    seen = {}
    single_err = []
    for k, pose in enumerate(poses):
        if k:
            noisy_u = incs[k - 1] + rng.multivariate_normal([0, 0, 0], U_COV)
            if mode == "slam":
                m.move(noisy_u, U_COV)
            else:
                m.set_pose(pose)
        obs = observe(pose, rng)
        ids = m.update([o for o, _, _ in obs])
        for (o, kind, truth), i in zip(obs, ids):
            seen[(kind, tuple(truth))] = seen.get((kind, tuple(truth)), 0) + 1
            if i is not None:
                truth_of.setdefault(i, set()).add((kind, tuple(truth)))
            if kind != "plane":
                p, _, _ = (mm.cylinder_inverse(pose, (o.range_m, o.azimuth_rad), 0.048, OFFSET) if kind == "cylinder"
                           else mm.point_inverse(pose, (o.range_m, o.azimuth_rad), OFFSET))
                single_err.append(np.hypot(*(p - np.asarray(truth))))
    m.expected = {t for t, n in seen.items() if n >= m.confirm_after}
    return m, truth_of, single_err, poses[-1]


@pytest.mark.parametrize("mode", ["known", "slam"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_map_recovers_every_landmark_once_and_beats_single_detections(mode, seed):
    m, truth_of, single_err, final_pose = run(mode, seed)
    est = m.estimates()
    assert all(len(t) == 1 for t in truth_of.values()), "a landmark was fed by two truths"
    truths = [next(iter(truth_of[e.id])) for e in est]
    assert len(truths) == len(set(truths)), "duplicate landmarks"
    assert set(truths) == m.expected and len(m.expected) >= 8       # every landmark seen 3 times, no phantom
    point_err = []
    for e, (kind, truth) in zip(est, truths):
        assert e.type == kind
        if kind == "plane":
            assert abs(e.mean[0] - truth[0]) < 0.005 and abs(wrap(e.mean[1] - truth[1])) < math.radians(0.5)
        else:
            point_err.append(np.hypot(*(e.mean - np.asarray(truth))))
    # fusion beats single detections; in SLAM the pose's drift is common to the whole map
    ratio = np.sqrt(np.mean(np.square(point_err))) / np.sqrt(np.mean(np.square(single_err)))
    assert ratio < (0.5 if mode == "known" else 0.8)
    assert np.median(m.nis) < 2.5                     # chi-square(2) median is 1.39
    if mode == "slam":
        assert np.hypot(*(m.pose[:2] - final_pose[:2])) < 0.02


def test_landmark_nees_is_consistent_over_monte_carlo_runs():
    nees = []
    for seed in range(12):
        m, truth_of, _, _ = run("known", 100 + seed)
        for e in m.estimates():
            kind, truth = next(iter(truth_of[e.id]))
            d = e.mean - np.asarray(truth)
            if kind == "plane":
                d[1] = wrap(d[1])
            nees.append(float(d @ np.linalg.solve(e.covariance, d)))
    n = len(nees)
    # the mean of n chi-square(2) values lies in 2 +- 2*sqrt(4/n) at about 95 %
    assert abs(np.mean(nees) - 2.0) < 2 * math.sqrt(4.0 / n)


def test_motion_jacobians_against_finite_differences():
    rng = np.random.default_rng(0)
    for _ in range(100):
        pose = rng.uniform([-2, -2, -math.pi], [2, 2, math.pi])
        u = rng.uniform([-0.2, -0.1, -0.5], [0.2, 0.1, 0.5])
        fx, fu = compose_jacobians(pose, u)
        for jac, f, x0 in ((fx, lambda q: compose(q, u), pose), (fu, lambda q: compose(pose, q), u)):
            num = np.zeros((3, 3))
            for i in range(3):
                d = np.zeros(3)
                d[i] = 1e-6
                a, b = f(x0 + d), f(x0 - d)
                diff = a - b
                diff[2] = wrap(diff[2])
                num[:, i] = diff / 2e-6
            np.testing.assert_allclose(jac, num, atol=1e-6)


def test_azimuth_near_pi_associates_with_the_same_landmark():
    m = Mapper("known", offset_m=(0.0, 0.0), confirm_after=1)
    m.set_pose((0.0, 0.0, 0.0))
    cov = np.diag([1e-4, 1e-4])
    first = m.update([Observation("corner", 1.0, math.pi - 0.002, cov)])
    second = m.update([Observation("corner", 1.0, -math.pi + 0.004, cov)])
    assert first == second == [0] and len(m.estimates()) == 1
    assert abs(wrap(math.atan2(m.estimates()[0].mean[1], m.estimates()[0].mean[0]) - math.pi)) < 0.003


def test_an_edge_inside_a_walls_observed_extent_is_not_confirmed():
    """A wall y = 1 seen from x = 0..2 m; an 'edge' on it at x = 1 m (a change of surface) is
    left unconfirmed, one at the wall's end (x = 2.1 m, beyond what was seen) is confirmed."""
    m = Mapper("known", confirm_after=3)
    r = np.diag([0.002 ** 2, math.radians(0.2) ** 2])
    for x in np.linspace(0.0, 2.0, 9):
        m.set_pose((x, 0.6, 0.0))
        obs = [Observation("plane", *mm.wall_h((x, 0.6, 0.0), (1.0, math.pi / 2)), r)]
        for p in ((1.0, 1.0), (2.1, 1.0)):
            z = mm.point_h((x, 0.6, 0.0), p)
            if z[0] < 0.8:
                obs.append(Observation("edge", z[0], z[1], r))
        m.update(obs)
    kept = {tuple(np.round(lm.mean, 2)): lm.confirmed for lm in m.estimates(confirmed_only=False) if lm.type == "edge"}
    assert kept == {(1.0, 1.0): False, (2.1, 1.0): True}
    assert [lm.type for lm in m.estimates()] == ["plane", "edge"]


def test_two_points_the_new_gate_cannot_tell_apart_are_one_landmark_on_the_map():
    """Two corner landmarks 5 mm apart (made apart by hand) with 1 cm sigmas: the map shows
    the one seen more often; 20 cm apart, both."""
    m = Mapper("known", confirm_after=1)
    r = np.diag([0.01 ** 2, math.radians(1.0) ** 2])
    for p in ((1.0, 0.0), (1.0, 0.0), (1.0, 0.0)):
        m.update([Observation("corner", *mm.point_h((0.0, 0.0, 0.0), p), r)])
    m._add("corner", 0.0, mm.point_h((0.0, 0.0, 0.0), (1.005, 0.0)), r)
    m._add("corner", 0.0, mm.point_h((0.0, 0.0, 0.0), (1.0, 0.2)), r)
    shown = [tuple(np.round(lm.mean, 3)) for lm in m.estimates()]
    assert shown == [(1.0, 0.0), (1.0, 0.2)]
    assert len(m.estimates(confirmed_only=False)) == 3


def wall_seen_from_0_to_1_m():
    """A known-poses mapper (confirming at one sighting) that has seen the wall y = 1 from
    (x, 0.5) for x = 0, 0.25 .. 1 m; and the detections' covariance."""
    m = Mapper("known", confirm_after=1)
    r = np.diag([0.002 ** 2, math.radians(0.2) ** 2])
    for x in np.linspace(0.0, 1.0, 5):
        m.set_pose((x, 0.5, 0.0))
        m.update([Observation("plane", *mm.wall_h((x, 0.5, 0.0), (1.0, math.pi / 2)), r)])
    return m, r


def test_two_walls_the_new_gate_cannot_tell_apart_are_one_line_on_the_map():
    """The wall y = 1 seen from x = 0..1 m, then a second landmark of it (made apart by hand,
    0.2 deg and 1 mm off, as a heading's drift makes one) seen from x = 1.5..2 m: the map shows
    the first, with both extents. A wall 5 cm off, or 1 deg off, stays a wall of its own."""
    m, r = wall_seen_from_0_to_1_m()
    m.set_pose((1.5, 0.5, 0.0))
    m._add("plane", 0.0, mm.wall_h((1.5, 0.5, 0.0), (1.001, math.pi / 2 + math.radians(0.2))), r)
    m._add("plane", 0.0, mm.wall_h((1.5, 0.5, 0.0), (1.05, math.pi / 2)), r)
    m._add("plane", 0.0, mm.wall_h((1.5, 0.5, 0.0), (1.0, math.pi / 2 + math.radians(1.0))), r)
    m.set_pose((2.0, 0.5, 0.0))
    m.update([Observation("plane", *mm.wall_h((2.0, 0.5, 0.0), (1.001, math.pi / 2 + math.radians(0.2))), r)])
    walls = m.estimates()
    assert len(m.estimates(confirmed_only=False)) == 4
    assert [(round(w.mean[0], 3), round(math.degrees(w.mean[1]), 1)) for w in walls] == [(1.0, 90.0), (1.05, 90.0),
                                                                                         (1.0, 91.0)]
    assert walls[0].sightings == 5
    lo, hi = walls[0].extent_m                          # along the line: -x sin(phi) + y cos(phi) = -x
    assert lo == pytest.approx(-2.0, abs=0.01) and hi == pytest.approx(0.0, abs=1e-9)


def test_a_wall_written_the_other_way_is_compared_in_the_same_form_covariance_and_all():
    """(-rho, phi + pi) is the same line as (rho, phi): its rho-phi covariance changes sign with
    rho, and so do the positions along it. b's difference from a lies along b's correlation
    once b is turned, so the two are one line; left unturned, 2,000 apart."""
    from irmap.mapper import LandmarkEstimate
    m = Mapper("known")
    a = LandmarkEstimate(0, "plane", np.array([1.0, math.pi / 2]), np.diag([1e-8, 1e-8]), 9, True, (-1.0, 0.0))
    turned = np.array([[1e-4, -0.999e-4], [-0.999e-4, 1e-4]])     # b as stored: (-rho, phi + pi)
    b = LandmarkEstimate(1, "plane", np.array([-1.01, -math.pi / 2 + 0.01]), turned, 4, True, (0.5, 1.5))
    feet = m._one_line_once([a, b], {0: np.array([-1.0, 0.0]), 1: np.array([0.5, 1.5])})
    assert (a.confirmed, b.confirmed) == (True, False)
    assert a.extent_m == (-1.5, 0.0)
    np.testing.assert_array_equal(feet[0], [-1.0, 0.0, -0.5, -1.5])
    c = LandmarkEstimate(2, "plane", np.array([-1.01, -math.pi / 2 - 0.01]), turned, 4, True, (0.5, 1.5))
    m._one_line_once([a, c], {0: np.array([0.0]), 2: np.array([1.0])})
    assert c.confirmed                                  # its difference runs across its correlation


def test_an_edge_between_two_landmarks_of_one_wall_is_inside_the_merged_wall():
    """The wall y = 1 seen from x = 0..1 m and, as a second landmark 0.2 deg off, from
    x = 1.5..2 m; an 'edge' at x = 1.25 m, between them, is a change of surface on the one wall
    the map shows, so it stays unconfirmed."""
    m, r = wall_seen_from_0_to_1_m()
    m.set_pose((1.5, 0.5, 0.0))
    m._add("plane", 0.0, mm.wall_h((1.5, 0.5, 0.0), (1.001, math.pi / 2 + math.radians(0.2))), r)
    for x in (1.75, 2.0):
        m.set_pose((x, 0.5, 0.0))
        m.update([Observation("plane", *mm.wall_h((x, 0.5, 0.0), (1.001, math.pi / 2 + math.radians(0.2))), r)])
    m.set_pose((1.25, 0.5, 0.0))
    m._add("edge", 0.0, mm.point_h((1.25, 0.5, 0.0), (1.25, 1.0)), r)
    assert [lm.type for lm in m.estimates()] == ["plane"]
    assert [lm.type for lm in m.estimates(confirmed_only=False)] == ["plane", "plane", "edge"]


def test_the_factored_update_of_large_maps_equals_filterpys():
    """The same SLAM session through filterpy's dense update and through the O(n^2) factored
    one gives the same state and covariance (to rounding)."""
    rng = np.random.default_rng(4)
    pts = rng.uniform(-1.0, 1.0, (25, 2))
    maps = []
    for limit in (10 ** 9, 0):
        m = Mapper("slam", pose=(0.0, 0.0, 0.0), pose_covariance=np.diag([1e-4, 1e-4, 1e-4]))
        m.dense_update_max_states = limit
        r = np.diag([0.003 ** 2, math.radians(0.3) ** 2])
        local = np.random.default_rng(9)
        for k in range(6):
            if k:
                m.move((0.05, 0.0, 0.02), np.diag([1e-5, 1e-5, 1e-5]))
            obs = [Observation("corner", *(mm.point_h(m.pose, p) + local.normal(0, [0.003, 0.005])), r) for p in pts]
            m.update(obs)
        maps.append((m.ekf.x.copy(), m.ekf.P.copy()))
    (xa, pa), (xb, pb) = maps
    assert xa.shape == xb.shape == (3 + 2 * 25, 1)
    np.testing.assert_allclose(xb, xa, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pb, pa, rtol=0, atol=1e-15)


def _distance_one_by_one(m, lm, z, r):
    """The squared Mahalanobis distance of z to one landmark from the scalar models."""
    pose = m.pose
    mean, _ = m._mean_cov(lm)
    if lm.type == "plane":
        h, (hx, hl) = mm.wall_h(pose, mean, m.offset_m), mm.wall_jacobians(pose, mean, m.offset_m)
    elif lm.type == "cylinder":
        h = mm.cylinder_h(pose, mean, lm.radius_m, m.offset_m)
        hx, hl = mm.cylinder_jacobians(pose, mean, lm.radius_m, m.offset_m)
    else:
        h, (hx, hl) = mm.point_h(pose, mean, m.offset_m), mm.point_jacobians(pose, mean, m.offset_m)
    nu = z - h
    nu[1] = wrap(nu[1])
    if m.mode == "slam":
        idx = np.r_[0:3, lm.slot:lm.slot + 2]
        hh = np.hstack([hx, hl])
        s = hh @ m.ekf.P[np.ix_(idx, idx)] @ hh.T + r
    else:
        s = hl @ lm.ekf.P @ hl.T + hx @ m.pose_covariance @ hx.T + r
    return float(nu @ np.linalg.solve(s, nu))


@pytest.mark.parametrize("mode", ["slam", "known"])
def test_the_batched_association_distances_equal_the_one_by_one_ones(mode):
    """Corners, edges and cylinders (with their radii), and walls on either side of the
    table, scored at once give the Mahalanobis distances of the scalar models, landmark by
    landmark, with residuals that wrap at +-pi."""
    rng = np.random.default_rng(2)
    m = Mapper(mode, pose=(0.3, -0.2, 0.4), pose_covariance=np.diag([1e-4, 2e-4, 3e-4]), offset_m=(0.05, 0.01))
    r = np.diag([0.004 ** 2, math.radians(0.4) ** 2])
    for k, p in enumerate(rng.uniform(-1.5, 1.5, (12, 2))):
        kind = ("corner", "edge", "cylinder")[k % 3]
        z = mm.point_h(m.pose, p, m.offset_m)
        m._add(kind, 0.02 + 0.01 * k if kind == "cylinder" else 0.0, np.array([z[0], z[1]]), r)
    for z in rng.uniform((0.2, -math.pi), (2.0, math.pi), (6, 2)):
        m._add("plane", 0.0, z, r)
    m._add("plane", 0.0, np.array([0.02, -0.4]), r)              # the normal along +x, 2 cm ahead
    if mode == "slam":
        m.move((0.1, 0.02, 0.1), np.diag([1e-4, 1e-4, 1e-4]))
    else:
        m.set_pose((0.35, -0.2, 0.45), np.diag([1e-4, 1e-4, 2e-4]))
    points = [lm for lm in m.landmarks if lm.type != "plane"]
    walls = [lm for lm in m.landmarks if lm.type == "plane"]
    # the move takes the table past the last wall: it is seen from its other side
    s, _ = mm.sensor_position(m.pose, m.offset_m)
    ahead = [m._mean_cov(lm)[0] for lm in walls]
    ahead = [rho - s @ [math.cos(phi), math.sin(phi)] for rho, phi in ahead]
    assert len(walls) == 7 and min(ahead) < 0 < max(ahead)
    for z in (np.array([0.9, 2.9]), np.array([0.7, -3.1])):       # azimuths near +-pi
        for group, batched in ((points, m._point_distances), (walls, m._wall_distances)):
            want = np.array([_distance_one_by_one(m, lm, z, r) for lm in group])
            np.testing.assert_allclose(batched(group, z, r), want, rtol=1e-10)
