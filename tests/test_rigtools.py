"""irmap emulate and irmap calibrate, through the CLI's main()."""

import dataclasses
import importlib.util
import io
import math
import os
import threading
import time

import numpy as np
import pytest

from irmap.cli import main
from irmap.dataset import load
from irmap.detector import Variant
from irmap.protocol import Grid
from irmap.rigtools import StopRule, ToolError, target_rig
from irmap_robot.driver import SerialRig
from irmap_robot.emulator import Emulator
from irmap_robot.world import TARGET_TYPES

try:                                     # the room's reference builder, moving out of the detector
    from irmap.surfaces import variant_references
except ImportError:                      # pragma: no cover
    from irmap.detector import variant_references

SMALL = ["--half-width-deg", "30", "--step-deg", "0.3"]      # 201 positions: a fast scan


def test_calibrate_with_the_fixture_writes_references_that_classify_reads(tmp_path, capsys, sensor, targets):
    out = tmp_path / "refs"
    assert main(["calibrate", "--fixture", "--rig", "dual", "--max-cm", "20",
                 "--out", str(out), "--seed", "3", "-q"]) == 0
    ds = load(tmp_path / "refs.npz")
    assert list(ds.truth_type) == ["plane"] * 3 + ["corner"] * 3 + ["edge"] * 3 + ["cylinder"] * 3
    assert np.allclose(ds.truth_range_m, [0.15, 0.175, 0.2] * 4)
    assert ds.intensity_v.shape == (12, 2, 801) and np.all(np.isfinite(ds.intensity_v))
    assert ds.separation_m == sensor.separation_m and ds.meta["protocol"] == "references-dual"
    assert ds.meta["source"] == "irmap calibrate" and ds.meta["fixture"] is True
    assert np.isclose(np.degrees(ds.scan_angle_rad[[0, -1]]), [-60.0, 60.0]).all()
    # the plane at 20 cm reads as the simulated rig's plane at 20 cm (same physics, other noise)
    sim = target_rig("plane", 0.2, 2, sensor, targets, 0).scan(-60000, 150, 801)
    assert np.abs(ds.intensity_v[2] - sim.intensity_v).max() < 0.1
    capsys.readouterr()
    assert main(["classify", str(tmp_path / "refs.npz"), "--refs", str(tmp_path / "refs.npz"), "--method", "best",
                 "--json"]) == 0
    got = [d["type"] for d in __import__("json").loads(capsys.readouterr().out)]
    assert got == list(ds.truth_type)


def test_calibrate_prompts_for_each_placement_and_skips_on_s(tmp_path, capsys, monkeypatch, sensor, targets):
    with Emulator(target_rig("edge", 0.2, 1, sensor, targets, 1)) as emu:
        monkeypatch.setattr("sys.stdin", io.StringIO("\ns\n\n"))
        assert main(["calibrate", "--port", emu.port, "--types", "edge", "--max-cm", "20", "--out",
                     str(tmp_path / "mine"), "-q"]) == 0
    out = capsys.readouterr().out
    assert out.count("place the edge at") == 3 and "place the edge at 17.5 cm" in out
    ds = load(tmp_path / "mine.npz")
    assert list(ds.truth_range_m) == [0.15, 0.2] and ds.n_sensors == 1 and ds.meta["port"] == emu.port


def test_rig_errors_are_one_line_with_exit_status_2(tmp_path, capsys):
    assert main(["calibrate", "--port", str(tmp_path / "ttyNONE"), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()                 # a real rig's cylinder: only the user knows it
    assert err.count("\n") == 0 and "--cylinder-radius-cm: give the radius" in err
    assert main(["calibrate", "--port", str(tmp_path / "ttyNONE"), "--cylinder-radius-cm", "4.8",
                 "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "cannot open the serial port" in err and "ttyNONE" in err
    assert main(["calibrate", "--fixture", "--types", "sphere", "--out", str(tmp_path / "x")]) == 2
    assert "unknown target type 'sphere'" in capsys.readouterr().err
    if importlib.util.find_spec("irmap.session") is None:
        assert main(["emulate", "--config", str(tmp_path / "s.yaml")]) == 2
        assert "irmap.session" in capsys.readouterr().err


def test_emulate_serves_a_port_that_a_rig_drives(tmp_path, capsys, sensor, targets):
    link = tmp_path / "tty"
    t = threading.Thread(target=main, args=(["emulate", "--target", "cylinder", "--range-cm", "30", "--rig", "single",
                                             "--seed", "4", "--link", str(link), "--duration", "1.5"],))
    t.start()
    for _ in range(100):
        if os.path.exists(link):
            break
        time.sleep(0.01)
    with SerialRig(str(link)) as rig:
        got = rig.scan(-30000, 500, 121)
    t.join()
    want = target_rig("cylinder", 0.3, 1, sensor, targets, 4).scan(-30000, 500, 121)
    assert np.array_equal(got.intensity_v, want.intensity_v)
    out = capsys.readouterr().out
    assert f"is on {link}" in out and "stopped; " in out and not link.exists()


def _noise_apart(a, b) -> bool:
    """Two scans of the same target: apart by noise (0.01 V a mean) and table jitter (0.02 deg,
    up to a quarter of a volt on the steepest flanks of a close edge)."""
    d = np.abs(np.asarray(a) - np.asarray(b))
    return float(np.sqrt(np.mean(d ** 2))) < 0.03 and float(d.max()) < 0.4


def _made_of(targets, material: str, radius_m: float | None = None):
    m = targets.materials[material]
    return dataclasses.replace(targets, material={k: m for k in TARGET_TYPES},
                               cylinder_radius_m=targets.cylinder_radius_m if radius_m is None else radius_m)


def test_surface_makes_every_target_of_that_material(tmp_path, capsys, sensor, targets):
    for name in ("white", "wood"):
        surface = ["--surface", "white_paint"] if name == "white" else []
        assert main(["calibrate", "--fixture", "--types", "plane", "--max-cm", "20", *SMALL, *surface,
                     "--out", str(tmp_path / name), "-q"]) == 0
    white, wood = load(tmp_path / "white.npz"), load(tmp_path / "wood.npz")
    assert white.meta["surface"] == "white_paint" and wood.meta["surface"] == "wood"   # wood: every type's, shipped
    assert white.meta["cylinder_radius_m"] == wood.meta["cylinder_radius_m"] == targets.cylinder_radius_m
    # the grid options: -30..30 deg in 0.3 deg steps, recorded
    assert white.scan_angle_rad.size == 201
    assert np.allclose(np.degrees(white.scan_angle_rad[[0, 1, -1]]), [-30, -29.7, 30])
    assert white.meta["grid"] == {"from": "options", "start_mdeg": -30000, "step_mdeg": 300, "count": 201,
                                  "half_width_deg": 30.0, "step_deg": 0.3}
    assert wood.truth_orientation_rad.tolist() == [0.0] * 3 and white.meta["edge_yaw_deg"] == []
    # each reads as the simulated plane of its material at 20 cm, and the two differ
    for ds, material in ((white, "white_paint"), (wood, "wood")):
        sim = target_rig("plane", 0.2, 1, sensor, _made_of(targets, material), 0).scan(-30000, 300, 201)
        assert _noise_apart(ds.intensity_v[2], sim.intensity_v)
    assert np.abs(white.intensity_v[2] - wood.intensity_v[2]).max() > 1.0


def test_cylinder_radius_sizes_the_simulated_cylinder(tmp_path, sensor, targets):
    assert main(["calibrate", "--fixture", "--types", "cylinder", "--max-cm", "15", *SMALL,
                 "--cylinder-radius-cm", "10", "--out", str(tmp_path / "big"), "-q"]) == 0
    ds = load(tmp_path / "big.npz")
    assert ds.meta["cylinder_radius_m"] == 0.1 and "surface" in ds.meta
    big = target_rig("cylinder", 0.15, 1, sensor, _made_of(targets, "wood", 0.1), 0).scan(-30000, 300, 201)
    shipped = target_rig("cylinder", 0.15, 1, sensor, targets, 0).scan(-30000, 300, 201)
    assert _noise_apart(ds.intensity_v[0], big.intensity_v)
    assert np.abs(ds.intensity_v[0] - shipped.intensity_v).max() > 0.5


def test_turned_edges_are_stored_with_their_yaw_as_the_room_simulates_them(tmp_path, capsys, sensor, targets, lab):
    assert main(["calibrate", "--fixture", "--rig", "dual", "--types", "edge", "--max-cm", "20", "--surface",
                 "white_paint", "--edge-yaw-deg", "-20,30", "--half-width-deg", "45", "--step-deg", "0.3",
                 "--seed", "5", "--out", str(tmp_path / "edges"), "-q"]) == 0
    out = capsys.readouterr().out
    assert "  2 edge at 15.0 cm, turned -20 deg" in out and "  9 edge at 20.0 cm, turned +30 deg" in out
    ds = load(tmp_path / "edges.npz")
    yaw = np.degrees(ds.truth_orientation_rad)
    assert np.allclose(yaw, [0] * 3 + [-20] * 3 + [30] * 3) and list(ds.truth_range_m) == [0.15, 0.175, 0.2] * 3
    assert ds.meta["edge_yaw_deg"] == [-20.0, 30.0] and set(ds.truth_type) == {"edge"}
    assert [(r["yaw_deg"], r["scans"], r["stop"]) for r in ds.meta["reach"]] == [
        (0.0, 3, "last range"), (-20.0, 3, "last range"), (30.0, 3, "last range")]
    plain = ds.select(ds.truth_orientation_rad == 0)
    window = Grid(math.radians(-45), math.radians(45), math.radians(0.3))
    for deg in (-20, 30):
        got = ds.select(np.isclose(yaw, deg))
        room = variant_references(sensor, targets, lab.protocol, Variant("white_paint", targets.cylinder_radius_m,
                                  math.radians(deg)), window, 2, 0, base=plain)
        assert _noise_apart(got.intensity_v, room.intensity_v)                  # the same turn
        mirror = variant_references(sensor, targets, lab.protocol, Variant("white_paint", targets.cylinder_radius_m,
                                    math.radians(-deg)), window, 2, 0, base=plain)
        assert np.abs(got.intensity_v - mirror.intensity_v).max() > 1.0         # the other sense differs
        assert np.abs(got.intensity_v - plain.intensity_v).max() > 1.0


def test_a_turned_edge_is_prompted_with_its_yaw(tmp_path, capsys, monkeypatch, sensor, targets):
    with Emulator(target_rig("edge", 0.2, 1, sensor, targets, 1)) as emu:
        monkeypatch.setattr("sys.stdin", io.StringIO("\n\n"))
        assert main(["calibrate", "--port", emu.port, "--types", "edge", "--max-cm", "15", "--edge-yaw-deg", "-20",
                     *SMALL, "--surface", "my_pillar", "--out", str(tmp_path / "mine"), "-q"]) == 0
    out = capsys.readouterr().out
    assert "place the edge at 15.0 cm, straight ahead" in out and "place the edge at 15.0 cm, turned -20 deg" in out
    ds = load(tmp_path / "mine.npz")
    assert np.allclose(np.degrees(ds.truth_orientation_rad), [0, -20]) and ds.meta["surface"] == "my_pillar"


def test_each_type_ends_at_its_first_too_faint_range(tmp_path, capsys, lab):
    assert main(["calibrate", "--fixture", "--rig", "dual", "--types", "edge", *SMALL,
                 "--out", str(tmp_path / "far"), "-q"]) == 0
    ds = load(tmp_path / "far.npz")
    (reach,) = ds.meta["reach"]
    far = reach["farthest_cm"] / 100
    assert abs(far - lab.max_range_m("edge", 2)) <= 0.025                   # within one step of the simulator's
    assert reach["stop"] == "too faint" and reach["faint_cm"] == pytest.approx(reach["farthest_cm"] + 2.5)
    assert reach["peak_v"] < 3 * reach["sigma_v"] and 0.09 < reach["sigma_v"] < 0.11
    assert np.allclose(ds.truth_range_m, np.arange(0.15, far + 1e-9, 0.025))  # the faint one left out
    assert f"edge: too faint at {reach['faint_cm']:.1f} cm" in capsys.readouterr().out
    assert ds.meta["stop_rule"]["sigmas"] == 3 and ds.meta["max_cm"] is None


def test_the_stop_rule_on_synthetic_scans():
    rule = StopRule(0.0, 10.7)
    angles = np.linspace(-1, 1, 201)
    hump = np.exp(-0.5 * (angles / 0.1) ** 2)[None]
    rng = np.random.default_rng(0)
    sd = np.where(hump > 0.05, 0.1 + 0.003 * rng.standard_normal(hump.shape), 0.0)   # clipped to nothing off it
    bright, faint = rule.assess(0.35 * hump, sd), rule.assess(0.27 * hump, sd)
    assert not bright.too_faint and faint.too_faint and abs(bright.sigma_v - 0.1) < 0.005
    assert StopRule(0.0, 10.7, sigmas=2.5).assess(0.27 * hump, sd).too_faint is False
    pinned = rule.assess(np.full((2, 201), 10.682), np.zeros((2, 201)))      # a close corner: all at the A/D's top
    assert pinned.saturated and not pinned.too_faint and math.isnan(pinned.sigma_v)
    assert rule.assess(np.zeros((1, 201)), np.zeros((1, 201))).too_faint           # nothing at all
    with pytest.raises(ToolError, match="no deviation of its samples"):
        rule.assess(0.35 * hump, np.zeros_like(hump))                              # one sample per position


@pytest.mark.parametrize("options, says", [
    (["--surface", "chalk"], "--surface: 'chalk' is not a material of"),
    (["--surface", "white paint"], "--surface: expected a name"),
    (["--cylinder-radius-cm", "-1"], "--cylinder-radius-cm: expected a radius in cm > 0, got '-1'"),
    (["--cylinder-radius-cm", "wide"], "--cylinder-radius-cm: expected a radius in cm, got 'wide'"),
    (["--edge-yaw-deg", "-40,0"], "--edge-yaw-deg: each yaw must be non-zero"),
    (["--edge-yaw-deg", "60"], "within +-45 deg"),
    (["--edge-yaw-deg", "10,x"], "--edge-yaw-deg: expected angles in degrees, got 'x'"),
    (["--edge-yaw-deg", "10,10"], "--edge-yaw-deg: 10 is given twice"),
    (["--edge-yaw-deg", "10", "--types", "plane"], "--edge-yaw-deg turns the edge, which --types leaves out"),
    (["--half-width-deg", "75", "--step-deg", "0.7"], "--half-width-deg 75 is not a whole number of 0.7 deg steps"),
    (["--step-deg", "0.0001"], "--step-deg: the table moves in whole millidegrees"),
    (["--half-width-deg", "200"], "--half-width-deg: expected degrees > 0 and <= 180, got '200'"),
    (["--half-width-deg", "180", "--step-deg", "0.001"], "a scan holds at most 20000"),
    (["--stop-sigmas", "0"], "--stop-sigmas: expected a number of noise sigmas > 0, got '0'"),
    (["--max-cm", "10"], "--max-cm 10 is closer than the first range, 15 cm"),
    (["--types", "edge,plane,edge"], "--types: edge is given twice"),
])
def test_bad_calibrate_options_are_one_line_errors(tmp_path, capsys, options, says):
    assert main(["calibrate", "--fixture", *options, "--out", str(tmp_path / "x"), "-q"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err and not (tmp_path / "x.npz").exists()
