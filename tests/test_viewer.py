"""The Rerun session view and the map picture: log synthetic steps, read the .rrd back with
rerun's own reader, and check entities, rows, static vs temporal data and values."""

import dataclasses
import math

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from irmap.drawing import k_sigma
from irmap.mapper import LandmarkEstimate
from irmap.session import MappedDetection, Step
from irmap.truth import TruePoint, TrueWall, Truth
from irmap.viewer import (ENTITIES, LANDMARK_SERIES, NEES_BOUND_95, TIMELINES, SessionView, open_recording,
                          session_blueprint)
from irmap_robot.simulator import ScanReading

OFFSET = (0.05, 0.01)
P = 1200                                       # table positions per scan
COV = np.array([[4e-4, 1e-4], [1e-4, 9e-4]])


def landmarks(k):
    """The map after step k: a wall growing along its line, four point landmarks, one tentative."""
    return [LandmarkEstimate(0, "plane", np.array([2.0, 0.0]), np.diag([1e-4, 1e-4]), 3 + k, True, (-0.5, 0.4 + 0.1 * k)),
            LandmarkEstimate(1, "corner", np.array([2.0, 1.5 + 0.01 * k]), COV, 5, True),
            LandmarkEstimate(2, "edge", np.array([0.8, 0.6]), COV, 4, True),
            LandmarkEstimate(3, "cylinder", np.array([0.9, -0.7]), COV, 6, True),
            LandmarkEstimate(4, "point", np.array([-1.0, 0.3]), COV * 4, 1, False)][: 3 + k]


def make_step(k, nees=True):
    angles = np.radians(np.linspace(-180.0, 180.0, P, endpoint=False))
    inten = np.stack([5.0 * np.exp(-(angles - 0.3) ** 2 / 0.02), 4.0 * np.exp(-(angles - 0.32) ** 2 / 0.02)])
    pose = np.array([0.1 * k, 0.05 * k, 0.2 * k])
    dets = [MappedDetection("corner", 1.2, 0.3, np.diag([1e-5, 1e-4]), np.array([0, 1, 0, 0.0]), 1,
                            np.array([1.1, 0.4 + k])),
            MappedDetection("plane", 1.9, -0.1, np.diag([1e-5, 1e-4]), np.array([1, 0, 0, 0.0]), 0,
                            np.array([2.0, 0.2]))][: 1 + k % 2]
    return Step(index=k, time_s=1.5 * k, odometry=np.array([0.1, 0.0, 0.2]), pose=pose,
                pose_covariance=np.diag([1e-4 * (k + 1), 4e-4 * (k + 1), 1e-4]), true_pose=pose + 0.01,
                scan=ScanReading(angles, inten, np.full_like(inten, 0.01)), detections=dets,
                landmarks=landmarks(k), nis=[1.0 + k, 2.5] if k else [], nees=(0.5 + k) if nees and k != 1 else None)


TRUTH = Truth(walls=(TrueWall(2.0, 0.0, ((np.array([2.0, -1.5]), np.array([2.0, 1.5])),)),
                     TrueWall(1.5, math.pi / 2, ((np.array([2.0, 1.5]), np.array([-2.0, 1.5])),))),
              points=(TruePoint("corner", np.array([2.0, 1.5])), TruePoint("edge", np.array([0.8, 0.6])),
                      TruePoint("cylinder", np.array([0.9, -0.7]), 0.048)))
N_STEPS = 3


def read(path):
    """{entity: [(static, {timeline: values}, {column: values})]} of every chunk of a .rrd."""
    out = {}
    for ch in RrdReader(path).stream().to_chunks():
        rb = ch.to_record_batch()
        cols = {n: rb.column(n).to_pylist() for n in rb.schema.names if ":" in n}
        times = ({n: rb.column(n).to_pylist() for n in ch.timeline_names if n in TIMELINES}     # not TextLog's log_time
                 if not ch.is_static else {})
        out.setdefault(ch.entity_path, []).append((ch.is_static, times, cols))
    return out


def rows(data, entity, column):
    """Temporal rows of one column of one entity, ordered by the pose timeline."""
    got = []
    for static, times, cols in data["/" + entity]:
        if not static and column in cols:
            got += zip(times["pose"], cols[column])
    return [v for _, v in sorted(got, key=lambda r: r[0])]


def static_value(data, entity, column):
    vals = [cols[column] for static, _, cols in data["/" + entity] if static and column in cols]
    assert len(vals) == 1, f"{entity} {column}: {len(vals)} static chunks"
    return vals[0][0]


@pytest.fixture(scope="module")
def rrd(tmp_path_factory):
    path = tmp_path_factory.mktemp("viewer") / "session.rrd"
    rec = open_recording("irmap-test", recording_id="viewer-test", save=path)
    rr.set_log_time_enabled(False, recording=rec)
    view = SessionView(rec, OFFSET, flush_every=2)
    view.log_truth(TRUTH)
    for k in range(N_STEPS):
        view.log_step(make_step(k))
    rec.disconnect()
    return path


PER_STEP = ["path", "pose", "pose_covariance", "true_path", "true_pose", "walls", "points", "cylinders",
            "covariance", "detections", "rays", "intensity", "scan_detections", "landmark_counts"]
STATIC_ONLY = ["world", "scan", "truth_walls", "truth_points", "truth_cylinders", "scan_axes"]


def test_entities_rows_and_static_vs_temporal(rrd):
    data = read(rrd)
    only_when = {"saved_walls", "saved_points", "saved_cylinders", "saved_covariance", "localisation"}   # a saved map, localize
    assert set(data) - {"/__properties"} == {"/" + p for k, p in ENTITIES.items() if k not in only_when}
    for name in PER_STEP:
        chunks = data["/" + ENTITIES[name]]
        temporal = sum(len(next(iter(t.values()))) for s, t, _ in chunks if not s)
        assert temporal == N_STEPS, name
    for name in STATIC_ONLY:
        assert all(s for s, _, _ in data["/" + ENTITIES[name]]), name
    # the series' names and colours are static, their values temporal; NIS only when there were
    # associations (steps 1, 2), NEES only when known (steps 0, 2)
    for name in ("landmark_counts", "nis", "nees"):
        assert static_value(data, ENTITIES[name], "SeriesLines:names")
    assert len(rows(data, ENTITIES["nis"], "Scalars:scalars")) == 2
    assert len(rows(data, ENTITIES["nees"], "Scalars:scalars")) == 2


def test_timelines_are_the_step_index_and_session_time(rrd):
    data = read(rrd)
    pose, session = [], []
    for static, t, _ in data["/" + ENTITIES["pose"]]:
        pose += t["pose"]
        session += [v.total_seconds() for v in t["session_time"]]
    assert sorted(pose) == list(range(N_STEPS))
    assert sorted(session) == pytest.approx([1.5 * k for k in range(N_STEPS)])


def test_y_flip_is_a_transform_and_the_data_stay_in_world_coordinates(rrd):
    data = read(rrd)
    assert static_value(data, "world", "Transform3D:scale") == [[1.0, -1.0, 1.0]]
    assert static_value(data, "scan", "Transform3D:scale") == [[1.0, -1.0, 1.0]]
    walls = np.array(static_value(data, ENTITIES["truth_walls"], "LineStrips2D:strips"))
    assert walls[1].tolist() == [[2.0, 1.5], [-2.0, 1.5]]           # the wall at y = +1.5 m, not -1.5
    arrow = np.array(rows(data, ENTITIES["pose"], "Arrows2D:vectors")[2][0])
    assert math.atan2(arrow[1], arrow[0]) == pytest.approx(0.4, abs=1e-6)   # heading CCW, unflipped


def test_landmarks_are_drawn_at_their_means_with_95_percent_ellipses(rrd):
    data = read(rrd)
    for k in range(N_STEPS):
        lms = [lm for lm in landmarks(k) if lm.type != "plane"]
        got = np.array(rows(data, ENTITIES["points"], "Points2D:positions")[k])
        np.testing.assert_allclose(got, [lm.mean for lm in lms], atol=1e-6)
        labels = rows(data, ENTITIES["points"], "Points2D:labels")[k]
        assert labels == [f"{lm.type} {lm.id}" for lm in lms]
        ellipses = rows(data, ENTITIES["covariance"], "LineStrips2D:strips")[k]
        assert len(ellipses) == len(lms)
        for lm, ring in zip(lms, ellipses):
            d = np.array(ring) - lm.mean
            m2 = np.einsum("ni,ij,nj->n", d, np.linalg.inv(lm.covariance), d)
            np.testing.assert_allclose(m2, k_sigma(0.95) ** 2, rtol=1e-4)
    # the tentative point landmark (step 2) is translucent, the others opaque
    alpha = np.array(rows(data, ENTITIES["points"], "Points2D:colors")[2], dtype=np.uint32) & 0xFF
    assert alpha.tolist() == [255, 255, 255, 110]
    # cylinders as circles of the configured radius about their means
    ring = np.array(rows(data, ENTITIES["cylinders"], "LineStrips2D:strips")[1][0])
    np.testing.assert_allclose(np.hypot(*(ring - [0.9, -0.7]).T), 0.048, rtol=1e-5)
    assert rows(data, ENTITIES["cylinders"], "LineStrips2D:strips")[0] == []


def test_walls_are_segments_of_the_line_over_their_extent(rrd):
    data = read(rrd)
    for k in range(N_STEPS):
        (seg,) = rows(data, ENTITIES["walls"], "LineStrips2D:strips")[k]
        np.testing.assert_allclose(seg, [[2.0, -0.5], [2.0, 0.4 + 0.1 * k]], atol=1e-6)
    assert rows(data, ENTITIES["walls"], "LineStrips2D:labels")[0] == ["plane 0"]


def test_robot_path_pose_and_covariance(rrd):
    data = read(rrd)
    # one segment a step, from the previous pose: the blueprint's time range joins them
    paths = rows(data, ENTITIES["path"], "LineStrips2D:strips")
    assert [len(p) for p in paths] == [1, 1, 1]
    np.testing.assert_allclose([p[0] for p in paths],
                               [[[0.1 * max(k - 1, 0), 0.05 * max(k - 1, 0)], [0.1 * k, 0.05 * k]] for k in range(3)],
                               atol=1e-6)
    np.testing.assert_allclose(rows(data, ENTITIES["pose"], "Arrows2D:origins")[1], [[0.1, 0.05]], atol=1e-6)
    np.testing.assert_allclose(rows(data, ENTITIES["true_pose"], "Arrows2D:origins")[1], [[0.11, 0.06]], atol=1e-6)
    (ring,) = rows(data, ENTITIES["pose_covariance"], "LineStrips2D:strips")[1]
    d = np.array(ring) - [0.1, 0.05]
    np.testing.assert_allclose(np.einsum("ni,ij,nj->n", d, np.linalg.inv(np.diag([2e-4, 8e-4])), d),
                               k_sigma(0.95) ** 2, rtol=1e-4)


def test_detections_are_points_with_rays_from_the_table_axis(rrd):
    data = read(rrd)
    for k in range(N_STEPS):
        step = make_step(k)
        pos = np.array(rows(data, ENTITIES["detections"], "Points2D:positions")[k])
        np.testing.assert_allclose(pos, [d.position_m for d in step.detections], atol=1e-6)
        rays = np.array(rows(data, ENTITIES["rays"], "LineStrips2D:strips")[k])
        x, y, th = step.pose
        axis = [x + OFFSET[0] * math.cos(th) - OFFSET[1] * math.sin(th),
                y + OFFSET[0] * math.sin(th) + OFFSET[1] * math.cos(th)]
        np.testing.assert_allclose(rays[:, 0], [axis] * len(pos), atol=1e-6)
        np.testing.assert_allclose(rays[:, 1], pos, atol=1e-6)
    assert rows(data, ENTITIES["detections"], "Points2D:labels")[1] == ["corner", "plane"]


def test_scan_view_has_one_line_per_sensor_and_a_marker_per_detection(rrd):
    data = read(rrd)
    step = make_step(1)
    strips = rows(data, ENTITIES["intensity"], "LineStrips2D:strips")
    assert all(len(s) == 2 and [len(line) for line in s] == [P, P] for s in strips)
    s = np.array(strips[1])
    np.testing.assert_allclose(s[:, :, 0], np.broadcast_to(step.scan.table_angle_rad, (2, P)), atol=1e-6)
    np.testing.assert_allclose(s[:, :, 1], step.scan.intensity_v, atol=1e-6)
    assert rows(data, ENTITIES["intensity"], "LineStrips2D:labels")[1] == ["left", "right"]
    marks = np.array(rows(data, ENTITIES["scan_detections"], "LineStrips2D:strips")[1])
    np.testing.assert_allclose(marks[:, :, 0], [[0.3, 0.3], [-0.1, -0.1]], atol=1e-6)
    assert (marks[:, 0, 1] == 0).all() and (marks[:, 1, 1] > step.scan.intensity_v.max()).all()


def test_time_series_values(rrd):
    data = read(rrd)
    counts = rows(data, ENTITIES["landmark_counts"], "Scalars:scalars")
    assert counts[2] == [1, 1, 1, 1, 1, 5, 4]          # one of each type, five in all, four confirmed
    assert static_value(data, ENTITIES["landmark_counts"], "SeriesLines:names") == list(LANDMARK_SERIES)
    nis = rows(data, ENTITIES["nis"], "Scalars:scalars")
    assert nis[1] == pytest.approx([2.75, 3.0, 5.991464547107979])
    nees = rows(data, ENTITIES["nees"], "Scalars:scalars")
    assert nees == [pytest.approx([0.5, NEES_BOUND_95]), pytest.approx([2.5, NEES_BOUND_95])]


def test_the_blueprint_travels_in_the_file(rrd):
    reader = RrdReader(rrd)
    assert [r.application_id for r in reader.recordings()] == ["irmap-test"]
    assert len(reader.blueprints()) == 1
    assert isinstance(session_blueprint(), rr.blueprint.Blueprint)


def test_open_recording_needs_exactly_one_kind_of_destination(tmp_path):
    with pytest.raises(ValueError, match="choose"):
        open_recording("irmap-test")
    with pytest.raises(ValueError, match="headless excludes save"):
        open_recording("irmap-test", headless=True, save=tmp_path / "x.rrd")
    assert not (tmp_path / "x.rrd").exists()


def test_headless_logs_without_writing_anything(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rec = open_recording("irmap-test", headless=True)
    view = SessionView(rec, OFFSET, flush_every=1)
    view.log_truth(TRUTH)
    for k in range(N_STEPS):
        view.log_step(make_step(k))
    rec.disconnect()
    assert list(tmp_path.iterdir()) == []


KILLED = """
import os, signal, sys
sys.path.insert(0, {tests!r})
import rerun as rr
from test_viewer import OFFSET, make_step
from irmap.viewer import SessionView, open_recording
rec = open_recording("irmap-test", save={path!r})
view = SessionView(rec, OFFSET, flush_every=5)
for k in range(12):
    view.log_step(make_step(k % 3))
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_a_killed_session_leaves_the_flushed_steps_readable(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    path = tmp_path / "killed.rrd"
    code = KILLED.format(tests=str(Path(__file__).parent), path=str(path))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == -9, proc.stderr
    with pytest.warns(Warning, match="no footer"):           # it really was killed before closing
        chunks = RrdReader(path).stream().to_chunks()
    got = sum(ch.num_rows for ch in chunks if ch.entity_path == "/" + ENTITIES["pose"])
    assert got >= 10                                   # flushed after steps 5 and 10


def png_size(path):
    """(width, height) from a PNG's IHDR chunk."""
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def png_pixels(path):
    import matplotlib.image

    return matplotlib.image.imread(path)


def test_map_png_is_written_at_the_requested_size(tmp_path):
    from irmap.figures import map_png

    poses = np.array([make_step(k).pose for k in range(N_STEPS)])
    out = map_png(landmarks(2), tmp_path / "sub" / "map.png", truth=TRUTH, poses=poses, true_poses=poses + 0.01,
                  size_in=(5.0, 4.0), dpi=100)
    assert out == tmp_path / "sub" / "map.png"
    assert out.stat().st_size > 5000
    assert png_size(out) == (500, 400)


def test_map_png_changes_when_a_landmark_moves_and_only_there(tmp_path):
    from irmap.figures import map_png

    base = landmarks(2)
    moved = [LandmarkEstimate(lm.id, lm.type, lm.mean + [0.0, -0.5] if lm.id == 1 else lm.mean, lm.covariance,
                              lm.sightings, lm.confirmed, lm.extent_m) for lm in base]
    # the truth fixes the axes' limits, so the two pictures share their pixel grid
    a = png_pixels(map_png(base, tmp_path / "a.png", truth=TRUTH))
    b = png_pixels(map_png(base, tmp_path / "b.png", truth=TRUTH))
    c = png_pixels(map_png(moved, tmp_path / "c.png", truth=TRUTH))
    assert np.array_equal(a, b)                       # deterministic
    changed = np.any(np.abs(a - c) > 0.05, axis=-1)
    assert 50 < changed.sum() < 0.05 * changed.size   # the corner's marker and ellipse, not the whole map


def test_a_mapper_session_is_drawn_as_the_mapper_left_it(tmp_path):
    """End to end on the mapper's own synthetic stream (as tests/test_mapper.py builds it)."""
    from test_mapper import OFFSET as M_OFFSET, U_COV, observe, trajectory

    from irmap.export import wall_endpoints
    from irmap.mapper import Mapper

    rng = np.random.default_rng(3)
    poses, incs = trajectory(20)
    m = Mapper("slam", pose=poses[0], pose_covariance=np.diag([1e-8] * 3), offset_m=M_OFFSET)
    path = tmp_path / "mapper.rrd"
    rec = open_recording("irmap-test", recording_id="mapper", save=path)
    rr.set_log_time_enabled(False, recording=rec)
    view = SessionView(rec, M_OFFSET)
    angles = np.linspace(-math.pi, math.pi, 90, endpoint=False)
    with_nis = 0
    for k, pose in enumerate(poses):
        if k:
            m.move(incs[k - 1] + rng.multivariate_normal([0, 0, 0], U_COV), U_COV)
        n_before = len(m.nis)
        obs = [o for o, _, _ in observe(pose, rng)]
        ids = m.update(obs)
        with_nis += len(m.nis) > n_before
        dets = [MappedDetection(o.type, o.range_m, o.azimuth_rad, o.covariance, np.full(4, 0.25), i, np.zeros(2))
                for o, i in zip(obs, ids)]
        view.log_step(Step(k, float(k), incs[k - 1] if k else np.zeros(3), m.pose, m.pose_covariance, pose,
                           ScanReading(angles, np.ones((1, 90)), np.zeros((1, 90))), dets,
                           m.estimates(confirmed_only=False), m.nis[n_before:], None))
    rec.disconnect()
    data = read(path)
    final = m.estimates(confirmed_only=False)
    pts = [lm for lm in final if lm.type != "plane"]
    walls = [lm for lm in final if lm.type == "plane"]
    assert len(pts) >= 3 and len(walls) >= 2
    np.testing.assert_allclose(rows(data, ENTITIES["points"], "Points2D:positions")[-1], [lm.mean for lm in pts],
                               atol=1e-5)
    np.testing.assert_allclose(rows(data, ENTITIES["walls"], "LineStrips2D:strips")[-1],
                               [wall_endpoints(lm.mean, lm.extent_m) for lm in walls], atol=1e-5)
    assert rows(data, ENTITIES["landmark_counts"], "Scalars:scalars")[-1][5] == len(final)
    assert rows(data, ENTITIES["intensity"], "LineStrips2D:labels")[-1] == ["centre"]
    assert len(rows(data, ENTITIES["nis"], "Scalars:scalars")) == with_nis > 0


def test_connect_streams_the_session_and_blueprint_to_a_running_receiver(tmp_path):
    """A headless ``rerun`` process (the CLI in the wheel) listening on loopback saves what it gets."""
    import os
    import shutil
    import signal
    import socket
    import subprocess
    import sys
    import time
    import warnings
    from pathlib import Path

    exe = Path(sys.executable).parent / "rerun"
    exe = str(exe) if exe.exists() else shutil.which("rerun")
    if exe is None:
        pytest.skip("no rerun executable")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "received.rrd"
    # its own process group: the ``rerun`` script is a Python wrapper that starts the binary as a
    # child, and terminating only the wrapper would leave the binary running
    receiver = subprocess.Popen([exe, "--bind", "127.0.0.1", "--port", str(port), "--save", str(out)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
                break
            except OSError:
                assert time.monotonic() < deadline, "the receiver did not start"
                time.sleep(0.1)
        rec = open_recording("irmap-test", recording_id="connected", connect=f"rerun+http://127.0.0.1:{port}/proxy")
        view = SessionView(rec, OFFSET)
        for k in range(N_STEPS):
            view.log_step(make_step(k))
        rec.flush()
        rec.disconnect()
        time.sleep(0.5)
    finally:
        os.killpg(receiver.pid, signal.SIGTERM)
        receiver.wait(timeout=30)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")              # the receiver, stopped, writes no footer
        reader = RrdReader(out)
        chunks = reader.stream().to_chunks()
    assert [r.recording_id for r in reader.recordings()] == ["connected"] and len(reader.blueprints()) == 1
    assert sum(ch.num_rows for ch in chunks if ch.entity_path == "/" + ENTITIES["intensity"]) == N_STEPS


def test_a_saved_map_is_static_and_each_change_of_localisation_state_is_one_line(tmp_path):
    """The saved map: its walls as segments, its four point landmarks, static; the states
    tracking, tracking, lost, lost, relocalised, tracking give four lines, lost a warning, and
    the pose arrow's label names the state at every step."""
    path = tmp_path / "loc.rrd"
    rec = open_recording("irmap-test", save=path)
    view = SessionView(rec, OFFSET, flush_every=0)
    saved = landmarks(2)                                  # a wall and four point landmarks
    view.log_saved_map(saved)
    states = ["tracking", "tracking", "lost", "lost", "relocalised", "tracking"]
    for k, state in enumerate(states):
        view.log_step(dataclasses.replace(make_step(k % N_STEPS), index=k, localisation=state))
    rec.flush()
    rec.disconnect()
    data = read(str(path))
    assert len(static_value(data, ENTITIES["saved_points"], "Points2D:positions")) == 4
    assert len(static_value(data, ENTITIES["saved_walls"], "LineStrips2D:strips")) == 1
    assert not any(not static for static, _, _ in data["/" + ENTITIES["saved_points"]])
    text = rows(data, ENTITIES["localisation"], "TextLog:text")
    levels = rows(data, ENTITIES["localisation"], "TextLog:level")
    assert [t[0].split(":")[0] for t in text] == ["stop 0", "stop 2", "stop 4", "stop 5"]
    assert [t[0].split("(")[1].split(")")[0] for t in text] == ["tracking", "lost", "relocalised", "tracking"]
    assert [lv[0] for lv in levels] == ["INFO", "WARN", "INFO", "INFO"]
    labels = rows(data, ENTITIES["pose"], "Arrows2D:labels")
    assert [lb[0] for lb in labels] == [f"robot ({s})" for s in states]
