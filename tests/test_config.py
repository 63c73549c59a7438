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
