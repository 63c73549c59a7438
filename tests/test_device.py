"""The device-side protocol state machine (irmap_robot.device), on the host: the same module
runs on the Pico under MicroPython."""

import ast
import inspect

import numpy as np
import pytest

from irmap_robot import device, wire
from irmap_robot.device import Device, DeviceError, Hardware, LineError, crc16, encode_line, parse_line


class FakeBoard(Hardware):
    """Two sensors; the reading at each position is a function of the index, the odometry
    doubles the command; NV memory survives a new Device (a reset)."""

    n_sensors = 2
    separation_um = 50000
    offset_um = (50000, -1000)
    default_samples = 16

    def __init__(self):
        self.drives = []
        self.begun = []
        self.nv = None
        self.fail_at = None

    def home(self):
        return 0

    def move(self, a):
        return a

    def check_samples(self, samples):
        if samples not in (0, 16):
            raise DeviceError(device.E_ARGUMENT, "the board averages 16 samples")

    def begin_scan(self, scan_id, start, step, count, samples):
        self.begun.append(scan_id)
        self.start, self.step_ = start, step

    def read(self, index):
        if index == self.fail_at:
            raise DeviceError(device.E_ADC, "adc stuck")
        return self.start + index * self.step_, [1000 + index, 2000 + index], [3, 4]

    def drive(self, dx, dy, dth):
        self.drives.append((dx, dy, dth))
        return 2 * dx, 2 * dy, 2 * dth

    def nv_load(self):
        return self.nv

    def nv_store(self, values):
        self.nv = list(values)


class Host:
    def __init__(self, board=None):
        self.board = board or FakeBoard()
        self.out = []
        self.dev = Device(self.board, self.out.append)
        self.seq = 0

    def send(self, verb, *args):
        self.dev.feed(wire.encode(self.seq, verb, *args))
        self.seq += 1
        while self.dev.step():
            pass
        lines = [wire.parse(raw) for raw in self.out]
        self.out.clear()
        return lines


def test_framing_matches_the_host_parser_byte_for_byte():
    assert crc16(b"123456789") == 0x29B1
    rng = np.random.default_rng(4)
    for _ in range(300):
        seq = int(rng.integers(0, 65536))
        args = [int(x) for x in rng.integers(-10**7, 10**7, rng.integers(0, 9))]
        raw = encode_line(seq, "SCAN", args)
        assert raw == wire.encode(seq, "SCAN", *args)
        assert parse_line(raw) == (seq, "SCAN", [str(a) for a in args])
        bad = bytearray(raw)
        bad[int(rng.integers(0, len(raw) - 1))] ^= 1 << int(rng.integers(0, 7))
        with pytest.raises(LineError):
            parse_line(bytes(bad))
        with pytest.raises(wire.WireError):
            wire.parse(bytes(bad))


def test_identify_configure_home_and_status():
    h = Host()
    (line,) = h.send("ID?")
    assert line == wire.Line(0, "ID", ("0", "IRMAP-RIG", "2.0", "2", "2", "50000", "50000", "-1000"))
    assert int(line.args[3]) == wire.PROTOCOL_VERSION == device.PROTOCOL_VERSION
    assert h.send("CFG", 16, 3)[0].verb == "OK"
    err = h.send("CFG", 8, 3)[0]
    assert err.verb == "ERR" and err.args[:2] == ("2", "2") and "16" in err.args
    assert h.send("SCAN", 1, 0, 100, 5, 0, 5)[0].args[:2] == ("3", str(device.E_NOT_HOMED))
    assert h.send("HOME")[0].args == ("4", "0")
    assert h.send("STATUS?")[0].args == ("5", "IDLE", "0", "1", "0", "0", "0", "0")


def test_a_scan_streams_each_position_then_ok_and_resumes_from_an_index():
    h = Host()
    h.send("HOME")
    lines = h.send("SCAN", 7, -1000, 250, 5, 0, 5)
    assert [ln.verb for ln in lines] == ["R"] * 5 + ["OK"]
    r = [wire.parse_reading(ln, 2) for ln in lines[:5]]
    assert [x.index for x in r] == [0, 1, 2, 3, 4] and [x.angle_mdeg for x in r] == [-1000, -750, -500, -250, 0]
    assert r[3].mean_mv == (1003, 2003) and r[3].std_mv == (3, 4)
    assert lines[-1].args == ("1", "7", "5")
    again = h.send("SCAN", 7, -1000, 250, 5, 2, 4)              # resume positions 2 and 3
    assert [wire.parse_reading(ln, 2).index for ln in again[:-1]] == [2, 3]
    resent = h.send("RESEND", 7, 4, 0)                         # or just the ones missing
    assert [wire.parse_reading(ln, 2).index for ln in resent[:-1]] == [4, 0] and resent[-1].args[1:] == ("7", "2")
    assert resent[0] == wire.parse(wire.encode_reading(resent[0].seq, 7, 4, np.radians(0.0), [1.004, 2.004], [0.003, 0.004]))
    assert h.send("RESEND", 8, 1)[0].args[1] == str(device.E_RANGE)     # not the current scan
    assert h.board.begun == [7]                                # the same scan: not begun again
    assert h.send("SCAN", 7, -1000, 300, 5, 0, 5)[0].verb == "ERR"   # an id reused with other angles
    seqs = [ln.seq for ln in lines + again]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))   # the device numbers every line


def test_a_new_command_ends_a_running_scan_and_a_fault_ends_it_with_err():
    h = Host()
    h.send("HOME")
    h.dev.feed(wire.encode(9, "SCAN", 1, 0, 100, 50, 0, 50))
    h.dev.step()
    h.dev.step()
    h.dev.feed(wire.encode(10, "STOP"))
    assert not h.dev.busy()
    verbs = [wire.parse(raw).verb for raw in h.out]
    assert verbs == ["R", "R", "OK"] and wire.parse(h.out[-1]).args == ("10",)
    h.out.clear()
    h.board.fail_at = 2
    lines = h.send("SCAN", 2, 0, 100, 5, 0, 5)
    assert [ln.verb for ln in lines] == ["R", "R", "ERR"] and lines[-1].args[1] == str(device.E_ADC)


def test_a_drive_is_executed_once_per_token_even_across_a_reset():
    board = FakeBoard()
    h = Host(board)
    first = h.send("DRIVE", 5, 100000, 0, 1000)[0]
    assert first.args == ("0", "5", "200000", "0", "2000")
    repeat = h.send("DRIVE", 5, 100000, 0, 1000)[0]            # the reply was lost: sent again
    assert repeat.args[1:] == first.args[1:] and len(board.drives) == 1
    h2 = Host(board)                                           # the board reset: NV memory kept
    assert h2.send("DRIVE", 5, 100000, 0, 1000)[0].args[1:] == first.args[1:] and len(board.drives) == 1
    assert h2.send("STATUS?")[0].args[4] == "5"                # the last token, for a new host
    h2.send("DRIVE", 6, 1, 2, 3)
    assert board.drives == [(100000, 0, 1000), (1, 2, 3)]


@pytest.mark.parametrize("raw", [b"garbage\n", b"\xff\xfe\n", b"x" * 1000 + b"\n", b"1 ID? *0000\n",
                                 b"\n", b"*" * 40 + b"\n"])
def test_garbage_is_counted_never_answered(raw):
    h = Host()
    h.dev.feed(raw[:100])
    h.dev.feed(raw[100:])
    assert h.out == [] and h.dev.bad_lines == 1
    assert h.send("ID?")[0].verb == "ID"                       # and the next good line is answered


def test_bad_arguments_get_err_with_the_reason():
    h = Host()
    h.send("HOME")
    for args, code in [(("SCAN", 1, 0, 100), 2), (("SCAN", 1, 0, 0, 5, 0, 5), 2), (("SCAN", 0, 0, 10, 5, 0, 5), 6),
                       (("SCAN", 1, 0, 10, 5, 3, 3), 6), (("SCAN", 1, 0, 100000, 5, 0, 5), 6),
                       (("DRIVE", 1, "x", 0, 0), 2), (("DRIVE", 1, 10**8, 0, 0), 6), (("FLY",), 1)]:
        (line,) = h.send(*args)
        assert line.verb == "ERR" and line.args[1] == str(code), (args, line)
        assert all(w.isascii() for w in line.args)


def test_the_module_keeps_to_what_micropython_has(monkeypatch):
    tree = ast.parse(inspect.getsource(device))
    imports = [n for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom))]
    assert [(n.module, [a.name for a in n.names]) for n in imports] == [("binascii", ["crc_hqx"])]
    assert isinstance(tree.body[[isinstance(n, ast.Try) for n in tree.body].index(True)], ast.Try)
    monkeypatch.setattr(device, "_crc_hqx", None)             # MicroPython's path: the table
    assert crc16(b"123456789") == 0x29B1
    assert encode_line(7, "MOVE", [1500]) == wire.encode(7, "MOVE", 1500)
    assert parse_line(wire.encode(9, "R", 1, 2, 3, 4, 5)) == (9, "R", ["1", "2", "3", "4", "5"])
    assert not [n for n in ast.walk(tree) if isinstance(n, (ast.JoinedStr, ast.AnnAssign))]
    assert not [n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef) and (n.returns or any(
        a.annotation for a in n.args.args))]
    assert not [n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef) and n.decorator_list]
