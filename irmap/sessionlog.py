"""The session log: an append-only, crash-safe record of a mapping session (``docs/formats.md``).

One record per line, each line ``<crc32> <json>\\n``: eight lower-case hex digits of the
CRC-32 of the JSON text, a space, then the JSON text (one object with a ``record`` key).
JSON Lines because a session is a stream of small records that must survive a crash: every
line is complete on its own, is written and flushed (and fsync'ed for scans) before the next
one starts, can be read with any JSON parser, and a reader streams it line by line without
loading the whole session. The checksum catches a line damaged in the middle of the file,
which JSON parsing alone may not.

Records: ``header`` (format, version, seed, the config and the files it names, rig info),
then per stop ``scan`` (odometry since the previous stop, the raw readings as base64 of
little-endian uint16 millivolts, the table angles as start/step/count in millidegrees, the
true pose when known) and ``detections``; ``end`` when the session finished.

A log is data, never code: every line is checked before it is believed (its size, its
checksum, UTF-8 JSON without NaN, infinities, duplicate keys or deep nesting) and a scan
record's every field against its type and range (:func:`parse_scan`); what fails is skipped
and reported as a :class:`Skipped` (line, byte offset, reason), never raised.

>>> import io
>>> buf = io.BytesIO()
>>> w = LogWriter(buf)
>>> w.write({"record": "header", "format": FORMAT, "version": VERSION})
>>> _ = buf.seek(0)
>>> [r["record"] for r in read_records(buf)]
['header']
"""

from __future__ import annotations

import base64
import json
import math
import os
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["FORMAT", "VERSION", "LogError", "LogWriter", "LogReader", "read_records", "encode_mv", "decode_mv",
           "Skipped", "RecordError", "ScanRecord", "parse_scan", "MAX_LINE_BYTES", "MAX_DEPTH"]

FORMAT = "irmap-session"
VERSION = 1

MAX_LINE_BYTES = 64 * 2 ** 20     # a line longer than this is skipped unread (a scan is ~13 KiB)
MAX_DEPTH = 32                    # containers nested deeper than this: a record irmap never writes
MAX_INDEX = 10 ** 9               # scans in one session
MAX_POSITION_M = 1e6              # a pose farther than 1000 km from the map's origin is no indoor robot's
MAX_MOVE_M = 1e3                  # one move between two scans
MAX_TIME_S = 1e9                  # about 30 years
MAX_COUNT = 360000                # readings in a scan (one per millidegree)
MAX_START_MDEG = 360000           # a table angle, either way
MAX_STEP_MDEG = 360000
MAX_ROBOT = 999                   # a robot's index in a session of several


class LogError(ValueError):
    """A log that cannot be read at all (not a session log, or an unknown version)."""


@dataclass(frozen=True)
class Skipped:
    """A line the reader could not trust: its number (from 1), byte offset and why."""

    line: int
    offset: int
    reason: str

    def __str__(self) -> str:
        """``line N (byte B): reason``, as every reader of a log reports it."""
        return f"line {self.line} (byte {self.offset}): {self.reason}"


class RecordError(ValueError):
    """A record that does not hold what its kind must; the message is the reason."""


def encode_mv(v: np.ndarray) -> str:
    """Volts (any shape) as base64 of little-endian uint16 millivolts."""
    mv = np.round(np.asarray(v, dtype=float) * 1000.0)
    if np.any(mv < 0) or np.any(mv > 65535) or not np.all(np.isfinite(mv)):
        raise ValueError("readings must be finite and within 0..65.535 V")
    return base64.b64encode(mv.astype("<u2").tobytes()).decode("ascii")


def decode_mv(text: str, shape) -> np.ndarray:
    """The inverse of :func:`encode_mv`: volts of ``shape``."""
    raw = base64.b64decode(text.encode("ascii"), validate=True)
    a = np.frombuffer(raw, dtype="<u2")
    if a.size != int(np.prod(shape)):
        raise ValueError(f"expected {int(np.prod(shape))} readings, found {a.size}")
    return a.reshape(shape).astype(float) / 1000.0


def _line(record: dict) -> bytes:
    text = json.dumps(record, separators=(",", ":"), allow_nan=False)
    line = f"{zlib.crc32(text.encode('utf-8')):08x} {text}\n".encode("utf-8")
    if len(line) > MAX_LINE_BYTES:           # a reader would pass it over: refuse to write it
        raise LogError(f"a {record.get('record')} record of {len(line):,} bytes is longer than the "
                       f"{MAX_LINE_BYTES:,} a log line may hold")
    return line


class LogWriter:
    """Appends records to a log file (a path, or an open binary file for tests)."""

    def __init__(self, target):
        if isinstance(target, (str, Path)):
            self._f = open(target, "ab")
            self._owns = True
        else:
            self._f = target
            self._owns = False

    def write(self, record: dict, sync: bool = False) -> None:
        """One record, flushed; ``sync`` also forces it to the disk (scans)."""
        self._f.write(_line(record))
        self._f.flush()
        if sync and self._owns:
            os.fsync(self._f.fileno())

    def close(self) -> None:
        if self._owns:
            self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise RecordError(f"a number out of range ({text[:24]})")
    return value


def _constant(name: str):
    raise RecordError(f"{name}: not a number a log holds")


def _object(pairs: list) -> dict:
    out = dict(pairs)
    if len(out) != len(pairs):
        seen = set()
        key = next(k for k, _ in pairs if k in seen or seen.add(k))
        raise RecordError(f"duplicate key {key!r}")
    return out


def _check_tree(rec) -> None:
    """Containers nested at most :data:`MAX_DEPTH` deep, every string Unicode text."""
    stack = [(rec, 1)]
    while stack:
        node, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise RecordError(f"nested deeper than {MAX_DEPTH} levels")
        items = node.items() if isinstance(node, dict) else enumerate(node)
        for k, v in items:
            for text in (k, v):
                if isinstance(text, str) and not text.isascii():
                    try:
                        text.encode("utf-8")
                    except UnicodeEncodeError:
                        raise RecordError("a string that is not Unicode text (a lone surrogate)") from None
            if isinstance(v, (dict, list)):
                stack.append((v, depth + 1))


def _parse(body: bytes) -> tuple[dict | None, str | None]:
    """The record of a line's JSON text, or None and why it cannot be trusted."""
    try:
        text = body.decode("utf-8")
    except UnicodeDecodeError:
        return None, "not UTF-8 text"
    try:
        rec = json.loads(text, parse_float=_float, parse_constant=_constant, object_pairs_hook=_object)
    except RecordError as exc:
        return None, str(exc)
    except RecursionError:
        return None, f"nested deeper than {MAX_DEPTH} levels"
    except ValueError:                 # JSONDecodeError, and an integer of thousands of digits
        return None, "not JSON"
    if not (isinstance(rec, dict) and isinstance(rec.get("record"), str)):
        return None, "not a record"
    try:
        _check_tree(rec)
    except RecordError as exc:
        return None, str(exc)
    return rec, None


def _lines(f):
    """(size, bytes) of each line of an open binary file; bytes is None for a line longer than
    :data:`MAX_LINE_BYTES`, which is passed over without being held in memory."""
    while True:
        raw = f.readline(MAX_LINE_BYTES + 1)
        if not raw:
            return
        if len(raw) <= MAX_LINE_BYTES:
            yield len(raw), raw
            continue
        size = len(raw)
        while not raw.endswith(b"\n"):
            raw = f.readline(2 ** 20)
            if not raw:
                break
            size += len(raw)
        yield size, None


def _located(f, skipped: list | None):
    """(line number, byte offset, record) of each trustworthy line; the others go to ``skipped``."""
    offset = 0
    for number, (size, raw) in enumerate(_lines(f), start=1):
        here = offset
        offset += size
        rec, reason = None, None
        if raw is None:
            reason = f"longer than {MAX_LINE_BYTES:,} bytes"
        elif not raw.endswith(b"\n"):
            reason = "truncated (no end of line)"
        elif len(raw) < 11 or raw[8:9] != b" ":
            reason = "not a log line"
        else:
            body = raw[9:-1]
            hexdigits = all(c in b"0123456789abcdef" for c in raw[:8])
            crc = int(raw[:8], 16) if hexdigits else None
            if crc is None or zlib.crc32(body) != crc:
                reason = "checksum mismatch"
            else:
                rec, reason = _parse(body)
        if reason is not None:
            if skipped is not None:
                skipped.append(Skipped(number, here, reason))
            continue
        yield number, here, rec


def read_records(f, skipped: list | None = None):
    """The trustworthy records of an open binary log, in order; each damaged, truncated or
    oversized line, and each that is not JSON irmap writes, is left out and, if ``skipped``
    is a list, described there as a :class:`Skipped`."""
    for _, _, rec in _located(f, skipped):
        yield rec


# -- scan records ------------------------------------------------------------------------------
@dataclass(frozen=True)
class ScanRecord:
    """A scan record's content, every field checked.

    index : 0, 1, ...; time_s : session time; odometry : (3,) (dx_m, dy_m, dtheta_rad) since
    the previous stop, robot frame; odometry_pose, true_pose : (3,) world frame, or None;
    start_mdeg, step_mdeg, count : the table angles; mean_v, std_v : (n_sensors, count) volts;
    robot : which robot scanned (0 when the record does not say: a session of one robot)
    """

    index: int
    time_s: float
    odometry: np.ndarray
    odometry_pose: np.ndarray | None
    true_pose: np.ndarray | None
    start_mdeg: int
    step_mdeg: int
    count: int
    mean_v: np.ndarray
    std_v: np.ndarray
    robot: int = 0


def _int(rec: dict, key: str, lo: int, hi: int) -> int:
    v = rec.get(key)
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise RecordError(f"{key}: expected an integer in {lo}..{hi}, got {_short(v)}")
    return v


def _triple(rec: dict, key: str, limit_m: float, optional: bool) -> np.ndarray | None:
    """(x, y, angle) numbers: lengths within ``limit_m``, the angle within two turns."""
    v = rec.get(key)
    if v is None and optional:
        return None
    ok = (isinstance(v, list) and len(v) == 3
          and all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in v))
    if not ok or abs(v[0]) > limit_m or abs(v[1]) > limit_m or abs(v[2]) > 4 * math.pi:
        raise RecordError(f"{key}: expected [x_m, y_m, angle_rad] within {limit_m:g} m and 4 pi rad, got {_short(v)}")
    return np.array(v, dtype=float)


def _short(v) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def parse_scan(rec: dict, n_sensors: int) -> ScanRecord:
    """A ``scan`` record of a session with ``n_sensors`` sensors, checked field by field:
    types, ranges (:data:`MAX_INDEX`, :data:`MAX_POSITION_M`, :data:`MAX_MOVE_M`, the table
    angles within a turn) and the readings' count. Raises :class:`RecordError` naming the
    first field that fails."""
    index = _int(rec, "index", 0, MAX_INDEX)
    robot = _int(rec, "robot", 0, MAX_ROBOT) if "robot" in rec else 0
    n = _int(rec, "n_sensors", 1, 2)
    if n != n_sensors:
        raise RecordError(f"n_sensors: {n} sensor(s), the session has {n_sensors}")
    start = _int(rec, "start_mdeg", -MAX_START_MDEG, MAX_START_MDEG)
    step = _int(rec, "step_mdeg", 1, MAX_STEP_MDEG)
    count = _int(rec, "count", 1, MAX_COUNT)
    readings = []
    for key in ("mean_mv", "std_mv"):
        text = rec.get(key)
        if not isinstance(text, str) or len(text) > 4 * (2 * n * count + 2) // 3 + 4:
            raise RecordError(f"{key}: expected base64 of {n * count} readings, got {_short(text)}")
        try:
            readings.append(decode_mv(text, (n, count)))
        except ValueError as exc:           # binascii.Error is a ValueError
            raise RecordError(f"{key}: {exc}") from None
    t = rec.get("time_s", 0.0)
    t = 0.0 if t is None else t
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not 0 <= t <= MAX_TIME_S:
        raise RecordError(f"time_s: expected seconds in 0..{MAX_TIME_S:g}, got {_short(t)}")
    return ScanRecord(index, float(t), _triple(rec, "odometry", MAX_MOVE_M, False),
                      _triple(rec, "odometry_pose", MAX_POSITION_M, True), _triple(rec, "true_pose", MAX_POSITION_M, True),
                      start, step, count, readings[0], readings[1], robot)


@dataclass
class LogReader:
    """A session log on disk: its header, then its records streamed.

    >>> # LogReader(path).header, then ``for rec in reader.records(): ...``; ``reader.skipped``
    """

    path: Path
    skipped: list = field(default_factory=list)

    def __post_init__(self):
        self.path = Path(self.path)
        if not self.path.is_file():
            raise LogError(f"{self.path}: no such log file")
        lost: list = []
        with open(self.path, "rb") as f:
            first = next(read_records(f, lost), None)
        if first is None or first.get("record") != "header" or first.get("format") != FORMAT:
            why = f": {lost[0]}" if lost and lost[0].line == 1 else ""
            raise LogError(f"{self.path}: not an irmap session log (no valid header line{why})")
        if first.get("version") != VERSION:
            raise LogError(f"{self.path}: session log version {first.get('version')!r}; this irmap reads {VERSION}")
        self.header = first

    def records(self):
        """Every record after the header; damaged lines go to ``self.skipped``."""
        for _, _, rec in self.located():
            yield rec

    def located(self):
        """(line number, byte offset, record) of every record after the header, so that a
        reader that refuses a record reports it as a :class:`Skipped` like a damaged line;
        damaged lines go to ``self.skipped``."""
        self.skipped = []
        with open(self.path, "rb") as f:
            seen_header = False
            for line, offset, rec in _located(f, self.skipped):
                if not seen_header and rec.get("record") == "header":
                    seen_header = True
                    continue
                yield line, offset, rec
