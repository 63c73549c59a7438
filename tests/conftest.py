"""Shared fixtures: the shipped configurations and one Lab for the whole session (its
maximum-range search is the slow part, and it is deterministic)."""

import dataclasses

import numpy as np
import pytest

from irmap.protocol import Lab, load_protocol_config
from irmap_robot.sensor import load_sensor_config
from irmap_robot.world import load_targets


@pytest.fixture(scope="session")
def sensor():
    return load_sensor_config()


@pytest.fixture(scope="session")
def targets():
    return load_targets()


@pytest.fixture(scope="session")
def lab(sensor, targets):
    return Lab(sensor, targets, load_protocol_config())


@pytest.fixture(scope="session")
def small_lab(sensor, targets):
    """Paper protocols with 3 scans per type, for tests of the protocol machinery."""
    p = dataclasses.replace(load_protocol_config(), a_per_type=3, b_per_type=3)
    return Lab(sensor, targets, p)


@pytest.fixture(scope="session")
def dual_grid():
    return np.radians(np.linspace(-60.0, 60.0, 801))


@pytest.fixture(scope="session")
def wide_grid():
    return np.radians(np.linspace(-120.0, 120.0, 1601))


@pytest.fixture(scope="session")
def protocol_sets(small_lab):
    """References of both rigs and small paper-A / paper-B test sets (seed 11)."""
    p = dataclasses.replace(small_lab.protocol, a_per_type=6, b_per_type=6)
    lab = Lab(small_lab.sensor, small_lab.targets, p)
    return {"refs-single": lab.references(1, 11), "refs-dual": lab.references(2, 11),
            "paper-a": lab.paper_a(11), "paper-b": lab.paper_b(11)}


@pytest.fixture(scope="session", autouse=True)
def cache(tmp_path_factory):
    """A reference cache for this test session only (built once, shared by every module;
    the user's own cache is never read or written)."""
    path = tmp_path_factory.getbasetemp() / "irmap-cache"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("IRMAP_CACHE", str(path))
        yield path
