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
import os
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["FORMAT", "VERSION", "LogError", "LogWriter", "LogReader", "read_records", "encode_mv", "decode_mv",
           "Skipped"]

FORMAT = "irmap-session"
VERSION = 1


class LogError(ValueError):
    """A log that cannot be read at all (not a session log, or an unknown version)."""


@dataclass(frozen=True)
class Skipped:
    """A line the reader could not trust: its number (from 1), byte offset and why."""

    line: int
    offset: int
    reason: str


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
    return f"{zlib.crc32(text.encode('utf-8')):08x} {text}\n".encode("utf-8")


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


def read_records(f, skipped: list | None = None):
    """The trustworthy records of an open binary log, in order; each damaged or truncated line
    is left out and, if ``skipped`` is a list, described there as a :class:`Skipped`."""
    offset = 0
    for number, raw in enumerate(f, start=1):
        here = offset
        offset += len(raw)
        reason = None
        if not raw.endswith(b"\n"):
            reason = "truncated (no end of line)"
        elif len(raw) < 11 or raw[8:9] != b" ":
            reason = "not a log line"
        else:
            body = raw[9:-1]
            try:
                crc = int(raw[:8], 16)
            except ValueError:
                crc = None
            if crc is None or zlib.crc32(body) != crc:
                reason = "checksum mismatch"
            else:
                try:
                    rec = json.loads(body)
                except (UnicodeDecodeError, json.JSONDecodeError):
                    rec, reason = None, "not JSON"
                if reason is None and not (isinstance(rec, dict) and isinstance(rec.get("record"), str)):
                    reason = "not a record"
        if reason is not None:
            if skipped is not None:
                skipped.append(Skipped(number, here, reason))
            continue
        yield rec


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
        with open(self.path, "rb") as f:
            first = next(read_records(f, []), None)
        if first is None or first.get("record") != "header" or first.get("format") != FORMAT:
            raise LogError(f"{self.path}: not an irmap session log (no valid header line)")
        if first.get("version") != VERSION:
            raise LogError(f"{self.path}: session log version {first.get('version')!r}; this irmap reads {VERSION}")
        self.header = first

    def records(self):
        """Every record after the header; damaged lines go to ``self.skipped``."""
        self.skipped = []
        with open(self.path, "rb") as f:
            seen_header = False
            for rec in read_records(f, self.skipped):
                if not seen_header and rec.get("record") == "header":
                    seen_header = True
                    continue
                yield rec
