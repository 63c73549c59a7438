"""The ``irmap`` command line: a thin layer that parses, calls the library, prints.

``main(argv) -> int`` does nothing before parsing; user errors (bad configs, corrupt
datasets, bad values) end with one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

__all__ = ["main"]


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return value


def _add_config_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("configuration (the shipped defaults when omitted)")
    g.add_argument("--sensor", metavar="YAML", help="sensor config (default: configs/sensor.yaml)")
    g.add_argument("--targets", metavar="YAML", help="targets and materials (default: configs/targets.yaml)")
    g.add_argument("--protocols", metavar="YAML", help="protocol settings (default: configs/protocols.yaml)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="irmap", description="Infrared feature mapping with IR turntable scans.")
    parser.add_argument("--version", action="version", version=f"irmap {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sim = sub.add_parser("simulate", help="simulate the papers' protocols into datasets",
                         description="Simulate the papers' protocols on the built-in rig and write datasets "
                                     "(NAME.npz + NAME.json, see docs/formats.md).")
    sim.add_argument("what", choices=("protocols", "references", "paper-a", "paper-b"),
                     help="protocols: all four datasets; references: reference scans; paper-a / paper-b: test sets")
    sim.add_argument("--rig", choices=("single", "dual"), default="single", help="references only: one sensor or two")
    sim.add_argument("--step-cm", type=_positive, help="references only: range step (default from the protocols config)")
    sim.add_argument("--seed", type=_seed, default=0, help="seed of every random draw (default 0)")
    sim.add_argument("-o", "--out", metavar="PATH",
                     help="output file (one dataset) or folder (protocols); default: data/")
    _add_config_options(sim)

    rng = sub.add_parser("ranges", help="print each target type's maximum detectable range",
                         description="Maximum detectable range per type and rig, with the criterion used.")
    _add_config_options(rng)

    fig = sub.add_parser("figures", help="draw the analogues of paper A's Figures 3-7 and paper B's Figure 3",
                         description="Simulate reference scans and draw them as PNG files.")
    fig.add_argument("--out", metavar="DIR", default="docs/figures", help="output folder (default docs/figures)")
    fig.add_argument("--seed", type=_seed, default=0)
    _add_config_options(fig)
    return parser


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("irmap")
    except Exception:
        return "unknown"


def _lab(args):
    from irmap_robot.sensor import load_sensor_config
    from irmap_robot.world import load_targets

    from .progress import Progress
    from .protocol import Lab, load_protocol_config

    return Lab(load_sensor_config(args.sensor), load_targets(args.targets), load_protocol_config(args.protocols),
               progress=Progress(enabled=not args.quiet))


def _print_limits(lab) -> None:
    from irmap_robot.world import TARGET_TYPES

    print(f"maximum detectable range (noise-free central reading >= {lab.protocol.floor_v:g} V):")
    print(f"  {'type':<9}{'one sensor':>12}{'two sensors':>13}")
    for kind in TARGET_TYPES:
        print(f"  {kind:<9}{lab.max_range_m(kind, 1) * 100:>9.1f} cm{lab.max_range_m(kind, 2) * 100:>10.1f} cm")


def _cmd_simulate(args) -> int:
    from .dataset import save

    lab = _lab(args)
    if args.what == "protocols":
        out = Path(args.out or "data")
        jobs = [("references-single", lambda: lab.references(1, args.seed)),
                ("references-dual", lambda: lab.references(2, args.seed)),
                ("paper-a", lambda: lab.paper_a(args.seed)),
                ("paper-b", lambda: lab.paper_b(args.seed))]
    else:
        name = {"references": f"references-{args.rig}"}.get(args.what, args.what)
        n = 2 if (args.what == "paper-b" or (args.what == "references" and args.rig == "dual")) else 1
        make = {"references": lambda: lab.references(n, args.seed, None if args.step_cm is None else args.step_cm / 100),
                "paper-a": lambda: lab.paper_a(args.seed), "paper-b": lambda: lab.paper_b(args.seed)}[args.what]
        target = Path(args.out) if args.out else Path("data") / f"{name}.npz"
        out, jobs = target.parent, [(target.stem, make)]
    print(f"seed {args.seed}")
    _print_limits(lab)
    for name, make in jobs:
        ds = make()
        path = save(ds, out / f"{name}.npz")
        print(f"wrote {path} ({ds.n_scans} scans, {ds.n_sensors} sensor{'s' if ds.n_sensors > 1 else ''}, "
              f"{ds.scan_angle_rad.size} positions, seed {ds.meta['seed']})")
        if "azimuth_deg" in ds.meta:
            az = ds.meta["azimuth_deg"]
            for kind, rr in ds.meta["ranges_cm"].items():
                a = az[kind] if isinstance(az, dict) else az
                print(f"  {kind:<9} range {rr[0]:5.1f}-{rr[1]:5.1f} cm   azimuth {a[0]:6.1f} to {a[1]:5.1f} deg")
    return 0


def _cmd_ranges(args) -> int:
    _print_limits(_lab(args))
    return 0


def _cmd_figures(args) -> int:
    from .figures import draw_dual_figure, draw_paper_a_figures

    lab = _lab(args)
    paths = draw_paper_a_figures(lab.references(1, args.seed), args.out)
    paths.append(draw_dual_figure(lab.paper_b(args.seed), args.out))
    for p in paths:
        print(f"wrote {p}")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from irmap_robot.config import ConfigError

    from .dataset import DatasetError

    try:
        return {"simulate": _cmd_simulate, "ranges": _cmd_ranges, "figures": _cmd_figures}[args.command](args)
    except (ConfigError, DatasetError) as exc:
        print(f"irmap: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:              # the reader went away (| head): not an error
        sys.stdout = open(os.devnull, "w")
        return 0
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"irmap: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("irmap: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
