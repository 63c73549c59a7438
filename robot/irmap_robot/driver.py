"""The real rig over a serial line: :class:`SerialRig`, the :class:`~irmap_robot.rig.Rig`
interface on pyserial, speaking the wire protocol of ``docs/protocol.md``.

The port is a pyserial URL: a device path (``/dev/ttyACM0``, ``/dev/serial/by-id/...``),
``socket://host:port``, ``spy:///dev/ttyACM0?file=log.txt`` or ``loop://``. The driver

- checks every line's checksum and follows the device's sequence numbers (lost lines and
  device resets are counted in :attr:`SerialRig.stats`);
- resends a command that is not answered within its timeout, and resumes a broken scan from
  its first missing position, so every position is recorded exactly once;
- never drives the base twice: each DRIVE carries a token, and the device answers a resent
  token with the reply it stored;
- reconnects when the port goes away (``SerialException`` or ``OSError``), with backoff,
  for up to ``reconnect_s``, then re-identifies, re-configures and re-homes the device;
- fails with a one-line :class:`RigError` naming the port and what went wrong.

Readings arrive in the wire's integers and are converted once here, so the numbers equal
those of :class:`~irmap_robot.rig.SimulatedRig` (millivolts, millidegrees, micrometres).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable

import numpy as np
import serial

from .config import Section
from .rig import RigInfo
from .simulator import ScanReading
from .wire import (MAX_LINE_BYTES, PROTOCOL_VERSION, Line, SequenceCheck, WireError, encode, parse,
                   parse_reading)

__all__ = ["SerialRig", "RigError", "RigTimeout", "RigDisconnected", "RigRefused", "RigProtocolError"]

_POLL_S = 0.05             # one read's wait; the deadlines are kept here, not by pyserial
_MAX_ID = 2147483647
_E_NOT_HOMED = "7"
_MAX_RESEND = 32           # indices in one RESEND (device.MAX_RESEND)
_MAX_GAP = 4096            # a longer jump in the device's line count means it restarted


class RigError(RuntimeError):
    """The rig cannot do what was asked; the message is one line naming the port."""


class RigTimeout(RigError):
    """No valid reply within the timeout, after every retry."""


class RigDisconnected(RigError):
    """The port went away and did not come back within ``reconnect_s``."""


class RigRefused(RigError):
    """The device answered ``ERR``."""


class RigProtocolError(RigError):
    """The device is not an irmap rig, or speaks another protocol version."""


class _Lines:
    """Buffered line splitting (pyserial's readline reads one byte per call): input longer
    than a line may be is dropped up to the next newline and counted."""

    def __init__(self):
        self.buf = bytearray()
        self.lines: deque[bytes] = deque()
        self.discarding = False
        self.oversized = 0

    def push(self, data: bytes) -> None:
        self.buf += data
        while True:
            i = self.buf.find(b"\n")
            if i < 0:
                break
            line = bytes(self.buf[:i + 1])
            del self.buf[:i + 1]
            if self.discarding or len(line) > MAX_LINE_BYTES:
                self.discarding = False
                self.oversized += 1
            else:
                self.lines.append(line)
        if len(self.buf) > MAX_LINE_BYTES:
            self.discarding = True
            self.buf.clear()

    def clear(self) -> None:
        self.buf.clear()
        self.lines.clear()
        self.discarding = False


class SerialRig:
    """The rig on a serial port. Opening it identifies, configures and homes the device.

    Parameters
    ----------
    port : pyserial URL or device path
    baudrate : of a real UART (USB CDC devices ignore it)
    timeout_s : longest silence accepted from the device during a query or a scan
    motion_timeout_s : longest wait for HOME and DRIVE to finish
    retries : attempts without progress before giving up on a command
    reconnect_s : how long a vanished port is waited for
    samples : A/D samples averaged per position (0: the device's default)
    exclusive : lock the port (POSIX advisory lock) against a second user
    """

    def __init__(self, port: str, *, baudrate: int = 115200, timeout_s: float = 1.0,
                 motion_timeout_s: float = 30.0, retries: int = 5, reconnect_s: float = 10.0,
                 samples: int = 0, exclusive: bool = True):
        if not (timeout_s > 0 and motion_timeout_s > 0 and reconnect_s >= 0 and retries >= 0):
            raise ValueError("timeouts must be > 0, reconnect_s and retries >= 0")
        self.port = str(port)
        self.baudrate = int(baudrate)
        self.timeout_s = float(timeout_s)
        self.motion_timeout_s = float(motion_timeout_s)
        self.retries = int(retries)
        self.reconnect_s = float(reconnect_s)
        self.samples = int(samples)
        self.exclusive = bool(exclusive)
        self.stats = {k: 0 for k in ("retries", "resumes", "reconnects", "resets", "bad_lines", "lost_lines",
                                     "stale_lines")}
        self.info: RigInfo | None = None
        self._ser = None
        self._rx = _Lines()
        self._check = SequenceCheck()
        self._seq = 0
        self._token: int | None = None
        self._scan_id: int | None = None
        self._needs_init = True
        try:
            self._open()
        except (serial.SerialException, OSError, ValueError) as exc:
            raise RigError(f"{self.port}: cannot open the serial port: {_reason(exc)}") from None
        try:
            self._init()
        except BaseException:
            self._close_port()
            raise

    @classmethod
    def from_config(cls, s: Section) -> "SerialRig":
        """From a config section: ``port`` (required), ``baudrate``, ``timeout_s``,
        ``motion_timeout_s``, ``retries``, ``reconnect_s``, ``samples``, ``exclusive``."""
        port = s.string("port")
        kw = dict(baudrate=s.integer("baudrate", 115200, minimum=50, maximum=20_000_000),
                  timeout_s=s.number("timeout_s", 1.0, minimum=0.01, maximum=600.0),
                  motion_timeout_s=s.number("motion_timeout_s", 30.0, minimum=0.01, maximum=3600.0),
                  retries=s.integer("retries", 5, minimum=0, maximum=1000),
                  reconnect_s=s.number("reconnect_s", 10.0, minimum=0.0, maximum=3600.0),
                  samples=s.integer("samples", 0, minimum=0, maximum=1000))
        exclusive = s.raw("exclusive", True)
        if not isinstance(exclusive, bool):
            raise s.error("exclusive", f"expected true or false, got {exclusive!r}")
        s.done()
        return cls(port, exclusive=exclusive, **kw)

    # -- the Rig interface ----------------------------------------------------------------
    def drive(self, u) -> np.ndarray:
        """Drive ``u = (dx_m, dy_m, dtheta_rad)`` (robot frame); the odometry's (3,) reply."""
        u = np.asarray(u, dtype=float).reshape(-1)
        if u.shape != (3,) or not np.all(np.isfinite(u)):
            raise ValueError(f"a drive increment is 3 finite numbers (dx_m, dy_m, dtheta_rad), got {u!r}")
        um = [int(round(float(v) * 1e6)) for v in u]
        self._token = self._token % _MAX_ID + 1
        token = self._token
        line = self._command("DRIVE", lambda: (token, *um), timeout_s=self.motion_timeout_s)
        try:
            if int(line.args[1]) != token or len(line.args) != 5:
                raise ValueError
            odo = [int(a) for a in line.args[2:5]]
        except (ValueError, IndexError):
            raise RigProtocolError(f"{self.port}: malformed DRIVE reply {' '.join(line.args)!r}") from None
        return np.array(odo, dtype=float) / 1e6

    def scan(self, start_mdeg: int, step_mdeg: int, count: int) -> ScanReading:
        """Step the table through ``start + k * step`` mdeg (k < count) and read every sensor."""
        start_mdeg, step_mdeg, count = int(start_mdeg), int(step_mdeg), int(count)
        if count < 1 or step_mdeg == 0:
            raise ValueError(f"a scan needs count >= 1 and a non-zero step, got count {count}, step {step_mdeg}")
        self._scan_id = self._scan_id % _MAX_ID + 1
        sid = self._scan_id
        n = self.info.n_sensors
        angle = np.zeros(count, dtype=np.int64)
        mean = np.zeros((count, n), dtype=np.int64)
        std = np.zeros((count, n), dtype=np.int64)
        got = np.zeros(count, dtype=bool)

        def on_line(line: Line) -> bool:
            try:
                r = parse_reading(line, n)
            except WireError:
                self.stats["bad_lines"] += 1
                return False
            if r.scan_id != sid:
                self.stats["stale_lines"] += 1
                return False
            if r.index >= count or got[r.index]:
                return False
            angle[r.index], mean[r.index], std[r.index] = r.angle_mdeg, r.mean_mv, r.std_mv
            got[r.index] = True
            return True

        resend = [True]                 # RESEND works while the device still knows the scan

        def request():
            missing = np.flatnonzero(~got)
            lo, hi = int(missing[0]), int(missing[-1]) + 1
            if missing.size < count:
                self.stats["resumes"] += 1
                # a few positions, or many scattered ones: name them (a batch at a time);
                # a long run of them (a stream cut off): resume the range
                if resend[0] and (missing.size <= _MAX_RESEND or hi - lo > 2 * missing.size):
                    return "RESEND", (sid, *(int(i) for i in missing[:_MAX_RESEND]))
            return "SCAN", (sid, start_mdeg, step_mdeg, count, lo, hi)

        def refused(line: Line) -> bool:
            if line.args[1:2] == ("6",) and resend[0]:     # the device reset: resume with SCAN
                resend[0] = False
                return True
            return False

        self._command("SCAN", request, timeout_s=self.timeout_s, on_line=on_line, done=got.all, refused=refused)
        return ScanReading(np.radians(angle / 1000.0), mean.T / 1000.0, std.T / 1000.0)

    def status(self) -> dict:
        """The device's STATUS: state, angle_mdeg, homed, last token, last scan id, and the
        lines it found bad or missing."""
        a = self._command("STATUS?", lambda: (), timeout_s=self.timeout_s).args
        keys = ("state", "angle_mdeg", "homed", "last_token", "last_scan_id", "bad_lines", "lost_lines")
        return {k: (v if k == "state" else int(v)) for k, v in zip(keys, a[1:])}

    def close(self) -> None:
        self._close_port()

    def __enter__(self) -> "SerialRig":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the port -------------------------------------------------------------------------
    def _open(self) -> None:
        self._ser = serial.serial_for_url(self.port, baudrate=self.baudrate, timeout=_POLL_S,
                                          write_timeout=self.timeout_s, exclusive=self.exclusive)
        self._ser.reset_input_buffer()          # boot banners and stale replies
        self._rx.clear()
        self._check.reset()

    def _close_port(self) -> None:
        if self._ser is not None:
            try:
                self._ser.close()
            except (serial.SerialException, OSError):
                pass
        self._ser = None

    def _reconnect(self, exc: BaseException) -> None:
        self._close_port()
        self.stats["reconnects"] += 1
        t0, delay, attempts = time.monotonic(), 0.05, 0
        while True:
            attempts += 1
            try:
                self._open()
                break
            except (serial.SerialException, OSError, ValueError) as e:
                last = e
            elapsed = time.monotonic() - t0
            if elapsed >= self.reconnect_s:
                raise RigDisconnected(f"{self.port}: the port went away ({_reason(exc)}) and did not come back "
                                      f"within {self.reconnect_s:g} s ({attempts} attempts; last: {_reason(last)})")
            time.sleep(min(delay, self.reconnect_s - elapsed))
            delay = min(2 * delay, 1.0)
        self._needs_init = True

    def _send(self, verb: str, *args) -> int:
        seq = self._seq
        self._seq = (seq + 1) % 65536
        self._ser.write(encode(seq, verb, *args))
        return seq

    def _receive(self, deadline: float) -> Line | None:
        """The next good line before ``deadline``, or None."""
        while True:
            while not self._rx.lines:
                if time.monotonic() >= deadline:
                    return None
                before = self._rx.oversized
                self._rx.push(self._ser.read(max(1, self._ser.in_waiting)))
                self.stats["bad_lines"] += self._rx.oversized - before
            raw = self._rx.lines.popleft()
            try:
                line = parse(raw)
            except WireError:
                self.stats["bad_lines"] += 1
                continue
            gap = self._check.see(line.seq)
            if line.verb == "BOOT" or gap in (SequenceCheck.RESET, SequenceCheck.REPEAT) or gap > _MAX_GAP:
                # the device restarted its count: a reset, even when its BOOT line was lost
                # (the device never sends a line twice, nor thousands we could all miss)
                self._check.reset()
                self._check.see(line.seq)
                self.stats["resets"] += 1
                self._needs_init = True
            elif gap > 0:
                self.stats["lost_lines"] += gap
            return line

    # -- commands -------------------------------------------------------------------------
    def _command(self, verb: str, args: Callable[[], tuple], *, timeout_s: float,
                 on_line: Callable[[Line], bool] | None = None, done: Callable[[], bool] | None = None,
                 refused: Callable[[Line], bool] | None = None, init: bool = False) -> Line | None:
        """Send ``verb`` until its final reply (returned), or until ``done()`` (then None).

        ``args()`` gives the arguments, evaluated afresh for each attempt; for a SCAN it gives
        ``(verb, args)``, the verb SCAN or RESEND. ``on_line`` gets the streamed R lines and
        says whether one was new (progress, which renews the deadline and the retries);
        ``refused(line)`` may take an ERR as a reason to try again. Timeouts and bad replies
        are retried; a lost port is reconnected; a device reset re-initialises it first
        (unless this is one of the initialising commands)."""
        final = {"ID?": "ID", "STATUS?": "STATUS"}.get(verb, "OK")
        name = verb
        sent: set[int] = set()
        attempts = 0
        while True:
            if self._needs_init and not init:
                self._init()
            progress = interrupted = False
            try:
                a = args()
                if verb == "SCAN":
                    name, a = a
                sent.add(self._send(name, *a))
                deadline = time.monotonic() + timeout_s
                while True:
                    line = self._receive(deadline)
                    if line is None:
                        break
                    if self._needs_init and not init:
                        interrupted = True          # the device reset: our command died with it
                        break
                    if line.verb == "R" and on_line is not None:
                        if on_line(line):
                            progress = True
                            attempts = 0
                            deadline = time.monotonic() + timeout_s
                            if done():
                                return None
                        continue
                    if not line.args or not line.args[0].isdigit() or int(line.args[0]) not in sent \
                            or line.verb not in (final, "ERR"):
                        self.stats["stale_lines"] += 1
                        continue
                    if line.verb == "ERR":
                        if not (refused is not None and refused(line)):
                            self._refused(name, line)   # raises, unless not homed: home, then again
                        interrupted = True
                        break
                    if done is None:
                        return line
                    break                           # the scan's OK, with positions missing
            except (serial.SerialException, OSError) as exc:
                self._reconnect(exc)
                continue
            if done is not None and done():
                return None
            if interrupted and not init:
                continue
            if not progress:
                attempts += 1
            self.stats["retries"] += 1
            if attempts > self.retries:
                raise RigTimeout(f"{self.port}: no valid reply to {verb} after {attempts} attempts "
                                 f"of {timeout_s:g} s each")

    def _refused(self, verb: str, line: Line) -> None:
        code = line.args[1] if len(line.args) > 1 else "?"
        text = " ".join(line.args[2:]) or "no reason given"
        if code == _E_NOT_HOMED and verb != "HOME":
            self._needs_init = True
            return
        raise RigRefused(f"{self.port}: the rig refused {verb}: {text} (error {code})")

    def _init(self) -> None:
        """Identify, configure, and home the device if it is not homed."""
        while self._needs_init:
            self._needs_init = False
            a = self._command("ID?", lambda: (), timeout_s=self.timeout_s, init=True).args
            if len(a) < 4 or a[1] != "IRMAP-RIG":
                raise RigProtocolError(f"{self.port}: not an irmap rig (it identifies as {' '.join(a[1:])!r})")
            if a[3] != str(PROTOCOL_VERSION):
                raise RigProtocolError(f"{self.port}: the rig speaks protocol {a[3]}, this driver {PROTOCOL_VERSION}: "
                                       "update the firmware or irmap")
            try:
                n, sep, fwd, left = (int(v) for v in a[4:8])
                if n not in (1, 2) or len(a) != 8:
                    raise ValueError
            except ValueError:
                raise RigProtocolError(f"{self.port}: malformed ID reply {' '.join(a)!r}") from None
            info = RigInfo("IRMAP-RIG", a[2], n, sep / 1e6, (fwd / 1e6, left / 1e6))
            if self.info is not None and self.info != info:
                raise RigProtocolError(f"{self.port}: another rig answered after a reconnection ({info})")
            self.info = info
            self._command("CFG", lambda: (self.samples, (1 << n) - 1), timeout_s=self.timeout_s, init=True)
            st = self._command("STATUS?", lambda: (), timeout_s=self.timeout_s, init=True).args
            try:
                homed, token, scan_id = int(st[3]), int(st[4]), int(st[5])
            except (ValueError, IndexError):
                raise RigProtocolError(f"{self.port}: malformed STATUS reply {' '.join(st)!r}") from None
            if self._token is None:                 # continue the device's counts: never reuse one
                self._token, self._scan_id = token, scan_id
            if not homed:
                self._command("HOME", lambda: (), timeout_s=self.motion_timeout_s, init=True)


def _reason(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
