"""The rig's command-line tools: ``irmap emulate`` (the device emulator on a pty) and
``irmap calibrate`` (reference scans from a rig, written as a dataset).

Both are thin: the emulator is :class:`irmap_robot.emulator.Emulator`, the rig
:class:`irmap_robot.driver.SerialRig`, the dataset :mod:`irmap.dataset`. ``cli.py`` registers
the commands with :func:`add_commands` and calls :func:`run_emulate` / :func:`run_calibrate`.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
from collections.abc import Callable

import numpy as np

__all__ = ["add_commands", "run_emulate", "run_calibrate", "calibrate", "reference_plan", "grid_mdeg",
           "FixturePlacer", "target_rig"]


class ToolError(Exception):
    """A user error in the rig tools: one line, exit status 2."""


# -- command line ------------------------------------------------------------------------------
def _rate(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a fraction, got {text!r}") from None
    if not (math.isfinite(v) and 0 <= v < 1):
        raise argparse.ArgumentTypeError(f"expected a fraction in [0, 1), got {text!r}")
    return v


def _count(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}")
    return v


def _seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"expected seconds >= 0, got {text!r}")
    return v


def _timeout(text: str) -> float:
    v = _seconds(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected seconds > 0, got {text!r}")
    return v


def add_commands(sub, add_config_options: Callable[[argparse.ArgumentParser], None]) -> None:
    """Register ``emulate`` and ``calibrate`` on the CLI's subparsers."""
    emu = sub.add_parser("emulate", help="run the rig's device emulator on a pseudo-terminal",
                         description="Emulate the rig's microcontroller on a pty, backed by the physics simulator, "
                                     "and print the port to connect to (rig: {port: ...} in a session config). "
                                     "Runs until interrupted.")
    what = emu.add_mutually_exclusive_group(required=True)
    what.add_argument("--config", metavar="YAML", help="session config: its world, robot and seed")
    what.add_argument("--target", choices=("plane", "corner", "edge", "cylinder"),
                      help="one reference target in front of the table instead of a session's world")
    emu.add_argument("--range-cm", type=float, default=40.0, help="--target only: its range (default 40)")
    emu.add_argument("--rig", choices=("single", "dual"), default="dual", help="--target only (default dual)")
    emu.add_argument("--seed", type=_count, help="seed of the physics (default: the session's) and of the faults")
    emu.add_argument("--link", metavar="PATH", help="the port's path (default: a new temporary folder's tty)")
    emu.add_argument("--duration", type=_seconds, help="stop after this many seconds (default: at Ctrl-C)")
    f = emu.add_argument_group("faults on the line (all off by default; see docs/protocol.md)")
    f.add_argument("--corrupt", type=_rate, default=0.0, metavar="F", help="fraction of lines with a bad byte")
    f.add_argument("--drop", type=_rate, default=0.0, metavar="F", help="fraction of lines lost")
    f.add_argument("--garbage", type=_rate, default=0.0, metavar="F", help="fraction of lines preceded by garbage")
    f.add_argument("--stall-s", type=_seconds, default=0.0, metavar="S", help="length of a stall")
    f.add_argument("--stall-every", type=_count, default=0, metavar="N", help="one stall per N output lines")
    f.add_argument("--reset-every", type=_count, default=0, metavar="N", help="one device reset per N output lines")
    f.add_argument("--disconnect-every", type=_count, default=0, metavar="N", help="one disconnect per N output lines")
    f.add_argument("--disconnect-s", type=_seconds, default=0.5, metavar="S", help="how long a disconnect lasts")
    add_config_options(emu)

    cal = sub.add_parser("calibrate", help="collect reference scans from a rig into a dataset",
                         description="Scan each target type at each range of the references grid (configs/protocols.yaml "
                                     "references:), prompting you to place the target, and write a reference dataset "
                                     "(NAME.npz + NAME.json) for irmap classify --refs.")
    src = cal.add_mutually_exclusive_group(required=True)
    src.add_argument("--port", metavar="URL", help="the rig's serial port (a device path or a pyserial URL)")
    src.add_argument("--fixture", action="store_true",
                     help="scripted: an emulated rig places each target itself (unattended; for tests)")
    cal.add_argument("--out", required=True, metavar="PATH", help="output dataset (DIR/NAME or DIR/NAME.npz)")
    cal.add_argument("--rig", choices=("single", "dual"), default="single",
                     help="--fixture only: the emulated rig's sensors (default single)")
    cal.add_argument("--step-cm", type=float, help="range step (default from the protocols config)")
    cal.add_argument("--max-cm", type=float, help="farthest range of every type (default: each type's simulated limit)")
    cal.add_argument("--types", default="plane,corner,edge,cylinder", help="comma-separated target types")
    cal.add_argument("--seed", type=_count, default=0, help="--fixture only: seed of the emulated physics")
    cal.add_argument("--timeout-s", type=_timeout, default=2.0, help="--port only: the driver's timeout (default 2)")
    add_config_options(cal)


# -- emulate -------------------------------------------------------------------------------------
def target_rig(kind: str, range_m: float, n_sensors: int, sensor, targets, seed: int):
    """A SimulatedRig with one reference target at azimuth 0, the table at the origin."""
    from irmap_robot.rig import OdometryNoise, SimulatedRig
    from irmap_robot.world import target_world

    return SimulatedRig(target_world(kind, range_m, 0.0, targets), sensor, n_sensors, (0.0, 0.0, 0.0),
                        (0.0, 0.0), OdometryNoise(0.0, 0.0, 0.0, 0.0), seed)


def _session_rig(path: str, seed: int | None):
    try:
        from .session import load_session
    except ImportError:
        raise ToolError("irmap emulate --config needs the mapping session (irmap.session), which this build "
                        "lacks; use --target") from None
    return lambda: load_session(path).simulated_rig(seed)


def run_emulate(args, stop: threading.Event | None = None) -> int:
    from irmap_robot.emulator import Emulator, Faults
    from irmap_robot.sensor import load_sensor_config
    from irmap_robot.world import load_targets

    faults = Faults(args.corrupt, args.drop, args.garbage, args.stall_s, args.stall_every, args.reset_every,
                    args.disconnect_every, args.disconnect_s)
    if args.config:
        factory = _session_rig(args.config, args.seed)
        what = args.config
    else:
        if not (math.isfinite(args.range_cm) and args.range_cm > 0):
            raise ToolError(f"--range-cm must be a positive number, got {args.range_cm}")
        sensor, targets = load_sensor_config(args.sensor), load_targets(args.targets)
        n = 1 if args.rig == "single" else 2
        seed = args.seed or 0
        factory = lambda: target_rig(args.target, args.range_cm / 100, n, sensor, targets, seed)  # noqa: E731
        what = f"a {args.target} at {args.range_cm:g} cm"
    emu = Emulator(factory, faults, seed=args.seed or 0, link=args.link)
    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        # SIGTERM (kill, a service manager) and SIGINT (Ctrl-C; ignored in background jobs)
        # stop it cleanly: the port's path is removed
        signal.signal(signal.SIGTERM, lambda signum, frame: stop.set())
    with emu:
        print(f"irmap emulate: the rig ({what}) is on {emu.port}", flush=True)
        print(f"  connect with: irmap run --config <a config with rig: {{port: {emu.port}}}>", flush=True)
        try:
            stop.wait(args.duration)
        except KeyboardInterrupt:
            pass
    c = emu.counts
    print(f"irmap emulate: stopped; {c['lines_in']} lines in, {c['lines_out']} out; injected {c['corrupted']} "
          f"corrupted, {c['dropped']} dropped, {c['garbage']} garbage, {c['stalls']} stalls, {c['resets']} resets, "
          f"{c['disconnects']} disconnects", flush=True)
    return 0


# -- calibrate -----------------------------------------------------------------------------------
def grid_mdeg(grid) -> tuple[int, int, int]:
    """(start_mdeg, step_mdeg, count) of a protocol Grid, in whole millidegrees."""
    start = int(round(math.degrees(grid.min_rad) * 1000))
    step = int(round(math.degrees(grid.step_rad) * 1000))
    return start, step, grid.n


def reference_plan(lab, n_sensors: int, kinds, step_m: float | None = None,
                   max_m: float | None = None) -> list[tuple[str, float]]:
    """(type, range_m) of every reference scan: the references grid of the protocols config,
    from its start to each type's maximum range (or ``max_m``)."""
    step = step_m or lab.protocol.ref_step_m
    plan = []
    for kind in kinds:
        top = max_m if max_m is not None else lab.max_range_m(kind, n_sensors)
        k = int(math.floor((top - lab.protocol.ref_start_m) / step + 1e-9))
        plan += [(kind, round(lab.protocol.ref_start_m + i * step, 6)) for i in range(k + 1)]
    return plan


class FixturePlacer:
    """Places each target on an emulated rig (a new simulated world behind the device)."""

    def __init__(self, emulator, n_sensors: int, sensor, targets, seed: int):
        self.emulator, self.n, self.sensor, self.targets = emulator, n_sensors, sensor, targets
        self.seeds = np.random.SeedSequence(seed)
        self.k = 0

    def __call__(self, kind: str, range_m: float) -> bool:
        seed = int(self.seeds.spawn(1)[0].generate_state(1)[0])
        self.emulator.set_rig(target_rig(kind, range_m, self.n, self.sensor, self.targets, seed))
        self.k += 1
        return True


def prompt_placer(stdin=None, stdout=None) -> Callable[[str, float], bool]:
    """Asks the user to place each target; Enter scans, ``s`` skips, ``q`` stops."""
    stdin, stdout = stdin or sys.stdin, stdout or sys.stdout

    def place(kind: str, range_m: float) -> bool:
        stdout.write(f"place the {kind} at {range_m * 100:.1f} cm, straight ahead of the table's axis "
                     "(azimuth 0), then press Enter [s: skip, q: stop]: ")
        stdout.flush()
        answer = stdin.readline()
        if answer == "" or answer.strip().lower() == "q":
            raise ToolError("calibration stopped: nothing written")
        return answer.strip().lower() != "s"

    return place


def calibrate(rig, plan, grid, place: Callable[[str, float], bool], meta: dict, progress=None):
    """Scan every (type, range) of ``plan`` on ``grid`` (start, step, count in mdeg) after
    ``place`` says the target is there; a reference :class:`~irmap.dataset.ScanSet`."""
    from irmap_robot.turntable import SENSOR_NAMES

    from .dataset import ScanSet

    rows = []
    for i, (kind, r) in enumerate(plan):
        if not place(kind, r):
            continue
        rows.append((kind, r, rig.scan(*grid)))
        if progress:
            progress(i + 1, len(plan), kind, r)
    if not rows:
        raise ToolError("no reference was scanned: nothing written")
    n = rig.info.n_sensors
    angles = rows[0][2].table_angle_rad
    return ScanSet(scan_angle_rad=angles,
                   intensity_v=np.stack([x.intensity_v for _, _, x in rows]),
                   intensity_std_v=np.stack([x.intensity_std_v for _, _, x in rows]),
                   truth_type=np.array([k for k, _, _ in rows], dtype="U8"),
                   truth_range_m=np.array([r for _, r, _ in rows]),
                   truth_azimuth_rad=np.zeros(len(rows)), truth_reflectivity=np.ones(len(rows)),
                   sensor_names=SENSOR_NAMES[n], separation_m=rig.info.separation_m if n == 2 else 0.0, meta=meta)


def run_calibrate(args, place: Callable[[str, float], bool] | None = None) -> int:
    from irmap_robot.driver import SerialRig
    from irmap_robot.emulator import Emulator

    from .cli import _lab
    from .dataset import save

    kinds = [k.strip() for k in args.types.split(",") if k.strip()]
    from irmap_robot.world import TARGET_TYPES

    bad = [k for k in kinds if k not in TARGET_TYPES]
    if bad or not kinds:
        raise ToolError(f"--types: unknown target type {bad[0] if bad else '(none)'!r}; "
                        f"expected some of {', '.join(TARGET_TYPES)}")
    for name in ("step_cm", "max_cm"):
        v = getattr(args, name)
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ToolError(f"--{name.replace('_', '-')} must be a positive number, got {v}")
    lab = _lab(args)
    emu = None
    try:
        if args.fixture:
            n = 1 if args.rig == "single" else 2
            emu = Emulator(target_rig(kinds[0], 0.3, n, lab.sensor, lab.targets, args.seed), seed=args.seed).start()
            rig = SerialRig(emu.port, timeout_s=2.0)
            place = place or FixturePlacer(emu, n, lab.sensor, lab.targets, args.seed)
            port = "fixture"
        else:
            rig = SerialRig(args.port, timeout_s=args.timeout_s)
            place = place or prompt_placer()
            port = args.port
        try:
            n = rig.info.n_sensors
            grid = grid_mdeg(lab.protocol.grid(n))
            plan = reference_plan(lab, n, kinds, None if args.step_cm is None else args.step_cm / 100,
                                  None if args.max_cm is None else args.max_cm / 100)
            name = "references-single" if n == 1 else "references-dual"
            print(f"calibrating {rig.info.name} {rig.info.version} on {port}: {n} sensor{'s' if n > 1 else ''}, "
                  f"{len(plan)} placements, {grid[2]} positions from {grid[0] / 1000:g} deg in {grid[1] / 1000:g} deg steps",
                  flush=True)
            meta = {"protocol": name, "source": "irmap calibrate", "rig": "single" if n == 1 else "dual",
                    "port": port, "firmware": rig.info.version, "fixture": bool(args.fixture),
                    "seed": args.seed if args.fixture else None,
                    "step_cm": (args.step_cm or lab.protocol.ref_step_m * 100),
                    "range_convention": "plane: perpendicular; corner: vertex; edge: apex; cylinder: nearest surface"}
            ds = calibrate(rig, plan, grid, place, meta,
                           progress=lambda i, t, k, r: print(f"  {i}/{t} {k} at {r * 100:.1f} cm", flush=True))
            meta["link_stats"] = dict(rig.stats)
        finally:
            rig.close()
    finally:
        if emu is not None:
            emu.stop()
    path = save(ds, args.out if str(args.out).endswith(".npz") else f"{args.out}.npz")
    print(f"wrote {path} ({ds.n_scans} reference scans, {ds.n_sensors} sensor{'s' if ds.n_sensors > 1 else ''})")
    return 0

