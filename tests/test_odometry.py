"""The odometry error model: known values, the constant and cross terms, composition of
moves, the simulated rig's draws against the model, the config keys, and the shipped
configs' numbers unchanged (bit for bit) by the terms added after them."""

import math

import numpy as np
import pytest

from irmap_robot.config import ConfigError, Section, default_config_path, load_yaml
from irmap_robot.geometry import compose
from irmap_robot.rig import OdometryNoise, SimulatedRig, quantise_odometry
from irmap_robot.sensor import load_sensor_config
from irmap_robot.world import load_world

SHIPPED = ("room.yaml", "l_room.yaml", "corridor.yaml")
OLD_KEYS = {"forward_percent": 1.0, "lateral_percent": 0.5, "heading_percent_of_turn": 1.0, "heading_deg_per_m": 0.5}
FULL = OdometryNoise(0.01, 0.005, 0.01, math.radians(0.5), forward_const_m=0.002, lateral_const_m=0.001,
                     heading_const_rad=math.radians(0.1), forward_m_per_rad=0.003)


@pytest.fixture(scope="module")
def scene():
    path = default_config_path("room.yaml")
    return load_world(path), load_sensor_config()


def rig_with(scene, noise, seed=0):
    world, sensor = scene
    return SimulatedRig(world, sensor, 1, (0.5, 0.5, 0.0), (0.0, 0.0), noise, seed=seed)


def odometry_section(**keys) -> Section:
    return Section({"odometry": keys}, "test.yaml").section("odometry")


def old_covariance(noise: OdometryNoise, u) -> np.ndarray:
    """The covariance as the model computed it before the constant and cross terms."""
    d = math.hypot(u[0], u[1])
    sd = np.array([noise.forward_fraction * d, noise.lateral_fraction * d,
                   noise.heading_per_rad * abs(u[2]) + noise.heading_per_m * d])
    return np.diag(np.maximum(sd, 1e-9) ** 2)


MOVES = [(0.145, 0.0, 0.0), (0.0, 0.0, math.pi / 2), (0.0, 0.0, -2.0), (0.1, 0.02, 0.3), (0.0, 0.0, 0.0),
         (-0.05, 0.0, 0.0), (1e-6, -1e-6, 1e-6)]


# -- known values ---------------------------------------------------------------------------------
def test_the_covariance_of_known_values():
    u = (0.3, 0.4, -0.5)                                    # d = 0.5 m, a turn of 0.5 rad
    want = [0.01 * 0.5 + 0.003 * 0.5 + 0.002,              # forward: of d, of the turn, per move
            0.005 * 0.5 + 0.001,                            # lateral: of d, per move
            0.01 * 0.5 + math.radians(0.5) * 0.5 + math.radians(0.1)]    # heading: of the turn, of d, per move
    assert FULL.sigmas(u) == pytest.approx(want, rel=1e-12)
    cov = FULL.covariance(u)
    assert cov.shape == (3, 3)
    assert np.allclose(cov, np.diag(np.square(want)), rtol=1e-12, atol=0.0)


def test_the_constant_terms_are_there_for_a_zero_length_move():
    assert np.diag(FULL.covariance((0.0, 0.0, 0.0))) == pytest.approx(
        [0.002 ** 2, 0.001 ** 2, math.radians(0.1) ** 2], rel=1e-12)
    # without them a zero move is (all but) exact, as before: the 1e-9 floor
    assert np.array_equal(OdometryNoise(0.01, 0.005, 0.01, 0.01).covariance((0.0, 0.0, 0.0)), np.eye(3) * 1e-18)


def test_a_turn_in_place_has_a_forward_error_through_the_cross_term_only():
    turn = (0.0, 0.0, math.pi / 2)
    assert FULL.sigmas(turn)[0] == pytest.approx(0.003 * math.pi / 2 + 0.002, rel=1e-12)
    assert FULL.sigmas(turn)[1] == pytest.approx(0.001, rel=1e-12)            # lateral: the constant alone
    plain = OdometryNoise(0.01, 0.005, 0.01, 0.01)
    assert plain.sigmas(turn)[0] == 0.0


def compose_jacobians(pose, u) -> tuple[np.ndarray, np.ndarray]:
    """(3, 3) Jacobians of ``compose(pose, u)`` with respect to the pose and to u."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    f = np.array([[1.0, 0.0, -u[0] * s - u[1] * c], [0.0, 1.0, u[0] * c - u[1] * s], [0.0, 0.0, 1.0]])
    g = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return f, g


def two_halves_covariance(noise: OdometryNoise, u) -> np.ndarray:
    """The covariance, to first order, of the pose after ``u / 2`` twice (from the origin)."""
    half = np.asarray(u, float) / 2
    q = noise.covariance(half)
    f, g = compose_jacobians(compose((0.0, 0.0, 0.0), half), half)
    return f @ q @ f.T + g @ q @ g.T


def test_two_half_moves_against_one_move():
    """The model is per move: a straight move of d driven as two halves has forward variance
    2 (a d / 2 + b)^2 against (a d + b)^2 in one, i.e. half with proportional terms only and
    twice with constant terms only; and the first half's heading error swings the second half
    sideways, (d / 2)^2 sigma_heading(d / 2)^2 more lateral variance."""
    d = 0.3
    u = (d, 0.0, 0.0)
    for noise, ratio in ((OdometryNoise(0.02, 0.01, 0.0, 0.0), 0.5),
                         (OdometryNoise(0.0, 0.0, 0.0, 0.0, forward_const_m=0.002, lateral_const_m=0.001), 2.0)):
        assert two_halves_covariance(noise, u)[0, 0] == pytest.approx(ratio * noise.covariance(u)[0, 0], rel=1e-12)
    p2 = two_halves_covariance(FULL, u)
    sf, sl, sh = FULL.sigmas((d / 2, 0.0, 0.0))
    assert p2[0, 0] == pytest.approx(2 * sf ** 2, rel=1e-12)
    assert p2[1, 1] == pytest.approx(2 * sl ** 2 + (d / 2) ** 2 * sh ** 2, rel=1e-12)
    assert p2[2, 2] == pytest.approx(2 * sh ** 2, rel=1e-12)
    assert p2[1, 2] == pytest.approx(d / 2 * sh ** 2, rel=1e-12)


def test_two_half_moves_on_the_simulated_rig_have_the_composed_covariance(scene):
    rig = rig_with(scene, FULL, seed=5)
    u = np.array([0.3, 0.0, 0.4])
    n = 4000
    ends = np.array([compose(compose((0.0, 0.0, 0.0), rig.drive(u / 2)), rig.drive(u / 2)) for _ in range(n)])
    err = ends - compose(compose((0.0, 0.0, 0.0), u / 2), u / 2)
    want = two_halves_covariance(FULL, u)
    got = np.cov(err.T)
    sd = np.sqrt(np.diag(want))
    assert np.allclose(np.sqrt(np.diag(got)), sd, rtol=0.05)
    corr = got / np.outer(np.sqrt(np.diag(got)), np.sqrt(np.diag(got)))
    assert np.allclose(corr, want / np.outer(sd, sd), atol=0.05)


# -- the simulated rig's draws ---------------------------------------------------------------------
@pytest.mark.parametrize("u", [(0.2, 0.05, 0.4), (0.0, 0.0, 0.0), (0.0, 0.0, -math.pi / 2)])
def test_the_sampled_errors_have_the_models_standard_deviations(scene, u):
    rig = rig_with(scene, FULL, seed=11)
    u = np.asarray(u)
    n = 5000
    err = np.array([rig.drive(u) - u for _ in range(n)])
    want = FULL.sigmas(u)
    assert np.allclose(err.std(axis=0), want, rtol=0.05)          # a std's own spread: 1 % at n = 5000
    assert np.all(np.abs(err.mean(axis=0)) < 4 * want / math.sqrt(n))
    assert np.all(np.abs(np.corrcoef(err.T) - np.eye(3)) < 0.05)  # independent axes


# -- the config's keys ------------------------------------------------------------------------------
def test_the_new_keys_in_si_units():
    n = OdometryNoise.from_section(odometry_section(**OLD_KEYS, forward_const_mm=2, lateral_const_mm=1.0,
                                                    heading_const_deg=0.1, forward_mm_per_deg_of_turn=1.0))
    assert (n.forward_const_m, n.lateral_const_m) == pytest.approx((0.002, 0.001), rel=1e-12)
    assert n.heading_const_rad == pytest.approx(math.radians(0.1), rel=1e-12)
    assert n.forward_m_per_rad == pytest.approx(math.degrees(1.0) / 1000, rel=1e-12)
    # 1 mm per degree of turn: a quarter turn in place has 90 mm (plus the constant) forward
    assert n.sigmas((0.0, 0.0, math.pi / 2))[0] == pytest.approx(0.090 + 0.002, rel=1e-12)


def test_the_new_keys_are_optional_and_zero():
    n = OdometryNoise.from_section(odometry_section(**OLD_KEYS))
    assert (n.forward_const_m, n.lateral_const_m, n.heading_const_rad, n.forward_m_per_rad) == (0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("key,value", [("forward_percent", 1e300), ("lateral_percent", 101), ("heading_percent_of_turn", 1e9),
                                       ("heading_deg_per_m", 91), ("forward_const_mm", 1001), ("lateral_const_mm", 1e300),
                                       ("heading_const_deg", 90.5), ("forward_mm_per_deg_of_turn", 11),
                                       ("forward_const_mm", -1), ("heading_deg_per_m", -0.1)])
def test_an_absurd_value_is_refused_with_its_key_named(key, value):
    with pytest.raises(ConfigError, match=rf"^test\.yaml: odometry\.{key}: expected a value [<>]=") as e:
        OdometryNoise.from_section(odometry_section(**{**OLD_KEYS, key: value}))
    assert "\n" not in str(e.value)


def test_an_unknown_key_and_a_missing_old_key_are_refused():
    with pytest.raises(ConfigError, match=r"odometry\.forward_const_cm: unknown key"):
        OdometryNoise.from_section(odometry_section(**OLD_KEYS, forward_const_cm=1))
    without = {k: v for k, v in OLD_KEYS.items() if k != "heading_deg_per_m"}
    with pytest.raises(ConfigError, match=r"odometry\.heading_deg_per_m: missing"):
        OdometryNoise.from_section(odometry_section(**without))


@pytest.mark.parametrize("bad", [-0.01, math.nan, math.inf])
def test_the_model_is_valid_when_built(bad):
    with pytest.raises(ValueError, match="forward_const_m"):
        OdometryNoise(0.01, 0.005, 0.01, 0.01, forward_const_m=bad)


# -- the shipped configs, unchanged ------------------------------------------------------------------
@pytest.mark.parametrize("name", SHIPPED)
def test_the_shipped_configs_give_the_old_covariances_bit_for_bit(name):
    noise = OdometryNoise.from_section(load_yaml(default_config_path(name)).section("odometry"))
    assert noise == OdometryNoise(0.01, 0.005, 0.01, math.radians(0.5))
    for u in MOVES:
        assert np.array_equal(noise.covariance(u), old_covariance(noise, u)), u


def test_old_keys_give_the_old_simulated_odometry_draws(scene):
    """Seed 0 with the room's odometry, as the simulated rig drew it before the new terms (the
    draws go through the same covariance, so the same multivariate normal, in the same order)."""
    noise = OdometryNoise.from_section(load_yaml(default_config_path("room.yaml")).section("odometry"))
    rig = rig_with(scene, noise, seed=0)
    got = [rig.drive(u).tolist() for u in [(0.145, 0, 0), (0, 0, math.pi / 2), (0.1, 0.02, 0.3), (0, 0, 0)]]
    assert got == [[0.146167, -0.002535, -0.002419], [0.0, 0.0, 1.585464], [0.098941, 0.019776, 0.301228],
                   [0.0, 0.0, 0.0]]
    # and any draw equals one through the old covariance from the same generator
    a, b = rig_with(scene, noise, seed=3), np.random.default_rng(np.random.SeedSequence(3).spawn(2)[1])
    for u in MOVES * 3:
        u = quantise_odometry(u)                  # the command as the wire carries it
        want = np.round((u + b.multivariate_normal(np.zeros(3), old_covariance(noise, u))) * 1e6) / 1e6
        assert np.array_equal(a.drive(u), want)
