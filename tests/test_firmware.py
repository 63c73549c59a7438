"""The Pico firmware's hardware glue (robot/firmware/main.py), on the host with fake
machine/micropython modules: table steps, A/D scaling, the base's odometry, and the
device loop over a pipe."""

import importlib.util
import os
import sys
import types
from pathlib import Path

import pytest

from irmap_robot import device, wire

MAIN = Path(__file__).resolve().parents[1] / "robot" / "firmware" / "main.py"


class Pin:
    OUT, IN, PULL_UP = 1, 0, 2
    log = []

    def __init__(self, n, mode=None, pull=None, value=None):
        self.n, self.v = n, value

    def value(self, v=None):
        if v is None:
            return Pin.switch(self.n) if self.n == 5 else (self.v or 0)
        if self.n in (2, 6, 8) and v == 1:
            Pin.log.append(self.n)
        self.v = v

    @staticmethod
    def switch(n):
        return 1


class ADC:
    def __init__(self, pin):
        self.pin, self.k = pin, 0

    def read_u16(self):
        self.k += 1
        return 20000 + (self.k % 2) * 100 if self.pin == 26 else 40000


@pytest.fixture
def fw(monkeypatch, tmp_path):
    Pin.log = []
    monkeypatch.setitem(sys.modules, "machine", types.SimpleNamespace(Pin=Pin, ADC=ADC))
    monkeypatch.setitem(sys.modules, "micropython", types.SimpleNamespace(kbd_intr=lambda c: None))
    monkeypatch.setitem(sys.modules, "device", device)
    spec = importlib.util.spec_from_file_location("irmap_firmware_main", MAIN)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.time = types.SimpleNamespace(sleep_us=lambda us: None, sleep_ms=lambda ms: None)
    monkeypatch.chdir(tmp_path)
    return mod


def test_the_table_homes_moves_in_whole_steps_and_reports_where_it_got(fw, monkeypatch):
    rig = fw.PicoRig()
    closes_after = [37]
    monkeypatch.setattr(Pin, "switch", staticmethod(lambda n: 0 if Pin.log.count(2) >= closes_after[0] else 1))
    assert rig.home() == 0 and Pin.log.count(2) == 37
    assert rig.move(1500) == 1463                  # 13 steps of 112.5 mdeg
    assert rig.move(-60000) == -59962 and rig.steps == -533   # -59962.5, to the nearest mdeg
    closes_after[0] = 10 ** 9
    with pytest.raises(device.DeviceError, match="index mark"):
        rig.home()


def test_readings_are_millivolts_of_the_averaged_samples(fw):
    rig = fw.PicoRig()
    rig.check_samples(0)
    rig.begin_scan(1, 0, 300, 5, 0)
    reached, means, stds = rig.read(2)
    assert reached == 563                          # 600 mdeg is 5.33 steps: 5 steps
    assert means == [round(20050 * 6600 / 65535), round(40000 * 6600 / 65535)]
    assert stds == [round(50 * 6600 / 65535), 0]


def test_the_odometry_counts_the_wheel_steps_made(fw):
    rig = fw.PicoRig()
    for cmd in [(100000, 0, 0), (50000, 20000, 300000), (0, 0, -1570796), (-30000, 0, 0)]:
        odo = rig.drive(*cmd)
        assert abs(odo[0] - cmd[0]) < 200 and abs(odo[1] - cmd[1]) < 200     # within a wheel step (126 um)
        assert abs(odo[2] - cmd[2]) < 4000                                    # two turns' quantisation


def test_the_nv_file_outlasts_a_new_rig(fw):
    a = fw.PicoRig()
    assert a.nv_load() is None
    a.nv_store([5, 1, -2, 3, 9])
    assert fw.PicoRig().nv_load() == [5, 1, -2, 3, 9] and not os.path.exists("nv.txt.new")


def test_the_device_loop_answers_over_a_pipe(fw, monkeypatch):
    r, w = os.pipe()
    os.write(w, wire.encode(0, "ID?") + wire.encode(1, "HOME") + wire.encode(2, "SCAN", 1, 0, 900, 3, 0, 3))
    monkeypatch.setattr(Pin, "switch", staticmethod(lambda n: 0))
    out = []
    reader = types.SimpleNamespace(read=lambda n: os.read(r, n))
    fw.run(fw.PicoRig(), r, reader, types.SimpleNamespace(write=out.append), turns=40)
    lines = [wire.parse(x) for x in out]
    assert [ln.verb for ln in lines] == ["BOOT", "ID", "OK", "R", "R", "R", "OK"]
    assert lines[1].args[3:] == ("2", "2", "110000", "50000", "0")
    assert [wire.parse_reading(ln, 2).angle_mdeg for ln in lines[3:6]] == [0, 900, 1800]
    os.close(r)
    os.close(w)


@pytest.mark.parametrize("path", [MAIN, MAIN.parents[1] / "irmap_robot" / "device.py"])
def test_micropythons_compiler_accepts_the_firmware(path, tmp_path):
    """mpy-cross is MicroPython's own compiler: what it rejects would not load on the Pico."""
    pytest.importorskip("mpy_cross")
    import subprocess

    src = tmp_path / path.name
    src.write_bytes(path.read_bytes())
    done = subprocess.run([sys.executable, "-m", "mpy_cross", str(src)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert src.with_suffix(".mpy").stat().st_size > 1000
