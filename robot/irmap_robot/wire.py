"""The rig's wire protocol: encoding and parsing lines, pure functions (``docs/protocol.md``).

A line is printable ASCII::

    <seq> <VERB> [<arg> ...] *<crc>\\n

``seq`` counts the sender's lines (0..65535, then 0 again), so a receiver sees a lost or a
repeated line; ``crc`` is the CRC-16/CCITT-FALSE (polynomial 0x1021, initial 0xFFFF) of every
byte before the ``*``, as four upper-case hex digits. Numbers on the wire are integers:
angles in millidegrees, voltages in millivolts.

>>> raw = encode(7, "MOVE", 1500)
>>> raw
b'7 MOVE 1500 *4A39\\n'
>>> parse(raw)
Line(seq=7, verb='MOVE', args=('1500',))
"""

from __future__ import annotations

import binascii
import math
import re
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

__all__ = ["Line", "WireError", "encode", "parse", "crc16", "SequenceCheck", "MAX_LINE_BYTES",
           "PROTOCOL_VERSION", "Reading", "encode_reading", "parse_reading", "SEQ_MODULO"]

PROTOCOL_VERSION = 2
MAX_LINE_BYTES = 256
SEQ_MODULO = 65536
_VERB = re.compile(r"[A-Z]+\??")


class WireError(ValueError):
    """A line that cannot be trusted: malformed, oversized, not ASCII, or a bad checksum."""


@dataclass(frozen=True)
class Line:
    seq: int
    verb: str
    args: tuple[str, ...] = ()


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (``crc16(b"123456789") == 0x29B1``)."""
    return binascii.crc_hqx(data, 0xFFFF)


def encode(seq: int, verb: str, *args) -> bytes:
    """One line, checksum and newline included."""
    if not 0 <= seq < SEQ_MODULO:
        raise ValueError(f"seq must be in 0..{SEQ_MODULO - 1}, got {seq}")
    if not _VERB.fullmatch(verb):
        raise ValueError(f"a verb is upper-case letters, optionally ending in '?': {verb!r}")
    words = [str(seq), verb] + [_word(a) for a in args]
    body = " ".join(words).encode("ascii")
    raw = body + b" *" + f"{crc16(body + b' '):04X}".encode("ascii") + b"\n"
    if len(raw) > MAX_LINE_BYTES:
        raise ValueError(f"line of {len(raw)} bytes exceeds {MAX_LINE_BYTES}")
    return raw


def _word(a) -> str:
    if isinstance(a, (bool, np.bool_)):
        raise ValueError("booleans have no wire form; send 0 or 1")
    if isinstance(a, (int, np.integer)):
        return str(int(a))
    s = str(a)
    if not s or not s.isascii() or any(c.isspace() or c == "*" or not c.isprintable() for c in s):
        raise ValueError(f"argument {a!r} is not a printable ASCII word")
    return s


def parse(raw: bytes) -> Line:
    """Check and split one received line (with or without its newline)."""
    if len(raw) > MAX_LINE_BYTES:
        raise WireError(f"line of {len(raw)} bytes exceeds {MAX_LINE_BYTES}")
    text = raw.rstrip(b"\r\n")
    try:
        s = text.decode("ascii")
    except UnicodeDecodeError:
        raise WireError("line is not ASCII") from None
    if not s.isprintable():
        raise WireError("line holds control characters")
    body, star, crc = s.rpartition(" *")
    if not star or len(crc) != 4:
        raise WireError("line has no ' *XXXX' checksum")
    if any(c not in "0123456789ABCDEF" for c in crc):
        raise WireError(f"checksum {crc!r} is not upper-case hex")
    want = int(crc, 16)
    if crc16(body.encode("ascii") + b" ") != want:
        raise WireError("checksum mismatch")
    words = body.split(" ")
    if len(words) < 2 or not words[0].isdigit() or not _VERB.fullmatch(words[1]):
        raise WireError("line must start with a sequence number and an upper-case verb")
    if any(not w for w in words):
        raise WireError("empty word (two spaces in a row)")
    seq = int(words[0])
    if seq >= SEQ_MODULO:
        raise WireError(f"sequence number {seq} out of range")
    return Line(seq, words[1], tuple(words[2:]))


class SequenceCheck:
    """Follows a sender's sequence numbers: each call says how many lines were lost before
    this one (0 when none), ``REPEAT`` for a line seen before (the previous one, or one older
    than it: a gap of more than half the count), or ``RESET`` when the count restarts at 0
    (a device that reset)."""

    REPEAT = -1
    RESET = -2

    def __init__(self):
        self.last: int | None = None
        self.lost = 0
        self.repeated = 0
        self.resets = 0

    def see(self, seq: int) -> int:
        if self.last is None:
            self.last = seq
            return 0
        gap = (seq - self.last) % SEQ_MODULO
        if seq == 0 and gap != 1:
            self.resets += 1
            self.last = 0
            return self.RESET
        if gap == 0 or gap > SEQ_MODULO // 2:
            self.repeated += 1
            return self.REPEAT
        self.last = seq
        self.lost += gap - 1
        return gap - 1

    def reset(self) -> None:
        """After a reconnection or a device reset, the count starts afresh."""
        self.last = None


class Reading(NamedTuple):
    """One ``R`` line, in the wire's integers: mean_mv and std_mv have one value per sensor."""

    scan_id: int
    index: int
    angle_mdeg: int
    mean_mv: tuple[int, ...]
    std_mv: tuple[int, ...]


def encode_reading(seq: int, scan_id: int, index: int, angle_rad: float, mean_v, std_v) -> bytes:
    """``R <scan_id> <index> <angle_mdeg> <mean_mV>... <std_mV>...``: one table position, every sensor."""
    mean_v, std_v = np.atleast_1d(mean_v), np.atleast_1d(std_v)
    if mean_v.shape != std_v.shape:
        raise ValueError("mean and std must have one value per sensor")
    values = [int(round(math.degrees(angle_rad) * 1000))]
    values += [int(round(v * 1000)) for v in mean_v] + [int(round(v * 1000)) for v in std_v]
    return encode(seq, "R", int(scan_id), int(index), *values)


def parse_reading(line: Line, n_sensors: int) -> Reading:
    """The :class:`Reading` of an ``R`` line with ``n_sensors`` sensors."""
    if line.verb != "R" or len(line.args) != 3 + 2 * n_sensors:
        raise WireError(f"expected an R line with {3 + 2 * n_sensors} values, got {line.verb} with {len(line.args)}")
    try:
        nums = [int(a) for a in line.args]
    except ValueError:
        raise WireError("an R line holds integers only") from None
    scan_id, index, mdeg, mv = nums[0], nums[1], nums[2], nums[3:]
    if scan_id < 1 or index < 0 or min(mv) < 0:
        raise WireError("a non-positive scan id, or a negative index or voltage, in an R line")
    return Reading(scan_id, index, mdeg, tuple(mv[:n_sensors]), tuple(mv[n_sensors:]))
