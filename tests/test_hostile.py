"""Hostile and damaged input (issue 18): crafted session logs, configs, datasets and maps.

Each case goes through the command line in-process (``irmap.cli.main``) and must end with
exit status 2 and one line on stderr naming the file and the problem, or be handled without
loss (a damaged scan is reported, skipped and bridged). The crafted logs must touch nothing
outside the output folder: the files a log names are never opened (an audit hook watches
every ``open``), a sentinel beside them is never rewritten, and the reference cache holds
hash names only.

The logs are cut from one short live session (4 stops) mapped with one surface, so that
the references are built once, in the test session's own cache.
"""

import json
import sys
import time
import zlib

import numpy as np
import pytest

import irmap.cli
from irmap import sessionlog
from irmap.cli import main
from irmap.dataset import ScanSet, save
from irmap.session import load_session, run
from irmap.sessionlog import LogWriter, RecordError, encode_mv, parse_scan, read_records
from irmap_robot.config import default_config_path

ROOM = default_config_path("room.yaml")
SENTINEL = "sentinel: do not touch\n"

# -- watching what is opened ----------------------------------------------------------------------
_opened: list[str] | None = None


def _audit(event, args):
    if event == "open" and _opened is not None and isinstance(args[0], str):
        _opened.append(args[0])


sys.addaudithook(_audit)                 # audit hooks cannot be removed: this one only records


@pytest.fixture
def opened():
    """Every path opened while the test runs."""
    global _opened
    _opened = []
    try:
        yield _opened
    finally:
        _opened = None


@pytest.fixture(autouse=True)
def one_worker(monkeypatch):
    """``irmap export`` replays with one process here (the cores by default)."""
    monkeypatch.setattr(irmap.cli, "_default_workers", lambda: 1)


# -- a short session and crafted copies of it ------------------------------------------------------
@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """The records of a 4-stop session of the room, mapped with white paint only."""
    cfg = load_session(ROOM, ["trajectory.waypoints_cm=[[85, 40]]", "references.variants=[{material: white_paint}]"])
    log = tmp_path_factory.mktemp("live") / "session.jsonl"
    run(cfg, cfg.simulated_rig(), log)
    with open(log, "rb") as f:
        recs = list(read_records(f))
    assert [r["record"] for r in recs].count("scan") == 4
    return recs


def copy(recs):
    return json.loads(json.dumps(recs))


def line(text: str | bytes) -> bytes:
    """A log line with a valid checksum around any text."""
    body = text.encode("utf-8") if isinstance(text, str) else text
    return b"%08x " % zlib.crc32(body) + body + b"\n"


def write(path, recs, extra: dict | None = None):
    """The records as a log at ``path``; ``extra``: raw lines to put after record i."""
    with LogWriter(path) as w:
        for r in recs:
            w.write(r)
    if extra:
        data = path.read_bytes().split(b"\n")[:-1]
        out = b""
        for i, l in enumerate(data):
            out += l + b"\n" + extra.get(i, b"")
        path.write_bytes(out)
    return path


def scan_line_numbers(recs) -> list[int]:
    return [i + 1 for i, r in enumerate(recs) if r["record"] == "scan"]


@pytest.fixture
def site(tmp_path):
    """A folder with a sentinel file in it and one beside it, and an output folder."""
    (tmp_path / "site").mkdir()
    (tmp_path / "site" / "sentinel.yaml").write_text(SENTINEL)
    (tmp_path / "sentinel.yaml").write_text(SENTINEL)
    return tmp_path


def tree(root, skip):
    """Every file under ``root`` but those under ``skip``: (path, size, mtime)."""
    return {(str(p), p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*")
            if p.is_file() and skip not in p.parents}


def cli(argv, capsys) -> tuple[int, list[str]]:
    code = main([str(a) for a in argv])
    return code, capsys.readouterr().err.strip().splitlines()


def replay_argv(log, out):
    return ["replay", log, "--no-rerun", "-q", "--workers", "1", "--out", out]


def one_line(code, err, *words):
    assert code == 2 and len(err) == 1, err
    assert "Traceback" not in err[0]
    for w in words:
        assert w in err[0], err[0]
    return err[0]


# -- 1. a log is data, never a source of paths -------------------------------------------------------
@pytest.mark.parametrize("name", ["{sentinel}", "../../sentinel.yaml", "sensor.yaml", "/etc/passwd"])
def test_materials_from_a_log_is_refused_and_nothing_it_names_is_opened(live, site, capsys, opened, name):
    sentinel = site / "site" / "sentinel.yaml"
    name = name.format(sentinel=sentinel)
    recs = copy(live)
    recs[0]["config"]["world"]["materials_from"] = name
    log = write(site / "site" / "session.jsonl", recs)
    code, err = cli(replay_argv(log, site / "out"), capsys)
    text = one_line(code, err, str(log), "world.materials_from", repr(name), "opens no file a log names")
    assert "sentinel: do not touch" not in text and "root:" not in text
    assert str(log) in opened                                         # the hook sees what is opened
    assert not any(p.endswith("sentinel.yaml") or p == "/etc/passwd" for p in opened)
    assert not (site / "out").exists()


def test_materials_from_given_with_set_is_named_as_the_users(live, site, capsys):
    log = write(site / "session.jsonl", live)
    code, err = cli(replay_argv(log, site / "out") + ["--set", "world.materials_from=/etc/passwd"], capsys)
    one_line(code, err, "--set: world.materials_from", "'/etc/passwd'")


def test_world_from_config_opens_only_the_files_it_is_allowed(tmp_path, opened):
    from irmap_robot.config import ConfigError, Section
    from irmap_robot.world import world_from_config

    section = {"materials_from": str(tmp_path / "sentinel.yaml"),
               "room": {"points_cm": [[0, 0], [100, 0], [100, 100]], "material": "wood"}}
    allowed = {"targets.yaml": default_config_path("targets.yaml")}
    with pytest.raises(ConfigError, match=r"log: world\.materials_from: may only be targets\.yaml here"):
        world_from_config(Section(section, "log", "world"), allowed=allowed)
    assert not any("sentinel" in p for p in opened)
    section["materials_from"] = "targets.yaml"
    assert world_from_config(Section(section, "log", "world"), allowed=allowed).materials


@pytest.mark.parametrize("name", ["{sentinel}", "../sentinel.yaml", "../../../sentinel.yaml", 5, [1, 2], "a\x00b",
                                  None])
def test_config_name_is_only_a_label_and_nothing_outside_the_output_folder_changes(live, site, capsys, cache, name):
    sentinel = site / "sentinel.yaml"
    recs = copy(live)
    recs[0]["config_name"] = str(sentinel) if name == "{sentinel}" else name
    log = write(site / "site" / "session.jsonl", recs)
    before = tree(site, site / "out")
    code, err = cli(replay_argv(log, site / "out"), capsys)
    assert code == 0 and err == []
    assert tree(site, site / "out") == before
    assert sentinel.read_text() == SENTINEL and (site / "site" / "sentinel.yaml").read_text() == SENTINEL
    assert (site / "out" / "map.json").is_file()


def test_a_material_named_like_a_path_stays_a_cache_key(live, site, capsys, cache):
    """A surface called ``../../escaped`` is simulated and cached under a hash, inside the cache."""
    recs = copy(live)
    targets = recs[0]["files"]["targets"]
    recs[0]["files"]["targets"] = targets.replace(
        "  white_paint:", '  "../../escaped": {diffuse: 1.3, specular: 0.05, shininess: 10}\n  white_paint:', 1)
    recs[0]["config"]["references"]["variants"] = [{"material": "../../escaped"}]
    log = write(site / "site" / "session.jsonl", recs)
    before = tree(site, site / "out")
    code, err = cli(replay_argv(log, site / "out"), capsys)
    assert code == 0 and err == []
    assert tree(site, site / "out") == before
    assert not list(cache.parent.rglob("*escaped*")) and not list(site.rglob("*escaped*"))
    names = [p.name for p in (cache / "references").iterdir()]
    assert names and all(len(n.split(".")[0]) == 24 and set(n.split(".")[0]) <= set("0123456789abcdef") for n in names)


def test_a_bad_value_in_the_logged_config_names_the_log(live, tmp_path, capsys):
    recs = copy(live)
    recs[0]["config"]["mapping"]["mode"] = "fast"
    log = write(tmp_path / "session.jsonl", recs)
    text = one_line(*cli(replay_argv(log, tmp_path / "out"), capsys), f"{log}: header: config: mapping.mode", "'fast'")
    assert "/tmp/tmp" not in text


@pytest.mark.parametrize("text,words", [
    ("emitter: {pattern: cos_power}\nemitter: {pattern: gaussian}\n", ["header: files.sensor: emitter",
                                                                       "duplicate key"]),
    ("a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n" + "".join(f"{c}: &{c} [{', '.join(['*' + p] * 10)}]\n"
                                                         for p, c in zip("abcdef", "bcdefg")),
     ["header: files.sensor: e", "more than 100000 values"]),
    ("\x00\x01\x02", ["header: files.sensor", "not text"]),
    (5, ["header: files.sensor: expected the file's text, got int"]),
])
def test_a_damaged_file_text_in_the_header_names_the_log(live, tmp_path, capsys, text, words):
    recs = copy(live)
    recs[0]["files"]["sensor"] = text
    log = write(tmp_path / "session.jsonl", recs)
    one_line(*cli(replay_argv(log, tmp_path / "out"), capsys), str(log), *words)


@pytest.mark.parametrize("key,old,new,words", [
    ("sensor", "half_power_angle_deg: 4.0", "half_power_angle_deg: -4.0", "files.sensor: emitter.half_power_angle_deg"),
    ("targets", "material: wood}", "material: oak}", "files.targets: targets.plane.material: unknown material 'oak'"),
])
def test_a_bad_value_in_a_file_text_of_the_header_names_the_log(live, tmp_path, capsys, key, old, new, words):
    recs = copy(live)
    assert old in recs[0]["files"][key]
    recs[0]["files"][key] = recs[0]["files"][key].replace(old, new, 1)
    log = write(tmp_path / "session.jsonl", recs)
    text = one_line(*cli(replay_argv(log, tmp_path / "out"), capsys), f"{log}: header: {words}")
    assert "/tmp/tmp" not in text


# -- 2. every record checked; a damaged line costs its scan ----------------------------------------------
def test_a_duplicated_scan_line_is_reported_and_fused_once(live, tmp_path, capsys):
    recs = copy(live)
    k = next(i for i, r in enumerate(recs) if r["record"] == "scan" and r["index"] == 2)
    recs.insert(k + 1, recs[k])
    log = write(tmp_path / "session.jsonl", recs)
    code, err = cli(replay_argv(log, tmp_path / "out"), capsys)
    offset = sum(len(l) + 1 for l in log.read_bytes().split(b"\n")[:k + 1])
    assert code == 0 and err == [f"irmap: replay: skipped line {k + 2} (byte {offset}): scan 2 repeats scan 2: "
                                 "a scan index must increase"]


def test_an_out_of_order_scan_is_reported_and_skipped(live, tmp_path, capsys):
    recs = copy(live)
    scans = [i for i, r in enumerate(recs) if r["record"] == "scan"]
    recs[scans[3]], recs[scans[1]] = recs[scans[1]], recs[scans[3]]          # 0, 3, 2, 1
    log = write(tmp_path / "session.jsonl", recs)
    code, err = cli(replay_argv(log, tmp_path / "out"), capsys)
    assert code == 0 and len(err) == 2
    assert f"skipped line {scans[2] + 1} " in err[0] and "scan 2 comes after scan 3" in err[0]
    assert f"skipped line {scans[3] + 1} " in err[1] and "scan 1 comes after scan 3" in err[1]


def test_the_replayed_steps_of_a_duplicated_log_are_the_intact_ones(live, tmp_path):
    from irmap.session import replay

    intact = write(tmp_path / "intact.jsonl", live)
    recs = copy(live)
    recs += [r for r in live if r["record"] == "scan"]                  # every scan once more at the end
    doubled = write(tmp_path / "doubled.jsonl", recs)
    _, a, _, none = replay(intact)
    _, b, _, skipped = replay(doubled)
    assert none == [] and len(skipped) == 4 and len(a) == len(b) == 4
    assert np.array_equal(a[-1].pose, b[-1].pose)
    assert [lm.sightings for lm in a[-1].landmarks] == [lm.sightings for lm in b[-1].landmarks]


def test_export_reports_the_lines_it_skipped_as_replay_does(live, tmp_path, capsys):
    log = write(tmp_path / "session.jsonl", live)
    data = bytearray(log.read_bytes())
    lines = data.split(b"\n")
    k = scan_line_numbers(live)[2] - 1
    offset = sum(len(l) + 1 for l in lines[:k])
    data[offset + 100] ^= 0x01
    log.write_bytes(bytes(data))
    code, err = cli(["export", log, "--format", "geojson", "-o", tmp_path / "map.geojson"], capsys)
    assert code == 0 and err == [f"irmap: export: skipped line {k + 1} (byte {offset}): checksum mismatch"]
    code, err = cli(replay_argv(log, tmp_path / "out"), capsys)
    assert code == 0 and err == [f"irmap: replay: skipped line {k + 1} (byte {offset}): checksum mismatch"]


def deep(n: int) -> str:
    return '{"record":"scan","index":9,"x":' + "[" * n + "]" * n + "}"


def test_a_record_nested_100000_deep_is_skipped(live, tmp_path, capsys):
    log = write(tmp_path / "session.jsonl", live, extra={2: line(deep(100_000))})
    code, err = cli(replay_argv(log, tmp_path / "out"), capsys)
    assert code == 0 and len(err) == 1 and "skipped line 4 " in err[0] and "nested deeper than 32 levels" in err[0]


def test_a_header_nested_100000_deep_is_not_a_log(tmp_path, capsys):
    log = tmp_path / "session.jsonl"
    log.write_bytes(line(deep(100_000).replace('"scan"', '"header"')))
    one_line(*cli(replay_argv(log, tmp_path / "out"), capsys), str(log), "not an irmap session log",
             "line 1 (byte 0): nested deeper than 32 levels")


@pytest.mark.parametrize("field,value,words", [
    ("start_mdeg", 1e23, "start_mdeg: expected an integer in -360000..360000, got 1e+23"),
    ("start_mdeg", 10 ** 30, "start_mdeg: expected an integer"),
    ("step_mdeg", 0, "step_mdeg: expected an integer in 1..360000"),
    ("count", 10 ** 12, "count: expected an integer in 1..360000"),
    ("count", "1200", "count: expected an integer"),
    ("index", -1, "index: expected an integer in 0..1000000000"),
    ("index", True, "index: expected an integer"),
    ("n_sensors", 1, "n_sensors: 1 sensor(s), the session has 2"),
    ("odometry", [1e300, 0, 0], "odometry: expected [x_m, y_m, angle_rad] within 1000 m"),
    ("odometry", ["0.1", 0, 0], "odometry: expected [x_m, y_m, angle_rad]"),
    ("odometry_pose", [0, 0, 1e9], "odometry_pose: expected"),
    ("true_pose", [0, 0], "true_pose: expected"),
    ("time_s", -5, "time_s: expected seconds"),
    ("mean_mv", "A" * 10 ** 6, "mean_mv: expected base64 of 2400 readings"),
    ("mean_mv", "!!!!", "mean_mv:"),
    ("std_mv", None, "std_mv: expected base64"),
    ("mean_mv", encode_mv(np.zeros((2, 1199))), "mean_mv: expected 2400 readings, found 2398"),
])
def test_a_scan_record_out_of_range_is_skipped_naming_its_field(live, tmp_path, capsys, field, value, words):
    recs = copy(live)
    k = next(i for i, r in enumerate(recs) if r["record"] == "scan" and r["index"] == 1)
    recs[k][field] = value
    log = write(tmp_path / "session.jsonl", recs)
    t0 = time.perf_counter()
    code, err = cli(replay_argv(log, tmp_path / "out"), capsys)
    assert time.perf_counter() - t0 < 30
    assert code == 0 and len(err) == 1, err
    assert err[0].startswith(f"irmap: replay: skipped line {k + 1} (byte ") and f"scan record: {words}" in err[0]


@pytest.mark.parametrize("text,reason", [
    ('{"record":"scan","index":1,"index":2}', "duplicate key 'index'"),
    ('{"record":"scan","x":NaN}', "NaN: not a number a log holds"),
    ('{"record":"scan","x":-Infinity}', "-Infinity: not a number a log holds"),
    ('{"record":"scan","x":1e400}', "a number out of range (1e400)"),
    ('{"record":"scan","x":"\\ud800"}', "a string that is not Unicode text (a lone surrogate)"),
    ('{"record":"scan","x":' + "1" * 5000 + "}", "not JSON"),
    (b'{"record":"scan","x":"\xff"}', "not UTF-8 text"),
])
def test_lines_no_irmap_writes_are_skipped_with_their_reason(text, reason):
    import io

    skipped = []
    data = line('{"record":"a"}') + line(text) + line('{"record":"b"}')
    assert [r["record"] for r in read_records(io.BytesIO(data), skipped)] == ["a", "b"]
    assert skipped == [sessionlog.Skipped(2, len(line('{"record":"a"}')), reason)]


def test_a_line_beyond_the_size_limit_is_passed_over_unread(monkeypatch):
    import io

    monkeypatch.setattr(sessionlog, "MAX_LINE_BYTES", 1000)
    first = line('{"record":"a"}')
    data = first + line('{"record":"scan","x":"' + "a" * 5000 + '"}') + line('{"record":"b"}') + b"x" * 5000
    skipped = []
    assert [r["record"] for r in read_records(io.BytesIO(data), skipped)] == ["a", "b"]
    assert [(s.line, s.offset, s.reason) for s in skipped] == [
        (2, len(first), "longer than 1,000 bytes"), (4, len(data) - 5000, "longer than 1,000 bytes")]


def test_the_writer_refuses_a_line_no_reader_would_read(monkeypatch):
    import io

    monkeypatch.setattr(sessionlog, "MAX_LINE_BYTES", 1000)
    with pytest.raises(sessionlog.LogError, match="a references record of 5,0[0-9]{2} bytes is longer than the 1,000"):
        LogWriter(io.BytesIO()).write({"record": "references", "npz_b64": "A" * 5000})


def test_parse_scan_gives_the_readings_and_refuses_a_short_record():
    mean = np.full((2, 4), 0.5)
    rec = {"record": "scan", "index": 3, "time_s": 1.5, "odometry": [0.1, 0.0, 0.0], "odometry_pose": None,
           "true_pose": [1.0, 2.0, 0.5], "start_mdeg": 0, "step_mdeg": 90000, "count": 4, "n_sensors": 2,
           "mean_mv": encode_mv(mean), "std_mv": encode_mv(mean / 10)}
    s = parse_scan(rec, 2)
    assert s.index == 3 and s.odometry_pose is None and np.array_equal(s.mean_v, mean)
    with pytest.raises(RecordError, match="index: expected an integer"):
        parse_scan({k: v for k, v in rec.items() if k != "index"}, 2)


# -- 3. configs: one line naming the file and the key, exit 2, quickly ---------------------------------
def room_text() -> str:
    return ROOM.read_text(encoding="utf-8")


def run_argv(config, out, *more):
    return ["run", "--config", config, "--no-rerun", "-q", "--out", out, *more]


@pytest.mark.parametrize("make,words", [
    (lambda: bytes(range(256)) * 4, ["not UTF-8 text (byte 128)"]),
    (lambda: room_text().encode() + b"\nseed: 3\n", ["seed: a duplicate key (line", "first at line"]),
    (lambda: room_text().replace("mapping:\n", "mapping:\n  mode: known\n", 1).encode(),
     ["mapping.mode: a duplicate key"]),
    (lambda: (room_text() + "bomb:\n" + "".join(
        f"  {c}: &{c} [{', '.join(['*' + p] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi"))).replace(
        "bomb:\n", "bomb:\n  a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n").encode(),
     ["bomb.f: holds more than 100000 values once its aliases are expanded"]),
    (lambda: room_text().replace("forward_percent: 1.0 ", "forward_percent: 1.0e+300 ").encode(),
     ["odometry.forward_percent: expected a value <= 100"]),
    (lambda: room_text().replace("seed: 0", "seed: 2024-01-01", 1).encode(), ["seed: a !!timestamp value"]),
    (lambda: b"seed: [" * 5000, ["nested deeper than 32 levels"]),
    (lambda: room_text().replace("position_cm: [40, 40]", "position_cm: [1.0e+300, 40]").encode(),
     ["robot.start.position_cm: expected [x, y] in cm within 1e+08"]),
])
def test_a_hostile_config_is_one_line_naming_the_file_and_key(tmp_path, capsys, make, words):
    config = tmp_path / "room.yaml"
    config.write_bytes(make())
    t0 = time.perf_counter()
    one_line(*cli(run_argv(config, tmp_path / "out"), capsys), str(config), *words)
    assert time.perf_counter() - t0 < 10
    assert not (tmp_path / "out").exists()


def test_a_binary_targets_file_is_one_line_naming_it(tmp_path, capsys):
    bad = tmp_path / "targets.yaml"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)))
    one_line(*cli(["ranges", "--targets", bad], capsys), str(bad), "not UTF-8 text")


@pytest.mark.parametrize("item", ["=5", ".=5", "mapping..mode=known", "mode.=1", "noequals"])
def test_a_set_without_a_key_names_set(tmp_path, capsys, item):
    one_line(*cli(run_argv(ROOM, tmp_path / "out", "--set", item), capsys), f"--set {item!r}", "KEY=VALUE")


def test_a_set_value_is_read_as_strictly_as_a_file(tmp_path, capsys):
    one_line(*cli(run_argv(ROOM, tmp_path / "out", "--set", "seed={a: 1, a: 2}"), capsys),
             "--set seed: a: a duplicate key")
    levels = ["&a [" + ", ".join(["1"] * 10) + "]"] + [f"&{c} [{', '.join(['*' + p] * 10)}]"
                                                      for p, c in zip("abcde", "bcdef")]
    one_line(*cli(run_argv(ROOM, tmp_path / "out", "--set", f"robot.colour=[{', '.join(levels)}]"), capsys),
             "--set robot.colour: ", "holds more than 100000 values")


# -- 4. datasets: real floats in volts, every field named ---------------------------------------------
def dataset(tmp_path, name, change=None, header=None):
    rng = np.random.default_rng(0)
    ds = ScanSet(np.linspace(-1.0, 1.0, 50), rng.uniform(0, 3, (2, 2, 50)), np.array(["plane", ""]),
                 np.array([0.2, np.nan]), np.array([0.1, np.nan]), sensor_names=("left", "right"), separation_m=0.11,
                 intensity_std_v=rng.uniform(0, 0.1, (2, 2, 50)))
    path = save(ds, tmp_path / f"{name}.npz")
    with np.load(path) as z:
        arrays = dict(z)
    for k, f in (change or {}).items():
        arrays[k] = f(arrays[k])
    np.savez(path, **arrays)
    if header:
        side = path.with_suffix(".json")
        side.write_text(json.dumps({**json.loads(side.read_text()), **header}))
    return path


@pytest.mark.parametrize("change,header,words", [
    ({"intensity_v": lambda x: x.astype(complex)}, None, ["intensity_v must hold real numbers, got complex"]),
    ({"intensity_v": lambda x: np.round(x * 1000).astype(np.int16)}, None,
     ["intensity_v must hold floats in volts, got integers (dtype int16"]),
    ({"intensity_v": lambda x: x.astype(str)}, None, ["intensity_v must hold floats in volts, got dtype <U"]),
    ({"intensity_std_v": lambda x: x.astype(str)}, None, ["intensity_std_v must hold floats in volts"]),
    ({"scan_angle_rad": lambda x: np.arange(x.size)}, None, ["scan_angle_rad must hold floats in radians"]),
    ({"truth_range_m": lambda x: x.astype(str)}, None, ["truth_range_m must hold numbers, got dtype <U"]),
    ({"truth_type": lambda x: np.zeros(x.shape)}, None, ["truth_type must hold text labels"]),
    (None, {"separation_m": "0.11"}, ["separation_m must be a distance in metres", "'0.11'"]),
    (None, {"separation_m": 1e300}, ["separation_m must be a distance in metres"]),
])
def test_a_dataset_of_the_wrong_kind_names_its_field(tmp_path, capsys, change, header, words):
    bad = dataset(tmp_path, "bad", change, header)
    good = dataset(tmp_path, "good")
    one_line(*cli(["classify", bad, "--refs", good, "--method", "matched"], capsys), str(bad.with_suffix("")), *words)


# -- 5. exports: names kept as given, absurd coordinates refused -----------------------------------------
def feature_map(tmp_path, x=1.0, text=None):
    doc = {"format": "irmap-feature-map", "version": 1, "landmarks": [
        {"id": 1, "type": "corner", "covariance": [[1e-4, 0], [0, 1e-4]], "sightings": 3, "position_m": [x, 2.0]},
        {"id": 2, "type": "plane", "covariance": [[1e-4, 0], [0, 1e-4]], "sightings": 3,
         "line": {"rho_m": 1.0, "phi_rad": 0.5}, "endpoints_m": [[0.5, 1.0], [1.2, 0.3]]}]}
    path = tmp_path / "map.json"
    path.write_text(text(json.dumps(doc)) if text else json.dumps(doc))
    return path


@pytest.mark.parametrize("given,written", [
    ("site.v2.yaml", ["site.v2.yaml", "site.v2.pgm"]),
    ("site.v2.yml", ["site.v2.yml", "site.v2.pgm"]),
    ("site.v2", ["site.v2.yaml", "site.v2.pgm"]),
    ("map", ["map.yaml", "map.pgm"]),
])
def test_a_nav2_export_keeps_the_name_given(tmp_path, capsys, given, written):
    out = tmp_path / "out"
    code, err = cli(["export", feature_map(tmp_path), "--format", "nav2", "-o", out / given], capsys)
    assert code == 0 and err == []
    assert sorted(p.name for p in out.iterdir()) == sorted(written)
    assert f"image: {written[1]}" in (out / written[0]).read_text()


@pytest.mark.parametrize("given", ["site.v2.geojson", "site.v2.json"])
def test_a_json_export_keeps_the_name_given(tmp_path, capsys, given):
    out = tmp_path / "out"
    fmt = "geojson" if given.endswith("geojson") else "json"
    assert cli(["export", feature_map(tmp_path), "--format", fmt, "-o", out / given], capsys) == (0, [])
    assert [p.name for p in out.iterdir()] == [given]


@pytest.mark.parametrize("fmt", ["nav2", "geojson", "json", "png"])
@pytest.mark.parametrize("x,words", [("1e308", "1e+308 m from the origin"), ("-3e7", "3e+07 m from the origin"),
                                     ("1e400", "its position is not finite"), ("NaN", "its position is not finite")])
def test_an_absurd_landmark_is_refused_in_one_line(tmp_path, capsys, fmt, x, words):
    src = feature_map(tmp_path, text=lambda t: t.replace('"position_m": [1.0,', f'"position_m": [{x},'))
    out = tmp_path / "out" / f"map.{fmt}"
    one_line(*cli(["export", src, "--format", fmt, "-o", out], capsys), str(src), "landmarks[0] (id 1, corner)", words)
    assert not out.parent.exists() or not list(out.parent.iterdir())


def test_a_scan_on_other_table_angles_is_one_line(live, tmp_path, capsys):
    recs = copy(live)
    next(r for r in recs if r["record"] == "scan" and r["index"] == 2)["start_mdeg"] = 0
    log = write(tmp_path / "session.jsonl", recs)
    one_line(*cli(replay_argv(log, tmp_path / "out"), capsys), str(log), "scan 2 has other table angles")


def test_a_map_file_nested_100000_deep_is_one_line(tmp_path, capsys):
    src = tmp_path / "map.json"
    src.write_text("[" * 100_000 + "]" * 100_000)
    one_line(*cli(["export", src, "--format", "json", "-o", tmp_path / "out.json"], capsys), str(src), "not JSON")
