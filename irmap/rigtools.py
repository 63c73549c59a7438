"""The rig's command-line tools: ``irmap emulate`` (the device emulator on a pty) and
``irmap calibrate`` (reference scans from a rig, written as a dataset).

Both are thin: the emulator is :class:`irmap_robot.emulator.Emulator`, the rig
:class:`irmap_robot.driver.SerialRig`, the dataset :mod:`irmap.dataset`. ``cli.py`` registers
the commands with :func:`add_commands` and calls :func:`run_emulate` / :func:`run_calibrate`.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

__all__ = ["add_commands", "run_emulate", "run_calibrate", "calibrate", "reference_ranges", "grid_mdeg",
           "StopRule", "Faintness", "Series", "FixturePlacer", "target_rig", "ToolError"]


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
                         description="Scan each target type (and the edge turned by each --edge-yaw-deg) from the "
                                     "references grid's start range outward (configs/protocols.yaml references:) until "
                                     "its return is too faint to be detected, prompting you to place the target, and "
                                     "write a reference dataset (NAME.npz + NAME.json) of one surface for irmap "
                                     "classify --refs and the room detector.")
    src = cal.add_mutually_exclusive_group(required=True)
    src.add_argument("--port", metavar="URL", help="the rig's serial port (a device path or a pyserial URL)")
    src.add_argument("--fixture", action="store_true",
                     help="scripted: an emulated rig places each target itself (unattended; for tests)")
    cal.add_argument("--out", required=True, metavar="PATH", help="output dataset (DIR/NAME or DIR/NAME.npz)")
    cal.add_argument("--rig", choices=("single", "dual"), default="single",
                     help="--fixture only: the emulated rig's sensors (default single)")
    cal.add_argument("--step-cm", type=float, help="range step (default from the protocols config)")
    cal.add_argument("--max-cm", type=float,
                     help="farthest range of every type (default: the protocols config's detection.search_max_cm); "
                          "each type stops sooner where its return is too faint (--stop-sigmas)")
    cal.add_argument("--types", default="plane,corner,edge,cylinder", help="comma-separated target types")
    cal.add_argument("--surface", metavar="NAME",
                     help="what the targets are made of, recorded as meta surface (--fixture: a material of the "
                          "targets config, which every type is then made of)")
    cal.add_argument("--cylinder-radius-cm", metavar="R",
                     help="the cylinder's radius (default: the targets config's; --fixture: the simulated one's)")
    cal.add_argument("--edge-yaw-deg", metavar="LIST",
                     help="also scan the edge turned by each of these angles about its apex, counter-clockwise "
                          "seen from above (comma-separated, e.g. -40,-30,-20,-10,10,20,30,40)")
    cal.add_argument("--half-width-deg", metavar="W",
                     help="scan from -W to +W deg (default: the protocols config's grid)")
    cal.add_argument("--step-deg", metavar="S", help="the table's step (default: the protocols config's grid)")
    cal.add_argument("--stop-sigmas", metavar="K", default="3",
                     help="a type's ranges end at the first whose peak reads below K single-sample noise sigmas "
                          "(default 3; see docs/rig.md)")
    cal.add_argument("--seed", type=_count, default=0, help="--fixture only: seed of the emulated physics")
    cal.add_argument("--timeout-s", type=_timeout, default=2.0, help="--port only: the driver's timeout (default 2)")
    # "--edge-yaw-deg -40,-30" : argparse before Python 3.13 takes "-40,-30" for an option;
    # 3.13 reads any "-<digit>..." as a value when no option looks like a number, as here
    cal._negative_number_matcher = re.compile(r"-\.?\d")
    add_config_options(cal)


# -- emulate -------------------------------------------------------------------------------------
def target_rig(kind: str, range_m: float, n_sensors: int, sensor, targets, seed: int, orientation_rad: float = 0.0):
    """A SimulatedRig with one reference target at azimuth 0, the table at the origin; a corner
    or an edge turned by ``orientation_rad`` about its vertex, counter-clockwise
    (:func:`irmap_robot.world.target_world`)."""
    from irmap_robot.rig import OdometryNoise, SimulatedRig
    from irmap_robot.world import target_world

    return SimulatedRig(target_world(kind, range_m, 0.0, targets, orientation_rad=orientation_rad), sensor,
                        n_sensors, (0.0, 0.0, 0.0), (0.0, 0.0), OdometryNoise(0.0, 0.0, 0.0, 0.0), seed)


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


def reference_ranges(start_m: float, step_m: float, top_m: float) -> list[float]:
    """(k,) the ranges a reference series may visit: ``start_m`` outward in ``step_m`` steps,
    up to ``top_m`` included (to 1e-9 of a step), in metres rounded to the micrometre."""
    k = int(math.floor((top_m - start_m) / step_m + 1e-9))
    return [round(start_m + i * step_m, 6) for i in range(max(k + 1, 0))]


class Faintness(NamedTuple):
    """How one scan's return stands against its own noise (:meth:`StopRule.assess`).

    peak_v : the highest mean reading over sensors and positions, above the lower rail
    sigma_v : the single-sample noise sigma, the median sample deviation where the reading
        stands clear of the rails (NaN when no position does)
    clear : how many positions (over sensors) stand clear; too_faint : the verdict
    saturated : no position stands clear, and some reading is at the upper rail
    """

    peak_v: float
    sigma_v: float
    clear: int
    too_faint: bool
    saturated: bool = False


@dataclass(frozen=True)
class StopRule:
    """When a reference series ends: at the first range whose return is too faint to be
    detected, judged from the scan alone (its means and its samples' deviations).

    A position stands *clear of the rails* when its samples' deviation ``s`` is positive and
    its mean reading ``m`` lies at least ``clear_sigmas`` of that deviation inside both rails:
    ``floor_v + clear_sigmas * s <= m <= ceiling_v - clear_sigmas * s``. There the samples are
    not clipped (a normal 2 sigmas from a rail loses 2 % of its deviation to it), so the
    median ``s`` over the clear positions of every sensor is the single-sample noise sigma.
    The return is too faint when its peak, the highest mean over sensors and positions, reads
    less than ``sigmas`` sigmas above the lower rail: one un-averaged reading could then not
    tell it from nothing (the protocols config's detection floor, 0.3 V = 3 sigmas of 0.1 V,
    says the same for the simulated sensor). When no position stands clear, sigma is unknown:
    the return is bright if some reading is pinned at the upper rail (a close target that
    saturates the whole scan: within ``clear_sigmas`` deviations of it, or with every sample
    alike in the upper half), and too faint otherwise (all of it lies at the lower rail).

    floor_v, ceiling_v : the readings' rails (the sensor config's lower rail and the lower of
    its saturation and its A/D's top)
    """

    floor_v: float
    ceiling_v: float
    sigmas: float = 3.0
    clear_sigmas: float = 2.0

    def assess(self, intensity_v: np.ndarray, intensity_std_v: np.ndarray, double_humped: bool = False) -> Faintness:
        """The verdict on one scan: ``intensity_v``, ``intensity_std_v`` : (s, p) volts. For a
        ``double_humped`` return (a corner) the reading judged is each sensor's dip between
        its two humps (the papers' central reading of a corner; the faintest sensor's), for
        the dip is what fades first: a corner's humps are its walls, which reach farther."""
        m = np.asarray(intensity_v, dtype=float)
        sd = np.asarray(intensity_std_v, dtype=float)
        clear = (sd > 0) & (m - self.clear_sigmas * sd >= self.floor_v) & (m + self.clear_sigmas * sd <= self.ceiling_v)
        peak = float(m.max()) - self.floor_v
        n = int(clear.sum())
        if n:
            sigma = float(np.median(sd[clear]))
            if double_humped:
                from .features import central_reading

                peak = min(central_reading(row, True, self.sigmas * sigma) for row in m) - self.floor_v
            return Faintness(peak, sigma, n, peak < self.sigmas * sigma)
        if not np.any(sd > 0) and np.ptp(m) > 0:
            raise ToolError("the rig reports no deviation of its samples (one sample per position?): the stop rule "
                            "estimates the noise from them")
        # pinned at the upper rail: within clear_sigmas of it, or every sample alike in its upper half
        # (the A/D's last step may lie a little below the configured saturation)
        middle = 0.5 * (self.floor_v + self.ceiling_v)
        upper = (m + self.clear_sigmas * sd > self.ceiling_v) | ((sd == 0) & (m > middle))
        saturated = bool(np.any(upper))
        return Faintness(peak, math.nan, 0, not saturated, saturated)

    def as_meta(self) -> dict:
        return {"sigmas": self.sigmas, "clear_sigmas": self.clear_sigmas, "rails_v": [self.floor_v, self.ceiling_v],
                "rule": f"each type (and edge yaw) from the start range outward; the first range whose peak "
                        f"(max over sensors and positions of the mean reading, above the lower rail; for a corner "
                        f"the faintest sensor's dip between its humps) is below "
                        f"{self.sigmas:g} sigma ends it and is not kept; sigma: the median sample deviation over "
                        f"the positions whose mean is {self.clear_sigmas:g} of their own deviations inside both rails"}


class Series(NamedTuple):
    """One reference series: a target type, turned by ``orientation_rad`` about its vertex
    (counter-clockwise seen from above; 0: facing the table along its bisector)."""

    kind: str
    orientation_rad: float = 0.0

    @property
    def label(self) -> str:
        return self.kind + (f" turned {math.degrees(self.orientation_rad):+g} deg" if self.orientation_rad else "")


class FixturePlacer:
    """Places each target on an emulated rig (a new simulated world behind the device)."""

    def __init__(self, emulator, n_sensors: int, sensor, targets, seed: int):
        self.emulator, self.n, self.sensor, self.targets = emulator, n_sensors, sensor, targets
        self.seeds = np.random.SeedSequence(seed)
        self.k = 0

    def __call__(self, kind: str, range_m: float, orientation_rad: float = 0.0) -> bool:
        seed = int(self.seeds.spawn(1)[0].generate_state(1)[0])
        self.emulator.set_rig(target_rig(kind, range_m, self.n, self.sensor, self.targets, seed, orientation_rad))
        self.k += 1
        return True


def prompt_placer(stdin=None, stdout=None) -> Callable[[str, float, float], bool]:
    """Asks the user to place each target; Enter scans, ``s`` skips, ``q`` stops."""
    stdin, stdout = stdin or sys.stdin, stdout or sys.stdout

    def place(kind: str, range_m: float, orientation_rad: float = 0.0) -> bool:
        turn = (f", turned {math.degrees(orientation_rad):+g} deg about its apex (counter-clockwise seen from above, "
                "from facing the axis along its bisector)" if orientation_rad else "")
        stdout.write(f"place the {kind} at {range_m * 100:.1f} cm{turn}, straight ahead of the table's axis "
                     "(azimuth 0), then press Enter [s: skip, q: stop]: ")
        stdout.flush()
        answer = stdin.readline()
        if answer == "" or answer.strip().lower() == "q":
            raise ToolError("calibration stopped: nothing written")
        return answer.strip().lower() != "s"

    return place


def calibrate(rig, series: Sequence[Series], ranges_m: Sequence[float], grid: tuple[int, int, int],
              place: Callable[[str, float, float], bool], stop: StopRule, meta: dict, progress=None, say=None):
    """Scan each series outward over ``ranges_m`` on ``grid`` (start, step, count in mdeg),
    after ``place(kind, range_m, orientation_rad)`` says the target is there (False: skipped),
    until ``stop`` finds a return too faint; a reference :class:`~irmap.dataset.ScanSet`.

    A type's series run together, range by range (a person turns the edge through its yaws
    before moving it); the scans are stored series by series, each by range, the too faint
    one left out. ``meta`` gains ``reach``: per series its type, yaw, farthest kept range and
    why it ended. ``progress(i, series, range_m)`` after each scan, ``say(text)`` at each end.
    """
    from irmap_robot.turntable import SENSOR_NAMES

    from .dataset import ScanSet

    rows: dict[Series, list] = {s: [] for s in series}
    ended: dict[Series, dict] = {}
    i = 0
    for kind in dict.fromkeys(s.kind for s in series):
        alive = [s for s in series if s.kind == kind]
        for r in ranges_m:
            for s in list(alive):
                if not place(kind, r, s.orientation_rad):
                    continue
                x = rig.scan(*grid)
                i += 1
                if progress:
                    progress(i, s, r)
                f = stop.assess(x.intensity_v, x.intensity_std_v, double_humped=kind == "corner")
                if f.too_faint:
                    alive.remove(s)
                    ended[s] = {"stop": "too faint", "faint_cm": round(r * 100, 4), "peak_v": round(f.peak_v, 4),
                                "sigma_v": None if math.isnan(f.sigma_v) else round(f.sigma_v, 4)}
                    if say:
                        why = (f"peak {f.peak_v:.3f} V < {stop.sigmas:g} x {f.sigma_v:.3f} V" if f.clear else
                               "no reading stands clear of the rails")
                        last = rows[s][-1][0] * 100 if rows[s] else None
                        say(f"  {s.label}: too faint at {r * 100:.1f} cm ({why}): "
                            + (f"farthest {last:.1f} cm" if last is not None else "nothing kept"))
                else:
                    rows[s].append((r, x))
            if not alive:
                break
    reach = []
    for s in series:
        kept = rows[s]
        end = ended.get(s, {"stop": "last range"})
        reach.append({"type": s.kind, "yaw_deg": round(math.degrees(s.orientation_rad), 6),
                      "farthest_cm": round(kept[-1][0] * 100, 4) if kept else None, "scans": len(kept), **end})
    flat = [(s, r, x) for s in series for r, x in rows[s]]
    if not flat:
        raise ToolError("no reference was scanned (or every one was too faint): nothing written")
    n = rig.info.n_sensors
    return ScanSet(scan_angle_rad=flat[0][2].table_angle_rad,
                   intensity_v=np.stack([x.intensity_v for _, _, x in flat]),
                   intensity_std_v=np.stack([x.intensity_std_v for _, _, x in flat]),
                   truth_type=np.array([s.kind for s, _, _ in flat], dtype="U8"),
                   truth_range_m=np.array([r for _, r, _ in flat]),
                   truth_azimuth_rad=np.zeros(len(flat)), truth_reflectivity=np.ones(len(flat)),
                   truth_orientation_rad=np.array([s.orientation_rad for s, _, _ in flat]),
                   sensor_names=SENSOR_NAMES[n], separation_m=rig.info.separation_m if n == 2 else 0.0,
                   meta={**meta, "reach": reach})


# -- calibrate: the options ----------------------------------------------------------------------
def _number(text, option: str, what: str, low: float | None = 0.0, high: float | None = None) -> float:
    """``text`` as a finite number in (low, high] (None: unbounded); ToolError naming ``option``."""
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise ToolError(f"{option}: expected {what}, got {text!r}") from None
    if not (math.isfinite(v) and (low is None or v > low) and (high is None or v <= high)):
        bounds = ("" if low is None else f"> {low:g}", "" if high is None else f"<= {high:g}")
        bound = " and ".join(b for b in bounds if b)
        raise ToolError(f"{option}: expected {what} {bound}".rstrip() + f", got {text!r}")
    return v


def _mdeg(v_deg: float, option: str) -> int:
    m = v_deg * 1000
    if abs(m - round(m)) > 1e-6:
        raise ToolError(f"{option}: the table moves in whole millidegrees, got {v_deg:g} deg")
    return int(round(m))


_MAX_YAW_DEG = 45.0        # beyond it the edge's apex hides behind a face: no longer an edge's return


def _yaws(text: str | None) -> list[float]:
    """The --edge-yaw-deg list in degrees, in the order given."""
    if text is None:
        return []
    out = []
    for part in text.split(","):
        v = _number(part.strip(), "--edge-yaw-deg", "angles in degrees", low=None)
        if v == 0 or abs(v) > _MAX_YAW_DEG:
            raise ToolError(f"--edge-yaw-deg: each yaw must be non-zero (the plan scans the edge unturned) and within "
                            f"+-{_MAX_YAW_DEG:g} deg (beyond, the apex hides behind a face), got {part.strip()!r}")
        if v in out:
            raise ToolError(f"--edge-yaw-deg: {part.strip()} is given twice")
        out.append(v)
    return out


def _grid_option(args, default) -> tuple[tuple[int, int, int], dict]:
    """The scan grid (start_mdeg, step_mdeg, count) from --half-width-deg and --step-deg,
    either defaulting to the protocol grid ``default`` (start, step, count in mdeg), and its meta."""
    from irmap_robot.device import MAX_POSITIONS

    if args.half_width_deg is None and args.step_deg is None:
        start, step, count = default
        return default, {"from": "protocols config", "start_mdeg": start, "step_mdeg": step, "count": count,
                         "half_width_deg": max(-start, start + step * (count - 1)) / 1000, "step_deg": step / 1000}
    d_start, d_step, d_count = default
    half = (_mdeg(_number(args.half_width_deg, "--half-width-deg", "degrees", high=180.0), "--half-width-deg")
            if args.half_width_deg is not None else max(-d_start, d_start + d_step * (d_count - 1)))
    step = (_mdeg(_number(args.step_deg, "--step-deg", "degrees", high=180.0), "--step-deg")
            if args.step_deg is not None else d_step)
    if half % step:
        raise ToolError(f"--half-width-deg {half / 1000:g} is not a whole number of {step / 1000:g} deg steps "
                        "(--step-deg)")
    count = 2 * half // step + 1
    if count > MAX_POSITIONS:
        raise ToolError(f"--half-width-deg {half / 1000:g} in {step / 1000:g} deg steps is {count} positions; "
                        f"a scan holds at most {MAX_POSITIONS}")
    return (-half, step, count), {"from": "options", "start_mdeg": -half, "step_mdeg": step, "count": count,
                                  "half_width_deg": half / 1000, "step_deg": step / 1000}


_NAME = re.compile(r"[A-Za-z0-9_.+-]+")


def _surface(args, targets, kinds):
    """(targets the fixture scans, the surface name or None, the cylinder radius in m)."""
    from irmap_robot.world import TARGET_TYPES

    if args.cylinder_radius_cm is None and not args.fixture and "cylinder" in kinds:
        raise ToolError("--cylinder-radius-cm: give the radius of the cylinder you will place (a real rig's "
                        "targets are yours; irmap cannot know it)")
    radius = (targets.cylinder_radius_m if args.cylinder_radius_cm is None else
              _number(args.cylinder_radius_cm, "--cylinder-radius-cm", "a radius in cm") / 100)
    name = args.surface
    if name is not None:
        if not _NAME.fullmatch(name):
            raise ToolError(f"--surface: expected a name of letters, digits and _ . + -, got {name!r}")
        if args.fixture:
            if name not in targets.materials:
                raise ToolError(f"--surface: {name!r} is not a material of {targets.source} "
                                f"(it has {', '.join(targets.materials)})")
            m = targets.materials[name]
            targets = dataclasses.replace(targets, material={k: m for k in TARGET_TYPES})
    elif args.fixture:                   # the simulated targets' material, when they share one
        names = {targets.material[k].name for k in kinds}
        name = names.pop() if len(names) == 1 else None
    return dataclasses.replace(targets, cylinder_radius_m=radius), name, radius


def _series_name(reach: dict) -> str:
    return reach["type"] + (f" {reach['yaw_deg']:+g} deg" if reach["yaw_deg"] else "")


def run_calibrate(args, place: Callable[[str, float, float], bool] | None = None) -> int:
    from irmap_robot.driver import SerialRig
    from irmap_robot.emulator import Emulator
    from irmap_robot.world import TARGET_TYPES

    from .cli import _lab
    from .dataset import save

    kinds = [k.strip() for k in args.types.split(",") if k.strip()]
    bad = [k for k in kinds if k not in TARGET_TYPES]
    if bad or not kinds:
        raise ToolError(f"--types: unknown target type {bad[0] if bad else '(none)'!r}; "
                        f"expected some of {', '.join(TARGET_TYPES)}")
    twice = [k for i, k in enumerate(kinds) if k in kinds[:i]]
    if twice:
        raise ToolError(f"--types: {twice[0]} is given twice")
    for name in ("step_cm", "max_cm"):
        v = getattr(args, name)
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ToolError(f"--{name.replace('_', '-')} must be a positive number, got {v}")
    yaws = _yaws(args.edge_yaw_deg)
    if yaws and "edge" not in kinds:
        raise ToolError("--edge-yaw-deg turns the edge, which --types leaves out")
    sigmas = _number(args.stop_sigmas, "--stop-sigmas", "a number of noise sigmas")
    for name in ("half_width_deg", "step_deg"):       # checked before a rig is opened; combined below
        if getattr(args, name) is not None:
            _mdeg(_number(getattr(args, name), f"--{name.replace('_', '-')}", "degrees", high=180.0),
                  f"--{name.replace('_', '-')}")
    lab = _lab(args)
    targets, surface, radius = _surface(args, lab.targets, kinds)
    el = lab.sensor.electronics
    stop = StopRule(max(el.floor_v, el.adc_min_v), min(el.saturation_v, el.adc_max_v), sigmas)
    series = [Series(k) for k in kinds]
    if yaws:                                   # each turned edge right after the edge
        at = kinds.index("edge") + 1
        series[at:at] = [Series("edge", math.radians(y)) for y in yaws]
    step_m = lab.protocol.ref_step_m if args.step_cm is None else args.step_cm / 100
    top_m = lab.protocol.search_max_m if args.max_cm is None else args.max_cm / 100
    ranges = reference_ranges(lab.protocol.ref_start_m, step_m, top_m)
    if not ranges:
        raise ToolError(f"--max-cm {args.max_cm:g} is closer than the first range, "
                        f"{lab.protocol.ref_start_m * 100:g} cm")
    emu = None
    try:
        if args.fixture:
            n = 1 if args.rig == "single" else 2
            emu = Emulator(target_rig(kinds[0], 0.3, n, lab.sensor, targets, args.seed), seed=args.seed).start()
            rig = SerialRig(emu.port, timeout_s=2.0)
            place = place or FixturePlacer(emu, n, lab.sensor, targets, args.seed)
            port = "fixture"
        else:
            rig = SerialRig(args.port, timeout_s=args.timeout_s)
            place = place or prompt_placer()
            port = args.port
        try:
            n = rig.info.n_sensors
            grid, grid_meta = _grid_option(args, grid_mdeg(lab.protocol.grid(n)))
            name = "references-single" if n == 1 else "references-dual"
            turned = f" (the edge also turned {','.join(f'{y:+g}' for y in yaws)} deg)" if yaws else ""
            print(f"calibrating {rig.info.name} {rig.info.version} on {port}: {n} sensor{'s' if n > 1 else ''}, "
                  f"{', '.join(kinds)}{turned} from {ranges[0] * 100:g} cm in {step_m * 100:g} cm steps until too "
                  f"faint (peak < {sigmas:g} sigma) or {ranges[-1] * 100:g} cm; {grid[2]} positions from "
                  f"{grid[0] / 1000:g} deg in {grid[1] / 1000:g} deg steps", flush=True)
            meta = {"protocol": name, "source": "irmap calibrate", "rig": "single" if n == 1 else "dual",
                    "port": port, "firmware": rig.info.version, "fixture": bool(args.fixture),
                    "seed": args.seed if args.fixture else None,
                    **({"surface": surface} if surface is not None else {}),
                    "cylinder_radius_m": radius,
                    "edge_yaw_deg": yaws,
                    "grid": grid_meta,
                    "start_cm": round(ranges[0] * 100, 4), "step_cm": round(step_m * 100, 4),
                    "max_cm": args.max_cm, "last_range_cm": round(ranges[-1] * 100, 4),
                    "stop_rule": stop.as_meta(),
                    "range_convention": "plane: perpendicular; corner: vertex; edge: apex; cylinder: nearest surface",
                    "orientation_convention": "edge yaw: turned about its apex, counter-clockwise seen from above, "
                                              "from facing the table's axis along its bisector"}
            if args.fixture:
                meta["simulator"] = {"sensor_config": lab.sensor.source, "targets_config": targets.source}
            ds = calibrate(rig, series, ranges, grid, place, stop, meta,
                           progress=lambda i, s, r: print(f"  {i} {s.kind} at {r * 100:.1f} cm"
                                                          + (f", turned {math.degrees(s.orientation_rad):+g} deg"
                                                             if s.orientation_rad else ""), flush=True),
                           say=lambda text: print(text, flush=True))
            ds.meta["link_stats"] = dict(rig.stats)
        finally:
            rig.close()
    finally:
        if emu is not None:
            emu.stop()
    path = save(ds, args.out if str(args.out).endswith(".npz") else f"{args.out}.npz")
    counts = ", ".join(f"{_series_name(r)}: {r['scans']}" for r in ds.meta["reach"])
    print(f"wrote {path} ({ds.n_scans} reference scans, {ds.n_sensors} sensor{'s' if ds.n_sensors > 1 else ''}; "
          f"{counts})")
    return 0
