"""Two robots in one map against one robot: ``configs/two_robots.yaml`` (room.yaml's room, two
robots, one start and trajectory each) and ``configs/room.yaml`` (one robot), same seeds.

    python benchmarks/two_robots.py [--seeds 0-19] [--workers 2] [--rig NAME] [--json OUT.json]

For each seed both sessions run on the simulated rig: the built-in one, or with ``--rig`` a
foreign rig of ``configs/rigs/`` (``benchmarks/rigs.py``'s matrix), calibrated the way a user
would and mapped with those references and the shipped settings. The metrics are those of
``metrics.json`` (recall of the features in reach, precision, type accuracy, point RMS, wall
rho and phi errors, final pose error: the worst robot's in the two-robot session, and the
mean pose error over the session). Prints a row per seed, the means, and in how many seeds
the two robots' figure is at least as good as one robot's.

Target (issue 16): two robots' recall, precision and errors at least as good as one robot's.
"""

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse
import json
import multiprocessing
import sys
import time
from pathlib import Path

import numpy as np

from irmap_robot.config import default_config_path

CONFIGS = {"one": "room.yaml", "two": "two_robots.yaml"}
# metrics.json key, whether larger is better, format, column label
FIGURES = (("recall", True, ".3f", "recall"), ("precision", True, ".3f", "precision"),
           ("type_accuracy", True, ".3f", "types"), ("point_rmse_cm", False, ".2f", "points cm"),
           ("wall_rho_mae_cm", False, ".2f", "rho cm"), ("wall_phi_mae_deg", False, ".3f", "phi deg"),
           ("final_pose_error_cm", False, ".2f", "final pose cm"), ("mean_pose_error_cm", False, ".2f", "mean pose cm"))


def _one(task):
    """(which, seed, rig overrides, references) -> (which, seed, metrics, stops, seconds)."""
    from irmap.config import load_session
    from irmap.session import run, session_metrics

    which, seed, sets, refs = task
    cfg = load_session(default_config_path(CONFIGS[which]), [f"seed={seed}", *sets], refs=refs or None)
    t0 = time.perf_counter()
    steps, detector = run(cfg, cfg.simulated_rig(), None)
    return which, seed, session_metrics(cfg, detector, steps), len(steps), time.perf_counter() - t0


def _seeds(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def _at_least_as_good(two, one, larger_is_better: bool) -> bool:
    if two is None or one is None:
        return two is None and one is None
    return two >= one - 1e-12 if larger_is_better else two <= one + 1e-12


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-19")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rig", default="default", help="a rig of configs/rigs/ (or default, the built-in one)")
    ap.add_argument("--data", default="data/rigs", help="where the rigs' references are kept")
    ap.add_argument("--json", metavar="OUT", help="write every run's metrics here")
    args = ap.parse_args(argv)
    seeds = _seeds(args.seeds)
    sys.path.insert(0, str(Path(__file__).parent))
    from rigs import on_rig

    sets, refs = on_rig(args.rig, args.data)
    tasks = [(which, s, sets, refs) for s in seeds for which in CONFIGS]
    runs: dict = {}
    t0 = time.perf_counter()
    with multiprocessing.get_context("forkserver").Pool(args.workers) as pool:
        for k, (which, seed, m, stops, sec) in enumerate(pool.imap_unordered(_one, tasks), start=1):
            runs[(which, seed)] = m | {"stops": stops}
            print(f"[{k}/{len(tasks)}] {which} robot(s), seed {seed}: {stops} stops, {sec:.0f} s", file=sys.stderr)
    print(f"configs/room.yaml (one robot) against configs/two_robots.yaml (two robots), rig {args.rig}, "
          f"seeds {seeds[0]}-{seeds[-1]}")
    head = "".join(f"{label:>14}" for *_, label in FIGURES)
    print(f"{'seed':>5} {'robots':>6}{head}")
    for seed in seeds:
        for which in CONFIGS:
            m = runs[(which, seed)]
            cells = "".join(f"{'n/a' if m.get(n) is None else format(m[n], f):>14}" for n, _, f, _ in FIGURES)
            print(f"{seed:>5} {which:>6}{cells}")
    print("means (two-robot final pose: the worst robot's)")
    for which in CONFIGS:
        cells = []
        for n, _, f, _ in FIGURES:
            v = [runs[(which, s)][n] for s in seeds if runs[(which, s)].get(n) is not None]
            cells.append(f"{format(float(np.mean(v)), f) if v else 'n/a':>14}")
        print(f"{'all':>5} {which:>6}{''.join(cells)}")
    good = "".join(f"{sum(_at_least_as_good(runs[('two', s)].get(n), runs[('one', s)].get(n), up) for s in seeds):>11d}/{len(seeds):<2d}"
                   for n, up, _, _ in FIGURES)
    print(f"{'seeds':>5} {'two ok':>6}{good}   (two robots at least as good as one)")
    print(f"{len(tasks)} runs in {time.perf_counter() - t0:.0f} s on {args.workers} workers")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({f"{w}/{s}": m for (w, s), m in runs.items()}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
