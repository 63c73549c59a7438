"""The mapping targets on the shipped rooms over several seeds: recall, precision, type
accuracy, errors, final pose error, and fused against single-scan errors.

    python benchmarks/rooms.py [--seeds 0-19] [--mode slam|known] [CONFIG ...]

CONFIG: a shipped room's name (``room.yaml``, the default three) or a path to a config
(``configs/room.yaml``); one that cannot be read ends with one line. Each run is ``irmap
run`` without its output files. Prints one row per room (means over the
seeds, and the worst recall and final pose error) and the seeds used.
"""

import argparse
import json
import math
import os
import sys
import time

import numpy as np

from irmap_robot.config import ConfigError, default_config_path
from irmap.session import load_session, run, session_metrics


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("configs", nargs="*", default=["room.yaml", "l_room.yaml", "corridor.yaml"])
    ap.add_argument("--seeds", default="0-4")
    ap.add_argument("--mode", default="slam", choices=("slam", "known"))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    lo, _, hi = args.seeds.partition("-")
    seeds = list(range(int(lo), int(hi or lo) + 1))
    rows = {}
    for name in args.configs:
        # a path as given (configs/room.yaml), or a shipped config's name (room.yaml)
        path = name if "/" in name or os.path.exists(name) else default_config_path(name)
        try:
            load_session(path)
        except ConfigError as e:
            sys.exit(f"rooms.py: {e}")
        runs = []
        detector = None
        for seed in seeds:
            cfg = load_session(path, [f"seed={seed}", f"mapping.mode={args.mode}"])
            t0 = time.perf_counter()
            steps, detector = run(cfg, cfg.simulated_rig(), None, detector=detector)
            m = session_metrics(cfg, detector, steps)
            m["seconds"] = time.perf_counter() - t0
            runs.append(m)
            print(f"{name} seed {seed}: recall {m['recall']:.3f} precision {m['precision']:.3f} "
                  f"final pose {m['final_pose_error_cm']:.2f} cm ({m['seconds']:.1f} s)", file=sys.stderr)
        rows[name] = runs
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    print(f"mode {args.mode}, seeds {seeds[0]}-{seeds[-1]}: means (worst)")
    print(f"{'room':<15}{'recall':>14}{'precision':>10}{'types':>7}{'points cm':>22}{'wall rho cm':>22}"
          f"{'phi deg':>8}{'final pose cm':>16}{'NEES':>7}{'lm NEES':>9}")
    for name, runs in rows.items():
        def mean(k):
            v = [r[k] for r in runs if r.get(k) is not None]
            return float(np.mean(v)) if v else math.nan

        print(f"{name:<15}{mean('recall') * 100:>7.1f} ({min(r['recall'] for r in runs) * 100:>4.0f})"
              f"{mean('precision') * 100:>10.1f}{mean('type_accuracy') * 100:>7.1f}"
              f"{mean('point_rmse_cm'):>6.2f} / {mean('single_point_rmse_cm'):.2f} / {mean('single_true_pose_point_rmse_cm'):.2f}"
              f"{mean('wall_rho_mae_cm'):>6.2f} / {mean('single_wall_rho_mae_cm'):.2f} / {mean('single_true_pose_wall_rho_mae_cm'):.2f}"
              f"{mean('wall_phi_mae_deg'):>8.2f}"
              f"{mean('final_pose_error_cm'):>8.2f} ({max(r['final_pose_error_cm'] for r in runs):>5.2f})"
              f"{mean('pose_nees_mean'):>7.2f}{mean('landmark_nees_mean'):>9.2f}")
    print("points and walls: fused / single scans placed with the mapper's poses / with the true poses")
    from scipy.stats import chi2

    n = len(seeds)
    lo, hi = chi2.ppf([0.025, 0.975], 2 * n) / n
    print(f"95 % band of a 2-dof NEES averaged over {n} Monte Carlo runs: [{lo:.2f}, {hi:.2f}]; "
          f"3-dof (pose): [{chi2.ppf(0.025, 3 * n) / n:.2f}, {chi2.ppf(0.975, 3 * n) / n:.2f}]")


if __name__ == "__main__":
    main()
