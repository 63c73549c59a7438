"""How docs/figures/map.png was made: the EKF mapper on synthetic detections of configs/room.yaml.

    python docs/figures/synthetic_map.py [--out docs/figures/map.png] [--seed 0]

No simulated scans and no classifier: each stop observes every landmark of the room's ground
truth (irmap.truth.features) within 0.8 m that a straight line reaches unobstructed (a wall only
where the foot of its normal lies on one of its segments), through the exact measurement
models plus Gaussian noise, with the type known. The robot drives a loop about 0.45 m from
the walls (a rounded rectangle) with noisy odometry; the mapper runs in SLAM mode. It shows what
map_png draws; a map from a real session (irmap run) will replace it.
"""

import argparse
import math
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import LineString, Point

from irmap import measurement as mm
from irmap.figures import map_png
from irmap.mapper import Mapper, Observation
from irmap.truth import features
from irmap_robot.angles import wrap
from irmap_robot.config import default_config_path
from irmap_robot.world import load_world

OFFSET_M = (0.05, 0.0)
REACH_M = 0.8           # a little beyond the papers' IR range, so that one loop sees every feature
R = np.diag([0.005 ** 2, math.radians(1.0) ** 2])                 # (range, azimuth) noise
U_COV = np.diag([0.005 ** 2, 0.005 ** 2, math.radians(1.0) ** 2])  # odometry noise per stop
MAPPER_RADIUS_M = 0.048


def observe(pose, truth, obstacles, rng):
    axis = mm.sensor_position(pose, OFFSET_M)[0]
    out = []

    def visible(target):
        d = np.asarray(target) - axis
        end = axis + d * max(0.0, 1.0 - 0.02 / max(np.hypot(*d), 1e-9))
        return not obstacles.intersects(LineString([axis, end]))

    for w in truth.walls:
        z = mm.wall_h(pose, (w.rho_m, w.phi_rad), OFFSET_M)
        foot = axis + z[0] * np.array([math.cos(pose[2] + z[1]), math.sin(pose[2] + z[1])])
        on_wall = any(LineString(s).distance(Point(foot)) < 0.01 for s in w.segments)
        if z[0] < REACH_M and on_wall and visible(foot):
            out.append(("plane", z))
    for p in truth.points:
        if p.type == "cylinder":
            z = mm.cylinder_h(pose, p.position_m, p.radius_m, OFFSET_M)
            u = (p.position_m - axis) / np.hypot(*(p.position_m - axis))
            target = p.position_m - p.radius_m * u
        else:
            z, target = mm.point_h(pose, p.position_m, OFFSET_M), p.position_m
        if z[0] < REACH_M and visible(target):
            out.append((p.type, z))
    obs = []
    for kind, z in out:
        noisy = z + rng.multivariate_normal([0.0, 0.0], R)
        obs.append(Observation(kind, float(noisy[0]), wrap(noisy[1]), R))
    return obs


def loop(n: int, centre=(2.0, 1.5), half_m=(1.55, 1.05), power: float = 0.25) -> list[np.ndarray]:
    """n + 1 poses around a superellipse (a rounded rectangle), heading along the path."""
    t = np.linspace(0.0, 2 * math.pi, n + 1)
    x = centre[0] + half_m[0] * np.sign(np.cos(t)) * np.abs(np.cos(t)) ** power
    y = centre[1] + half_m[1] * np.sign(np.sin(t)) * np.abs(np.sin(t)) ** power
    heading = np.arctan2(np.gradient(y), np.gradient(x))
    return [np.array([a, b, wrap(h)]) for a, b, h in zip(x, y, heading)]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "map.png")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    world = load_world(default_config_path("room.yaml"))
    truth = features(world, (1.0, 1.5))
    obstacles = shapely.union_all([LineString([a, b]) for a, b in zip(world.seg_start_m, world.seg_end_m)]
                                  + [Point(c).buffer(r) for c, r in zip(world.circle_center_m, world.circle_radius_m)])
    true_poses = loop(n=200)
    mapper = Mapper("slam", pose=true_poses[0], pose_covariance=np.diag([1e-8] * 3), offset_m=OFFSET_M,
                    cylinder_radius_m=MAPPER_RADIUS_M)
    est = [mapper.pose]
    for a, b in zip(true_poses[:-1], true_poses[1:]):
        c, s = math.cos(a[2]), math.sin(a[2])
        d = b[:2] - a[:2]
        u = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], wrap(b[2] - a[2])])
        mapper.move(u + rng.multivariate_normal([0.0] * 3, U_COV), U_COV)
        mapper.update(observe(b, truth, obstacles, rng))
        est.append(mapper.pose)
    lms = mapper.estimates(confirmed_only=False)
    out = map_png(lms, args.out, truth=truth, poses=np.array(est), true_poses=np.array(true_poses),
                  title=f"synthetic map of configs/room.yaml: {len(lms)} landmarks, 95% ellipses (seed {args.seed})")
    print(f"wrote {out}: {len(lms)} landmarks, final pose error "
          f"{np.hypot(*(est[-1][:2] - true_poses[-1][:2])) * 100:.1f} cm")


if __name__ == "__main__":
    main()
