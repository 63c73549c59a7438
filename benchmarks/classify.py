"""Classification speed on paper-B scans, on one core; and the cost of denser references.

    python benchmarks/classify.py [--seed N] [--protocol paper-b|paper-b-hard]

Scans per second for each method on paper B's 160 test scans (801 positions, two sensors),
and each method's cost with references every 0.5 cm against every 2.5 cm (paper A: the cost
should not grow with the number of references), as a ratio measured in the same process.
"""

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"          # one core, before numpy loads

import argparse
import time

from irmap.classify import METHODS, Classifier
from irmap.protocol import Lab


def rate(clf, tests, repeat=9):
    clf.classify(tests)                                      # warm caches (grid, spectra)
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        clf.classify(tests)
        best = min(best, time.perf_counter() - t0)
    return tests.n_scans / best


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--protocol", choices=("paper-b", "paper-b-hard"), default="paper-b")
    args = ap.parse_args()
    lab = Lab()
    tests = lab.test_set(args.protocol, args.seed)
    coarse, fine = lab.references(2, args.seed), lab.references(2, args.seed, step_m=0.005)
    print(f"{args.protocol} scans: {tests.n_scans} x {tests.n_sensors} sensors x {tests.scan_angle_rad.size} positions; "
          f"references: {coarse.n_scans} (2.5 cm) and {fine.n_scans} (0.5 cm); seed {args.seed}")
    print(f"{'method':<10}{'scans/s':>10}{'scans/s 0.5 cm':>16}{'cost ratio':>12}")
    for m in METHODS:
        r1 = rate(Classifier(coarse, m, calibrated=False), tests)
        r2 = rate(Classifier(fine, m, calibrated=False), tests)
        print(f"{m:<10}{r1:>10.0f}{r2:>16.0f}{r1 / r2:>12.2f}")


if __name__ == "__main__":
    main()
