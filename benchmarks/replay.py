"""Replay throughput: scans per second re-detected and re-mapped from a session log,
without Rerun and while saving an .rrd, and the .rrd's size per scan.

    python benchmarks/replay.py [LOG]      (default: runs configs/room.yaml once to make one)

Both replays run in this process on the same log, after the references are built (they are
cached), so the ratio between them is the cost of the Rerun view.
"""

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"          # one core, before numpy loads

import argparse
import tempfile
import time
from pathlib import Path

from irmap.session import load_session, replay, run
from irmap.viewer import SessionView, open_recording


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", nargs="?")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    if args.log:
        log = Path(args.log)
    else:
        from irmap_robot.config import default_config_path

        cfg = load_session(default_config_path("room.yaml"))
        log = tmp / "session.jsonl"
        run(cfg, cfg.simulated_rig(), log)
    cfg, steps, detector, _ = replay(log)                     # warm: references, caches
    t0 = time.perf_counter()
    _, steps, _, _ = replay(log, detector=detector)
    plain = time.perf_counter() - t0
    rrd = tmp / "replay.rrd"
    rec = open_recording("irmap-bench", save=rrd)
    view = SessionView(rec, cfg.table_offset_m)
    view.log_truth(cfg.truth) if cfg.truth is not None else None
    t0 = time.perf_counter()
    replay(log, detector=detector, on_step=view.log_step)
    rec.disconnect()
    viewed = time.perf_counter() - t0
    n = len(steps)
    print(f"{n} scans of {log.name} ({cfg.scan.count} positions x {steps[0].scan.intensity_v.shape[0]} sensors)")
    print(f"replay without Rerun : {n / plain:7.1f} scans/s")
    print(f"replay saving an .rrd: {n / viewed:7.1f} scans/s  ({viewed / plain:.2f} x the time)")
    print(f".rrd size            : {rrd.stat().st_size / n / 1024:7.1f} KiB per scan")
    print(f"session log size     : {log.stat().st_size / n / 1024:7.1f} KiB per scan")


if __name__ == "__main__":
    main()
