"""How a surface behind a pillar moves the edges found at its face's cliffs.

    python benchmarks/cliff_background.py [--seeds 0-2]

A lone painted pillar, 40 cm square, its face (y = 0) seen square on from 35, 45 and 65 cm,
12 cm off its left end (configs/room.yaml's rig and scan), alone or with a painted wall
parallel to the face at 45 cm (the corridor's: its wall is 45 cm behind its pillars' faces),
60, 90 or 150 cm behind it. For each of the two cliff edges the detector makes, the signed
error along the face (+ past the end, - towards the face's middle), mean over the seeds'
noisy scans, in cm. A wall beyond the plane references' reach (about 77 cm from the table)
reads nothing on its own, but adds to the face's fading return above the dark level.
"""

import argparse
import math

import numpy as np
from shapely.geometry import LineString, Polygon

from irmap.session import build_detector, load_session
from irmap_robot.config import default_config_path
from irmap_robot.simulator import Simulator
from irmap_robot.world import World

_BEHIND_M = (None, 0.45, 0.60, 0.90, 1.50)
_DISTANCES_M = (0.35, 0.45, 0.65)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-2")
    args = ap.parse_args()
    lo, _, hi = args.seeds.partition("-")
    seeds = list(range(int(lo), int(hi or lo) + 1))
    cfg = load_session(default_config_path("room.yaml"))
    det = build_detector(cfg)
    paint = cfg.targets.materials["white_paint"]
    angles = cfg.scan.angles_rad()
    vertices = (np.array([0.0, 0.0]), np.array([0.4, 0.0]))
    print(f"seeds {seeds[0]}-{seeds[-1]}: along-face error of the left / right cliff edge, cm")
    print(f"{'face at':>8}" + "".join(f"{'nothing' if b is None else f'wall {b * 100:.0f} cm':>18}" for b in _BEHIND_M))
    for d_m in _DISTANCES_M:
        pose = (0.12, -d_m, math.pi / 2)
        row = []
        for behind in _BEHIND_M:
            shapes = [(Polygon([(0.0, 0.0), (0.4, 0.0), (0.4, 0.4), (0.0, 0.4)]), paint)]
            if behind is not None:
                shapes.append((LineString([(-3.0, behind), (3.0, behind)]), paint))
            world = World.from_shapes(shapes)
            errors = [[], []]
            for seed in seeds:
                v = Simulator(cfg.sensor, world, cfg.n_sensors, rng=seed).scan(angles, pose).intensity_v
                for e in det.detect(angles, v, cfg.scan.circular):
                    if e.type != "edge" or e.fit_rms_v != 0.0:
                        continue
                    a = pose[2] + e.azimuth_rad
                    q = np.array(pose[:2]) + e.range_m * np.array([math.cos(a), math.sin(a)])
                    k = int(np.argmin([np.hypot(*(q - v)) for v in vertices]))
                    if np.hypot(*(q - vertices[k])) < 0.05:
                        errors[k].append((vertices[0][0] - q[0]) if k == 0 else (q[0] - vertices[1][0]))
            cell = " / ".join(f"{np.mean(e) * 100:+.2f}" if e else "  -  " for e in errors)
            row.append(f"{cell:>18}")
        print(f"{d_m * 100:>5.0f} cm" + "".join(row))


if __name__ == "__main__":
    main()
