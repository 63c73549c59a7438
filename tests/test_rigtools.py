"""irmap emulate and irmap calibrate, through the CLI's main()."""

import importlib.util
import io
import os
import threading
import time

import numpy as np

from irmap.cli import main
from irmap.dataset import load
from irmap.rigtools import target_rig
from irmap_robot.driver import SerialRig
from irmap_robot.emulator import Emulator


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
