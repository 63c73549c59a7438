"""The rig x room matrix: every rig of ``configs/rigs/`` (and the built-in one) calibrated the
way a user would (``irmap calibrate --fixture`` on that rig, one reference dataset per
surface), then each room mapped with those references and the shipped detector settings.

    python benchmarks/rigs.py [--seeds 0-19] [--rigs default,narrow-dim,...] [--workers 2]
                              [--sessions room,room-sparse,...] [--json OUT.json]

Sessions: the three shipped rooms, and each room's sparse session (``-sparse``: a stop every
22 cm instead of every 10-15). A rig with its own scan plan (``scan:`` in its file) maps every
room with it. The references are made once per rig and kept in ``data/rigs/NAME/`` (made
again when the rig's files change). Prints one row per (rig, session): recall of the
features in reach, precision, type accuracy, point RMS, wall rho/phi, final pose error; means
over the seeds with the worst run in brackets.

A feature is in reach when the physics lets the references' farthest range of its surface
see it from at least ``confirm_after`` stops (:func:`irmap.metrics.in_reach`): a wall when the
foot of its normal from the table is on it, unoccluded, and nearer than that surface's
farthest plane reference; a point feature when its nearest surface is unoccluded and nearer
than its type's farthest reference.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import multiprocessing
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from irmap_robot.config import default_config_path
from irmap.rigs import load_rig, rig_names

ROOMS = ("room", "l_room", "corridor")
SPARSE_STEP_CM = 22
WINDOW_HALF_DEG = 75
DEFAULT_CAL_STEP_DEG = 0.3


def _surfaces():
    """(material, cylinder radius m, edge yaws deg) of every variant the rooms simulate today."""
    from irmap.session import load_session

    out = {}
    for room in ROOMS:
        cfg = load_session(default_config_path(f"{room}.yaml"))
        for v in cfg.variants:
            key = (v.material, round(v.cylinder_radius_m, 6))
            yaws = out.setdefault(key, set())
            if v.edge_orientation_rad:
                yaws.add(round(math.degrees(v.edge_orientation_rad)))
    return {k: sorted(v) for k, v in sorted(out.items())}


def calibrated(rig, data: Path, quiet: bool = False) -> tuple[Path, Path, list[str]]:
    """The rig's sensor and targets files and its references (``SURFACE=PATH`` for --refs),
    calibrated with ``irmap calibrate --fixture`` unless already there for these files."""
    folder = data / rig.name
    sensor, targets = rig.write(folder)
    surfaces = _surfaces()
    step = rig.calibrate.get("step_deg", DEFAULT_CAL_STEP_DEG)
    half = rig.calibrate.get("half_width_deg", WINDOW_HALF_DEG)
    stamp = hashlib.sha256(json.dumps([rig.sensor_text, rig.targets_text, step, half, sorted(surfaces.items())])
                           .encode()).hexdigest()[:16]
    refs = []
    for i, ((material, radius_m), yaws) in enumerate(surfaces.items()):
        out = folder / f"{material}-r{round(radius_m * 1000)}mm"
        refs.append(f"{material}={out}.npz")
        done = folder / f"{out.name}.stamp"
        if done.exists() and done.read_text() == stamp and out.with_suffix(".npz").exists():
            continue
        cmd = [sys.executable, "-m", "irmap.cli", "calibrate", "--fixture", "--rig", "dual", "--sensor", str(sensor),
               "--targets", str(targets), "--surface", material, "--cylinder-radius-cm", f"{radius_m * 100:g}",
               "--half-width-deg", f"{half:g}", "--step-deg", f"{step:g}", "--seed", str(1000 + i), "--out", str(out)]
        if yaws:
            cmd += ["--edge-yaw-deg", ",".join(str(y) for y in yaws)]
        t0 = time.perf_counter()
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            raise SystemExit(f"calibrating {rig.name}/{material} failed: {r.stderr.strip() or r.stdout.strip()}")
        done.write_text(stamp)
        if not quiet:
            print(f"{rig.name}: calibrated {material} in {time.perf_counter() - t0:.0f} s: "
                  f"{r.stdout.strip().splitlines()[-1]}", file=sys.stderr)
    return sensor, targets, refs


def rig_sets(rig, sensor: Path, targets: Path) -> list[str]:
    """The ``--set`` overrides that put a session on ``rig``: its sensor and targets files, and
    its scan plan if it has one."""
    return [f"sensor={sensor}", f"targets={targets}", *(f"scan.{k}={v}" for k, v in (rig.scan or {}).items())]


def session_overrides(rig, session: str, sensor: Path, targets: Path, seed: int) -> tuple[str, list[str]]:
    """The room config and the ``--set`` overrides of one cell's run."""
    room = session.removesuffix("-sparse")
    sets = rig_sets(rig, sensor, targets) + [f"seed={seed}"]
    if session.endswith("-sparse"):
        sets.append(f"trajectory.step_cm={SPARSE_STEP_CM}")
    return str(default_config_path(f"{room}.yaml")), sets


def on_rig(name: str, data: Path) -> tuple[list[str], list[str] | None]:
    """For another benchmark's sessions: the ``--set`` overrides and the references
    (``SURFACE=PATH``, for ``load_session(..., refs=...)``) of rig ``name`` of the matrix,
    calibrated as :func:`calibrated` does; ([], None) for ``default``, the config's own."""
    if name == "default":
        return [], None
    rig = load_rig(name)
    sensor, targets, refs = calibrated(rig, Path(data).resolve())
    return rig_sets(rig, sensor, targets), refs


_DETECTORS: dict = {}


def _one(task):
    """One run: (rig name, session, seed) -> its metrics."""
    from irmap.session import build_detector, load_session, run, session_metrics

    rig_name, session, seed, sensor, targets, refs, extra = task
    rig = load_rig(rig_name)
    path, sets = session_overrides(rig, session, Path(sensor), Path(targets), seed)
    cfg = load_session(path, sets + list(extra), refs=refs)
    key = (rig_name, cfg.scan, cfg.window_rad)
    if key not in _DETECTORS:
        _DETECTORS[key] = build_detector(cfg)
    t0 = time.perf_counter()
    steps, detector = run(cfg, cfg.simulated_rig(), None, detector=_DETECTORS[key])
    m = session_metrics(cfg, detector, steps)
    m["seconds"] = time.perf_counter() - t0
    m["stops"] = len(steps)
    return rig_name, session, seed, m


def _seeds(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def table(results: dict, seeds: list[int]) -> str:
    """The matrix as text: one row per (rig, session)."""
    def mean(runs, k):
        v = [r[k] for r in runs if r.get(k) is not None]
        return float(np.mean(v)) if v else None

    def f(x, fmt):
        return "n/a" if x is None else format(x, fmt)

    lines = [f"seeds {seeds[0]}-{seeds[-1]}: means over the runs (worst run)",
             f"{'rig':<14}{'session':<17}{'in reach':>9}{'recall %':>13}{'precision %':>14}{'types %':>9}"
             f"{'points cm':>11}{'rho cm':>8}{'phi deg':>9}{'final pose cm':>16}"]
    for (rig, session), runs in results.items():
        worst_recall = min(r["recall"] for r in runs)
        worst_precision = min(r["precision"] for r in runs)
        worst_pose = max(r["final_pose_error_cm"] for r in runs)
        lines.append(
            f"{rig:<14}{session:<17}{f(mean(runs, 'features_in_reach'), '.1f'):>9}"
            f"{mean(runs, 'recall') * 100:>7.1f} ({worst_recall * 100:>3.0f})"
            f"{mean(runs, 'precision') * 100:>8.1f} ({worst_precision * 100:>3.0f})"
            f"{mean(runs, 'type_accuracy') * 100:>9.1f}"
            f"{f(mean(runs, 'point_rmse_cm'), '.2f'):>11}{f(mean(runs, 'wall_rho_mae_cm'), '.2f'):>8}"
            f"{f(mean(runs, 'wall_phi_mae_deg'), '.2f'):>9}"
            f"{mean(runs, 'final_pose_error_cm'):>8.2f} ({worst_pose:>5.2f})")
    return "\n".join(lines)


def picture(results: dict, seeds: list[int], path: Path) -> None:
    """The matrix as a PNG: recall per (rig, session), red where a target is missed (recall
    under 95 %, precision under 100 %, points over 1 cm, walls over 0.5 cm or 0.5 deg, final
    pose over 2 cm); each cell names the figures that miss."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rigs = list(dict.fromkeys(r for r, _ in results))
    sessions = list(dict.fromkeys(s for _, s in results))
    limits = {"recall": (0.95, min), "precision": (1.0, min), "point_rmse_cm": (1.0, max),
              "wall_rho_mae_cm": (0.5, max), "wall_phi_mae_deg": (0.5, max), "final_pose_error_cm": (2.0, max)}
    short = {"recall": "recall", "precision": "precision", "point_rmse_cm": "points", "wall_rho_mae_cm": "rho",
             "wall_phi_mae_deg": "phi", "final_pose_error_cm": "pose"}
    fig, ax = plt.subplots(figsize=(1.9 * len(sessions) + 1.5, 0.85 * len(rigs) + 1.2))
    grid = np.full((len(rigs), len(sessions)), np.nan)
    for (rig, session), runs in results.items():
        i, j = rigs.index(rig), sessions.index(session)
        recall = float(np.mean([r["recall"] for r in runs]))
        grid[i, j] = recall
        missed = []
        for k, (limit, worse) in limits.items():
            v = [r[k] for r in runs if r.get(k) is not None]
            if not v:
                continue
            m = float(np.mean(v))
            if (worse is min and m < limit - 1e-12) or (worse is max and m > limit):
                missed.append(short[k])
        ax.text(j, i, f"{recall * 100:.0f} %" + ("\n" + ", ".join(missed) if missed else ""), ha="center",
                va="center", fontsize=8, color="black")
    ax.imshow(grid, cmap="RdYlGn", vmin=0.5, vmax=1.0, aspect="auto")
    ax.set_xticks(range(len(sessions)), sessions, rotation=20, ha="right")
    ax.set_yticks(range(len(rigs)), rigs)
    ax.set_title(f"Recall of the features in reach, seeds {seeds[0]}-{seeds[-1]} (means); below it, "
                 "the targets missed", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-19")
    ap.add_argument("--rigs", default=",".join(rig_names()))
    ap.add_argument("--sessions", default=",".join(s for r in ROOMS for s in (r, f"{r}-sparse")))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--data", default="data/rigs", help="where the rigs' references are kept")
    ap.add_argument("--json", metavar="OUT", help="write every run's metrics here")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config setting for every run (to compare settings on seeds not reported)")
    ap.add_argument("--calibrate-only", action="store_true", help="make the rigs' references, map nothing")
    ap.add_argument("--png", metavar="OUT.png", help="draw the matrix (e.g. docs/figures/rig_matrix.png)")
    ap.add_argument("--from-json", metavar="IN.json", help="print and draw a matrix saved with --json, run nothing")
    args = ap.parse_args()
    if args.from_json:
        saved = json.loads(Path(args.from_json).read_text())
        results = {tuple(k.split("/", 1)): v for k, v in saved.items()}
        seeds = sorted({r["seed"] for v in results.values() for r in v})
        print(table(results, seeds))
        if args.png:
            picture(results, seeds, Path(args.png))
        return
    seeds = _seeds(args.seeds)
    rigs = [load_rig(n) for n in args.rigs.split(",")]
    sessions = args.sessions.split(",")
    tasks = []
    for rig in rigs:
        sensor, targets, refs = calibrated(rig, Path(args.data).resolve())
        tasks += [(rig.name, s, seed, str(sensor), str(targets), refs, args.set) for s in sessions for seed in seeds]
    if args.calibrate_only:
        return
    results: dict = {(r.name, s): [] for r in rigs for s in sessions}
    t0 = time.perf_counter()
    ctx = multiprocessing.get_context("forkserver")
    with ctx.Pool(args.workers) as pool:
        for k, (rig, session, seed, m) in enumerate(pool.imap_unordered(_one, tasks), start=1):
            results[(rig, session)].append(m | {"seed": seed})
            print(f"[{k}/{len(tasks)}] {rig} {session} seed {seed}: recall {m['recall']:.3f} precision "
                  f"{m['precision']:.3f} final pose {m['final_pose_error_cm']:.2f} cm ({m['seconds']:.1f} s)",
                  file=sys.stderr)
    for runs in results.values():
        runs.sort(key=lambda r: r["seed"])
    print(table(results, seeds))
    print(f"{len(tasks)} runs in {time.perf_counter() - t0:.0f} s on {args.workers} workers")
    if args.json:
        Path(args.json).write_text(json.dumps({f"{r}/{s}": v for (r, s), v in results.items()}, indent=1))
    if args.png:
        picture(results, seeds, Path(args.png))


if __name__ == "__main__":
    main()
