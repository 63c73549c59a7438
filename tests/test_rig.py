"""The rig interface's simulated implementation: quantisation, driving, odometry noise."""

import math

import numpy as np
import pytest

from irmap_robot.geometry import compose
from irmap_robot.rig import OdometryNoise, SimulatedRig, scan_angles_rad
from irmap_robot.sensor import load_sensor_config
from irmap_robot.world import load_world
from irmap.configs import __file__ as _configs

ROOM = _configs.replace("__init__.py", "room.yaml")


@pytest.fixture(scope="module")
def rig_parts():
    return load_world(ROOM), load_sensor_config()


def test_compose_a_square_comes_home():
    pose = np.array([1.0, 2.0, 0.3])
    p = pose
    for _ in range(4):
        p = compose(p, (0.5, 0.0, math.pi / 2))
    assert np.allclose(p, pose, atol=1e-12)


def test_scan_angles_are_whole_millidegrees():
    a = scan_angles_rad(-180000, 300, 1200)
    assert a.size == 1200 and math.isclose(math.degrees(a[0]), -180.0) and math.isclose(math.degrees(a[-1]), 179.7)


def test_the_simulated_rig_reads_whole_millivolts_and_follows_the_plan(rig_parts):
    world, sensor = rig_parts
    noise = OdometryNoise(0.02, 0.01, 0.02, math.radians(1.0))
    rig = SimulatedRig(world, sensor, 2, (0.5, 0.5, 0.0), (0.05, 0.0), noise, seed=3)
    r = rig.scan(-60000, 150, 801)
    assert r.intensity_v.shape == (2, 801)
    assert np.allclose(r.intensity_v * 1000, np.round(r.intensity_v * 1000), atol=1e-9)
    odo = rig.drive((0.1, 0.0, 0.0))
    assert np.allclose(rig.true_pose, (0.6, 0.5, 0.0))
    assert not np.allclose(odo, (0.1, 0.0, 0.0)) and np.allclose(odo, (0.1, 0.0, 0.0), atol=0.02)


def test_odometry_errors_have_the_stated_covariance(rig_parts):
    world, sensor = rig_parts
    noise = OdometryNoise(0.05, 0.02, 0.1, 0.03)
    rig = SimulatedRig(world, sensor, 1, (0.5, 0.5, 0.0), (0.0, 0.0), noise, seed=1)
    u = np.array([0.2, 0.0, 0.5])
    err = np.array([rig.drive(u) - u for _ in range(4000)])
    want = np.sqrt(np.diag(noise.covariance(u)))
    assert np.allclose(err.std(axis=0), want, rtol=0.05)
    assert np.all(np.abs(err.mean(axis=0)) < 4 * want / math.sqrt(4000))


def test_same_seed_same_readings(rig_parts):
    world, sensor = rig_parts
    noise = OdometryNoise(0.02, 0.01, 0.02, 0.01)
    a = SimulatedRig(world, sensor, 2, (0.5, 0.5, 0.0), (0.05, 0.0), noise, seed=7)
    b = SimulatedRig(world, sensor, 2, (0.5, 0.5, 0.0), (0.05, 0.0), noise, seed=7)
    assert np.array_equal(a.scan(0, 300, 100).intensity_v, b.scan(0, 300, 100).intensity_v)
    assert np.array_equal(a.drive((0.1, 0, 0)), b.drive((0.1, 0, 0)))
