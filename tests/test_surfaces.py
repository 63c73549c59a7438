"""The detector's surfaces from reference files: the same libraries as simulated ones, logged
with the session, resampled onto any scan step; bad files refused in one line; a full turn
that repeats its first angle; a rig of the matrix calibrated and mapped end to end."""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from irmap.cli import main
from irmap.config import ScanPlan
from irmap.dataset import DatasetError, ScanSet, load, save
from irmap.detector import Variant
from irmap.session import Session, build_detector, load_session, replay, run
from irmap.surfaces import libraries, read_reference_file, file_variants, window_grid
from irmap.config import ReferenceFile
from irmap_robot.config import ConfigError, default_config_path

ROOM = default_config_path("room.yaml")
SHORT = "trajectory.waypoints_cm=[[200, 40], [360, 40], [360, 120]]"


@pytest.fixture(scope="module")
def cfg():
    return load_session(ROOM, [SHORT])


@pytest.fixture(scope="module")
def simulated(cfg):
    """The room's simulated libraries, variant -> library."""
    return libraries(cfg)


def as_dataset(libs: dict, material: str) -> ScanSet:
    """One surface's simulated references as ``irmap calibrate`` writes them: the unturned
    scans, then every turned edge with its yaw in ``truth_orientation_rad``."""
    plain = next(lib.refs for v, lib in libs.items() if v.material == material and not v.edge_orientation_rad)
    radius = next(v.cylinder_radius_m for v in libs if v.material == material)
    parts = [(plain, 0.0)] + [(lib.refs.select(lib.refs.truth_type == "edge"), v.edge_orientation_rad)
                              for v, lib in libs.items() if v.material == material and v.edge_orientation_rad]
    cat = lambda f: np.concatenate([getattr(p, f) for p, _ in parts])     # noqa: E731
    return ScanSet(plain.scan_angle_rad, cat("intensity_v"), cat("truth_type"), cat("truth_range_m"),
                   cat("truth_azimuth_rad"), plain.sensor_names, plain.separation_m, cat("intensity_std_v"),
                   None, {"surface": material, "cylinder_radius_m": radius},
                   truth_orientation_rad=np.concatenate([np.full(p.n_scans, yaw) for p, yaw in parts]))


@pytest.fixture(scope="module")
def files(simulated, tmp_path_factory):
    """The room's three surfaces written as reference files: ``SURFACE=PATH`` for --refs."""
    folder = tmp_path_factory.mktemp("refs")
    out = []
    for material in dict.fromkeys(v.material for v in simulated):
        out.append(f"{material}={save(as_dataset(simulated, material), folder / material)}")
    return out


def test_reference_files_give_the_simulated_libraries_exactly(cfg, simulated, files):
    fcfg = load_session(ROOM, [SHORT], refs=files)
    assert fcfg.variants == () and len(fcfg.datasets) == 3
    from_files = libraries(fcfg)
    assert set(from_files) == set(simulated)                  # every variant, the turned edges too
    for v, lib in simulated.items():
        for t in ("plane", "corner", "edge", "cylinder"):
            assert np.array_equal(from_files[v][t].scans, lib[t].scans)
            assert np.array_equal(from_files[v][t].range_m, lib[t].range_m)
        assert from_files[v].noise_v == lib.noise_v


def test_a_session_mapped_from_files_is_logged_with_them_and_replays_alike(cfg, files, tmp_path):
    fcfg = load_session(ROOM, [SHORT], refs=files)
    log = tmp_path / "session.jsonl"
    steps, det = run(fcfg, fcfg.simulated_rig(), log)
    sim_steps, _ = run(cfg, cfg.simulated_rig(), None)
    assert np.array_equal(steps[-1].pose, sim_steps[-1].pose)        # the same references, the same map
    header = json.loads(log.read_text().splitlines()[0].split(" ", 1)[1])
    assert [r["surface"] for r in header["references"]] == ["white_paint", "wood", "aluminium"]
    assert "datasets" not in header["config"]["references"]          # no path from the log is opened
    assert header["detector_levels"]["min_peak_v"] == pytest.approx(det.min_peak_v)
    for refs in (None, files):
        rcfg, again, _, skipped = replay(log, refs=refs)
        assert skipped == [] and np.array_equal(again[-1].pose, steps[-1].pose)
        assert [lm.mean.tolist() for lm in again[-1].landmarks] == [lm.mean.tolist() for lm in steps[-1].landmarks]


def test_a_log_whose_embedded_references_were_altered_or_dropped_is_refused(cfg, files, tmp_path):
    from irmap.sessionlog import LogError, LogWriter, read_records

    fcfg = load_session(ROOM, ["trajectory.waypoints_cm=[[200, 40]]"], refs=files)
    log = tmp_path / "session.jsonl"
    run(fcfg, fcfg.simulated_rig(), log)
    with open(log, "rb") as f:
        records = list(read_records(f))
    altered, dropped = tmp_path / "altered.jsonl", tmp_path / "dropped.jsonl"
    with LogWriter(altered) as a, LogWriter(dropped) as d:
        for rec in records:
            if rec["record"] == "references" and rec["surface"] == "wood":
                d_rec = dict(rec, sha256="0" * 64)
                a.write(d_rec)
                continue
            a.write(rec)
            d.write(rec)
    with pytest.raises(DatasetError, match="wood.*do not match their hash"):
        replay(altered)
    with pytest.raises(LogError, match="does not hold: .*wood.*give them with --refs"):
        replay(dropped)


def test_references_on_a_finer_grid_are_resampled_onto_the_scans_step(cfg, simulated, tmp_path):
    """A 0.15 deg grid (every point of the 0.3 deg window and one between each) gives the
    window's references at its points, whatever lies between them."""
    ds = as_dataset(simulated, "wood")
    a = ds.scan_angle_rad
    mid = 0.5 * (a[:-1] + a[1:])
    fine = np.sort(np.concatenate([a, mid]))
    x = ds.intensity_v
    between = 0.5 * (x[..., :-1] + x[..., 1:]) + 0.37            # anything: it is not sampled
    dense = np.empty(x.shape[:-1] + (fine.size,))
    dense[..., 0::2], dense[..., 1::2] = x, between
    fine_ds = dataclasses.replace(ds, scan_angle_rad=fine, intensity_v=dense,
                                  intensity_std_v=np.repeat(ds.intensity_std_v, 2, axis=-1)[..., :fine.size])
    path = save(fine_ds, tmp_path / "wood-fine")
    rs = read_reference_file(ReferenceFile(path))
    got = file_variants(rs, window_grid(cfg), 2, 75.0)
    v = Variant("wood", 0.048)
    lib = simulated[next(u for u in simulated if u.material == "wood")]
    assert np.allclose(got[v]["plane"].scans, lib["plane"].scans, atol=1e-12)
    assert got[v].angles_rad.size == window_grid(cfg).n


def _bad(tmp_path, simulated, change) -> str:
    ds = change(as_dataset(simulated, "wood"))
    return str(save(ds, tmp_path / "bad"))


@pytest.mark.parametrize("change, problem", [
    (lambda d: dataclasses.replace(d, intensity_v=d.intensity_v[:, :1], intensity_std_v=d.intensity_std_v[:, :1],
                                   sensor_names=("centre",), separation_m=0.0), "wrong sensors"),
    (lambda d: d.select(d.truth_type != "cylinder"), "missing type: no cylinder"),
    (lambda d: dataclasses.replace(d, scan_angle_rad=d.scan_angle_rad[100:-100], intensity_v=d.intensity_v[..., 100:-100],
                                   intensity_std_v=d.intensity_std_v[..., 100:-100]), "grid too narrow"),
    (lambda d: dataclasses.replace(d, meta={}), "no cylinder radius"),
])
def test_a_bad_reference_file_gives_one_line_naming_it_and_the_problem(simulated, tmp_path, capsys, change, problem):
    path = _bad(tmp_path, simulated, change)
    code = main(["run", "--config", str(ROOM), "--set", SHORT, "--refs", f"wood={path}", "--no-rerun", "-q",
                 "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and path in err and problem in err


def test_missing_reference_files_and_bad_refs_values_are_one_line_errors(tmp_path, capsys):
    for refs, problem in ((str(tmp_path / "nothing.npz"), "no such reference file"), ("=x.npz", "--refs")):
        code = main(["run", "--config", str(ROOM), "--refs", refs, "--no-rerun", "-q", "--out", str(tmp_path)])
        err = capsys.readouterr().err.strip()
        assert code == 2 and len(err.splitlines()) == 1 and problem in err


# -- a full turn that repeats its first angle ---------------------------------------------------
def test_a_full_turn_may_repeat_its_first_angle(cfg, tmp_path):
    """-180..180 deg in 0.5 deg steps (721 readings, both ends) is a full turn; the detector
    sees the 720 distinct ones; 722 is more than a full turn."""
    plan = load_session(ROOM, ["scan.step_deg=0.5", "scan.count=721"]).scan
    assert plan == ScanPlan(-180000, 500, 721) and plan.circular and plan.repeats_first and plan.detected == 720
    assert not ScanPlan(-180000, 500, 700).circular
    with pytest.raises(ConfigError, match="scan.count: 722 steps of 0.5 deg exceed a full turn.*721 with its first"):
        load_session(ROOM, ["scan.step_deg=0.5", "scan.count=722"])


def test_a_repeated_end_is_left_out_of_detection(cfg):
    rcfg = load_session(ROOM, [SHORT, "scan.count=1201"])
    det = build_detector(cfg)
    rig = rcfg.simulated_rig()
    reading = rig.scan(rcfg.scan.start_mdeg, rcfg.scan.step_mdeg, rcfg.scan.count)
    assert reading.intensity_v.shape == (2, 1201)
    s = Session(rcfg, det)
    assert s.angles.size == 1200 and math.isclose(s.angles[-1] - s.angles[0], math.radians(359.7))
    got = s.step(np.zeros(3), reading).detections
    want = det.detect(cfg.scan.angles_rad(), reading.intensity_v[:, :1200], True)
    assert [(d.type, d.range_m, d.azimuth_rad) for d in got] == [(d.type, d.range_m, d.azimuth_rad) for d in want]


# -- a new user's replay: a log and a reference file, nothing else -------------------------------
def test_a_log_with_no_world_replays_from_reference_files_alone_the_same_map_every_time(cfg, files, tmp_path, capsys):
    from irmap.sessionlog import LogWriter, read_records

    fcfg = load_session(ROOM, [SHORT], refs=files)
    log = tmp_path / "made.jsonl"
    run(fcfg, fcfg.simulated_rig(), log)
    bare = tmp_path / "bare.jsonl"
    with open(log, "rb") as f, LogWriter(bare) as w:
        for rec in read_records(f):
            if rec["record"] == "references":
                continue                                   # another tool's log: no references in it
            if rec["record"] == "header":
                rec = {k: v for k, v in rec.items() if k not in ("files", "references")}
                rec["config"] = {k: v for k, v in rec["config"].items() if k not in ("world", "trajectory")}
            w.write(rec)
    maps = []
    for k in range(2):
        out = tmp_path / f"out{k}"
        args = ["replay", str(bare), "--out", str(out), "--no-rerun", "-q", "--workers", "1"]
        assert main(args + [a for r in files for a in ("--refs", r)]) == 0
        maps.append((out / "map.json").read_bytes())
    assert maps[0] == maps[1] and b'"landmarks"' in maps[0]
    assert "against the ground truth" not in capsys.readouterr().out      # no world: no truth, no metrics


# -- a rig of the matrix, end to end --------------------------------------------------------------
def test_a_rig_of_the_matrix_calibrated_as_a_user_would_then_mapped(tmp_path, capsys):
    """The narrower, dimmer rig: its references made with irmap calibrate --fixture, then a
    short session mapped with them alone and the shipped settings: every feature in reach
    (the references' own reach) found, nothing else."""
    from irmap.rigs import load_rig

    rig = load_rig("narrow-dim")
    sensor, targets = rig.write(tmp_path / "rig")
    refs = []
    for material in ("white_paint", "wood"):
        out = tmp_path / material
        assert main(["calibrate", "--fixture", "--rig", "dual", "--sensor", str(sensor), "--targets", str(targets),
                     "--surface", material, "--cylinder-radius-cm", "4.8", "--half-width-deg", "75",
                     "--step-deg", "0.3", "--types", "plane,corner,edge,cylinder", "--out", str(out)]) == 0
        refs += ["--refs", f"{out}.npz"]
    capsys.readouterr()
    out = tmp_path / "session"
    assert main(["run", "--config", str(ROOM), "--set", SHORT, "--set", f"sensor={sensor}", "--set",
                 f"targets={targets}", "--no-rerun", "-q", "--out", str(out)] + refs) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["features_in_reach"] >= 3 and m["recall"] == 1.0 and m["precision"] == 1.0
    assert m["surfaces_without_references"] == ["aluminium"]          # the cabinet and the pipe
    assert "out of reach for want of references: every feature of aluminium" in capsys.readouterr().out
    assert m["wall_rho_mae_cm"] < 0.5 and m["final_pose_error_cm"] < 2.0
    header = json.loads((out / "session.jsonl").read_text().splitlines()[0].split(" ", 1)[1])
    assert {r["surface"] for r in header["references"]} == {"white_paint", "wood"}
    # the rig is dimmer: its reach, where its calibration lost each type, is its own (the
    # built-in sensor's painted plane reaches 75 cm)
    reach = {r["type"]: r["farthest_cm"] for r in load(tmp_path / "white_paint.npz").meta["reach"]}
    assert 40 < reach["plane"] < 70


def test_a_reference_files_cylinder_radius_must_be_a_radius(simulated, tmp_path):
    for bad in (-0.02, True, 12.0, "4.8"):
        ds = as_dataset(simulated, "wood")
        path = save(dataclasses.replace(ds, meta={**ds.meta, "cylinder_radius_m": bad}), tmp_path / "odd")
        with pytest.raises(DatasetError, match="meta.cylinder_radius_m: expected a cylinder's radius"):
            read_reference_file(ReferenceFile(path))


def test_refs_take_a_surface_only_before_an_equals_sign_outside_the_path():
    from irmap.config import parse_refs

    assert parse_refs(["wood=a/b.npz", "data/run=3/wood.npz"]) == (
        ReferenceFile(Path("a/b.npz"), "wood"), ReferenceFile(Path("data/run=3/wood.npz"), None))
