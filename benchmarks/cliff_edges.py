"""Edges found at a wall's cliff against the true convex edges, by range, on the shipped rooms.

    python benchmarks/cliff_edges.py [--seeds 0-9] [--bin-cm 10] [CONFIG ...]

Each session is ``irmap run`` without output files; every scan's detections are kept as the
detector made them, and each edge is placed in the world with the true table pose (as the
single-scan errors of ``metrics.json`` are), then matched to the nearest true convex edge
within 5 cm. A *cliff edge* is one the detector made at a wall's end (``fit_rms_v == 0``:
no template was fitted), a *fitted edge* one an edge reference explained.

For each matched edge: the signed error along the face it was found on (positive past the
face's end, negative towards the face's middle), the error across it (positive in front of
the face), its distance, and the incidence (the angle at the vertex between the face's
normal and the line to the table's axis; negative once the face's other side shows). Rows by
the detection's range from the table's axis; the mean is the bias and the standard
deviation the spread; "unmatched" counts the edges more than 5 cm from every true one (a
wall that fades out of reach, or is cut by something in front of it, or meets another
material). About 7 s a session.
"""

import argparse
import json
import math
import sys
from collections import defaultdict

import numpy as np

from irmap.measurement import point_inverse
from irmap.session import build_detector, load_session, run, table_poses
from irmap_robot.config import default_config_path

_MATCH_M = 0.05


class Recorder:
    """A detector that keeps what the wrapped one found at every scan."""

    def __init__(self, detector):
        self.detector = detector
        self.found = []

    def __getattr__(self, name):
        return getattr(self.detector, name)

    def detect(self, angles_rad, scan_v, circular):
        out = self.detector.detect(angles_rad, scan_v, circular)
        self.found.append(out)
        return out


def true_edges(cfg):
    """(vertex (2,), (its two neighbours along the boundary)) of every true convex edge."""
    out = []
    rings = []
    for poly in cfg.world.polygons:
        rings += [np.asarray(poly.exterior.coords)[:-1]] + [np.asarray(r.coords)[:-1] for r in poly.interiors]
    for p in cfg.truth.points:
        if p.type != "edge":
            continue
        for xy in rings:
            i = np.nonzero(np.hypot(*(xy - p.position_m).T) < 1e-9)[0]
            if i.size:
                k = int(i[0])
                out.append((p.position_m, (xy[k - 1], xy[(k + 1) % len(xy)])))
                break
    return out


def errors(q, vertex, neighbours, origin):
    """(along, across, incidence) of the world point q against the edge ``vertex``, on the
    face (of the two that meet there) whose line q is nearest: along positive past the end,
    across positive on the side of ``origin`` (the table's axis), metres; incidence (rad) the
    angle at the vertex between the face's normal and the line to ``origin``, positive while
    the face's other side is hidden (a true cliff), negative once it shows."""
    best = None
    for other in neighbours:
        t = vertex - other
        t = t / np.hypot(*t)                  # from the face's far end to this vertex: outwards
        n = np.array([-t[1], t[0]])
        if (origin - vertex) @ n < 0:
            n = -n                            # the normal towards the table
        d = q - vertex
        along, across = float(d @ t), float(d @ n)
        o = origin - vertex
        incidence = math.atan2(-float(o @ t), float(o @ n))
        if best is None or abs(across) < abs(best[1]):
            best = (along, across, incidence)
    return best


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("configs", nargs="*", default=["room.yaml", "l_room.yaml", "corridor.yaml"])
    ap.add_argument("--seeds", default="0-9")
    ap.add_argument("--bin-cm", type=float, default=10.0)
    ap.add_argument("--dump", help="write every edge to this file, one JSON object a line")
    args = ap.parse_args()
    lo, _, hi = args.seeds.partition("-")
    seeds = list(range(int(lo), int(hi or lo) + 1))
    print(f"seeds {seeds[0]}-{seeds[-1]}; along: + past the end, - towards the face's middle; cm")
    print(f"{'room':<15}{'kind':<8}{'range cm':>10}{'n':>6}{'along bias':>12}{'sd':>7}"
          f"{'across bias':>13}{'sd':>7}{'dist rms':>10}{'unmatched':>11}{'incidence deg 10-90 %':>22}")
    dump = open(args.dump, "w") if args.dump else None
    for name in args.configs:
        path = default_config_path(name) if not name.startswith((".", "/")) else name
        detector = None
        rows = defaultdict(list)
        unmatched = defaultdict(int)
        for seed in seeds:
            cfg = load_session(path, [f"seed={seed}"])
            detector = detector or build_detector(cfg)
            rec = Recorder(detector)
            steps, _ = run(cfg, cfg.simulated_rig(), None, detector=rec)
            edges = true_edges(cfg)
            poses = table_poses(cfg, [s.true_pose for s in steps])
            for i, (pose, found) in enumerate(zip(poses, rec.found)):
                for d in found:
                    if d.type != "edge" or not math.isfinite(d.range_m):
                        continue
                    kind = "cliff" if d.fit_rms_v == 0.0 else "fitted"
                    q = point_inverse(pose, (d.range_m, d.azimuth_rad), (0.0, 0.0))[0]
                    dist = [float(np.hypot(*(q - v))) for v, _ in edges]
                    record = {"room": name, "seed": seed, "step": i, "kind": kind, "range_m": d.range_m,
                              "position_m": [float(x) for x in q]}
                    if not dist or min(dist) > _MATCH_M:
                        unmatched[kind] += 1
                        if dump:
                            dump.write(json.dumps({**record, "matched": False}) + "\n")
                        continue
                    v, nb = edges[int(np.argmin(dist))]
                    along, across, inc = errors(q, v, nb, np.asarray(pose[:2]))
                    b = math.floor(d.range_m * 100 / args.bin_cm) * args.bin_cm
                    for key in ((kind, b), (kind, "all")):
                        rows[key].append((along, across, min(dist), inc))
                    if dump:
                        dump.write(json.dumps({**record, "matched": True, "along_m": along, "across_m": across,
                                               "incidence_deg": math.degrees(inc)}) + "\n")
            print(f"{name} seed {seed}: {sum(len(f) for f in rec.found)} detections", file=sys.stderr)
        for kind in ("cliff", "fitted"):
            keys = sorted((k for k in rows if k[0] == kind and k[1] != "all"), key=lambda k: k[1]) + [(kind, "all")]
            for k in keys:
                if k not in rows:
                    continue
                e = np.array(rows[k])
                label = "all" if k[1] == "all" else f"{k[1]:.0f}-{k[1] + args.bin_cm:.0f}"
                inc = np.degrees(np.percentile(e[:, 3], [10, 90]))
                e = e[:, :3] * 100
                print(f"{name:<15}{kind:<8}{label:>10}{len(e):>6}{e[:, 0].mean():>12.2f}{e[:, 0].std():>7.2f}"
                      f"{e[:, 1].mean():>13.2f}{e[:, 1].std():>7.2f}{math.sqrt(np.mean(e[:, 2] ** 2)):>10.2f}"
                      f"{unmatched[kind] if k[1] == 'all' else '':>11}{inc[0]:>7.0f}{inc[1]:>5.0f}")
    if dump:
        dump.close()


if __name__ == "__main__":
    main()
