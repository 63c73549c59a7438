"""The room detector on small simulated scenes: a wall, cylinders of two variants, a corner
seen from inside, a pillar's face with its two cliff edges, a face cut short, an edge seen
off its bisector, nothing in range, a pipe in front of a wall, and the covariance scaling
(the spread: sigma_scale in the configs).

Every scene is scanned a full turn on configs/room.yaml's table angles (1200 positions,
circular) with the room's sensor pair; the pose given to the simulator is the table axis',
so ranges are from the axis and azimuths counter-clockwise from the pose's heading. The
detector's references are built once per test session into a temporary cache
(``IRMAP_CACHE``), shared with tests/test_session.py.
"""

import copy
import dataclasses
import math

import numpy as np
import pytest
from shapely.geometry import LineString, Point, Polygon

from irmap.detection import UNDECIDED
from irmap.detector import Detector, RoomDetection, Spread, Variant, near_limit
from irmap.session import build_detector, load_session
from irmap_robot.geometry import difference
from irmap_robot.config import default_config_path
from irmap_robot.simulator import Simulator
from irmap_robot.world import TARGET_TYPES, World, target_world

ROOM = default_config_path("room.yaml")


@pytest.fixture(scope="module")
def cfg(cache):
    return load_session(ROOM)


@pytest.fixture(scope="module")
def det(cfg):
    return build_detector(cfg)


def scan(cfg, world, pose, seed=None):
    """A full turn at the table pose ``pose``: noise-free (seed None) or a seeded scan."""
    sim = Simulator(cfg.sensor, world, cfg.n_sensors, rng=0 if seed is None else seed)
    angles = cfg.scan.angles_rad()
    if seed is None:
        return sim.expected_v(angles, pose)
    return sim.scan(angles, pose).intensity_v


def detect(cfg, det, world, pose, seed=None) -> list[RoomDetection]:
    assert cfg.scan.circular and cfg.scan.count == 1200
    return det.detect(cfg.scan.angles_rad(), scan(cfg, world, pose, seed), cfg.scan.circular)


def of_type(found, kind):
    return [d for d in found if d.type == kind]


def world_point(pose, d):
    """Where a point detection (range, azimuth from the table's axis) lies in the world."""
    a = pose[2] + d.azimuth_rad
    return np.array([pose[0] + d.range_m * math.cos(a), pose[1] + d.range_m * math.sin(a)])


def wall(material, normal_deg, distance_m, length_m=3.0):
    """A straight wall whose normal from the origin points at ``normal_deg``, ``distance_m`` away."""
    n = np.array([math.cos(math.radians(normal_deg)), math.sin(math.radians(normal_deg))])
    t = np.array([-n[1], n[0]])
    foot = distance_m * n
    return World.from_shapes([(LineString([foot - 0.5 * length_m * t, foot + 0.5 * length_m * t]), material)])


# -- 1. a wall ----------------------------------------------------------------------------------
@pytest.mark.parametrize("normal_deg,heading_deg,seed", [(0.0, 0.0, None), (30.0, 11.0, None), (30.0, 11.0, 3)])
def test_a_painted_wall_at_40_cm_is_one_plane_at_its_normal(cfg, det, normal_deg, heading_deg, seed):
    w = wall(cfg.targets.materials["white_paint"], normal_deg, 0.40)
    found = detect(cfg, det, w, (0.0, 0.0, math.radians(heading_deg)), seed)
    assert [d.type for d in found] == ["plane"]
    d = found[0]
    assert d.range_m == pytest.approx(0.40, abs=0.003)
    assert abs(math.degrees(difference(d.azimuth_rad, math.radians(normal_deg - heading_deg)))) < 0.3
    assert d.variant == "white_paint/r4.8cm" and d.radius_m == 0.0
    assert int(np.argmax(d.posterior)) == TARGET_TYPES.index("plane")
    assert d.confidence > 0.9 and d.posterior.sum() == pytest.approx(1.0)
    assert d.covariance.shape == (2, 2) and np.all(np.isfinite(d.covariance)) and np.all(np.diag(d.covariance) > 0)


# -- 2. cylinders: two variants --------------------------------------------------------------
@pytest.mark.parametrize("material,radius_m,bearing_deg,seed", [
    ("wood", 0.048, 0.0, None), ("wood", 0.048, -37.0, 4),              # table leg
    ("aluminium", 0.025, 0.0, None), ("aluminium", 0.025, 52.0, 4),     # steel pipe
])
def test_a_cylinder_is_found_at_its_surface_with_its_variants_radius(cfg, det, material, radius_m, bearing_deg, seed):
    b = math.radians(bearing_deg)
    centre = (0.35 + radius_m) * np.array([math.cos(b), math.sin(b)])
    w = World.from_shapes([((Point(*centre), radius_m), cfg.targets.materials[material])])
    found = detect(cfg, det, w, (0.0, 0.0, 0.0), seed)
    assert [d.type for d in found] == ["cylinder"]
    d = found[0]
    assert d.range_m == pytest.approx(0.35, abs=0.005)                  # to the nearest surface
    assert abs(math.degrees(difference(d.azimuth_rad, b))) < 0.5
    assert d.radius_m == radius_m
    assert d.variant == Variant(material, radius_m).name
    assert int(np.argmax(d.posterior)) == TARGET_TYPES.index("cylinder")


# -- 3. a corner from inside ---------------------------------------------------------------------
@pytest.mark.parametrize("heading_deg,seed", [(0.0, None), (0.0, 5), (200.0, None)])
def test_a_room_corner_gives_two_planes_and_a_corner_at_the_vertex(cfg, det, heading_deg, seed):
    vertex = np.array([0.35, 0.35])           # walls x = 35 cm and y = 35 cm, the robot 35 cm from both
    w = World.from_shapes([(LineString([(0.35, -1.5), tuple(vertex), (-1.5, 0.35)]),
                            cfg.targets.materials["white_paint"])])
    pose = (0.0, 0.0, math.radians(heading_deg))
    found = detect(cfg, det, w, pose, seed)
    planes, corners = of_type(found, "plane"), of_type(found, "corner")
    assert len(found) == 3 and len(planes) == 2 and len(corners) == 1
    for p in planes:
        assert p.range_m == pytest.approx(0.35, abs=0.003)
    normals = sorted(math.degrees(difference(p.azimuth_rad + pose[2], 0.0)) for p in planes)    # in (-180, 180]
    assert normals == pytest.approx([0.0, 90.0], abs=0.3)
    c = corners[0]
    assert np.hypot(*(world_point(pose, c) - vertex)) < 0.01
    assert c.variant is None
    assert int(np.argmax(c.posterior)) == TARGET_TYPES.index("corner")


def test_a_wall_is_fitted_away_from_the_valley_it_shares_with_its_neighbour(cfg, det):
    """Walls x = 45 cm and y = 30 cm meeting in a corner, noise-free: the far wall's fit over
    its whole return leans on the valley, where its neighbour's light is mixed in (0.23 deg
    off); fitted away from it, both walls are right to 0.03 deg and 0.2 mm."""
    w = World.from_shapes([(LineString([(0.45, -1.5), (0.45, 0.30), (-1.5, 0.30)]),
                            cfg.targets.materials["white_paint"])])
    planes = sorted(of_type(detect(cfg, det, w, (0.0, 0.0, 0.0)), "plane"), key=lambda d: abs(d.azimuth_rad))
    assert len(planes) == 2
    for d, (range_m, normal) in zip(planes, [(0.45, 0.0), (0.30, math.pi / 2)]):
        assert d.range_m == pytest.approx(range_m, abs=2e-4)
        assert abs(math.degrees(difference(d.azimuth_rad, normal))) < 0.03


def test_a_corner_at_the_scans_seam_behind_the_robot_is_found(cfg, det):
    vertex = np.array([0.35, 0.35])
    w = World.from_shapes([(LineString([(0.35, -1.5), tuple(vertex), (-1.5, 0.35)]),
                            cfg.targets.materials["white_paint"])])
    pose = (0.0, 0.0, math.radians(225.0))    # the vertex is at azimuth 180 deg
    found = detect(cfg, det, w, pose)
    assert len(of_type(found, "plane")) == 2
    corners = of_type(found, "corner")
    assert len(corners) == 1
    assert np.hypot(*(world_point(pose, corners[0]) - vertex)) < 0.01


# -- 4. a pillar's face and its cliff edges ----------------------------------------------------
@pytest.mark.parametrize("seed", [None, 6])
def test_the_pillars_face_is_a_plane_and_its_ends_are_edges(cfg, det, seed):
    pose = (2.75, 0.82, 0.0)                  # the room's pillar: face y = 120 cm, x = 250..290 cm
    found = detect(cfg, det, cfg.world, pose, seed)
    faces = [d for d in of_type(found, "plane") if abs(math.degrees(difference(d.azimuth_rad, math.pi / 2))) < 5]
    assert len(faces) == 1
    assert faces[0].range_m == pytest.approx(0.38, abs=0.003)
    assert abs(math.degrees(difference(faces[0].azimuth_rad, math.pi / 2))) < 0.5
    edges = of_type(found, "edge")
    assert len(edges) == 2
    got = sorted((world_point(pose, e) for e in edges), key=lambda q: q[0])
    for q, vertex in zip(got, [(2.5, 1.2), (2.9, 1.2)]):
        assert np.hypot(*(q - np.array(vertex))) < 0.01
    for e in edges:
        assert e.variant == "white_paint/r4.8cm" and e.confidence == pytest.approx(0.9)
        assert e.covariance[0, 0] > faces[0].covariance[0, 0]    # the bearing's error adds to the range's


@pytest.mark.parametrize("y_m,seed", [(1.26, None), (1.40, None), (1.30, 3)])
def test_a_face_narrower_than_the_beam_gives_a_loose_bearing_and_range(cfg, det, y_m, seed):
    """The pillar's face x = 290 cm (y = 120..160 cm) seen from 70 cm, as on the room's first
    leg: 32 deg wide, narrower than the beam, so no reference fits it and its fit is off by
    up to 2.4 deg and 0.8 cm. Its covariance says so (times the plane's sigma_scale)."""
    found = detect(cfg, det, cfg.world, (3.60, y_m, math.pi / 2), seed)
    faces = [d for d in of_type(found, "plane") if abs(math.degrees(difference(d.azimuth_rad, math.pi / 2))) < 10]
    assert len(faces) == 1
    f = faces[0]
    assert f.range_m == pytest.approx(0.70, abs=0.01)
    range_k, azimuth_k = det.spread["plane"].factors(f.range_m)
    assert math.sqrt(f.covariance[1, 1]) >= math.radians(1.5) * azimuth_k - 1e-12
    assert math.sqrt(f.covariance[0, 0]) >= 0.005 * range_k - 1e-12


@pytest.mark.parametrize("material", ["white_paint", "wood"])
@pytest.mark.parametrize("distance_m", [0.6, 0.7])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_long_wall_fading_out_of_reach_ends_in_no_edge(cfg, det, material, distance_m, seed):
    """A 6 m wall 60 or 70 cm away goes on beyond reach at both ends: its return falls off at a
    slant, as steeply as off a cliff for the first test, but from a quarter of a volt or less,
    so no edge is made of it (without the floor, 1 or 2 phantom edges in most of these scans)."""
    v = scan(cfg, wall(cfg.targets.materials[material], 0.0, distance_m, length_m=6.0), (0.0, 0.0, 0.0), seed=seed)
    found = det.detect(cfg.scan.angles_rad(), v, True)
    assert len(of_type(found, "plane")) == 1 and not of_type(found, "edge")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_dark_face_whose_ends_are_too_faint_for_edges_is_still_cut_short(cfg, det, seed):
    """A 40 cm wooden face 70 cm away: its ends read under the cliff floor, so they make no
    edges, but the face is narrower than the beam all the same, and keeps the loose bearing."""
    w = World.from_shapes([(LineString([(-0.2, 0.70), (0.2, 0.70)]), cfg.targets.materials["wood"])])
    found = detect(cfg, det, w, (0.0, 0.0, 0.0), seed)
    faces = of_type(found, "plane")
    assert len(faces) == 1 and not of_type(found, "edge")
    assert faces[0].range_m == pytest.approx(0.70, abs=0.01)
    assert math.sqrt(faces[0].covariance[1, 1]) >= math.radians(1.5) * det.spread["plane"].factors(0.70)[1] - 1e-12


@pytest.mark.parametrize("y_m", [1.20, 1.40, 1.60])
def test_a_face_wider_than_the_beam_keeps_its_bearing_unless_its_normal_nears_an_end(cfg, det, y_m):
    """The same face from 38 cm (55 deg wide): its bearing is right to a tenth of a degree,
    and tight, except with the normal at either of the face's ends (y = 120 and 160 cm)."""
    found = detect(cfg, det, cfg.world, (3.28, y_m, math.pi / 2))
    faces = [d for d in of_type(found, "plane") if abs(math.degrees(difference(d.azimuth_rad, math.pi / 2))) < 10]
    assert len(faces) == 1
    assert faces[0].range_m == pytest.approx(0.38, abs=0.002)
    assert abs(math.degrees(difference(faces[0].azimuth_rad, math.pi / 2))) < 0.1
    sd_deg = math.degrees(math.sqrt(faces[0].covariance[1, 1]))
    assert sd_deg >= 1.5 * det.spread["plane"].factors(0.38)[1] - 1e-9 if y_m != 1.40 else sd_deg < 0.2


def test_a_wall_beside_a_door_of_another_material_is_trusted_as_its_references_are(cfg, det):
    """A painted wall 65 cm away meeting a wooden door 15 cm from the foot of the normal (the
    corridor's): no reference fits the mixed return, the top of its hump is pulled by half a
    degree, and the detection says so with the references' leave-one-out spread, not the
    much tighter one of its fit. (With the door 10 cm from the foot, the pull is 1.5 deg, 6
    times that spread: docs/mapping.md, known limits.)"""
    door_x_m = 0.15
    paint, wood = cfg.targets.materials["white_paint"], cfg.targets.materials["wood"]
    w = World.from_shapes([(LineString([(-1.5, 0.65), (door_x_m, 0.65)]), paint),
                           (LineString([(door_x_m, 0.648), (1.5, 0.648)]), wood)])
    walls = of_type(detect(cfg, det, w, (0.0, 0.0, 0.0)), "plane")
    assert len(walls) == 1
    d = walls[0]
    assert d.range_m == pytest.approx(0.65, abs=0.005)
    err = difference(d.azimuth_rad, math.pi / 2)
    cal = det.calibrations[Variant("white_paint", 0.048)]
    limit = det.rms_v + det.rms_fraction * d.peak_v
    loo = np.diag([cal.range_var_m2[0], cal.azimuth_var_rad2[0]])
    f = det.spread["plane"].factors(d.range_m)
    np.testing.assert_allclose(d.covariance, loo * near_limit(d.fit_rms_v, limit) * np.outer(f, f), rtol=1e-12)
    assert abs(err) < 3 * math.sqrt(d.covariance[1, 1])


# -- a thin pole in front of a wall ------------------------------------------------------------
def pipe_before_wall(cfg, range_m, bearing_deg, wall_m, radius_m=0.025):
    """An aluminium pipe whose nearest surface is ``range_m`` from the origin at ``bearing_deg``,
    and a painted wall ``wall_m`` away square to that bearing (the corridor's pipe and wall)."""
    b = math.radians(bearing_deg)
    n = np.array([math.cos(b), math.sin(b)])
    t = np.array([-n[1], n[0]])
    return World.from_shapes([((Point(*((range_m + radius_m) * n)), radius_m), cfg.targets.materials["aluminium"]),
                              (LineString([wall_m * n - 1.5 * t, wall_m * n + 1.5 * t]), cfg.targets.materials["white_paint"])])


def without_narrow_fit(det):
    plain = copy.copy(det)
    plain.narrow_rms_factor = 0.0               # no residual passes: the fit on a background is off
    return plain


@pytest.mark.parametrize("range_m,bearing_deg,wall_m,seed", [(0.20, -70.0, 0.425, None), (0.20, -70.0, 0.425, 1),
                                                             (0.18, 0.0, 0.40, 6)])
def test_a_pipe_before_a_wall_once_undecided_is_a_cylinder_at_its_surface(cfg, det, range_m, bearing_deg, wall_m, seed):
    w = pipe_before_wall(cfg, range_m, bearing_deg, wall_m)
    assert [d.type for d in detect(cfg, without_narrow_fit(det), w, (0.0, 0.0, 0.0), seed)] == ["undecided"]
    found = detect(cfg, det, w, (0.0, 0.0, 0.0), seed)
    assert [d.type for d in found] == ["cylinder"]
    d = found[0]
    assert d.range_m == pytest.approx(range_m, abs=0.005)
    assert abs(math.degrees(difference(d.azimuth_rad, math.radians(bearing_deg)))) < 0.3
    assert d.variant == "aluminium/r2.5cm" and d.radius_m == 0.025
    assert int(np.argmax(d.posterior)) == TARGET_TYPES.index("cylinder")
    # at least the references' leave-one-out spread (times the spread's factors), however well it fitted
    cal = det.calibrations[Variant("aluminium", 0.025)]
    k = TARGET_TYPES.index("cylinder")
    f = det.spread["cylinder"].factors(d.range_m) ** 2
    assert d.covariance[0, 0] >= f[0] * cal.range_var_m2[k] and d.covariance[1, 1] >= f[1] * cal.azimuth_var_rad2[k]


def test_a_pipe_beyond_the_references_before_a_wall_stays_undecided(cfg, det):
    w = pipe_before_wall(cfg, 0.41, 30.0, 0.635)          # the references reach 40 cm
    assert not of_type(detect(cfg, det, w, (0.0, 0.0, 0.0), 2), "cylinder")


@pytest.mark.parametrize("world", ["wall", "pipe", "wood_leg", "corner", "pillar"])
def test_plain_scenes_are_detected_as_without_the_fit_on_a_background(cfg, det, world):
    paint = cfg.targets.materials["white_paint"]
    pose = (0.0, 0.0, 0.0)
    if world == "wall":
        w = wall(paint, 30.0, 0.40)
    elif world in ("pipe", "wood_leg"):
        material, radius_m = ("aluminium", 0.025) if world == "pipe" else ("wood", 0.048)
        w = World.from_shapes([((Point(0.35 + radius_m, 0.0), radius_m), cfg.targets.materials[material])])
    elif world == "corner":
        w = World.from_shapes([(LineString([(0.35, -1.5), (0.35, 0.35), (-1.5, 0.35)]), paint)])
    else:
        w, pose = cfg.world, (2.75, 0.82, 0.0)
    a = detect(cfg, det, w, pose, seed=4)
    b = detect(cfg, without_narrow_fit(det), w, pose, seed=4)
    assert [d.type for d in a] == [d.type for d in b]
    for x, y in zip(a, b):
        np.testing.assert_array_equal([x.range_m, x.azimuth_rad], [y.range_m, y.azimuth_rad])
        np.testing.assert_array_equal(x.covariance, y.covariance)


def test_the_fit_on_a_baseline_recovers_a_blend_a_shift_and_the_baselines(det):
    from irmap.detector import _fit_on_baseline, _top

    lib = det.libraries[Variant("aluminium", 0.025)]
    refs = lib["cylinder"]
    g = det.window_rad
    step = float(g[1] - g[0])
    j, t, shift_rad = 3, 0.4, 1.25 * step
    blend = refs.scans[j] + t * (refs.scans[j + 1] - refs.scans[j])
    scan_v = np.stack([np.interp(g - shift_rad, g, c, left=0.0, right=0.0) for c in blend])
    scan_v = np.minimum(scan_v + np.array([[0.3], [0.1]]), lib.saturation_v)
    top = _top(scan_v, scan_v > 0.3, 0.5)
    assert top.sum() > 20 and not np.any(top[:, :100])
    rms, range_m, az, base = _fit_on_baseline(g, scan_v, top, refs.scans, refs.range_m, lib.saturation_v,
                                              lib.saturation_tol_v)
    assert range_m == pytest.approx(refs.range_m[j] + t * (refs.range_m[j + 1] - refs.range_m[j]), abs=1e-3)
    assert az == pytest.approx(shift_rad, abs=1e-9)
    np.testing.assert_allclose(base, [0.3, 0.1], atol=0.01)
    assert rms < 0.01
    assert _fit_on_baseline(g, scan_v, np.zeros_like(top), refs.scans, refs.range_m, lib.saturation_v,
                            lib.saturation_tol_v) is None


def test_the_fit_on_a_sloped_baseline_recovers_a_pole_on_a_flank_that_a_constant_misses(det):
    """A pipe's blended references on a baseline that rises along the window (a wall's
    hump off to one side): the sloped fit recovers the range, the shift and the baseline
    at each sensor's mean masked column, where the constant one leaves a residual of 0.07 V.
    With a flat baseline both fit it alike."""
    from irmap.detector import _fit_on_baseline, _top

    lib = det.libraries[Variant("aluminium", 0.025)]
    refs = lib["cylinder"]
    g = det.window_rad
    step = float(g[1] - g[0])
    j, t, shift_rad = 3, 0.4, 1.25 * step
    blend = refs.scans[j] + t * (refs.scans[j + 1] - refs.scans[j])
    pole = np.stack([np.interp(g - shift_rad, g, c, left=0.0, right=0.0) for c in blend])
    truth_m = refs.range_m[j] + t * (refs.range_m[j + 1] - refs.range_m[j])
    flank = 1.0 + 0.012 * np.arange(g.size)                      # volts, rising 1.2 V in 100 columns
    scan_v = np.minimum(pole + flank[None, :], lib.saturation_v)
    top = _top(scan_v, scan_v > 0, 0.5) & (pole > 0.02 * pole.max())
    fit = {sloped: _fit_on_baseline(g, scan_v, top, refs.scans, refs.range_m, lib.saturation_v,
                                    lib.saturation_tol_v, sloped=sloped) for sloped in (False, True)}
    rms, range_m, az, base = fit[True]
    assert range_m == pytest.approx(truth_m, abs=1e-3)
    assert az == pytest.approx(shift_rad, abs=1e-9)
    for k in range(2):
        np.testing.assert_allclose(base[k], flank[np.nonzero(top[k])[0]].mean(), atol=0.01)
    assert rms < 0.01
    assert fit[False][0] > 0.05                                 # volts: a constant cannot follow the flank
    flat = np.minimum(pole + 0.3, lib.saturation_v)
    a, b = (_fit_on_baseline(g, flat, top, refs.scans, refs.range_m, lib.saturation_v, lib.saturation_tol_v,
                             sloped=sloped) for sloped in (False, True))
    assert b[1] == pytest.approx(a[1], abs=1e-3) and b[0] < 0.01


# -- the turned edge references -----------------------------------------------------------
def test_an_edge_seen_off_its_bisector_is_an_edge_at_its_apex(cfg, det):
    paint = cfg.targets.materials["white_paint"]
    t = dataclasses.replace(cfg.targets, material={k: paint for k in TARGET_TYPES})
    w = target_world("edge", 0.40, math.radians(25.0), t, orientation_rad=math.radians(20.0))
    found = detect(cfg, det, w, (0.0, 0.0, 0.0))
    edges = of_type(found, "edge")
    assert len(edges) == 1 and not of_type(found, "plane") and not of_type(found, "cylinder")
    apex = 0.40 * np.array([math.cos(math.radians(25.0)), math.sin(math.radians(25.0))])
    assert np.hypot(*(world_point((0.0, 0.0, 0.0), edges[0]) - apex)) < 0.015


# -- 5. nothing, and bad input ---------------------------------------------------------------
def test_a_wall_two_metres_away_gives_no_detection(cfg, det):
    w = wall(cfg.targets.materials["white_paint"], 0.0, 2.0)
    assert detect(cfg, det, w, (0.0, 0.0, 0.0)) == []
    assert detect(cfg, det, w, (0.0, 0.0, 0.0), seed=7) == []


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_a_scan_holding_nan_or_inf_is_refused(cfg, det, bad):
    v = scan(cfg, wall(cfg.targets.materials["white_paint"], 0.0, 0.40), (0.0, 0.0, 0.0))
    v[1, 600] = bad
    with pytest.raises(ValueError, match="NaN or infinite"):
        det.detect(cfg.scan.angles_rad(), v, True)


# -- 6. spread (sigma_scale) -------------------------------------------------------------------
def test_a_spread_scales_range_and_azimuth_and_grows_the_azimuth_with_the_range_squared():
    s = Spread(2.0, 1.0, 0.42)
    np.testing.assert_array_equal(s.factors(0.30), [2.0, 1.0])      # within 42 cm: as given
    np.testing.assert_array_equal(s.factors(0.42), [2.0, 1.0])
    np.testing.assert_allclose(s.factors(0.84), [2.0, 4.0])         # twice as far: four times
    np.testing.assert_array_equal(s.factors(float("nan")), [2.0, 1.0])
    np.testing.assert_array_equal(Spread(3.0, 3.0).factors(5.0), [3.0, 3.0])
    c = np.array([[4.0, 1.0], [1.0, 9.0]])
    np.testing.assert_allclose(s.apply(c, 0.84), [[16.0, 8.0], [8.0, 144.0]])   # F C F
    for bad in ((0.0, 1.0), (1.0, -2.0), (1.0, 1.0, 0.0)):
        with pytest.raises(ValueError, match="must be positive"):
            Spread(*bad)


def test_the_spread_multiplies_each_types_covariance_as_its_factors_say(cfg, det):
    assert det.spread == cfg.sigma_scale == {"plane": Spread(2.0, 1.0, 0.42), "corner": Spread(0.6, 0.6),
                                             "edge": Spread(3.0, 3.0), "cylinder": Spread(1.0, 1.0)}
    unit = copy.copy(det)
    unit.spread = {t: Spread() for t in TARGET_TYPES}
    plane2 = Detector(det.libraries, det.settings, spread={"plane": 2})
    assert plane2.spread == {"plane": Spread(2.0, 2.0), "corner": Spread(), "edge": Spread(), "cylinder": Spread()}
    angles = cfg.scan.angles_rad()
    pillar = scan(cfg, cfg.world, (2.75, 0.82, 0.0), seed=6)   # planes and cliff edges
    far = scan(cfg, wall(cfg.targets.materials["white_paint"], 30.0, 0.60), (0.0, 0.0, 0.0), seed=6)
    a, b, c = ([x for v in (pillar, far) for x in d.detect(angles, v, True)] for d in (unit, plane2, det))
    assert [d.type for d in a] == [d.type for d in b] == [d.type for d in c]
    assert {"plane", "edge"} <= {d.type for d in a}
    assert any(d.type == "plane" and d.range_m > 0.5 for d in a)       # one whose azimuth's factor grows
    for x, y, z in zip(a, b, c):
        assert (x.range_m, x.azimuth_rad) == (y.range_m, y.azimuth_rad) or x.type == "undecided"
        np.testing.assert_array_equal(x.posterior, y.posterior)
        if x.type in ("undecided",):
            continue
        k = {"plane": 4.0}.get(x.type, 1.0)
        np.testing.assert_array_equal(y.covariance, k * x.covariance)
        f = cfg.sigma_scale[x.type].factors(x.range_m)
        np.testing.assert_allclose(z.covariance, x.covariance * np.outer(f, f), rtol=1e-12)


# -- 7. variants ---------------------------------------------------------------------------------
def test_variant_names_and_types(cfg, det):
    assert Variant("white_paint", 0.048, math.radians(20)).types == ("edge",)
    assert Variant("white_paint", 0.048, math.radians(-40)).types == ("edge",)
    assert Variant("wood", 0.048).types == ("plane", "edge", "cylinder")
    assert Variant("wood", 0.048).name == "wood/r4.8cm"
    assert Variant("aluminium", 0.025).name == "aluminium/r2.5cm"
    assert Variant("white_paint", 0.048, math.radians(20)).name == "white_paint/r4.8cm/edge+20deg"
    assert Variant("white_paint", 0.048, math.radians(-40)).name == "white_paint/r4.8cm/edge-40deg"
    names = [v.name for v in cfg.variants]
    assert names == ["white_paint/r4.8cm", *(f"white_paint/r4.8cm/edge{x:+d}deg" for x in (-40, -30, -20, -10, 10, 20, 30, 40)),
                     "wood/r4.8cm", "aluminium/r2.5cm"]
    assert list(det.libraries) == list(cfg.variants)
    turned = [v for v in cfg.variants if v.edge_orientation_rad]
    assert len(turned) == 8 and all(v.types == ("edge",) and v.material == "white_paint" for v in turned)


class _Unloadable:
    """A detector that finds nothing here and cannot be loaded in a worker (its pickle
    divides by zero when it is read)."""

    def detect(self, angles_rad, scan_v, circular):
        import time

        time.sleep(0.01)                        # as slow as a real scan, so the workers get going
        return []

    def __reduce__(self):
        import operator

        return operator.truediv, (1, 0)


def test_workers_that_cannot_start_leave_the_detection_to_this_process():
    """A worker that fails to load the detector does not take the stream down or restart
    for ever: detect_stream warns once, with the reason, and detects every scan here, in
    order; no worker process is left."""
    import multiprocessing
    import warnings

    from irmap.detector import detect_stream

    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")

        def scans():                        # until five scans after the warning (30 s at most)
            i, last = 0, 3000
            while i < last:
                if seen and last == 3000:
                    last = i + 5
                yield i, np.zeros((2, 50))
                i += 1

        counts = {}
        got = [item for item, found in detect_stream(_Unloadable(), np.zeros(50), True, scans(), workers=2,
                                                     counts=counts) if found == []]
    assert len(seen) == 1 and issubclass(seen[0].category, RuntimeWarning)
    assert "did not start" in str(seen[0].message) and "ZeroDivisionError" in str(seen[0].message)
    assert got == list(range(len(got))) and counts == {"here": len(got), "workers": 0} and len(got) < 3000
    assert multiprocessing.active_children() == []


def test_a_fit_near_the_residual_limit_is_trusted_less_and_less():
    """The factor on a detection's covariance is 1 / (1 - (rms / limit)^2): 1 for a perfect
    fit, 4/3 at half the limit, growing without bound towards it (capped at 1000)."""
    from irmap.detector import near_limit

    assert near_limit(0.0, 0.04) == 1.0
    assert near_limit(0.02, 0.04) == pytest.approx(4.0 / 3.0)
    assert near_limit(0.92 * 0.04, 0.04) == pytest.approx(1.0 / (1.0 - 0.92 ** 2))
    assert near_limit(0.04, 0.04) == 1000.0
    factors = [near_limit(f * 0.04, 0.04) for f in np.linspace(0.0, 0.999, 50)]
    assert all(b > a for a, b in zip(factors, factors[1:]))


def test_workers_given_up_on_while_their_pool_is_made_do_not_linger(monkeypatch):
    """When the workers are not up in time because their pool is slow to make, detect_stream
    warns, detects every scan here, and the pool, once made, is ended at once rather than
    left idle beside this process for the rest of the stream."""
    import multiprocessing
    import multiprocessing.context
    import time
    import warnings

    import irmap.detector as detector_module

    slow = multiprocessing.context.BaseContext.Pool

    def slow_pool(self, *args, **kw):
        time.sleep(1.0)
        return slow(self, *args, **kw)

    monkeypatch.setattr(multiprocessing.context.BaseContext, "Pool", slow_pool)
    monkeypatch.setattr(detector_module, "_START_S", 0.2)
    children = {}

    def scans():
        for i in range(400):                     # 4 s at 10 ms a scan
            if i == 300:
                children[i] = multiprocessing.active_children()
            yield i, np.zeros((2, 50))

    counts = {}
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        got = [item for item, _ in detector_module.detect_stream(_Unloadable(), np.zeros(50), True, scans(),
                                                                  workers=2, counts=counts)]
    assert len(seen) == 1 and "not up in" in str(seen[0].message)
    assert got == list(range(400)) and counts == {"here": 400, "workers": 0}
    assert children[300] == []
    assert multiprocessing.active_children() == []


# -- a face narrower than the references' hump, between two cliffs ---------------------------
@pytest.fixture(scope="module")
def fitted(det):
    """The room's detector: ``detector.narrow_faces: fitted`` is the default."""
    assert det.settings.narrow_faces == "fitted"
    return det


@pytest.fixture(scope="module")
def cut_short(cache):
    """The room's detector with ``detector.narrow_faces: cut-short``: such faces undecided."""
    return build_detector(load_session(ROOM, ["detector.narrow_faces=cut-short"]))


@pytest.mark.parametrize("seed", [None, 4])
@pytest.mark.parametrize("x_m", [1.5, 1.75])
def test_a_pillars_face_seen_from_over_its_end_is_a_plane_at_its_normal(cfg, cut_short, fitted, seed, x_m):
    """The corridor's pillar: 30 cm square, 15 cm off a painted wall, the table 40 cm out from
    its face and over one end of it (x 1.5 m) or 5 cm in from the other (1.75 m). The face is
    seen from its normal to 37 or 29 deg past it, between two
    cliffs: no plane reference has so narrow a hump, and the return is undecided
    (``narrow_faces: cut-short``). Fitted through the face's window (``fitted``, the default) it is the
    face at 40 cm, its normal straight down (-90 deg), and an edge found is at a corner of
    the face; but over the end itself the face's light is its slope alone, and it stays
    undecided."""
    paint = cfg.targets.materials["white_paint"]
    corners = [(1.5, 0.45), (1.8, 0.45)]
    w = World.from_shapes([(LineString([(0.0, 0.0), (3.3, 0.0)]), paint),
                           (Polygon([(1.5, 0.15), (1.8, 0.15), *corners[::-1]]), paint)])
    pose = (x_m, 0.85, 0.0)
    assert [d.type for d in detect(cfg, cut_short, w, pose, seed)] == [UNDECIDED]
    found = detect(cfg, fitted, w, pose, seed)
    if x_m == 1.5:
        assert [d.type for d in found] == [UNDECIDED]
        return
    faces = of_type(found, "plane")
    assert len(faces) == 1 and not of_type(found, UNDECIDED)
    assert faces[0].range_m == pytest.approx(0.40, abs=0.005)
    assert abs(math.degrees(difference(faces[0].azimuth_rad, -math.pi / 2))) < 1.0
    for e in of_type(found, "edge"):
        assert min(np.hypot(*(world_point(pose, e) - c)) for c in corners) < 0.03


def face_scan(det, j, frac, phi, sigma, ends, seed, behind=None):
    """A scan (2, w) that the face model itself makes on ``det``'s window, from the painted
    variant's plane references (returned with its library): the blend ``frac`` of references
    j and j + 1, shifted by ``phi``, through windows of ``ends (2, 2)`` and beam ``sigma``;
    past the ends, reference ``behind`` (the wall behind) or nothing; with the references'
    noise."""
    from scipy.special import ndtr

    variant = next(v for v in det.libraries if v.name == "white_paint/r4.8cm")
    lib = det.libraries[variant]
    refs = lib["plane"]
    x = det.window_rad
    rng = np.random.default_rng(seed)
    scan_v = np.zeros((2, x.size))
    for k in range(2):
        ref = (1 - frac) * refs.scans[j, k] + frac * refs.scans[j + 1, k]
        window = ndtr((x - ends[k, 0]) / sigma) * ndtr((ends[k, 1] - x) / sigma)
        scan_v[k] = window * np.interp(x - phi, x, ref) + rng.normal(0.0, det.noise_v, x.size)
        if behind is not None:
            scan_v[k] += (1 - window) * np.interp(x - phi, x, refs.scans[behind, k])
    return scan_v, lib


def test_the_face_fit_recovers_the_faces_range_normal_ends_and_beam_from_its_own_model(fitted):
    """An identity: a scan made by the face model itself (a plane reference between two
    grid ranges, shifted, through a window of known ends and beam, with the references'
    noise) gives back what made it."""
    from irmap.face import fit_face

    j, frac, phi, sigma = 8, 0.4, math.radians(3.0), math.radians(2.5)
    ends = np.radians([[-16.0, 21.0], [-12.0, 25.0]])
    scan_v, lib = face_scan(fitted, j, frac, phi, sigma, ends, 7)
    refs = lib["plane"]
    r_true = refs.range_m[j] + frac * (refs.range_m[j + 1] - refs.range_m[j])
    mask = scan_v > fitted.floor_v
    fit = fit_face(fitted.window_rad, scan_v, mask, refs.scans, refs.range_m, lib.saturation_v, fitted._beam_bound_rad)
    sd = np.sqrt(np.diag(fit.covariance))
    assert abs(fit.range_m - r_true) < 4 * sd[0] and sd[0] < 0.002
    assert abs(fit.azimuth_rad - phi) < 4 * sd[1] and sd[1] < math.radians(0.3)
    assert np.allclose(fit.ends_rad, ends, atol=math.radians(0.3))
    assert fit.beam_rad == pytest.approx(sigma, rel=0.1)
    assert fit.rms_v == pytest.approx(fitted.noise_v, rel=0.2)


@pytest.mark.parametrize("background", [False, True])
def test_the_face_models_jacobian_equals_its_finite_differences(background):
    """The analytic derivatives of the face model in range, normal, each end, the beam's
    log-width and (with a wall behind) that wall's range against central differences, on
    smooth plane references (Gaussian humps whose height falls with range) on a fine grid."""
    from irmap.face import model

    x = np.radians(np.arange(-60.0, 60.0001, 0.05))
    range_m = np.array([0.3, 0.4, 0.5, 0.6, 0.7])
    refs = np.stack([[a * np.exp(-0.5 * ((x - d) / math.radians(25.0)) ** 2) for d in (-0.02, 0.02)]
                     for a in (6.0, 3.5, 2.0, 1.3, 0.9)])                       # (5, 2, w)
    slopes = np.gradient(refs, x[1] - x[0], axis=-1)
    cols = [np.nonzero(np.abs(x) < math.radians(40.0))[0]] * 2
    p = np.array([0.43, math.radians(4.0), *np.radians([-15.0, 18.0, -12.0, 21.0]), math.log(math.radians(2.5)),
                  *([0.64] if background else [])])

    def readings(q):
        return np.concatenate([v for v, _ in model(q, x, cols, refs, slopes, range_m, 10.0, background)])

    jac = np.concatenate([j for _, j in model(p, x, cols, refs, slopes, range_m, 10.0, background)])
    h = 1e-5
    for c in range(p.size):
        up, down = p.copy(), p.copy()
        up[c] += h
        down[c] -= h
        fd = (readings(up) - readings(down)) / (2 * h)
        assert np.abs(fd - jac[:, c]).max() < 2e-3 * np.abs(jac[:, c]).max(), c
    if background:
        # past both ends, the readings are the wall behind's: its reference at 0.64 m
        far = np.abs(x[cols[0]] - math.radians(3.0)) > math.radians(45.0)
        behind = 0.6 * refs[3, 0] + 0.4 * refs[4, 0]
        got = readings(p)[:cols[0].size]
        assert np.allclose(got[far], np.interp(x[cols[0]][far] - p[1], x, behind), rtol=1e-6)


def test_the_face_fit_finds_the_wall_behind_a_face_from_the_models_own_scan(fitted):
    """An identity, with a wall in reach behind the face: a scan that the face model makes
    of a face at 40 cm (a blend of two grid ranges) before a parallel wall at 60 cm, with
    the references' noise, gives back the face's range and normal, its ends, the beam and
    that wall's range."""
    from irmap.face import fit_face

    range_m = next(lib for v, lib in fitted.libraries.items() if v.name == "white_paint/r4.8cm")["plane"].range_m
    j, jb = int(np.searchsorted(range_m, 0.40)), int(np.searchsorted(range_m, 0.60))
    frac, phi, sigma = 0.3, math.radians(-2.0), math.radians(3.0)
    ends = np.radians([[-18.0, 15.0], [-13.0, 20.0]])
    scan_v, lib = face_scan(fitted, j, frac, phi, sigma, ends, 11, behind=jb)
    refs = lib["plane"]
    r_true = refs.range_m[j] + frac * (refs.range_m[j + 1] - refs.range_m[j])
    mask = scan_v > fitted.floor_v
    fit = fit_face(fitted.window_rad, scan_v, mask, refs.scans, refs.range_m, lib.saturation_v, fitted._beam_bound_rad)
    sd = np.sqrt(np.diag(fit.parameter_covariance))
    assert abs(fit.range_m - r_true) < 4 * sd[0] and sd[0] < 0.002
    assert abs(fit.azimuth_rad - phi) < 4 * sd[1] and sd[1] < math.radians(0.3)
    assert np.allclose(fit.ends_rad, ends, atol=math.radians(0.3))
    assert fit.beam_rad == pytest.approx(sigma, rel=0.1)
    assert fit.background_m == pytest.approx(refs.range_m[jb], abs=4 * sd[-1]) and sd[-1] < 0.01
    assert fit.rms_v == pytest.approx(fitted.noise_v, rel=0.2)


def on_rig(rig_name, config, tmp_path_factory):
    """``config``'s session and detector on a rig of the matrix (configs/rigs/), the
    references simulated with it."""
    from irmap.rigs import load_rig

    sensor, targets = load_rig(rig_name).write(tmp_path_factory.mktemp(rig_name))
    c = load_session(config, [f"sensor={sensor}", f"targets={targets}"])
    return c, build_detector(c)


@pytest.fixture(scope="module")
def wide(cache, tmp_path_factory):
    """The room on the wide-beam rig (a beam 1.6 times as wide, twice the gain)."""
    return on_rig("wide-bright", ROOM, tmp_path_factory)


@pytest.mark.parametrize("x_m,seed", [(1.55, None), (1.65, 2), (1.75, 5)])
def test_a_pillars_face_before_a_wall_in_reach_is_the_face_and_its_two_edges(wide, x_m, seed):
    """The corridor's pillar (30 cm square, 15 cm off a painted wall) 40 cm below the table,
    on the wide-beam rig: the wall behind, 85 cm away, is in its reach, so past the face's
    ends the readings fall to that wall's light, not to nothing, and the return has no
    cliffs. Fitted through its window with that wall behind, it is the face at 40 cm, its
    normal straight down, and an edge at each of its two corners."""
    c, d = wide
    paint = c.targets.materials["white_paint"]
    corners = [(1.5, 0.45), (1.8, 0.45)]
    w = World.from_shapes([(LineString([(0.0, 0.0), (3.3, 0.0)]), paint),
                           (Polygon([(1.5, 0.15), (1.8, 0.15), *corners[::-1]]), paint)])
    pose = (x_m, 0.85, 0.0)
    found = d.detect(c.scan.angles_rad(), scan(c, w, pose, seed), c.scan.circular)
    down = [f for f in of_type(found, "plane") if abs(math.degrees(difference(f.azimuth_rad, -math.pi / 2))) < 10]
    assert len(down) == 1
    assert down[0].range_m == pytest.approx(0.40, abs=0.005)
    assert abs(math.degrees(difference(down[0].azimuth_rad, -math.pi / 2))) < 0.5
    edges = of_type(found, "edge")
    assert len(edges) == 2
    assert sorted(min(range(2), key=lambda i: np.hypot(*(world_point(pose, e) - corners[i]))) for e in edges) == [0, 1]
    for e in edges:
        assert min(np.hypot(*(world_point(pose, e) - q)) for q in corners) < 0.02


@pytest.fixture(scope="module")
def glossy(cache, tmp_path_factory):
    """The corridor on the glossy rig (twice the noise, a specular lobe three times as strong)."""
    return on_rig("noisy-glossy", default_config_path("corridor.yaml"), tmp_path_factory)


@pytest.mark.parametrize("seed", [None, 1, 3])
def test_a_wooden_door_near_its_end_is_no_brighter_surface_farther(glossy, seed):
    """The corridor's wooden door 45 cm away, its end 13 cm to the side of the normal's foot
    and the painted wall beyond it (the noisy-glossy rig's stop 65 of seed 102): the mixed
    return fits no reference whole, and its top fits aluminium at 76 cm as well as wood at
    45 (seed 3 was read as aluminium at 76 cm before). The top cannot tell the surfaces
    apart, so the return is undecided, not a wall 30 cm behind the door."""
    c, d = glossy
    paint, wood = c.targets.materials["white_paint"], c.targets.materials["wood"]
    w = World.from_shapes([(LineString([(-1.5, 0.45), (-0.867, 0.45)]), paint),
                           (LineString([(-0.867, 0.448), (0.133, 0.448)]), wood),
                           (LineString([(0.133, 0.45), (1.5, 0.45)]), paint)])
    found = d.detect(c.scan.angles_rad(), scan(c, w, (0.0, 0.0, 0.0), seed), c.scan.circular)
    assert len(found) == 1
    assert found[0].type == UNDECIDED or found[0].range_m == pytest.approx(0.449, abs=0.01)
    assert abs(math.degrees(difference(found[0].azimuth_rad, math.pi / 2))) < 1.5


@pytest.mark.parametrize("seed", [1, 3])
def test_a_pipe_on_a_walls_curved_light_is_as_loose_as_its_top_says(glossy, seed):
    """The corridor's pipe 37.5 cm from the table, the wall 65 cm away behind it, on the
    glossy rig: the wall's light under the pipe's hump curves, and the fit on the top half
    reads the pipe about 1.8 cm long, on the top three quarters about 0.9. Its range's
    standard deviation takes that difference in, so the error is inside two of them (the
    references' leave-one-out spread alone said 0.6 cm)."""
    c, d = glossy
    w = pipe_before_wall(c, 0.375, 90.0, 0.65)
    found = of_type(d.detect(c.scan.angles_rad(), scan(c, w, (0.0, 0.0, 0.0), seed), c.scan.circular), "cylinder")
    assert len(found) == 1
    err_m, sd_m = found[0].range_m - 0.375, math.sqrt(found[0].covariance[0, 0])
    assert 0.005 < err_m < 2 * sd_m
    cal = d.calibrations[Variant("aluminium", 0.025)]
    assert sd_m > 2 * math.sqrt(cal.range_var_m2[TARGET_TYPES.index("cylinder")])
