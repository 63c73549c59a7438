"""Map metrics against the ground truth of configs/room.yaml: a perfect map scores perfectly,
and each kind of mistake (a duplicate, a phantom, a wrong type, an offset) moves exactly the
score it should, by the amount it should."""

import math

import numpy as np
import pytest

from irmap.mapper import LandmarkEstimate
from irmap.metrics import evaluate, format_metric, in_reach, single_errors, wall_error
from irmap.report import summary
from irmap.session import load_session
from irmap.truth import TrueWall
from irmap_robot.config import default_config_path
from irmap_robot.world import TARGET_TYPES


@pytest.fixture(scope="module")
def room():
    return load_session(default_config_path("room.yaml"))


def one_hot(kind):
    p = np.full(4, 1e-3)
    p[TARGET_TYPES.index(kind)] = 1.0
    return p / p.sum()


def perfect_map(truth):
    """One confirmed landmark exactly on every true feature, of the right type."""
    out = []
    for w in truth.walls:
        out.append(LandmarkEstimate(len(out), "plane", np.array([w.rho_m, w.phi_rad]), np.eye(2) * 1e-6, 5, True,
                                    type_posterior=one_hot("plane")))
    for p in truth.points:
        out.append(LandmarkEstimate(len(out), p.type, p.position_m.copy(), np.eye(2) * 1e-6, 5, True,
                                    radius_m=p.radius_m, type_posterior=one_hot(p.type)))
    return out


def everything(truth):
    return {**{("wall", i): True for i in range(len(truth.walls))},
            **{("point", i): True for i in range(len(truth.points))}}


# -- wall_error ---------------------------------------------------------------------------------
@pytest.mark.parametrize("rho,phi", [(4.0, 0.0), (3.0, math.pi / 2), (0.0, math.pi / 2), (1.2, -math.pi / 2),
                                     (2.5, math.pi - 1e-9)])
def test_a_line_and_its_flipped_form_are_the_same_line(rho, phi):
    wall = TrueWall(rho, phi, ())
    assert wall_error(rho, phi, wall) == pytest.approx((0.0, 0.0), abs=1e-9)
    assert wall_error(-rho, phi + math.pi, wall) == pytest.approx((0.0, 0.0), abs=1e-9)
    assert wall_error(-rho, phi - math.pi, wall) == pytest.approx((0.0, 0.0), abs=1e-9)
    assert wall_error(rho, phi + 2 * math.pi, wall) == pytest.approx((0.0, 0.0), abs=1e-9)


def test_wall_errors_are_the_offsets_of_the_line():
    wall = TrueWall(4.0, 0.0, ())
    d_rho, d_phi = 0.012, math.radians(1.5)
    assert wall_error(4.0 + d_rho, -d_phi, wall) == pytest.approx((d_rho, d_phi), abs=1e-12)
    # the same line written the other way round
    assert wall_error(-(4.0 + d_rho), math.pi - d_phi, wall) == pytest.approx((d_rho, d_phi), abs=1e-12)
    # a wall through the origin seen with a slightly negative rho
    floor = TrueWall(0.0, math.pi / 2, ())
    assert wall_error(-0.002, -math.pi / 2 + 0.01, floor) == pytest.approx((0.002, 0.01), abs=1e-12)


def test_parallel_walls_across_the_room_are_far_apart():
    """x = 0 and x = 4 share phi = 0; flipping cannot bring them together."""
    assert wall_error(0.0, 0.0, TrueWall(4.0, 0.0, ()))[0] == pytest.approx(4.0)
    assert wall_error(-4.0, math.pi, TrueWall(4.0, 0.0, ()))[0] == pytest.approx(0.0, abs=1e-12)


# -- evaluate -----------------------------------------------------------------------------------
def test_the_room_truth_is_what_the_config_describes(room):
    t = room.truth
    assert len(t.walls) == 8                # 4 room walls (panels merged) and 4 pillar faces
    assert sorted(p.type for p in t.points) == ["corner"] * 4 + ["cylinder"] * 3 + ["edge"] * 4


def test_a_map_on_the_truth_scores_perfectly(room):
    t = room.truth
    m = evaluate(perfect_map(t), t, everything(t), final_pose=np.array([1.0, 2.0, 0.3]),
                 true_final_pose=np.array([1.0, 2.0, 0.3]))
    assert m["features_in_reach"] == m["landmarks"] == 19
    assert (m["recall"], m["precision"], m["type_accuracy"]) == (1.0, 1.0, 1.0)
    assert m["point_rmse_cm"] == m["wall_rho_mae_cm"] == m["wall_phi_mae_deg"] == pytest.approx(0.0, abs=1e-9)
    assert m["final_pose_error_cm"] == 0.0 and m["final_heading_error_deg"] == 0.0
    assert m["missed"] == []


def test_a_duplicate_lowers_precision_only(room):
    t = room.truth
    lms = perfect_map(t)
    n = len(lms)
    twin = lms[1]                                             # the x = 4 wall, 1 cm off
    lms.append(LandmarkEstimate(n, "plane", twin.mean + [0.01, 0.0], twin.covariance, 5, True))
    m = evaluate(lms, t, everything(t))
    assert m["precision"] == pytest.approx(n / (n + 1))
    assert m["recall"] == 1.0 and m["type_accuracy"] == 1.0 and m["wall_rho_mae_cm"] == 0.0


def test_a_phantom_lowers_precision_only(room):
    t = room.truth
    lms = perfect_map(t)
    n = len(lms)
    lms.append(LandmarkEstimate(n, "cylinder", np.array([2.0, 2.6]), np.eye(2) * 1e-6, 5, True, radius_m=0.048))
    m = evaluate(lms, t, everything(t))
    assert m["precision"] == pytest.approx(n / (n + 1))
    assert m["recall"] == 1.0 and m["type_accuracy"] == 1.0


def test_unconfirmed_landmarks_do_not_count(room):
    t = room.truth
    lms = perfect_map(t)
    lms.append(LandmarkEstimate(len(lms), "cylinder", np.array([2.0, 2.6]), np.eye(2), 1, False))
    lms[0].confirmed = False
    m = evaluate(lms, t, everything(t))
    assert m["landmarks"] == len(lms) - 2 and m["precision"] == 1.0
    assert m["recall"] == pytest.approx(18 / 19) and m["missed"] == ["wall 0"]


def test_a_wrong_type_lowers_type_accuracy(room):
    t = room.truth
    lms = perfect_map(t)
    n = len(lms)
    edge = next(lm for lm in lms if lm.type == "edge")
    edge.type, edge.type_posterior = "corner", one_hot("corner")
    m = evaluate(lms, t, everything(t))
    assert m["type_accuracy"] == pytest.approx((n - 1) / n)
    assert m["recall"] == 1.0 and m["precision"] == 1.0


def test_a_point_landmarks_type_is_the_point_type_its_detections_voted_for(room):
    """A cylinder landmark whose posterior says edge counts as an edge."""
    t = room.truth
    lms = perfect_map(t)
    edge = next(lm for lm in lms if lm.type == "edge")
    edge.type = "cylinder"                                   # the mapper's edge/cylinder confusion
    assert evaluate(lms, t, everything(t))["type_accuracy"] == 1.0
    edge.type_posterior = one_hot("cylinder")
    assert evaluate(lms, t, everything(t))["type_accuracy"] == pytest.approx(18 / 19)


def test_errors_are_the_offsets_put_in(room):
    t = room.truth
    lms = perfect_map(t)
    n_walls, n_points = len(t.walls), len(t.points)
    lms[0].mean = lms[0].mean + [0.02, math.radians(2.0)]            # one wall: 2 cm, 2 deg
    lms[n_walls].mean = lms[n_walls].mean + [0.03, 0.04]             # one point: 5 cm ... at the limit
    lms[n_walls + 1].mean = lms[n_walls + 1].mean + [0.0, 0.01]      # another: 1 cm
    m = evaluate(lms, t, everything(t))
    assert m["recall"] == 1.0 and m["precision"] == 1.0
    assert m["wall_rho_mae_cm"] == pytest.approx(2.0 / n_walls)
    assert m["wall_phi_mae_deg"] == pytest.approx(2.0 / n_walls)
    assert m["point_rmse_cm"] == pytest.approx(math.sqrt((5.0 ** 2 + 1.0 ** 2) / n_points))


def test_single_detections_errors_are_the_offsets_put_in(room):
    t = room.truth
    w, p = t.walls[0], t.points[0]
    single = [("plane", (w.rho_m + 0.01, w.phi_rad - math.radians(1.0))), ("plane", (w.rho_m - 0.03, w.phi_rad)),
              (p.type, p.position_m + [0.0, 0.02]), (p.type, p.position_m),
              ("edge", p.position_m + [1.0, 0.0])]                  # matches nothing: left out
    point, rho, phi = single_errors(single, t)
    assert point == pytest.approx(math.sqrt(0.02 ** 2 / 2))
    assert rho == pytest.approx(0.02) and phi == pytest.approx(math.radians(0.5))
    m = evaluate(perfect_map(t), t, everything(t), single=single, single_true_pose=single[:1])
    assert m["single_point_rmse_cm"] == pytest.approx(100 * point) and m["single_wall_rho_mae_cm"] == pytest.approx(2.0)
    assert m["single_true_pose_wall_rho_mae_cm"] == pytest.approx(1.0)
    assert m["single_true_pose_point_rmse_cm"] is None                # a wall's detection alone: no point to measure


# -- nothing to measure: None, printed n/a --------------------------------------------------------
ERROR_KEYS = [f"{prefix}{k}" for prefix in ("", "single_", "single_true_pose_")
              for k in ("point_rmse_cm", "wall_rho_mae_cm", "wall_phi_mae_deg")]


def walls_only(truth):
    return [lm for lm in perfect_map(truth) if lm.type == "plane"]


def test_a_map_with_walls_only_has_no_point_error_rather_than_zero(room):
    t = room.truth
    w = t.walls[0]
    walls = [("plane", (w.rho_m + 0.01, w.phi_rad))]
    m = evaluate(walls_only(t), t, everything(t), single=walls, single_true_pose=walls)
    assert m["point_rmse_cm"] is None and m["single_point_rmse_cm"] is None and m["single_true_pose_point_rmse_cm"] is None
    assert m["wall_rho_mae_cm"] == m["wall_phi_mae_deg"] == 0.0                # walls: measured, and exact
    assert m["single_wall_rho_mae_cm"] == pytest.approx(1.0)
    assert single_errors(walls, t)[0] is None


def test_a_map_with_points_only_has_no_wall_errors_and_an_empty_map_none_at_all(room):
    t = room.truth
    points = [lm for lm in perfect_map(t) if lm.type != "plane"]
    m = evaluate(points, t, everything(t), single=[], single_true_pose=[])
    assert m["point_rmse_cm"] == 0.0
    assert m["wall_rho_mae_cm"] is None and m["wall_phi_mae_deg"] is None
    empty = evaluate([], t, everything(t), single=[], single_true_pose=[])
    assert all(empty[k] is None for k in ERROR_KEYS)
    assert empty["landmarks"] == 0 and empty["recall"] == 0.0


def test_the_printed_summary_says_n_a_for_what_was_not_measured(room):
    t = room.truth
    walls = [("plane", (t.walls[0].rho_m + 0.01, t.walls[0].phi_rad))]
    m = evaluate(walls_only(t), t, everything(t), final_pose=np.array([1.0, 2.0, 0.3]),
                 true_final_pose=np.array([1.0, 2.01, 0.3]), single=walls, single_true_pose=walls)
    text = summary([], m, 1.0)
    assert "points RMS n/a (single scans n/a), walls rho 0.00 cm / phi 0.00 deg (single scans 1.00 cm / 0.00 deg)" in text
    assert "single scans placed with the true poses: points n/a, walls 1.00 cm / 0.00 deg" in text
    assert "final pose error 1.00 cm, 0.00 deg" in text
    assert "None" not in text and "nan" not in text
    empty = summary([], evaluate([], t, everything(t), single=[], single_true_pose=[]), 1.0)
    assert "points RMS n/a (single scans n/a), walls rho n/a / phi n/a (single scans n/a / n/a)" in empty
    assert "None" not in empty


def test_format_metric():
    assert format_metric(None, "cm") == "n/a" and format_metric(None) == "n/a"
    assert format_metric(0.0, "cm") == "0.00 cm" and format_metric(1.236, "deg") == "1.24 deg"
    assert format_metric(93.25, "%", ".1f") == "93.2 %"


def test_a_landmark_beyond_the_match_distance_is_a_phantom_and_its_feature_missed(room):
    t = room.truth
    lms = perfect_map(t)
    n = len(lms)
    cyl = next(i for i, lm in enumerate(lms) if lm.type == "cylinder")
    lms[cyl].mean = lms[cyl].mean + [0.06, 0.0]
    m = evaluate(lms, t, everything(t))
    assert m["precision"] == pytest.approx((n - 1) / n) and m["recall"] == pytest.approx((n - 1) / n)
    assert m["missed"] == [f"point {cyl - len(t.walls)}"]


def test_recall_counts_only_features_within_reach(room):
    t = room.truth
    reach = everything(t)
    reach[("wall", 0)] = reach[("point", 0)] = False
    lms = [lm for lm in perfect_map(t) if lm.id not in (0, len(t.walls))]     # those two never mapped
    m = evaluate(lms, t, reach)
    assert m["features_in_reach"] == 17 and m["recall"] == 1.0 and m["precision"] == 1.0


def test_in_reach_from_above_the_pillar(room):
    """From (270, 250) cm, with references reaching 5 m: the feet of the normals to the walls
    x = 0, x = 4, y = 3 and the pillar's top face (y = 1.6) are in sight; the floor wall
    (y = 0) is hidden behind the pillar, and the feet on the pillar's other faces' lines miss
    their segments. The cylinders are in plain sight. With a 10 cm reach, nothing."""
    t = room.truth
    def far(kind, material, radius_m):
        return 5.0

    def near(kind, material, radius_m):
        return 0.1

    here = np.array([[2.7, 2.5, 0.0]])
    ok = in_reach(t, room.world, here, far, 1)
    seen = sorted((round(w.rho_m, 3), round(math.degrees(w.phi_rad))) for i, w in enumerate(t.walls)
                  if ok[("wall", i)])
    assert seen == [(0.0, 0), (1.6, 90), (3.0, 90), (4.0, 0)]
    assert all(ok[("point", i)] for i, p in enumerate(t.points) if p.type == "cylinder")
    assert not any(in_reach(t, room.world, here, near, 1).values())
    assert not any(in_reach(t, room.world, here, far, 2).values())          # seen once, not twice
    assert in_reach(t, room.world, np.repeat(here, 2, axis=0), far, 2) == ok
    # a surface the references do not know is out of reach
    only_paint = in_reach(t, room.world, here, lambda k, m, r: 5.0 if m == "white_paint" else 0.0, 1)
    assert not any(only_paint[("point", i)] for i, p in enumerate(t.points) if p.type == "cylinder")


def test_landmark_nees_is_the_squared_error_over_the_covariance(room):
    """Every landmark one sigma off along one axis (sigma 1 cm): mean NEES exactly 1; on the
    truth: 0."""
    t = room.truth
    everything_in = {**{("wall", i): True for i in range(len(t.walls))},
                     **{("point", i): True for i in range(len(t.points))}}
    cov = np.eye(2) * 1e-4
    lms = [LandmarkEstimate(i, "plane", np.array([w.rho_m + 0.01, w.phi_rad]), cov, 5, True, (0.0, 1.0))
           for i, w in enumerate(t.walls)]
    lms += [LandmarkEstimate(100 + i, p.type, p.position_m + [0.0, 0.01], cov, 5, True, None, p.radius_m)
            for i, p in enumerate(t.points)]
    m = evaluate(lms, t, everything_in)
    assert m["precision"] == 1.0 and m["landmark_nees_mean"] == pytest.approx(1.0, rel=1e-9)
    on = [LandmarkEstimate(lm.id, lm.type, lm.mean - ([0.01, 0.0] if lm.type == "plane" else [0.0, 0.01]), cov, 5,
                           True, lm.extent_m, lm.radius_m) for lm in lms]
    assert evaluate(on, t, everything_in)["landmark_nees_mean"] == pytest.approx(0.0, abs=1e-12)
