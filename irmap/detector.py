"""From a wide scan to detections: segmentation, a template fit per return, corners from walls.

A room is made of several materials, and a painted wall (Lambertian) returns a far broader
hump than the papers' varnished wood, so the detector holds one reference library per
*surface variant* (a material, and for cylinders a radius), each one scan per type and range,
simulated or calibrated on a rig (:mod:`irmap.surfaces`). Every level it works with is read
off them (:class:`DetectorSettings`). For every return of a scan (:mod:`irmap.segmentation`) it fits
each variant's plane, edge and cylinder references to the return's own positions (the rest
of the window is masked, so a neighbour's hump does not count), the irmap ``best`` method
of :mod:`irmap.classify.best`. The best type over all variants wins; the softmax of the fit
costs, with the temperature learned on the references, is the posterior over types.

A wall's references hold where the beam lies all on it, so a wall is fitted again away from
its ends; a face seen with its normal near an end fits them less well, and its detection's
covariance says so. A face narrower than the references' hump (a pillar's) fits no
reference at all: it is fitted through its window, with the wall behind it where that is in
reach (:mod:`irmap.face`), and its ends are edges (``narrow_faces: cut-short`` leaves it
undecided). A thin pole in front of a wall (a pipe)
is a narrow hump on the wall's broad one: where nothing else fits, it is fitted on its top
with the wall's light as a constant background.

A corner in a room is where two walls meet: its return is the two walls' humps with the
valley between them staying well above the noise floor (paper B's corner is exactly such a
double hump). So two touching plane returns whose normals are 90° apart and whose lines
meet in front of the table, in the direction of their valley, give a corner detection at
the lines' intersection, its covariance propagated from the two walls'.

Frames: table angles and azimuths counter-clockwise from the robot's heading; ranges from
the table's axis with the papers' conventions (plane: perpendicular, corner: vertex, edge:
apex, cylinder: nearest surface).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from irmap_robot.geometry import difference, wrap
from irmap_robot.world import TARGET_TYPES

from .classify.base import summarize
from .classify.best import FitDetail, Prepared, TemplateFit
from .classify.calibration import Calibration, calibrate, _log_softmax
from .detection import UNDECIDED, Detection
from .face import FaceFit, beam_width_bound_rad, fit_face, point_widths, range_blend, wider_than_a_point
from .references import ReferenceLibrary
from .segmentation import Return, returns

__all__ = ["Variant", "Detector", "DetectorSettings", "Spread", "RoomDetection", "detect_stream", "near_limit"]

_SINGLE_TYPES = ("plane", "edge", "cylinder")
_PLANE, _CYLINDER = TARGET_TYPES.index("plane"), TARGET_TYPES.index("cylinder")


@dataclass(frozen=True)
class Spread:
    """How far a type's detections in a room miss, against what their fit or references say:
    factors on the standard deviations of the range and of the azimuth. Beyond
    ``grows_from_m`` the azimuth's factor grows as the square of the range (a room's surfaces
    differ from the references by a roughly fixed amount of light, against a hump whose height
    falls with the range squared, so they move its fit by an angle that grows as much)."""

    range: float = 1.0
    azimuth: float = 1.0
    grows_from_m: float = math.inf

    def __post_init__(self):
        if not (self.range > 0 and self.azimuth > 0 and self.grows_from_m > 0):
            raise ValueError(f"a spread's factors and its range must be positive, not {self}")

    def factors(self, range_m: float) -> np.ndarray:
        """(2,) the factors on (range, azimuth) standard deviations at ``range_m``."""
        growth = (range_m / self.grows_from_m) ** 2 if math.isfinite(range_m) else 1.0
        return np.array([self.range, self.azimuth * max(1.0, growth)])

    def apply(self, covariance: np.ndarray, range_m: float) -> np.ndarray:
        """``covariance`` (2, 2) of (range, azimuth) with the factors applied: F C F, F diagonal."""
        f = self.factors(range_m)
        return covariance * np.outer(f, f)


_GAP_SHRINK = 16.0        # leave-one-out over in-grid variance: the gap doubled, error ~ gap^2, variance ~ gap^4


@dataclass(frozen=True)
class Variant:
    """A surface the references are made of: a material name and a cylinder radius; and, for
    a variant that holds edges seen off their bisector, the edge's orientation (its edge
    references are turned by it about the apex, and only they are fitted)."""

    material: str
    cylinder_radius_m: float
    edge_orientation_rad: float = 0.0

    @property
    def name(self) -> str:
        extra = f"/edge{math.degrees(self.edge_orientation_rad):+.0f}deg" if self.edge_orientation_rad else ""
        return f"{self.material}/r{self.cylinder_radius_m * 100:g}cm{extra}"

    @property
    def types(self) -> tuple[str, ...]:
        """The types this variant's references are fitted for."""
        return ("edge",) if self.edge_orientation_rad else _SINGLE_TYPES


@dataclass(frozen=True)
class RoomDetection(Detection):
    """A :class:`~irmap.detection.Detection` with what the room detector adds: the surface
    variant that fitted best (None for a corner) and its cylinder radius."""

    variant: str | None = None
    radius_m: float = 0.0
    fit_rms_v: float = 0.0
    peak_v: float = 0.0


class _Best(NamedTuple):
    """A window's best fit over some variants: its residual RMS over the mask, type index,
    range, azimuth in the window, variant, the per-type costs (4,) over the variants tried,
    and what :meth:`TemplateFit.covariance` needs of it."""

    rms_v: float
    type_index: int
    range_m: float
    azimuth_rad: float
    variant: Variant
    per_type: np.ndarray
    detail: FitDetail
    prepared: Prepared


@dataclass(frozen=True)
class DetectorSettings:
    """The room detector's settings: the ``detector:`` section of a session config, every key
    optional (``docs/mapping.md#detector-settings``), all recorded in the session log.

    None is in volts: every level is derived from the references (their noise, and the
    peaks of their farthest scans, the dimmest readings they show to be useful), and the
    settings are multiples or fractions of those. The angles are the detector's geometry
    of a wall's end, in degrees: they depend on the beam's width and are keys for that.
    """

    floor_sigmas: float = 5.0               # a reading below this many noise sigmas is nothing
    prominence_floors: float = 2.0          # the smallest hump, in floors
    faint_fraction: float = 1.55            # a return whose peak is below this fraction of the dimmest
    #                                         reference's peak (the farthest scan of the dimmest type) is undecided
    rms_sigmas: float = 3.0                 # a fit's residual allowance: this many noise sigmas ...
    rms_fraction: float = 0.01              # ... plus this fraction of the return's peak
    cliff_fraction: float = 0.15            # a wall's end is a cliff if, cliff_inside_deg inside it, it reads this much of its peak
    cliff_inside_deg: float = 4.0
    cliff_min_fraction: float = 0.7         # ... and makes an edge where that reading is at least this fraction of
    #                                         the wall's farthest reference's peak (fainter: a wall fading out of reach)
    cliff_bearing_sd_deg: float = 0.5       # an end's bearing, read where the reading halves
    cliff_cut_deg: float = 15.0             # a wall is fitted again without the last this-many degrees at a cliff
    cut_short_margin_deg: float = 10.0      # a face whose normal is within this of a cliff is cut short
    narrow_face_deg: float = 45.0           # ... as is one between two cliffs closer than this
    cut_short_azimuth_sd_deg: float = 1.5   # a face cut short: floor on its bearing's standard deviation
    narrow_face_range_sd_cm: float = 0.5    # a narrow face: floor on its range's
    corner_tolerance_deg: float = 10.0      # two walls' normals 90 deg apart within this make a corner ...
    #                                         whose bearing is within this of their valley
    narrow_top_fraction: float = 0.5        # a pole's hump on a background is fitted where it reads this much of its peak
    narrow_rms_factor: float = 2.5          # ... to this many times the ordinary residual allowance
    narrow_faces: str = "fitted"            # a face that fits no plane reference: fitted through its window
    #                                         (irmap.face; see docs/mapping.md), or "cut-short": undecided

    CHOICES = {"narrow_faces": ("cut-short", "fitted")}

    def __post_init__(self):
        for name, options in self.CHOICES.items():
            if getattr(self, name) not in options:
                raise ValueError(f"detector.{name} must be one of {', '.join(options)}, not {getattr(self, name)!r}")
        for f in dataclasses.fields(self):
            if f.name in self.CHOICES:
                continue
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"detector.{f.name} must be a positive number, not {v!r}")
        for name in ("cliff_fraction", "narrow_top_fraction", "rms_fraction"):
            if getattr(self, name) >= 1.0:
                raise ValueError(f"detector.{name} must be below 1, not {getattr(self, name)!r}")


class Detector:
    """Scan in, detections out.

    Parameters
    ----------
    libraries : variant -> reference library (all on one grid, centred on 0, of the scans'
        step, with one number of sensors); everything the detector knows of the sensor is
        read off them: the noise, the pair's separation, the nearest and farthest ranges,
        the dimmest useful reading
    settings : :class:`DetectorSettings`
    spread : type -> :class:`Spread` (or one factor for both of range and azimuth) on the
        detections' standard deviations (each fit's own, for planes that fit; the references'
        leave-one-out spread, for the others; either with the floors of a face cut short): a
        room's returns (surfaces that mix materials, walls cut short, far ones) miss more, or
        less, than either says

    The levels derived (volts): ``noise_v`` (the references' noise, the largest of the
    libraries'), ``floor_v`` (nothing below it), ``prominence_v`` (the smallest hump),
    ``min_peak_v`` (``faint_fraction`` of the dimmest farthest reference's peak: a fainter
    return is too faint to localise, undecided), ``rms_v`` with ``rms_fraction`` (a fit whose residual RMS exceeds
    ``rms_v + rms_fraction * peak`` is undecided: it explains the return no better than a
    neighbour or a mixed surface would; below it, the covariance grows as the residual nears
    it, :func:`near_limit`); ``max_parallax_rad``, the largest lag between a pair's sensors
    (at the nearest reference's range).
    """

    def __init__(self, libraries: dict[Variant, ReferenceLibrary], settings: DetectorSettings | None = None,
                 spread: dict | None = None):
        if not libraries:
            raise ValueError("a detector needs at least one reference library")
        self.libraries = libraries
        self.settings = st = settings or DetectorSettings()
        first = next(iter(libraries.values()))
        if len({lib.n_sensors for lib in libraries.values()}) != 1:
            raise ValueError("the reference libraries hold different numbers of sensors")
        self.method = TemplateFit()
        self.calibrations: dict[Variant, Calibration] = {v: calibrate(self.method, lib) for v, lib in libraries.items()}
        self.window_rad = first.angles_rad
        self.noise_v = float(max(lib.noise_v for lib in libraries.values()))   # the sensor's
        self.floor_v = st.floor_sigmas * self.noise_v
        self.prominence_v = st.prominence_floors * self.floor_v
        nearest = min(float(lib[t].range_m.min()) for lib in libraries.values() for t in TARGET_TYPES)
        separation = float(first.refs.separation_m)
        self.max_parallax_rad = 2 * math.asin(min(1.0, 0.5 * separation / nearest)) if first.n_sensors == 2 else 0.0
        # the farthest reference of each (variant, type): its peak is the dimmest reading that
        # type is known to give (the references end where the sensor stops detecting it)
        self.reach_peak_v = {(v, t): float(lib[t].scans[-1].max()) for v, lib in libraries.items()
                             for t in TARGET_TYPES}
        self.min_peak_v = st.faint_fraction * min(self.reach_peak_v.values())
        self.rms_v = st.rms_sigmas * self.noise_v
        self.rms_fraction = st.rms_fraction
        self.spread = {t: Spread() for t in TARGET_TYPES} | {
            t: v if isinstance(v, Spread) else Spread(float(v), float(v)) for t, v in (spread or {}).items()}
        self.cliff_fraction = st.cliff_fraction
        self.cliff_bearing_var_rad2 = math.radians(st.cliff_bearing_sd_deg) ** 2
        # an end makes an edge only where it reads at least a fraction of the wall's farthest
        # reference (a wall fading out of reach at a slant falls off as steeply, but from little
        # light, and its edge would be a phantom); a faint end still cuts its face short (a dark
        # face's ends are faint too). On the built-in sensor: 0.25 V for white paint (the
        # rooms' such ends read 0.11-0.24 V there, their true cliffs 0.30 V and more)
        self.cliff_min_v = {v: st.cliff_min_fraction * self.reach_peak_v[(v, "plane")] for v in libraries}
        # a face cut short: between two cliffs less than narrow_face_rad apart (narrower than
        # the beam: the room's 40 cm pillar face from 70 cm, not from 38), or with the normal
        # within cut_short_margin_rad of a cliff or beyond it. No reference has it: its fit's
        # bearing is pulled towards the visible part, and a narrow face's range is long (the
        # beam's light off the face is missing). Noise-free, from 70 cm: up to 2.4 deg and 0.8 cm,
        # which these floors cover within a sigma with the rooms' spread of a plane (2 on the
        # range; on the azimuth 1, grown to 2.8 at 70 cm)
        self.cut_short_margin_rad = math.radians(st.cut_short_margin_deg)
        self.narrow_face_rad = math.radians(st.narrow_face_deg)
        self.cut_short_azimuth_var_rad2 = math.radians(st.cut_short_azimuth_sd_deg) ** 2
        self.narrow_face_range_var_m2 = (st.narrow_face_range_sd_cm / 100.0) ** 2
        self.corner_tolerance_rad = math.radians(st.corner_tolerance_deg)
        self._variants = {v.name: v for v in libraries}
        self.narrow_top_fraction = st.narrow_top_fraction   # (the references' widest top below is taken with it, once)
        self.narrow_rms_factor = st.narrow_rms_factor
        rows = {v: lib["cylinder"].scans.reshape(-1, self.window_rad.size) for v, lib in libraries.items()
                if "cylinder" in v.types}                   # every cylinder reference's sensors (n s, w)
        self._widest_top = {v: int(_top(r, r > 0, self.narrow_top_fraction).sum(axis=1).max()) for v, r in rows.items()}
        self._cylinder_peaks = {v: libraries[v]["cylinder"].scans.max(axis=(1, 2)) for v in rows}   # (k,)
        if st.narrow_faces == "fitted":
            self._face_levels(libraries)

    def _face_levels(self, libraries) -> None:
        """What :meth:`_face` reads off the references."""
        # the widest beam the point references allow (a face's ends are fitted with it): the
        # beam is the sensor's, whatever the surface
        self._beam_bound_rad = beam_width_bound_rad(self.window_rad, [
            (lib[t].scans, lib.saturation_v - lib.saturation_tol_v) for v, lib in libraries.items()
            if not v.edge_orientation_rad for t in ("edge", "cylinder") if t in v.types])
        # how wide a point's hump can be at each brightness, over every variant's point references
        self._point_widths = point_widths(self.window_rad, np.concatenate(
            [lib[t].scans.reshape(-1, lib[t].scans.shape[-1]) for v, lib in libraries.items()
             if not v.edge_orientation_rad for t in ("edge", "cylinder") if t in v.types]))

    def levels(self) -> dict:
        """The levels derived from the references, in volts (for the session log and docs)."""
        return {"noise_v": self.noise_v, "floor_v": self.floor_v, "prominence_v": self.prominence_v,
                "min_peak_v": self.min_peak_v, "rms_v": self.rms_v, "max_parallax_deg": math.degrees(self.max_parallax_rad),
                "cliff_min_v": {v.name: x for v, x in self.cliff_min_v.items()}}

    def detect(self, angles_rad: np.ndarray, scan_v: np.ndarray, circular: bool) -> list[RoomDetection]:
        """Detections of one scan ``(s, p)`` on the evenly spaced table angles ``(p,)``."""
        scan_v = np.asarray(scan_v, dtype=float)
        if not np.all(np.isfinite(scan_v)):
            raise ValueError("the scan holds NaN or infinite readings")
        step = float(angles_rad[1] - angles_rad[0])
        rets = returns(scan_v, step, self.floor_v, self.prominence_v, self.max_parallax_rad, circular)
        singles, ends, faces = [], [], set()
        for k, r in enumerate(rets):
            d = self._fit(angles_rad, scan_v, r, circular)
            if isinstance(d, tuple):                    # a face fitted through its window, with its edges
                d, edges = d
                ends += edges
                faces.add(k)
            singles.append(d)
        for k, (r, d) in enumerate(zip(rets, singles)):
            if d is not None and d.type == "plane" and k not in faces:
                found = self._cliff_edges(angles_rad, scan_v, r, d, circular)
                ends += [edge for _, _, edge in found if edge is not None]
                if found:
                    singles[k] = self._cut_short(d, found)
        out = [d for d in singles if d is not None]
        out += self._corners(angles_rad, scan_v, rets, singles, circular)
        out += ends
        return [dataclasses.replace(d, covariance=self.spread[d.type].apply(d.covariance, d.range_m))
                if d.type in self.spread else d for d in out]

    # -- edges: where a wall stops short -------------------------------------------------------
    def _cut_short(self, wall: RoomDetection, cliffs: list) -> RoomDetection:
        """``wall`` with the covariance of a face cut short, when its ``cliffs`` (as
        :meth:`_cliff_edges` gives them) make it one (see ``cut_short_margin_rad``)."""
        bearing = {inward: b for inward, b, _ in cliffs}
        narrow = len(bearing) == 2 and difference(bearing[-1], bearing[1]) < self.narrow_face_rad
        off = any(inward * difference(wall.azimuth_rad, b) < self.cut_short_margin_rad for inward, b in bearing.items())
        if not (narrow or off):
            return wall
        cov = wall.covariance.copy()
        cov[1, 1] = max(cov[1, 1], self.cut_short_azimuth_var_rad2)
        if narrow:
            cov[0, 0] = max(cov[0, 0], self.narrow_face_range_var_m2)
        return dataclasses.replace(wall, covariance=cov)

    def _cliff_edges(self, angles_rad, scan_v, ret: Return, wall: RoomDetection, circular) -> list:
        """A wall whose return falls off a cliff into nothing ends there in a convex edge (a
        pillar's face, a wall's outside corner). Each sensor's beam crosses the end where its
        reading drops to half the level just inside; the pair's mean of those angles is the
        edge's bearing from the table's axis (their parallax cancels), and the wall's line at
        that bearing its range. Returns (inward, bearing_rad, edge detection) for each end
        found: inward is +1 at the end of lower table angles (the face lies above the
        bearing), -1 at the other; the detection is None where the end reads below
        ``cliff_min_v`` (the face is still cut short there, but its edge may be a phantom)."""
        p = scan_v.shape[1]
        step = float(angles_rad[1] - angles_rad[0])
        n_in = max(2, int(round(math.radians(self.settings.cliff_inside_deg) / step)))
        out = []
        for side in ("lo", "hi"):
            inward = 1 if side == "lo" else -1
            bearings, faint = [], False
            for k, h in enumerate(ret.humps):
                end, valley = (h.lo, h.lo_valley) if side == "lo" else (h.hi, h.hi_valley)
                if valley:
                    break
                idx = [end + inward * j for j in range(n_in, -3, -1)]
                if not circular and (min(idx) < 0 or max(idx) >= p):
                    break
                idx = [i % p for i in idx]
                v = scan_v[k]
                level = float(v[idx[0]])
                if level < self.cliff_fraction * h.height_v:
                    break                       # a gentle fall-off: the wall goes on beyond reach
                faint |= level < self.cliff_min_v[self._variants[wall.variant]]
                for a, b in zip(idx[:-1], idx[1:]):
                    if v[a] >= 0.5 * level > v[b]:
                        frac = (v[a] - 0.5 * level) / (v[a] - v[b])
                        bearings.append(float(angles_rad[a]) - inward * frac * step)
                        break
                else:
                    break
            if len(bearings) != len(ret.humps):
                continue
            beta = math.atan2(np.mean(np.sin(bearings)), np.mean(np.cos(bearings)))
            c = math.cos(difference(beta, wall.azimuth_rad))
            if c < 0.3:
                continue
            r = wall.range_m / c
            t = math.tan(difference(beta, wall.azimuth_rad))
            wall_var = self.calibrations[self._variants[wall.variant]].range_var_m2[_PLANE]   # the references'
            var_r = wall_var / c ** 2 + (r * t) ** 2 * self.cliff_bearing_var_rad2
            edge = None if faint else RoomDetection("edge", r, wrap(beta), np.array([0.05, 0.0, 0.9, 0.05]),
                                                    np.diag([var_r, self.cliff_bearing_var_rad2]), wall.variant, 0.0)
            out.append((inward, beta, edge))
        return out

    # -- one return ---------------------------------------------------------------------
    def _window(self, angles_rad, scan_v, ret: Return, circular):
        p = scan_v.shape[1]
        half = (self.window_rad.size - 1) // 2
        idx = ret.centre + np.arange(-half, half + 1)
        inside = (idx >= 0) & (idx < p)
        if circular:
            idx, inside = idx % p, np.ones_like(inside)
        idx = np.clip(idx, 0, p - 1)
        mask = ret.mask[:, idx] & inside[None, :]
        return np.where(mask, scan_v[:, idx], 0.0), mask, float(angles_rad[ret.centre])

    def _fit(self, angles_rad, scan_v, ret: Return, circular):
        """One return's detection (None: nothing fits it), or for a face fitted through its
        window (:meth:`_face`) the face and its edges."""
        sub, mask, centre = self._window(angles_rad, scan_v, ret, circular)
        peak = float(sub.max())
        if peak < self.min_peak_v:
            # too faint to localise, whatever fits it (a quarter of a room's returns): no fit
            return RoomDetection(UNDECIDED, math.nan, wrap(centre), np.full(4, 0.25), np.diag([np.inf, np.inf]),
                                 None, 0.0, 0.0, peak)
        summary = summarize(self.window_rad, sub, self.noise_v)       # one for every fit of the window
        found = self._best(sub, mask, _SINGLE_TYPES, turned=False, summary=summary)
        limit = self.rms_v + self.rms_fraction * peak
        if found is None or found.rms_v > limit:
            # no unturned reference explains it: an edge seen off its bisector?
            turned = self._best(sub, mask, ("edge",), turned=True, summary=summary)
            if turned is not None and (found is None or turned.rms_v < found.rms_v):
                found = turned if found is None else turned._replace(per_type=np.minimum(turned.per_type, found.per_type))
        from_core = False
        if found is not None and (found.rms_v > limit or found.type_index == _PLANE):
            # a wall's references hold where the beam is all on it: away from its ends, where
            # it falls off a cliff (a pillar's face) or a neighbour's light mixes in (a valley)
            away = self._without_cliffs(sub, mask)
            if found.rms_v > limit:
                # nothing fits the return: a wall cut short, fitted on its core alone or away
                # from its ends
                core = mask & (sub >= 0.8 * sub.max(axis=1, keepdims=True))
                for part in (core, away):
                    plane = None if part is None else self._plane_on(sub, mask, part, summary, limit)
                    if plane is not None and plane.rms_v < found.rms_v:
                        found, from_core = plane, part is core
            elif away is not None:
                # a wall that fits: its fit away from the ends counts (the room's walls 0 and
                # 1: 0.02-0.03 deg of bearing spread, against 0.05-0.07 with them)
                plane = self._best(sub, away, ("plane",), turned=False, summary=summary, only=found.variant)
                if plane is not None:
                    found = plane._replace(per_type=found.per_type)      # the types as the whole return has them
        if (found is None or found.rms_v > limit) and self.settings.narrow_faces == "fitted" \
                and all(not (h.lo_valley or h.hi_valley) for h in ret.humps):
            # a face narrower than the references' hump, between two cliffs into nothing
            # an end of the return at the scan's own end (a partial turn) is not one where its light ends
            clipped = (not circular and bool(ret.mask[:, 0].any()), not circular and bool(ret.mask[:, -1].any()))
            face = self._face(sub, mask, centre, limit, clipped)
            if face is not None:
                return face                             # (the face, its edges)
        if (found is None or found.rms_v > limit) and sub.shape[0] > 1:
            # a thin pole standing in front of a wall: its narrow hump on the wall's broad one
            # (only with a pair: one sensor has no parallax to tell the pole's range, and the
            # background takes its height, so one sensor's fits were 1-4 cm long)
            narrow = self._narrow_on_background(sub, mask, centre, limit)
            if narrow is not None:
                return narrow
        if found is None:
            return None
        rms, k, range_m, az, variant, per_type = found[:6]
        azimuth = wrap(centre + az)
        farthest = float(self.libraries[variant][TARGET_TYPES[k]].range_m.max())
        if rms > limit or range_m > farthest:
            return RoomDetection(UNDECIDED, math.nan, azimuth, np.full(4, 0.25), np.diag([np.inf, np.inf]),
                                 variant.name, 0.0)
        cal = self.calibrations[variant]
        scores = -per_type / max(float(per_type[k]), 1e-12)
        post = np.exp(_log_softmax(cal.beta * scores))
        kind = TARGET_TYPES[k]
        loo = np.diag([cal.range_var_m2[k], cal.azimuth_var_rad2[k]])
        own = None
        if kind == "plane" and not from_core:
            own = self.method.covariance(self.libraries[variant], kind, found.detail, found.prepared)
        if own is not None:
            # the fit's own covariance, plus the references' error between grid ranges
            # (range and azimuth alike): leaving one out doubles the range gap, and linear
            # interpolation's error grows with the square of the gap, so a sixteenth of the
            # leave-one-out variance
            cov = own + loo / _GAP_SHRINK
        else:
            # the leave-one-out covariance: an edge fitted off its bisector is off by 1-4 cm
            # and 1 deg with a residual that does not show it (docs/mapping.md); a wall
            # whose mask is too small to tell range from azimuth; and a wall's core, fitted
            # where its whole return fits nothing (surfaces mixed: the corridor's wall beside
            # its door, 0.65 deg off where its own fit said 0.08)
            cov = loo
        cov = cov * near_limit(rms, limit)
        return RoomDetection(kind, range_m, azimuth, post, cov, variant.name,
                             variant.cylinder_radius_m if kind == "cylinder" else 0.0, rms, peak)

    def _plane_on(self, sub, mask, part, summary, limit_v) -> _Best | None:
        """The plane fitted on ``part`` of a return's ``mask``, its core or its middle: the
        surface that fits it best, or None where another surface fits it within ``limit_v``
        as well at a range more than three of the references' leave-one-out sigmas away. So
        little of a return cannot tell surfaces apart: on the noisy-glossy rig the top fifth
        of the corridor's wooden door, near its end, fitted aluminium at 76 cm (0.029 V) as
        well as wood at 45 (0.031 V), and neither the fit of the whole mixed return nor any
        other choice picks the right one every time (on the coarse-matte rig, paint fits the
        flanks of the same door better than wood)."""
        fits = [f for _, f in self._fits(sub, part, ("plane",), turned=False, summary=summary)]
        if not fits:
            return None
        best = min(fits, key=lambda f: f.rms_v)
        if best.rms_v <= limit_v:
            sd = 3.0 * math.sqrt(self.calibrations[best.variant].range_var_m2[_PLANE])
            if any(f.rms_v <= limit_v and abs(f.range_m - best.range_m) > sd for f in fits):
                return None
        return best

    def _face(self, sub, mask, centre_rad, limit_v, clipped=(False, False)) -> tuple[RoomDetection, list[RoomDetection]] | None:
        """A wall seen only between two ends (a pillar's face) and the edges at its ends
        (:meth:`_face_edges`), or None: each unturned variant's
        plane references through the face's window (:func:`irmap.face.fit_face`). The best
        fit must be inside the residual limit and see the face's normal (its bearing between
        the ends, as the sensors' mean has them, by more than the beam's width: a face seen
        from past its end, or with its normal at an end, gives its slope alone, and bearings
        4-8 deg off; an edge seen along its bisector fits such a face 15-20 cm long), be wider than a point's hump as bright
        (:func:`irmap.face.wider_than_a_point`: a far edge's hump fits a window as well), and
        no other variant may fit inside the limit at a
        range more than three standard deviations away (range and reflectivity trade off
        over so narrow a view: a painted face at 60 cm fits wood at 51). Its covariance is
        the fit's, with the references' error between grid ranges, grown as the residual
        nears the limit (:func:`near_limit`), and never below the floors of a face cut
        short and narrow (:meth:`_cut_short`)."""
        fits = []
        for variant, lib in self.libraries.items():
            if variant.edge_orientation_rad or "plane" not in variant.types:
                continue
            refs = lib["plane"]
            fit = fit_face(self.window_rad, sub, mask, refs.scans, refs.range_m, lib.saturation_v,
                           self._beam_bound_rad)
            if fit is not None and fit.rms_v < limit_v:
                fits.append((fit, variant))
        if not fits:
            return None
        fits.sort(key=lambda f: f[0].rms_v)
        (fit, variant), others = fits[0], fits[1:]
        lo, hi = fit.ends_rad.mean(axis=0)
        if not lo + fit.beam_rad < fit.azimuth_rad < hi - fit.beam_rad:
            return None                     # the normal within a beam of an end: the face's slope alone
        if fit.beam_rad >= 0.99 * self._beam_bound_rad:
            return None                     # cliffs softer than any beam the references allow
        if not wider_than_a_point(fit.ends_rad, np.where(mask, sub, -np.inf).max(axis=1), self._point_widths):
            return None
        cal = self.calibrations[variant]
        cov = fit.covariance + np.diag([cal.range_var_m2[_PLANE], cal.azimuth_var_rad2[_PLANE]]) / _GAP_SHRINK
        cov = cov * near_limit(fit.rms_v, limit_v)
        # a face fitted through its window is one cut short, and narrow: the floors of both
        cov[0, 0] = max(cov[0, 0], self.narrow_face_range_var_m2)
        cov[1, 1] = max(cov[1, 1], self.cut_short_azimuth_var_rad2)
        for other, _ in others:
            if abs(other.range_m - fit.range_m) > 3.0 * math.sqrt(cov[0, 0] + other.covariance[0, 0]
                                                                  + self.narrow_face_range_var_m2):
                return None
        face = RoomDetection("plane", fit.range_m, wrap(centre_rad + fit.azimuth_rad), np.array([0.9, 0.0, 0.05, 0.05]),
                             cov, variant.name, 0.0, fit.rms_v, float(sub.max()))
        return face, self._face_edges(fit, variant, centre_rad, mask, clipped)

    def _face_edges(self, fit: FaceFit, variant: Variant, centre_rad: float, mask: np.ndarray,
                    clipped=(False, False)) -> list[RoomDetection]:
        """The convex edges at a fitted face's two ends: each at the pair's mean of the angles
        at which the sensors' beams cross it (their parallax cancels, as at a cliff), on the
        face's line. Its bearing's variance is the fit's plus a cliff's (``cliff_bearing_sd_deg``);
        its range's, the fit's range variance through the line. An end is an edge only where past it the light is a
        wall's behind (the fit's, nearer than the references' farthest range) or nothing
        (every sensor's return, ``mask (s, w)``, ends within three beam widths of it, and not
        at the scan's own end: ``clipped``, (low side, high side)): where
        the readings go on, dimmer, along the same line, the face is a surface meeting
        another of another material (paint meeting a steel panel), not an edge. Nor is an
        end where the face's own light is under the cliff floor (``cliff_min_v``: a face
        fading out of reach at a slant: the brightest sensor's light, where a cliff asks it of
        each), nor one seen at more than 72 deg off its normal."""
        s = fit.ends_rad.shape[0]
        lib = self.libraries[variant]["plane"]
        step_m = float(np.min(np.diff(lib.range_m)))
        behind = fit.background_m is not None and fit.background_m < float(lib.range_m[-1]) - 0.5 * step_m
        # where each sensor's return ends, (s, 2): low side, high side
        last = np.array([self.window_rad[np.nonzero(mask[k])[0][[0, -1]]] for k in range(s)])
        # the face's own light, sensor by sensor: the references at the face's range (s, w)
        i, f, _ = range_blend(lib.range_m, fit.range_m)
        ref = lib.scans[i] * (1.0 - f) + lib.scans[i + 1] * f
        out = []
        for side in (0, 1):
            nothing_past = not clipped[side] and bool(np.all(np.abs(last[:, side] - fit.ends_rad[:, side])
                                                             <= 3.0 * fit.beam_rad))
            if not (behind or nothing_past):
                continue
            cols = [2 + 2 * k + side for k in range(s)]
            bearing = float(fit.ends_rad[:, side].mean())
            w = np.full(s, 1.0 / s)
            var_b = float(w @ fit.parameter_covariance[np.ix_(cols, cols)] @ w) + self.cliff_bearing_var_rad2
            off = difference(bearing, fit.azimuth_rad)
            c = math.cos(off)
            if c < 0.3:
                continue
            light = max(float(np.interp(fit.ends_rad[k, side] - fit.azimuth_rad, self.window_rad, ref[k]))
                        for k in range(s))
            if light < self.cliff_min_v[variant]:
                continue
            r = fit.range_m / c
            t = math.tan(off)
            var_r = fit.covariance[0, 0] / c ** 2 + (r * t) ** 2 * var_b
            out.append(RoomDetection("edge", r, wrap(centre_rad + bearing), np.array([0.05, 0.0, 0.9, 0.05]),
                                     np.diag([var_r, var_b]), variant.name, 0.0))
        return out

    def _narrow_on_background(self, sub, mask, centre_rad, limit_v) -> RoomDetection | None:
        """A cylinder's narrow hump standing on a broader one (a pipe in front of a wall), or None.

        Fitted where it stands out: on each sensor's top (the run of positions about its
        maximum reading at least ``narrow_top_fraction`` of it, :func:`_top`), each variant's
        cylinder references plus a constant per sensor, the background under the top
        (:func:`_fit_on_baseline`), or a line per sensor where no constant fits (the flank of
        a wall's hump off to one side). The pipe shadows the wall behind it, so the
        background is not the wall's own reading there and a constant misses its shape: the
        residual is held to ``narrow_rms_factor`` times the ordinary limit, and the
        covariance, the references' leave-one-out one with the square of the range's change
        when the top is narrowed halfway to the peak, grows as the residual nears that
        (:func:`near_limit`). A fit in the last half range step of the references is pinned at
        their end (a pole beyond reach, or a background that flattens the hump): none, on
        either top. A top half as wide again as the widest of a variant's references is not
        one of its poles."""
        top = _top(sub, mask, self.narrow_top_fraction)
        width = int(top.sum(axis=1).max())
        highest = float(sub[top].max()) if top.any() else 0.0
        limit = self.narrow_rms_factor * limit_v
        best = self._pole_on(sub, top, width, highest, limit_v, sloped=False)
        if best is None or best[0][0] >= limit:
            # the background's flank under the hump: a wall's hump off to one side (the
            # coarse-matte rig's pipe 20 cm before the corridor's wall, at 1 deg steps)
            sloped = self._pole_on(sub, top, width, highest, limit_v, sloped=True)
            if sloped is not None and (best is None or sloped[0][0] < best[0][0]):
                best = sloped
        if best is None:
            return None
        (rms, range_m, az, _), variant, refs, j, sloped = best
        step_m = float(np.min(np.diff(refs.range_m)))
        if rms >= limit or range_m > float(refs.range_m.max()) - 0.5 * step_m:
            return None
        # the background is no constant: the wider the top, the more its curve reads as the
        # pole's (the noisy-glossy rig's pipe 27.5 cm before a wall, 1.8 cm long on the top
        # half, 0.9 on the top three quarters). The fit on the narrower top between this one
        # and the peak says how much, and its difference is a variance of the model's
        narrower = _top(sub, mask, 0.5 * (1.0 + self.narrow_top_fraction))
        lib = self.libraries[variant]
        again = _fit_on_baseline(self.window_rad, sub, narrower, refs.scans[j:], refs.range_m[j:], lib.saturation_v,
                                 lib.saturation_tol_v, sloped=sloped)
        if again is not None and again[1] > float(refs.range_m.max()) - 0.5 * step_m:
            return None                                 # on its own top, the pole is pinned at the references' end
        model_var = 0.0 if again is None else (again[1] - range_m) ** 2
        cal = self.calibrations[variant]
        cov = np.diag([cal.range_var_m2[_CYLINDER] + model_var, cal.azimuth_var_rad2[_CYLINDER]]) * near_limit(rms, limit)
        post = np.array([0.05, 0.0, 0.05, 0.9])             # cylinder alone was tried
        return RoomDetection("cylinder", range_m, wrap(centre_rad + az), post, cov, variant.name,
                             variant.cylinder_radius_m, rms, float(sub.max()))

    def _pole_on(self, sub, top, width, highest, limit_v, sloped: bool):
        """The best of the variants' cylinder fits on a baseline (sloped or not) to ``top``, as
        ((rms, range, azimuth, baseline), variant, references, first pair, sloped), or None."""
        best = None
        for variant, lib in self.libraries.items():
            if "cylinder" not in variant.types:
                continue
            refs = lib["cylinder"]
            if width > 1.5 * self._widest_top[variant]:
                continue                                    # a broader hump than this variant's poles make
            # the pole alone reads no more than the return: only the pairs from the first
            # whose farther reference's peak is below the return's (a background adds to it)
            below = np.nonzero(self._cylinder_peaks[variant][1:] <= highest + lib.saturation_tol_v)[0]
            if below.size == 0:
                continue
            j = int(below[0])
            # above the allowance by a quarter at whole shifts (the finer ones gain less), or
            # twice the best so far: no pole, and the finer shifts are not worth trying
            give_up = min(1.25 * self.narrow_rms_factor * limit_v, 2.0 * best[0][0] if best else math.inf)
            fit = _fit_on_baseline(self.window_rad, sub, top, refs.scans[j:], refs.range_m[j:], lib.saturation_v,
                                   lib.saturation_tol_v, give_up_v=give_up, sloped=sloped)
            if fit is not None and (best is None or fit[0] < best[0][0]):
                best = (fit, variant, refs, j, sloped)
        return best

    def _without_cliffs(self, sub, mask):
        """``mask (s, w)`` less, at each end where the reading falls off a cliff into nothing,
        the last ``cliff_cut_deg`` (where the beam and its tails still reach past the end); None
        without cliffs, or where too little would be left. An end at a valley shared with a
        neighbour counts as a cliff: the neighbour's light is mixed in there."""
        step = float(self.window_rad[1] - self.window_rad[0])
        n_in = max(2, int(round(math.radians(self.settings.cliff_inside_deg) / step)))
        cut = max(3, int(round(math.radians(self.settings.cliff_cut_deg) / step)))
        out = mask.copy()
        found = False
        for k in range(mask.shape[0]):
            on = np.nonzero(mask[k])[0]
            if on.size < 3 * cut:
                return None
            lo, hi = int(on[0]), int(on[-1])
            peak = float(sub[k].max())
            for end, inward in ((lo, 1), (hi, -1)):
                inside = end + inward * n_in
                if not lo <= inside <= hi:
                    continue                    # the return is narrower than the look inside
                if sub[k, inside] >= self.cliff_fraction * peak:
                    found = True
                    if inward > 0:
                        out[k, lo:lo + cut] = False
                    else:
                        out[k, hi - cut + 1:hi + 1] = False
        return out if found else None

    def _best(self, sub, mask, types, turned: bool, summary, only: Variant | None = None) -> _Best | None:
        """The best fit of ``types`` over the unturned variants (or the turned ones; or the
        variant ``only``), or None; its ``per_type`` the least cost of each type over them.
        ``summary``: the window's (:func:`~irmap.classify.base.summarize`)."""
        fits = self._fits(sub, mask, types, turned, summary, only)
        if not fits:
            return None
        per_type = np.min([f.per_type for _, f in fits], axis=0)
        return min(fits, key=lambda cf: cf[0])[1]._replace(per_type=per_type)

    def _fits(self, sub, mask, types, turned: bool, summary, only: Variant | None = None) -> list[tuple[float, _Best]]:
        """Each variant's best fit of ``types`` (as :meth:`_best` takes them) with its cost,
        ``per_type`` that variant's own costs; the variants that fit nothing left out. The
        window is prepared once for all of them."""
        out, prepared = [], None
        for variant, lib in self.libraries.items():
            if bool(variant.edge_orientation_rad) != turned or (only is not None and variant != only):
                continue
            wanted = tuple(t for t in types if t in variant.types)
            if not wanted:
                continue
            if prepared is None:
                prepared = self.method.prepare(self.window_rad, sub, self.noise_v, summary, mask)
            details = {}
            costs, ranges, azimuths, _ = self.method.fit(lib, self.window_rad, sub, mask=mask, types=wanted,
                                                         prepared=prepared, details=details)
            k = int(np.argmin(costs))
            if np.isfinite(costs[k]):
                rms = math.sqrt(float(costs[k]) / mask.size)       # fit costs are scaled to the whole window
                out.append((float(costs[k]), _Best(rms, k, float(ranges[k]), float(azimuths[k]), variant,
                                                   np.asarray(costs, dtype=float), details[k], prepared)))
        return out

    # -- corners: two touching walls ----------------------------------------------------------
    def _corners(self, angles_rad, scan_v, rets, singles, circular) -> list[RoomDetection]:
        out = []
        n = len(rets)
        for i in range(n):
            j = (i + 1) % n
            if j == i or (not circular and j == 0):
                continue
            a, b = singles[i], singles[j]
            if a is None or b is None or a.type != "plane" or b.type != "plane":
                continue
            ra, rb = rets[i], rets[j]
            if not all(h is not None and h.hi_valley for h in ra.humps) or \
               not all(h is not None and h.lo_valley for h in rb.humps):
                continue
            corner = _intersection(a, b, self.corner_tolerance_rad)
            if corner is None:
                continue
            hi = [float(angles_rad[h.hi]) for h in ra.humps]
            valley = math.atan2(np.mean(np.sin(hi)), np.mean(np.cos(hi)))     # circular: +-180 deg
            if abs(difference(corner[1], valley)) > self.corner_tolerance_rad:
                continue
            r, az, cov = corner
            post = a.posterior[0] * b.posterior[0]
            out.append(RoomDetection("corner", r, az, np.array([1.0 - post, post, 0.0, 0.0]), cov, None, 0.0))
        return out


def _top(scan_v: np.ndarray, mask: np.ndarray, fraction: float) -> np.ndarray:
    """The top of each sensor's hump in ``scan_v (s, w)`` under ``mask (s, w)``: the run of
    masked positions about the sensor's maximum that read at least ``fraction`` of it, as a
    mask (s, w)."""
    out = np.zeros_like(mask, dtype=bool)
    for k in range(scan_v.shape[0]):
        if not mask[k].any():
            continue
        v = np.where(mask[k], scan_v[k], -np.inf)
        i = int(np.argmax(v))
        low = np.nonzero(~mask[k] | (v < fraction * v[i]))[0]
        lo = int(low[low < i].max()) + 1 if np.any(low < i) else 0
        hi = int(low[low > i].min()) if np.any(low > i) else v.size
        out[k, lo:hi] = True
    return out


def _fit_on_baseline(window_rad: np.ndarray, scan_v: np.ndarray, mask: np.ndarray, refs_v: np.ndarray,
                     range_m: np.ndarray, saturation_v: float, saturation_tol_v: float,
                     search_rad: float = math.radians(3.0), substeps: int = 4, give_up_v: float = math.inf,
                     sloped: bool = False):
    """The best fit of one type's references ``refs_v (n, s, w)`` at ``range_m (n,)``, blended
    between neighbours as :class:`~irmap.classify.best.TemplateFit` does, plus a baseline per
    sensor, to ``scan_v (s, w)`` on ``mask (s, w)`` (both on the window ``window_rad (w,)``,
    evenly spaced); the sum is clipped at ``saturation_v``. The baseline is a constant b >= 0,
    or with ``sloped`` a line b + c (column - the sensor's mean masked column), clipped at 0
    (a background's flank under the hump). Shifts are tried every grid step within
    ``search_rad`` of where the maxima line up, then every ``1 / substeps`` of a step about
    the best, unless the whole steps' best residual is above ``give_up_v`` already.

    Returns (rms_v over the mask, range_m, azimuth_rad in the window, baseline_v (s,): b), or
    None for a mask of fewer than three positions or a fit given up on. The blend and the
    baselines are solved by least squares on the unsaturated positions (the baseline's terms
    projected out of the blend's normal equation), the residual taken on all of them with
    the clipped model."""
    if mask.sum() < 3:
        return None
    n, s, w = refs_v.shape
    step = float(window_rad[1] - window_rad[0])
    padded = np.concatenate([np.zeros((n, s, 1)), refs_v, np.zeros((n, s, 1))], axis=-1)
    sensors = []                                   # each sensor on its own masked positions
    for k in range(s):
        cols = np.nonzero(mask[k])[0]
        if cols.size:
            obs = scan_v[k, cols]
            unsat = (obs < saturation_v - saturation_tol_v).astype(float)
            x = (cols - cols.mean()) if sloped else np.zeros(cols.size)
            g = np.array([[unsat.sum(), unsat @ x], [unsat @ x, unsat @ x ** 2]])
            if sloped and np.linalg.det(g) < 1e-9 * max(g[0, 0] * g[1, 1], 1.0):
                x = np.zeros(cols.size)                 # too few unsaturated positions for a slope
            sensors.append((k, cols, obs, unsat, x))

    def project(u, x, ad, ar):
        """The part of sum_c u ad ar in the sloped baseline's terms: ad^T U X (X^T U X)^-1
        X^T U ar, with X = [1, x] and U the unsaturated positions."""
        s0, s1, s2 = u.sum(), u @ x, u @ x ** 2
        det = s0 * s2 - s1 * s1
        a0, a1, b0, b1 = ad @ u, ad @ (u * x), ar @ u, ar @ (u * x)
        return (s2 * a0 * b0 - s1 * (a0 * b1 + a1 * b0) + s0 * a1 * b1) / det

    def baseline(u, x, q):
        """The sloped baseline's coefficients (b, c) from the residual q (..., c) on the
        unsaturated positions."""
        s0, s1, s2 = u.sum(), u @ x, u @ x ** 2
        det = s0 * s2 - s1 * s1
        q0, q1 = q @ u, q @ (u * x)
        return (s2 * q0 - s1 * q1) / det, (s0 * q1 - s1 * q0) / det

    def fits(shifts):
        """Per pair and shift (n - 1, g): the cost, the blend, and the baselines' b (n - 1, s, g).
        The blend's normal equation is one sum over the sensors of the products with each
        sensor's baseline projected out: t = sum_k S_k(d, r) / sum_k S_k(d, d)."""
        num, den = np.zeros((n - 1, shifts.size)), np.zeros((n - 1, shifts.size))
        parts = []
        for k, cols, obs, unsat, x in sensors:
            # the references read at column - shift, by linear interpolation (zero off the window)
            xs = cols[None, :] - shifts[:, None]                                   # (g, c)
            i = np.floor(xs).astype(int)
            f = xs - i
            ref = padded[:, k]                                                     # (n, w + 2)
            shifted = ref[:, np.clip(i + 1, 0, w + 1)] * (1.0 - f) + ref[:, np.clip(i + 2, 0, w + 1)] * f
            a, d = shifted[:-1], np.diff(shifted, axis=0)                          # (n - 1, g, c)
            r = obs - a
            du = d * unsat                                                         # least squares on the unsaturated
            if x.any():
                num += np.einsum("pgc,pgc->pg", du, r) - project(unsat, x, d, r)
                den += np.einsum("pgc,pgc->pg", du, d) - project(unsat, x, d, d)
            else:                                                                  # centred products
                count = max(float(unsat.sum()), 1.0)
                sd, sr = du.sum(axis=-1), r @ unsat
                num += np.einsum("pgc,pgc->pg", du, r) - sd * sr / count
                den += np.einsum("pgc,pgc->pg", du, d) - sd * sd / count
            parts.append((k, a, d, r, unsat, x, obs))
        t = np.clip(num / np.maximum(den, 1e-12), 0.0, 1.0)
        cost, b = np.zeros_like(t), np.zeros((n - 1, s, shifts.size))
        for k, a, d, r, unsat, x, obs in parts:
            if x.any():
                b0, b1 = baseline(unsat, x, r - t[..., None] * d)
                base = np.maximum(b0[..., None] + b1[..., None] * x, 0.0)
            else:
                count = max(float(unsat.sum()), 1.0)
                b0 = np.maximum(((r @ unsat) - t * (d * unsat).sum(axis=-1)) / count, 0.0)
                base = b0[..., None]
            b[:, k] = b0
            e = obs - np.minimum(a + t[..., None] * d + base, saturation_v)       # all of the mask, clipped
            cost += np.einsum("pgc,pgc->pg", e, e)
        return cost, t, b

    lag = np.mean([np.argmax(np.where(mask[k], scan_v[k], -np.inf)) - np.argmax(refs_v[n // 2, k])
                   for k, _, _, _, _ in sensors])
    reach = math.ceil(search_rad / step)
    coarse = lag + np.arange(-reach, reach + 1.0)                   # in grid steps
    cost, _, _ = fits(coarse)
    if math.sqrt(float(cost.min()) / mask.sum()) > give_up_v:
        return None
    shifts = coarse[np.argmin(cost.min(axis=0))] + np.arange(-substeps, substeps + 1) / substeps
    cost, t, b = fits(shifts)
    j, g = np.unravel_index(int(np.argmin(cost)), cost.shape)
    blend = float(t[j, g])
    return (math.sqrt(float(cost[j, g]) / mask.sum()), float(range_m[j] + blend * (range_m[j + 1] - range_m[j])),
            float(shifts[g] * step), b[j, :, g])


def near_limit(rms_v: float, limit_v: float) -> float:
    """The factor on a detection's covariance for its fit's residual ``rms_v`` against the
    residual limit: 1 / (1 - (rms / limit)^2). A fit at the limit is as good as undecided, so
    its covariance grows without bound there and acceptance has no cliff: 4/3 at half the
    limit, 6.5 at 0.92 of it (a fit that otherwise made the L-room's filter sure of a wrong
    heading), capped at 1000."""
    return 1.0 / max(1.0 - (rms_v / limit_v) ** 2, 1e-3)


def _intersection(a: Detection, b: Detection, tolerance_rad: float):
    """The point where the walls of plane detections a and b meet, as (range, azimuth,
    covariance (2, 2)), when their normals are 90° ± ``tolerance_rad`` apart; else None."""
    za = np.array([a.range_m, a.azimuth_rad])
    zb = np.array([b.range_m, b.azimuth_rad])
    if abs(abs(difference(za[1], zb[1])) - math.pi / 2) > tolerance_rad:
        return None

    def point(z):
        n1 = np.array([math.cos(z[1]), math.sin(z[1])])
        n2 = np.array([math.cos(z[3]), math.sin(z[3])])
        return np.linalg.solve(np.stack([n1, n2]), np.array([z[0], z[2]]))

    z = np.array([za[0], za[1], zb[0], zb[1]])
    q = point(z)
    jac = np.empty((2, 4))
    for k in range(4):
        dz = np.zeros(4)
        dz[k] = 1e-6
        jac[:, k] = (point(z + dz) - point(z - dz)) / 2e-6
    big = np.zeros((4, 4))
    big[:2, :2], big[2:, 2:] = a.covariance, b.covariance
    cov_xy = jac @ big @ jac.T
    r = float(np.hypot(*q))
    az = math.atan2(q[1], q[0])
    polar = np.array([[q[0] / r, q[1] / r], [-q[1] / r ** 2, q[0] / r ** 2]])
    return r, az, polar @ cov_xy @ polar.T


# -- many scans: in this process or in a pool of workers -------------------------------------------
def detect_stream(detector: Detector, angles_rad: np.ndarray, circular: bool, scans, workers: int = 1,
                  ahead: int = 8, counts: dict | None = None):
    """``(item, detections)`` for each ``(item, scan (s, p))`` of the iterable ``scans``, in
    order and as they come (a stream: nothing is read before it is needed).

    With ``workers > 1`` the scans are detected in that many worker processes (forked from a
    server that imported irmap once), each with a copy of the detector, in batches of a few
    scans (one round trip each), at most about ``ahead`` scans per worker beyond the one the
    caller is at. Workers take a second or two to start; until they are up, this process
    detects, so a short stream is over before they are needed. A scan's detections do not depend on the
    scans before it, so they are the same either way. ``counts``, when given, is filled with
    how many scans were detected ``"here"`` and by the ``"workers"``.
    """
    counts = {} if counts is None else counts
    counts.update(here=0, workers=0)
    if workers <= 1:
        for item, scan in scans:
            counts["here"] += 1
            yield item, detector.detect(angles_rad, scan, circular)
        return
    import collections
    import multiprocessing
    import pickle
    import tempfile
    import threading
    import time
    import warnings
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        # the detector goes by file: through the pipe it would hold this process up while each
        # worker imports numpy and scipy
        path = Path(tmp) / "detector.pickle"
        path.write_bytes(pickle.dumps(detector, protocol=pickle.HIGHEST_PROTOCOL))
        # forkserver: numpy, scipy and irmap are imported once, by the server, and each worker
        # is forked from it; spawn (a fresh interpreter a worker) where there is no forkserver
        if "forkserver" in multiprocessing.get_all_start_methods():
            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload(["irmap.detector"])
        else:
            ctx = multiprocessing.get_context("spawn")
        # the pool is made in a thread: its first worker waits for the server's imports (a
        # second or so), and this process detects meanwhile
        made: dict = {}
        abandoned = threading.Event()            # given up on: a pool made after this ends at once

        def make_pool():
            try:
                made["pool"] = ctx.Pool(workers, _start_worker, (str(path), angles_rad, circular))
            except Exception as exc:                     # reported below
                made["error"] = f"{type(exc).__name__}: {exc}"
                return
            if abandoned.is_set():
                made["pool"].terminate()

        maker = threading.Thread(target=make_pool, name="irmap-pool", daemon=True)
        maker.start()
        pool, ready, since = None, None, time.perf_counter()
        up, starting = False, True
        pending = collections.deque()            # (items, job) for batches of scans
        batch_items, batch = [], []

        def submit():
            pending.append((list(batch_items), pool.apply_async(_detect_in_worker, (list(batch),))))
            batch_items.clear()
            batch.clear()

        def results(items, job):
            for item, found in zip(items, job.get()):
                if isinstance(found, BaseException):
                    raise found                  # at the scan that raised, as detecting here would
                yield item, found

        try:
            for item, scan in scans:
                if starting:
                    why = None
                    if pool is None and not maker.is_alive():
                        pool, why = made.get("pool"), made.get("error")
                        ready = None if pool is None else pool.apply_async(_worker_ready)
                    if ready is not None and ready.ready():
                        why, ready = ready.get(), None
                        up = why is None
                    elif time.perf_counter() - since > _START_S:
                        why = f"not up in {_START_S:.0f} s"
                    if why is not None or up:
                        starting = False
                    if why is not None:
                        abandoned.set()
                        pool = made.get("pool")
                        if pool is not None:
                            pool.terminate()
                        warnings.warn(f"the worker processes did not start ({why}); detecting in this process",
                                      RuntimeWarning, stacklevel=2)
                if not up:
                    counts["here"] += 1
                    yield item, detector.detect(angles_rad, scan, circular)
                    continue
                counts["workers"] += 1
                batch_items.append(item)
                batch.append(np.asarray(scan, dtype=float))
                if len(batch) == _BATCH:
                    submit()
                if len(pending) * _BATCH > ahead * workers:
                    yield from results(*pending.popleft())
            if batch:
                submit()
            while pending:
                yield from results(*pending.popleft())
        finally:
            abandoned.set()                  # a pool still being made ends when it is
            maker.join(_START_S)
            pool = made.get("pool")
            if pool is not None:
                pool.terminate()             # every result wanted is in; idle or starting workers go
                pool.join()


_WORKER: tuple | str | None = None
_BATCH = 4                       # scans a worker detects per task: fewer round trips
_START_S = 30.0                  # workers not up by then (a script without a __main__ guard): none


def _start_worker(path: str, angles_rad: np.ndarray, circular: bool) -> None:
    """Load the detector. A failure is kept, not raised (the pool would start a worker whose
    initialiser raised again and again), and :func:`_worker_ready` reports it."""
    global _WORKER
    try:
        import pickle
        from pathlib import Path

        from threadpoolctl import threadpool_limits

        threadpool_limits(1, user_api="blas")           # the workers are the parallelism
        _WORKER = (pickle.loads(Path(path).read_bytes()), angles_rad, circular)
    except Exception as exc:                             # reported to the caller
        _WORKER = f"{type(exc).__name__}: {exc}"


def _worker_ready() -> str | None:
    """None once the detector is loaded, else why it is not."""
    return None if isinstance(_WORKER, tuple) else (_WORKER or "not started")


def _detect_in_worker(scans: list[np.ndarray]) -> list:
    """Each scan's detections, or the exception it raised (the scans before it still count)."""
    detector, angles_rad, circular = _WORKER
    out = []
    for scan in scans:
        try:
            out.append(detector.detect(angles_rad, scan, circular))
        except Exception as exc:                         # re-raised in order by the caller
            out.append(exc)
    return out
