"""Mapping sessions: config checks, the plan, a short simulated session live and replayed from
its log (also cut short), its map against the truth, and the ``run``/``replay``/``export``
commands in-process.

The detector's references are built once per test session into a temporary cache
(``IRMAP_CACHE``), never the user's; the sessions drive a short part of configs/room.yaml's
loop (about 30 stops) rather than the whole of it.
"""

import dataclasses
import json
import math
import time

import numpy as np
import pytest
import yaml

from irmap.cli import main
from irmap.detector import Spread
from irmap.export import occupancy, read_json, read_nav2
from irmap.metrics import wall_error
from irmap.session import build_detector, load_session, plan, replay, run, session_metrics, single_detections
from irmap.sessionlog import Skipped
from irmap_robot.config import ConfigError, default_config_path
from irmap_robot.geometry import compose
from irmap_robot.world import TARGET_TYPES

ROOM = default_config_path("room.yaml")
SHORT = "trajectory.waypoints_cm=[[200, 40], [360, 40], [360, 120]]"      # along y = 40, then up x = 360
SHORTER = "trajectory.waypoints_cm=[[200, 40]]"


@pytest.fixture(scope="module")
def cfg():
    return load_session(ROOM, [SHORT])


@pytest.fixture(scope="module")
def detector(cfg):
    return build_detector(cfg)


@pytest.fixture(scope="module")
def live(cfg, detector, tmp_path_factory):
    """The short session run live on the simulated rig: (every step whole, log path)."""
    log = tmp_path_factory.mktemp("live") / "session.jsonl"
    whole = []
    steps, _ = run(cfg, cfg.simulated_rig(), log, detector, on_step=whole.append)
    assert [s.index for s in steps] == [s.index for s in whole]
    return whole, log


@pytest.fixture(scope="module")
def known(live, detector):
    """The live log replayed with the true poses (mapping.mode=known)."""
    return replay(live[1], ["mapping.mode=known"], detector=detector)


# -- configuration errors ---------------------------------------------------------------------
def config_error(overrides) -> str:
    with pytest.raises(ConfigError) as exc:
        load_session(ROOM, overrides)
    text = str(exc.value)
    assert "\n" not in text and text.startswith(str(ROOM))
    return text


@pytest.mark.parametrize("overrides,words", [
    (["robot.colour=red"], ["robot.colour: unknown key"]),
    (["mapping.mode=fast"], ["mapping.mode", "slam, known", "'fast'"]),
    (["trajectory.waypoints_cm=[[270, 140]]"], ["trajectory.waypoints_cm[0]", "(270, 140) cm", "unreachable",
                                                 "not in the room's free space"]),
    (["trajectory.waypoints_cm=[[200, 40], [450, 40]]"], ["trajectory.waypoints_cm[1]", "(450, 40)", "unreachable"]),
    (["trajectory.waypoints_cm=[[200, 40], [200, -30]]"], ["trajectory.waypoints_cm[1]", "unreachable"]),
    (["trajectory.waypoints_cm=[[200, 10]]"], ["trajectory.waypoints_cm[0]", "unreachable",
                                               "within the robot's radius (15 cm)"]),
    (["trajectory.waypoints_cm=[[360, 40], [360, 260], [200, 100]]"],
     ["trajectory", "the leg from (360, 260) to (200, 100) cm runs through a wall or object"]),   # the pillar
    (["trajectory.waypoints_cm=[[40, 140], [320, 140]]"], ["the leg from (40, 140) to (320, 140) cm runs through"]),
    (["trajectory.waypoints_cm=[[200, 80], [40, 80]]"], ["the leg from (40, 40) to (200, 80) cm runs through"]),  # a leg
    (["robot.start.position_cm=[40, 5]"], ["robot.start", "unreachable"]),
    (["references.sigma_scale.plane.azimth=1"], ["references.sigma_scale.plane.azimth: unknown key"]),
    (["references.sigma_scale.plane.range=-2"], ["references.sigma_scale.plane.range", ">= 0.1"]),
    (["references.sigma_scale.edge=big"], ["references.sigma_scale.edge", "expected a number or {range, azimuth",
                                            "'big'"]),
])
def test_a_bad_session_config_is_one_line_naming_the_key(overrides, words):
    text = config_error(overrides)
    for w in words:
        assert w in text


def test_a_types_spread_is_one_factor_or_its_range_and_azimuth_factors():
    cfg = load_session(ROOM, ["references.sigma_scale.edge=2.5", "references.sigma_scale.corner={azimuth: 4}"])
    assert cfg.sigma_scale["edge"] == Spread(2.5, 2.5)
    assert cfg.sigma_scale["corner"] == Spread(1.0, 4.0)          # what is not given: 1, never growing
    assert cfg.sigma_scale["plane"] == Spread(2.0, 1.0, 0.42)     # the shipped room's
    assert load_session(ROOM, ["references.sigma_scale={}"]).sigma_scale == {t: Spread() for t in TARGET_TYPES}


@pytest.mark.parametrize("start", [[270, 140], [450, 40]])
def test_a_start_inside_the_pillar_or_outside_the_room_is_unreachable(start):
    text = config_error([f"robot.start.position_cm={start}", f"trajectory.waypoints_cm=[{start}]"])
    assert "robot.start" in text and "unreachable" in text


def test_a_modified_copy_of_the_config_finds_the_shipped_files(tmp_path):
    raw = yaml.safe_load(ROOM.read_text())
    raw["trajectory"]["waypoints_cm"] = [[200, 40]]
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(raw))
    cfg = load_session(path)
    assert np.allclose(cfg.waypoints_m, [[2.0, 0.4]])
    assert cfg.files["sensor"] == default_config_path("sensor.yaml").read_text()
    raw["robot"]["colour"] = "red"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError, match=r"short.yaml: robot.colour: unknown key"):
        load_session(path)


# -- the plan -------------------------------------------------------------------------------------
@pytest.mark.parametrize("overrides", [[], [SHORT], ["trajectory.waypoints_cm=[[40, 40], [200, 40], [200, 40], "
                                                     "[200, 140]]", "trajectory.step_cm=7"]])
def test_the_plan_ends_at_the_last_waypoint_in_steps_of_at_most_step_cm(overrides):
    cfg = load_session(ROOM, overrides)
    moves = plan(cfg)
    pose = cfg.start_pose
    visited = [pose[:2]]
    for u in moves:
        assert u[1] == 0.0                                       # no sideways moves
        assert (u[0] == 0.0) != (u[2] == 0.0)                    # a turn or a straight step
        assert 0.0 <= u[0] <= cfg.step_m + 1e-12
        assert abs(u[2]) <= math.pi
        pose = compose(pose, u)
        visited.append(pose[:2])
    assert np.allclose(pose[:2], cfg.waypoints_m[-1], atol=1e-4, rtol=0)   # moves are whole µm and µrad
    # every waypoint is reached on the way, in order
    k = 0
    for w in cfg.waypoints_m:
        k = next(j for j in range(k, len(visited)) if np.allclose(visited[j], w, atol=1e-4, rtol=0))


def test_the_short_plan_has_the_expected_moves(cfg):
    moves = plan(cfg)
    # 160 cm in 11 steps, 160 cm in 11, a quarter turn left, 80 cm in 6
    assert len(moves) == 11 + 11 + 1 + 6
    assert np.allclose([u[0] for u in moves[:22]], 1.6 / 11)
    assert moves[22][2] == pytest.approx(math.pi / 2)
    assert np.allclose([u[0] for u in moves[23:]], 0.8 / 6)


# -- live and replayed ----------------------------------------------------------------------------
def test_the_session_scans_at_every_stop_and_follows_the_plan(cfg, live):
    steps, _ = live
    assert len(steps) == len(plan(cfg)) + 1
    assert [s.index for s in steps] == list(range(len(steps)))
    assert np.allclose(steps[-1].true_pose, [3.6, 1.2, math.pi / 2], atol=1e-4)
    assert steps[-1].scan.intensity_v.shape == (2, 1200)


def same_maps(a, b):
    assert len(a) == len(b) and len(a) > 0
    for x, y in zip(a, b):
        assert (x.id, x.type, x.sightings, x.confirmed) == (y.id, y.type, y.sightings, y.confirmed)
        assert np.array_equal(x.mean, y.mean) and np.array_equal(x.covariance, y.covariance)


def test_replay_gives_the_live_session_exactly(cfg, live, detector):
    steps, log = live
    again = []
    rcfg, kept, _, skipped = replay(log, detector=detector, on_step=again.append)
    assert skipped == []
    # only the last step is kept whole: memory does not grow with the scans
    assert all(s.scan is None and s.landmarks is None for s in kept[:-1])
    assert kept[-1].scan is not None and [s.index for s in kept] == [s.index for s in again]
    written = {"prune_after", "forget_after", "match_probability", "cleaning"}     # the header writes these out, as it does detector:
    raw = {k: v for k, v in rcfg.raw.items() if k != "detector"}
    raw["mapping"] = {k: v for k, v in raw["mapping"].items() if k not in written}
    assert raw == cfg.raw
    assert rcfg.detector == cfg.detector and rcfg.raw["detector"] == dataclasses.asdict(cfg.detector)
    assert rcfg.seed == cfg.seed and rcfg.source == str(log)
    assert len(again) == len(steps)
    for a, b in zip(steps, again):
        assert np.array_equal(a.odometry, b.odometry) and np.array_equal(a.true_pose, b.true_pose)
        assert np.array_equal(a.scan.intensity_v, b.scan.intensity_v)
        assert np.array_equal(a.pose, b.pose) and np.array_equal(a.pose_covariance, b.pose_covariance)
        assert [(d.type, d.range_m, d.landmark) for d in a.detections] == \
               [(d.type, d.range_m, d.landmark) for d in b.detections]
        if a.landmarks:
            same_maps(a.landmarks, b.landmarks)
    same_maps(steps[-1].landmarks, again[-1].landmarks)


def test_replay_with_worker_processes_gives_the_same_map(live, detector):
    """Detection in two worker processes, started while this one detects the first scans,
    gives the serial replay's map; the log is long enough that the workers take part."""
    steps, log = live
    _, serial, _, _ = replay(log, detector=detector)
    seen = []

    def slow(step):                  # a slow consumer (a viewer, say) lets the workers start
        seen.append(step.index)
        time.sleep(0.3)

    counts = {}
    _, pooled, _, _ = replay(log, detector=detector, workers=2, on_step=slow, counts=counts)
    assert counts["workers"] > 0 and counts["here"] + counts["workers"] == len(serial)
    assert [s.index for s in pooled] == [s.index for s in serial] == seen
    for a, b in zip(serial, pooled):
        assert np.array_equal(a.pose, b.pose) and np.array_equal(a.pose_covariance, b.pose_covariance)
        assert [d.type for d in a.detections] == [d.type for d in b.detections]
        np.testing.assert_array_equal([(d.range_m, d.azimuth_rad) for d in a.detections],
                                      [(d.range_m, d.azimuth_rad) for d in b.detections])    # NaN too
    same_maps(serial[-1].landmarks, pooled[-1].landmarks)


def test_a_scan_that_fails_in_a_worker_fails_where_it_would_here(cfg, live, detector):
    """A scan that raises in a worker raises the same error at the same scan, after every
    scan before it, as detecting in this process does; the workers end with the stream."""
    from irmap.detector import detect_stream

    steps, _ = live
    scans = [(i, s.scan.intensity_v) for i, s in enumerate(steps * 4)]
    bad = len(scans) - 6
    scans[bad] = (bad, np.full_like(scans[bad][1], np.nan))

    def consume(workers):
        got, counts = [], {}
        with pytest.raises(ValueError) as exc:
            for item, found in detect_stream(detector, cfg.scan.angles_rad(), True, scans, workers, counts=counts):
                got.append((item, [(d.type, d.range_m) for d in found]))
                time.sleep(0.1 if workers > 1 else 0.0)      # let the workers start
        return got, str(exc.value), counts

    here, message, _ = consume(1)
    there, message2, counts = consume(2)
    assert counts["workers"] > 0
    assert [i for i, _ in there] == [i for i, _ in here] == list(range(bad))
    assert message2 == message and "NaN" in message


def test_replay_in_known_mode_puts_the_robot_at_the_true_poses(known):
    kcfg, steps, _, skipped = known
    assert kcfg.mode == "known" and skipped == []
    assert all(np.array_equal(s.pose, s.true_pose) for s in steps[1:])
    assert any(lm.confirmed for lm in steps[-1].landmarks)


def scan_lines(data: bytes):
    """(record index, line number from 1, byte offset, line length) of every scan record."""
    out, offset = [], 0
    for n, line in enumerate(data.split(b"\n")[:-1], start=1):
        rec = json.loads(line[9:])
        if rec["record"] == "scan":
            out.append((rec["index"], n, offset, len(line) + 1))
        offset += len(line) + 1
    return out


def test_a_log_cut_inside_a_scan_replays_every_complete_scan(live, detector, tmp_path):
    steps, log = live
    data = log.read_bytes()
    scans = scan_lines(data)
    rng = np.random.default_rng(4)
    index, line, offset, length = scans[int(rng.integers(5, len(scans) - 5))]
    cut = offset + int(rng.integers(1, length - 1))
    short = tmp_path / "cut.jsonl"
    short.write_bytes(data[:cut])
    _, again, _, skipped = replay(short, detector=detector)
    assert len(again) == index                                      # scans 0 .. index - 1
    assert skipped == [Skipped(line, offset, "truncated (no end of line)")]
    for a, b in zip(steps, again):                                  # the same session up to the cut
        assert np.array_equal(a.pose, b.pose)
    same_maps(steps[index - 1].landmarks, again[-1].landmarks)


def test_a_damaged_scan_in_the_middle_costs_its_scan_not_the_robots_position(live, detector, tmp_path):
    steps, log = live
    data = bytearray(log.read_bytes())
    index, line, offset, length = next(s for s in scan_lines(bytes(data)) if s[0] == 15)
    assert steps[15].odometry[0] > 0.1                               # a straight step of ~14.5 cm
    data[offset + length // 2] ^= 0x01
    bad = tmp_path / "damaged.jsonl"
    bad.write_bytes(bytes(data))
    _, again, _, skipped = replay(bad, detector=detector)
    assert skipped == [Skipped(line, offset, "checksum mismatch")]
    assert len(again) == len(steps) - 1
    intact = np.hypot(*(steps[-1].pose - steps[-1].true_pose)[:2])
    damaged = np.hypot(*(again[-1].pose - again[-1].true_pose)[:2])
    assert damaged < intact + 0.03


# -- the map against the truth ---------------------------------------------------------------------
def test_known_poses_recover_the_walls_seen(known, detector):
    kcfg, steps, _, _ = known
    m = session_metrics(kcfg, detector, steps)
    assert m["precision"] == 1.0 and m["type_accuracy"] == 1.0
    assert m["recall"] >= 0.8
    assert m["wall_rho_mae_cm"] < 0.5 and m["wall_phi_mae_deg"] < 0.5
    assert m["final_pose_error_cm"] == 0.0
    walls = [lm for lm in steps[-1].landmarks if lm.confirmed and lm.type == "plane"]
    # the robot drove along y = 0 and up to x = 4: both walls are on the map, each within 0.5 cm, 0.5 deg
    for w_true in (kcfg.truth.walls[0], kcfg.truth.walls[1]):
        assert (w_true.rho_m, w_true.phi_rad) in [(0.0, math.pi / 2), (4.0, 0.0)]
        errs = [wall_error(lm.mean[0], lm.mean[1], w_true) for lm in walls]
        assert min(e[0] for e in errs) < 0.005 and min(e[1] for e in errs) < math.radians(0.5)
    for lm in walls:
        e = min((wall_error(lm.mean[0], lm.mean[1], w) for w in kcfg.truth.walls), key=lambda e: e[0] + e[1])
        assert e[0] < 0.005 and e[1] < math.radians(0.5)
    cylinders = [lm for lm in steps[-1].landmarks if lm.confirmed and lm.type == "cylinder"]
    assert any(np.hypot(*(lm.mean - [1.2, 0.8])) < 0.01 for lm in cylinders)     # the table leg passed


def test_a_steps_prior_pose_is_the_previous_estimate_moved_by_the_odometry(live, known):
    steps, _ = live
    assert np.array_equal(steps[0].prior_pose, steps[0].pose)              # no move before the first scan
    for a, b in zip(steps[:-1], steps[1:]):
        assert np.allclose(b.prior_pose, compose(a.pose, b.odometry), atol=1e-12)
    assert all(np.array_equal(s.prior_pose, s.true_pose) for s in known[1][1:])     # known mode: the pose given


def test_single_scans_placed_with_the_true_poses_are_the_detectors_error_alone(cfg, live, known, detector):
    """Placed with the mapper's own poses, single scans carry its drift as well (SLAM); with
    known poses the two placements are the same."""
    m = session_metrics(cfg, detector, live[0])
    k = session_metrics(known[0], detector, known[1])
    assert k["single_point_rmse_cm"] == pytest.approx(k["single_true_pose_point_rmse_cm"], abs=1e-9)
    assert k["single_wall_rho_mae_cm"] == pytest.approx(k["single_true_pose_wall_rho_mae_cm"], abs=1e-9)
    assert m["single_true_pose_wall_rho_mae_cm"] == pytest.approx(k["single_true_pose_wall_rho_mae_cm"], rel=1e-6)
    assert m["single_wall_rho_mae_cm"] > m["single_true_pose_wall_rho_mae_cm"]
    with pytest.raises(ValueError, match="placed_with"):
        single_detections(cfg, live[0], placed_with="truth")


def test_slam_keeps_the_pose_within_a_few_centimetres(cfg, live, detector):
    steps, _ = live
    m = session_metrics(cfg, detector, steps)
    assert m["precision"] == 1.0
    assert m["final_pose_error_cm"] < 5.0
    assert m["final_pose_error_cm"] > 0.0                    # the odometry is noisy: not trivially exact


# -- the command line ----------------------------------------------------------------------------
METRIC_KEYS = {"recall", "precision", "type_accuracy", "point_rmse_cm", "wall_rho_mae_cm", "wall_phi_mae_deg",
               "final_pose_error_cm"}


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    """``irmap run`` of a shortened copy of configs/room.yaml: (return code, output folder)."""
    base = tmp_path_factory.mktemp("cli")
    raw = yaml.safe_load(ROOM.read_text())
    raw["trajectory"]["waypoints_cm"] = [[200, 40]]
    config = base / "short.yaml"
    config.write_text(yaml.safe_dump(raw))
    out = base / "out"
    code = main(["run", "--config", str(config), "--out", str(out), "-q", "--no-rerun",
                 "--set", "mapping.mode=known"])
    return code, out


def test_cli_run_writes_the_session_and_its_map(cli_run):
    code, out = cli_run
    assert code == 0
    for name in ("session.jsonl", "map.json", "map.geojson", "map.yaml", "map.pgm", "metrics.json"):
        assert (out / name).is_file(), name
    metrics = json.loads((out / "metrics.json").read_text())
    assert METRIC_KEYS <= set(metrics)
    assert metrics["final_pose_error_cm"] == 0.0 and metrics["precision"] == 1.0
    landmarks = read_json(out / "map.json")
    assert landmarks and metrics["landmarks"] == len(landmarks)


def test_cli_replay_gives_the_same_map(cli_run, tmp_path, capsys):
    _, out = cli_run
    assert main(["replay", str(out), "-q", "--no-rerun", "--out", str(tmp_path)]) == 0
    assert "replay: 12 scans" in capsys.readouterr().out
    assert json.loads((tmp_path / "map.json").read_text()) == json.loads((out / "map.json").read_text())
    assert json.loads((tmp_path / "metrics.json").read_text()) == json.loads((out / "metrics.json").read_text())


def test_cli_exports_valid_geojson(cli_run, tmp_path):
    from shapely.geometry import shape

    _, out = cli_run
    target = tmp_path / "map.geojson"
    assert main(["export", str(out), "--format", "geojson", "-o", str(target), "-q"]) == 0
    doc = json.loads(target.read_text())
    landmarks = read_json(out / "map.json")
    assert doc["type"] == "FeatureCollection" and len(doc["features"]) == len(landmarks)
    for f, lm in zip(doc["features"], landmarks):
        g = shape(f["geometry"])
        assert g.is_valid and not g.is_empty
        assert f["properties"]["type"] == lm.type
        if lm.type == "plane":                                 # the segment lies on the wall's line
            xy = np.asarray(g.coords)
            assert np.allclose(xy @ [math.cos(lm.mean[1]), math.sin(lm.mean[1])], lm.mean[0], atol=1e-9)


def test_cli_exports_a_nav2_map_that_reloads(cli_run, tmp_path):
    _, out = cli_run
    target = tmp_path / "nav" / "room.yaml"
    assert main(["export", str(out), "--format", "nav2", "-o", str(target), "--resolution-cm", "4", "-q"]) == 0
    assert target.is_file() and target.with_suffix(".pgm").is_file()
    grid, resolution, origin = read_nav2(target)
    want, want_origin = occupancy(read_json(out / "map.json"), 0.04)
    assert resolution == 0.04 and np.allclose(origin, [*want_origin, 0.0])
    assert np.array_equal(grid, want)
    # the wall y = 0 the robot drove along is occupied under (1 m, 0 m)
    col, row = int((1.0 - origin[0]) / resolution), int((0.0 - origin[1]) / resolution)
    assert grid[row, col] == 100


def test_cli_bad_config_exits_2_with_one_line(tmp_path, capsys):
    raw = yaml.safe_load(ROOM.read_text())
    raw["robot"]["colour"] = "red"
    config = tmp_path / "bad.yaml"
    config.write_text(yaml.safe_dump(raw))
    code = main(["run", "--config", str(config), "--out", str(tmp_path / "out"), "-q", "--no-rerun"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("irmap: error: ") and err.count("\n") == 1 and "robot.colour: unknown key" in err
    assert "Traceback" not in err
    assert not (tmp_path / "out" / "session.jsonl").exists()


def test_cli_unreachable_waypoint_exits_2(tmp_path, capsys):
    code = main(["run", "--config", str(ROOM), "--out", str(tmp_path), "-q", "--no-rerun",
                 "--set", "trajectory.waypoints_cm=[[270, 140]]"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "unreachable" in err


def test_cli_replay_of_something_that_is_not_a_log_exits_2(tmp_path, capsys):
    notes = tmp_path / "session.jsonl"
    notes.write_text("not a log\n")
    assert main(["replay", str(tmp_path), "-q", "--no-rerun"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not an irmap session log" in err and "session.jsonl" in err
    assert main(["replay", str(tmp_path / "missing.jsonl"), "-q", "--no-rerun"]) == 2
    assert "no such log file" in capsys.readouterr().err


def test_the_session_over_the_emulated_serial_rig_maps_what_the_simulated_run_maps(cfg, detector, live, tmp_path):
    """irmap run's pipeline on SerialRig, talking to the device emulator on a pty, with a
    few corrupted lines: the same scans, the same odometry, the same map."""
    from irmap_robot.driver import SerialRig
    from irmap_robot.emulator import Emulator, Faults

    want, _ = live
    faults = Faults(corrupt_rate=0.01)
    got = []
    with Emulator(cfg.simulated_rig, faults=faults, seed=3) as emu, SerialRig(emu.port, timeout_s=0.5) as rig:
        run(cfg, rig, tmp_path / "session.jsonl", detector, on_step=got.append)
    assert len(got) == len(want)
    for a, b in zip(got, want):
        assert np.array_equal(a.scan.intensity_v, b.scan.intensity_v)
        assert np.array_equal(a.odometry, b.odometry)
    la, lb = got[-1].landmarks, want[-1].landmarks
    assert [lm.type for lm in la] == [lm.type for lm in lb]
    assert all(np.array_equal(x.mean, y.mean) and np.array_equal(x.covariance, y.covariance) for x, y in zip(la, lb))


@pytest.mark.parametrize("sig", ["SIGKILL", "SIGTERM"])
def test_a_kill_mid_session_leaves_every_completed_scan_readable(detector, tmp_path, sig):
    """SIGKILL or SIGTERM irmap run once its log holds a few scans: every scan record that was
    written whole reads back, and the log replays; at most the record being written is lost
    (none on SIGTERM, which unwinds like Ctrl-C and closes the log: exit status 128 + 15)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from irmap.sessionlog import LogReader

    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "irmap.cli", "run", "--config", str(ROOM), "--out", str(out), "-q", "--no-rerun",
           "--set", SHORT]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    log = out / "session.jsonl"
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if log.exists() and log.read_bytes().count(b'"record":"scan"') >= 4:
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.stderr.read().decode()
        os.kill(proc.pid, getattr(signal, sig))
    finally:
        proc.wait()
    if sig == "SIGTERM":
        assert proc.returncode == 128 + signal.SIGTERM
    raw = log.read_bytes()
    written = raw.count(b'"record":"scan"')
    reader = LogReader(log)
    scans = [r for r in reader.records() if r["record"] == "scan"]
    assert len(scans) >= 4 and len(scans) >= written - 1
    assert [r["index"] for r in scans] == list(range(len(scans)))
    assert len(reader.skipped) <= (1 if sig == "SIGKILL" else 0)
    _, steps, _, _ = replay(log, detector=detector)
    assert len(steps) == len(scans)


def test_a_log_that_lost_its_first_scan_still_starts_from_the_right_place(live, detector, tmp_path):
    """Without scan 0 the first surviving scan's move is bridged from the start pose with the
    dead-reckoned pose: the replay ends within a centimetre of the intact one (it lacks that
    scan's detections; without the bridge it would be off by the whole first move, 15 cm)."""
    steps, log = live
    data = log.read_bytes()
    _, _, offset, length = next(s for s in scan_lines(data) if s[0] == 0)
    cut = tmp_path / "session.jsonl"
    cut.write_bytes(data[:offset] + data[offset + length:])
    _, got, _, _ = replay(cut, detector=detector)
    assert len(got) == len(steps) - 1
    assert np.hypot(*(got[-1].pose[:2] - steps[-1].pose[:2])) < 0.01


def _without(log, tmp_path, drop: str, section: bool = False):
    """The log with its header's key ``drop`` (or its config's section ``drop``) left out."""
    from irmap.sessionlog import LogWriter, read_records

    with open(log, "rb") as f:
        records = list(read_records(f))
    bad = tmp_path / f"no-{drop}.jsonl"
    with LogWriter(bad) as w:
        for rec in records:
            if rec["record"] == "header":
                rec = dict(rec)
                if section:
                    rec["config"] = {k: v for k, v in rec["config"].items() if k != drop}
                else:
                    rec.pop(drop)
            w.write(rec)
    return bad


def test_a_log_header_without_its_config_is_refused(live, tmp_path):
    from irmap.sessionlog import LogError

    with pytest.raises(LogError, match="header holds no session config"):
        replay(_without(live[1], tmp_path, "config"))


def test_a_log_without_its_files_world_or_trajectory_replays_with_irmaps_defaults(live, detector, tmp_path):
    """A log made by another tool may hold no sensor/targets/protocols texts, no world and no
    trajectory: replay needs none of them (the references are the detector's), and maps alike."""
    steps, log = live
    bare = _without(_without(_without(log, tmp_path, "files"), tmp_path, "world", section=True), tmp_path,
                    "trajectory", section=True)
    cfg, again, _, skipped = replay(bare, detector=detector)
    assert cfg.world is None and cfg.truth is None and cfg.waypoints_m.size == 0 and skipped == []
    assert len(again) == len(steps)
    assert np.array_equal(again[-1].pose, steps[-1].pose)


@pytest.mark.parametrize("offset", ["[.nan, 0]", "[true, 0]", "[5]"])
def test_a_table_offset_that_is_not_two_finite_numbers_is_refused(offset):
    assert "table_offset_cm" in config_error([f"robot.table_offset_cm={offset}"])


def test_a_session_localises_in_the_map_of_another_and_its_log_replays_with_the_map(tmp_path):
    """The room mapped (seed 3), then a session of other noise (seed 4) localised in that map
    from the CLI: the pose within 1 cm on average, never lost; the map stays the saved one;
    the log replays from the map text it holds, with the same poses."""
    first, second = tmp_path / "first", tmp_path / "second"
    assert main(["run", "--config", str(default_config_path("room.yaml")), "--out", str(first), "--seed", "3"]) == 0
    assert main(["run", "--config", str(default_config_path("room.yaml")), "--out", str(second), "--seed", "4",
                 "--set", "mapping.mode=localize", "--set", f"mapping.map={first / 'map.json'}"]) == 0
    metrics = json.loads((second / "metrics.json").read_text())
    assert metrics["mean_pose_error_cm"] < 1.0 and metrics["relocalised_at"] == [] and not metrics["lost_at_end"]
    saved = {lm.id: lm.mean for lm in read_json(first / "map.json")}
    kept = read_json(second / "map.json")
    assert sorted(saved) == sorted(lm.id for lm in kept)
    # the Rerun view: the saved map static under world/saved_map, the state in log/localisation
    from rerun.chunk import RrdReader

    chunks = list(RrdReader(second / "session.rrd").stream().to_chunks())
    saved_points = [ch.to_record_batch().column("Points2D:positions").to_pylist()[0] for ch in chunks
                    if ch.entity_path == "/world/saved_map/points" and ch.is_static]
    assert len(saved_points) == 1 and len(saved_points[0]) == sum(lm.type != "plane" for lm in kept)
    lines = [t for ch in chunks if ch.entity_path == "/log/localisation"
             for t in ch.to_record_batch().column("TextLog:text").to_pylist()]
    assert len(lines) == 1 and lines[0][0].startswith("stop 0: robot (tracking)")
    (first / "map.json").unlink()                       # the replay needs only the log
    cfg, steps, _, _ = replay(second / "session.jsonl")
    assert cfg.mode == "localize" and len(cfg.saved_map) == len(kept)
    final_cm = float(np.hypot(*(steps[-1].pose[:2] - steps[-1].true_pose[:2]))) * 100
    assert final_cm == pytest.approx(metrics["final_pose_error_cm"], abs=1e-6)


# -- two robots in one room ---------------------------------------------------------------------
TWO = default_config_path("two_robots.yaml")
ONE_ROBOT = "robots=[{start: {position_cm: [40, 40], heading_deg: 0}, trajectory: {waypoints_cm: [[200, 40]], step_cm: 15}}]"


def test_the_two_robots_config_has_two_starts_and_two_trajectories():
    cfg = load_session(TWO)
    starts = [p.start_pose for p in cfg.robot_plans()]
    assert len(starts) == 2 and np.allclose(starts[0], [0.4, 0.4, 0]) and np.allclose(starts[1], [3.6, 2.6, math.pi])
    for k, p in enumerate(cfg.robot_plans()):
        assert np.array_equal(cfg.simulated_rig(robot=k).true_pose, p.start_pose)
        pose = p.start_pose
        for u in plan(cfg, k):
            pose = compose(pose, u)
        assert np.allclose(pose[:2], p.waypoints_m[-1], atol=1e-5)
    one = load_session(ROOM)
    assert one.robots == () and len(one.robot_plans()) == 1 and np.array_equal(one.robot_plans()[0].start_pose,
                                                                               one.start_pose)


@pytest.mark.parametrize("config,overrides,words", [
    (TWO, ["robots=[]"], ["robots: expected a list of {start, trajectory}"]),
    (TWO, ["robots=[5]"], ["robots[0]: expected a mapping"]),
    (TWO, ["robots=[{start: {position_cm: [40, 40], heading_deg: 0}}]"], ["robots[0].trajectory: missing"]),
    (TWO, [ONE_ROBOT.replace("heading_deg", "heading")], ["robots[0].start.heading_deg: missing"]),
    (TWO, [ONE_ROBOT.replace("[[200, 40]]", "[[270, 140]]")], ["robots[0].trajectory.waypoints_cm[0]",
                                                               "(270, 140) cm is unreachable"]),
    (TWO, [ONE_ROBOT[:-2] + ", name: a}]"], ["robots[0].name: unknown key"]),
    (ROOM, [ONE_ROBOT], ["robot.start: not with robots"]),
])
def test_a_bad_robots_entry_is_one_line_naming_the_key(config, overrides, words):
    with pytest.raises(ConfigError) as exc:
        load_session(config, overrides)
    text = str(exc.value)
    assert "\n" not in text and text.startswith(str(config))
    for w in words:
        assert w in text


def no_duplicates(landmarks):
    """No two confirmed landmarks of a type at one place (points within 10 cm; walls within 5 cm and 5 deg)."""
    lms = [lm for lm in landmarks if lm.confirmed]
    for i, a in enumerate(lms):
        for b in lms[i + 1:]:
            if a.type != b.type:
                continue
            if a.type == "plane":
                assert not (abs(a.mean[0] - b.mean[0]) < 0.05 and abs(math.remainder(a.mean[1] - b.mean[1], 2 * math.pi))
                            < math.radians(5)), (a, b)
            else:
                assert np.hypot(*(a.mean[:2] - b.mean[:2])) > 0.10, (a, b)


@pytest.fixture(scope="module")
def two(detector, tmp_path_factory):
    """The whole two-robot session, seed 0, live, viewed into an .rrd: (config, steps, log, rrd)."""
    from irmap.viewer import SessionView, open_recording

    base = tmp_path_factory.mktemp("two")
    cfg = load_session(TWO, ["seed=0"])
    rec = open_recording("irmap-test", recording_id="two-robots", save=base / "session.rrd")
    view = SessionView(rec, cfg.table_offset_m)
    steps, _ = run(cfg, cfg.simulated_rig(), base / "session.jsonl", detector, on_step=view.log_step)
    rec.disconnect()
    return cfg, steps, base / "session.jsonl", base / "session.rrd"


def test_two_robots_map_one_room_as_well_as_one_robot(two, detector):
    cfg, steps, _, _ = two
    lengths = [len(plan(cfg, k)) + 1 for k in range(2)]
    assert [s.robot for s in steps[:4]] == [0, 1, 0, 1] and [s.index for s in steps] == list(range(sum(lengths)))
    assert [sum(s.robot == k for s in steps) for k in range(2)] == lengths
    m = session_metrics(cfg, detector, steps)
    one_cfg = load_session(ROOM, ["seed=0"])
    one_steps, _ = run(one_cfg, one_cfg.simulated_rig(), None, detector)
    one = session_metrics(one_cfg, detector, one_steps)
    no_duplicates(steps[-1].landmarks)
    assert m["features_in_reach"] >= one["features_in_reach"]
    assert m["recall"] >= one["recall"] and m["precision"] >= one["precision"]
    assert m["point_rmse_cm"] <= one["point_rmse_cm"] and m["wall_rho_mae_cm"] <= one["wall_rho_mae_cm"]
    assert m["robots"] == 2 and len(m["final_pose_error_cm_per_robot"]) == 2
    assert m["final_pose_error_cm"] == max(m["final_pose_error_cm_per_robot"]) < 3.0
    for k in range(2):
        last = [s for s in steps if s.robot == k][-1]
        assert m["final_pose_error_cm_per_robot"][k] == pytest.approx(np.hypot(*(last.pose[:2] - last.true_pose[:2])) * 100)


def test_a_two_robot_log_names_each_scans_robot_and_replays_to_the_same_map(two, detector):
    from irmap.sessionlog import LogReader

    cfg, steps, log, _ = two
    reader = LogReader(log)
    assert [r["start_pose"] for r in reader.header["robots"]] == [list(p.start_pose) for p in cfg.robot_plans()]
    scans = [r for r in reader.records() if r["record"] == "scan"]
    assert [r["robot"] for r in scans] == [s.robot for s in steps]
    rcfg, again, _, skipped = replay(log, detector=detector)
    assert skipped == [] and len(rcfg.robots) == 2
    assert [s.robot for s in again] == [s.robot for s in steps]
    same_maps(steps[-1].landmarks, again[-1].landmarks)
    assert np.array_equal(steps[-1].pose, again[-1].pose)


def test_a_one_robot_log_has_no_robot_field_and_reads_as_robot_0(live):
    from irmap.sessionlog import LogReader

    reader = LogReader(live[1])
    assert "robots" not in reader.header
    assert all("robot" not in r for r in reader.records() if r["record"] == "scan")
    assert all(s.robot == 0 for s in live[0])


def test_a_lost_scan_of_one_robot_is_bridged_with_its_own_dead_reckoning(two, detector, tmp_path):
    cfg, steps, log, _ = two
    data = log.read_bytes()
    lines = data.splitlines(keepends=True)
    index, line, _, _ = scan_lines(data)[5]
    assert index == 5 and steps[5].robot == 1          # robot 1's third scan
    (tmp_path / "lost.jsonl").write_bytes(b"".join(lines[:line - 1] + lines[line:]))
    _, again, _, skipped = replay(tmp_path / "lost.jsonl", detector=detector)
    assert skipped == [] and len(again) == len(steps) - 1
    for k in range(2):
        a, b = [s for s in steps if s.robot == k][-1], [s for s in again if s.robot == k][-1]
        assert np.hypot(*(a.pose[:2] - b.pose[:2])) < 0.02


def test_rerun_shows_each_robots_path_as_its_own_entity(two):
    from rerun.chunk import RrdReader

    from irmap.viewer import robot_entities

    _, steps, _, rrd = two
    seen = {ch.entity_path for ch in RrdReader(rrd).stream().to_chunks()}
    assert robot_entities(0)["path"] == "world/robot/path" and robot_entities(1)["path"] == "world/robot/1/path"
    for k in range(2):
        for name in ("path", "pose", "pose_covariance", "true_path", "true_pose"):
            assert "/" + robot_entities(k)[name] in seen, (k, name)


def test_the_log_header_writes_the_mappers_settings_out_and_they_read_back():
    """Map cleaning's distances, prune_after, forget_after and match_probability go into the
    header's config whether the config gave them or not, and read back as the same settings;
    a match_probability outside (0, 1) is refused, naming the key."""
    from irmap.config import session_config
    from irmap.session import header_record

    cfg = load_session(default_config_path("room.yaml"), ["mapping.cleaning.same_point_cm=12", "mapping.prune_after=7",
                                                          "mapping.match_probability=0.8"])
    header = header_record(cfg, cfg.simulated_rig().info, cfg.seed)
    mapping = header["config"]["mapping"]
    assert mapping["cleaning"]["same_point_cm"] == 12 and mapping["cleaning"]["reach_cm"] == 30
    assert (mapping["prune_after"], mapping["forget_after"], mapping["match_probability"]) == (7, 100, 0.8)
    back = session_config(header["config"], "log", default_config_path("room.yaml").parent, files=header["files"],
                          replaying=True)
    assert (back.cleaning, back.prune_after, back.forget_after, back.match_probability) == (cfg.cleaning, 7, 100, 0.8)
    assert header_record(load_session(default_config_path("room.yaml")), cfg.simulated_rig().info,
                         cfg.seed)["config"]["mapping"]["match_probability"] is None
    with pytest.raises(ConfigError, match="match_probability"):
        load_session(default_config_path("room.yaml"), ["mapping.match_probability=1.5"])
