"""Simulated scans per second, per rig, on one core.

    python benchmarks/simulator.py [--repeat N]

Prints the time of one scan on paper A's grid (one sensor, -120..120 deg, 1601 positions) and
on paper B's (two sensors, -60..60 deg, 801 positions), split into the ray-traced physics and
the electronics (noise, A/D, 100-sample averaging), and the paper-B scan against its 50 ms budget.
"""

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"          # one core, before numpy loads

import argparse
import math
import time

import numpy as np

from irmap_robot.sensor import load_sensor_config
from irmap_robot.simulator import Simulator
from irmap_robot.world import TARGET_TYPES, load_targets, target_world


def best_of(fn, repeat):
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    sensor, targets = load_sensor_config(), load_targets()
    rigs = {"paper A, 1 sensor": (1, np.radians(np.linspace(-120, 120, 1601))),
            "paper B, 2 sensors": (2, np.radians(np.linspace(-60, 60, 801)))}
    print(f"rays per beam: {sensor.fan.offsets_rad.size}; samples per position: "
          f"{sensor.electronics.samples_per_position}; best of {args.repeat}")
    print(f"{'rig':<20}{'target':<10}{'physics ms':>11}{'scan ms':>9}{'scans/s':>9}")
    paper_b = []
    for label, (n, angles) in rigs.items():
        for kind in TARGET_TYPES:
            sim = Simulator(sensor, target_world(kind, 0.35, math.radians(10), targets), n, rng=0)
            physics = best_of(lambda: sim.return_power(angles), args.repeat)
            full = best_of(lambda: sim.scan(angles), args.repeat)
            if n == 2:
                paper_b.append(full)
            print(f"{label:<20}{kind:<10}{physics * 1e3:>11.1f}{full * 1e3:>9.1f}{1 / full:>9.1f}")
    worst = max(paper_b)
    print(f"paper-B scan, slowest target: {worst * 1e3:.1f} ms = {worst / 0.050:.2f} x the 50 ms budget")


if __name__ == "__main__":
    main()
