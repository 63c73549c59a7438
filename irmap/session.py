"""A mapping session: drive, scan, detect, map; one :class:`Step` per stop.

Step records are what the session log, the Rerun view and the summary read: they hold the
raw scan, the odometry, the detections and the map after the step, never anything the
viewers must recompute.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from irmap_robot.config import ConfigError
from irmap_robot.geometry import between, compose, wrap
from irmap_robot.rig import quantise_odometry, scan_angles_rad
from irmap_robot.simulator import ScanReading
from irmap_robot.world import TARGET_TYPES

from .config import ScanPlan, SessionConfig, apply_overrides, load_session, session_config
from .detector import Detector, RoomDetection, detect_stream
from .landmarks import model
from .mapper import LandmarkEstimate, Mapper, Observation
from .measurement import point_inverse
from .surfaces import ReferenceSet, build_detector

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
    localisation : in localize mode, "tracking", "lost" or "relocalised" (this step), else None
    robot : which robot stopped (0, 1, ...: its entry in the config's ``robots:``); odometry,
        poses, detections and NEES are that robot's, the map is the one all of them make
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
    localisation: str | None = None
    robot: int = 0

    def slim(self) -> "Step":
        """This step without its scan and map (``None``): what a session keeps of the steps
        before the last, so that a long one runs in memory that does not grow with the scans."""
        return dataclasses.replace(self, scan=None, landmarks=None)


def plan(cfg: SessionConfig, robot: int = 0) -> list[np.ndarray]:
    """The moves (robot frame) of ``robot`` in the session: at each waypoint a turn towards the next one,
    then equal straight steps of at most ``step_m``. The robot scans before the first move
    and after every move. Moves are in whole micrometres and microradians, as the wire
    carries them, so a serial rig drives exactly what the simulated one does."""
    moves = []
    p = cfg.robot_plans()[robot]
    pose = p.start_pose.copy()
    for target in p.waypoints_m:
        d = target - pose[:2]
        dist = float(np.hypot(*d))
        if dist < 1e-9:
            continue
        turn = math.atan2(d[1], d[0]) - pose[2]
        turn = wrap(turn)
        if abs(turn) > 1e-9:
            moves.append(quantise_odometry([0.0, 0.0, turn]))
            pose = compose(pose, moves[-1])
        n = max(1, int(math.ceil(dist / p.step_m - 1e-9)))
        for _ in range(n):
            moves.append(quantise_odometry([dist / n, 0.0, 0.0]))
            pose = compose(pose, moves[-1])
    return moves


# -- the session ---------------------------------------------------------------------------------
class Session:
    """Detector and mapper of one session: give it each stop's odometry and scan, get a
    :class:`Step`. The live run and the replay of a log both go through :meth:`step`, so the
    same inputs give the same map. Every robot of the config maps into the one mapper, from
    its known start pose."""

    def __init__(self, cfg: SessionConfig, detector: Detector):
        self.cfg = cfg
        self.detector = detector
        radius = cfg.targets.cylinder_radius_m
        self.mapper = Mapper(cfg.mode, pose=cfg.start_pose, pose_covariance=np.zeros((3, 3)),
                             offset_m=cfg.table_offset_m, cylinder_radius_m=radius,
                             gate_probability=cfg.gate_probability, new_probability=cfg.new_probability,
                             confirm_after=cfg.confirm_after, gate_chi2=cfg.gate_chi2, new_chi2=cfg.new_chi2,
                             prune_after=cfg.prune_after, forget_after=cfg.forget_after, cleaning=cfg.cleaning,
                             landmarks=list(cfg.saved_map) or None, reach_m=_reach(detector),
                             match_probability=cfg.match_probability)
        for p in cfg.robot_plans()[1:]:
            self.mapper.add_robot(p.start_pose, np.zeros((3, 3)))
        self.index = 0
        self.stops = [0] * self.mapper.robots         # each robot's stops so far
        self.angles = cfg.scan.angles_rad()[:cfg.scan.detected]     # a repeated last angle left out

    def detected_part(self, scan_v: np.ndarray) -> np.ndarray:
        """The readings ``(s, p)`` of a scan the detector sees (:attr:`ScanPlan.detected`)."""
        return scan_v[:, :self.cfg.scan.detected]

    def step(self, odometry, scan: ScanReading, true_pose=None, time_s: float = 0.0,
             moved: bool | None = None, found: list[RoomDetection] | None = None, with_map: bool = True,
             robot: int = 0) -> Step:
        """One stop of ``robot``: move by the odometry (SLAM) or take the pose (known mode: the true
        pose, standing in for an external localisation), detect, fuse. ``moved``: whether
        the odometry is a move to apply (default: for every stop but the robot's first); ``found``:
        the scan's detections when they are made elsewhere (:func:`detect_stream`);
        ``with_map``: whether the step holds the map (else ``landmarks`` is None, as in a
        slim step: making it is a good part of a replayed step's cost when nothing looks)."""
        odometry = np.asarray(odometry, dtype=float)
        m = self.mapper
        if not 0 <= robot < m.robots:
            raise ValueError(f"no robot {robot!r}: the session has {m.robots}")
        if m.mode != "known":
            if self.stops[robot] > 0 if moved is None else moved:
                m.move(odometry, self.cfg.odometry.covariance(odometry), robot=robot)
        elif true_pose is not None:
            m.set_pose(true_pose, robot=robot)
        elif self.stops[robot] > 0:
            raise ValueError("known-poses mode needs a pose for every scan")
        if found is None:
            found = self.detector.detect(self.angles, self.detected_part(scan.intensity_v), self.cfg.scan.circular)
        pose_before = m.pose_of(robot)
        n_nis = len(m.nis)
        n_found = len(m.relocalisations)
        obs = [Observation(d.type, d.range_m, d.azimuth_rad, d.covariance, d.posterior,
                           d.radius_m if d.type == "cylinder" else None) for d in found]
        ids = m.update(obs, robot=robot)
        landmarks = m.estimates(confirmed_only=False) if with_map else None
        radius = {lm.id: lm.radius_m for lm in m.landmarks if lm.type == "cylinder"}
        detections = [MappedDetection(d.type, d.range_m, d.azimuth_rad, d.covariance, d.posterior, i,
                                      _position(pose_before, d, self.cfg.table_offset_m),
                                      radius.get(i, 0.0) if d.type == "cylinder" else 0.0)
                      for d, i in zip(found, ids)]
        nees = None
        if true_pose is not None and m.mode != "known":
            e = np.asarray(true_pose, float) - m.pose_of(robot)
            e[2] = wrap(e[2])
            cov = m.pose_covariance_of(robot)
            nees = float(e @ np.linalg.solve(cov, e)) if np.linalg.det(cov) > 1e-30 else None
        step = Step(self.index, time_s, odometry, m.pose_of(robot), m.pose_covariance_of(robot),
                    None if true_pose is None else np.asarray(true_pose, float), scan, detections,
                    landmarks, list(m.nis[n_nis:]), nees, pose_before,
                    None if m.mode != "localize" else "relocalised" if len(m.relocalisations) > n_found else m.status,
                    robot)
        self.index += 1
        self.stops[robot] += 1
        return step


def _reach(detector: Detector) -> dict:
    """Per type, the nearest of the references' farthest ranges over their surfaces: any
    surface of that type is seen nearer than this (a saved cylinder predicted inside it by
    three standard deviations and missed there is gone: see the Mapper's ``reach_m``)."""
    out = {}
    for v, lib in detector.libraries.items():
        for t in TARGET_TYPES:
            far = float(lib[t].range_m.max())
            out[t] = min(out.get(t, far), far)
    return out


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
    return point_inverse(pose, (r, d.azimuth_rad), offset_m)[0]     # a wall's foot too: along its normal


# -- running and replaying -----------------------------------------------------------------------
def _scan_record(step: Step, plan_: ScanPlan, odometry_pose=None, robots: bool = False) -> dict:
    """``robots``: a session of a ``robots:`` config, whose records name their robot."""
    from .sessionlog import encode_mv

    return {"record": "scan", "index": step.index, **({"robot": step.robot} if robots else {}),
            "time_s": round(step.time_s, 6),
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


def header_record(cfg: SessionConfig, rig_info, seed: int, detector: Detector | None = None,
                  sets: list[ReferenceSet] = ()) -> dict:
    """The session log's header: the config as mapped (with every ``detector:`` setting and
    the mapper's cleaning distances, ``prune_after``, ``forget_after`` and ``match_probability``
    written out, so a replay detects and maps alike whatever irmap's defaults become), the
    texts of the files it names, the rig's ID, the reference datasets' names and hashes (their
    bytes follow in ``references`` records) and the detector's derived levels."""
    from .sessionlog import FORMAT, VERSION

    config = dict(cfg.raw)
    config["detector"] = dataclasses.asdict(cfg.detector)
    # the mapper's settings written out too: map cleaning's distances (in the config's cm) and
    # when tentative landmarks are let go, whatever irmap's defaults become
    cleaning = {(k[:-2] + "_cm" if k.endswith("_m") else k): (round(v * 100, 9) if k.endswith("_m") else v)
                for k, v in dataclasses.asdict(cfg.cleaning).items()}          # as the config writes them
    config["mapping"] = {**(config.get("mapping") or {}), "prune_after": cfg.prune_after,
                         "forget_after": cfg.forget_after, "match_probability": cfg.match_probability,
                         "cleaning": cleaning}
    if sets:
        # the datasets are in the log itself: a replay reads them from there, never from a path
        ref = dict(config.get("references") or {})
        ref.pop("datasets", None)
        if not cfg.variants:
            ref.pop("variants", None)        # replaced by --refs: the log's surfaces are its datasets
        config["references"] = ref
    return {"record": "header", "format": FORMAT, "version": VERSION, "seed": seed,
            "config_name": Path(cfg.source).name, "config": config, "files": cfg.files,
            "rig": {"name": rig_info.name, "version": rig_info.version, "n_sensors": rig_info.n_sensors,
                    "separation_m": rig_info.separation_m, "table_offset_m": list(rig_info.table_offset_m)},
            "references": [{"surface": rs.surface, "sha256": rs.sha256, "name": Path(rs.path).name} for rs in sets],
            "detector_levels": None if detector is None else detector.levels(),
            **({"robots": [{"start_pose": [float(v) for v in p.start_pose]} for p in cfg.robots]} if cfg.robots else {})}


def table_poses(cfg: SessionConfig, robot_poses) -> np.ndarray:
    """The table axis' poses (n, 3) for robot poses (n, 3)."""
    return np.array([compose(p, (*cfg.table_offset_m, 0.0)) for p in robot_poses])


def single_detections(cfg: SessionConfig, steps: list[Step], placed_with: str = "prior") -> list:
    """Each detection on its own, as a map of one scan would hold it: (type, (rho, phi) or
    position (2,)), placed with the pose the mapper had when it came (``"prior"``: the
    estimate before its step's update, the same pose knowledge as the fused map's) or with
    the ``"true"`` pose (the detector's error alone)."""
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
            out.append((d.type, model(d.type).inverse(pose, z, cfg.table_offset_m, d.radius_m)[0]))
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
    err = [float(np.hypot(*(s.pose[:2] - s.true_pose[:2]))) * 100 for s in steps if s.true_pose is not None]
    m["mean_pose_error_cm"] = float(np.mean(err)) if err else None
    if len(cfg.robots) > 1:
        _robot_metrics(m, cfg, steps)
    if cfg.mode == "localize":
        m["relocalised_at"] = [s.index for s in steps if s.localisation == "relocalised"]
        m["lost_at_end"] = steps[-1].localisation == "lost"
    nis = [v for s in steps for v in s.nis]
    m["nis_mean"] = float(np.mean(nis)) if nis else None
    m["seed"] = cfg.seed
    # a surface of the world no reference is made of is out of reach everywhere: said, since a
    # misnamed surface (--refs NAME=...) would otherwise pass as a room with nothing to find
    known = {v.material for v in detector.libraries}
    used = {mat for w in cfg.truth.walls for mat in w.materials} | {p.material for p in cfg.truth.points}
    m["surfaces_without_references"] = sorted(used - known)
    return m


def _robot_metrics(m: dict, cfg: SessionConfig, steps: list[Step]) -> None:
    """Several robots: each one's final and mean pose errors (``..._per_robot``, in robot
    order); ``final_pose_error_cm`` and ``final_heading_error_deg`` become the worst robot's."""
    final, heading, mean = [], [], []
    for k in range(len(cfg.robots)):
        mine = [s for s in steps if s.robot == k and s.true_pose is not None]
        if not mine:
            final.append(None), heading.append(None), mean.append(None)
            continue
        last = mine[-1]
        final.append(float(np.hypot(*(last.pose[:2] - last.true_pose[:2]))) * 100)
        heading.append(abs(math.degrees(wrap(last.pose[2] - last.true_pose[2]))))
        mean.append(float(np.mean([np.hypot(*(s.pose[:2] - s.true_pose[:2])) for s in mine])) * 100)
    m["robots"] = len(cfg.robots)
    m["final_pose_error_cm_per_robot"] = final
    m["final_heading_error_deg_per_robot"] = heading
    m["mean_pose_error_cm_per_robot"] = mean
    known = [v for v in final if v is not None]
    if known:
        m["final_pose_error_cm"] = max(known)
        m["final_heading_error_deg"] = max(v for v in heading if v is not None)
        m["final_pose_error_is"] = "the worst robot's (position and heading each)"


def run(cfg: SessionConfig, rig, log_path: Path | None, detector: Detector | None = None, progress=None,
        on_step=None) -> tuple[list[Step], Detector]:
    """Drive the planned session on ``rig``, logging every scan as it completes. Returns the
    steps, all but the last slim (:meth:`Step.slim`; ``on_step`` sees each whole), and the
    detector (made from ``cfg`` unless given). The reference datasets the config names go
    into the log; the table's offset is the one the rig reports (its ID reply).

    Several robots (a ``robots:`` config): ``rig`` is robot 0's, or a list of one rig per
    robot; given robot 0's alone, the others are the config's simulated rigs
    (:meth:`SessionConfig.simulated_rig`), closed at the end. The robots take their stops in
    turn (robot 0's first stop, robot 1's, ..., then their second ones), a robot whose plan
    has ended dropping out."""
    from .surfaces import read_reference_file

    # the datasets are read for the detector and for the log (a given detector without a log needs none)
    sets = [read_reference_file(r) for r in cfg.datasets] if detector is None or log_path is not None else []
    n_robots = len(cfg.robot_plans())
    rigs = list(rig) if isinstance(rig, (list, tuple)) else [rig]
    if len(rigs) > n_robots:
        raise ValueError(f"{len(rigs)} rigs for a session of {n_robots} robot(s)")
    made = []
    if len(rigs) < n_robots:
        if cfg.rig is not None:
            raise ConfigError(f"{cfg.source}: robots: a session of several robots needs a rig each: "
                              "irmap drives simulated ones only")
        made = [cfg.simulated_rig(robot=k) for k in range(len(rigs), n_robots)]
        rigs += made
    try:
        return _run(cfg, rigs, log_path, sets, detector, progress, on_step)
    finally:
        for r in made:
            r.close()


def _run(cfg: SessionConfig, rigs: list, log_path: Path | None, sets, detector: Detector | None, progress,
         on_step) -> tuple[list[Step], Detector]:
    from .sessionlog import LogWriter
    from .surfaces import embedded

    rig = rigs[0]
    if rig.info.n_sensors != cfg.n_sensors:
        raise ConfigError(f"{cfg.source}: robot.sensors: the config says {cfg.n_sensors}, the rig "
                          f"({rig.info.name}) reports {rig.info.n_sensors}")
    detector = detector or build_detector(cfg, progress, sets)
    offset = tuple(float(v) for v in rig.info.table_offset_m)
    if offset != tuple(cfg.table_offset_m):
        cfg = dataclasses.replace(cfg, table_offset_m=offset)
    session = Session(cfg, detector)
    moves = [plan(cfg, k) for k in range(len(rigs))]
    order = [(k, i) for i in range(max(len(mv) for mv in moves) + 1) for k in range(len(rigs)) if i <= len(moves[k])]
    sp = cfg.scan
    steps: list[Step] = []
    writer = LogWriter(log_path) if log_path is not None else None
    t0 = time.perf_counter()
    odo_pose = [p.start_pose.copy() for p in cfg.robot_plans()]     # dead reckoning: lets a replay bridge a lost scan
    with one_blas_thread():
        try:
            if writer:
                writer.write(header_record(cfg, rig.info, cfg.seed, detector, sets), sync=True)
                for rs in sets:
                    writer.write(embedded(rs), sync=True)
            for n, (r, k) in enumerate(order):
                odo = np.zeros(3) if k == 0 else rigs[r].drive(moves[r][k - 1])
                odo_pose[r] = compose(odo_pose[r], odo)
                reading = rigs[r].scan(sp.start_mdeg, sp.step_mdeg, sp.count)
                truth = getattr(rigs[r], "true_pose", None)
                step = session.step(odo, reading, truth, time.perf_counter() - t0, robot=r)
                if steps:
                    steps[-1] = steps[-1].slim()
                steps.append(step)
                if writer:
                    writer.write(_scan_record(step, sp, odo_pose[r], bool(cfg.robots)), sync=True)
                    writer.write(_detections_record(step))
                if on_step:
                    on_step(step)
                if progress:
                    progress(n + 1, len(order), "session")
            if writer:
                writer.write({"record": "end", "steps": len(steps)}, sync=True)
        finally:
            if writer:
                writer.close()
    return steps, detector


def replay(log_path, overrides: list[str] | None = None, progress=None, on_step=None, detector=None,
           on_config=None, workers: int = 1, counts: dict | None = None, refs: list[str] | None = None):
    """Re-run detection and mapping from a log's raw scans, with its settings or others.
    Returns (config, steps, detector, skipped lines).

    The references are the log's own (the simulated ones made again from the texts in its
    header, the datasets read from the log itself: nothing a log names is opened), or
    ``refs`` (``PATH`` or ``SURFACE=PATH``, as ``--refs`` gives them), which replace them.
    The log is streamed: every step but the last is kept slim (:meth:`Step.slim`), so memory
    does not grow with the scans' data; ``on_step`` sees each step whole. ``workers``:
    processes that detect ahead of the mapper (:func:`detect_stream`, which fills
    ``counts``); the map is the same.
    """
    from .config import FILES
    from .sessionlog import LogError, LogReader
    from .surfaces import from_embedded, read_reference_file

    reader = LogReader(log_path)
    h = reader.header
    if not isinstance(h.get("config"), dict):
        raise LogError(f"{log_path}: the header holds no session config")
    # the files' texts come from the header (irmap's defaults for those it lacks), read with
    # the log named in their errors; a file a log names is never opened
    files = h.get("files", {})
    if not isinstance(files, dict):
        raise LogError(f"{log_path}: header: files: expected the texts of the {', '.join(FILES)} files")
    for k in FILES:
        text = files.get(k)
        if text is not None and not isinstance(text, str):
            raise LogError(f"{log_path}: header: files.{k}: expected the file's text, got {type(text).__name__}")
    where = f"{log_path}: header: config"
    raw = apply_overrides(h["config"], overrides, where)
    world = raw.get("world")
    name = world.get("materials_from", "targets.yaml") if isinstance(world, dict) else "targets.yaml"
    if name != "targets.yaml":
        logged = h["config"].get("world")
        given = isinstance(logged, dict) and logged.get("materials_from", "targets.yaml") == name
        raise ConfigError(f"{where if given else '--set'}: world.materials_from: a replay takes the world's "
                          f"materials from the log's own targets text (targets.yaml), not from {name!r}: "
                          "it opens no file a log names")
    cfg = session_config(raw, where, Path("."), files=files, refs=refs, replaying=True,
                         files_where=f"{log_path}: header: ")
    offset = (h.get("rig") or {}).get("table_offset_m") if isinstance(h.get("rig"), dict) else None
    if isinstance(offset, list) and len(offset) == 2 and all(isinstance(v, (int, float)) and math.isfinite(v)
                                                             and abs(v) < 100 for v in offset):
        cfg = dataclasses.replace(cfg, table_offset_m=(float(offset[0]), float(offset[1])))   # the rig's, as mapped
    cfg = dataclasses.replace(cfg, source=str(log_path))
    if refs is not None:
        sets = [read_reference_file(r) for r in cfg.datasets]
    else:
        sets = [from_embedded(rec, str(log_path)) for rec in _references_records(reader)]
        listed = h.get("references") or []
        listed = [d for d in listed if isinstance(d, dict)] if isinstance(listed, list) else []
        held = {(rs.surface, rs.sha256) for rs in sets}
        missing = [d for d in listed if (d.get("surface"), d.get("sha256")) not in held]
        if missing:
            want = ", ".join(f"{d.get('surface')} ({d.get('name')}, sha256 {str(d.get('sha256'))[:12]})"
                             for d in missing)
            raise LogError(f"{log_path}: the log was mapped with reference datasets it does not hold: {want}; "
                           "give them with --refs PATH")
        if len(sets) != len(listed):
            raise LogError(f"{log_path}: the log holds {len(sets)} reference dataset(s) where its header lists "
                           f"{len(listed)}")
    cfg = dataclasses.replace(cfg, datasets=())          # a logged config's paths are never opened
    if on_config:
        on_config(cfg)
    detector = detector or build_detector(cfg, progress, sets)
    session = Session(cfg, detector)
    steps = []
    scans = ((item, session.detected_part(item[1].intensity_v)) for item in _scan_items(reader, cfg, log_path))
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


def _references_records(reader):
    """The log's ``references`` records: those before its first scan."""
    out = []
    for rec in reader.records():
        if rec.get("record") == "scan":
            break
        if rec.get("record") == "references":
            out.append(rec)
    return out


def _replayed(cfg: SessionConfig, session: Session, detected, with_map: bool):
    """The session's steps from the logged scans and their detections, lost scans bridged;
    ``with_map``: as :meth:`Session.step`'s. With several robots, a gap in the indices may be
    any robot's lost scan: each robot bridges its next scan after one with its own
    dead-reckoned poses."""
    starts = [p.start_pose for p in cfg.robot_plans()]
    last = None
    last_pose: list = [None] * len(starts)
    bridge = [False] * len(starts)
    for (index, reading, odo, true_pose, time_s, here, robot), found in detected:
        moved = None
        if index != (0 if last is None else last + 1):
            bridge = [True] * len(starts)
        if bridge[robot] and here is not None:
            # scans were lost before this one: bridge them with the dead-reckoned poses
            odo = between(starts[robot] if last_pose[robot] is None else last_pose[robot], here)
            moved = True
        bridge[robot] = False
        last, last_pose[robot] = index, here
        yield session.step(odo, reading, true_pose, time_s, moved, found, with_map, robot)


def _scan_items(reader, cfg: SessionConfig, log_path):
    """The log's scan records as (index, reading, odometry, true pose, time, dead-reckoned
    pose, robot), streamed, in strictly increasing index. A record that fails its checks
    (:func:`~irmap.sessionlog.parse_scan`), or whose index repeats or goes back (a duplicated
    line would otherwise be fused twice), is added to ``reader.skipped`` with its line and
    the reason, like a damaged line."""
    from .sessionlog import RecordError, Skipped, parse_scan

    last = None
    for line, offset, rec in reader.located():
        if rec.get("record") != "scan":
            continue
        try:
            scan = parse_scan(rec, cfg.n_sensors)
        except RecordError as exc:
            reader.skipped.append(Skipped(line, offset, f"scan record: {exc}"))
            continue
        if last is not None and scan.index <= last:
            what = "repeats" if scan.index == last else "comes after"
            reader.skipped.append(Skipped(line, offset, f"scan {scan.index} {what} scan {last}: "
                                                        "a scan index must increase"))
            continue
        if scan.robot >= len(cfg.robot_plans()):
            reader.skipped.append(Skipped(line, offset, f"scan {scan.index}: robot {scan.robot}, the session has "
                                                        f"{len(cfg.robot_plans())} (its config's robots:)"))
            continue
        if (scan.start_mdeg, scan.step_mdeg, scan.count) != (cfg.scan.start_mdeg, cfg.scan.step_mdeg, cfg.scan.count):
            raise ConfigError(f"{log_path}: scan {scan.index} has other table angles than the session's scan settings")
        last = scan.index
        angles = scan_angles_rad(scan.start_mdeg, scan.step_mdeg, scan.count)
        yield (scan.index, ScanReading(angles, scan.mean_v, scan.std_v), scan.odometry, scan.true_pose, scan.time_s,
               scan.odometry_pose, scan.robot)
