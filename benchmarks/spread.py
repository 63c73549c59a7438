"""How far single detections miss against the covariance their fit or references give: the
calibration behind the configs' ``sigma_scale``.

    python benchmarks/spread.py [--seeds 0-5] [CONFIG ...]

Runs the shipped rooms (known poses: the detections do not depend on the mapping) with the
detector's spread set to 1, and compares each detection with the truth seen from the true
pose. For each type and range band it prints the mean square of the range's and the
azimuth's error over their standard deviations: 1 where the covariance is right, so its
square root is the factor a type needs there. Then, for each type, how much of that error
successive stops share: the correlation of one feature's normalised errors from one of its
sightings to the next, over the stops that saw it (0 for independent errors; near 1, and fusing more sightings does not
shrink the error as the filter thinks it does). Detections more than 8 cm from every feature
of their type are left out (they are the precision's business, not the covariance's).
"""

import argparse
import math

import numpy as np

from irmap.detector import Spread
from irmap.measurement import point_h, wall_h
from irmap.session import build_detector, load_session, run
from irmap_robot.geometry import wrap
from irmap_robot.config import default_config_path
from irmap_robot.world import TARGET_TYPES

BANDS_M = (0.15, 0.35, 0.45, 0.55, 0.65, 0.80, 1.20)
MATCH_M = 0.08


def error(truth, pose, offset_m, d) -> tuple[int, np.ndarray] | None:
    """(index of the nearest feature of the detection's type, (2,) detection minus that
    feature's (range, azimuth) from ``pose``), or None if none is within ``MATCH_M``. A
    detection of the wrong type is left out: it is the type accuracy's business."""
    z = np.array([d.range_m, d.azimuth_rad])
    if d.type == "plane":
        expected = [wall_h(pose, (w.rho_m, w.phi_rad), offset_m) for w in truth.walls]
    else:
        expected = [point_h(pose, p.position_m, offset_m) - (p.radius_m, 0.0) if p.type == d.type else None
                    for p in truth.points]
    best = None
    for i, h in enumerate(expected):
        if h is None:                                # a feature of another type
            continue
        e = np.array([z[0] - h[0], wrap(z[1] - h[1])])
        miss = abs(e[0]) + abs(e[1]) * d.range_m
        if best is None or miss < best[0]:
            best = (miss, i, e)
    return (best[1], best[2]) if best and best[0] <= MATCH_M else None


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("configs", nargs="*", default=["room.yaml", "l_room.yaml", "corridor.yaml"])
    ap.add_argument("--seeds", default="0-5")
    args = ap.parse_args()
    lo, _, hi = args.seeds.partition("-")
    seeds = range(int(lo), int(hi or lo) + 1)
    z2 = {}                                          # (room, type) -> [(range_m, z_range^2, z_azimuth^2)]
    runs = {}                                        # (room, type, seed, feature) -> [(z_range, z_azimuth)] by stop
    for name in args.configs:
        detector = None
        for seed in seeds:
            cfg = load_session(default_config_path(name), [f"seed={seed}", "mapping.mode=known"])
            if detector is None:
                detector = build_detector(cfg)
                detector.spread = {t: Spread() for t in TARGET_TYPES}
            steps, detector = run(cfg, cfg.simulated_rig(), None, detector=detector)
            for s in steps:
                for d in s.detections:
                    if d.type not in TARGET_TYPES or not math.isfinite(d.range_m):
                        continue
                    found = error(cfg.truth, s.true_pose, cfg.table_offset_m, d)
                    if found is not None:
                        z = found[1] / np.sqrt(np.diag(d.covariance))
                        z2.setdefault((name, d.type), []).append((d.range_m, *z ** 2))
                        runs.setdefault((name, d.type, seed, found[0]), []).append(z)
        print(f"{name}: seeds {seeds.start}-{seeds.stop - 1}", flush=True)
    heads = [f"{a * 100:.0f}-{b * 100:.0f} cm" for a, b in zip(BANDS_M[:-1], BANDS_M[1:])]
    print("mean square of error / sigma (range, azimuth) and the detections counted, by range band")
    print(f"{'room':16s}{'type':10s}" + "".join(f"{h:>20s}" for h in heads))
    for (name, t), rows in sorted(z2.items(), key=lambda kv: (kv[0][0], TARGET_TYPES.index(kv[0][1]))):
        r = np.array(rows)
        cells = []
        for a, b in zip(BANDS_M[:-1], BANDS_M[1:]):
            m = (r[:, 0] >= a) & (r[:, 0] < b)
            cells.append(f"{r[m, 1].mean():6.2f} {r[m, 2].mean():6.2f} ({m.sum():3d})" if m.sum() >= 5 else "-")
        print(f"{name:16s}{t:10s}" + "".join(f"{c:>20s}" for c in cells))
    print("correlation of a feature's normalised errors from one sighting to the next (range, azimuth)")
    for name, t in sorted(z2, key=lambda k: (k[0], TARGET_TYPES.index(k[1]))):
        pairs = [(z[:-1], z[1:]) for k, v in runs.items() if k[:2] == (name, t) and len(v) > 2
                 for z in [np.array(v)]]
        if pairs:
            a, b = (np.concatenate(p) for p in zip(*pairs))
            c = [np.corrcoef(a[:, i], b[:, i])[0, 1] for i in range(2)]
            print(f"{name:16s}{t:10s}{c[0]:+6.2f} {c[1]:+6.2f}  ({len(a)} pairs)")


if __name__ == "__main__":
    main()
