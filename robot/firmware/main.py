# irmap rig firmware for a Raspberry Pi Pico (RP2040), MicroPython 1.20 or later.
#
# The protocol is the host's own module, device.py (robot/irmap_robot/device.py, copied
# onto the board beside this file: see README.md). This file is the hardware glue only:
# the turntable's stepper and index switch, the two IR sensors on the A/D, the base's two
# stepper wheels, USB serial, and a small file that outlasts resets.
#
# Units on the wire: millidegrees, millivolts, micrometres, microradians.

import math
import os
import select
import sys
import time

import machine
import micropython

import device

# -- the board: change these to match your wiring ------------------------------------------
TABLE_STEP, TABLE_DIR, TABLE_EN = 2, 3, 4          # GP pins of the table's stepper driver
HOME_SWITCH = 5                                    # index mark: closes to GND at the home angle
IR_ADC = (26, 27)                                  # left (or the only) sensor, right sensor
N_SENSORS = 2
LEFT_STEP, LEFT_DIR, RIGHT_STEP, RIGHT_DIR, WHEELS_EN = 6, 7, 8, 9, 10
MAINTENANCE = 15                                   # held to GND at power-up: do not start (REPL stays)

TABLE_STEPS_PER_REV = 200 * 16                     # 1.8 deg motor, 1/16 microstepping, direct drive
TABLE_STEP_US = 600                                # half period of a step pulse
HOME_OFFSET_MDEG = 0                               # table angle at the index mark
SETTLE_MS = 5                                      # after a move, before sampling
ADC_MV_PER_COUNT = 3300.0 / 65535.0 * 2.0          # 3.3 V reference, a 1:2 divider before the pin
DEFAULT_SAMPLES = 16

WHEEL_STEPS_PER_REV = 200 * 8
WHEEL_RADIUS_UM = 32000                            # 64 mm wheels
TRACK_UM = 150000                                  # between the wheels
WHEEL_STEP_US = 400

SEPARATION_UM = 110000                             # between the two sensors
TABLE_OFFSET_UM = (50000, 0)                       # the table's axis in the robot frame (forward, left)
NV_FILE = "nv.txt"


class PicoRig(device.Hardware):
    n_sensors = N_SENSORS
    separation_um = SEPARATION_UM
    offset_um = TABLE_OFFSET_UM
    default_samples = DEFAULT_SAMPLES

    def __init__(self):
        Pin = machine.Pin
        self.t_step, self.t_dir = Pin(TABLE_STEP, Pin.OUT, value=0), Pin(TABLE_DIR, Pin.OUT, value=0)
        self.t_en = Pin(TABLE_EN, Pin.OUT, value=1)            # drivers enable on low
        self.home_sw = Pin(HOME_SWITCH, Pin.IN, Pin.PULL_UP)
        self.adc = [machine.ADC(p) for p in IR_ADC[:N_SENSORS]]
        self.w_step = (Pin(LEFT_STEP, Pin.OUT, value=0), Pin(RIGHT_STEP, Pin.OUT, value=0))
        self.w_dir = (Pin(LEFT_DIR, Pin.OUT, value=0), Pin(RIGHT_DIR, Pin.OUT, value=0))
        self.w_en = Pin(WHEELS_EN, Pin.OUT, value=1)
        self.steps = 0                                         # table position, in steps from home
        self.samples = DEFAULT_SAMPLES
        self.scan_start = self.scan_step = 0

    # -- the table --------------------------------------------------------------------------
    def _pulse(self, n, forward):
        self.t_dir.value(1 if forward else 0)
        for _ in range(n):
            self.t_step.value(1)
            time.sleep_us(TABLE_STEP_US)
            self.t_step.value(0)
            time.sleep_us(TABLE_STEP_US)

    def _mdeg(self, steps):
        return HOME_OFFSET_MDEG + (steps * 360000 + TABLE_STEPS_PER_REV // 2) // TABLE_STEPS_PER_REV

    def home(self):
        self.t_en.value(0)
        limit = TABLE_STEPS_PER_REV + TABLE_STEPS_PER_REV // 8
        n = 0
        while self.home_sw.value() == 1:                       # turn back until the switch closes
            self._pulse(1, False)
            n += 1
            if n > limit:
                raise device.DeviceError(device.E_MOTION, "index mark not found in one turn")
        self.steps = 0
        return self._mdeg(0)

    def move(self, angle_mdeg):
        target = ((angle_mdeg - HOME_OFFSET_MDEG) * TABLE_STEPS_PER_REV + 180000) // 360000
        d = target - self.steps
        self._pulse(abs(d), d > 0)
        self.steps = target
        return self._mdeg(target)

    # -- the sensors --------------------------------------------------------------------------
    def check_samples(self, samples):
        self.samples = samples or DEFAULT_SAMPLES

    def begin_scan(self, scan_id, start_mdeg, step_mdeg, count, samples):
        self.scan_start, self.scan_step = start_mdeg, step_mdeg

    def read(self, index):
        reached = self.move(self.scan_start + index * self.scan_step)
        time.sleep_ms(SETTLE_MS)
        n = self.samples
        means, stds = [], []
        for adc in self.adc:
            s = s2 = 0
            for _ in range(n):
                v = adc.read_u16()
                s += v
                s2 += v * v
            mean = s / n
            var = max(s2 / n - mean * mean, 0.0)
            if mean >= 65500:
                raise device.DeviceError(device.E_ADC, "sensor saturated the A/D")
            means.append(int(mean * ADC_MV_PER_COUNT + 0.5))
            stds.append(int(math.sqrt(var) * ADC_MV_PER_COUNT + 0.5))
        return reached, means, stds

    # -- the base: turn, drive straight, turn; the odometry counts the steps made ---------------
    def _wheels(self, left, right):
        """Step the wheels by (left, right) steps together; returns them."""
        self.w_en.value(0)
        self.w_dir[0].value(1 if left >= 0 else 0)
        self.w_dir[1].value(1 if right >= 0 else 0)
        a, b = abs(left), abs(right)
        n = max(a, b)
        ea = eb = 0
        for _ in range(n):                                     # Bresenham: both arrive together
            ea += a
            eb += b
            pa, pb = ea >= n, eb >= n
            if pa:
                ea -= n
                self.w_step[0].value(1)
            if pb:
                eb -= n
                self.w_step[1].value(1)
            time.sleep_us(WHEEL_STEP_US)
            self.w_step[0].value(0)
            self.w_step[1].value(0)
            time.sleep_us(WHEEL_STEP_US)
        self.w_en.value(1)
        return left, right

    def _um_per_step(self):
        return 2.0 * math.pi * WHEEL_RADIUS_UM / WHEEL_STEPS_PER_REV

    def _turn(self, dtheta_rad):
        k = int(round(dtheta_rad * TRACK_UM / 2.0 / self._um_per_step()))
        left, right = self._wheels(-k, k)
        return (right - left) * self._um_per_step() / TRACK_UM            # the turn made, rad

    def _straight(self, d_um):
        k = int(round(d_um / self._um_per_step()))
        self._wheels(k, k)
        return k * self._um_per_step()

    def drive(self, dx_um, dy_um, dtheta_urad):
        d = math.sqrt(dx_um * dx_um + dy_um * dy_um)
        a1 = math.atan2(dy_um, dx_um) if d > 0 else 0.0
        t1 = self._turn(a1)
        s = self._straight(d)
        t2 = self._turn(dtheta_urad / 1e6 - t1)
        x, y, th = s * math.cos(t1), s * math.sin(t1), t1 + t2
        return int(round(x)), int(round(y)), int(round(th * 1e6))

    # -- memory that outlasts a reset: a small file, replaced atomically ----------------------
    def nv_load(self):
        try:
            with open(NV_FILE) as f:
                v = [int(w) for w in f.read().split()]
            return v if len(v) == 5 else None
        except (OSError, ValueError):
            return None

    def nv_store(self, values):
        with open(NV_FILE + ".new", "w") as f:
            f.write(" ".join([str(int(v)) for v in values]))
        os.rename(NV_FILE + ".new", NV_FILE)


def run(hw, stdin, reader, writer, turns=-1):
    """The device loop: bytes in, lines out, one scan position per turn. ``stdin`` is polled,
    ``reader.read(1)`` gives a byte, ``writer.write`` sends; ``turns`` < 0 runs forever."""
    dev = device.Device(hw, writer.write)
    dev.boot()
    poll = select.poll()
    poll.register(stdin, select.POLLIN)
    while turns != 0:
        turns -= 1
        if poll.poll(0 if dev.busy() else 20):
            chunk = b""
            while len(chunk) < 64 and poll.poll(0):
                chunk += reader.read(1)
            dev.feed(chunk)
        if dev.busy():
            dev.step()
    return dev


def main():
    if machine.Pin(MAINTENANCE, machine.Pin.IN, machine.Pin.PULL_UP).value() == 0:
        print("irmap rig: maintenance pin low, not starting")
        return
    micropython.kbd_intr(-1)          # a corrupted byte 0x03 on the line must not stop us
    run(PicoRig(), sys.stdin, sys.stdin.buffer, sys.stdout.buffer)


if __name__ == "__main__":
    main()
