"""Soak test of the serial rig: a long session through the device emulator on a faulty line,
compared scan by scan with the fault-free simulated rig of the same seed.

    python benchmarks/soak.py [--scans 500] [--seed 0] [--stall-s 2] [--world room|plane]

By default: 500 scans of -60..60 deg in 0.3 deg steps (401 positions, two sensors) in the
room of configs/room.yaml, each followed by a drive; 5 % of lines corrupted and 1 % dropped
in both directions, 0.2 % preceded by garbage, three 2 s stalls, three device resets and
three disconnects (1 s each) spread over the session. Prints the time taken and the
driver's and the emulator's counts; exits 1 if any scan, odometry reading or the final
pose differs from the fault-free run (nothing lost, nothing repeated, no move made twice).
"""

import argparse
import math
import sys
import time

import numpy as np

from irmap.configs import __file__ as _configs
from irmap_robot.driver import SerialRig
from irmap_robot.emulator import Emulator, Faults
from irmap_robot.rig import OdometryNoise, SimulatedRig
from irmap_robot.sensor import load_sensor_config
from irmap_robot.world import load_targets, load_world, target_world

SCAN = (-60000, 300, 401)
NOISE = OdometryNoise(0.02, 0.01, 0.02, math.radians(1.0))


def plan(n, seed):
    """A wander around the room's middle: forward 2-6 cm, turning up to 40 deg, pulled back
    towards (2.0, 1.5) m so the robot stays inside."""
    rng = np.random.default_rng([seed, 99])
    return [(float(rng.uniform(0.02, 0.06)), 0.0, float(rng.uniform(-0.7, 0.7))) for _ in range(n)]


def run(scans=500, seed=0, stall_s=2.0, world="room", disconnect_s=1.0, events=3, quiet=False):
    sensor = load_sensor_config()
    w = load_world(_configs.replace("__init__.py", "room.yaml")) if world == "room" else \
        target_world("plane", 0.4, 0.2, load_targets())
    start = (2.0, 1.5, 0.0) if world == "room" else (0.0, 0.0, 0.0)

    def make():
        return SimulatedRig(w, sensor, 2, start, (0.05, 0.0), NOISE, seed)

    reference = make()
    faults = Faults(corrupt_rate=0.05, drop_rate=0.01, garbage_rate=0.002, stall_s=stall_s,
                    disconnect_s=disconnect_s)
    moves = plan(scans, seed)
    at = {int(scans * (k + 1) / (events + 1)) for k in range(events)}
    mismatches = []
    t0 = time.perf_counter()
    with Emulator(make, faults, seed=seed) as emu:
        with SerialRig(emu.port, timeout_s=0.3, motion_timeout_s=0.3, retries=10, reconnect_s=10.0) as rig:
            for k in range(scans):
                if k in at:                                  # a stall, a reset and a disconnect, apart
                    emu.inject("stall")
                if k - 3 in at:
                    emu.inject("reset")
                if k - 6 in at:
                    emu.inject("disconnect")
                a, b = rig.scan(*SCAN), reference.scan(*SCAN)
                if not (np.array_equal(a.intensity_v, b.intensity_v) and np.array_equal(a.intensity_std_v, b.intensity_std_v)
                        and np.array_equal(a.table_angle_rad, b.table_angle_rad)):
                    mismatches.append(f"scan {k}")
                oa, ob = rig.drive(moves[k]), reference.drive(moves[k])
                if not np.array_equal(oa, ob):
                    mismatches.append(f"odometry {k}")
                if not quiet and (k + 1) % 50 == 0:
                    print(f"  {k + 1} scans, {time.perf_counter() - t0:.1f} s, {rig.stats}", flush=True)
            stats = dict(rig.stats)
        if not np.array_equal(emu.hardware.rig.true_pose, reference.true_pose):
            mismatches.append("final pose (a move was made twice or lost)")
        counts = dict(emu.counts)
    return time.perf_counter() - t0, stats, counts, mismatches


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scans", type=int, default=500)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--stall-s", type=float, default=2.0)
    p.add_argument("--world", choices=("room", "plane"), default="room")
    args = p.parse_args(argv)
    elapsed, stats, counts, bad = run(args.scans, args.seed, args.stall_s, args.world)
    print(f"{args.scans} scans ({SCAN[2]} positions, 2 sensors, world {args.world}, seed {args.seed}) "
          f"in {elapsed:.1f} s ({elapsed / args.scans * 1000:.0f} ms a scan)")
    print("  injected: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    print("  driver:   " + ", ".join(f"{k} {v}" for k, v in stats.items()))
    if bad:
        print(f"MISMATCH with the fault-free run: {len(bad)} ({', '.join(bad[:10])})")
        return 1
    print("every scan, odometry reading and the final pose equal the fault-free run")
    return 0


if __name__ == "__main__":
    sys.exit(main())
