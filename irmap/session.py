"""A mapping session: drive, scan, detect, map; one :class:`Step` per stop.

Step records are what the session log, the Rerun view and the summary read: they hold the
raw scan, the odometry, the detections and the map after the step, never anything the
viewers must recompute.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import math
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from shapely.geometry import LineString, Point
from shapely.ops import unary_union

from irmap_robot.config import ConfigError, Section, default_config_path, load_yaml
from irmap_robot.rig import OdometryNoise, SimulatedRig, compose, quantise_odometry, scan_angles_rad
from irmap_robot.sensor import SensorConfig, load_sensor_config
from irmap_robot.simulator import ScanReading
from irmap_robot.world import TARGET_TYPES, TargetSet, World, load_targets, world_from_config

from .detector import Detector, RoomDetection, Spread, Variant, detect_stream, variant_references
from .mapper import LandmarkEstimate, Mapper, Observation
from .measurement import point_inverse
from .protocol import Grid, ProtocolConfig, load_protocol_config
from .references import ReferenceLibrary
from .truth import Truth, features

__all__ = ["Step", "MappedDetection", "SessionConfig", "load_session", "plan", "Session", "build_detector",
           "apply_overrides", "run", "replay", "session_metrics"]


@dataclass(frozen=True)
class MappedDetection:
    """One detection of a scan and what the mapper made of it.

    type : a target type or "undecided"; range_m, azimuth_rad : from the table's axis, the
    azimuth counter-clockwise from the robot's heading; covariance : (2, 2) of (range_m,
    azimuth_rad); posterior : (4,) over ``TARGET_TYPES``; landmark : the id it was fused
    into, or None; position_m : (2,) where the detection puts the target's reference point
    (wall: the foot of the normal; cylinder: its centre) in the world frame, at the pose
    estimate before the update; radius_m : a cylinder's radius as its landmark holds it after
    the update (0 for the other types)
    """

    type: str
    range_m: float
    azimuth_rad: float
    covariance: np.ndarray
    posterior: np.ndarray
    landmark: int | None
    position_m: np.ndarray
    radius_m: float = 0.0


@dataclass(frozen=True)
class Step:
    """One stop of the robot.

    index : 0, 1, ...; time_s : session time at the scan
    odometry : (3,) the increment measured since the previous stop (robot frame)
    pose, pose_covariance : (3,), (3, 3) the estimate after this step's update (world frame)
    true_pose : (3,) when the truth is known (simulation), else None
    scan : the raw scan (table angles, intensities (n_sensors, p))
    detections : this scan's detections
    landmarks : the whole map after the step (tentative landmarks too: see ``confirmed``);
        None in a slim step, or one made without it (``Session.step(with_map=False)``)
    nis : normalised innovation squared of each of this step's associations
    nees : the pose's normalised estimation error squared when the truth is known, else None
    prior_pose : (3,) the estimate this step's detections were placed with, before its update
        (after the move); None where it is not known
    """

    index: int
    time_s: float
    odometry: np.ndarray
    pose: np.ndarray
    pose_covariance: np.ndarray
    true_pose: np.ndarray | None
    scan: ScanReading
    detections: list[MappedDetection] = field(default_factory=list)
    landmarks: list[LandmarkEstimate] = field(default_factory=list)
    nis: list[float] = field(default_factory=list)
    nees: float | None = None
    prior_pose: np.ndarray | None = None

    def slim(self) -> "Step":
        """This step without its scan and map (``None``): what a session keeps of the steps
        before the last, so that a long one runs in memory that does not grow with the scans."""
        return dataclasses.replace(self, scan=None, landmarks=None)


# -- configuration ------------------------------------------------------------------------------
_FILES = ("sensor", "targets", "protocols")


@dataclass(frozen=True)
class ScanPlan:
    """The table angles of every scan: ``start_mdeg + k * step_mdeg``, k < count; a full turn
    when count * step is 360°."""

    start_mdeg: int
    step_mdeg: int
    count: int

    @property
    def circular(self) -> bool:
        return self.step_mdeg * self.count == 360000

    def angles_rad(self) -> np.ndarray:
        return scan_angles_rad(self.start_mdeg, self.step_mdeg, self.count)


@dataclass(frozen=True)
class SessionConfig:
    """A session's settings, from a YAML file such as ``configs/room.yaml``.

    Frames: poses ``(x_m, y_m, heading_rad)`` in the world frame; table_offset_m is
    (forward, left) in the robot frame. ``raw`` is the mapping read, ``files`` the texts
    of the files it names (sensor, targets, protocols), kept for the session log.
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
    sigma_scale: dict
    mode: str
    confirm_after: int
    gate_probability: float
    new_probability: float
    rig: dict | None

    def simulated_rig(self, seed: int | None = None) -> SimulatedRig:
        """The simulated robot at the start pose, its noise seeded by ``seed`` (the config's
        by default)."""
        if self.world is None:
            raise ConfigError(f"{self.source}: world: a simulated rig needs a world")
        return SimulatedRig(self.world, self.sensor, self.n_sensors, self.start_pose, self.table_offset_m,
                            self.odometry, self.seed if seed is None else seed)


def apply_overrides(raw: dict, overrides: list[str] | None, where: str) -> dict:
    """``key.sub=value`` settings (values in YAML) applied onto a config mapping."""
    out = json.loads(json.dumps(raw))
    for item in overrides or []:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. mapping.mode=known")
        key, value = item.split("=", 1)
        parts = key.strip().split(".")
        node = out
        for p in parts[:-1]:
            if not isinstance(node.get(p, {}), dict):
                raise ConfigError(f"--set {key}: {p} is not a section in {where}")
            node = node.setdefault(p, {})
        try:
            node[parts[-1]] = yaml.safe_load(value)
        except yaml.YAMLError:
            raise ConfigError(f"--set {key}: the value {value!r} is not valid YAML") from None
    return out


def _file(root: Section, key: str, base: Path, files: dict) -> Path:
    name = root.string(key, f"{key}.yaml")
    path = base / name
    if not path.exists():
        path = default_config_path(name)
    if not path.exists():
        raise root.error(key, f"no file {name} next to the config or among irmap's defaults")
    files[key] = path.read_text(encoding="utf-8")
    return path


def load_session(path, overrides: list[str] | None = None, files: dict | None = None) -> SessionConfig:
    """Read a session config. ``overrides``: ``KEY=VALUE`` settings; ``files``: texts of the
    sensor/targets/protocols files to use instead of reading them (a replayed log's)."""
    path = Path(path)
    top = load_yaml(path)
    raw = apply_overrides(top._data, overrides, str(path))
    root = Section(raw, str(path))
    base = path.parent
    texts: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        if files:
            for k in _FILES:
                if k in files:
                    (Path(tmp) / f"{k}.yaml").write_text(files[k], encoding="utf-8")
            resolved = {k: Path(tmp) / f"{k}.yaml" for k in _FILES if k in files}
            for k in _FILES:
                root.raw(k, None)
                texts[k] = files.get(k, "")
        else:
            resolved = {k: _file(root, k, base, texts) for k in _FILES}
        sensor = load_sensor_config(resolved["sensor"])
        targets = load_targets(resolved["targets"])
        protocol = load_protocol_config(resolved["protocols"])
        world = None
        truth = None
        seed = root.integer("seed", minimum=0)
        r = root.section("robot")
        st = r.section("start")
        start = np.array([*st.points_one("position_cm"), st.angle("heading_deg")])
        st.done()
        radius = r.length("radius_cm", minimum=0.0)
        off = r.raw("table_offset_cm")
        if not (isinstance(off, list) and len(off) == 2 and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                                and math.isfinite(v) for v in off)):
            raise r.error("table_offset_cm", f"expected [forward, left] in cm, got {off!r}")
        offset = (off[0] / 100.0, off[1] / 100.0)
        n_sensors = r.integer("sensors", minimum=1, maximum=2)
        r.done()
        t = root.section("trajectory")
        waypoints = np.array(t.points("waypoints_cm", minimum=1))
        step = t.length("step_cm", minimum=1.0)
        t.done()
        s = root.section("scan")
        start_deg, step_deg = s.number("start_deg", minimum=-360.0, maximum=360.0), s.number(
            "step_deg", minimum=0.001, maximum=10.0)
        count = s.integer("count", minimum=16)
        if abs(step_deg * 1000 - round(step_deg * 1000)) > 1e-6 or abs(start_deg * 1000 - round(start_deg * 1000)) > 1e-6:
            raise s.error("step_deg", "the table moves in whole millidegrees")
        if round(step_deg * 1000) * count > 360000:
            raise s.error("count", f"{count} steps of {step_deg:g} deg exceed a full turn")
        scan = ScanPlan(int(round(start_deg * 1000)), int(round(step_deg * 1000)), count)
        s.done()
        o = root.section("odometry")
        odometry = OdometryNoise(o.number("forward_percent", minimum=0.0) / 100.0,
                                 o.number("lateral_percent", minimum=0.0) / 100.0,
                                 o.number("heading_percent_of_turn", minimum=0.0) / 100.0,
                                 math.radians(o.number("heading_deg_per_m", minimum=0.0)))
        o.done()
        ref = root.section("references")
        ref_seed = ref.integer("seed", minimum=0)
        window = ref.angle("window_deg", minimum=20.0, maximum=120.0)
        variants = []
        items = ref.raw("variants")
        if not isinstance(items, list) or not items:
            raise ref.error("variants", "expected a list of {material, cylinder_radius_cm}")
        for i, item in enumerate(items):
            if not isinstance(item, dict):
                raise ref.error(f"variants[{i}]", "expected a mapping with material (and cylinder_radius_cm)")
            v = Section(item, str(path), f"references.variants[{i}]")
            name = v.string("material")
            if name not in targets.materials:
                raise v.error("material", f"unknown material {name!r} (known: {', '.join(targets.materials)})")
            cyl_radius = v.length("cylinder_radius_cm", targets.cylinder_radius_m * 100, minimum=0.0,
                                  exclusive_minimum=True)
            variants.append(Variant(name, cyl_radius))
            turns = v.raw("edge_orientations_deg", [])
            if not isinstance(turns, list) or not all(isinstance(x, (int, float)) and abs(x) < 90 for x in turns):
                raise v.error("edge_orientations_deg", f"expected a list of angles within +-90 deg, got {turns!r}")
            variants += [Variant(name, cyl_radius, math.radians(x)) for x in turns if x != 0]
            v.done()
        sc = ref.section("sigma_scale", None)          # absent (older logs): the references' own spread
        sigma_scale = {t: _spread(sc, t) for t in TARGET_TYPES}
        sc.done()
        ref.done()
        m = root.section("mapping")
        mode = m.choice("mode", ("slam", "known"))
        confirm = m.integer("confirm_after", minimum=1)
        gate = m.number("gate_probability", minimum=0.5, maximum=0.999999)
        new = m.number("new_probability", minimum=gate, maximum=0.99999999)
        m.done()
        rig = None
        if root.has("rig"):
            rig = dict(root.section("rig")._data)
        if root.has("world"):
            world = world_from_config(root.section("world"), base_dir=resolved["targets"].parent)
            truth = features(world, start[:2])
        elif rig is None:
            raise root.error("world", "missing (a simulated session needs a world; a real one a rig: port)")
        root.done()
    cfg = SessionConfig(str(path), raw, texts, seed, world, truth, sensor, targets, protocol, start, radius, offset,
                        n_sensors, waypoints, step, scan, odometry, ref_seed, window, tuple(variants), sigma_scale,
                        mode, confirm,
                        gate, new, rig)
    if world is not None:
        _check_trajectory(cfg, root)
    return cfg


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


def _check_trajectory(cfg: SessionConfig, root: Section) -> None:
    """Every waypoint in free space, every leg clear of walls by the robot's radius."""
    w = cfg.world
    obstacles = [LineString([a, b]) for a, b in zip(w.seg_start_m, w.seg_end_m)]
    obstacles += [Point(c).buffer(r, 32) for c, r in zip(w.circle_center_m, w.circle_radius_m)]
    solid = unary_union(obstacles)
    # rooms are the outermost polygons (seen from inside), pillars the ones inside them
    rooms = [p for p in w.polygons if not any(q is not p and q.contains(p) for q in w.polygons)]
    pillars = [p for p in w.polygons if not any(p is r for r in rooms)]
    pts = [cfg.start_pose[:2], *cfg.waypoints_m]
    for i, p in enumerate(pts):
        where = "robot.start" if i == 0 else f"trajectory.waypoints_cm[{i - 1}]"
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
            raise ConfigError(f"{cfg.source}: trajectory: the leg from ({a[0] * 100:g}, {a[1] * 100:g}) to "
                              f"({b[0] * 100:g}, {b[1] * 100:g}) cm runs through a wall or object "
                              f"(robot radius {cfg.robot_radius_m * 100:g} cm)")


def plan(cfg: SessionConfig) -> list[np.ndarray]:
    """The moves (robot frame) of the session: at each waypoint a turn towards the next one,
    then equal straight steps of at most ``step_m``. The robot scans before the first move
    and after every move. Moves are in whole micrometres and microradians, as the wire
    carries them, so a serial rig drives exactly what the simulated one does."""
    moves = []
    pose = cfg.start_pose.copy()
    for target in cfg.waypoints_m:
        d = target - pose[:2]
        dist = float(np.hypot(*d))
        if dist < 1e-9:
            continue
        turn = math.atan2(d[1], d[0]) - pose[2]
        turn = (turn + math.pi) % (2 * math.pi) - math.pi
        if abs(turn) > 1e-9:
            moves.append(quantise_odometry([0.0, 0.0, turn]))
            pose = compose(pose, moves[-1])
        n = max(1, int(math.ceil(dist / cfg.step_m - 1e-9)))
        for _ in range(n):
            moves.append(quantise_odometry([dist / n, 0.0, 0.0]))
            pose = compose(pose, moves[-1])
    return moves


# -- the detector's references --------------------------------------------------------------------
def _cache_dir() -> Path:
    import os

    base = os.environ.get("IRMAP_CACHE") or os.path.join(os.environ.get("XDG_CACHE_HOME") or
                                                         os.path.join(Path.home(), ".cache"), "irmap")
    return Path(base)


def build_detector(cfg: SessionConfig, progress=None) -> Detector:
    """The room detector of a session: reference scans of each surface variant on the scan's
    step (simulated with the session's sensor and targets, and cached on disk by the hash of
    everything they depend on), each made into a library."""
    from .dataset import load, save

    step = math.radians(cfg.scan.step_mdeg / 1000.0)
    half = int(round(cfg.window_rad / step))
    window = Grid(-half * step, half * step, step)
    libs = {}
    for i, v in enumerate(cfg.variants):
        key = hashlib.sha256(json.dumps([cfg.files.get("sensor"), cfg.files.get("targets"), cfg.files.get("protocols"),
                                         v.material, v.cylinder_radius_m, v.edge_orientation_rad, half, step,
                                         cfg.n_sensors, cfg.reference_seed, 2]).encode()).hexdigest()[:16]
        path = _cache_dir() / "references" / f"{v.material}-{key}.npz"
        refs = None
        if path.exists():
            try:
                refs = load(path)
            except Exception:          # a damaged cache entry is rebuilt
                refs = None
        if refs is None:
            base = next((lib.refs for u, lib in libs.items() if not u.edge_orientation_rad
                         and (u.material, u.cylinder_radius_m) == (v.material, v.cylinder_radius_m)), None)
            refs = variant_references(cfg.sensor, cfg.targets, cfg.protocol, v, window, cfg.n_sensors,
                                      cfg.reference_seed, base if v.edge_orientation_rad else None)
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                save(refs, path)
            except OSError:
                pass
        libs[v] = ReferenceLibrary(refs)
        if progress:
            progress(i + 1, len(cfg.variants), "references")
    noise = max(lib.noise_v for lib in libs.values())
    floor = max(0.05, 5 * noise)
    closest = cfg.protocol.ref_start_m
    parallax = 2 * math.asin(min(1.0, 0.5 * cfg.sensor.separation_m / closest)) if cfg.n_sensors == 2 else 0.0
    return Detector(libs, floor, 2 * floor, parallax, spread=cfg.sigma_scale)


# -- the session ---------------------------------------------------------------------------------
class Session:
    """Detector and mapper of one session: give it each stop's odometry and scan, get a
    :class:`Step`. The live run and the replay of a log both go through :meth:`step`, so the
    same inputs give the same map."""

    def __init__(self, cfg: SessionConfig, detector: Detector):
        self.cfg = cfg
        self.detector = detector
        radius = cfg.targets.cylinder_radius_m
        self.mapper = Mapper(cfg.mode, pose=cfg.start_pose, pose_covariance=np.zeros((3, 3)),
                             offset_m=cfg.table_offset_m, cylinder_radius_m=radius,
                             gate_probability=cfg.gate_probability, new_probability=cfg.new_probability,
                             confirm_after=cfg.confirm_after)
        self.index = 0
        self.angles = cfg.scan.angles_rad()

    def step(self, odometry, scan: ScanReading, true_pose=None, time_s: float = 0.0,
             moved: bool | None = None, found: list[RoomDetection] | None = None, with_map: bool = True) -> Step:
        """One stop: move by the odometry (SLAM) or take the pose (known mode: the true
        pose, standing in for an external localisation), detect, fuse. ``moved``: whether
        the odometry is a move to apply (default: for every stop but the first); ``found``:
        the scan's detections when they are made elsewhere (:func:`detect_stream`);
        ``with_map``: whether the step holds the map (else ``landmarks`` is None, as in a
        slim step: making it is a good part of a replayed step's cost when nothing looks)."""
        odometry = np.asarray(odometry, dtype=float)
        m = self.mapper
        if m.mode == "slam":
            if self.index > 0 if moved is None else moved:
                m.move(odometry, self.cfg.odometry.covariance(odometry))
        elif true_pose is not None:
            m.set_pose(true_pose)
        elif self.index > 0:
            raise ValueError("known-poses mode needs a pose for every scan")
        if found is None:
            found = self.detector.detect(self.angles, scan.intensity_v, self.cfg.scan.circular)
        pose_before = m.pose
        n_nis = len(m.nis)
        obs = [Observation(d.type, d.range_m, d.azimuth_rad, d.covariance, d.posterior,
                           d.radius_m if d.type == "cylinder" else None) for d in found]
        ids = m.update(obs)
        landmarks = m.estimates(confirmed_only=False) if with_map else None
        radius = {lm.id: lm.radius_m for lm in m.landmarks if lm.type == "cylinder"}
        detections = [MappedDetection(d.type, d.range_m, d.azimuth_rad, d.covariance, d.posterior, i,
                                      _position(pose_before, d, self.cfg.table_offset_m),
                                      radius.get(i, 0.0) if d.type == "cylinder" else 0.0)
                      for d, i in zip(found, ids)]
        nees = None
        if true_pose is not None and m.mode == "slam":
            e = np.asarray(true_pose, float) - m.pose
            e[2] = (e[2] + math.pi) % (2 * math.pi) - math.pi
            cov = m.pose_covariance
            nees = float(e @ np.linalg.solve(cov, e)) if np.linalg.det(cov) > 1e-30 else None
        step = Step(self.index, time_s, odometry, m.pose, m.pose_covariance,
                    None if true_pose is None else np.asarray(true_pose, float), scan, detections,
                    landmarks, list(m.nis[n_nis:]), nees, pose_before)
        self.index += 1
        return step


def one_blas_thread():
    """A session's linear algebra runs on one thread: its matrices are small, so threads cost
    more than they give, and the last digits of a BLAS sum depend on how many threads share
    it, while a session must give the same map live, replayed, and with any number of
    detection workers (each of which runs on one thread as well)."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(1, user_api="blas")


def _position(pose, d: RoomDetection, offset_m) -> np.ndarray:
    """A detection's reference point in the world frame (wall: the foot of its normal;
    cylinder: its centre)."""
    if not math.isfinite(d.range_m):
        return np.array([math.nan, math.nan])
    r = d.range_m + (d.radius_m if d.type == "cylinder" else 0.0)
    return point_inverse(pose, (r, d.azimuth_rad), offset_m)[0]


# -- running and replaying -----------------------------------------------------------------------
def _scan_record(step: Step, plan_: ScanPlan, odometry_pose=None) -> dict:
    from .sessionlog import encode_mv

    return {"record": "scan", "index": step.index, "time_s": round(step.time_s, 6),
            "odometry": [float(v) for v in step.odometry],
            "odometry_pose": None if odometry_pose is None else [float(v) for v in odometry_pose],
            "true_pose": None if step.true_pose is None else [float(v) for v in step.true_pose],
            "start_mdeg": plan_.start_mdeg, "step_mdeg": plan_.step_mdeg, "count": plan_.count,
            "n_sensors": int(step.scan.intensity_v.shape[0]),
            "mean_mv": encode_mv(step.scan.intensity_v), "std_mv": encode_mv(step.scan.intensity_std_v)}


def _detections_record(step: Step) -> dict:
    def num(x):
        return None if not math.isfinite(x) else float(x)

    return {"record": "detections", "index": step.index,
            "pose": [float(v) for v in step.pose],
            "detections": [{"type": d.type, "range_m": num(d.range_m), "azimuth_rad": num(d.azimuth_rad),
                            "covariance": [[num(v) for v in row] for row in np.asarray(d.covariance)],
                            "posterior": [float(v) for v in d.posterior], "landmark": d.landmark}
                           for d in step.detections]}


def header_record(cfg: SessionConfig, rig_info, seed: int) -> dict:
    from .sessionlog import FORMAT, VERSION

    return {"record": "header", "format": FORMAT, "version": VERSION, "seed": seed,
            "config_name": Path(cfg.source).name, "config": cfg.raw, "files": cfg.files,
            "rig": {"name": rig_info.name, "version": rig_info.version, "n_sensors": rig_info.n_sensors,
                    "separation_m": rig_info.separation_m, "table_offset_m": list(rig_info.table_offset_m)}}


def table_poses(cfg: SessionConfig, robot_poses) -> np.ndarray:
    """The table axis' poses (n, 3) for robot poses (n, 3)."""
    return np.array([compose(p, (*cfg.table_offset_m, 0.0)) for p in robot_poses])


def single_detections(cfg: SessionConfig, steps: list[Step], placed_with: str = "prior") -> list:
    """Each detection on its own, as a map of one scan would hold it: (type, (rho, phi) or
    position (2,)), placed with the pose the mapper had when it came (``"prior"``: the
    estimate before its step's update, the same pose knowledge as the fused map's) or with
    the ``"true"`` pose (the detector's error alone)."""
    from .measurement import wall_inverse

    if placed_with not in ("prior", "true"):
        raise ValueError(f"placed_with must be 'prior' or 'true', not {placed_with!r}")
    out = []
    for s in steps:
        pose = s.true_pose if placed_with == "true" else s.prior_pose
        if pose is None:
            continue
        for d in s.detections:
            if d.type not in TARGET_TYPES or not math.isfinite(d.range_m):
                continue
            z = (d.range_m, d.azimuth_rad)
            if d.type == "plane":
                out.append(("plane", wall_inverse(pose, z, cfg.table_offset_m)[0]))
            else:
                extra = d.radius_m if d.type == "cylinder" else 0.0
                out.append((d.type, point_inverse(pose, (z[0] + extra, z[1]), cfg.table_offset_m)[0]))
    return out


def session_metrics(cfg: SessionConfig, detector: Detector, steps: list[Step]) -> dict | None:
    """metrics.json's content when the truth is known, else None."""
    from .metrics import evaluate, in_reach

    if cfg.truth is None or not steps or steps[-1].true_pose is None:
        return None
    def reach(kind, material, radius_m):
        far = [float(lib[kind].range_m.max()) for v, lib in detector.libraries.items()
               if v.material == material and not v.edge_orientation_rad
               and (kind != "cylinder" or abs(v.cylinder_radius_m - radius_m) < 1e-3)]
        return max(far, default=0.0)

    poses = table_poses(cfg, [s.true_pose for s in steps])
    ok = in_reach(cfg.truth, cfg.world, poses, reach, cfg.confirm_after)
    m = evaluate(steps[-1].landmarks, cfg.truth, ok, steps[-1].pose, steps[-1].true_pose,
                 single_detections(cfg, steps), single_detections(cfg, steps, placed_with="true"))
    nees = [s.nees for s in steps if s.nees is not None]
    m["pose_nees_mean"] = float(np.mean(nees)) if nees else None
    nis = [v for s in steps for v in s.nis]
    m["nis_mean"] = float(np.mean(nis)) if nis else None
    m["seed"] = cfg.seed
    return m


def run(cfg: SessionConfig, rig, log_path: Path | None, detector: Detector | None = None, progress=None,
        on_step=None) -> tuple[list[Step], Detector]:
    """Drive the planned session on ``rig``, logging every scan as it completes. Returns the
    steps, all but the last slim (:meth:`Step.slim`; ``on_step`` sees each whole), and the
    detector."""
    from .sessionlog import LogWriter

    detector = detector or build_detector(cfg, progress)
    session = Session(cfg, detector)
    moves = plan(cfg)
    sp = cfg.scan
    steps: list[Step] = []
    writer = LogWriter(log_path) if log_path is not None else None
    t0 = time.perf_counter()
    odo_pose = cfg.start_pose.copy()         # dead reckoning: lets a replay bridge a lost scan
    with one_blas_thread():
        try:
            if writer:
                writer.write(header_record(cfg, rig.info, cfg.seed), sync=True)
            for k in range(len(moves) + 1):
                odo = np.zeros(3) if k == 0 else rig.drive(moves[k - 1])
                odo_pose = compose(odo_pose, odo)
                reading = rig.scan(sp.start_mdeg, sp.step_mdeg, sp.count)
                truth = getattr(rig, "true_pose", None)
                step = session.step(odo, reading, truth, time.perf_counter() - t0)
                if steps:
                    steps[-1] = steps[-1].slim()
                steps.append(step)
                if writer:
                    writer.write(_scan_record(step, sp, odo_pose), sync=True)
                    writer.write(_detections_record(step))
                if on_step:
                    on_step(step)
                if progress:
                    progress(k + 1, len(moves) + 1, "session")
            if writer:
                writer.write({"record": "end", "steps": len(steps)}, sync=True)
        finally:
            if writer:
                writer.close()
    return steps, detector


def replay(log_path, overrides: list[str] | None = None, progress=None, on_step=None, detector=None,
           on_config=None, workers: int = 1, counts: dict | None = None):
    """Re-run detection and mapping from a log's raw scans, with its settings or others.
    Returns (config, steps, detector, skipped lines).

    The log is streamed: every step but the last is kept slim (:meth:`Step.slim`), so memory
    does not grow with the scans' data; ``on_step`` sees each step whole. ``workers``:
    processes that detect ahead of the mapper (:func:`detect_stream`, which fills
    ``counts``); the map is the same.
    """
    from .sessionlog import LogError, LogReader

    reader = LogReader(log_path)
    h = reader.header
    files = h.get("files")
    if not isinstance(h.get("config"), dict):
        raise LogError(f"{log_path}: the header holds no session config")
    if not (isinstance(files, dict) and all(isinstance(files.get(k), str) for k in _FILES)):
        raise LogError(f"{log_path}: the header lacks the texts of the {', '.join(_FILES)} files")
    with tempfile.TemporaryDirectory() as tmp:
        cfg_path = Path(tmp) / (h.get("config_name") or "session.yaml")
        cfg_path.write_text(yaml.safe_dump(h["config"], sort_keys=False), encoding="utf-8")
        cfg = load_session(cfg_path, overrides, files=h.get("files") or {})
    cfg = dataclasses.replace(cfg, source=str(log_path))
    if on_config:
        on_config(cfg)
    detector = detector or build_detector(cfg, progress)
    session = Session(cfg, detector)
    steps = []
    scans = ((item, item[1].intensity_v) for item in _scan_items(reader, cfg, log_path))
    # the stream is closed at once if on_step raises: the workers end then, not with the traceback
    detected = detect_stream(detector, session.angles, cfg.scan.circular, scans, workers, counts=counts)
    with one_blas_thread(), contextlib.closing(detected):
        for step in _replayed(cfg, session, detected, with_map=on_step is not None):
            if steps:
                steps[-1] = steps[-1].slim()
            steps.append(step)
            if on_step:
                on_step(step)
            if progress:
                progress(len(steps), None, "replay")
        if steps and steps[-1].landmarks is None:          # the map after the last step
            steps[-1] = dataclasses.replace(steps[-1], landmarks=session.mapper.estimates(confirmed_only=False))
    if progress and steps:
        progress(len(steps), len(steps), "replay")
    return cfg, steps, detector, reader.skipped


def _replayed(cfg: SessionConfig, session: Session, detected, with_map: bool):
    """The session's steps from the logged scans and their detections, lost scans bridged;
    ``with_map``: as :meth:`Session.step`'s."""
    last, last_pose = None, None
    for (index, reading, odo, true_pose, time_s, here), found in detected:
        moved = None
        gap = index != (0 if last is None else last + 1)
        if gap and here is not None:
            # scans were lost before this one: bridge them with the dead-reckoned poses
            odo = _between(cfg.start_pose if last_pose is None else last_pose, here)
            moved = True
        last, last_pose = index, here
        yield session.step(odo, reading, true_pose, time_s, moved, found, with_map)


def _scan_items(reader, cfg: SessionConfig, log_path):
    """The log's scan records as (index, reading, odometry, true pose, time, dead-reckoned
    pose), streamed; a record that does not parse is added to ``reader.skipped``."""
    from .sessionlog import Skipped, decode_mv

    for rec in reader.records():
        if rec.get("record") != "scan":
            continue
        try:
            n = int(rec["n_sensors"])
            count = int(rec["count"])
            if n != cfg.n_sensors:
                raise ValueError(f"{n} sensor(s), the session has {cfg.n_sensors}")
            mean = decode_mv(rec["mean_mv"], (n, count))
            std = decode_mv(rec["std_mv"], (n, count))
            angles = scan_angles_rad(rec["start_mdeg"], rec["step_mdeg"], count)
            odo = np.asarray(rec["odometry"], dtype=float).reshape(3)
            true_pose = None if rec.get("true_pose") is None else np.asarray(rec["true_pose"], float).reshape(3)
            here = None if rec.get("odometry_pose") is None else np.asarray(rec["odometry_pose"], float).reshape(3)
            index = int(rec["index"])
            time_s = float(rec.get("time_s") or 0.0)
            if not (np.all(np.isfinite(odo)) and (here is None or np.all(np.isfinite(here)))):
                raise ValueError("odometry is not finite")
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            reader.skipped.append(Skipped(-1, -1, f"scan record {rec.get('index')!r}: {exc}"))
            continue
        if (rec["start_mdeg"], rec["step_mdeg"], count) != (cfg.scan.start_mdeg, cfg.scan.step_mdeg, cfg.scan.count):
            raise ConfigError(f"{log_path}: scan {index} has other table angles than the session's scan settings")
        yield index, ScanReading(angles, mean, std), odo, true_pose, time_s, here


def _between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The move u, in a's frame, with a (+) u = b."""
    d = b[:2] - a[:2]
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], (b[2] - a[2] + math.pi) % (2 * math.pi) - math.pi])
