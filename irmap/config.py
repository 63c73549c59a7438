"""A mapping session's config: the schema of ``configs/room.yaml`` and its kind, read into a
:class:`SessionConfig` (every key is described in ``docs/mapping.md``).

The config names what the session knows of the world: the sensor, targets and protocols
files (for simulated references and the simulated rig), the surfaces its detector knows
(``references:``: materials to simulate, and reference datasets a rig's ``irmap calibrate``
wrote), the detector's dimensionless settings (``detector:``), and a world when the session
is simulated. Lengths in cm and angles in degrees in the file; metres and radians here.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from shapely.geometry import LineString, Point
from shapely.ops import unary_union

from irmap_robot.config import ConfigError, Section, default_config_path, load_yaml, read_text, text_section
from irmap_robot.rig import OdometryNoise, SimulatedRig, scan_angles_rad
from irmap_robot.sensor import SensorConfig, sensor_config_from_section
from irmap_robot.world import TARGET_TYPES, TargetSet, World, targets_from_section, world_from_config

from .cleaning import Cleaning
from .detector import DetectorSettings, Spread, Variant
from .protocol import ProtocolConfig, protocol_config_from_section
from .truth import Truth, features

__all__ = ["ScanPlan", "ReferenceFile", "RobotPlan", "SessionConfig", "load_session", "session_config", "parse_refs",
           "apply_overrides", "FILES"]

FILES = ("sensor", "targets", "protocols")


@dataclass(frozen=True)
class ScanPlan:
    """The table angles of every scan: ``start_mdeg + k * step_mdeg``, k < count. A full turn
    when count * step is 360°, or when (count - 1) * step is and the last angle repeats the
    first (``repeats_first``: the detector leaves the repeated reading out)."""

    start_mdeg: int
    step_mdeg: int
    count: int

    @property
    def repeats_first(self) -> bool:
        return self.step_mdeg * (self.count - 1) == 360000

    @property
    def circular(self) -> bool:
        return self.step_mdeg * self.count == 360000 or self.repeats_first

    @property
    def detected(self) -> int:
        """How many of a scan's readings the detector sees: all, or all but a repeated end."""
        return self.count - 1 if self.repeats_first else self.count

    def angles_rad(self) -> np.ndarray:
        return scan_angles_rad(self.start_mdeg, self.step_mdeg, self.count)


@dataclass(frozen=True)
class ReferenceFile:
    """A reference dataset a config or ``--refs`` names: its path (``.npz``), the surface it is
    made of (None: the dataset's own ``surface``, else its file name) and its cylinder's
    radius (None: the dataset's ``cylinder_radius_m``)."""

    path: Path
    surface: str | None = None
    cylinder_radius_m: float | None = None


@dataclass(frozen=True)
class RobotPlan:
    """One robot's part of a session: its start pose (3,) (x_m, y_m, heading_rad), world
    frame, known; its waypoints (n, 2), world frame, metres (empty in a replayed log that has
    none); its longest straight step, metres."""

    start_pose: np.ndarray
    waypoints_m: np.ndarray
    step_m: float


@dataclass(frozen=True)
class SessionConfig:
    """A session's settings, from a YAML file such as ``configs/room.yaml``.

    Frames: poses ``(x_m, y_m, heading_rad)`` in the world frame; table_offset_m is
    (forward, left) in the robot frame. ``raw`` is the mapping read, ``files`` the texts
    of the files it names (sensor, targets, protocols), kept for the session log.
    ``variants`` are the surfaces to simulate references of, ``datasets`` the reference
    files to read; ``waypoints_m`` is empty for a replayed log that has none.
    ``robots``: the robots of a ``robots:`` config, empty for one robot (``robot.start`` and
    ``trajectory``); with them, start_pose, waypoints_m and step_m are robot 0's.
    """

    source: str
    raw: dict
    files: dict
    seed: int
    world: World | None
    truth: Truth | None
    sensor: SensorConfig
    targets: TargetSet
    protocol: ProtocolConfig
    start_pose: np.ndarray
    robot_radius_m: float
    table_offset_m: tuple[float, float]
    n_sensors: int
    waypoints_m: np.ndarray
    step_m: float
    scan: ScanPlan
    odometry: OdometryNoise
    reference_seed: int
    window_rad: float
    variants: tuple[Variant, ...]
    datasets: tuple[ReferenceFile, ...]
    sigma_scale: dict
    detector: DetectorSettings
    mode: str
    confirm_after: int
    gate_probability: float
    new_probability: float
    rig: dict | None
    prune_after: int | None = None
    forget_after: int = 100
    gate_chi2: float | None = None
    new_chi2: float | None = None
    cleaning: Cleaning = Cleaning()
    saved_map: tuple = ()            # mapping.map (localize) or mapping.prior_map (slam): its landmarks
    robots: tuple[RobotPlan, ...] = ()
    match_probability: float | None = None   # a sighting fused only with this share of its likelihood

    def robot_plans(self) -> tuple[RobotPlan, ...]:
        """Every robot's start and trajectory: the ``robots:`` list, or the one robot's."""
        return self.robots or (RobotPlan(self.start_pose, self.waypoints_m, self.step_m),)

    def simulated_rig(self, seed: int | None = None, robot: int = 0) -> SimulatedRig:
        """The simulated ``robot`` at its start pose, its noise seeded by ``seed`` (the
        config's by default), or by ``[seed, robot]`` in a ``robots:`` session, so that every
        robot has its own noise."""
        if self.world is None:
            raise ConfigError(f"{self.source}: world: a simulated rig needs a world")
        plans = self.robot_plans()
        if not 0 <= robot < len(plans):
            raise ValueError(f"no robot {robot!r}: the session has {len(plans)}")
        seed = self.seed if seed is None else seed
        return SimulatedRig(self.world, self.sensor, self.n_sensors, plans[robot].start_pose, self.table_offset_m,
                            self.odometry, [seed, robot] if self.robots else seed)


def apply_overrides(raw: dict, overrides: list[str] | None, where: str) -> dict:
    """``key.sub=value`` settings (values in YAML, read as strictly as a config file) applied
    onto a copy of a config mapping; ``where`` names the mapping in messages."""
    from irmap_robot.config import parse_yaml

    try:
        out = json.loads(json.dumps(raw))
    except (TypeError, ValueError, RecursionError) as exc:       # a date, a set, a loop
        raise ConfigError(f"{where}: holds a value that is not plain data ({exc})") from None
    for item in overrides or []:
        key, eq, value = item.partition("=")
        parts = key.strip().split(".")
        if not eq or not all(p.strip() for p in parts):
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE with a dotted key, e.g. mapping.mode=known")
        parts = [p.strip() for p in parts]
        key = ".".join(parts)
        node = out
        for p in parts[:-1]:
            if not isinstance(node.get(p, {}), dict):
                raise ConfigError(f"--set {key}: {p} is not a section in {where}")
            node = node.setdefault(p, {})
        node[parts[-1]] = parse_yaml(value, f"--set {key}")
    return out


def _trajectory(owner: Section, replaying: bool) -> tuple[np.ndarray, float]:
    """``trajectory``'s waypoints (n, 2) in metres and step; none for a replayed log without it."""
    if replaying and not owner.has("trajectory"):
        return np.zeros((0, 2)), 1.0
    t = owner.section("trajectory")
    waypoints = np.array(t.points("waypoints_cm", minimum=1))
    step = t.length("step_cm", minimum=1.0)
    t.done()
    return waypoints, step


def _saved_map(m: Section, mode: str, base: Path, files: dict | None, texts: dict, files_where: str) -> tuple:
    """The landmarks of ``mapping.map`` (localize: the map to localise in; required) or
    ``mapping.prior_map`` (slam: the map to start from), a ``map.json``, a relative path looked
    for beside the config, then in the working directory. Its text goes into ``texts["map"]``, so a replayed log reads it from there."""
    from .dataset import DatasetError
    from .export import parse_json

    key = "map" if mode == "localize" else "prior_map"
    other = "prior_map" if mode == "localize" else "map"
    if m.has(other):
        raise m.error(other, f"is for mapping.mode {'slam' if other == 'prior_map' else 'localize'}, "
                             f"not {mode}" + (f" (use mapping.{key})" if mode != "known" else ""))
    if mode == "known" or (not m.has(key) and mode == "slam"):
        return ()
    if files is not None:                      # a replayed log: the map it was made with
        text, where = files.get("map"), f"{files_where}files.map"
        if not isinstance(text, str):
            raise m.error(key, "the log holds no map text (files.map)")
    else:
        name = m.raw(key)
        if not isinstance(name, str) or not name:
            raise m.error(key, f"expected the path of a map.json, got {name!r}")
        path = Path(name)
        if not path.is_absolute():            # beside the config, else from the working directory
            path = base / name if (base / name).exists() or not Path(name).exists() else Path(name)
        text, where = read_text(path), str(path)
    texts["map"] = text
    m.raw(key, None)
    try:
        out = tuple(parse_json(text, where))
    except DatasetError as exc:
        raise ConfigError(str(exc)) from None
    if not out:
        raise m.error(key, f"{where}: the map is empty")
    return out


def _file(root: Section, key: str, base: Path, files: dict) -> Path:
    name = root.string(key, f"{key}.yaml")
    path = base / name
    if not path.exists():
        path = default_config_path(name)
    if not path.exists():
        raise root.error(key, f"no file {name} next to the config or among irmap's defaults")
    files[key] = read_text(path)
    return path


def load_session(path, overrides: list[str] | None = None, refs: list[str] | None = None) -> SessionConfig:
    """Read a session config file. ``overrides``: ``KEY=VALUE`` settings; ``refs``: reference
    datasets (``PATH`` or ``SURFACE=PATH``, as ``--refs`` gives them) that replace the
    config's references."""
    path = Path(path)
    top = load_yaml(path)
    return session_config(top._data, str(path), path.parent, overrides=overrides, refs=refs)


def parse_refs(items: list[str]) -> tuple[ReferenceFile, ...]:
    """``--refs`` values: ``PATH`` or ``SURFACE=PATH``."""
    out = []
    for item in items:
        surface, sep, p = item.partition("=")
        named = bool(sep) and "/" not in surface and "\\" not in surface     # else a path with "=" in it
        if not named:
            surface, p = None, item
        if not p or (named and not surface):
            raise ConfigError(f"--refs {item!r}: expected PATH or SURFACE=PATH")
        out.append(ReferenceFile(Path(p), surface or None))
    return tuple(out)


def session_config(data: dict, where: str, base: Path, files: dict | None = None, overrides: list[str] | None = None,
                   refs: list[str] | None = None, replaying: bool = False, files_where: str = "") -> SessionConfig:
    """A session config from its mapping ``data``; ``where`` names it in messages, ``base`` is
    the folder its file names are relative to. ``files``: texts of the sensor, targets and
    protocols files to use instead of reading them (a replayed log's; missing ones are
    irmap's defaults), named ``{files_where}files.KEY`` in messages; ``replaying``: a logged
    session, which needs no trajectory and no world or rig."""
    raw = apply_overrides(data, overrides, where)
    root = Section(raw, where)
    texts: dict = {}
    if files is not None:
        sections = {}
        for k in FILES:
            root.raw(k, None)
            text = files.get(k)
            if isinstance(text, str):
                sections[k] = text_section(text, f"{files_where}files.{k}")
            else:
                text = read_text(default_config_path(f"{k}.yaml"))
                sections[k] = text_section(text, str(default_config_path(f"{k}.yaml")))
            texts[k] = text
        targets_dir = base
    else:
        paths = {k: _file(root, k, base, texts) for k in FILES}
        sections = {k: text_section(texts[k], str(paths[k])) for k in FILES}
        targets_dir = paths["targets"].parent          # where its materials_from is looked for
    sensor = sensor_config_from_section(sections["sensor"])
    targets = targets_from_section(sections["targets"])
    protocol = protocol_config_from_section(sections["protocols"])
    world = None
    truth = None
    seed = root.integer("seed", minimum=0, maximum=2 ** 63 - 1)
    r = root.section("robot")
    robots = _robots(root, where, replaying)
    if robots:
        if r.has("start"):
            raise r.error("start", "not with robots: (each robot's start is in its entry)")
        if root.has("trajectory"):
            raise root.error("trajectory", "not with robots: (each robot's trajectory is in its entry)")
        start = robots[0].start_pose
    else:
        st = r.section("start")
        start = _start(st)
    radius = r.length("radius_cm", 0.0, minimum=0.0)
    off = r.raw("table_offset_cm")
    if not (isinstance(off, list) and len(off) == 2 and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                            and math.isfinite(v) and abs(v) < 1e4 for v in off)):
        raise r.error("table_offset_cm", f"expected [forward, left] in cm, got {off!r}")
    offset = (off[0] / 100.0, off[1] / 100.0)
    n_sensors = r.integer("sensors", minimum=1, maximum=2)
    r.done()
    if robots:
        waypoints, step = robots[0].waypoints_m, robots[0].step_m
    else:
        waypoints, step = _trajectory(root, replaying)
    scan = _scan_plan(root.section("scan"))
    odometry = OdometryNoise.from_section(root.section("odometry"))
    ref = root.section("references")
    ref_seed = ref.integer("seed", 0, minimum=0)
    window = ref.angle("window_deg", minimum=20.0, maximum=120.0)
    variants = _variants(ref, where, targets)
    datasets = _datasets(ref, where, base)
    if refs is not None:                       # --refs replaces the config's references
        variants, datasets = (), parse_refs(refs)
    if not variants and not datasets and not replaying:
        raise ref.error("variants", "no surface to detect with: give variants (simulated), datasets "
                                    "(reference files) or --refs")
    sc = ref.section("sigma_scale", None)          # absent (older logs): the references' own spread
    sigma_scale = {t: _spread(sc, t) for t in TARGET_TYPES}
    sc.done()
    ref.done()
    detector = _detector_settings(root.section("detector", None))
    m = root.section("mapping")
    mode = m.choice("mode", ("slam", "known", "localize"))
    saved_map = _saved_map(m, mode, base, files, texts, files_where)
    confirm = m.integer("confirm_after", minimum=1)
    gate = m.number("gate_probability", minimum=0.5, maximum=0.999999)
    new = m.number("new_probability", minimum=gate, maximum=0.99999999)
    prune = m.integer("prune_after", minimum=1) if m.has("prune_after") and m.raw("prune_after") is not None else None
    forget = m.integer("forget_after", 100, minimum=1)
    match = m.number("match_probability", minimum=1e-6, maximum=0.999999) \
        if m.has("match_probability") and m.raw("match_probability") is not None else None
    gate_chi2 = m.number("gate_chi2", minimum=1e-6, maximum=1e6) if m.has("gate_chi2") else None
    new_chi2 = m.number("new_chi2", minimum=1e-6, maximum=1e6) if m.has("new_chi2") else None
    if gate_chi2 is not None and new_chi2 is not None and new_chi2 < gate_chi2:
        raise m.error("new_chi2", f"{new_chi2:g} is narrower than gate_chi2 ({gate_chi2:g})")
    cl = m.section("cleaning", None)
    d = Cleaning()
    cleaning = Cleaning(same_point_m=cl.number("same_point_cm", d.same_point_m * 100, minimum=0.0, maximum=1000.0) / 100,
                        same_line_m=cl.number("same_line_cm", d.same_line_m * 100, minimum=0.0, maximum=1000.0) / 100,
                        same_line_deg=cl.number("same_line_deg", d.same_line_deg, minimum=0.0, maximum=90.0),
                        on_line_m=cl.number("on_line_cm", d.on_line_m * 100, minimum=0.0, maximum=1000.0) / 100,
                        gap_m=cl.number("gap_cm", d.gap_m * 100, minimum=0.0, maximum=1000.0) / 100,
                        reach_m=cl.number("reach_cm", d.reach_m * 100, minimum=0.0, maximum=1000.0) / 100)
    cl.done()
    m.done()
    rig = None
    if root.has("rig"):
        rig = dict(root.section("rig")._data)
    if root.has("world"):
        # a replayed log's world takes its materials from the log's own targets text only
        allowed = {"targets.yaml": targets} if files is not None else None
        world = world_from_config(root.section("world"), base_dir=targets_dir, allowed=allowed)
        truth = features(world, start[:2])
    elif rig is None and not replaying:
        raise root.error("world", "missing (a simulated session needs a world; a real one a rig: port)")
    root.done()
    cfg = SessionConfig(where, raw, texts, seed, world, truth, sensor, targets, protocol, start, radius, offset,
                        n_sensors, waypoints, step, scan, odometry, ref_seed, window, tuple(variants), tuple(datasets),
                        sigma_scale, detector, mode, confirm, gate, new, rig, prune, forget, gate_chi2, new_chi2,
                        cleaning, saved_map, tuple(robots), match)
    if world is not None:
        for k, p in enumerate(cfg.robot_plans()):
            if p.waypoints_m.size:
                _check_trajectory(cfg, p, f"robots[{k}]." if robots else "")
    return cfg


def _start(st: Section) -> np.ndarray:
    """A ``start:`` section: (x_m, y_m, heading_rad)."""
    start = np.array([*st.points_one("position_cm"), st.angle("heading_deg")])
    st.done()
    return start


def _robots(root: Section, where: str, replaying: bool) -> list[RobotPlan]:
    """``robots:``, a list of {start: {position_cm, heading_deg}, trajectory: {waypoints_cm,
    step_cm}}, one per robot; absent: [] (one robot, from robot.start and trajectory)."""
    if not root.has("robots"):
        return []
    items = root.raw("robots")
    if not isinstance(items, list) or not items:
        raise root.error("robots", f"expected a list of {{start, trajectory}}, one per robot, got {items!r}")
    out = []
    for k, item in enumerate(items):
        if not isinstance(item, Mapping):
            raise root.error(f"robots[{k}]", f"expected a mapping with start and trajectory, got {item!r}")
        rb = Section(item, where, f"robots[{k}]")
        start = _start(rb.section("start"))
        waypoints, step = _trajectory(rb, replaying)
        rb.done()
        out.append(RobotPlan(start, waypoints, step))
    return out


def _scan_plan(s: Section) -> ScanPlan:
    """The ``scan:`` section: a full turn (which may repeat its first angle at its end) or a
    part of one, in whole millidegrees."""
    start_deg, step_deg = s.number("start_deg", minimum=-360.0, maximum=360.0), s.number(
        "step_deg", minimum=0.001, maximum=10.0)
    count = s.integer("count", minimum=16, maximum=360000)
    if abs(step_deg * 1000 - round(step_deg * 1000)) > 1e-6 or abs(start_deg * 1000 - round(start_deg * 1000)) > 1e-6:
        raise s.error("step_deg", "the table moves in whole millidegrees")
    step_mdeg = int(round(step_deg * 1000))
    if step_mdeg * count > 360000 and step_mdeg * (count - 1) != 360000:
        raise s.error("count", f"{count} steps of {step_deg:g} deg exceed a full turn (a full turn is "
                               f"{360000 // step_mdeg} readings, or {360000 // step_mdeg + 1} with its first angle repeated)")
    s.done()
    return ScanPlan(int(round(start_deg * 1000)), step_mdeg, count)


def _variants(ref: Section, where: str, targets: TargetSet) -> list[Variant]:
    """``references.variants``: the surfaces to simulate references of."""
    items = ref.raw("variants", [])
    if not isinstance(items, list):
        raise ref.error("variants", "expected a list of {material, cylinder_radius_cm}")
    variants = []
    for i, item in enumerate(items):
        if not isinstance(item, dict):
            raise ref.error(f"variants[{i}]", "expected a mapping with material (and cylinder_radius_cm)")
        v = Section(item, where, f"references.variants[{i}]")
        name = v.string("material")
        if name not in targets.materials:
            raise v.error("material", f"unknown material {name!r} (known: {', '.join(targets.materials)})")
        cyl_radius = v.length("cylinder_radius_cm", targets.cylinder_radius_m * 100, minimum=0.0,
                              exclusive_minimum=True, maximum=1000.0)
        variants.append(Variant(name, cyl_radius))
        turns = v.raw("edge_orientations_deg", [])
        if not isinstance(turns, list) or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                  and abs(x) < 90 for x in turns) or len(set(turns)) < len(turns):
            raise v.error("edge_orientations_deg", f"expected a list of distinct angles within +-90 deg, got {turns!r}")
        variants += [Variant(name, cyl_radius, math.radians(x)) for x in turns if x != 0]
        v.done()
    return variants


def _datasets(ref: Section, where: str, base: Path) -> list[ReferenceFile]:
    """``references.datasets``: reference files (``irmap calibrate``'s), paths relative to the config."""
    items = ref.raw("datasets", [])
    if not isinstance(items, list):
        raise ref.error("datasets", "expected a list of {path, surface, cylinder_radius_cm}")
    out = []
    for i, item in enumerate(items):
        if not isinstance(item, dict):
            raise ref.error(f"datasets[{i}]", "expected a mapping with path (and surface, cylinder_radius_cm)")
        d = Section(item, where, f"references.datasets[{i}]")
        p = Path(d.string("path"))
        surface = d.string("surface") if d.has("surface") else None
        radius = d.length("cylinder_radius_cm", minimum=0.0, exclusive_minimum=True, maximum=999.0) \
            if d.has("cylinder_radius_cm") else None
        d.done()
        out.append(ReferenceFile(p if p.is_absolute() else base / p, surface, radius))
    return out


def _detector_settings(d: Section) -> DetectorSettings:
    """``detector:``: every key optional, each a positive number but ``narrow_faces``, a
    choice (:class:`DetectorSettings`)."""
    values = {}
    for f in dataclasses.fields(DetectorSettings):
        if f.name in DetectorSettings.CHOICES and d.has(f.name):
            values[f.name] = d.choice(f.name, DetectorSettings.CHOICES[f.name])
        elif d.has(f.name):
            values[f.name] = d.number(f.name, minimum=0.0, exclusive_minimum=True, maximum=1e6)
    d.done()
    try:
        return DetectorSettings(**values)
    except ValueError as exc:                # "detector.KEY must be ...": named once
        raise ConfigError(f"{d._where}: {exc}") from None


def _spread(sc: Section, t: str) -> Spread:
    """A type's ``sigma_scale``: one factor, or {range, azimuth, azimuth_grows_from_cm}."""
    value = sc.raw(t, 1.0)
    if not isinstance(value, (Mapping, int, float)) or isinstance(value, bool):
        raise sc.error(t, f"expected a number or {{range, azimuth, azimuth_grows_from_cm}}, got {value!r}")
    if not isinstance(value, Mapping):
        k = sc.number(t, 1.0, minimum=0.1, maximum=100.0)
        return Spread(k, k)
    f = sc.section(t)
    grows = f.length("azimuth_grows_from_cm", minimum=1.0) if f.has("azimuth_grows_from_cm") else math.inf
    out = Spread(f.number("range", 1.0, minimum=0.1, maximum=100.0), f.number("azimuth", 1.0, minimum=0.1, maximum=100.0),
                 grows)
    f.done()
    return out


def _check_trajectory(cfg: SessionConfig, robot: RobotPlan, prefix: str = "") -> None:
    """Every waypoint of ``robot`` in free space, every leg clear of walls by the robot's
    radius; ``prefix`` (``robots[k].``) names the robot in messages."""
    w = cfg.world
    obstacles = [LineString([a, b]) for a, b in zip(w.seg_start_m, w.seg_end_m)]
    obstacles += [Point(c).buffer(r, 32) for c, r in zip(w.circle_center_m, w.circle_radius_m)]
    solid = unary_union(obstacles)
    # rooms are the outermost polygons (seen from inside), pillars the ones inside them
    rooms = [p for p in w.polygons if not any(q is not p and q.contains(p) for q in w.polygons)]
    pillars = [p for p in w.polygons if not any(p is r for r in rooms)]
    pts = [robot.start_pose[:2], *robot.waypoints_m]
    for i, p in enumerate(pts):
        where = (f"{prefix}start" if prefix else "robot.start") if i == 0 else f"{prefix}trajectory.waypoints_cm[{i - 1}]"
        q = Point(p)
        if (rooms and not any(r.contains(q) for r in rooms)) or any(pl.contains(q) for pl in pillars):
            raise ConfigError(f"{cfg.source}: {where}: ({p[0] * 100:g}, {p[1] * 100:g}) cm is unreachable: "
                              "not in the room's free space")
        if solid.distance(q) < cfg.robot_radius_m:
            raise ConfigError(f"{cfg.source}: {where}: ({p[0] * 100:g}, {p[1] * 100:g}) cm is unreachable: "
                              f"within the robot's radius ({cfg.robot_radius_m * 100:g} cm) of a wall or object")
    for i, (a, b) in enumerate(zip(pts[:-1], pts[1:])):
        leg = LineString([a, b])
        if leg.length == 0:
            continue
        if solid.distance(leg) < cfg.robot_radius_m or any(pl.intersects(leg) for pl in pillars):
            raise ConfigError(f"{cfg.source}: {prefix}trajectory: the leg from ({a[0] * 100:g}, {a[1] * 100:g}) to "
                              f"({b[0] * 100:g}, {b[1] * 100:g}) cm runs through a wall or object "
                              f"(robot radius {cfg.robot_radius_m * 100:g} cm)")


