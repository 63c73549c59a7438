"""Merging two sessions of a room whose relative start is unknown: transform error, shared
landmarks matched, duplicates, and the merged map's errors beside each session's.

    python benchmarks/merge.py [--seeds 0-2] [--config room.yaml] [--set-b KEY=VALUE ...]
                               [--offset X_M,Y_M,THETA_DEG] [--json]

Per seed N: session A is the config at seed N, session B the config at seed N + 1000 (with the
``--set-b`` overrides, e.g. another trajectory). Both maps go through ``map.json`` as
``irmap run`` writes it. B's map is then written in a frame whose pose in A's (the world) is
``--offset`` (default 1 m, 0 m, 90 deg), which irmap is not told; ``irmap.merge.merge``
aligns and fuses the two. Per seed:

- the transform's error (cm, deg) against the offset, and the inliers it was found with;
- shared: the true features that both maps hold (a landmark of each within 5 cm, or 5 cm and
  5 deg for walls, of the same true feature), and of them how many the fusion matched to each
  other (the issue's target: all);
- duplicates: second landmarks of the merged map on a true feature (within 5 cm, or 5 cm and
  5 deg, nearest; target: none), and near ones (within 15 cm, or 15 cm and 10 deg), beside
  A's and B's own near ones (a session's phantom beside a true feature is one of these);
- points RMS and walls' rho mean error (cm) of A, B and the merged map, by
  ``irmap.metrics.evaluate`` (target: merged at most the better session's).

and the same three errors after each map's best rigid fit to the truth ("shape": a merged map
is in A's frame, so it keeps whatever shift and turn A's whole map has).

Session B on another trajectory (the loop the other way round, from the far corner, then the
pillar the other way), whose detections' biases are not A's:

    python benchmarks/merge.py --seeds 0-19 \
        --set-b 'robot.start={position_cm: [360, 260], heading_deg: 180}' \
        --set-b 'trajectory.waypoints_cm=[[40,260],[40,40],[360,40],[360,260],[212,198],[328,198],[328,82],[212,82],[212,198]]'

Settings were chosen on seeds 100 and up; report seeds 0-19. A seed takes about 35 s (two
sessions); the default three seeds about two minutes.
"""

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from irmap_robot.config import default_config_path
from irmap_robot.geometry import between
from irmap import export
from irmap.landmarks import is_wall
from irmap.merge import AlignmentError, merge, transform_map
from irmap.metrics import evaluate, in_reach, wall_error
from irmap.session import load_session, run, table_poses

_MATCH_M, _MATCH_RAD = 0.05, math.radians(5.0)
_DUP_M, _DUP_RAD = 0.15, math.radians(10.0)


def _seeds(text):
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def _offset(text):
    x, y, th = (float(v) for v in text.split(","))
    return np.array([x, y, math.radians(th)])


def true_feature(lm, truth, match_m=_MATCH_M, match_rad=_MATCH_RAD):
    """("wall" | "point", index) of the nearest true feature within the tolerances, or None."""
    if is_wall(lm.type):
        best = min(((wall_error(lm.mean[0], lm.mean[1], w), i) for i, w in enumerate(truth.walls)),
                   key=lambda e: e[0][0] + e[0][1], default=None)
        if best and best[0][0] <= match_m and best[0][1] <= match_rad:
            return ("wall", best[1])
        return None
    best = min(((float(np.hypot(*(lm.mean - p.position_m))), i) for i, p in enumerate(truth.points)), default=None)
    return ("point", best[1]) if best and best[0] <= match_m else None


def reach_of(cfg, detector, steps):
    """Which true features are within reach of a session (as its metrics.json reckons it)."""
    def reach(kind, material, radius_m):
        far = [float(lib[kind].range_m.max()) for v, lib in detector.libraries.items()
               if v.material == material and not v.edge_orientation_rad
               and (kind != "cylinder" or abs(v.cylinder_radius_m - radius_m) < 1e-3)]
        return max(far, default=0.0)

    return in_reach(cfg.truth, cfg.world, table_poses(cfg, [s.true_pose for s in steps]), reach, cfg.confirm_after)


def session_map(cfg, detector, folder: Path, name: str):
    steps, detector = run(cfg, cfg.simulated_rig(), None, detector=detector)
    path = export.write_json(folder / f"{name}.json", export.to_json([lm for lm in steps[-1].landmarks if lm.confirmed]))
    return export.read_json(path), reach_of(cfg, detector, steps), detector


def shape_errors(landmarks, truth):
    """Points RMS and walls' rho and phi mean errors (cm, cm, deg) after the rigid transform
    that best puts the map's matched point landmarks on their true points (least squares,
    Kabsch): the map's error less what is only a shift and turn of its whole frame."""
    keys = [true_feature(lm, truth) for lm in landmarks]
    pts = [(lm.mean, truth.points[k[1]].position_m) for lm, k in zip(landmarks, keys) if k and k[0] == "point"]
    if len(pts) < 2:
        return None, None, None
    p, q = np.array([v[0] for v in pts]), np.array([v[1] for v in pts])
    pc, qc = p.mean(axis=0), q.mean(axis=0)
    h = (p - pc).T @ (q - qc)
    theta = math.atan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
    rot = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    pose = np.array([*(qc - rot @ pc), theta])
    moved = transform_map(landmarks, pose)
    pe = [float(np.hypot(*(lm.mean - truth.points[k[1]].position_m))) for lm, k in zip(moved, keys) if k and k[0] == "point"]
    we = [wall_error(lm.mean[0], lm.mean[1], truth.walls[k[1]]) for lm, k in zip(moved, keys) if k and k[0] == "wall"]
    return (math.sqrt(np.mean(np.square(pe))) * 100, float(np.mean([e[0] for e in we])) * 100 if we else None,
            math.degrees(float(np.mean([e[1] for e in we]))) if we else None)


def sessions(path, seed, set_b, detector, folder):
    """Session A's and B's maps (read back from their map.json) and reaches, the truth, the detector."""
    cfg_a = load_session(path, [f"seed={seed}"])
    cfg_b = load_session(path, [f"seed={seed + 1000}", *set_b])
    map_a, reach_a, detector = session_map(cfg_a, detector, folder, f"a{seed}")
    map_b, reach_b, detector = session_map(cfg_b, detector, folder, f"b{seed}")
    return (map_a, reach_a, map_b, reach_b, cfg_a.truth), detector


def scored(seed, map_a, reach_a, map_b, reach_b, truth, offset, **settings):
    """One seed's row: B's map moved to the offset frame, merged into A's, scored."""
    moved_b = transform_map(map_b, between(offset, np.zeros(3)))        # B's map in the offset frame
    row = {"seed": seed, "landmarks_a": len(map_a), "landmarks_b": len(map_b)}
    t0 = time.perf_counter()
    try:
        merged, reports = merge([map_a, moved_b], names=["A", "B"], **settings)
    except AlignmentError as exc:
        row.update(failed=str(exc))
        return row
    row["merge_s"] = time.perf_counter() - t0
    al, fu = reports[0].alignment, reports[0].fusion
    err = between(offset, al.pose)
    row.update(transform_error_cm=float(np.hypot(err[0], err[1])) * 100, transform_error_deg=abs(math.degrees(err[2])),
               inliers=al.inliers, matched=fu.matched, new=fu.new, left_out=fu.left_out, cleaned=fu.cleaned,
               landmarks=len(merged))
    keys_a = [true_feature(lm, truth) for lm in map_a]
    keys_b = [true_feature(lm, truth) for lm in map_b]
    shared = {k for k in keys_a if k is not None} & {k for k in keys_b if k is not None}
    paired = {keys_a[i] for i, j in fu.pairs if keys_a[i] is not None and keys_a[i] == keys_b[j]}
    row.update(shared=len(shared), shared_matched=len(shared & paired),
               wrong_pairs=sum(1 for i, j in fu.pairs if keys_a[i] != keys_b[j]))
    for name, lms in (("", merged), ("a_", map_a), ("b_", map_b)):
        exact = [true_feature(lm, truth) for lm in lms]
        near = [true_feature(lm, truth, _DUP_M, _DUP_RAD) for lm in lms]
        row[f"{name}duplicates"] = sum(exact.count(k) - 1 for k in set(exact) if k is not None)
        row[f"{name}near_duplicates"] = sum(near.count(k) - 1 for k in set(near) if k is not None)
    reach = {k: reach_a.get(k, False) or reach_b.get(k, False) for k in reach_a}
    for name, lms, r in (("a", map_a, reach_a), ("b", map_b, reach_b), ("merged", merged, reach)):
        m = evaluate(lms, truth, r)
        row[f"{name}_point_cm"], row[f"{name}_rho_cm"] = m["point_rmse_cm"], m["wall_rho_mae_cm"]
        row[f"{name}_phi_deg"], row[f"{name}_recall"] = m["wall_phi_mae_deg"], m["recall"]
        row[f"{name}_precision"] = m["precision"]
        row[f"{name}_shape_point_cm"], row[f"{name}_shape_rho_cm"], row[f"{name}_shape_phi_deg"] = shape_errors(lms, truth)
    return row


def _f(v, spec=".2f"):
    return "n/a" if v is None else f"{v:{spec}}"


def _no_worse(row, key):
    a, b, m = row.get(f"a_{key}"), row.get(f"b_{key}"), row.get(f"merged_{key}")
    best = min((v for v in (a, b) if v is not None), default=None)
    return m is not None and best is not None and m <= best + 1e-9


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=_seeds, default=_seeds("0-2"), help="seeds A-B (default 0-2)")
    ap.add_argument("--config", default="room.yaml")
    ap.add_argument("--set-b", action="append", default=[], metavar="KEY=VALUE",
                    help="an override of session B's config (repeatable), e.g. another trajectory")
    ap.add_argument("--offset", type=_offset, default=_offset("1.0,0.0,90"), metavar="X_M,Y_M,THETA_DEG",
                    help="the pose of B's map frame in A's (default 1,0,90)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    path = default_config_path(args.config) if not args.config.startswith((".", "/")) else Path(args.config)
    rows, detector = [], None
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            maps, detector = sessions(path, seed, args.set_b, detector, Path(tmp))
            rows.append(scored(seed, *maps, args.offset))
            print(f"seed {seed} done ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    if args.json:
        print(json.dumps(rows, indent=1))
        return
    o = args.offset
    print(f"{Path(args.config).name}: B's map frame at ({o[0]:g} m, {o[1]:g} m, {math.degrees(o[2]):g} deg) in A's; "
          f"B with {' '.join(args.set_b) or 'the same config'}")
    print(f"{'seed':>4} {'T err cm':>8} {'deg':>6} {'inl':>4} {'match':>5} {'new':>4} {'out':>4} {'shared':>7} "
          f"{'dup':>4} {'near A/B/M':>10} {'points cm A / B / merged':>25} {'walls rho cm A / B / merged':>28} {'phi deg A / B / merged':>24}")
    for r in rows:
        if "failed" in r:
            print(f"{r['seed']:>4}  FAILED: {r['failed']}")
            continue
        print(f"{r['seed']:>4} {r['transform_error_cm']:>8.2f} {r['transform_error_deg']:>6.3f} {r['inliers']:>4} "
              f"{r['matched']:>5} {r['new']:>4} {r['left_out']:>4} {r['shared_matched']:>3}/{r['shared']:<3} "
              f"{r['duplicates']:>4} {r['a_near_duplicates']:>4}/{r['b_near_duplicates']}/{r['near_duplicates']:<3} "
              f"{_f(r['a_point_cm']):>9} / {_f(r['b_point_cm'])} / {_f(r['merged_point_cm'])}"
              f"{_f(r['a_rho_cm']):>12} / {_f(r['b_rho_cm'])} / {_f(r['merged_rho_cm'])}"
              f"{_f(r['a_phi_deg'], '.3f'):>12} / {_f(r['b_phi_deg'], '.3f')} / {_f(r['merged_phi_deg'], '.3f')}")
    ok = [r for r in rows if "failed" not in r]
    n = len(rows)
    print(f"aligned {len(ok)}/{n}; every shared landmark matched {sum(r['shared_matched'] == r['shared'] for r in ok)}/{n}; "
          f"no duplicate {sum(r['duplicates'] == 0 for r in ok)}/{n} (no near one beyond A's and B's "
          f"{sum(r['near_duplicates'] <= r['a_near_duplicates'] + r['b_near_duplicates'] for r in ok)}/{n}); wrong pairs fused {sum(r['wrong_pairs'] for r in ok)}")
    print(f"merged no worse than the better session: points {sum(_no_worse(r, 'point_cm') for r in ok)}/{n}, "
          f"walls rho {sum(_no_worse(r, 'rho_cm') for r in ok)}/{n}, phi {sum(_no_worse(r, 'phi_deg') for r in ok)}/{n}")
    if ok:
        def mean(k):
            v = [r[k] for r in ok if r.get(k) is not None]
            return float(np.mean(v)) if v else None

        print(f"means: transform {_f(mean('transform_error_cm'))} cm / {_f(mean('transform_error_deg'), '.3f')} deg "
              f"(worst {max(r['transform_error_cm'] for r in ok):.2f} cm / "
              f"{max(r['transform_error_deg'] for r in ok):.3f} deg); points {_f(mean('a_point_cm'))} / "
              f"{_f(mean('b_point_cm'))} / {_f(mean('merged_point_cm'))} cm; walls rho {_f(mean('a_rho_cm'))} / "
              f"{_f(mean('b_rho_cm'))} / {_f(mean('merged_rho_cm'))} cm, phi {_f(mean('a_phi_deg'), '.3f')} / "
              f"{_f(mean('b_phi_deg'), '.3f')} / {_f(mean('merged_phi_deg'), '.3f')} deg; "
              f"merge {mean('merge_s'):.2f} s")
        print(f"shape (after each map's rigid fit to the truth): points {_f(mean('a_shape_point_cm'))} / "
              f"{_f(mean('b_shape_point_cm'))} / {_f(mean('merged_shape_point_cm'))} cm, walls rho "
              f"{_f(mean('a_shape_rho_cm'))} / {_f(mean('b_shape_rho_cm'))} / {_f(mean('merged_shape_rho_cm'))} cm; "
              f"merged no worse than the better: points {sum(_no_worse(r, 'shape_point_cm') for r in ok)}/{n}, "
              f"rho {sum(_no_worse(r, 'shape_rho_cm') for r in ok)}/{n}")
    print(f"seeds {args.seeds[0]}-{args.seeds[-1]} (B: seed + 1000); {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
