"""The rig's side of the wire protocol: one state machine for the emulator and the firmware.

This module runs unchanged on CPython (the device emulator, ``irmap_robot.emulator``) and on
MicroPython (the Raspberry Pi Pico firmware, ``robot/firmware/``), so it keeps to what both
have: no numpy, no dataclasses, no typing, no f-strings, no ``re``; integers only. The
hardware is behind a small object (see :class:`Hardware`); the emulator plugs the physics
simulator in there, the firmware the stepper, the A/D and the wheels.

The protocol is ``docs/protocol.md`` (version 2). Framing, checksum and the host's parser
are mirrored in ``irmap_robot.wire`` (which is faster on CPython and checks more); the tests
hold the two to the same bytes.

A :class:`Device` is driven by its owner's loop::

    dev = Device(hw, write)        # write(bytes) sends one line
    dev.boot()                     # the spontaneous BOOT line
    while True:
        dev.feed(bytes_received)   # whole commands are answered at once
        dev.step()                 # a running scan reads one position per call
"""

PROTOCOL_VERSION = 2
FIRMWARE_VERSION = "2.0"
MAX_LINE_BYTES = 256
SEQ_MODULO = 65536
MAX_POSITIONS = 20000          # positions in one scan
MAX_ANGLE_MDEG = 360000        # |table angle| commanded
MAX_DRIVE_UM = 10000000        # |dx|, |dy| of one DRIVE: 10 m
MAX_DRIVE_URAD = 7000000       # |dtheta| of one DRIVE: a little over 2 pi
MAX_ID = 2147483647            # scan ids and drive tokens: 1 .. 2**31 - 1
MAX_RESEND = 32                # indices in one RESEND (the line stays under 256 bytes)

# error codes (ERR <cmd_seq> <code> <text...>)
E_UNKNOWN = 1
E_ARGUMENT = 2
E_BUSY = 3
E_MOTION = 4
E_ADC = 5
E_RANGE = 6
E_NOT_HOMED = 7


def _crc_table():
    table = []
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x1021) if c & 0x8000 else (c << 1)
        table.append(c & 0xFFFF)
    return table


_CRC_TABLE = _crc_table()
try:                           # CPython's C version; MicroPython's binascii lacks it
    from binascii import crc_hqx as _crc_hqx
except ImportError:
    _crc_hqx = None


def crc16(data, crc=0xFFFF):
    """CRC-16/CCITT-FALSE (``crc16(b"123456789") == 0x29B1``)."""
    if _crc_hqx is not None:
        return _crc_hqx(data, crc)
    t = _CRC_TABLE
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ t[(crc >> 8) ^ b]
    return crc


class LineError(Exception):
    """A received line that cannot be trusted (it is counted and ignored)."""


class DeviceError(Exception):
    """A command the device refuses, or a hardware fault: becomes ``ERR <seq> <code> <text>``."""

    def __init__(self, code, text):
        Exception.__init__(self, text)
        self.code = code
        self.text = text


def _is_word(s):
    if not s:
        return False
    for ch in s:
        o = ord(ch)
        if o <= 32 or o >= 127 or ch == "*":
            return False
    return True


def encode_line(seq, verb, args):
    """``<seq> <VERB> <args...> *<crc>\\n`` as bytes; args are ints or words."""
    words = [str(seq), verb]
    for a in args:
        w = str(a)
        if not _is_word(w):
            raise ValueError("not a wire word: " + repr(a))
        words.append(w)
    body = (" ".join(words) + " ").encode()
    raw = body + b"*" + ("%04X" % crc16(body)).encode() + b"\n"
    if len(raw) > MAX_LINE_BYTES:
        raise ValueError("line too long")
    return raw


def _is_verb(w):
    n = len(w)
    if n and w[n - 1] == "?":
        n -= 1
    if n == 0:
        return False
    for i in range(n):
        if not ("A" <= w[i] <= "Z"):
            return False
    return True


def parse_line(raw):
    """(seq, verb, [args]) of one line (newline optional); raises :class:`LineError`."""
    if len(raw) > MAX_LINE_BYTES:
        raise LineError("oversized")
    end = len(raw)
    while end and raw[end - 1] in (10, 13):
        end -= 1
    for i in range(end):
        if raw[i] < 32 or raw[i] >= 127:
            raise LineError("not printable ASCII")
    if end < 7 or raw[end - 6] != 32 or raw[end - 5] != 42:      # " *XXXX"
        raise LineError("no checksum")
    hexd = raw[end - 4:end]
    for b in hexd:
        if not (48 <= b <= 57 or 65 <= b <= 70):
            raise LineError("checksum not upper-case hex")
    if crc16(raw[:end - 5]) != int(hexd.decode(), 16):
        raise LineError("checksum mismatch")
    words = raw[:end - 6].decode().split(" ")
    if len(words) < 2 or not words[0].isdigit() or not _is_verb(words[1]):
        raise LineError("no sequence number and verb")
    for w in words:
        if not w:
            raise LineError("empty word")
    seq = int(words[0])
    if seq >= SEQ_MODULO:
        raise LineError("sequence number out of range")
    return seq, words[1], words[2:]


def _ints(args, n, what):
    if len(args) != n:
        raise DeviceError(E_ARGUMENT, what + " takes " + str(n) + " integers, got " + str(len(args)))
    out = []
    for a in args:
        s = a[1:] if a[:1] == "-" else a
        if not s.isdigit():
            raise DeviceError(E_ARGUMENT, what + " argument " + a + " is not an integer")
        out.append(int(a))
    return out


def _within(v, lo, hi, name):
    if v < lo or v > hi:
        raise DeviceError(E_RANGE, name + " " + str(v) + " outside " + str(lo) + ".." + str(hi))


class Hardware:
    """What :class:`Device` needs from the board (override every method).

    Units are the wire's: millidegrees, millivolts, micrometres, microradians.
    ``n_sensors``, ``separation_um``, ``offset_um = (forward, left)`` and
    ``default_samples`` are attributes. Methods raise :class:`DeviceError` (code
    ``E_MOTION`` or ``E_ADC``) on a hardware fault.
    """

    n_sensors = 1
    separation_um = 0
    offset_um = (0, 0)
    default_samples = 1

    def home(self):
        """Find the index mark; return the table angle reached (mdeg)."""
        raise NotImplementedError

    def move(self, angle_mdeg):
        """Move the table; return the angle reached (mdeg)."""
        raise NotImplementedError

    def check_samples(self, samples):
        """Raise DeviceError if ``samples`` per position cannot be done (0 = the default)."""

    def begin_scan(self, scan_id, start_mdeg, step_mdeg, count, samples):
        """A new scan starts (a resumed one does not call this again unless the device reset)."""

    def read(self, index):
        """Go to position ``index`` of the current scan and read it: (reached_mdeg, [mean_mV]
        per sensor, [std_mV] per sensor)."""
        raise NotImplementedError

    def drive(self, dx_um, dy_um, dtheta_urad):
        """Drive the base by the increment (robot frame); return the odometry's measurement."""
        raise NotImplementedError

    def nv_load(self):
        """[last_drive_token, odx, ody, odth, last_scan_id] kept across resets, or None."""
        return None

    def nv_store(self, values):
        """Keep ``values`` (five integers) across a reset of the device."""


class Device:
    """The protocol state machine of the rig's microcontroller.

    Parameters
    ----------
    hw : a :class:`Hardware`
    write : callable taking one encoded line (bytes)
    """

    def __init__(self, hw, write):
        self.hw = hw
        self.write = write
        self.seq = 0
        self._rx = b""
        self._discarding = False
        self.homed = False
        self.angle_mdeg = 0
        self.samples = 0
        self.mask = (1 << hw.n_sensors) - 1
        self.scan = None            # [cmd_seq, scan_id, index list or None, next, end, sent]
        self._scan_params = None    # [start, step, count] of scan nv[4], if begun since boot
        self.bad_lines = 0
        self.lost_lines = 0
        self._host_seq = -1
        nv = hw.nv_load()
        self.nv = list(nv) if nv else [0, 0, 0, 0, 0]
        self._handlers = {"ID?": self._id, "CFG": self._cfg, "HOME": self._home, "MOVE": self._move,
                          "SCAN": self._scan, "RESEND": self._resend, "DRIVE": self._drive,
                          "STATUS?": self._status,
                          "STOP": self._stop}

    # -- output ---------------------------------------------------------------------------
    def send(self, verb, args):
        self.write(encode_line(self.seq, verb, args))
        self.seq = (self.seq + 1) % SEQ_MODULO

    def boot(self):
        """The line a device sends once after power-up or reset."""
        self.send("BOOT", [FIRMWARE_VERSION, PROTOCOL_VERSION])

    # -- input ----------------------------------------------------------------------------
    def feed(self, data):
        """Bytes from the host; every complete line is checked and acted on."""
        buf = self._rx + bytes(data)
        while True:
            nl = buf.find(b"\n")
            if nl < 0:
                break
            line = buf[:nl + 1]
            buf = buf[nl + 1:]
            if self._discarding:
                self._discarding = False
                self.bad_lines += 1
                continue
            self.feed_line(line)
        if len(buf) >= MAX_LINE_BYTES:      # no newline in sight: drop up to the next one
            self._discarding = True
            buf = b""
        self._rx = buf

    def feed_line(self, raw):
        try:
            seq, verb, args = parse_line(raw)
        except LineError:
            self.bad_lines += 1
            return
        if self._host_seq >= 0:
            gap = (seq - self._host_seq) % SEQ_MODULO
            if 0 < gap < SEQ_MODULO // 2:
                self.lost_lines += gap - 1
        self._host_seq = seq
        self.handle(seq, verb, args)

    def handle(self, seq, verb, args):
        """Act on one checked command; every command gets one final reply (a SCAN's comes
        after its readings, from :meth:`step`)."""
        fn = self._handlers.get(verb)
        try:
            if fn is None:
                raise DeviceError(E_UNKNOWN, "unknown command " + verb)
            if verb not in ("ID?", "STATUS?"):
                self.scan = None                 # any other command ends a running scan
            reply = fn(seq, args)
        except DeviceError as exc:
            self.send("ERR", [seq, exc.code] + exc.text.split(" "))
            return
        if reply is not None:
            self.send(reply[0], [seq] + reply[1:])

    # -- commands -------------------------------------------------------------------------
    def _id(self, seq, args):
        _ints(args, 0, "ID?")
        hw = self.hw
        return ["ID", "IRMAP-RIG", FIRMWARE_VERSION, PROTOCOL_VERSION, hw.n_sensors, hw.separation_um,
                hw.offset_um[0], hw.offset_um[1]]

    def _status(self, seq, args):
        _ints(args, 0, "STATUS?")
        state = "SCANNING" if self.scan is not None else "IDLE"
        return ["STATUS", state, self.angle_mdeg, 1 if self.homed else 0, self.nv[0], self.nv[4],
                self.bad_lines, self.lost_lines]

    def _cfg(self, seq, args):
        samples, mask = _ints(args, 2, "CFG")
        _within(samples, 0, 1000, "samples")
        _within(mask, 1, (1 << self.hw.n_sensors) - 1, "channel mask")
        self.hw.check_samples(samples)
        self.samples, self.mask = samples, mask
        return ["OK"]

    def _home(self, seq, args):
        _ints(args, 0, "HOME")
        self.angle_mdeg = self.hw.home()
        self.homed = True
        return ["OK", self.angle_mdeg]

    def _move(self, seq, args):
        (angle,) = _ints(args, 1, "MOVE")
        _within(angle, -MAX_ANGLE_MDEG, MAX_ANGLE_MDEG, "angle")
        if not self.homed:
            raise DeviceError(E_NOT_HOMED, "table not homed")
        self.angle_mdeg = self.hw.move(angle)
        return ["OK", self.angle_mdeg]

    def _scan(self, seq, args):
        scan_id, start, step, count, first, stop = _ints(args, 6, "SCAN")
        _within(scan_id, 1, MAX_ID, "scan id")
        _within(count, 1, MAX_POSITIONS, "count")
        _within(first, 0, count - 1, "from index")
        _within(stop, first + 1, count, "to index")
        if step == 0:
            raise DeviceError(E_ARGUMENT, "step is 0")
        _within(start, -MAX_ANGLE_MDEG, MAX_ANGLE_MDEG, "start angle")
        _within(start + step * (count - 1), -MAX_ANGLE_MDEG, MAX_ANGLE_MDEG, "last angle")
        if not self.homed:
            raise DeviceError(E_NOT_HOMED, "table not homed")
        params = [start, step, count]
        if scan_id != self.nv[4] or self._scan_params != params:
            if scan_id == self.nv[4] and self._scan_params is not None:
                raise DeviceError(E_ARGUMENT, "scan id " + str(scan_id) + " reused with other angles")
            self.hw.begin_scan(scan_id, start, step, count, self.samples)
            self._scan_params = params
            self.nv[4] = scan_id
            self.hw.nv_store(self.nv)
        self.scan = [seq, scan_id, None, first, stop, 0]
        return None

    def _resend(self, seq, args):
        if len(args) < 2 or len(args) > MAX_RESEND + 1:
            raise DeviceError(E_ARGUMENT, "RESEND takes a scan id and 1 to " + str(MAX_RESEND) + " indices")
        nums = _ints(args, len(args), "RESEND")
        scan_id, indices = nums[0], nums[1:]
        if scan_id != self.nv[4] or self._scan_params is None:
            raise DeviceError(E_RANGE, "scan " + str(scan_id) + " is not the current scan")
        for i in indices:
            _within(i, 0, self._scan_params[2] - 1, "index")
        if not self.homed:
            raise DeviceError(E_NOT_HOMED, "table not homed")
        self.scan = [seq, scan_id, indices, 0, len(indices), 0]
        return None

    def _drive(self, seq, args):
        token, dx, dy, dth = _ints(args, 4, "DRIVE")
        _within(token, 1, MAX_ID, "token")
        _within(dx, -MAX_DRIVE_UM, MAX_DRIVE_UM, "dx")
        _within(dy, -MAX_DRIVE_UM, MAX_DRIVE_UM, "dy")
        _within(dth, -MAX_DRIVE_URAD, MAX_DRIVE_URAD, "dtheta")
        if token != self.nv[0]:                 # a new move; a repeated token gets the stored reply
            odo = self.hw.drive(dx, dy, dth)
            self.nv = [token, int(odo[0]), int(odo[1]), int(odo[2]), self.nv[4]]
            self.hw.nv_store(self.nv)
        return ["OK", token, self.nv[1], self.nv[2], self.nv[3]]

    def _stop(self, seq, args):
        _ints(args, 0, "STOP")
        return ["OK"]

    # -- the scan, one position at a time -------------------------------------------------
    def busy(self):
        return self.scan is not None

    def step(self):
        """Read the next position of a running scan and send its ``R`` line (and the final
        ``OK`` after the last one). Returns True while the scan goes on."""
        s = self.scan
        if s is None:
            return False
        cmd_seq, scan_id = s[0], s[1]
        index = s[3] if s[2] is None else s[2][s[3]]
        try:
            reached, means, stds = self.hw.read(index)
        except DeviceError as exc:
            self.scan = None
            self.send("ERR", [cmd_seq, exc.code] + exc.text.split(" "))
            return False
        self.angle_mdeg = reached
        values = [scan_id, index, reached]
        for part in (means, stds):
            for k in range(self.hw.n_sensors):
                if self.mask >> k & 1:
                    values.append(int(part[k]))
        self.send("R", values)
        s[3] += 1
        s[5] += 1
        if s[3] >= s[4]:
            self.scan = None
            self.send("OK", [cmd_seq, scan_id, s[5]])
            return False
        return True
