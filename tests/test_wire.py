"""The wire protocol: encode/parse round trips, every corruption caught, sequences followed."""

import math

import numpy as np
import pytest

from irmap_robot.wire import (MAX_LINE_BYTES, Line, Reading, SequenceCheck, WireError, crc16, encode, encode_reading,
                              parse, parse_reading)


def test_crc_known_value_and_round_trips():
    assert crc16(b"123456789") == 0x29B1          # the CRC-16/CCITT-FALSE check value
    rng = np.random.default_rng(0)
    for _ in range(500):
        seq = int(rng.integers(0, 65536))
        args = [int(x) for x in rng.integers(-10**6, 10**6, rng.integers(0, 8))]
        raw = encode(seq, "SCAN", *args)
        assert raw.endswith(b"\n") and len(raw) <= MAX_LINE_BYTES
        assert parse(raw) == Line(seq, "SCAN", tuple(str(a) for a in args))
    assert parse(encode(1, "ID?")) == Line(1, "ID?", ())


def test_every_single_byte_corruption_is_caught():
    raw = encode(123, "R", 17, -45000, 3210, 2987, 11, 12)
    body = raw[:-1]
    rng = np.random.default_rng(1)
    for i in range(len(body)):
        for _ in range(4):
            bad = bytearray(body)
            bad[i] = (bad[i] + int(rng.integers(1, 256))) % 256
            if bytes(bad) == body:
                continue
            with pytest.raises(WireError):
                parse(bytes(bad))


def _signed(body: bytes) -> bytes:
    return body + b" *" + f"{crc16(body + b' '):04X}".encode() + b"\n"


@pytest.mark.parametrize("garbage", [_signed(b"1 ok"), _signed(b"1 OK  5"), b"", b"\n", b"hello\n", b"\xff\xfe\x00*1234\n", b"1 OK *12\n",
                                     b"1 OK *ZZZZ\n", b"x" * 300 + b"\n", b"1 OK\x07 *0000\n",
                                     b"99999 OK *0000\n"])
def test_garbage_and_oversized_lines_raise_wire_errors(garbage):
    with pytest.raises(WireError):
        parse(garbage)


def test_encode_refuses_what_has_no_wire_form():
    for bad in (("move",), ("MOVE", "two words"), ("MOVE", True), ("MOVE", "a*b")):
        with pytest.raises(ValueError):
            encode(1, *bad)
    with pytest.raises(ValueError):
        encode(70000, "OK")
    with pytest.raises(ValueError):
        encode(1, "R", *range(100))                   # longer than a line may be


def test_readings_round_trip_in_millidegrees_and_millivolts():
    raw = encode_reading(5, 9, 42, math.radians(-12.345), [3.2104, 0.0], [0.0123, 0.0])
    r = parse_reading(parse(raw), 2)
    assert r == Reading(9, 42, -12345, (3210, 0), (12, 0))
    with pytest.raises(WireError):
        parse_reading(parse(raw), 1)
    with pytest.raises(WireError):
        parse_reading(parse(encode(1, "R", 0, 3, 0, 5, 5)), 1)        # scan ids start at 1


def test_sequence_check_counts_lost_and_repeated_lines_across_the_wrap():
    seq = SequenceCheck()
    got = [seq.see(s) for s in (65533, 65534, 65534, 1, 2, 5, 4, 0, 1)]
    R, X = SequenceCheck.REPEAT, SequenceCheck.RESET
    assert got == [0, 0, R, 2, 0, 2, R, X, 0]      # an old line is a repeat; a restart at 0 a reset
    assert seq.lost == 4 and seq.repeated == 2 and seq.resets == 1
