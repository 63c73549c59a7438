"""Replay throughput: scans per second re-detected and re-mapped from a session log, in one
process and with worker processes, without Rerun and while saving an .rrd; and the .rrd's
and the log's size per scan.

    python benchmarks/replay.py [LOG] [--scans 1000] [--workers N] [--repeat 3]

Without LOG it replays a session of at least ``--scans`` scans of configs/room.yaml (its
loop scanned every few cm), made once and kept in the reference cache folder ($IRMAP_CACHE,
else ~/.cache/irmap), since simulating it takes a few minutes. Every replay runs in this
process on the same log after the references are built, so the ratios between them are
the cost of the workers' absence and of the Rerun view.
"""

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from irmap.session import load_session, plan, replay, run
from irmap.viewer import SessionView, open_recording


def long_session(scans: int) -> Path:
    """A log of the room with at least ``scans`` scans, simulated once and cached."""
    from irmap_robot.config import default_config_path

    folder = Path(os.environ.get("IRMAP_CACHE") or Path.home() / ".cache" / "irmap")
    log = folder / f"bench-room-{scans}.jsonl"
    if log.exists():
        return log
    path = default_config_path("room.yaml")
    step_cm = 15.0
    while True:
        cfg = load_session(path, [f"trajectory.step_cm={step_cm:.3f}"])
        if len(plan(cfg)) + 1 >= scans:
            break
        step_cm *= 0.9
    print(f"simulating {len(plan(cfg)) + 1} scans of {path.name} (a scan every {step_cm:.2f} cm) into {log} ...")
    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    run(cfg, cfg.simulated_rig(), log.with_suffix(".part"))
    log.with_suffix(".part").rename(log)
    print(f"  {time.perf_counter() - t0:.0f} s")
    return log


def cold_workers():
    """Stop the worker server, if one runs, so that each replay starts its workers as a
    fresh ``irmap replay`` does (the server imports irmap once: about a second)."""
    import multiprocessing.forkserver as forkserver

    stop = getattr(forkserver._forkserver, "_stop", None)          # CPython's, for its own tests
    if stop is not None:
        stop()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", nargs="?")
    ap.add_argument("--scans", type=int, default=1000, help="length of the made-up session (without LOG)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--repeat", type=int, default=3, help="runs of each replay (the median is compared)")
    args = ap.parse_args()
    log = Path(args.log) if args.log else long_session(args.scans)
    cfg, steps, detector, _ = replay(log, workers=1)               # references, caches
    n = len(steps)
    rates = {}

    def timed_replay(label, **kw):
        counts = {}
        view = None
        if kw.pop("rrd", False):
            rec = open_recording("irmap-bench", save=rrd)
            view = SessionView(rec, cfg.table_offset_m)
            if cfg.truth is not None:
                view.log_truth(cfg.truth)
            kw["on_step"] = view.log_step
        cold_workers()
        t0 = time.perf_counter()
        replay(log, detector=detector, counts=counts, **kw)
        rate = n / (time.perf_counter() - t0)
        if view is not None:
            rec.disconnect()
        rates.setdefault(label, []).append(rate)
        print(f"{label:<38}: {rate:7.1f} scans/s   (detected here {counts['here']}, "
              f"by workers {counts['workers']})")

    print(f"{n} scans of {log.name} ({cfg.scan.count} positions x {cfg.n_sensors} sensors), "
          f"{args.workers} worker(s), {args.repeat} run(s) of each")
    rrd = Path(tempfile.mkdtemp()) / "replay.rrd"
    for _ in range(args.repeat):
        timed_replay("replay, one process, no Rerun", workers=1)
        timed_replay(f"replay, {args.workers} workers, no Rerun", workers=args.workers)
        timed_replay(f"replay, {args.workers} workers, saving an .rrd", workers=args.workers, rrd=True)
    print("medians (min-max):")
    for label, r in rates.items():
        print(f"  {label:<36}: {np.median(r):7.1f} scans/s ({min(r):.1f}-{max(r):.1f})")
    one, many, viewed = (float(np.median(r)) for r in rates.values())
    print(f"workers against one process: {many / one:.2f} x the speed; the .rrd costs {many / viewed:.2f} x the time")
    print(f".rrd size        : {rrd.stat().st_size / n / 1024:7.1f} KiB per scan")
    print(f"session log size : {log.stat().st_size / n / 1024:7.1f} KiB per scan")


if __name__ == "__main__":
    main()
