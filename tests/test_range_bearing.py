"""The range-bearing benchmark's own parts: its simulated world, sensor and odometry, its
scoring and alignment, and its baseline mapper (benchmarks/range_bearing.py)."""

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "range_bearing.py"
_spec = importlib.util.spec_from_file_location("range_bearing", _PATH)
rb = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(rb)


def _distances(xy):
    d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    d[np.diag_indices(len(xy))] = np.inf
    return d


@pytest.mark.parametrize("seed", range(5))
def test_clusters_are_spaced_as_asked(seed):
    spec = rb.WorldSpec()
    xy = rb.clustered_landmarks(np.random.default_rng(seed), spec)
    assert 6 * 3 <= len(xy) <= 6 * 5
    d = _distances(xy)
    assert d.min() >= spec.min_gap_m - 1e-12
    nearest = d.min(axis=1)
    assert np.all(nearest <= spec.spacing_m + 1e-9)           # each point has a neighbour at 0.2 m
    assert np.all((xy >= 0) & (xy <= spec.area_m))


def test_sensor_noise_is_as_declared_without_outliers():
    sensor = rb.Sensor(outlier_rate=0.0)
    rng = np.random.default_rng(1)
    lms = rng.uniform(-3, 3, (400, 2))
    pose = np.array([0.1, -0.2, 0.7])
    e2 = []
    for _ in range(20):
        z, cov, idx = sensor.sense(rng, pose, lms)
        d = lms[idx] - pose[:2]
        truth = np.stack([np.hypot(d[:, 0], d[:, 1]), rb.wrap(np.arctan2(d[:, 1], d[:, 0]) - pose[2])], axis=1)
        assert np.all((truth[:, 0] >= sensor.min_range_m) & (truth[:, 0] <= sensor.max_range_m))
        nu = z - truth
        nu[:, 1] = rb.wrap(nu[:, 1])
        e2.append(np.einsum("ki,ki->k", nu, np.linalg.solve(cov, nu[:, :, None])[:, :, 0]))
    e2 = np.concatenate(e2)
    assert abs(e2.mean() - 2.0) < 0.1                # 2 dof; the covariance is of the measured range


def test_outliers_are_a_twentieth_and_undeclared():
    sensor = rb.Sensor()
    rng = np.random.default_rng(2)
    lms = np.array([[2.0, 0.0]] * 20000)
    z, cov, _ = sensor.sense(rng, np.zeros(3), lms)
    far = np.abs(z[:, 0] - 2.0) > 5 * 0.05 * (1 + 2.0 / 3.0)
    assert 0.03 < far.mean() < 0.05                  # 5 %, less those that fell inside 5 sd
    assert np.all(cov[:, 0, 0] < (0.05 * (1 + 3.1 / 3.0)) ** 2)


def test_odometry_errors_match_their_covariance():
    spec = rb.WorldSpec(robots=1, steps=400)
    world = rb.simulate(3, spec)
    r = world.robots[0]
    moves = np.array([[math.cos(p[2]) * (q[0] - p[0]) + math.sin(p[2]) * (q[1] - p[1]),
                       -math.sin(p[2]) * (q[0] - p[0]) + math.cos(p[2]) * (q[1] - p[1]), rb.wrap(q[2] - p[2])]
                      for p, q in zip(r.poses[:-1], r.poses[1:])])
    e = r.odometry - moves
    nees = np.einsum("ti,ti->t", e, np.linalg.solve(r.odometry_cov, e[:, :, None])[:, :, 0])
    assert abs(nees.mean() - 3.0) < 0.4
    assert np.allclose([rb.compose(p, u) for p, u in zip(r.poses[:-1], moves)], r.poses[1:])


def test_paths_stay_in_the_area():
    spec = rb.WorldSpec(robots=3, steps=300)
    for r in rb.simulate(4, spec).robots:
        assert np.all((r.poses[:, :2] > 0.0) & (r.poses[:, :2] < spec.area_m))
        assert len(r.scans) == len(r.poses) == len(r.odometry) + 1


def test_score_counts_found_duplicates_and_phantoms():
    truth = np.array([[0.0, 0.0], [0.2, 0.0], [1.0, 1.0]])
    est = np.array([[0.01, 0.0], [0.19, 0.01], [0.03, 0.02],      # two found, one duplicate of the first
                    [3.0, 3.0]])                                     # a phantom; (1, 1) not found
    s = rb.score(est, truth, 0.1)
    assert (s["found"], s["duplicates"], s["phantoms"], s["map"]) == (2, 1, 1, 4)
    # one-to-one, most matches first: the point between them goes to the farther landmark
    assert rb.score(np.array([[0.09, 0.0], [-0.02, 0.0]]), truth[:2], 0.15)["found"] == 2


def test_alignment_undoes_a_rigid_motion():
    rng = np.random.default_rng(5)
    truth = rng.uniform(0, 8, (20, 2))
    a = math.radians(1.5)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    est = (truth - 4.0) @ rot.T + 4.0 + np.array([0.04, -0.03])
    assert rb.score(est, truth, 0.1)["found"] < 20
    aligned, deg, cm = rb.align(est, truth, 0.1)
    assert np.allclose(aligned, truth, atol=1e-9)
    assert abs(deg + 1.5) < 1e-9 and cm > 0


def test_baseline_gives_a_landmark_one_detection_a_scan():
    b = rb.Baseline()
    pose = np.zeros(3)
    r = rb.Sensor().covariance([1.0, 1.0])
    b.update(pose, np.array([[1.0, 0.0]]), r[:1])
    assert len(b.mean) == 1
    b.update(pose, np.array([[1.01, 0.0], [0.99, 0.001]]), r)       # both inside its gate
    assert b.sightings.tolist() == [2] and len(b.mean) == 1        # one used, the other left unused
    b.update(pose, np.array([[1.0, math.pi / 2]]), r[:1])          # far from it: a new landmark
    assert len(b.mean) == 2 and len(b.confirmed()) == 0


def test_seed_lists():
    assert rb.seed_list("0-3,7") == [0, 1, 2, 3, 7]
    assert rb.seed_text([0, 1, 2, 3]) == "0-3" and rb.seed_text([5]) == "5"


def test_main_writes_the_per_seed_figures_and_their_sums(tmp_path, capsys):
    out = tmp_path / "rb.json"
    assert rb.main(["--seeds", "100-101", "--steps", "15", "--cases", "baseline", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    rows, total = report["cases"]["baseline"], report["summary"]["baseline"]
    assert report["seeds"] == [100, 101] and [r["seed"] for r in rows] == [100, 101]
    assert total["found"] == sum(r["found"] for r in rows) and total["true"] == sum(r["true"] for r in rows)
    assert "seeds 100-101" in capsys.readouterr().out
