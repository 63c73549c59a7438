"""Localisation in a saved map: tracking, a start far off, and a kidnapped robot.

    python benchmarks/localise.py [--config room.yaml] [--seeds 0-4] [--rig NAME] [--json PATH]

With ``--rig``, a foreign rig of ``configs/rigs/`` (``benchmarks/rigs.py``'s matrix),
calibrated the way a user would, maps and localises with those references.

For each seed: a SLAM session of the room (seed s) makes the map; a second session (seed
s + 500: other sensor and odometry noise) localises in it (``mapping.mode: localize``):

- tracking: started where it is; the mean position error over the session;
- started far off: the mapper told a start 1 m and 90 deg away from the truth; the stop at
  which it is relocalised, and the mean error after;
- kidnapped: at the middle stop the robot is carried about 1 m and turned about 90 deg, the
  odometry not told: put down on a later pose of its own path (the one nearest 1 m and
  90 deg away), from which it drives on as planned. The stops until it is relocalised
  (target: at most 5), and the error at the end. The middle stop is the same spot for every
  seed, and from where it is put down the robot sees one wall for ten stops, which no
  search can place: so a second kidnap, at a stop drawn for each seed (its own generator,
  seeded with the seed) in the second quarter of the session (so that a spot 1 m off with
  25 stops of the path after it is still to come). For both, the stops until it is
  relocalised are also counted as "seeing" stops: those whose scan has two or more
  detections to map (a scan of one wall or none tells no pose).

Targets (issue 16): mean pose error at most 1 cm; relocalised within 5 stops of a kidnap.
"""

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse
import dataclasses
import json
import math
import sys

import numpy as np
from irmap.config import load_session
from irmap.session import Session, one_blas_thread, plan, run
from irmap_robot.config import default_config_path
from irmap_robot.geometry import compose


def carried(poses, k, after=25):
    """The stop j > k whose planned pose is nearest 1 m and 90 deg away from stop k's, with
    ``after`` stops of the path still to come after it."""
    def cost(j):
        d = float(np.hypot(*(poses[j][:2] - poses[k][:2])))
        turn = abs(math.degrees(math.atan2(math.sin(poses[j][2] - poses[k][2]), math.cos(poses[j][2] - poses[k][2]))))
        return abs(d - 1.0) + abs(turn - 90.0) / 90.0

    return min(range(k + 2, max(len(poses) - after, k + 3)), key=cost)


def localise(cfg, detector, saved, start_guess=None, kidnap_at=None, after=25):
    """One localisation session; returns (position errors (n,), relocalised stops, lost at
    end, whether each stop's scan had two or more detections (n,)); with ``kidnap_at``,
    ``after`` stops follow the kidnap."""
    cfg = dataclasses.replace(cfg, mode="localize", saved_map=tuple(saved))
    rig = cfg.simulated_rig()
    guess = cfg if start_guess is None else dataclasses.replace(cfg, start_pose=start_guess)
    session = Session(guess, detector)
    moves = plan(cfg)
    spot = None
    if kidnap_at is not None:
        poses = [cfg.start_pose]
        for u in moves:
            poses.append(compose(poses[-1], u))
        j = carried(poses, kidnap_at, after)
        spot = poses[j]
        moves = moves[:kidnap_at] + moves[j:j + after]
    sp = cfg.scan
    errors, found, seeing = [], [], []
    with one_blas_thread():
        for k in range(len(moves) + 1):
            odo = np.zeros(3) if k == 0 else rig.drive(moves[k - 1])
            if k == kidnap_at:
                rig.true_pose = spot.copy()
            step = session.step(odo, rig.scan(sp.start_mdeg, sp.step_mdeg, sp.count), rig.true_pose)
            errors.append(float(np.hypot(*(step.pose[:2] - rig.true_pose[:2]))) * 100)
            seeing.append(sum(d.type != "undecided" for d in step.detections) >= 2)
            if step.localisation == "relocalised":
                found.append(k)
    return np.array(errors), found, session.mapper.status == "lost", np.array(seeing)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="room.yaml")
    ap.add_argument("--seeds", default="0-4")
    ap.add_argument("--rig", default="default", help="a rig of configs/rigs/ (or default, the built-in one)")
    ap.add_argument("--data", default="data/rigs", help="where the rigs' references are kept")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from rigs import on_rig

    sets, refs = on_rig(args.rig, args.data)
    lo, _, hi = args.seeds.partition("-")
    seeds = list(range(int(lo), int(hi or lo) + 1))
    path = default_config_path(args.config) if not args.config.startswith((".", "/")) else args.config
    rows, detector = [], None
    print(f"{args.config}, rig {args.rig}, seeds {seeds[0]}-{seeds[-1]} (maps with seed s, localisation with seed s + 500)")
    print(f"{'seed':>5}{'tracking cm':>13}{'far: found at':>15}{'cm after':>10}"
          f"{'kidnap: stops':>15}{'seeing':>8}{'cm at end':>11}{'drawn at':>10}{'stops':>7}{'seeing':>8}{'cm at end':>11}")
    for seed in seeds:
        cfg = load_session(path, [f"seed={seed}", *sets], refs=refs)
        steps, detector = run(cfg, cfg.simulated_rig(), None, detector=detector)
        saved = [lm for lm in steps[-1].landmarks if lm.confirmed]
        cfg2 = load_session(path, [f"seed={seed + 500}", *sets], refs=refs)
        track, _, _, _ = localise(cfg2, detector, saved)
        wrong = compose(cfg2.start_pose, (1.0, 0.0, math.pi / 2))
        far, far_found, far_lost, _ = localise(cfg2, detector, saved, start_guess=wrong)
        n = len(plan(cfg2))
        row = {"seed": seed, "tracking_mean_cm": float(track.mean()),
               "far_found_at": far_found[0] if far_found else None,
               "far_mean_after_cm": float(far[far_found[0]:].mean()) if far_found else None, "lost": bool(far_lost)}
        drawn = int(np.random.default_rng(seed).integers(n // 4, n // 2))
        for key, at in (("kidnap", n // 2), ("drawn", drawn)):
            kid, kid_found, kid_lost, seeing = localise(cfg2, detector, saved, kidnap_at=at)
            after = [k for k in kid_found if k >= at]
            row[f"{key}_at"] = at
            row[f"{key}_stops"] = after[0] - at if after else None
            row[f"{key}_seeing_stops"] = int(seeing[at:after[0] + 1].sum()) if after else None
            row[f"{key}_final_cm"] = float(kid[-1])
            row["lost"] = row["lost"] or bool(kid_lost)
        rows.append(row)

        def show(v, width, spec="d"):          # "never" as wide as the column
            return f"{v:>{width}{spec}}" if v is not None else f"{'never':>{width}}"

        print(f"{seed:>5}{row['tracking_mean_cm']:>13.2f}{show(row['far_found_at'], 15)}"
              f"{show(row['far_mean_after_cm'], 10, '.2f')}{show(row['kidnap_stops'], 15)}"
              f"{show(row['kidnap_seeing_stops'], 8)}{row['kidnap_final_cm']:>11.2f}{row['drawn_at']:>10d}"
              f"{show(row['drawn_stops'], 7)}{show(row['drawn_seeing_stops'], 8)}"
              f"{row['drawn_final_cm']:>11.2f}", flush=True)
    tr = np.mean([r["tracking_mean_cm"] for r in rows])

    def within(key):
        return sum(r[key] is not None and r[key] <= 5 for r in rows)

    right = sum(r["far_found_at"] is not None and r["far_mean_after_cm"] < 5.0 for r in rows)
    print(f"mean tracking error {tr:.2f} cm; starts 1 m / 90 deg off found: "
          f"{sum(r['far_found_at'] is not None for r in rows)} of {len(rows)} ({right} right: under 5 cm after)")
    for key, what in (("kidnap", "at the middle stop"), ("drawn", "at a drawn stop")):
        print(f"kidnapped {what}: relocalised within 5 stops {within(key + '_stops')} of {len(rows)}, "
              f"within 5 seeing stops {within(key + '_seeing_stops')}, under 5 cm at the end "
              f"{sum(r[key + '_final_cm'] < 5.0 for r in rows)}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
