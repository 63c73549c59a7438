"""Cost of fusing detections against the size of the map, in both modes, on one core.

    python benchmarks/mapping.py [--seed N]

Point landmarks on a grid; the robot stands among them and each scan fuses five detections
of landmarks in view. The cost per sighting (a scan's joint association against every
landmark of a compatible type, then the updates, divided by five) is timed with 10, 100,
200 and 1,000 landmarks in the map, for SLAM (one filter: an update touches the whole
(3 + 2n)^2 covariance, O(n^2)) and known poses (a filter per landmark), and stated as a
ratio to the 10-landmark cost of the same mode; for SLAM also a move's cost (only the pose's
rows change, O(n)) beside an update's.
"""

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"          # one core, before numpy loads

import argparse
import math
import time

import numpy as np

from irmap.mapper import Mapper, Observation
from irmap.measurement import point_h


def build(mode, n, rng):
    side = int(math.ceil(math.sqrt(n)))
    pts = np.array([(0.5 * (i % side), 0.5 * (i // side)) for i in range(n)]) + 0.3
    m = Mapper(mode, pose=(0.0, 0.0, 0.0), pose_covariance=np.diag([1e-6, 1e-6, 1e-6]), confirm_after=1,
               prune_after=None)
    r = np.diag([0.003 ** 2, math.radians(0.2) ** 2])
    for p in pts:                       # seed the map: one detection of each, from the start pose
        if mode == "known":
            m.set_pose((0.0, 0.0, 0.0))
        z = point_h(m.pose, p)
        m.update([Observation("corner", z[0], z[1], r)])
    return m, pts, r


PER_SCAN = 5


def cost(mode, n, rng, repeat=100):
    """Median seconds per sighting, and (SLAM) per move."""
    m, pts, r = build(mode, n, rng)
    assert len(m.landmarks) == n, f"{len(m.landmarks)} landmarks made of {n}"
    times, moves = [], []
    for k in range(repeat):
        pick = rng.choice(n, PER_SCAN, replace=False)
        obs = []
        for p in pts[pick]:
            z = point_h(m.pose, p) + rng.normal(0, [0.003, math.radians(0.2)])
            obs.append(Observation("corner", z[0], z[1], r))
        t0 = time.perf_counter()
        m.update(obs)
        times.append((time.perf_counter() - t0) / PER_SCAN)
        if mode == "slam":
            t0 = time.perf_counter()
            m.move((0.0, 0.0, 0.0), np.diag([1e-12, 1e-12, 1e-12]))
            moves.append(time.perf_counter() - t0)
    return float(np.median(times)), (float(np.median(moves)) if moves else None)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    print(f"cost per sighting (median of 100 scans of {PER_SCAN}), seed {args.seed}")
    print(f"{'mode':<7}{'landmarks':>10}{'us':>10}{'x (10)':>9}{'move us':>10}{'move / sighting':>17}")
    for mode in ("slam", "known"):
        base = None
        for n in (10, 100, 200, 1000):
            c, mv = cost(mode, n, rng)
            base = base or c
            extra = f"{mv * 1e6:>10.1f}{mv / c:>17.2f}" if mv is not None else ""
            print(f"{mode:<7}{n:>10}{c * 1e6:>10.1f}{c / base:>9.1f}{extra}")


if __name__ == "__main__":
    main()
