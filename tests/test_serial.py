"""The serial rig end to end: SerialRig (pyserial) against the device emulator on a pty,
with and without faults on the line, compared with the simulated rig of the same seed."""

import dataclasses
import math

import numpy as np
import pytest

from irmap_robot import device
from irmap_robot.config import ConfigError, Section
from irmap_robot.driver import (RigDisconnected, RigError, RigProtocolError, RigTimeout, SerialRig, _Lines)
from irmap_robot.emulator import Emulator, Faults
from irmap_robot.rig import OdometryNoise, SimulatedRig
from irmap_robot.wire import MAX_LINE_BYTES, encode

NOISE = OdometryNoise(0.02, 0.01, 0.02, math.radians(1.0))
SCAN = (-60000, 300, 401)                     # +-60 deg in 0.3 deg steps


@pytest.fixture(scope="module")
def plane_world(targets):
    from irmap_robot.world import target_world

    return target_world("plane", 0.4, 0.2, targets)


def make_rig(world, sensor, seed=5):
    return SimulatedRig(world, sensor, 2, (0.0, 0.0, 0.0), (0.05, 0.01), NOISE, seed=seed)


def moves(n, seed=0):
    rng = np.random.default_rng(seed)
    return [(float(rng.uniform(-0.05, 0.1)), float(rng.uniform(-0.02, 0.02)), float(rng.uniform(-0.5, 0.5)))
            for _ in range(n)]


def run_session(rig, n, plan):
    out = []
    for k in range(n):
        out.append((rig.scan(*SCAN), rig.drive(plan[k])))
    return out


def assert_same(got, want):
    assert len(got) == len(want)
    for k, ((a, oa), (b, ob)) in enumerate(zip(got, want)):
        assert np.array_equal(a.table_angle_rad, b.table_angle_rad), k
        assert np.array_equal(a.intensity_v, b.intensity_v), k
        assert np.array_equal(a.intensity_std_v, b.intensity_std_v), k
        assert np.array_equal(oa, ob), k
        assert np.all(np.isfinite(a.intensity_v)) and np.all(np.isfinite(oa))


def test_the_emulated_rig_reads_exactly_what_the_simulated_rig_reads(plane_world, sensor):
    plan = moves(5)
    want = run_session(make_rig(plane_world, sensor), 5, plan)
    with Emulator(lambda: make_rig(plane_world, sensor)) as emu, SerialRig(emu.port, timeout_s=1.0) as rig:
        sim = make_rig(plane_world, sensor).info
        assert rig.info == dataclasses.replace(sim, name="IRMAP-RIG", version=device.FIRMWARE_VERSION)
        assert rig.info.table_offset_m == (0.05, 0.01) and rig.info.separation_m == sensor.separation_m
        got = run_session(rig, 5, plan)
        assert rig.stats["retries"] == rig.stats["reconnects"] == rig.stats["bad_lines"] == 0
    assert_same(got, want)
    assert got[0][0].intensity_v.shape == (2, 401) and got[0][0].intensity_v.max() > 0.5


def test_a_faulty_line_loses_nothing_and_repeats_nothing(plane_world, sensor):
    """The reduced soak: 30 scans and drives, 5 % of lines corrupted, 1 % dropped, garbage
    bursts, 2 stalls, 2 device resets and 2 disconnects; every number as without faults."""
    n = 30
    plan = moves(n, 1)
    reference = make_rig(plane_world, sensor)
    want = run_session(reference, n, plan)
    lines = n * 404
    faults = Faults(corrupt_rate=0.05, drop_rate=0.01, garbage_rate=0.005, stall_s=0.4, stall_every=lines // 2,
                    reset_every=lines // 2, disconnect_every=lines // 2, disconnect_s=0.3)
    with Emulator(lambda: make_rig(plane_world, sensor), faults, seed=2) as emu:
        with SerialRig(emu.port, timeout_s=0.25, motion_timeout_s=0.25, retries=10, reconnect_s=5.0) as rig:
            got = run_session(rig, n, plan)
            stats = dict(rig.stats)
        counts = dict(emu.counts)
        assert np.array_equal(emu.hardware.rig.true_pose, reference.true_pose)     # no move made twice
    assert_same(got, want)
    assert counts["corrupted"] > 100 and counts["dropped"] > 20 and counts["garbage"] > 5
    assert counts["stalls"] >= 2 and counts["resets"] >= 2 and counts["disconnects"] >= 2
    assert stats["reconnects"] == counts["disconnects"]
    assert stats["resumes"] > 0 and stats["bad_lines"] > 100


class CountingBoard(device.Hardware):
    n_sensors = 1
    default_samples = 1

    def __init__(self):
        self.drives = 0
        self._nv = None

    def home(self):
        return 0

    def drive(self, dx, dy, dth):
        self.drives += 1
        return dx, dy, dth

    def nv_load(self):
        return self._nv

    def nv_store(self, v):
        self._nv = list(v)


def test_a_drive_whose_reply_is_lost_is_not_driven_again():
    board = CountingBoard()
    faults = Faults(drop_rate=0.2, reset_every=25, corrupt_rate=0.05)
    with Emulator(board, faults, seed=4) as emu, \
            SerialRig(emu.port, timeout_s=0.05, motion_timeout_s=0.05, retries=30) as rig:
        for k in range(40):
            assert np.array_equal(rig.drive((k / 1e6, 0.0, 0.0)), [k / 1e6, 0.0, 0.0])
        assert rig.stats["retries"] > 10 and emu.counts["resets"] >= 3
    assert board.drives == 40


def test_garbage_and_oversized_input_is_dropped_never_acted_on():
    lines = _Lines()
    good = encode(3, "OK", 1)
    lines.push(b"\xff" * 1000 + good[:5])         # no newline in sight: dropped with its tail
    lines.push(good[5:] + b"x" * (MAX_LINE_BYTES + 10) + b"\n" + good)
    assert list(lines.lines) == [good] and lines.oversized == 2
    lines.push(b"\x00\n")
    assert len(lines.lines) == 2                  # kept for the parser, which rejects it


def test_a_port_that_does_not_come_back_gives_a_one_line_error(plane_world, sensor):
    faults = Faults(disconnect_every=50, disconnect_s=3.0)
    with Emulator(lambda: make_rig(plane_world, sensor), faults, seed=0) as emu:
        with pytest.raises(RigDisconnected) as e:
            with SerialRig(emu.port, timeout_s=0.5, reconnect_s=0.3) as rig:
                for _ in range(5):
                    rig.scan(*SCAN)
    msg = str(e.value)
    assert "\n" not in msg and emu.port in msg and "did not come back within 0.3 s" in msg


def test_clear_errors_for_a_wrong_port_a_silent_port_and_a_foreign_protocol(tmp_path, plane_world, sensor,
                                                                             monkeypatch):
    with pytest.raises(RigError, match="cannot open the serial port"):
        SerialRig(str(tmp_path / "no-such-tty"))
    with pytest.raises(RigTimeout, match=r"loop://: no valid reply to ID\? after 2 attempts of 0.05 s"):
        SerialRig("loop://", timeout_s=0.05, retries=1)
    monkeypatch.setattr(device, "PROTOCOL_VERSION", 1)
    with Emulator(lambda: make_rig(plane_world, sensor)) as emu:
        with pytest.raises(RigProtocolError, match="speaks protocol 1, this driver 2"):
            SerialRig(emu.port)


def test_from_config_reads_the_rig_section_strictly(plane_world, sensor, tmp_path):
    with pytest.raises(ConfigError, match="rig.port: missing"):
        SerialRig.from_config(Section({}, "s.yaml", "rig"))
    with pytest.raises(ConfigError, match="rig.timeout: unknown key"):
        SerialRig.from_config(Section({"port": "loop://", "timeout": 1}, "s.yaml", "rig"))
    with pytest.raises(ConfigError, match="rig.retries: expected an integer >= 0"):
        SerialRig.from_config(Section({"port": "loop://", "retries": -1}, "s.yaml", "rig"))
    with Emulator(lambda: make_rig(plane_world, sensor)) as emu:
        spy = f"spy://{emu.port}?file={tmp_path / 'spy.txt'}"
        rig = SerialRig.from_config(Section({"port": spy, "timeout_s": 0.5, "retries": 2}, "s.yaml", "rig"))
        r = rig.scan(0, 1000, 3)
        assert r.intensity_v.shape == (2, 3) and rig.status()["last_scan_id"] == 1
        rig.close()
        again = SerialRig(emu.port)                # a new host continues the device's ids
        again.scan(0, 1000, 3)
        assert again.status()["last_scan_id"] == 2
        again.close()
    assert "SCAN" in (tmp_path / "spy.txt").read_text()


def test_a_socket_url_reaches_the_rig_through_a_network_bridge(plane_world, sensor):
    """socket://: a TCP server that relays bytes to and from the emulator's port (a
    serial-to-network bridge in miniature)."""
    import socket
    import threading

    import serial

    with Emulator(lambda: make_rig(plane_world, sensor)) as emu:
        server = socket.create_server(("127.0.0.1", 0))
        port = server.getsockname()[1]
        halt = threading.Event()

        def bridge():
            conn, _ = server.accept()
            conn.settimeout(0.05)
            with serial.Serial(emu.port, timeout=0.05) as ser, conn:
                while not halt.is_set():
                    try:
                        data = conn.recv(4096)
                        if not data:
                            break
                        ser.write(data)
                    except TimeoutError:
                        pass
                    out = ser.read(max(1, ser.in_waiting))
                    if out:
                        conn.sendall(out)

        t = threading.Thread(target=bridge, daemon=True)
        t.start()
        with SerialRig(f"socket://127.0.0.1:{port}", timeout_s=1.0) as rig:
            got = rig.scan(*SCAN)
        halt.set()
        t.join()
        server.close()
    assert np.array_equal(got.intensity_v, make_rig(plane_world, sensor).scan(*SCAN).intensity_v)
