"""Rerun logging speed of a mapping session: steps per second headless and saving an .rrd.

    python benchmarks/rerun_log.py [--steps 1000] [--positions 1200] [--landmarks 30]
                                   [--flush-every 10] [--keep PATH]

Builds synthetic steps first (two-sensor scans of ``--positions`` table positions, a map of
about ``--landmarks`` landmarks with covariances, five detections, NIS and NEES), so mapping
is excluded, then times :class:`irmap.viewer.SessionView` logging them twice: headless (every
archetype serialised, then dropped: the cost of the logging calls alone) and saving an
.rrd (the file closed and its footer written inside the timing). Prints steps/s of each and
the file's size per step. The target is >= 50 steps/s saving an .rrd.
"""

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"          # one core, before numpy loads

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from irmap.mapper import LandmarkEstimate
from irmap.session import MappedDetection, Step
from irmap.viewer import SessionView, open_recording
from irmap_robot.simulator import ScanReading

TABLE_OFFSET_M = (0.05, 0.0)


def synthetic_map(n_landmarks: int, rng: np.random.Generator) -> list[LandmarkEstimate]:
    """About n_landmarks landmarks in a 6 m x 4 m area: a quarter walls, the rest points by type."""
    out = []
    kinds = ["plane", "corner", "edge", "cylinder"]
    for i in range(n_landmarks):
        kind = kinds[i % 4]
        a = rng.normal(size=(2, 2)) * 0.02
        cov = a @ a.T + np.eye(2) * 1e-4
        if kind == "plane":
            mean = np.array([rng.uniform(0.5, 3.0), rng.uniform(-math.pi, math.pi)])
            lo = rng.uniform(-1.5, 0.0)
            out.append(LandmarkEstimate(i, kind, mean, cov, 5, True, (lo, lo + rng.uniform(0.3, 2.0))))
        else:
            out.append(LandmarkEstimate(i, kind, rng.uniform([-3, -2], [3, 2]), cov, 5, i % 7 != 0))
    return out


def synthetic_steps(n_steps: int, positions: int, n_landmarks: int, seed: int = 0) -> list[Step]:
    rng = np.random.default_rng(seed)
    lms = synthetic_map(n_landmarks, rng)
    angles = np.radians(np.linspace(-180.0, 180.0, positions, endpoint=False))
    steps = []
    for k in range(n_steps):
        t = 2 * math.pi * k / n_steps
        pose = np.array([2.0 * math.cos(t), 1.3 * math.sin(t), t + math.pi / 2])
        peaks = rng.uniform(-math.pi, math.pi, 5)
        inten = sum(rng.uniform(1, 8) * np.exp(-(angles - p) ** 2 / 0.01) for p in peaks)
        inten = np.stack([inten, np.roll(inten, 3)]) + rng.normal(0, 0.02, (2, positions))
        dets = [MappedDetection(lms[j].type if lms[j].type != "plane" else "plane", float(rng.uniform(0.2, 1.5)),
                                float(p), np.diag([1e-5, 1e-4]), np.full(4, 0.25), int(j),
                                pose[:2] + rng.normal(0, 1, 2))
                for j, p in zip(rng.integers(0, len(lms), 5), peaks)]
        grown = max(4, n_landmarks * (k + 1) // max(n_steps // 3, 1))      # the map fills up over a third
        steps.append(Step(index=k, time_s=2.5 * k, odometry=np.array([0.05, 0.0, 0.02]), pose=pose,
                          pose_covariance=np.diag([1e-4, 2e-4, 1e-4]), true_pose=pose + rng.normal(0, 0.01, 3),
                          scan=ScanReading(angles, inten, np.full_like(inten, 0.01)), detections=dets,
                          landmarks=lms[:min(grown, n_landmarks)], nis=list(rng.chisquare(2, 5)),
                          nees=float(rng.chisquare(3))))
    return steps


def time_logging(steps: list[Step], flush_every: int, save: Path | None) -> float:
    t0 = time.perf_counter()
    rec = open_recording("irmap-benchmark", recording_id="bench", save=save, headless=save is None)
    view = SessionView(rec, TABLE_OFFSET_M, flush_every=flush_every)
    for step in steps:
        view.log_step(step)
    rec.flush()
    rec.disconnect()
    return time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--positions", type=int, default=1200)
    ap.add_argument("--landmarks", type=int, default=30)
    ap.add_argument("--flush-every", type=int, default=10)
    ap.add_argument("--keep", type=Path, default=None, help="write the .rrd here instead of a temporary folder")
    args = ap.parse_args()
    t0 = time.perf_counter()
    steps = synthetic_steps(args.steps, args.positions, args.landmarks)
    print(f"{args.steps} synthetic steps: 2 x {args.positions} positions, up to {args.landmarks} landmarks, "
          f"5 detections each; built in {time.perf_counter() - t0:.1f} s (not timed below)")
    time_logging(steps[:20], args.flush_every, None)              # warm up (first archetype conversions)
    headless = time_logging(steps, args.flush_every, None)
    with tempfile.TemporaryDirectory() as tmp:
        path = args.keep or Path(tmp) / "bench.rrd"
        saved = time_logging(steps, args.flush_every, path)
        size = path.stat().st_size
    print(f"{'sink':<22}{'s':>8}{'steps/s':>10}")
    print(f"{'headless (no sink)':<22}{headless:>8.2f}{args.steps / headless:>10.0f}")
    print(f"{'save .rrd':<22}{saved:>8.2f}{args.steps / saved:>10.0f}")
    print(f".rrd: {size / 1e6:.1f} MB, {size / args.steps / 1e3:.1f} kB per step (flush every {args.flush_every})")
    print(f"target >= 50 steps/s saving: {'met' if args.steps / saved >= 50 else 'NOT met'}")


if __name__ == "__main__":
    main()
