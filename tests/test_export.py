"""Map exports: valid GeoJSON geometry, nav2 files that reload to what was written."""

import json
import math

import numpy as np
import pytest
from shapely.geometry import shape

from irmap.export import (FREE, UNKNOWN, occupancy, read_nav2, to_geojson, to_json, wall_endpoints,
                          write_json, write_nav2)
from irmap.mapper import LandmarkEstimate


def sample_map():
    cov = np.array([[1e-4, 2e-6], [2e-6, 4e-4]])
    return [LandmarkEstimate(0, "plane", np.array([2.0, 0.0]), cov, 9, True, (-0.8, 0.9)),
            LandmarkEstimate(1, "plane", np.array([1.5, math.pi / 2]), cov, 4, True, None),
            LandmarkEstimate(2, "corner", np.array([2.0, 1.5]), cov, 5, True),
            LandmarkEstimate(3, "edge", np.array([0.8, 0.6]), cov, 5, True),
            LandmarkEstimate(4, "cylinder", np.array([0.9, -0.7]), cov, 6, True)]


def test_wall_endpoints_lie_on_the_line_over_the_extent():
    ends = wall_endpoints((2.0, 0.0), (-0.8, 0.9))
    assert ends == pytest.approx(np.array([[2.0, -0.8], [2.0, 0.9]]))
    ends = wall_endpoints((1.5, math.pi / 2), None)            # seen once: 10 cm either side of the foot
    assert ends[:, 1] == pytest.approx([1.5, 1.5]) and np.ptp(ends[:, 0]) == pytest.approx(0.2)


def test_geojson_geometries_are_valid_and_typed(tmp_path):
    doc = json.loads(json.dumps(to_geojson(sample_map())))
    kinds = [shape(f["geometry"]).geom_type for f in doc["features"]]
    assert kinds == ["LineString", "LineString", "Point", "Point", "Polygon"]
    assert all(shape(f["geometry"]).is_valid for f in doc["features"])
    cyl = shape(doc["features"][4]["geometry"])
    assert cyl.area == pytest.approx(math.pi * 0.048 ** 2, rel=0.03) and cyl.exterior.is_ccw
    assert doc["features"][2]["properties"]["covariance"] == [[1e-4, 2e-6], [2e-6, 4e-4]]
    assert "WGS 84" in doc["irmap:frame"]["note"]
    back = json.loads(write_json(tmp_path / "map.json", to_json(sample_map())).read_text())
    assert back["landmarks"][4]["position_m"] == [0.9, -0.7] and back["landmarks"][0]["line"]["rho_m"] == 2.0


def test_nav2_map_reloads_to_the_occupancy_written(tmp_path):
    grid, origin = occupancy(sample_map(), resolution_m=0.05)
    assert (grid == 100).any() and (grid == -1).any()
    grid[0, :3] = 0                                             # a few free cells too
    pgm, meta = write_nav2(tmp_path / "room", grid, 0.05, origin)
    head = pgm.read_bytes()[:20].split(b"\n")
    assert head[0] == b"P5" and head[1] == b"%d %d" % (grid.shape[1], grid.shape[0]) and head[2] == b"255"
    back, res, org = read_nav2(meta)
    np.testing.assert_array_equal(back, grid)
    assert res == 0.05 and org == pytest.approx([origin[0], origin[1], 0.0])
    img = np.frombuffer(pgm.read_bytes().split(b"\n", 3)[3], dtype=np.uint8)
    assert set(np.unique(img)) <= {0, FREE, UNKNOWN}
    # the cylinder's centre cell is occupied
    col = int((0.9 - origin[0]) / 0.05)
    row = int((-0.7 - origin[1]) / 0.05)
    assert grid[row, col] == 100


# -- names and absurd maps (issue 18; the command-line cases are in test_hostile.py) ------------------
@pytest.mark.parametrize("given,pgm,meta", [
    ("site.v2.yaml", "site.v2.pgm", "site.v2.yaml"),
    ("site.v2.YML", "site.v2.pgm", "site.v2.YML"),
    ("site.v2", "site.v2.pgm", "site.v2.yaml"),
    ("room", "room.pgm", "room.yaml"),
])
def test_nav2_files_keep_every_dot_of_the_name(tmp_path, given, pgm, meta):
    from irmap.export import nav2_paths

    assert nav2_paths(tmp_path / given) == (tmp_path / pgm, tmp_path / meta)
    grid, origin = occupancy(sample_map(), 0.05)
    assert write_nav2(tmp_path / given, grid, 0.05, origin) == (tmp_path / pgm, tmp_path / meta)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([pgm, meta])


@pytest.mark.parametrize("change,message", [
    (lambda m: m[2].mean.__setitem__(0, 1e308), r"landmarks\[2\] \(id 2, corner\): 1e\+308 m from the origin"),
    (lambda m: m[4].mean.__setitem__(1, math.nan), r"landmarks\[4\] \(id 4, cylinder\): its position is not finite"),
    (lambda m: m[0].mean.__setitem__(0, -2e7), r"landmarks\[0\] \(id 0, plane\): 2e\+07 m from the origin"),
    (lambda m: m[1].covariance.__setitem__((0, 0), math.inf), r"landmarks\[1\].*its covariance is not finite"),
])
def test_absurd_landmarks_are_refused_naming_them(change, message):
    from irmap.dataset import DatasetError
    from irmap.export import check_landmarks

    landmarks = sample_map()
    check_landmarks(landmarks, "map")
    landmarks = [LandmarkEstimate(lm.id, lm.type, lm.mean.copy(), lm.covariance.copy(), lm.sightings, True,
                                  lm.extent_m) for lm in landmarks]
    change(landmarks)
    with pytest.raises(DatasetError, match="^map: " + message):
        check_landmarks(landmarks, "map")


def test_a_map_file_without_a_landmarks_list_is_refused_and_an_empty_one_read(tmp_path):
    from irmap.dataset import DatasetError
    from irmap.export import read_json

    head = {"format": "irmap-feature-map", "version": 1, "frame": "map"}
    (tmp_path / "none.json").write_text(json.dumps(head))
    with pytest.raises(DatasetError, match=r"none\.json: no landmarks list"):
        read_json(tmp_path / "none.json")
    (tmp_path / "empty.json").write_text(json.dumps({**head, "landmarks": []}))
    assert read_json(tmp_path / "empty.json") == []
