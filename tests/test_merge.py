"""Map merging: maps of a known room, written in frames a known transform apart, align to that
transform and fuse without duplicates, wrong candidate matches and all; bad map files and
maps that cannot be aligned are one-line errors of ``irmap merge``; a merged map exports."""

import json
import math
import re

import numpy as np
import pytest

from irmap import export
from irmap.config import load_session
from irmap.cli import main
from irmap.landmarks import LandmarkEstimate, model
from irmap.merge import AlignmentError, align, fuse, merge, transform_map
from irmap_robot.geometry import between, compose, inverse

SIGMA_M = 0.001                      # the maps' landmark errors (1 mm, 0.05 deg)
SIGMA_PHI_RAD = math.radians(0.05)


@pytest.fixture(scope="module")
def truth():
    return load_session("configs/room.yaml").truth


def truth_map(truth, rng, drop=(), sigma_m=SIGMA_M, sigma_phi=SIGMA_PHI_RAD):
    """A map of the room's true features (world frame) with independent errors of the given
    sizes, each feature's covariance its error's; ``drop``: ("wall" | "point", index) left out."""
    out = []
    for i, w in enumerate(truth.walls):
        if ("wall", i) in drop:
            continue
        cov = np.diag([sigma_m ** 2, sigma_phi ** 2])
        mean = np.array([w.rho_m, w.phi_rad]) + rng.multivariate_normal(np.zeros(2), cov)
        ends = np.array([p for s in w.segments for p in s])
        along = -ends[:, 0] * math.sin(mean[1]) + ends[:, 1] * math.cos(mean[1])
        mean, cov = model("plane").canonical(mean, cov)
        out.append(LandmarkEstimate(len(out), "plane", mean, cov, 10, True, (float(along.min()), float(along.max()))))
    for i, p in enumerate(truth.points):
        if ("point", i) in drop:
            continue
        cov = np.eye(2) * sigma_m ** 2
        out.append(LandmarkEstimate(len(out), p.type, p.position_m + rng.multivariate_normal(np.zeros(2), cov), cov,
                                    5, True, None, p.radius_m))
    return out


def in_frame(landmarks, frame_pose):
    """World-frame landmarks written in a frame whose pose in the world is ``frame_pose``."""
    return transform_map(landmarks, inverse(frame_pose))


def pose_error(found, true):
    e = between(true, found)
    return float(np.hypot(e[0], e[1])), abs(math.degrees(e[2]))


def features_of(landmarks, truth, tol_m=0.02):
    """The true feature of each landmark (world frame): ("wall" | "point", index) or None."""
    keys = []
    for lm in landmarks:
        if lm.type == "plane":
            hits = [i for i, w in enumerate(truth.walls)
                    if np.all(np.abs(model("plane").difference(lm.mean, (w.rho_m, w.phi_rad))) < [tol_m, 0.02])]
            keys.append(("wall", hits[0]) if hits else None)
        else:
            hits = [i for i, p in enumerate(truth.points) if np.hypot(*(lm.mean - p.position_m)) < tol_m]
            keys.append(("point", hits[0]) if hits else None)
    return keys


FRAME = np.array([1.3, -0.4, math.radians(100.0)])       # map b's frame in the world (a's frame)


def test_transform_map_round_trips_and_carries_a_walls_ends():
    lm = LandmarkEstimate(0, "plane", np.array([2.0, 0.3]), np.diag([1e-6, 1e-6]), 4, True, (-0.5, 1.0))
    pose = np.array([0.7, -1.9, 2.5])
    moved = transform_map([lm], pose)[0]
    ends = export.wall_endpoints(lm.mean, lm.extent_m)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    ends_moved = ends @ np.array([[c, -s], [s, c]]).T + pose[:2]
    assert export.wall_endpoints(moved.mean, moved.extent_m) == pytest.approx(ends_moved, abs=1e-9) or \
        export.wall_endpoints(moved.mean, moved.extent_m)[::-1] == pytest.approx(ends_moved, abs=1e-9)
    back = transform_map([moved], inverse(pose))[0]
    assert back.mean == pytest.approx(lm.mean, abs=1e-12) and back.extent_m == pytest.approx(lm.extent_m, abs=1e-9)
    assert back.covariance == pytest.approx(lm.covariance, rel=1e-9)


def test_two_maps_a_known_transform_apart_align_to_it_and_fuse_without_duplicates(truth):
    rng = np.random.default_rng(1)
    a = truth_map(truth, rng, drop={("point", 0), ("point", 9), ("wall", 6)})
    b_world = truth_map(truth, rng, drop={("point", 3), ("point", 6)})
    b = in_frame(b_world, FRAME)
    al = align(a, b)
    dist_m, ang_deg = pose_error(al.pose, FRAME)
    assert dist_m < 1e-3 and ang_deg < 0.1
    # the transform's covariance says how well it is known: the error within 4 sigma
    e = between(FRAME, al.pose)
    e[:2] = np.array([[math.cos(FRAME[2]), -math.sin(FRAME[2])], [math.sin(FRAME[2]), math.cos(FRAME[2])]]) @ e[:2]
    assert float(e @ np.linalg.solve(al.covariance, e)) < 16.0
    n_true = len(truth.walls) + len(truth.points)
    assert al.inliers == n_true - 5                       # every shared feature, and nothing else

    merged, fusion = fuse(a, transform_map(b, al.pose, al.covariance))
    assert (fusion.matched, fusion.new, fusion.left_out) == (n_true - 5, 3, 0)
    keys = features_of(merged, truth)
    assert None not in keys and len(keys) == len(set(keys)) == n_true     # every feature once
    for i, j in fusion.pairs:
        assert features_of([a[i]], truth) == features_of([b_world[j]], truth)
    # fused: the information of both, so a shared corner's variance halves, and sightings add
    corner = next(lm for lm, k in zip(merged, keys) if k == ("point", 1))
    assert np.trace(corner.covariance) == pytest.approx(SIGMA_M ** 2, rel=0.15) and corner.sightings == 10
    # a wall both maps saw spans what either saw
    wall = next(lm for lm, k in zip(merged, keys) if k == ("wall", 2))
    ends = export.wall_endpoints(wall.mean, wall.extent_m)
    assert sorted(ends[:, 0]) == pytest.approx([0.0, 4.0], abs=0.01) and ends[:, 1] == pytest.approx([3.0, 3.0], abs=0.01)


def test_decoy_pairs_and_a_decoy_triangle_do_not_win(truth):
    rng = np.random.default_rng(2)
    a = truth_map(truth, rng)
    b_world = truth_map(truth, rng)
    # phantoms in b: copies of three of a's point landmarks under a wrong transform (a triangle
    # of decoys consistent with each other), and pairs as far apart as a pair of a's corners
    wrong = np.array([0.4, 1.1, math.radians(37.0)])
    pts = [lm for lm in a if lm.type != "plane"]
    cov = np.eye(2) * SIGMA_M ** 2
    phantoms = [compose(wrong, (*pts[k].mean, 0.0))[:2] for k in (0, 4, 8)]
    kinds = [pts[k].type for k in (0, 4, 8)]
    for (p, q), kind in zip([((1.7, 0.5), (1.7 + 4.0, 0.5)), ((0.6, 2.6), (0.6, 2.6 - 3.0))], ("corner", "corner")):
        phantoms += [np.array(p), np.array(q)]
        kinds += [kind, kind]
    first = len(b_world)
    b_world += [LandmarkEstimate(100 + k, t, np.asarray(p, float), cov, 3, True) for k, (p, t) in
                enumerate(zip(phantoms, kinds))]
    b = in_frame(b_world, FRAME)
    al = align(a, b)
    dist_m, ang_deg = pose_error(al.pose, FRAME)
    assert dist_m < 1e-3 and ang_deg < 0.1
    assert al.runner_up >= 3                 # the decoy triangle was a hypothesis that explained itself
    assert all(j < first for _, j in al.pairs)
    merged, fusion = fuse(a, transform_map(b, al.pose, al.covariance))
    assert all(j < first for _, j in fusion.pairs) and fusion.matched == first
    assert fusion.new == len(phantoms)       # b's own landmarks: added, not fused with a's


def test_a_frame_far_from_its_landmarks_is_no_ambiguity(truth):
    rng = np.random.default_rng(6)
    far_frame = np.array([-60.0, 35.0, math.radians(-150.0)])     # b's origin 70 m from the room
    al = align(truth_map(truth, rng), in_frame(truth_map(truth, rng), far_frame))
    dist_m, ang_deg = pose_error(al.pose, far_frame)
    assert dist_m < 0.05 and ang_deg < 0.1 and al.inliers == len(truth.walls) + len(truth.points)


def test_three_maps_merge_into_the_first_frame(truth):
    rng = np.random.default_rng(3)
    a = truth_map(truth, rng, drop={("point", 2)})
    b = in_frame(truth_map(truth, rng, drop={("point", 5)}), FRAME)
    c_frame = np.array([-2.0, 0.5, math.radians(-60.0)])
    c = in_frame(truth_map(truth, rng), c_frame)
    merged, reports = merge([a, b, c], names=["a.json", "b.json", "c.json"])
    assert [r.name for r in reports] == ["b.json", "c.json"]
    assert pose_error(reports[0].alignment.pose, FRAME)[0] < 1e-3
    assert pose_error(reports[1].alignment.pose, c_frame)[0] < 1e-3
    keys = features_of(merged, truth)
    assert None not in keys and len(keys) == len(set(keys)) == len(truth.walls) + len(truth.points)


def test_too_little_or_ambiguous_shared_structure_is_an_alignment_error(truth):
    rng = np.random.default_rng(4)
    a = truth_map(truth, rng)
    cov = np.eye(2) * 1e-6
    lone = [LandmarkEstimate(0, "corner", np.array([1.0, 1.0]), cov, 3, True)]
    with pytest.raises(AlignmentError, match="map b has 1 point landmark"):
        align(a, lone)
    elsewhere = [LandmarkEstimate(k, "corner", np.array(p, float), cov, 3, True)
                 for k, p in enumerate([(10.0, 0.0), (10.7, 0.0), (10.0, 5.3)])]       # another room
    with pytest.raises(AlignmentError, match="not enough shared structure|nothing shared"):
        align(a, elsewhere)
    square = [LandmarkEstimate(k, "corner", np.array(p, float), cov, 3, True)
              for k, p in enumerate([(0, 0), (2, 0), (2, 2), (0, 2)])]
    with pytest.raises(AlignmentError, match="ambiguous"):
        align(square, in_frame(square, FRAME), min_inliers=3)
    with pytest.raises(AlignmentError, match="has no landmarks"):
        align([], a)


# ---- the command line -----------------------------------------------------------------------

def _write(path, landmarks):
    return export.write_json(path, export.to_json(landmarks))


@pytest.fixture
def two_maps(truth, tmp_path):
    rng = np.random.default_rng(5)
    first = _write(tmp_path / "one" / "map.json", truth_map(truth, rng))
    second = _write(tmp_path / "two" / "map.json", in_frame(truth_map(truth, rng, drop={("point", 1)}), FRAME))
    return first, second


def test_cli_merges_maps_and_the_merged_map_exports(two_maps, tmp_path, capsys, truth):
    first, second = two_maps
    out = tmp_path / "merged.json"
    assert main(["merge", str(first), str(second.parent), "-o", str(out)]) == 0     # a file and a session folder
    printed = capsys.readouterr().out
    found = re.search(rf"{re.escape(str(second))}: at x (\S+) m, y (\S+) m, heading (\S+) deg", printed)
    x, y, heading_deg = (float(v) for v in found.groups())
    dist_m, ang_deg = pose_error((x, y, math.radians(heading_deg)), FRAME)
    assert dist_m < 0.003 and ang_deg < 0.06                # as printed: to the mm and 0.01 deg
    assert "18 matched, 0 new" in printed
    merged = export.read_json(out)
    keys = features_of(merged, truth)
    assert None not in keys and len(keys) == len(set(keys)) == 19
    for fmt, name in (("geojson", "m.geojson"), ("nav2", "m.yaml"), ("json", "m2.json"), ("png", "m.png")):
        assert main(["export", str(out), "--format", fmt, "-o", str(tmp_path / name), "-q"]) == 0
    assert "export: 19 landmarks" in capsys.readouterr().out
    assert len(json.loads((tmp_path / "m.geojson").read_text())["features"]) == 19


def _bad_files(tmp_path, good):
    doc = json.loads(good.read_text())
    cases = {}

    def put(name, text, expect):
        path = tmp_path / name
        path.write_text(text) if isinstance(text, str) else path.write_bytes(text)
        cases[name] = (path, expect)

    put("empty.json", "", "not JSON")
    put("text.json", "walls: 4\n", "not JSON")
    put("binary.json", b"\x89PNG\r\n\x1a\n\x00\xff", "not JSON")
    put("list.json", "[1, 2]", "not an irmap feature map")
    put("v2.json", json.dumps({**doc, "version": 2}), "version 2")
    put("dict_landmarks.json", json.dumps({**doc, "landmarks": {"a": 1}}), "landmarks: expected a list")
    for name, change, expect in [
        ("no_type.json", lambda lm: lm.pop("type"), "landmarks[0]: malformed"),
        ("bad_type.json", lambda lm: lm.update(type="tree"), "unknown type 'tree'"),
        ("short_cov.json", lambda lm: lm.update(covariance=[1e-6, 0.0, 1e-6]), "landmarks[0]: malformed"),
        ("nan_cov.json", lambda lm: lm["covariance"][0].__setitem__(0, float("nan")), "covariance is not finite"),
        ("string_rho.json", lambda lm: lm["line"].update(rho_m="far"), "landmarks[0]: malformed"),
        ("zero_cov.json", lambda lm: lm.update(covariance=[[0.0, 0.0], [0.0, 0.0]]), "not positive definite"),
        ("negative_cov.json", lambda lm: lm.update(covariance=[[-1e-6, 0.0], [0.0, 1e-6]]), "not positive definite"),
        ("skew_cov.json", lambda lm: lm.update(covariance=[[1e-6, 5e-7], [-5e-7, 1e-6]]), "not symmetric"),
        ("far.json", lambda lm: lm["line"].update(rho_m=1e9), "beyond"),
    ]:
        d = json.loads(good.read_text())
        change(d["landmarks"][0])
        put(name, json.dumps(d), expect)
    cases["missing.json"] = (tmp_path / "missing.json", "cannot read")
    (tmp_path / "empty_folder").mkdir()
    cases["empty_folder"] = (tmp_path / "empty_folder", "a folder without a map.json")
    return cases


def test_cli_bad_map_files_are_one_line_errors_naming_the_file_and_problem(two_maps, tmp_path, capsys):
    first, _ = two_maps
    cases = _bad_files(tmp_path, first)
    for name, (path, expect) in cases.items():
        code = main(["merge", str(first), str(path), "-o", str(tmp_path / "out.json")])
        err = capsys.readouterr().err
        assert code == 2, name
        assert err.startswith("irmap: error: ") and err.count("\n") == 1, (name, err)
        assert str(path) in err and expect in err, (name, err)
        assert "Traceback" not in err
    assert not (tmp_path / "out.json").exists()


def test_cli_maps_that_cannot_be_aligned_are_one_line_errors(two_maps, tmp_path, capsys):
    first, _ = two_maps
    cov = np.eye(2) * 1e-6
    other = _write(tmp_path / "other.json", [LandmarkEstimate(k, "corner", np.array(p, float), cov, 3, True)
                                               for k, p in enumerate([(10.0, 0.0), (10.7, 0.0), (10.0, 5.3)])])
    code = main(["merge", str(first), str(other), "-o", str(tmp_path / "out.json")])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("irmap: error: merge: ") and err.count("\n") == 1
    assert str(first) in err and str(other) in err
    assert main(["merge", str(first), "-o", str(tmp_path / "out.json")]) == 2
    assert "two maps or more" in capsys.readouterr().err
    assert not (tmp_path / "out.json").exists()
