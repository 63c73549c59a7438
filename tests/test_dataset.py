"""The dataset format: exact round trips, and corrupt or inconsistent files refused by name."""

import json

import numpy as np
import pytest

from irmap.dataset import DatasetError, ScanSet, load, save


def make(n=3, s=2, p=50, seed=0):
    rng = np.random.default_rng(seed)
    return ScanSet(
        scan_angle_rad=np.linspace(-1.0, 1.0, p),
        intensity_v=rng.uniform(0, 10, (n, s, p)),
        intensity_std_v=rng.uniform(0, 0.1, (n, s, p)),
        truth_type=np.array(["plane", "corner", ""][:n]),
        truth_range_m=np.array([0.2, 0.3, np.nan][:n]),
        truth_azimuth_rad=np.array([0.1, -0.2, np.nan][:n]),
        truth_reflectivity=np.array([1.0, 0.9, 1.1][:n]),
        sensor_names=("left", "right")[:s] if s == 2 else ("centre",),
        separation_m=0.11 if s == 2 else 0.0,
        meta={"seed": seed, "protocol": "test"})


def test_round_trip_is_exact(tmp_path):
    ds = make()
    path = save(ds, tmp_path / "set.npz")
    assert path.exists() and (tmp_path / "set.json").exists()
    back = load(tmp_path / "set")
    for name in ("scan_angle_rad", "intensity_v", "intensity_std_v", "truth_range_m",
                 "truth_azimuth_rad", "truth_reflectivity"):
        np.testing.assert_array_equal(getattr(back, name), getattr(ds, name))
    assert back.truth_type.tolist() == ["plane", "corner", ""]
    assert back.sensor_names == ("left", "right") and back.separation_m == 0.11
    assert back.meta == {"seed": 0, "protocol": "test"}
    assert back.select([1]).truth_type.tolist() == ["corner"]


def test_nan_in_a_scan_is_named(tmp_path):
    ds = make()
    save(ds, tmp_path / "set")
    with np.load(tmp_path / "set.npz") as z:
        arrays = dict(z)
    arrays["intensity_v"][1, 0, 7] = np.nan
    np.savez(tmp_path / "set.npz", **arrays)
    with pytest.raises(DatasetError, match=r"set\.npz: intensity_v is not finite at scan 1, sensor 0, position 7"):
        load(tmp_path / "set.npz")


def test_inconsistent_arrays_are_refused():
    with pytest.raises(DatasetError, match="intensity_v must have shape"):
        ScanSet(np.linspace(0, 1, 10), np.zeros((2, 1, 9)), np.array(["", ""]), np.full(2, np.nan), np.full(2, np.nan))
    with pytest.raises(DatasetError, match="strictly increasing"):
        ScanSet(np.array([0.0, 0.2, 0.1]), np.zeros((1, 1, 3)), np.array([""]), np.full(1, np.nan), np.full(1, np.nan))
    with pytest.raises(DatasetError, match="unknown label 'wall'"):
        ScanSet(np.linspace(0, 1, 4), np.zeros((1, 1, 4)), np.array(["wall"]), np.full(1, 0.2), np.zeros(1))
    with pytest.raises(DatasetError, match="truth_range_m must be positive"):
        ScanSet(np.linspace(0, 1, 4), np.zeros((1, 1, 4)), np.array(["plane"]), np.full(1, -0.2), np.zeros(1))
    with pytest.raises(DatasetError, match="holds no scans"):
        ScanSet(np.linspace(0, 1, 4), np.zeros((0, 1, 4)), np.array([]), np.array([]), np.array([]))


def test_corrupt_truncated_and_missing_files(tmp_path):
    save(make(), tmp_path / "set")
    blob = (tmp_path / "set.npz").read_bytes()
    (tmp_path / "set.npz").write_bytes(blob[: len(blob) // 2])
    with pytest.raises(DatasetError, match="corrupt or not an .npz"):
        load(tmp_path / "set.npz")
    (tmp_path / "set.npz").unlink()
    with pytest.raises(DatasetError, match=r"set\.npz: missing"):
        load(tmp_path / "set.npz")
    header = json.loads((tmp_path / "set.json").read_text())
    header["version"] = 99
    (tmp_path / "set.json").write_text(json.dumps(header))
    with pytest.raises(DatasetError, match="version 99 is not supported"):
        load(tmp_path / "set")
    header["version"] = True
    (tmp_path / "set.json").write_text(json.dumps(header))
    with pytest.raises(DatasetError, match="version True is not supported"):
        load(tmp_path / "set")
    header["version"], header["meta"] = 1, ["not", "a", "mapping"]
    (tmp_path / "set.json").write_text(json.dumps(header))
    with pytest.raises(DatasetError, match="meta must be a JSON object"):
        load(tmp_path / "set")
    (tmp_path / "set.json").write_text("{not json")
    with pytest.raises(DatasetError, match="not a readable JSON sidecar"):
        load(tmp_path / "set")
    with pytest.raises(DatasetError, match=r"other\.json: missing"):
        load(tmp_path / "other.npz")


def test_edge_orientation_round_trips_and_is_kept_by_select(tmp_path):
    ds = make()
    assert ds.truth_orientation_rad is None
    save(ds, tmp_path / "plain")
    assert load(tmp_path / "plain").truth_orientation_rad is None      # optional: absent stays absent
    turned = ScanSet(**{**{k: getattr(ds, k) for k in ds.__dataclass_fields__},
                        "truth_orientation_rad": np.array([0.0, -0.5235987755982988, 0.17453292519943295])})
    save(turned, tmp_path / "turned")
    back = load(tmp_path / "turned")
    np.testing.assert_array_equal(back.truth_orientation_rad, turned.truth_orientation_rad)
    assert back.select([2, 1]).truth_orientation_rad.tolist() == [0.17453292519943295, -0.5235987755982988]
    assert back.select(back.truth_type == "plane").truth_orientation_rad.tolist() == [0.0]


def test_a_bad_edge_orientation_is_refused_by_name(tmp_path):
    fields = {k: getattr(make(), k) for k in make().__dataclass_fields__}
    with pytest.raises(DatasetError, match=r"truth_orientation_rad must have shape \(3,\), got \(2,\)"):
        ScanSet(**{**fields, "truth_orientation_rad": np.zeros(2)})
    with pytest.raises(DatasetError, match=r"truth_orientation_rad must have shape \(3,\), got \(3, 1\)"):
        ScanSet(**{**fields, "truth_orientation_rad": np.zeros((3, 1))})
    with pytest.raises(DatasetError, match="truth_orientation_rad is not finite at scan 1"):
        ScanSet(**{**fields, "truth_orientation_rad": np.array([0.0, np.nan, 0.1])})
    save(ScanSet(**{**fields, "truth_orientation_rad": np.zeros(3)}), tmp_path / "set")
    for bad, says in ((np.array([0.0, 0.1, np.inf]), "is not finite at scan 2"),
                      (np.zeros(4), r"must have shape \(3,\), got \(4,\)"),
                      (np.array(["a", "b", "c"]), "must hold numbers")):
        with np.load(tmp_path / "set.npz") as z:
            arrays = dict(z)
        arrays["truth_orientation_rad"] = bad
        np.savez(tmp_path / "set.npz", **arrays)
        with pytest.raises(DatasetError, match=rf"set\.npz: truth_orientation_rad {says}"):
            load(tmp_path / "set.npz")
