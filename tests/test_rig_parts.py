"""Beam patterns, materials, ray casting, electronics and the table: known values."""

import math

import numpy as np
import pytest
from shapely.geometry import LineString, Point, Polygon

from irmap_robot.beam import Pattern, ray_fan
from irmap_robot.material import Material, return_strength
from irmap_robot.turntable import Turntable, parallax_rad
from irmap_robot.world import World

WOOD = Material("wood")


@pytest.mark.parametrize("kind", ["cos_power", "gaussian"])
def test_pattern_is_one_on_axis_and_half_at_the_half_power_angle(kind):
    p = Pattern(kind, math.radians(7.0))
    assert p.gain(np.array([0.0]))[0] == pytest.approx(1.0)
    assert p.gain(np.radians([7.0, -7.0])) == pytest.approx([0.5, 0.5], rel=1e-9)
    assert np.all(np.diff(p.gain(np.radians(np.linspace(0, 30, 50)))) < 0)


def test_ray_fan_is_symmetric_normalised_and_reaches_the_cutoff():
    e, d = Pattern("cos_power", math.radians(4)), Pattern("cos_power", math.radians(8))
    fan = ray_fan(e, d, math.radians(0.15), 1e-3)
    assert fan.weights.sum() == pytest.approx(1.0)
    assert np.allclose(fan.offsets_rad, -fan.offsets_rad[::-1])
    assert np.allclose(fan.weights, fan.weights[::-1])
    edge = fan.offsets_rad[-1]
    assert e.gain(edge) * d.gain(edge) < 1e-3 <= e.gain(edge - math.radians(0.15)) * d.gain(edge - math.radians(0.15))


def test_return_strength_lambert_and_phong():
    c = np.cos(np.radians([0.0, 30.0, 60.0, 89.0]))
    lam = return_strength(c, 1.0, 0.0, 20.0)
    assert lam == pytest.approx(c)
    spec = return_strength(c, 0.0, 1.0, 10.0)
    assert spec[0] == pytest.approx(1.0)
    assert spec[1] == pytest.approx(math.cos(math.radians(60)) ** 10)
    assert spec[2] == spec[3] == 0.0          # beyond 45 deg the mirror direction misses the sensor


def test_ray_hits_a_wall_at_the_known_distance_and_incidence():
    w = World.from_shapes([(LineString([(1.0, -1.0), (1.0, 1.0)]), WOOD)])
    angles = np.radians([0.0, 30.0, -45.0, 90.0])
    hits = w.cast(np.zeros((4, 2)), angles)
    assert hits.distance_m[:3] == pytest.approx([1.0, 1 / math.cos(math.radians(30)), math.sqrt(2)])
    assert hits.cos_incidence[:3] == pytest.approx(np.cos(angles[:3]))
    assert math.isinf(hits.distance_m[3]) and hits.material[3] == -1


def test_ray_hits_a_cylinder_on_its_near_side_and_nearest_object_occludes():
    w = World.from_shapes([((Point(1.0, 0.0), 0.1), WOOD), (LineString([(2.0, -1.0), (2.0, 1.0)]), WOOD)])
    hits = w.cast(np.zeros((2, 2)), np.array([0.0, math.radians(20)]))
    assert hits.distance_m[0] == pytest.approx(0.9)          # the cylinder hides the wall behind it
    assert hits.cos_incidence[0] == pytest.approx(1.0)
    assert hits.distance_m[1] == pytest.approx(2 / math.cos(math.radians(20)))
    # a ray grazing the cylinder at offset b from its axis meets it at incidence asin(b / r)
    b = 0.05
    h = w.cast(np.array([[0.0, b]]), np.array([0.0]))
    assert h.cos_incidence[0] == pytest.approx(math.cos(math.asin(b / 0.1)))


def test_room_polygon_is_seen_from_inside_and_pillar_from_outside():
    room = Polygon([(-2, -2), (2, -2), (2, 2), (-2, 2)])
    pillar = Polygon([(0.5, -0.1), (0.7, -0.1), (0.7, 0.1), (0.5, 0.1)])
    w = World.from_shapes([(room, WOOD), (pillar, WOOD)])
    hits = w.cast(np.zeros((3, 2)), np.radians([0.0, 90.0, 180.0]))
    assert hits.distance_m == pytest.approx([0.5, 2.0, 2.0])
    with pytest.raises(ValueError, match="invalid polygon"):
        World.from_shapes([(Polygon([(0, 0), (1, 1), (1, 0), (0, 1)]), WOOD)])


def test_electronics_rails_quantisation_and_averaging():
    from irmap_robot.sensor import load_sensor_config

    e = load_sensor_config().electronics
    assert e.lsb_v == pytest.approx(12.0 / 255)
    assert e.analog_v(np.array([0.0, 1e6])) == pytest.approx([0.0, 10.7])
    rng = np.random.default_rng(0)
    mean, std = e.read(np.array([0.0, 1e6]), rng)
    assert mean[0] == 0.0 and std[0] == 0.0                    # emitter off or nothing there: 0 V
    assert mean[1] == pytest.approx(e.quantise(np.array(10.7)))  # saturated: pinned, no noise
    q = e.quantise(np.array([1.0, 1.02, 1.03]))
    assert np.allclose(np.round(q / e.lsb_v), q / e.lsb_v)
    level = np.full(5000, (4.0 - e.offset_v) / e.gain_v_m2)    # a steady 4 V
    one, _ = e.read(level, rng, samples=1)
    many, _ = e.read(level[:500], rng)
    assert np.std(one) == pytest.approx(0.1, rel=0.05)
    assert np.std(many) == pytest.approx(0.1 / 10, rel=0.15)
    assert np.mean(many) == pytest.approx(4.0, abs=0.005)


def test_turntable_puts_the_pair_11_cm_apart_across_the_look_direction():
    t = Turntable(2, 0.11)
    origins, look = t.sensor_rays(np.radians([0.0, 90.0]), pose=(1.0, 2.0, 0.0))
    assert origins[:, 0] == pytest.approx(np.array([[1.0, 2.055], [1.0, 1.945]]))
    assert origins[:, 1] == pytest.approx(np.array([[0.945, 2.0], [1.055, 2.0]]))
    assert look == pytest.approx(np.radians([0.0, 90.0]))
    assert math.degrees(parallax_rad(0.30, 0.11)) == pytest.approx(2 * math.degrees(math.asin(0.055 / 0.30)))
    rng = np.random.default_rng(0)
    jit = Turntable(1, 0.0, jitter_rad=math.radians(0.02)).jittered(np.zeros(20000), rng)
    assert np.std(jit) == pytest.approx(math.radians(0.02), rel=0.05)


def test_culling_never_changes_a_hit():
    """Rays from inside an L-shaped room with a pillar and a cylinder hit exactly what they
    hit when every boundary is an open wall (no back-face culling)."""
    room = Polygon([(0, 0), (4, 0), (4, 2), (2, 2), (2, 4), (0, 4)])
    pillar = Polygon([(1.0, 1.0), (1.4, 1.0), (1.4, 1.4), (1.0, 1.4)])
    shapes = [(room, WOOD), (pillar, WOOD), ((Point(3.0, 1.0), 0.1), WOOD)]
    culled = World.from_shapes(shapes)
    plain = World.from_shapes([(LineString(room.exterior.coords), WOOD),
                               (LineString(pillar.exterior.coords), WOOD), shapes[2]])
    rng = np.random.default_rng(0)
    pts = rng.uniform(0.05, 3.95, (4000, 2))
    inside = np.array([room.contains(Point(p)) and not pillar.contains(Point(p)) for p in pts])
    origins = pts[inside][:300]
    angles = rng.uniform(-np.pi, np.pi, (origins.shape[0], 40))
    a, b = culled.cast_fans(origins, angles), plain.cast_fans(origins, angles)
    np.testing.assert_allclose(a.distance_m, b.distance_m)
    np.testing.assert_allclose(a.cos_incidence, b.cos_incidence)
    assert np.isfinite(a.distance_m).all()


def test_room_world_from_yaml_and_a_scan_of_its_nearest_wall(tmp_path):
    """configs/room.yaml loads; from the room's middle, facing +y, the steel cabinet 2 mm in
    front of the wall 1.5 m away returns its normal, and no ray leaves the closed room."""
    from irmap_robot.config import ConfigError, default_config_path
    from irmap_robot.world import load_world

    world = load_world(default_config_path("room.yaml"))
    assert world.circle_center_m.shape == (3, 2) and len(world.polygons) == 2
    hits = world.cast(np.tile([[1.8, 1.5]], (720, 1)), np.radians(np.arange(720) * 0.5))
    assert np.isfinite(hits.distance_m).all()
    up = world.cast(np.array([[1.8, 1.5]]), np.array([math.pi / 2]))
    assert up.distance_m[0] == pytest.approx(1.498) and up.cos_incidence[0] == pytest.approx(1.0)
    bad = tmp_path / "room.yaml"
    bad.write_text(default_config_path("room.yaml").read_text().replace("radius_cm: 4.8, material", "radius_cm: -4.8, material", 1))
    with pytest.raises(ConfigError, match=r"world\.cylinders\[0\]\.radius_cm"):
        load_world(bad)


def test_cast_fans_gives_the_same_hits_for_any_superset_of_the_visible_surfaces():
    """Each fan is tested only against the surfaces it may see; handing cast_fans what
    World.bearings and visible_surfaces work out, or every surface, changes nothing."""
    from irmap_robot.config import default_config_path
    from irmap_robot.world import load_world

    world = load_world(default_config_path("room.yaml"))
    rng = np.random.default_rng(1)
    origins = rng.uniform([0.2, 0.2], [3.8, 2.8], (300, 2))
    angles = rng.uniform(-np.pi, np.pi, (300, 1)) + np.radians(np.linspace(-12.0, 12.0, 31))
    plain = world.cast_fans(origins, angles)
    assert np.isfinite(plain.distance_m).all()
    view = world.visible_surfaces(origins, angles[:, 0], angles[:, -1], world.bearings(origins))
    assert view.sum(axis=1).mean() < 0.5 * world.n_surfaces          # a narrow fan sees a few
    for visible in (view, np.ones((300, world.n_surfaces), dtype=bool)):
        hits = world.cast_fans(origins, angles, visible)
        for a, b in zip((plain.distance_m, plain.cos_incidence, plain.material, plain.surface),
                        (hits.distance_m, hits.cos_incidence, hits.material, hits.surface)):
            np.testing.assert_array_equal(a, b)


def test_electronics_read_in_chunks_is_one_draw_of_all_the_samples():
    """read() converts a few thousand samples at a time; the noise comes in the order of one
    draw of shape power.shape + (samples,), so the readings are those of that draw."""
    from irmap_robot.sensor import load_sensor_config

    e = load_sensor_config().electronics
    power = np.random.default_rng(0).uniform(0.0, 30.0, (2, 700))      # 140,000 samples
    mean, std = e.read(power, np.random.default_rng(7))
    noise = np.random.default_rng(7).normal(0.0, e.noise_sigma_v, power.shape + (e.samples_per_position,))
    q = e.quantise(np.clip((e.gain_v_m2 * power + e.offset_v)[..., None] + noise, e.floor_v, e.saturation_v))
    np.testing.assert_array_equal(mean, q.mean(axis=-1))
    np.testing.assert_array_equal(std, q.std(axis=-1, ddof=1))
