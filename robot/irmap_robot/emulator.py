"""The rig's microcontroller, emulated on a pseudo-terminal, with faults injected on the line.

The emulator runs the device's own protocol state machine (:mod:`irmap_robot.device`, the
module the Pico firmware runs) in a thread, with the physics simulator as its hardware
(:class:`SimulatedHardware` wraps a :class:`~irmap_robot.rig.SimulatedRig`). The host opens
the emulator's port like a USB serial device: a stable path, a symlink to the current pty
slave, that survives emulated disconnects (the emulator closes the pty and opens a new one
behind the same path, as a USB device re-enumerates).

Faults (:class:`Faults`), every random draw from generators seeded by ``seed``, one stream per
kind of fault:

- ``corrupt_rate`` / ``drop_rate``: each line, in either direction, has one byte replaced by
  a random one (the newline included, which merges two lines) or is lost;
- ``garbage_rate``: a burst of random bytes (up to 600, so often over the line limit) before
  an output line;
- ``stall_s`` every ``stall_every`` output lines: the device freezes (reads and writes
  nothing) for that long;
- ``reset_every``: the device restarts (sequence count, configuration, homing and any running
  scan lost; it sends BOOT); its non-volatile memory (last drive token and reply, last scan id)
  and the physics are kept;
- ``disconnect_every`` (``disconnect_s`` long): the cable is pulled: the pty is closed, the
  path removed, and after ``disconnect_s`` a new pty appears behind the path and the device
  boots afresh.

The ``*_every`` events happen once in each window of that many output lines, at a random
line of the window, so a session of known length gets a known number of them.

The physics backs a resumed scan with the readings it gave the first time (it keeps the
current scan), so a session through a faulty line reads the same numbers as the fault-free
simulated rig of the same seed.
"""

from __future__ import annotations

import os
import select
import tempfile
import threading
import time
import tty
from dataclasses import dataclass, fields

import numpy as np

from . import device
from .config import Section
from .device import Device, DeviceError, Hardware

__all__ = ["Faults", "SimulatedHardware", "Emulator"]


@dataclass(frozen=True)
class Faults:
    """What goes wrong on the emulated line (all off by default); see the module docstring."""

    corrupt_rate: float = 0.0
    drop_rate: float = 0.0
    garbage_rate: float = 0.0
    stall_s: float = 0.0
    stall_every: int = 0
    reset_every: int = 0
    disconnect_every: int = 0
    disconnect_s: float = 0.5

    def __post_init__(self):
        for name in ("corrupt_rate", "drop_rate", "garbage_rate"):
            v = getattr(self, name)
            if not 0.0 <= v < 1.0:
                raise ValueError(f"{name} must be in [0, 1), got {v!r}")
        for name in ("stall_every", "reset_every", "disconnect_every"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0 (0: never), got {getattr(self, name)!r}")
        if self.stall_s < 0 or self.disconnect_s < 0:
            raise ValueError("stall_s and disconnect_s must be >= 0")

    @classmethod
    def from_config(cls, s: Section) -> "Faults":
        """From a ``faults:`` section with the field names as keys (rates as fractions)."""
        kw = {}
        for f in fields(cls):
            if f.type in ("int", int):
                kw[f.name] = s.integer(f.name, f.default, minimum=0)
            elif f.name.endswith("_rate"):
                kw[f.name] = s.number(f.name, f.default, minimum=0.0, maximum=0.999)
            else:
                kw[f.name] = s.number(f.name, f.default, minimum=0.0, maximum=3600.0)
        s.done()
        return cls(**kw)


class SimulatedHardware(Hardware):
    """The rig's hardware as the physics simulator: a :class:`SimulatedRig` behind the
    device's :class:`Hardware` interface, in the wire's integers.

    The rig may be swapped between scans (:meth:`set_rig`; the calibration fixture places a
    new target that way). Non-volatile memory lives here, so it outlasts device resets.
    """

    def __init__(self, rig):
        self._lock = threading.Lock()
        self.set_rig(rig)
        self._nv = None

    def set_rig(self, rig) -> None:
        with self._lock:
            self.rig = rig
            info = rig.info
            self.n_sensors = info.n_sensors
            self.separation_um = int(round(info.separation_m * 1e6))
            self.offset_um = (int(round(info.table_offset_m[0] * 1e6)), int(round(info.table_offset_m[1] * 1e6)))
            self.default_samples = rig.simulator.sensor.electronics.samples_per_position
            self._scan_key = None

    def home(self):
        return 0

    def move(self, angle_mdeg):
        return angle_mdeg

    def check_samples(self, samples):
        if samples not in (0, self.default_samples):
            raise DeviceError(device.E_ARGUMENT, "the emulated A/D averages " + str(self.default_samples) + " samples")

    def begin_scan(self, scan_id, start_mdeg, step_mdeg, count, samples):
        key = (scan_id, start_mdeg, step_mdeg, count)
        with self._lock:
            if key == self._scan_key:          # the device reset mid-scan: the same physics
                return
            r = self.rig.scan(start_mdeg, step_mdeg, count)
            self._scan_key = key
            self._start, self._step = start_mdeg, step_mdeg
            self._mean = np.rint(r.intensity_v * 1000).astype(np.int64).T.tolist()
            self._std = np.rint(r.intensity_std_v * 1000).astype(np.int64).T.tolist()

    def read(self, index):
        return self._start + index * self._step, self._mean[index], self._std[index]

    def drive(self, dx_um, dy_um, dtheta_urad):
        with self._lock:
            odo = self.rig.drive(np.array([dx_um, dy_um, dtheta_urad], dtype=float) / 1e6)
        return tuple(int(v) for v in np.rint(np.asarray(odo) * 1e6))

    def nv_load(self):
        return None if self._nv is None else list(self._nv)

    def nv_store(self, values):
        self._nv = list(values)


class Emulator:
    """The device on a pty, in a thread: ``with Emulator(rig) as emu: SerialRig(emu.port)``.

    Parameters
    ----------
    rig : a SimulatedRig, a zero-argument factory of one, or a :class:`Hardware`
    faults : what goes wrong on the line
    seed : seeds every fault draw
    link : the stable path to create (default: a fresh temporary folder's ``tty``)
    """

    def __init__(self, rig, faults: Faults | None = None, seed: int = 0, link: str | os.PathLike | None = None):
        if callable(rig) and not hasattr(rig, "scan") and not isinstance(rig, Hardware):
            rig = rig()
        self.hardware = rig if isinstance(rig, Hardware) else SimulatedHardware(rig)
        self.faults = faults or Faults()
        streams = np.random.SeedSequence(seed).spawn(6)
        self._rng = {k: np.random.default_rng(s) for k, s in
                     zip(("corrupt", "drop", "garbage", "stall", "reset", "disconnect"), streams)}
        self._next = {k: self._schedule(k, 0) for k in ("stall", "reset", "disconnect")}
        self._forced: set[str] = set()
        if link is None:
            self._tmpdir = tempfile.mkdtemp(prefix="irmap-rig-")
            link = os.path.join(self._tmpdir, "tty")
        else:
            self._tmpdir = None
        self.port = str(link)
        self.counts = {k: 0 for k in ("lines_out", "lines_in", "corrupted", "dropped", "garbage", "stalls",
                                      "resets", "disconnects")}
        self._halt = threading.Event()
        self._thread: threading.Thread | None = None
        self._master = self._slave = -1
        self.device: Device | None = None

    # -- lifecycle ------------------------------------------------------------------------
    def start(self) -> "Emulator":
        self._open_pty()
        self._boot()
        self._thread = threading.Thread(target=self._run, name="irmap-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._halt.set()
        if self._thread is not None:
            self._thread.join()
        self._close_pty()
        if self._tmpdir:
            try:
                os.rmdir(self._tmpdir)
            except OSError:
                pass

    def __enter__(self) -> "Emulator":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def inject(self, kind: str) -> None:
        """Make one ``stall``, ``reset`` or ``disconnect`` happen at the next output line
        (besides the scheduled ones), e.g. at chosen points of a soak test."""
        if kind not in self._next:
            raise ValueError(f"unknown fault {kind!r}; expected stall, reset or disconnect")
        self._forced.add(kind)

    def set_rig(self, rig) -> None:
        """Put another simulated rig behind the device (a new world, for instance)."""
        self.hardware.set_rig(rig)

    # -- the pty --------------------------------------------------------------------------
    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)                   # no echo, no CR/LF translation
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        tmp = self.port + ".new"
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        os.symlink(os.ttyname(slave), tmp)
        os.replace(tmp, self.port)          # atomically: the path always names a live pty

    def _close_pty(self) -> None:
        try:
            os.unlink(self.port)
        except FileNotFoundError:
            pass
        for fd in (self._slave, self._master):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = -1

    def _boot(self) -> None:
        dev = Device(self.hardware, lambda raw: self._out(dev, raw))
        self.device = dev
        dev.boot()

    # -- the loop -------------------------------------------------------------------------
    def _run(self) -> None:
        rx = b""
        while not self._halt.is_set():
            dev = self.device
            wait = 0.0 if dev.busy() else 0.05
            try:
                ready = select.select([self._master], [], [], wait)[0]
                data = os.read(self._master, 4096) if ready else b""
            except (BlockingIOError, InterruptedError):
                data = b""
            except OSError:                     # EIO: nobody holds the slave (cannot happen: we do)
                data = b""
                time.sleep(0.05)
            if data:
                rx += data
                while True:
                    nl = rx.find(b"\n")
                    if nl < 0:
                        break
                    line, rx = rx[:nl + 1], rx[nl + 1:]
                    self._in(line)
                if len(rx) > 4 * device.MAX_LINE_BYTES:     # no newline: let the device discard it
                    self.device.feed(rx)
                    rx = b""
            for _ in range(16):                 # a few positions between looks at the input
                if dev is not self.device or not dev.busy():
                    break
                dev.step()

    def _in(self, line: bytes) -> None:
        self.counts["lines_in"] += 1
        f = self.faults
        if f.drop_rate and self._rng["drop"].random() < f.drop_rate:
            self.counts["dropped"] += 1
            return
        if f.corrupt_rate and self._rng["corrupt"].random() < f.corrupt_rate:
            line = self._corrupt(line)
        self.device.feed(line)

    def _corrupt(self, line: bytes) -> bytes:
        rng = self._rng["corrupt"]
        self.counts["corrupted"] += 1
        b = bytearray(line)
        i = int(rng.integers(0, len(b)))
        b[i] = (b[i] + int(rng.integers(1, 256))) % 256
        return bytes(b)

    def _schedule(self, kind: str, window_start: int) -> int:
        every = getattr(self.faults, f"{kind}_every")
        if every <= 0:
            return -1
        return window_start + int(self._rng[kind].integers(0, every))

    def _due(self, kind: str, n: int) -> bool:
        if kind in self._forced:
            self._forced.discard(kind)
            self.counts[kind + "s"] += 1
            return True
        if self._next[kind] != n:
            return False
        every = getattr(self.faults, f"{kind}_every")
        self._next[kind] = self._schedule(kind, (n // every + 1) * every)
        self.counts[kind + "s"] += 1
        return True

    def _out(self, dev: Device, raw: bytes) -> None:
        """Every line the device sends passes here (from the loop's thread)."""
        if dev is not self.device:              # a device that was reset meanwhile says nothing
            return
        n = self.counts["lines_out"]
        self.counts["lines_out"] = n + 1
        f = self.faults
        if self._due("stall", n):
            self._halt.wait(f.stall_s)
        if self._due("disconnect", n):
            self._disconnect()
            return
        if self._due("reset", n):
            self._boot()
            return
        if f.garbage_rate and self._rng["garbage"].random() < f.garbage_rate:
            self.counts["garbage"] += 1
            g = self._rng["garbage"]
            self._write(g.integers(0, 256, int(g.integers(1, 600)), dtype=np.uint8).tobytes() + b"\n")
        if f.drop_rate and self._rng["drop"].random() < f.drop_rate:
            self.counts["dropped"] += 1
            return
        if f.corrupt_rate and self._rng["corrupt"].random() < f.corrupt_rate:
            raw = self._corrupt(raw)
        self._write(raw)

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view and not self._halt.is_set() and self._master >= 0:
            try:
                k = os.write(self._master, view)
                view = view[k:]
            except (BlockingIOError, InterruptedError):
                select.select([], [self._master], [], 0.05)     # the host is not reading: wait
            except OSError:
                return

    def _disconnect(self) -> None:
        self._close_pty()
        self._halt.wait(self.faults.disconnect_s)
        if self._halt.is_set():
            return
        self._open_pty()
        self._boot()                            # USB powers the board: it restarts

