"""The EKF mapper on synthetic detections: known truth in, map out, in both modes."""

import dataclasses
import math
import warnings

import numpy as np
import pytest

from irmap import measurement as mm
from irmap_robot.geometry import wrap
from irmap.cleaning import Cleaning, clean
from irmap.association import assign, gate_value
from irmap.filters import LandmarkFilters
from irmap.landmarks import LandmarkEstimate, compatible, model
from irmap.mapper import Mapper, Observation, compose, compose_jacobians
from irmap_robot.geometry import between, inverse, inverse_jacobian
from irmap.motion import MotionNoise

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
        for jac, f, x0 in ((fx, lambda q: compose(q, u), pose), (fu, lambda q: compose(pose, q), u),
                           (inverse_jacobian(pose), inverse, pose)):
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


COV = np.diag([1e-4, 1e-4])


def _est(i, kind, mean, sightings, cov=COV, feet=None):
    feet = None if feet is None else np.asarray(feet, dtype=float)
    extent = None if feet is None else (float(feet.min()), float(feet.max()))
    return LandmarkEstimate(i, kind, np.asarray(mean, dtype=float), np.asarray(cov, dtype=float), sightings, True,
                            extent, feet_m=feet)


NEW_GATE = gate_value(0.9999)


def test_two_points_the_new_gate_cannot_tell_apart_are_one_landmark_on_the_map():
    """Two corner landmarks 5 mm apart with 1 cm sigmas: the map shows the one seen more
    often; 20 cm apart, both. The input is left as it was."""
    lms = [_est(0, "corner", (1.0, 0.0), 3), _est(1, "corner", (1.005, 0.0), 1), _est(2, "corner", (1.0, 0.2), 1)]
    out = clean(lms, NEW_GATE)
    assert [lm.confirmed for lm in out] == [True, False, True]
    assert all(lm.confirmed for lm in lms)
    # the distance is a setting: closer than same_point_m only
    assert [lm.confirmed for lm in clean(lms, NEW_GATE, Cleaning(same_point_m=0.004))] == [True, True, True]


def test_a_point_inside_a_cylinder_is_that_cylinder_made_twice_whatever_the_gate_says():
    """A table leg (radius 4.8 cm) seen 7 times, and a second cylinder landmark 3.2 cm from
    it seen 3 times with 3 mm sigmas (the new-landmark gate tells them apart): two solids do
    not overlap, so the map keeps the one seen more often. A corner 3 cm from the leg's
    centre is inside it too; a cylinder 10 cm away and a corner 6 cm away are not."""
    tight = np.diag([0.003 ** 2, 0.003 ** 2])

    def leg(i, mean, sightings, r=0.048, kind="cylinder"):
        lm = _est(i, kind, mean, sightings, cov=tight)
        return dataclasses.replace(lm, radius_m=r if kind == "cylinder" else 0.0)

    d = np.array([0.0, 0.032])
    assert float(d @ np.linalg.solve(2 * tight, d)) > NEW_GATE
    lms = [leg(0, (1.2, 0.8), 7), leg(1, (1.2, 0.832), 3), leg(2, (1.2, 0.7), 2), leg(3, (1.23, 0.8), 4, kind="corner"),
           leg(4, (1.14, 0.8), 5, kind="corner")]
    assert [lm.confirmed for lm in clean(lms, NEW_GATE)] == [True, False, True, False, True]
    # the one seen more often stays, whichever was made first
    lms[1] = dataclasses.replace(lms[1], sightings=9)
    assert [lm.confirmed for lm in clean(lms, NEW_GATE)] == [False, True, True, False, True]


def test_two_walls_the_new_gate_cannot_tell_apart_are_one_line_on_the_map():
    """The wall y = 1 seen 5 times from x = 0..1 m, and a second landmark of it 0.2 deg and 1 mm
    off (as a heading's drift makes one) seen from x = 1.5..2 m: the map shows the first, with
    both extents. A wall 5 cm off, or 1 deg off, stays a wall of its own."""
    cov = np.diag([0.002 ** 2, math.radians(0.1) ** 2])
    a = _est(0, "plane", (1.0, math.pi / 2), 5, cov, -np.linspace(0.0, 1.0, 5))
    b = _est(1, "plane", (1.001, math.pi / 2 + math.radians(0.2)), 2, cov, [-1.5, -2.0])
    c = _est(2, "plane", (1.05, math.pi / 2), 1, cov, [-1.5])
    d = _est(3, "plane", (1.0, math.pi / 2 + math.radians(1.0)), 1, cov, [-1.5])
    out = clean([a, b, c, d], NEW_GATE)
    assert [lm.confirmed for lm in out] == [True, False, True, True]
    lo, hi = out[0].extent_m                          # along the line: -x sin(phi) + y cos(phi) = -x
    assert lo == pytest.approx(-2.0) and hi == pytest.approx(0.0, abs=1e-12)


def test_a_wall_written_the_other_way_is_compared_in_the_same_form_covariance_and_all():
    """(-rho, phi + pi) is the same line as (rho, phi): its rho-phi covariance changes sign with
    rho, and so do the positions along it. b's difference from a lies along b's correlation
    once b is turned, so the two are one line; c, whose difference runs across it, is not."""
    a = _est(0, "plane", (1.0, math.pi / 2), 9, np.diag([1e-8, 1e-8]), [-1.0, 0.0])
    turned = np.array([[1e-4, -0.999e-4], [-0.999e-4, 1e-4]])     # b as stored: (-rho, phi + pi)
    b = _est(1, "plane", (-1.01, -math.pi / 2 + 0.01), 4, turned, [0.5, 1.5])
    out = clean([a, b], NEW_GATE)
    assert [lm.confirmed for lm in out] == [True, False]
    assert out[0].extent_m == (-1.5, 0.0)
    np.testing.assert_array_equal(out[0].feet_m, [-1.0, 0.0, -0.5, -1.5])
    c = _est(2, "plane", (-1.01, -math.pi / 2 - 0.01), 4, turned, [1.0])
    assert clean([a, c], NEW_GATE)[1].confirmed


def test_an_edge_between_two_landmarks_of_one_wall_is_inside_the_merged_wall():
    """The wall y = 1 seen from x = 0..1 m and, as a second landmark 0.2 deg off, from
    x = 1.5..2 m; an 'edge' at x = 1.25 m, between them, is a change of surface on the one wall
    the map shows, so it is not on the map."""
    cov = np.diag([0.002 ** 2, math.radians(0.2) ** 2])
    a = _est(0, "plane", (1.0, math.pi / 2), 5, cov, -np.linspace(0.0, 1.0, 5))
    b = _est(1, "plane", (1.001, math.pi / 2 + math.radians(0.2)), 3, cov, [-1.5, -1.75, -2.0])
    e = _est(2, "edge", (1.25, 1.0), 3)
    assert [lm.type for lm in clean([a, b, e], NEW_GATE) if lm.confirmed] == ["plane"]
    assert [lm.type for lm in clean([a, e], NEW_GATE) if lm.confirmed] == ["plane", "edge"]   # a alone ends at 1 m


def _slam_session(limit, n_points=25, confirm_after=1, move=True):
    rng = np.random.default_rng(4)
    pts = rng.uniform(-1.0, 1.0, (n_points, 2))
    m = Mapper("slam", pose=(0.0, 0.0, 0.0), pose_covariance=np.diag([1e-4, 1e-4, 1e-4]),
               confirm_after=confirm_after, dense_update_max_states=limit)
    r = np.diag([0.003 ** 2, math.radians(0.3) ** 2])
    local = np.random.default_rng(9)
    for k in range(6):
        if k and move:
            m.move((0.05, 0.0, 0.02), np.diag([1e-5, 1e-5, 1e-5]))
        m.update([Observation("corner", *(mm.point_h(m.pose, p) + local.normal(0, [0.003, 0.005])), r) for p in pts])
    return m


def test_the_factored_update_of_large_maps_equals_filterpys():
    """The same SLAM session through filterpy's dense update and through the O(n^2) factored
    one gives the same state and covariance (to rounding)."""
    (xa, pa), (xb, pb) = (_slam_session(limit).joint_state() for limit in (10 ** 9, 0))
    assert xa.shape == xb.shape == (3 + 2 * 25,)
    np.testing.assert_allclose(xb, xa, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pb, pa, rtol=0, atol=1e-15)


def test_tentative_landmarks_join_the_joint_state_as_if_they_had_been_in_it_all_along():
    """Confirming at the third sighting, through pose clones, ends with the state of a mapper
    that put every landmark in the joint state at once, up to where each linearises (less than
    a fifth of a sigma here; over 400 seeds of a small case both have the same pose NEES and error), and no clone is left in the state. Without motion, the two
    are equal to rounding."""
    (xa, pa), (xb, pb) = _slam_session(10 ** 9, 8, 1).joint_state(), _slam_session(10 ** 9, 8, 3).joint_state()
    assert xa.shape == xb.shape == (3 + 2 * 8,)
    sd = np.sqrt(np.diag(pa))
    assert np.max(np.abs(wrap(xb - xa)) / sd) < 0.25
    np.testing.assert_allclose(np.sqrt(np.diag(pb)), sd, rtol=0.02)
    (xa, pa), (xb, pb) = (_slam_session(10 ** 9, 1, k, move=False).joint_state() for k in (1, 3))
    np.testing.assert_allclose(xb, xa, rtol=0, atol=1e-14)
    np.testing.assert_allclose(pb, pa, rtol=0, atol=1e-16)


def test_the_loose_landmark_filters_update_as_filterpys_ekf():
    """Several independent 2 x 2 landmark filters corrected at once equal filterpy's
    ExtendedKalmanFilter.update, one by one."""
    from filterpy.kalman import ExtendedKalmanFilter

    rng = np.random.default_rng(3)
    lf = LandmarkFilters(capacity=2)                       # grows past its capacity
    means, covs = rng.uniform(-1, 1, (5, 2)), []
    for mean in means:
        a = rng.normal(size=(2, 2))
        covs.append(a @ a.T * 1e-3 + np.eye(2) * 1e-4)
        lf.add(mean, covs[-1])
    hl, nu = rng.normal(size=(5, 2, 2)), rng.normal(size=(5, 2)) * 0.01
    r = np.array([np.diag(rng.uniform(1e-5, 1e-4, 2)) for _ in range(5)])
    slots = np.array([4, 0, 2])
    lf.update(slots, nu[slots], hl[slots], r[slots], np.array([-1, -1, -1]))
    for k in range(5):
        f = ExtendedKalmanFilter(2, 2)
        f.x, f.P = means[k].reshape(2, 1).copy(), covs[k].copy()
        if k in slots:
            f.update(nu[k].reshape(2, 1) + hl[k] @ means[k].reshape(2, 1), lambda x, k=k: hl[k], lambda x, k=k: hl[k] @ x,
                     R=r[k])
        np.testing.assert_allclose(lf.mean[k], f.x[:, 0], rtol=0, atol=1e-14)
        np.testing.assert_allclose(lf.cov[k], f.P, rtol=0, atol=1e-16)


def _distance_one_by_one(m, lm, z, r):
    """The squared Mahalanobis distance of z to one landmark from the scalar models."""
    pose = m.pose
    mod = model(lm.type)
    h = mod.predict(pose, lm.mean, m.offset_m, lm.radius_m)
    hx, hl = mod.jacobians(pose, lm.mean, m.offset_m, lm.radius_m)
    nu = z - h
    nu[1] = wrap(nu[1])
    if m.mode == "slam":
        x, P = m.joint_state()
        slot = next(i for i in range(3, len(x) - 1) if np.array_equal(x[i:i + 2], lm.mean))
        idx = np.r_[0:3, slot:slot + 2]
        hh = np.hstack([hx, hl])
        s = hh @ P[np.ix_(idx, idx)] @ hh.T + r
    else:
        s = hl @ lm.covariance @ hl.T + hx @ m.pose_covariance @ hx.T + r
    return float(nu @ np.linalg.solve(s, nu))


@pytest.mark.parametrize("mode", ["slam", "known"])
def test_the_batched_association_distances_equal_the_one_by_one_ones(mode):
    """Corners, edges and cylinders (with their radii), and walls on either side of the
    table, scored at once give the Mahalanobis distances of the scalar models, landmark by
    landmark, with residuals that wrap at +-pi."""
    rng = np.random.default_rng(2)
    m = Mapper(mode, pose=(0.3, -0.2, 0.4), pose_covariance=np.diag([1e-4, 2e-4, 3e-4]), offset_m=(0.05, 0.01),
               confirm_after=1)
    r = np.diag([0.004 ** 2, math.radians(0.4) ** 2])
    obs = []
    for k, p in enumerate(rng.uniform(-1.5, 1.5, (12, 2))):
        kind = ("corner", "edge", "cylinder")[k % 3]
        z = mm.point_h(m.pose, p, m.offset_m)
        obs.append(Observation(kind, z[0], z[1], r, radius_m=0.02 + 0.01 * k if kind == "cylinder" else None))
    for z in rng.uniform((0.2, -math.pi), (2.0, math.pi), (6, 2)):
        obs.append(Observation("plane", z[0], z[1], r))
    obs.append(Observation("plane", 0.02, -0.4, r))              # the normal along +x, 2 cm ahead
    for o in obs:                                                # one by one: each its own landmark
        m.update([o])
    assert len(m.landmarks) == len(obs)
    if mode == "slam":
        m.move((0.1, 0.02, 0.1), np.diag([1e-4, 1e-4, 1e-4]))
    else:
        m.set_pose((0.35, -0.2, 0.45), np.diag([1e-4, 1e-4, 2e-4]))
    lms = m.landmark_estimates()
    walls = [lm for lm in lms if lm.type == "plane"]
    # the move takes the table past the last wall: it is seen from its other side
    s, _ = mm.sensor_position(m.pose, m.offset_m)
    ahead = [rho - s @ [math.cos(phi), math.sin(phi)] for rho, phi in (w.mean for w in walls)]
    assert len(walls) == 7 and min(ahead) < 0 < max(ahead)
    for z in (np.array([0.9, 2.9]), np.array([0.7, -3.1])):       # azimuths near +-pi
        for kind in ("corner", "edge", "cylinder", "plane"):
            o = Observation(kind, z[0], z[1], r)
            got = m._distances(z[None, :], r[None, :, :], [o], m._predicted(m.landmarks, 0))[0]
            for lm, d2 in zip(lms, got):
                if lm.type in compatible(kind):
                    assert d2 == pytest.approx(_distance_one_by_one(m, lm, z, r), rel=1e-10)
                else:
                    assert d2 == math.inf


def test_two_detections_of_one_scan_never_share_a_landmark():
    """Two corners 4 cm apart, mapped as one landmark from far (their sightings gate to it),
    then seen together in one scan from near: joint assignment gives the nearer detection
    the landmark, and the other, whose only candidate is taken, starts the second corner's
    own landmark, where detection-by-detection gating fed both into the first."""
    m = Mapper("known", confirm_after=1)
    far = np.diag([0.03 ** 2, math.radians(2.0) ** 2])
    m.update([Observation("corner", *mm.point_h((0.0, 0.0, 0.0), (2.0, 0.02)), far)])
    m.update([Observation("corner", *mm.point_h((0.0, 0.0, 0.0), (2.0, 0.0)), far)])
    assert len(m.landmarks) == 1
    near = np.diag([0.01 ** 2, math.radians(1.0) ** 2])
    pose = (1.2, 0.0, 0.0)
    m.set_pose(pose)
    ids = m.update([Observation("corner", *mm.point_h(pose, (2.0, -0.02)), near),
                    Observation("corner", *mm.point_h(pose, (2.0, 0.02)), near)])
    assert len(m.landmarks) == 2 and sorted(ids) == [m.landmarks[0].id, m.landmarks[1].id]
    d2 = m._distances(np.array([mm.point_h(pose, (2.0, -0.02)), mm.point_h(pose, (2.0, 0.02))]),
                      np.array([near, near]), [Observation("corner", 0, 0, near)] * 2, m._predicted(m.landmarks, 0))
    assert (d2[:, 0] <= m.gate).all()                  # both did gate to it


def _outliers_session(m, scans, near_m, far_m):
    """Three points seen from a robot creeping along x, and in each scan an outlier at a
    random range in [near_m, far_m] and any bearing. Returns (m, the joint state's size after
    each scan, the points, the sightings' covariance)."""
    rng = np.random.default_rng(5)
    truth = np.array([(1.0, 0.5), (1.5, -0.5), (0.5, 1.2)])
    r = np.diag([0.005 ** 2, math.radians(0.5) ** 2])
    sizes = []
    for k in range(scans):
        if k:
            m.move((0.02, 0.0, 0.0), np.diag([1e-6, 1e-6, 1e-6]))
        obs = [Observation("point", *mm.point_h(m.pose, p), r) for p in truth]
        obs.append(Observation("point", float(rng.uniform(near_m, far_m)), float(rng.uniform(-3, 3)), r))
        m.update(obs)
        sizes.append(m.state_size)
    return m, sizes, truth, r


def test_tentative_landmarks_are_pruned_and_never_touch_the_slam_state():
    """Outliers seen once are tentative: they never enter the joint state, nor move the
    pose, and are dropped ``prune_after`` scans later; the true landmarks stay. With
    outliers that gate with nothing, the joint state is the one of the session without them."""
    m, sizes, truth, r = _outliers_session(Mapper("slam", pose_covariance=np.zeros((3, 3)), prune_after=4), 20, 0.5, 3.0)
    assert m.pruned >= 15
    assert len(m.estimates()) == 3 and len(m.landmarks) <= 3 + 4
    # the pose, 3 landmarks, and a pose clone for each scan whose outlier is still tentative
    assert max(sizes[3:]) <= 3 + 2 * 3 + 3 * 4
    assert m.max_state_landmarks == 3
    clean_run = Mapper("slam", pose_covariance=np.zeros((3, 3)), prune_after=4)
    for k in range(20):
        if k:
            clean_run.move((0.02, 0.0, 0.0), np.diag([1e-6, 1e-6, 1e-6]))
        clean_run.update([Observation("point", *mm.point_h(clean_run.pose, p), r) for p in truth])
    x, P = m.joint_state()
    x0, p0 = clean_run.joint_state()
    np.testing.assert_array_equal(x[:9], x0)
    np.testing.assert_array_equal(P[:9, :9], p0)


def test_two_robots_map_into_one_map():
    """Two robots with known start poses, each seeing half the landmarks and the middle one:
    one map with every landmark once, the middle landmark fed by both."""
    r = np.diag([0.005 ** 2, math.radians(0.5) ** 2])
    left, mid, right = (-1.0, 1.0), (0.0, 1.2), (1.0, 1.0)
    m = Mapper("slam", pose=(-0.5, 0.0, 0.0), pose_covariance=np.zeros((3, 3)))
    b = m.add_robot((0.5, 0.0, math.pi / 2))
    assert (m.robots, b) == (2, 1)
    rng = np.random.default_rng(1)
    mid_ids = set()
    for k in range(5):
        if k:
            m.move((0.01, 0.0, 0.0), np.diag([1e-6, 1e-6, 1e-6]), robot=0)
            m.move((0.0, 0.0, 0.01), np.diag([1e-6, 1e-6, 1e-6]), robot=b)
        for robot, pts in ((0, (left, mid)), (b, (mid, right))):
            pose = m.pose_of(robot)
            ids = m.update([Observation("point", *(mm.point_h(pose, p) + rng.normal(0, [0.005, 0.008])), r)
                            for p in pts], robot=robot)
            mid_ids.add(ids[pts.index(mid)])
    est = m.estimates()
    assert len(est) == 3 and len({i for i in mid_ids if i is not None}) == 1
    for p in (left, mid, right):
        assert min(np.hypot(*(e.mean - p)) for e in est) < 0.01
    assert abs(wrap(m.pose_of(b)[2] - (math.pi / 2 + 0.04))) < math.radians(0.5)
    with pytest.raises(ValueError, match="no robot 2"):
        m.update([], robot=2)


def test_a_drive_at_v_omega_dt_moves_along_the_arc():
    """drive(v, omega, dt) moves the pose along the arc of radius v / omega and grows its
    covariance as the motion model says; the same path driven in 10 parts gets the same
    covariance (the model's variances are linear in distance and time)."""
    noise = MotionNoise(forward_m2_per_m=1e-4, lateral_m2_per_m=1e-5, heading_rad2_per_rad=1e-4,
                        forward_m2_per_s=1e-6)
    one = Mapper("slam", motion_noise=noise)
    one.drive(0.2, math.pi / 4, 2.0)                      # a quarter turn on a circle of radius 0.2 / (pi/4)
    rad = 0.2 / (math.pi / 4)
    np.testing.assert_allclose(one.pose, [rad, rad, math.pi / 2], atol=1e-12)
    ten = Mapper("slam", motion_noise=MotionNoise(forward_m2_per_m=1e-4, forward_m2_per_s=1e-6))
    straight = Mapper("slam", motion_noise=MotionNoise(forward_m2_per_m=1e-4, forward_m2_per_s=1e-6))
    for _ in range(10):
        ten.drive(0.1, 0.0, 0.5)
    straight.drive(0.1, 0.0, 5.0)
    np.testing.assert_allclose(ten.pose, straight.pose, atol=1e-12)
    np.testing.assert_allclose(ten.pose_covariance, straight.pose_covariance, rtol=1e-12, atol=1e-16)
    assert straight.pose_covariance[0, 0] == pytest.approx(1e-4 * 0.5 + 1e-6 * 5.0)
    with pytest.raises(ValueError, match="motion_noise"):
        Mapper("slam").move((0.1, 0.0, 0.0))


@pytest.mark.parametrize("seed", [21, 69])
def test_a_duplicate_that_the_detection_by_detection_mapper_made_is_not_made(seed):
    """A corner mapped alone, then seen in every scan with a second one 10 cm beside it
    (listed first), 5 cm range noise: the mapper before this one, associating detection by
    detection, let the neighbour's detection pull the landmark off and the corner's own start
    a second one: two landmarks within 6 cm of the corner, on these seeds. Assigned per scan,
    the corner keeps its landmark, and the neighbour, whose only candidate the corner's own
    detection took, starts its own: one landmark each, within 2 cm."""
    a, b = np.array([2.0, 0.0]), np.array([2.0, 0.1])
    r = np.diag([0.05 ** 2, math.radians(1.0) ** 2])
    rng = np.random.default_rng(seed)
    m = Mapper("known")
    pose = (0.0, 0.0, 0.0)
    m.set_pose(pose)

    def seen(p):
        z = mm.point_h(pose, p) + rng.normal(0, [0.05, math.radians(1.0)])
        return Observation("point", z[0], z[1], r)

    for _ in range(3):
        m.update([seen(a)])
    for _ in range(30):
        m.update([seen(b), seen(a)])
    est = m.estimates()
    assert len(est) == 2
    for p in (a, b):
        assert sorted(np.hypot(*(e.mean - p)) for e in est)[0] < 0.02


def _saved_room():
    """The synthetic room's landmarks as a saved map (1 mm, 0.05 deg sigmas)."""
    out = [LandmarkEstimate(i, "plane", np.array(w), np.diag([1e-6, math.radians(0.05) ** 2]), 9, True, (-3.0, 3.0))
           for i, w in enumerate(WALLS)]
    out += [LandmarkEstimate(10 + i, kind, np.array(p), np.diag([1e-6, 1e-6]), 9, True, radius_m=0.048 if kind == "cylinder" else 0.0)
            for i, (kind, p) in enumerate(POINTS)]
    return out


def _localise(start_error, kidnap_at=None, seed=0, n=60):
    """Localisation along the loop in the saved room; the robot carried off at stop
    ``kidnap_at`` (1 m towards the room's middle and turned 90 deg, the odometry not told) and
    driving on from there as planned. Returns the mapper and the position errors (n,)."""
    rng = np.random.default_rng(seed)
    poses, incs = trajectory(n)
    m = Mapper("localize", pose=compose(poses[0], start_error), pose_covariance=np.diag([1e-4, 1e-4, 1e-4]),
               offset_m=OFFSET, landmarks=_saved_room())
    errors, carried = [], None
    for k, pose in enumerate(poses):
        if k:
            m.move(incs[k - 1] + rng.multivariate_normal([0, 0, 0], U_COV), U_COV)
        if k == kidnap_at:
            d = -1.0 * pose[:2] / np.hypot(*pose[:2])
            carried = (pose, np.array([pose[0] + d[0], pose[1] + d[1], wrap(pose[2] + math.pi / 2)]))
        truth = pose if carried is None else compose(carried[1], between(carried[0], pose))
        m.update([o for o, _, _ in observe(truth, rng, reach=3.0)])
        errors.append(float(np.hypot(*(m.pose[:2] - truth[:2]))))
    return m, np.array(errors)


def test_localisation_in_a_saved_map_tracks_and_finds_a_robot_started_far_off():
    """Tracking in the fixed map from the right start: a few mm; from a start 1 m and 90 deg
    off, the robot is lost, then found from its first scans, then tracked. The map stays."""
    m, err = _localise((0.0, 0.0, 0.0))
    assert m.relocalisations == [] and err.max() < 0.02 and err.mean() < 0.006
    m, err = _localise((1.0, 0.0, math.pi / 2))
    assert len(m.relocalisations) >= 1 and m.relocalisations[0][0] <= 3
    assert err[5:].max() < 0.02 and m.status == "tracking"
    saved = {lm.id: lm.mean for lm in _saved_room()}
    assert all(np.allclose(model(e.type).difference(e.mean, saved[e.id]), 0.0, atol=1e-15)
               for e in m.landmark_estimates())


def test_a_saved_wall_written_the_other_way_round_keeps_its_ends():
    """A wall through the origin saved as rho < 0 is written rho >= 0 (phi + pi) by the
    mapper; the positions of its ends along the line flip with it, so its end points and the
    global search's extent check stay where the map had them."""
    from irmap.export import wall_endpoints
    from irmap.localization import pose_inliers

    saved = LandmarkEstimate(0, "plane", np.array([-0.002, -math.pi]), np.diag([1e-6, 1e-6]), 9, True, (-2.6, -0.4))
    m = Mapper("localize", pose=(0.4, 0.4, 0.0), landmarks=[saved])
    (got,) = m.landmark_estimates()
    assert got.mean[0] > 0 and abs(wrap(got.mean[1])) < 0.01             # flipped
    ends = wall_endpoints(got.mean, got.extent_m)
    want = wall_endpoints(saved.mean, saved.extent_m)
    assert np.allclose(ends[np.argsort(ends[:, 1])], want[np.argsort(want[:, 1])], atol=1e-12)
    # the wall at x = 0, seen from (0.4, 0.4) along -x: its foot (0, 0.4) is on the saved span
    z = mm.wall_h((0.4, 0.4, 0.0), (0.0, math.pi), (0.0, 0.0))
    scan = [(np.zeros(3), [Observation("plane", *z, R)])]
    assert pose_inliers((0.4, 0.4, 0.0), scan, [got]) == 1
    assert pose_inliers((0.4, 3.4, 0.0), scan, [got]) == 0              # 3 m along: off its span


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_kidnapped_robot_is_relocalised_within_five_stops(seed):
    m, err = _localise((0.0, 0.0, 0.0), kidnap_at=25, seed=seed)
    assert err[24] < 0.02 and err[25] > 0.5                 # tracking, then carried off
    assert any(25 <= k <= 30 for k, _, _ in m.relocalisations)
    assert err[31:].max() < 0.02


def _slam_over(prior, seed, points=POINTS, reach_m=None):
    """A SLAM session of the synthetic loop, from a saved map ``prior`` (or none)."""
    global POINTS
    saved_points, POINTS = POINTS, points
    try:
        rng = np.random.default_rng(seed)
        poses, incs = trajectory()
        m = Mapper("slam", pose=poses[0], pose_covariance=np.diag([1e-8, 1e-8, 1e-8]), offset_m=OFFSET,
                   landmarks=prior, reach_m=reach_m)
        for k, pose in enumerate(poses):
            if k:
                m.move(incs[k - 1] + rng.multivariate_normal([0, 0, 0], U_COV), U_COV)
            m.update([o for o, _, _ in observe(pose, rng)])
        return m
    finally:
        POINTS = saved_points


def _point_errors(est, points=POINTS):
    """Each true point's distance to the nearest mapped one of its type, and the count of
    mapped points of each true one within 10 cm (duplicates if above 1); the corners, out of
    the loop's reach, left out."""
    out, counts = [], []
    for kind, p in points:
        near = [np.hypot(*(e.mean - p)) for e in est if e.type == kind]
        if kind == "corner":
            assert not near
            continue
        out.append(min(near))
        counts.append(sum(d < 0.1 for d in near))
    return np.array(out), counts


def test_a_session_over_a_saved_map_refines_it_and_duplicates_nothing():
    first = _slam_over(None, 0).estimates()
    second = _slam_over(first, 1)
    est = second.estimates()
    err1, n1 = _point_errors(first)
    err2, n2 = _point_errors(est)
    assert n1 == n2 == [1] * 4 and len([e for e in est if e.type == "plane"]) == 4 and len(est) == len(first)
    assert np.sqrt(np.mean(err2 ** 2)) <= np.sqrt(np.mean(err1 ** 2))
    assert {e.id for e in first} <= {e.id for e in est}                 # the saved ids are kept


def test_a_saved_cylinder_seen_to_be_gone_leaves_the_map():
    """The first cylinder moved 60 cm between the sessions: the second drops the old one
    (in reach, nothing in between, not seen) and maps the new; without a reach it keeps both."""
    first = _slam_over(None, 0).estimates()
    moved = [(k, (0.9, -0.1)) if p == (0.9, -0.7) else (k, p) for k, p in POINTS]
    second = _slam_over(first, 1, points=moved, reach_m={"cylinder": 1.0})
    cyl = sorted(tuple(np.round(e.mean, 1)) for e in second.estimates() if e.type == "cylinder")
    assert cyl == [(-1.0, -0.2), (0.9, -0.1)] and len(second.gone) == 1
    kept = _slam_over(first, 1, points=moved)
    assert len([e for e in kept.estimates() if e.type == "cylinder"]) == 3


def test_a_sighting_that_two_landmarks_explain_alike_is_ambiguous():
    """One detection between two landmarks (d2 1.0 and 1.2, the same |S|): the likelihood
    shares are 0.52 and 0.48, so with a floor of 0.8 the match is ambiguous (its column kept,
    not to be fused) and without one it is matched; a clear match (d2 1 against 20) stays
    matched."""
    d2 = np.array([[1.0, 1.2]])
    assert assign(d2, 9.21, 18.4) == ([0], ["matched"])
    assert assign(d2, 9.21, 18.4, min_probability=0.8) == ([0], ["ambiguous"])
    share = math.exp(-0.5) / (math.exp(-0.5) + math.exp(-0.6))
    assert assign(d2, 9.21, 18.4, min_probability=share - 1e-9)[1] == ["matched"]
    assert assign(d2, 9.21, 18.4, min_probability=share + 1e-9)[1] == ["ambiguous"]
    assert assign(np.array([[1.0, 20.0]]), 9.21, 18.4, min_probability=0.8)[1] == ["matched"]


def test_the_assignment_makes_the_most_pairs_and_counts_only_fused_landmarks_as_taken():
    """A chain of three gated pairs is matched whole, though a cheaper two-pair assignment
    exists; a broad landmark's ln |S| does not leave a detection with d2 0 unmatched (and so
    new); a landmark whose match was ambiguous does not make its other candidate new; and
    two detections each clearly the landmark the other did not take are not ambiguous."""
    inf = math.inf
    assert assign(np.array([[0.0, 9.0, inf], [inf, 0.0, 9.0], [9.0, inf, inf]]), 9.21, 18.4)[0] == [1, 2, 0]
    assert assign(np.array([[0.0, 0.0], [0.0, inf]]), 9.21, 18.4,
                  log_det=np.array([[0.0, 30.0], [30.0, 0.0]])) == ([1, 0], ["matched", "matched"])
    assert assign(np.array([[1.0, 1.2], [12.0, 60.0]]), 9.21, 18.4, min_probability=0.8)[1] == ["ambiguous", "unused"]
    assert assign(np.array([[1.0, 1.3], [1.3, 1.0]]), 9.21, 18.4, min_probability=0.8)[1] == ["matched", "matched"]
    # a detection whose only candidate another took is new (a scan sees a landmark once), with
    # no 0/0 on the way
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert assign(np.array([[0.5, 9.0], [1.0, inf]]), 9.21, 18.4, min_probability=0.8) == \
            ([1, 0], ["matched", "matched"])
        assert assign(np.array([[0.5, inf], [1.0, inf]]), 9.21, 18.4, min_probability=0.8) == \
            ([0, None], ["matched", "new"])


def test_an_ambiguous_far_sighting_leaves_both_points_where_they_are():
    """Two points 10 cm apart, each seen once (2 deg bearing: 3.5 cm across), then 30 times
    from 4 m (0.5 deg: 3.5 cm across too), the sightings midway: without a floor they are
    fused into one of them and pull it onto the other; with match_probability 0.8 none is
    fused and both stay put."""
    a, b = np.array([1.0, 0.05]), np.array([1.0, -0.05])
    near, far = np.diag([0.02 ** 2, math.radians(2.0) ** 2]), np.diag([0.1 ** 2, math.radians(0.5) ** 2])
    moved = {}
    for floor in (None, 0.8):
        m = Mapper("known", confirm_after=1, match_probability=floor)
        m.set_pose((0.0, 0.0, 0.0))
        m.update([Observation("point", *mm.point_h((0.0, 0.0, 0.0), p), near) for p in (a, b)])
        pose = (-3.0, 0.0, 0.0)
        m.set_pose(pose)
        for _ in range(30):
            m.update([Observation("point", *mm.point_h(pose, (1.0, 0.0)), far)])
        est = sorted(m.landmark_estimates(), key=lambda e: -e.mean[1])      # uncleaned: both
        assert len(est) == 2
        moved[floor] = max(np.hypot(*(est[0].mean - a)), np.hypot(*(est[1].mean - b)))
    assert moved[None] > 0.03 and moved[0.8] < 1e-9


def test_a_point_unseen_in_reach_is_dropped_when_every_landmark_is_watched():
    """A point confirmed from two sightings 1 m off, then scanned 6 times from 2 m with
    nothing seen there: with a 3 m reach that is the sensor's limit it is gone after
    gone_after (4) scans; with a reach that holds for saved maps only (the default), or a
    1.5 m one (out of reach from there), it stays; a sighting beyond a limiting reach is not
    used."""
    p = np.array([2.0, 0.0])
    r = np.diag([0.02 ** 2, math.radians(1.0) ** 2])
    near, far = (1.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    kept = {}
    for limit, reach in ((True, 3.0), (False, 3.0), (True, 1.5)):
        m = Mapper("known", confirm_after=2, reach_m={"point": reach}, reach_is_limit=limit)
        m.set_pose(near)
        for _ in range(2):
            m.update([Observation("point", *mm.point_h(near, p), r)])
        m.set_pose(far)
        for _ in range(6):
            m.update([Observation("point", *mm.point_h(far, (-1.0, 1.0)), r)])
        kept[limit, reach] = any(np.hypot(*(e.mean - p)) < 0.05 for e in m.estimates())
        assert len(m.gone) == (0 if kept[limit, reach] else 1)
    assert kept == {(True, 3.0): False, (False, 3.0): True, (True, 1.5): True}


def test_a_detection_outside_a_limiting_reach_starts_no_landmark_and_bad_settings_are_refused():
    r = np.diag([0.02 ** 2, math.radians(1.0) ** 2])
    m = Mapper("known", confirm_after=1, reach_m={"point": (0.2, 1.5)}, reach_is_limit=True)
    m.set_pose((0.0, 0.0, 0.0))
    far, near, inside = (Observation("point", *mm.point_h((0.0, 0.0, 0.0), p), r) for p in ((1.6, 0.0), (0.1, 0.0), (1.0, 0.0)))
    assert m.update([far, near]) == [None, None] and not m.landmarks
    assert m.update([inside]) == [0]
    with pytest.raises(ValueError, match="match_probability"):
        Mapper("known", match_probability=1.5)
    with pytest.raises(ValueError, match=r"reach_m\['point'\]"):
        Mapper("known", reach_m={"point": (2.0, 1.0)})
    with pytest.raises(ValueError, match=r"reach_m\['point'\]"):
        Mapper("known", reach_m={"point": (0.1, 1.0, 2.0)})


def test_a_tentative_landmark_seen_once_lets_its_pose_clone_go_but_stays():
    """Without pruning, outliers seen once stay tentative (still there to associate with),
    but after ``forget_after`` scans their pose clones leave the joint state, which stays
    bounded; the true landmarks are unchanged."""
    m, sizes, _, _ = _outliers_session(Mapper("slam", pose_covariance=np.zeros((3, 3)), forget_after=3), 30, 5.0, 9.0)
    assert m.pruned == 0 and len(m.landmarks) == 3 + 30 and len(m.estimates()) == 3
    assert max(sizes[3:]) <= 3 + 2 * 3 + 3 * 3
