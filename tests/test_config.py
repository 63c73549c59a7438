"""Configuration: strict keys, units converted once, one-line errors that name the key."""

import math

import pytest

from irmap.protocol import load_protocol_config
from irmap_robot.config import ConfigError, default_config_path
from irmap_robot.sensor import load_sensor_config
from irmap_robot.world import load_targets


def test_shipped_configs_load_with_units_converted():
    s = load_sensor_config()
    assert s.emitter.half_power_angle_rad == pytest.approx(math.radians(4.0))
    assert s.separation_m == pytest.approx(0.11)
    assert s.electronics.saturation_v == 10.7
    t = load_targets()
    assert t.cylinder_radius_m == pytest.approx(0.048)
    p = load_protocol_config()
    assert p.grid_dual.n == 801 and p.grid_single.n == 1601
    assert p.ref_step_m == pytest.approx(0.025)


def _edit(tmp_path, name, old, new):
    text = default_config_path(name).read_text()
    assert old in text
    path = tmp_path / name
    path.write_text(text.replace(old, new))
    return path


@pytest.mark.parametrize("old,new,message", [
    ("  noise_sigma_v: 0.1", "  noise_sigma_v: 0.1\n  noise_sigma_volts: 0.1",
     "electronics.noise_sigma_volts: unknown key"),
    ("noise_sigma_v: 0.1", "noise_sigma_v: -0.1", "electronics.noise_sigma_v: expected a value >= 0"),
    ("noise_sigma_v: 0.1", "noise_sigma_v: .nan", "electronics.noise_sigma_v: expected a finite number"),
    ("adc_bits: 8", "adc_bits: eight", "electronics.adc_bits: expected an integer"),
    ("pattern: cos_power ", "pattern: laser ", "emitter.pattern: expected one of cos_power, gaussian"),
    ("  jitter_deg: 0.02", "", "turntable.jitter_deg: missing"),
    ("floor_v: 0.0", "floor_v: 20.0", "electronics.floor_v: must be below saturation_v"),
])
def test_bad_sensor_values_name_the_key(tmp_path, old, new, message):
    path = _edit(tmp_path, "sensor.yaml", old, new)
    with pytest.raises(ConfigError) as err:
        load_sensor_config(path)
    text = str(err.value)
    assert message in text and str(path) in text and "\n" not in text


def test_bad_targets_and_protocols_name_the_key(tmp_path):
    path = _edit(tmp_path, "targets.yaml", "radius_cm: 4.8", "radius_cm: -4.8")
    with pytest.raises(ConfigError, match=r"targets\.cylinder\.radius_cm: expected a value > 0"):
        load_targets(path)
    path = _edit(tmp_path, "targets.yaml", "{width_cm: 120.0, material: wood}", "{width_cm: 120.0, material: oak}")
    with pytest.raises(ConfigError, match=r"targets\.plane\.material: unknown material 'oak'"):
        load_targets(path)
    path = _edit(tmp_path, "protocols.yaml", "step_cm: 2.5", "step_cm: 0")
    with pytest.raises(ConfigError, match=r"references\.step_cm: expected a value > 0"):
        load_protocol_config(path)


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_sensor_config(tmp_path / "absent.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("emitter: [1, 2\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: line 2 column 1"):
        load_sensor_config(bad)
    bad.write_text("- just\n- a list\n")
    with pytest.raises(ConfigError, match="top level must be a mapping"):
        load_sensor_config(bad)


# -- hostile documents (issue 18; the command-line cases are in test_hostile.py) ----------------------
@pytest.mark.parametrize("text,message", [
    ("seed: 1\nseed: 2\n", r"f\.yaml: seed: a duplicate key \(line 2; first at line 1\)"),
    ("mapping:\n  mode: slam\n  mode: known\n", r"f\.yaml: mapping\.mode: a duplicate key \(line 3"),
    ("walls:\n  - {material: wood, material: oak}\n", r"walls\[0\]\.material: a duplicate key"),
    ("a: &a [*a]\n", r"a\[0\]: an alias that refers to itself"),
    ("when: 2024-01-01\n", r"when: a !!timestamp value"),
    ("blob: !!binary aGVsbG8=\n", r"blob: a !!binary value"),
    ("cmd: !!python/object/apply:os.system [ls]\n", r"cmd: a !!python/object/apply:os.system value"),
    ("a: " + "[" * 40 + "]" * 40 + "\n", r"a(\[0\])+: nested deeper than 32 levels"),
    ("a: " + "[" * 5000 + "]" * 5000 + "\n", r"f\.yaml: nested deeper than 32 levels"),
    ("a: x\x00\n", r"f\.yaml: character 5: #x0000 is not text"),
])
def test_a_hostile_document_is_one_line_naming_the_key(text, message):
    from irmap_robot.config import parse_yaml

    with pytest.raises(ConfigError, match=message) as exc:
        parse_yaml(text, "f.yaml")
    assert "\n" not in str(exc.value)


def test_merge_keys_and_shared_aliases_are_still_read():
    from irmap_robot.config import parse_yaml

    doc = parse_yaml("base: &b {diffuse: 1.0, specular: 0.1}\nwood: {<<: *b, specular: 0.8}\nalso: *b\n", "f.yaml")
    assert doc["wood"] == {"diffuse": 1.0, "specular": 0.8} and doc["also"] == doc["base"]


def test_an_alias_bomb_is_refused_before_it_is_built():
    import time

    from irmap_robot.config import MAX_VALUES, parse_yaml

    levels = ["a: &a [" + ", ".join(["lol"] * 9) + "]"]
    levels += [f"{c}: &{c} [{', '.join(['*' + p] * 9)}]" for p, c in zip("abcdefgh", "bcdefghi")]   # 9^9 values
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=f"f.yaml: f: holds more than {MAX_VALUES} values once its aliases"):
        parse_yaml("\n".join(levels), "f.yaml")
    assert time.perf_counter() - t0 < 2


def test_a_file_that_is_not_utf8_or_too_large_is_refused_by_name(tmp_path, monkeypatch):
    import irmap_robot.config as rc

    bad = tmp_path / "sensor.yaml"
    bad.write_bytes(b"emitter: \xff\xfe\n")
    with pytest.raises(ConfigError, match=r"sensor\.yaml: not UTF-8 text \(byte 9\)"):
        load_sensor_config(bad)
    monkeypatch.setattr(rc, "MAX_CONFIG_BYTES", 100)
    bad.write_text("# " + "x" * 200 + "\n")
    with pytest.raises(ConfigError, match=r"sensor\.yaml: larger than"):
        load_sensor_config(bad)


@pytest.mark.parametrize("point", ["[1.0e+300, 0]", "[0, -2.0e+8]"])
def test_coordinates_beyond_1000_km_are_refused(point):
    from irmap_robot.config import Section, parse_yaml

    with pytest.raises(ConfigError, match=r"f\.yaml: start\.position_cm: expected \[x, y\] in cm within 1e\+08"):
        Section(parse_yaml(f"start: {{position_cm: {point}}}", "f.yaml"), "f.yaml").section("start").points_one(
            "position_cm")


@pytest.mark.parametrize("item,message", [
    ("=5", r"--set '=5': expected KEY=VALUE"),
    ("a..b=1", r"--set 'a\.\.b=1': expected KEY=VALUE"),
    ("mode", r"--set 'mode': expected KEY=VALUE"),
    ("seed={a: 1, a: 2}", r"--set seed: a: a duplicate key"),
    ("mapping.mode.x=1", r"--set mapping\.mode\.x: mode is not a section in cfg"),
])
def test_bad_overrides_name_set(item, message):
    from irmap.config import apply_overrides

    with pytest.raises(ConfigError, match=message):
        apply_overrides({"mapping": {"mode": "slam"}}, [item], "cfg")


def test_overrides_trim_their_key_and_leave_the_mapping_alone():
    from irmap.config import apply_overrides

    raw = {"mapping": {"mode": "slam"}}
    assert apply_overrides(raw, [" mapping . mode =known"], "cfg") == {"mapping": {"mode": "known"}}
    assert raw == {"mapping": {"mode": "slam"}}


def test_an_integer_too_large_for_a_float_is_one_line_naming_the_key(tmp_path, capsys):
    from irmap.cli import main

    code = main(["run", "--config", "configs/room.yaml", "--set", "mapping.gate_probability=" + "9" * 400,
                 "--no-rerun", "-q", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "mapping.gate_probability" in err and "too large" in err


def test_saved_maps_are_read_and_bad_ones_named_in_one_line(tmp_path):
    """mapping.map (localize) and mapping.prior_map (slam) read a map.json; a missing key, a
    key of the other mode, a missing, corrupt or empty map each give one line naming it."""
    import json

    from irmap.config import load_session

    room = default_config_path("room.yaml")
    good = tmp_path / "map.json"
    lm = {"id": 4, "type": "corner", "position_m": [1.0, 2.0], "covariance": [[1e-4, 0], [0, 1e-4]], "sightings": 5}
    good.write_text(json.dumps({"format": "irmap-feature-map", "version": 1, "frame": "map", "landmarks": [lm]}))
    cfg = load_session(room, ["mapping.mode=localize", f"mapping.map={good}"])
    assert [(m.id, m.type, m.mean.tolist()) for m in cfg.saved_map] == [(4, "corner", [1.0, 2.0])]
    assert "map" in cfg.files
    cfg = load_session(room, [f"mapping.prior_map={good}"])
    assert len(cfg.saved_map) == 1 and cfg.mode == "slam"
    empty = tmp_path / "empty.json"
    empty.write_text(json.dumps({"format": "irmap-feature-map", "version": 1, "frame": "map", "landmarks": []}))
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    cases = [(["mapping.mode=localize"], "mapping.map: missing"),
             (["mapping.mode=localize", f"mapping.prior_map={good}"], "mapping.prior_map: is for mapping.mode slam"),
             ([f"mapping.map={good}"], "mapping.map: is for mapping.mode localize"),
             (["mapping.mode=localize", f"mapping.map={tmp_path / 'none.json'}"], "none.json: cannot read"),
             (["mapping.mode=localize", f"mapping.map={bad}"], "bad.json: not JSON"),
             ([f"mapping.prior_map={empty}"], "the map is empty")]
    for overrides, message in cases:
        with pytest.raises(ConfigError) as exc:
            load_session(room, overrides)
        assert message in str(exc.value) and "\n" not in str(exc.value), (overrides, str(exc.value))


@pytest.mark.parametrize("item,message", [
    ("detector.narrow_faces=sideways", r"detector\.narrow_faces: expected one of cut-short, fitted, got 'sideways'"),
    ("detector.floor_sigmas=-1", r"detector\.floor_sigmas: expected a value > 0"),
])
def test_bad_detector_settings_name_the_key(item, message):
    from irmap.session import load_session

    with pytest.raises(ConfigError, match=message):
        load_session(default_config_path("room.yaml"), [item])
    assert load_session(default_config_path("room.yaml"), ["detector.narrow_faces=cut-short"]).detector.narrow_faces == "cut-short"
