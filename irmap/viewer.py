"""Rerun views of a mapping session: the world, the scan, and the filter's health over time.

:func:`open_recording` makes a ``rerun.RecordingStream`` with the usual viewer options
(spawn a viewer, connect to one, serve the web viewer, save an ``.rrd``, or nothing at all);
:class:`SessionView` logs ground truth once and one :class:`~irmap.session.Step` at a time.
The view only reads results: the mapping runs the same with no view, and nothing here
computes anything the session has not already recorded, except geometry to draw.

Entities (paths are the constants below):

- ``world/...``, a 2-D map in the world frame, metres. Rerun's 2-D views are y-down (image
  convention), so a static ``Transform3D(scale=[1, -1, 1])`` on ``world`` turns the map y-up;
  the data stay in world coordinates (only the viewer's hover read-out of root coordinates
  shows y negated). Ground truth under ``world/truth`` (static); the robot's path, pose and
  95 % pose ellipse under ``world/robot``, and in a session of several robots robot k's
  (k >= 1) under ``world/robot/k`` (:func:`robot_entities`); the map under ``world/landmarks`` (walls as
  segments over their extent, points by type, cylinders as circles, 95 % ellipses); a saved
  map the session started from (``mapping.map`` or ``mapping.prior_map``) under
  ``world/saved_map``, static, in translucent violet; this scan's
  detections under ``world/detections`` (points and rays from the table's axis).
- ``log/localisation``, in localize mode: a line each time a robot's state changes
  (tracking, lost, relocalised), at its step; the pose arrow's label says the state too.
- ``scan/...``, one scan: intensity (V, up) against table angle (rad, right), a line per
  sensor, and a vertical marker at each detection's azimuth. The 2-D view keeps a 1:1 aspect,
  so radians against volts (about 4-6 rad by 0-10 V) reads without rescaling; degrees would
  flatten it. Also y-flipped, also only a transform.
- ``plots/...``, time series: landmark counts by type, NIS of the step's associations with the
  95 % gate of one 2-dof NIS, and the pose NEES with its 3-dof 95 % bound when the truth is known.

Timelines: ``pose`` (sequence, ``Step.index``) and ``session_time`` (duration, ``Step.time_s``).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from irmap_robot.turntable import SENSOR_NAMES

from .drawing import (PATH_COLOR, TRUE_PATH_COLOR, TRUTH_COLOR, TYPE_COLORS, circles_m, ellipses_m, k_sigma,
                      table_axis_m, wall_segments_m)
from .mapper import LANDMARK_TYPES, LandmarkEstimate
from .session import MappedDetection, Step
from .truth import Truth

__all__ = ["open_recording", "session_blueprint", "SessionView", "ENTITIES", "robot_entities", "TIMELINES", "LANDMARK_SERIES",
           "NIS_BOUND_95", "NEES_BOUND_95", "SAVED_MAP_COLOR", "landmark_arrays", "landmark_counts", "detection_arrays", "scan_strips"]

log = logging.getLogger("irmap.viewer")

TIMELINES = ("pose", "session_time")
NIS_BOUND_95 = 5.991464547107979         # chi-square 95 % quantile, 2 dof: one association
NEES_BOUND_95 = 7.814727903251178        # chi-square 95 % quantile, 3 dof: the pose (x, y, heading)
LANDMARK_SERIES = (*LANDMARK_TYPES, "total", "confirmed")

ENTITIES = {
    "world": "world",
    "truth_walls": "world/truth/walls",
    "truth_points": "world/truth/points",
    "truth_cylinders": "world/truth/cylinders",
    "path": "world/robot/path",
    "pose": "world/robot/pose",
    "pose_covariance": "world/robot/covariance",
    "true_path": "world/robot/true_path",
    "true_pose": "world/robot/true_pose",
    "walls": "world/landmarks/walls",
    "points": "world/landmarks/points",
    "cylinders": "world/landmarks/cylinders",
    "covariance": "world/landmarks/covariance",
    "saved_walls": "world/saved_map/walls",
    "saved_points": "world/saved_map/points",
    "saved_cylinders": "world/saved_map/cylinders",
    "saved_covariance": "world/saved_map/covariance",
    "localisation": "log/localisation",
    "detections": "world/detections/points",
    "rays": "world/detections/rays",
    "scan": "scan",
    "intensity": "scan/intensity",
    "scan_detections": "scan/detections",
    "scan_axes": "scan/axes",
    "landmark_counts": "plots/landmarks",
    "nis": "plots/nis",
    "nees": "plots/nees",
}
_E = ENTITIES
_ROBOT_KEYS = ("path", "pose", "pose_covariance", "true_path", "true_pose")


def robot_entities(robot: int) -> dict:
    """The entity paths of ``robot``'s path, pose, pose ellipse, true path and true pose:
    robot 0's are :data:`ENTITIES`' (``world/robot/path``, ...), robot k's are under
    ``world/robot/k`` (``world/robot/1/path``, ...)."""
    if robot == 0:
        return {k: _E[k] for k in _ROBOT_KEYS}
    return {k: f"world/robot/{robot}/{_E[k].rsplit('/', 1)[1]}" for k in _ROBOT_KEYS}

SAVED_MAP_COLOR = (150, 110, 190, 160)     # a saved map under the live one: violet, translucent
_FLIP_Y = rr.Transform3D(scale=[1.0, -1.0, 1.0])
_SENSOR_COLORS = {"centre": (60, 60, 60), "left": (200, 30, 30), "right": (30, 30, 200)}
_TENTATIVE_ALPHA = 110
_ARROW_M = 0.15
_DEFAULT_VIEWER_PORT = 9876


def session_blueprint() -> rrb.Blueprint:
    """The layout: the world view (large, left), the scan view and the time series (right).

    Both spatial views have origin ``/`` so that the y-flip logged on ``world`` and ``scan``
    applies (a view rooted at ``world`` would be in that entity's own, unflipped space)."""
    # the paths are logged a segment a step; the world view shows every segment up to the cursor
    trail = rrb.VisibleTimeRanges([rrb.VisibleTimeRange(t, start=rrb.TimeRangeBoundary.infinite(),
                                                        end=rrb.TimeRangeBoundary.cursor_relative())
                                   for t in TIMELINES])
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(name="World", origin="/", contents="world/**",
                              overrides={ENTITIES["path"]: trail, ENTITIES["true_path"]: trail}),
            rrb.Vertical(
                rrb.Spatial2DView(name="Scan", origin="/", contents="scan/**"),
                rrb.TimeSeriesView(name="Landmarks", origin="plots/landmarks"),
                rrb.TimeSeriesView(name="Consistency (NIS, NEES)", origin="/", contents=["plots/nis", "plots/nees"]),
                rrb.TextLogView(name="Localisation", origin="log"),
                row_shares=[2, 1, 1, 0.5],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline="pose"),
        collapse_panels=True,
    )


def open_recording(application_id: str, *, recording_id: str | None = None, spawn: bool = False,
                   connect: str | None = None, serve: bool = False, save: str | Path | None = None,
                   headless: bool = False, blueprint: rrb.Blueprint | None = None,
                   viewer_port: int = _DEFAULT_VIEWER_PORT, serve_port: int | None = None) -> rr.RecordingStream:
    """A recording stream with its sinks, carrying ``blueprint`` (default :func:`session_blueprint`).

    spawn : start the bundled native viewer on ``viewer_port`` and stream to it (needs a display)
    connect : a gRPC URL of a running viewer or ``rerun --serve-grpc``, e.g.
        ``rerun+http://127.0.0.1:9876/proxy``
    serve : host a gRPC server on 127.0.0.1 (``serve_port``, default 9876) and the web viewer
        over HTTP (rerun's default port 9090), and open a browser on it; keep the process alive
        while watching
    save : write an ``.rrd`` (with a footer once the stream is disconnected)
    headless : no sink at all: everything logged is serialised and dropped, nothing leaves the
        process and nothing piles up in memory (benchmarks, dry runs); excludes the others

    spawn, connect, serve and save combine (e.g. watch live and keep the file). One of them or
    ``headless`` is required: a stream with no sink would buffer everything in memory.
    Call ``rec.disconnect()`` at the end to finish the file.
    """
    wanted = {"spawn": bool(spawn), "connect": connect is not None, "serve": bool(serve), "save": save is not None}
    if headless and any(wanted.values()):
        raise ValueError(f"headless excludes {', '.join(k for k, v in wanted.items() if v)}")
    if not headless and not any(wanted.values()):
        raise ValueError("choose where the recording goes: spawn, connect, serve, save or headless")
    bp = session_blueprint() if blueprint is None else blueprint
    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    if headless:
        rec.set_sinks()
        return rec
    sinks = []
    if save is not None:
        Path(save).parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(save)))
    if connect is not None:
        sinks.append(rr.GrpcSink(connect))
    if spawn:
        rec.spawn(port=viewer_port, connect=False)
        sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{viewer_port}/proxy"))
    server = None
    if serve:
        server = rr.GrpcServerSink(bind_ip="127.0.0.1", port=serve_port)
        sinks.append(server)
    rec.set_sinks(*sinks, default_blueprint=bp)
    if server is not None:
        rr.serve_web_viewer(connect_to=server.uri)
        log.info("serving the web viewer on http://localhost:9090 for %s", server.uri)
    return rec


# -- arrays to draw (pure) ---------------------------------------------------------------------

def _rgba(types, confirmed=None) -> np.ndarray:
    """(m, 4) uint8 colours by type; tentative items (confirmed False) are translucent."""
    out = np.array([(*TYPE_COLORS.get(t, TYPE_COLORS["point"]), 255) for t in types], dtype=np.uint8).reshape(-1, 4)
    if confirmed is not None and len(out):
        out[~np.asarray(confirmed, dtype=bool), 3] = _TENTATIVE_ALPHA
    return out


def landmark_arrays(landmarks: list[LandmarkEstimate], cylinder_radius_m: float, probability: float = 0.95) -> dict:
    """What the map view draws, as arrays (world frame, metres).

    walls : (w, 2, 2) segments, wall_labels (w,), wall_colors (w, 4);
    points : (q, 2) means of every non-wall landmark (corners, edges, points, cylinder centres),
    point_labels (q,), point_colors (q, 4); ellipses : (q, 49, 2) their ``probability`` ellipses;
    circles : (c, 49, 2) the cylinders' outlines, circle_colors (c, 4)."""
    walls = [lm for lm in landmarks if lm.type == "plane"]
    pts = [lm for lm in landmarks if lm.type != "plane"]
    cyl = [lm for lm in pts if lm.type == "cylinder"]
    mean = np.array([lm.mean for lm in pts], dtype=float).reshape(-1, 2)
    cov = np.array([lm.covariance for lm in pts], dtype=float).reshape(-1, 2, 2)
    return {
        "walls": wall_segments_m([lm.mean for lm in walls], [lm.extent_m for lm in walls]),
        "wall_labels": [f"plane {lm.id}" for lm in walls],
        "wall_colors": _rgba(["plane"] * len(walls), [lm.confirmed for lm in walls]),
        "points": mean,
        "point_labels": [f"{lm.type} {lm.id}" for lm in pts],
        "point_colors": _rgba([lm.type for lm in pts], [lm.confirmed for lm in pts]),
        "ellipses": ellipses_m(mean, cov, k_sigma(probability)),
        "circles": circles_m(np.array([lm.mean for lm in cyl], dtype=float).reshape(-1, 2), cylinder_radius_m),
        "circle_colors": _rgba(["cylinder"] * len(cyl), [lm.confirmed for lm in cyl]),
    }


def landmark_counts(landmarks: list[LandmarkEstimate]) -> np.ndarray:
    """(len(LANDMARK_SERIES),) landmarks of each type, then the total and the confirmed."""
    types = [lm.type for lm in landmarks]
    return np.array([types.count(t) for t in LANDMARK_TYPES] + [len(types), sum(lm.confirmed for lm in landmarks)],
                    dtype=float)


def detection_arrays(detections: list[MappedDetection], axis_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions (d, 2) of the detections in the world frame and rays (d, 2, 2) from the table's
    axis ``axis_m`` (2,) to each."""
    pos = np.array([d.position_m for d in detections], dtype=float).reshape(-1, 2)
    rays = np.stack([np.broadcast_to(axis_m, pos.shape), pos], axis=1)
    return pos, rays


def scan_strips(table_angle_rad: np.ndarray, intensity_v: np.ndarray) -> np.ndarray:
    """(n_sensors, p, 2) line strips of (table angle rad, intensity V), one per sensor."""
    a = np.asarray(table_angle_rad, dtype=np.float32)
    v = np.asarray(intensity_v, dtype=np.float32).reshape(-1, a.size)
    return np.stack([np.broadcast_to(a, v.shape), v], axis=-1)


class SessionView:
    """Logs a session into a recording stream.

    rec : the stream (see :func:`open_recording`)
    table_offset_m : (forward, left) of the turntable's axis in the robot frame, for the rays
    cylinder_radius_m : radius drawn for cylinder landmarks
    flush_every : ``rec.flush()`` after every this many steps (0: never), so that a killed
        process leaves an ``.rrd`` readable up to the last flush
    probability : of the covariance ellipses (0.95: about 2.45 sigma)

    Builds nothing until asked; the constructor logs the static parts (the y-flips, the series
    names and colours)."""

    def __init__(self, rec: rr.RecordingStream, table_offset_m=(0.0, 0.0), *, cylinder_radius_m: float = 0.048,
                 flush_every: int = 10, probability: float = 0.95):
        if flush_every < 0:
            raise ValueError(f"flush_every must be >= 0, got {flush_every}")
        self.rec = rec
        self.table_offset_m = (float(table_offset_m[0]), float(table_offset_m[1]))
        self.cylinder_radius_m = float(cylinder_radius_m)
        self.flush_every = int(flush_every)
        self.probability = float(probability)
        self._k = k_sigma(self.probability)
        self._last_point: dict[str, tuple[float, float]] = {}     # entity -> where its path got to
        self._points: dict[str, list] = {}       # robot k >= 1: entity -> its whole path so far
        self._steps = 0
        self._scan_axes_logged = False
        self._status: dict[int, str] = {}        # robot -> its localisation state at its last step
        self._log_static()

    # -- static --------------------------------------------------------------------------------
    def _log_static(self) -> None:
        rec = self.rec
        rec.log(_E["world"], _FLIP_Y, static=True)
        rec.log(_E["scan"], _FLIP_Y, static=True)
        rec.log(_E["landmark_counts"], rr.SeriesLines(
            names=list(LANDMARK_SERIES),
            colors=[TYPE_COLORS[t] for t in LANDMARK_TYPES] + [PATH_COLOR, (120, 120, 120)]), static=True)
        rec.log(_E["nis"], rr.SeriesLines(names=["mean NIS", "max NIS", "95% gate, one NIS (2 dof)"],
                                          colors=[(0, 114, 178), (213, 94, 0), (150, 150, 150)]), static=True)
        rec.log(_E["nees"], rr.SeriesLines(names=["pose NEES", "95% bound (3 dof)"],
                                           colors=[(0, 158, 115), (150, 150, 150)]), static=True)

    def log_truth(self, truth: Truth) -> None:
        """Ground truth, static, in a muted grey: wall segments, corners and edges as points
        labelled by type, cylinders as circles of their true radii."""
        rec = self.rec
        segs = np.array([np.stack(s) for s in truth.segments()], dtype=np.float32).reshape(-1, 2, 2)
        rec.log(_E["truth_walls"], rr.LineStrips2D(segs, colors=[TRUTH_COLOR], radii=0.015, draw_order=0.0),
                static=True)
        pts = [p for p in truth.points if p.type != "cylinder"]
        rec.log(_E["truth_points"], rr.Points2D(np.array([p.position_m for p in pts], dtype=np.float32).reshape(-1, 2),
                                                labels=[f"true {p.type}" for p in pts], show_labels=False,
                                                colors=[TRUTH_COLOR], radii=0.03, draw_order=0.0), static=True)
        cyl = [p for p in truth.points if p.type == "cylinder"]
        circles = circles_m(np.array([p.position_m for p in cyl], dtype=float).reshape(-1, 2), [p.radius_m for p in cyl])
        rec.log(_E["truth_cylinders"], rr.LineStrips2D(circles.astype(np.float32), colors=[TRUTH_COLOR], radii=0.01,
                                                       labels=[f"true cylinder r={p.radius_m * 100:.1f} cm" for p in cyl],
                                                       show_labels=False, draw_order=0.0), static=True)

    def log_saved_map(self, landmarks: list[LandmarkEstimate]) -> None:
        """The saved map a session starts from (localize's fixed map, or SLAM's prior map),
        static: walls over their extent, points and cylinders with their 95 % ellipses, in
        :data:`SAVED_MAP_COLOR`, under the live map so that what the session adds or moves shows."""
        rec = self.rec
        a = landmark_arrays(landmarks, self.cylinder_radius_m, self.probability)
        color = [SAVED_MAP_COLOR]
        rec.log(_E["saved_walls"], rr.LineStrips2D(a["walls"].astype(np.float32), colors=color, radii=0.03,
                                                   labels=[f"saved {t}" for t in a["wall_labels"]],
                                                   show_labels=False, draw_order=1.0), static=True)
        rec.log(_E["saved_points"], rr.Points2D(a["points"].astype(np.float32), colors=color, radii=0.045,
                                                labels=[f"saved {t}" for t in a["point_labels"]], show_labels=False,
                                                draw_order=1.0), static=True)
        rec.log(_E["saved_covariance"], rr.LineStrips2D(a["ellipses"].astype(np.float32), colors=color, radii=0.002,
                                                        draw_order=1.0), static=True)
        rec.log(_E["saved_cylinders"], rr.LineStrips2D(a["circles"].astype(np.float32), colors=color, radii=0.012,
                                                       draw_order=1.0), static=True)

    # -- per step ------------------------------------------------------------------------------
    def log_step(self, step: Step) -> None:
        """Everything of one step, at ``pose = step.index`` and ``session_time = step.time_s``."""
        rec = self.rec
        rec.set_time(TIMELINES[0], sequence=int(step.index))
        rec.set_time(TIMELINES[1], duration=float(step.time_s))
        self._log_robot(step)
        self._log_landmarks(step.landmarks)
        self._log_detections(step)
        self._log_scan(step)
        self._log_plots(step)
        self._steps += 1
        if self.flush_every and self._steps % self.flush_every == 0:
            rec.flush()

    def flush(self) -> None:
        self.rec.flush()

    def _log_robot(self, step: Step) -> None:
        rec = self.rec
        e = robot_entities(int(step.robot))
        label = "robot" if step.robot == 0 else f"robot {step.robot}"
        if step.localisation is not None:
            label += f" ({step.localisation})"
            self._log_localisation(step, label)
        x, y, th = (float(v) for v in step.pose)
        # robot 0's path grows by one segment a step (the blueprint shows them all up to the
        # cursor), so a long session costs the same per step; the other robots' are logged
        # whole each step, which needs no entry in the blueprint
        self._log_path(step.robot, e["path"], (x, y), PATH_COLOR, 0.006)
        rec.log(e["pose"], rr.Arrows2D(origins=[[x, y]], vectors=[[_ARROW_M * np.cos(th), _ARROW_M * np.sin(th)]],
                                        colors=[PATH_COLOR], radii=0.012, labels=[label]))
        cov = np.asarray(step.pose_covariance, dtype=float)[:2, :2]
        rec.log(e["pose_covariance"], rr.LineStrips2D(ellipses_m([[x, y]], [cov], self._k).astype(np.float32),
                                                       colors=[PATH_COLOR], radii=0.003))
        if step.true_pose is not None:
            tx, ty, tth = (float(v) for v in step.true_pose)
            self._log_path(step.robot, e["true_path"], (tx, ty), TRUE_PATH_COLOR, 0.004)
            rec.log(e["true_pose"], rr.Arrows2D(origins=[[tx, ty]],
                                                vectors=[[_ARROW_M * np.cos(tth), _ARROW_M * np.sin(tth)]],
                                                colors=[TRUE_PATH_COLOR], radii=0.008,
                                                labels=["true" if step.robot == 0 else f"true {step.robot}"]))

    def _log_localisation(self, step: Step, label: str) -> None:
        """A line in ``log/localisation`` when the robot's state differs from its last step's
        (its first step's too): lost is a warning, the rest information."""
        if self._status.get(step.robot) == step.localisation:
            return
        self._status[step.robot] = step.localisation
        x, y, th = (float(v) for v in step.pose)
        sd_cm = 100.0 * float(np.sqrt(max(np.trace(np.asarray(step.pose_covariance)[:2, :2]), 0.0)))
        text = (f"stop {step.index}: {label}, pose ({x:.3f} m, {y:.3f} m, {np.degrees(th):.1f} deg), "
                f"position sd {sd_cm:.1f} cm")
        self.rec.log(_E["localisation"], rr.TextLog(text, level="WARN" if step.localisation == "lost" else "INFO"))

    def _log_path(self, robot: int, entity: str, xy, color, radius: float) -> None:
        """Robot 0's path: a segment (:meth:`_log_segment`); another robot's: the whole path."""
        if robot == 0:
            self._log_segment(entity, xy, color, radius)
            return
        pts = self._points.setdefault(entity, [])
        pts.append(xy)
        self.rec.log(entity, rr.LineStrips2D([np.array(pts if len(pts) > 1 else pts * 2, dtype=np.float32)],
                                             colors=[color], radii=radius))

    def _log_segment(self, entity: str, xy, color, radius: float) -> None:
        """From the path's previous point to ``xy``; the first step logs the point."""
        start = self._last_point.get(entity, xy)
        self._last_point[entity] = xy
        self.rec.log(entity, rr.LineStrips2D([np.array([start, xy], dtype=np.float32)], colors=[color], radii=radius))

    def _log_landmarks(self, landmarks: list[LandmarkEstimate]) -> None:
        rec = self.rec
        a = landmark_arrays(landmarks, self.cylinder_radius_m, self.probability)
        rec.log(_E["walls"], rr.LineStrips2D(a["walls"].astype(np.float32), colors=a["wall_colors"], radii=0.02,
                                             labels=a["wall_labels"], draw_order=10.0))
        rec.log(_E["points"], rr.Points2D(a["points"].astype(np.float32), colors=a["point_colors"], radii=0.03,
                                          labels=a["point_labels"], draw_order=12.0))
        rec.log(_E["covariance"], rr.LineStrips2D(a["ellipses"].astype(np.float32), colors=a["point_colors"],
                                                  radii=0.003, draw_order=11.0))
        rec.log(_E["cylinders"], rr.LineStrips2D(a["circles"].astype(np.float32), colors=a["circle_colors"],
                                                 radii=0.008, draw_order=11.0))

    def _log_detections(self, step: Step) -> None:
        rec = self.rec
        axis = table_axis_m(step.pose, self.table_offset_m)
        pos, rays = detection_arrays(step.detections, axis)
        colors = _rgba([d.type for d in step.detections])
        labels = [d.type for d in step.detections]
        rec.log(_E["detections"], rr.Points2D(pos.astype(np.float32), colors=colors, radii=0.02, labels=labels,
                                              show_labels=False, draw_order=13.0))
        rec.log(_E["rays"], rr.LineStrips2D(rays.astype(np.float32), colors=colors, radii=0.002, draw_order=9.0))

    def _log_scan(self, step: Step) -> None:
        rec = self.rec
        scan = step.scan
        strips = scan_strips(scan.table_angle_rad, scan.intensity_v)
        names = SENSOR_NAMES.get(len(strips), tuple(f"sensor {i}" for i in range(len(strips))))
        rec.log(_E["intensity"], rr.LineStrips2D(strips, labels=list(names), radii=0.01,
                                                 colors=[_SENSOR_COLORS.get(n, PATH_COLOR) for n in names]))
        top = float(max(np.max(strips[..., 1], initial=0.0), 1.0)) * 1.05
        az = np.array([d.azimuth_rad for d in step.detections], dtype=np.float32)
        marks = np.stack([np.stack([az, np.zeros_like(az)], -1), np.stack([az, np.full_like(az, top)], -1)], axis=1)
        rec.log(_E["scan_detections"], rr.LineStrips2D(marks.reshape(-1, 2, 2), radii=0.008,
                                                       colors=_rgba([d.type for d in step.detections]),
                                                       labels=[d.type for d in step.detections]))
        if not self._scan_axes_logged and strips.shape[1]:
            lo, hi = float(strips[0, 0, 0]), float(strips[0, -1, 0])
            rec.log(_E["scan_axes"], rr.LineStrips2D([[[lo, 0.0], [hi, 0.0]], [[0.0, 0.0], [0.0, top]]],
                                                     colors=[TRUTH_COLOR], radii=0.005,
                                                     labels=["0 V", "heading (0 rad)"]), static=True)
            self._scan_axes_logged = True

    def _log_plots(self, step: Step) -> None:
        rec = self.rec
        rec.log(_E["landmark_counts"], rr.Scalars(landmark_counts(step.landmarks)))
        if step.nis:
            nis = np.asarray(step.nis, dtype=float)
            rec.log(_E["nis"], rr.Scalars([float(nis.mean()), float(nis.max()), NIS_BOUND_95]))
        if step.nees is not None:
            rec.log(_E["nees"], rr.Scalars([float(step.nees), NEES_BOUND_95]))
