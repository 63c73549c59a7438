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

import numpy as np

__all__ = ["main"]


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def _integer(minimum: int, what: str, at_least: str):
    """An argparse type: an integer >= ``minimum``; the errors say "expected <what>" for text
    that is no integer and "expected <at_least>" for one too small."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected {at_least}, got {text!r}")
        return value

    return parse


_seed = _integer(0, "a non-negative integer", "a non-negative integer")
_workers = _integer(1, "a number of processes", "at least 1 process")


def _add_config_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("configuration (the shipped defaults when omitted)")
    g.add_argument("--sensor", metavar="YAML", help="sensor config (default: configs/sensor.yaml)")
    g.add_argument("--targets", metavar="YAML", help="targets and materials (default: configs/targets.yaml)")
    g.add_argument("--protocols", metavar="YAML", help="protocol settings (default: configs/protocols.yaml)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")


def _default_workers() -> int:
    """The cores this process may run on (its affinity, not the machine's count), at most 4."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(4, cores))


def _seed_range(text: str) -> list[int]:
    try:
        a, _, b = text.partition("-")
        lo, hi = int(a), int(b or a)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seeds as A-B, got {text!r}") from None
    if lo < 0 or hi < lo:
        raise argparse.ArgumentTypeError(f"expected 0 <= A <= B, got {text!r}")
    return list(range(lo, hi + 1))


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and 0 <= value < 1):
        raise argparse.ArgumentTypeError(f"expected a fraction in [0, 1), got {text!r}")
    return value


def _add_method_options(p: argparse.ArgumentParser, allow_all: bool = False) -> None:
    from .classify import METHODS

    p.add_argument("--method", required=True, choices=METHODS + (("all",) if allow_all else ()),
                   help="all: every method on the same datasets, with a summary" if allow_all else None)
    p.add_argument("--thresholds", choices=("learned", "paper"), default="learned",
                   help="rules only: thresholds determined from the references (default) or paper B's 6.75 deg / 0.65")


def _method_names() -> tuple:
    from .classify import METHODS

    return METHODS


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="irmap", description="Infrared feature mapping with IR turntable scans.")
    parser.add_argument("--version", action="version", version=f"irmap {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sim = sub.add_parser("simulate", help="simulate the papers' protocols into datasets",
                         description="Simulate the papers' protocols on the built-in rig and write datasets "
                                     "(NAME.npz + NAME.json, see docs/formats.md).")
    sim.add_argument("what", choices=("protocols", "references", "paper-a", "paper-b", "paper-a-hard", "paper-b-hard"),
                     help="protocols: the papers' four datasets; references: reference scans; paper-a / paper-b: "
                          "test sets; paper-a-hard / paper-b-hard: the same with nuisances")
    sim.add_argument("--rig", choices=("single", "dual"), default="single", help="references only: one sensor or two")
    sim.add_argument("--step-cm", type=_positive, help="references only: range step (default from the protocols config)")
    sim.add_argument("--seed", type=_seed, default=0, help="seed of every random draw (default 0)")
    sim.add_argument("-o", "--out", metavar="PATH",
                     help="output file (one dataset) or folder (protocols); default: data/")
    _add_config_options(sim)

    rng = sub.add_parser("ranges", help="print each target type's maximum detectable range",
                         description="Maximum detectable range per type and rig, with the criterion used.")
    _add_config_options(rng)

    cls = sub.add_parser("classify", help="classify and locate every scan of a dataset",
                         description="Classify each scan of DATASET against the reference set REFS; one "
                                     "result per scan: type, range_cm, azimuth_deg, confidence.")
    cls.add_argument("dataset", metavar="DATASET", help="scans to classify (NAME.npz, see docs/formats.md)")
    cls.add_argument("--refs", required=True, metavar="REFS", help="reference scans (NAME.npz)")
    _add_method_options(cls)
    cls.add_argument("--json", action="store_true", help="print a JSON list of {type, range_cm, azimuth_deg, confidence}")

    ev = sub.add_parser("evaluate", help="score a method on a paper's protocol, beside the paper's figures",
                        description="Simulate a protocol's references and test set (or take given ones), classify the "
                                    "tests and print the confusion matrix and errors in the papers' layout.")
    ev.add_argument("--protocol", required=True, choices=("paper-a", "paper-b", "paper-a-hard", "paper-b-hard"))
    _add_method_options(ev, allow_all=True)
    ev.add_argument("--seed", type=_seed, default=0, help="seed of the simulated datasets (default 0)")
    ev.add_argument("--seeds", type=_seed_range, metavar="A-B", help="several seeds, pooled (e.g. 0-4)")
    ev.add_argument("--reflectivity-spread", type=_fraction, default=0.0, metavar="F",
                    help="test targets' reflectivity drawn in [1-F, 1+F] of the references' (the harder set)")
    ev.add_argument("--refs", metavar="REFS", help="reference dataset instead of simulating one")
    ev.add_argument("--tests", metavar="TESTS", help="test dataset instead of simulating one")
    ev.add_argument("--json", action="store_true", help="print the report as JSON")
    ev.add_argument("--no-bound", action="store_true",
                    help="skip the Cramer-Rao bound (the error / bound columns) of simulated test sets")
    _add_config_options(ev)

    lim = sub.add_parser("limits", help="the Cramer-Rao bound of range and azimuth beside each method's error",
                         description="For each type, the Cramer-Rao bound of range and azimuth over the protocol's "
                                     "draws (the simulator's forward model, the nuisances as unknowns with their "
                                     "priors), as the mean absolute error of an efficient estimator, beside each "
                                     "method's mean absolute error on the same scans.")
    lim.add_argument("--protocol", required=True, choices=("paper-a", "paper-b", "paper-a-hard", "paper-b-hard"))
    lim.add_argument("--method", default="all", choices=_method_names() + ("all", "none"),
                     help="methods to score beside the bound (default all; none: the bound only)")
    lim.add_argument("--seed", type=_seed, default=0, help="seed of the simulated datasets (default 0)")
    lim.add_argument("--seeds", type=_seed_range, metavar="A-B", help="several seeds, pooled (e.g. 0-4)")
    lim.add_argument("--json", action="store_true", help="print the bounds and errors as JSON")
    _add_config_options(lim)

    fig = sub.add_parser("figures", help="draw the analogues of paper A's Figures 3-7 and paper B's Figure 3",
                         description="Simulate reference scans and draw them as PNG files.")
    fig.add_argument("--out", metavar="DIR", default="docs/figures", help="output folder (default docs/figures)")
    fig.add_argument("--seed", type=_seed, default=0)
    _add_config_options(fig)

    run = sub.add_parser("run", help="run a mapping session (the simulated robot, or the rig the config names)",
                         description="Drive the config's trajectory, scan at every stop, detect, map; write the "
                                     "session log, the map and, when the truth is known, metrics.json.")
    run.add_argument("--config", required=True, metavar="YAML", help="session config, e.g. configs/room.yaml")
    run.add_argument("--out", metavar="DIR", help="output folder (default logs/<config>-seed<seed>)")
    run.add_argument("--seed", type=_seed, help="seed of the scan noise and odometry errors (default: the config's)")
    _add_session_options(run)

    rep = sub.add_parser("replay", help="re-run detection and mapping from a session log",
                         description="Re-run segmentation, classification and mapping from a log's raw scans, "
                                     "with the settings it was made with or others (--set).")
    rep.add_argument("log", metavar="LOG", help="a session log (session.jsonl) or the folder holding one")
    rep.add_argument("--out", metavar="DIR", help="write the replayed map and metrics here")
    rep.add_argument("--workers", type=_workers, default=_default_workers(), metavar="N",
                     help="processes detecting ahead of the mapper; the map is the same for any N "
                          "(default: the cores, at most 4)")
    _add_session_options(rep)

    exp = sub.add_parser("export", help="export a feature map for navigation",
                         description="Export the map of a map.json, a session folder or a session log "
                                     "(replayed) as GeoJSON, a nav2 occupancy map, landmark JSON or a PNG.")
    exp.add_argument("source", metavar="MAP_OR_LOG", help="map.json, session.jsonl, or a session folder")
    exp.add_argument("--format", required=True, choices=("geojson", "nav2", "json", "png"))
    exp.add_argument("-o", "--output", required=True, metavar="PATH",
                     help="output file (nav2: the .yaml; its .pgm is written beside it)")
    exp.add_argument("--resolution-cm", type=_positive, default=5.0, help="nav2 cell size (default 5 cm)")
    exp.add_argument("-q", "--quiet", action="store_true", help="no progress bars")

    mrg = sub.add_parser("merge", help="align and fuse feature maps of sessions that started apart",
                         description="Align each map to the first from the landmarks they share (a robust "
                                     "estimate that survives wrong candidate matches), fuse them and write one "
                                     "map in the first map's frame (map.json format).")
    mrg.add_argument("maps", nargs="+", metavar="MAP", help="map.json files or session folders holding one (two or more)")
    mrg.add_argument("-o", "--output", required=True, metavar="MERGED", help="the merged map (a map.json)")

    from .rigtools import add_commands

    add_commands(sub, _add_config_options)
    return parser


def _add_session_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config setting, e.g. --set mapping.mode=known (repeatable)")
    p.add_argument("--refs", action="append", metavar="[SURFACE=]PATH",
                   help="a reference dataset (irmap calibrate's NAME.npz) to detect with, replacing the config's "
                        "(or the log's) references; SURFACE names it (default: the dataset's own name); repeatable")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    g = p.add_argument_group("Rerun (by default the recording is saved as session.rrd in the output folder)")
    g.add_argument("--spawn", action="store_true", help="start a Rerun viewer and stream to it (needs a display)")
    g.add_argument("--connect", metavar="URL", nargs="?", const="rerun+http://127.0.0.1:9876/proxy",
                   help="stream to a running viewer (default rerun+http://127.0.0.1:9876/proxy)")
    g.add_argument("--serve", action="store_true", help="serve the web viewer on this machine")
    g.add_argument("--save", metavar="RRD", help="save the recording here")
    g.add_argument("--no-rerun", action="store_true", help="no Rerun recording at all")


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
        n = 2 if (args.what.startswith("paper-b") or (args.what == "references" and args.rig == "dual")) else 1
        make = (lambda: lab.references(n, args.seed, None if args.step_cm is None else args.step_cm / 100)) \
            if args.what == "references" else (lambda: lab.test_set(args.what, args.seed))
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


def _classifier(refs, args):
    from .classify import Classifier

    return Classifier(refs, args.method, thresholds=args.thresholds)


def _cmd_classify(args) -> int:
    import json

    from .dataset import load

    scans, refs = load(args.dataset), load(args.refs)
    clf = _classifier(refs, args)
    dets = clf.classify(scans)
    if args.json:
        print(json.dumps([d.as_json() for d in dets]))
        return 0
    known = np.any(scans.truth_type != "")
    print(f"{'scan':>5} {'type':<10}{'range cm':>9}{'azim deg':>10}{'conf':>7}" + ("   truth" if known else ""))
    for i, d in enumerate(dets):
        j = d.as_json()
        rng = "-" if j["range_cm"] is None else f"{j['range_cm']:.2f}"
        az = "-" if j["azimuth_deg"] is None else f"{j['azimuth_deg']:.2f}"
        line = f"{i:>5} {d.type:<10}{rng:>9}{az:>10}{j['confidence']:>7.3f}"
        if known and scans.truth_type[i]:
            line += (f"   {scans.truth_type[i]} {scans.truth_range_m[i] * 100:.2f} cm "
                     f"{math.degrees(scans.truth_azimuth_rad[i]):.2f} deg")
        print(line)
    return 0


def _cmd_evaluate(args) -> int:
    import json

    from .classify import METHODS, Classifier
    from .dataset import load
    from .evaluate import PAPER_FIGURES, combine, format_report, public, score

    n_sensors = 1 if args.protocol.startswith("paper-a") else 2
    methods = [m for m in METHODS if not (m == "rules" and n_sensors == 1)] if args.method == "all" else [args.method]
    if args.method == "rules" and n_sensors == 1:
        raise ConfigErrorForCli("the rules method needs two sensors: use --protocol paper-b")
    if (args.refs is None) != (args.tests is None):
        raise ConfigErrorForCli("give both --refs and --tests, or neither")
    if args.refs and (args.seeds or args.seed or args.reflectivity_spread):
        raise ConfigErrorForCli("--seed, --seeds and --reflectivity-spread apply to simulated datasets, not to --refs/--tests")
    if args.seeds and args.seed:
        raise ConfigErrorForCli("give --seed or --seeds, not both")
    seeds = [None] if args.refs else (args.seeds or [args.seed])
    lab = None if args.refs else _lab(args)
    reports = {m: [] for m in methods}
    for seed in seeds:
        bounds = None
        if args.refs:
            refs, tests = load(args.refs), load(args.tests)
            if tests.n_sensors != n_sensors:
                raise ConfigErrorForCli(f"{args.tests}: {tests.n_sensors}-sensor scans, but --protocol {args.protocol} "
                                        f"is a {n_sensors}-sensor protocol")
        else:
            refs = lab.references(n_sensors, seed)
            tests = lab.test_set(args.protocol, seed, reflectivity_spread=args.reflectivity_spread)
            bounds = None if args.no_bound else lab.bounds(tests)
        for m in methods:
            clf = Classifier(refs, m, thresholds=args.thresholds)
            reports[m].append(score(clf.classify(tests), tests, bounds))
    pooled = {m: (combine(r) if len(r) > 1 else r[0]) for m, r in reports.items()}
    if args.json:
        out = {m: public(r) | {"protocol": args.protocol, "method": m, "seeds": None if args.refs else seeds,
                               "reflectivity_spread": args.reflectivity_spread} for m, r in pooled.items()}
        print(json.dumps(out if args.method == "all" else out[args.method], indent=2, allow_nan=False))
        return 0
    src = f"given datasets {args.tests}" if args.refs else "simulated, seed" + (
        f"s {seeds[0]}-{seeds[-1]} pooled" if len(seeds) > 1 else f" {seeds[0]}")
    spread = f", reflectivity +-{args.reflectivity_spread:.0%}" if args.reflectivity_spread else ""
    for m, report in pooled.items():
        thr = f" ({args.thresholds} thresholds)" if m == "rules" else ""
        print(format_report(report, args.protocol, m,
                            f"{args.protocol}, method {m}{thr}, {report['n']} scans ({src}{spread})"))
        print()
    if len(pooled) > 1:
        bounded = all("range_ratio" in r for r in pooled.values())
        print(f"{'method':<11}{'correct %':>10}{'range cm':>10}{'azim deg':>10}"
              + (f"{'r/bound':>9}{'a/bound':>9}" if bounded else "") + "   paper: correct %, range cm, azim deg")
        for m, r in pooled.items():
            p = PAPER_FIGURES.get((args.protocol, m))
            ref = f"{100 * p['accuracy']:.1f}, {p['range_mae_cm']:.2f}, {p['azimuth_mae_deg']:.2f}" if p else "-"
            print(f"{m:<11}{100 * r['accuracy']:>10.1f}{r['range_mae_cm']:>10.2f}{r['azimuth_mae_deg']:>10.2f}"
                  + (f"{r['range_ratio']:>9.1f}{r['azimuth_ratio']:>9.1f}" if bounded else "") + f"   {ref}")
        if bounded:
            r = next(iter(pooled.values()))
            print(f"bound      {'':>10}{r['range_bound_cm']:>10.4f}{r['azimuth_bound_deg']:>10.4f}   (Cramer-Rao, as a mean "
                  f"absolute error, over the scans {next(iter(pooled))} located; each ratio is over its method's own)")
    return 0


def _cmd_limits(args) -> int:
    import json

    from irmap_robot.world import TARGET_TYPES

    from .classify import METHODS, Classifier
    from .evaluate import combine, public, score
    from .protocol import protocol_sensors

    if args.seeds and args.seed:
        raise ConfigErrorForCli("give --seed or --seeds, not both")
    n_sensors = protocol_sensors(args.protocol)
    if args.method == "rules" and n_sensors == 1:
        raise ConfigErrorForCli("the rules method needs two sensors: use --protocol paper-b or paper-b-hard")
    methods = {"all": [m for m in METHODS if not (m == "rules" and n_sensors == 1)], "none": []}.get(
        args.method, [args.method])
    seeds = args.seeds or [args.seed]
    lab = _lab(args)
    bound_reports, reports = [], {m: [] for m in methods}
    for seed in seeds:
        tests = lab.test_set(args.protocol, seed)
        bounds = lab.bounds(tests, progress=f"bounds, seed {seed}")
        exact = [_exact(t, r, a) for t, r, a in zip(tests.truth_type, tests.truth_range_m, tests.truth_azimuth_rad)]
        bound_reports.append(score(exact, tests, bounds))
        if methods:
            refs = lab.references(n_sensors, seed)
            for m in methods:
                reports[m].append(score(Classifier(refs, m).classify(tests), tests, bounds))
    pool = lambda rs: combine(rs) if len(rs) > 1 else rs[0]
    bound = pool(bound_reports)
    pooled = {m: pool(r) for m, r in reports.items()}
    if args.json:
        def keys(r):
            return {t: {k: r["per_type"][t][k] for k in ("range_bound_cm", "azimuth_bound_deg", "range_mae_cm",
                                                          "azimuth_mae_deg", "range_ratio", "azimuth_ratio")}
                    for t in TARGET_TYPES} | {k: r[k] for k in ("range_bound_cm", "azimuth_bound_deg", "range_mae_cm",
                                                                 "azimuth_mae_deg", "range_ratio", "azimuth_ratio",
                                                                 "accuracy")}
        out = {"protocol": args.protocol, "seeds": seeds, "nuisances": tests.meta["nuisances"],
               "bound": {t: {k: bound["per_type"][t][k] for k in ("range_bound_cm", "azimuth_bound_deg")}
                         for t in TARGET_TYPES} | {"range_bound_cm": bound["range_bound_cm"],
                                                   "azimuth_bound_deg": bound["azimuth_bound_deg"]},
               "methods": {m: keys(r) for m, r in pooled.items()}}
        print(json.dumps(public(out), indent=2, allow_nan=False))
        return 0
    src = f"seeds {seeds[0]}-{seeds[-1]} pooled" if len(seeds) > 1 else f"seed {seeds[0]}"
    print(f"{args.protocol}, {bound['n']} scans ({src}): the Cramer-Rao bound of range and azimuth, as the mean "
          f"absolute error of an efficient unbiased estimator (sqrt(2/pi) sigma), beside each method's mean "
          f"absolute error (its ratio to the bound over the same scans)")
    nz = ", ".join(f"{k} {v:g}" for k, v in tests.meta["nuisances"].items() if v not in (0, 0.0, 1.0)) or "none"
    print(f"nuisances: {nz}")
    print(f"{'type':<10}{'':<11}{'range cm':>10}{'x bound':>9}{'azim deg':>10}{'x bound':>9}{'correct %':>11}")
    for t in [*TARGET_TYPES, None]:
        b = bound["per_type"][t] if t else bound
        print(f"{(t or 'overall'):<10}{'bound':<11}{b['range_bound_cm']:>10.4f}{'':>9}{b['azimuth_bound_deg']:>10.4f}")
        for m, r in pooled.items():
            p = r["per_type"][t] if t else r
            acc = p["correct_rate"] if t else p["accuracy"]
            print(f"{'':<10}{m:<11}{p['range_mae_cm']:>10.3f}{p['range_ratio']:>9.1f}{p['azimuth_mae_deg']:>10.3f}"
                  f"{p['azimuth_ratio']:>9.1f}{100 * acc:>11.1f}")
    return 0


def _exact(kind, range_m, azimuth_rad):
    """A detection that is the truth (for the bound's own report)."""
    from .detection import Detection

    return Detection(str(kind), float(range_m), float(azimuth_rad))


def _config_path(text: str) -> Path:
    from irmap_robot.config import default_config_path

    p = Path(text)
    if not p.exists() and default_config_path(p.name).exists():
        return default_config_path(p.name)
    return p


def _cmd_run(args) -> int:
    import time

    from .progress import Progress
    from .report import summary, write_outputs
    from .session import load_session, run, session_metrics

    overrides = list(args.set) + ([f"seed={args.seed}"] if args.seed is not None else [])
    cfg = load_session(_config_path(args.config), overrides, refs=args.refs)
    out = Path(args.out) if args.out else Path("logs") / f"{Path(cfg.source).stem}-seed{cfg.seed}"
    out.mkdir(parents=True, exist_ok=True)
    log = out / "session.jsonl"
    if log.exists():
        log.unlink()                     # a fresh session; old outputs of the folder are replaced
    progress = Progress(enabled=not args.quiet)
    rig = _open_rig(cfg)
    t0 = time.perf_counter()
    rec, view = _open_view(args, cfg, out, rig.info.table_offset_m)
    try:
        steps, detector = run(cfg, rig, log, progress=progress, on_step=view.log_step if view else None)
    finally:
        rig.close()
        if rec is not None:
            rec.disconnect()
    metrics = session_metrics(cfg, detector, steps)
    write_outputs(out, steps, metrics)
    _picture(out / "map.png", cfg, steps)
    print(f"session: seed {cfg.seed}, {Path(cfg.source).name}, output in {out}")
    print(summary(steps, metrics, time.perf_counter() - t0))
    return 0


def _open_view(args, cfg, out, table_offset_m):
    """The Rerun recording and view the options ask for (None, None with --no-rerun)."""
    if args.no_rerun:
        return None, None
    from .viewer import SessionView, open_recording

    save = args.save or (None if out is None else str(out / "session.rrd"))
    try:
        rec = open_recording("irmap", spawn=args.spawn, connect=args.connect, serve=args.serve, save=save,
                             headless=save is None and not (args.spawn or args.connect or args.serve))
    except Exception as exc:            # no viewer to spawn, a bad URL: say so, keep mapping
        raise ConfigErrorForCli(f"rerun: {exc}") from None
    view = SessionView(rec, table_offset_m, cylinder_radius_m=cfg.targets.cylinder_radius_m)
    if cfg.truth is not None:
        view.log_truth(cfg.truth)
    if cfg.saved_map:
        view.log_saved_map(list(cfg.saved_map))
    return rec, view


def _picture(path: Path, cfg, steps) -> None:
    from .export import write_png

    if steps:
        robots = sorted({s.robot for s in steps})             # a path a robot
        poses = [np.array([s.pose for s in steps if s.robot == k]) for k in robots]
        known = all(s.true_pose is not None for s in steps)
        true_poses = [np.array([s.true_pose for s in steps if s.robot == k]) for k in robots] if known else None
        write_png([lm for lm in steps[-1].landmarks if lm.confirmed], path, truth=cfg.truth,
                  poses=poses, true_poses=true_poses)


def _open_rig(cfg):
    if cfg.rig is not None:
        from irmap_robot.config import Section
        from irmap_robot.driver import SerialRig

        return SerialRig.from_config(Section(cfg.rig, cfg.source, "rig"))
    return cfg.simulated_rig()


def _log_path(text: str) -> Path:
    p = Path(text)
    if p.is_dir():
        p = p / "session.jsonl"
    return p


def _cmd_replay(args) -> int:
    import time

    from .progress import Progress
    from .report import summary, write_outputs
    from .session import replay, session_metrics

    t0 = time.perf_counter()
    log = _log_path(args.log)
    out = Path(args.out) if args.out else None
    views = {}

    def on_step(step):
        if "view" not in views:
            views["rec"], views["view"] = _open_view(args, views["cfg"], out, views["cfg"].table_offset_m)
        if views["view"] is not None:
            views["view"].log_step(step)

    def on_config(cfg):
        views["cfg"] = cfg

    try:
        cfg, steps, detector, skipped = replay(log, args.set, progress=Progress(enabled=not args.quiet),
                                               on_step=on_step, on_config=on_config, workers=args.workers,
                                               refs=args.refs)
    finally:
        if views.get("rec") is not None:
            views["rec"].disconnect()
    for s in skipped:
        where = f"line {s.line} (byte {s.offset})" if s.line > 0 else "a record"
        print(f"irmap: replay: skipped {where}: {s.reason}", file=sys.stderr)
    if not steps:
        raise ConfigErrorForCli(f"{log}: no complete scan record to replay")
    metrics = session_metrics(cfg, detector, steps)
    if out is not None:
        write_outputs(out, steps, metrics)
        _picture(out / "map.png", cfg, steps)
    print(f"replay: {len(steps)} scans of {log}" + (f", {len(skipped)} damaged line(s) skipped" if skipped else ""))
    print(summary(steps, metrics, time.perf_counter() - t0))
    return 0


def _cmd_export(args) -> int:
    from . import export
    from .session import replay

    src = Path(args.source)
    if src.is_dir():
        src = src / "map.json" if (src / "map.json").exists() else src / "session.jsonl"
    truth = None
    skipped = []
    if src.suffix == ".jsonl":
        cfg, steps, _, skipped = replay(src, progress=None, workers=_default_workers())
        for s in skipped:               # as replay reports them: a damaged line costs its scan
            print(f"irmap: export: skipped {s}", file=sys.stderr)
        if not steps:
            raise ConfigErrorForCli(f"{src}: no complete scan record to export a map of")
        landmarks = [lm for lm in steps[-1].landmarks if lm.confirmed]
        truth = cfg.truth
        export.check_landmarks(landmarks, f"{src} (replayed)")
    else:
        landmarks = export.read_json(src)
    out = Path(args.output)             # the name as given: only nav2 adds its image beside it
    out.parent.mkdir(parents=True, exist_ok=True)
    if args.format == "json":
        export.write_json(out, export.to_json(landmarks))
    elif args.format == "geojson":
        export.write_json(out, export.to_geojson(landmarks))
    elif args.format == "nav2":
        if not landmarks:
            raise ConfigErrorForCli(f"{src}: the map is empty; nothing to draw")
        res = args.resolution_cm / 100.0
        try:
            grid, origin = export.occupancy(landmarks, res)
        except ValueError as exc:
            raise ConfigErrorForCli(f"--resolution-cm: {exc}") from None
        out = export.write_nav2(out, grid, res, origin)[1]
    else:
        out = export.write_png(landmarks, out, truth=truth)
    print(f"export: {len(landmarks)} landmarks to {out}" + (f", {len(skipped)} damaged line(s) skipped" if skipped else ""))
    return 0


def _cmd_merge(args) -> int:
    import math

    from . import export
    from .merge import AlignmentError, check_map, merge

    if len(args.maps) < 2:
        raise ConfigErrorForCli("merge: give two maps or more")
    maps, names = [], []
    for text in args.maps:
        path = Path(text)
        if path.is_dir():
            if not (path / "map.json").exists():
                raise ConfigErrorForCli(f"{path}: a folder without a map.json")
            path = path / "map.json"
        landmarks = export.read_json(path)
        check_map(landmarks, str(path))
        maps.append(landmarks)
        names.append(str(path))
    try:
        merged, reports = merge(maps, names)
    except AlignmentError as exc:
        raise ConfigErrorForCli(f"merge: {exc}") from None
    print(f"{names[0]}: {len(maps[0])} landmarks, the merged map's frame")
    for r in reports:
        a, f = r.alignment, r.fusion
        sd = [math.sqrt(max(float(v), 0.0)) for v in a.covariance.diagonal()]
        print(f"{r.name}: at x {a.pose[0]:+.3f} m, y {a.pose[1]:+.3f} m, heading {math.degrees(a.pose[2]):+.2f} deg "
              f"(sd {sd[0] * 100:.2f} cm, {sd[1] * 100:.2f} cm, {math.degrees(sd[2]):.3f} deg) from {a.inliers} "
              f"shared landmarks; {f.matched} matched, {f.new} new, {f.left_out} left out, {f.cleaned} cleaned")
    out = export.write_json(Path(args.output), export.to_json(merged))
    print(f"merge: {len(merged)} landmarks to {out}")
    return 0


class ConfigErrorForCli(Exception):
    """A bad combination of command-line options."""


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from irmap_robot.config import ConfigError

    from irmap_robot.driver import RigError

    from . import rigtools
    from .dataset import DatasetError
    from .sessionlog import LogError

    import signal
    import threading

    # a SIGTERM unwinds like Ctrl-C: logs are closed, workers ended, temporary files removed
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _terminated)
    try:
        return {"simulate": _cmd_simulate, "ranges": _cmd_ranges, "figures": _cmd_figures,
                "classify": _cmd_classify, "evaluate": _cmd_evaluate, "limits": _cmd_limits,
                "run": _cmd_run, "replay": _cmd_replay,
                "export": _cmd_export, "merge": _cmd_merge, "emulate": rigtools.run_emulate,
                "calibrate": rigtools.run_calibrate}[args.command](args)
    except (ConfigError, DatasetError, ConfigErrorForCli, LogError, RigError, rigtools.ToolError) as exc:
        print(f"irmap: error: {exc}", file=sys.stderr)
        return 2
    except UnicodeDecodeError as exc:    # a file read as text that is none (the readers name theirs)
        print(f"irmap: error: a file given is not UTF-8 text (byte {exc.start}: {exc.reason})", file=sys.stderr)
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
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _terminated(signum, frame):
    raise SystemExit(128 + signum)


if __name__ == "__main__":
    sys.exit(main())
