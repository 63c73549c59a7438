"""The rig as irmap drives it: a mobile base that reports odometry, and a turntable that scans.

Two implementations share the small :class:`Rig` interface: :class:`SimulatedRig` here (the
physics simulator in a world) and the serial driver for the real rig (``irmap_robot.driver``),
which speaks the wire protocol of ``docs/protocol.md``. Whatever crosses the interface is
quantised as the wire carries it, so the simulated rig and the rig emulated over a serial
line give the same numbers:

- table angles: whole millidegrees (``scan(start_mdeg, step_mdeg, count)``);
- readings: whole millivolts (mean and standard deviation of each position's samples);
- odometry, and the drive commands: whole micrometres and microradians.

Frames: the robot's pose is ``(x_m, y_m, heading_rad)`` in the world frame; an odometry
increment ``(dx_m, dy_m, dtheta_rad)`` is in the robot's frame at the start of the move; the
turntable's axis sits at ``table_offset_m = (forward, left)`` in the robot's frame, table
angles counter-clockwise from the robot's heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .geometry import compose, wrap
from .sensor import SensorConfig
from .simulator import ScanReading, Simulator
from .world import World

__all__ = ["Rig", "RigInfo", "OdometryNoise", "SimulatedRig", "scan_angles_rad",
           "quantise_odometry", "quantise_reading"]


@dataclass(frozen=True)
class RigInfo:
    """What a rig says about itself. n_sensors: 1 or 2; separation_m: between the sensors of a
    pair; table_offset_m: the table's axis in the robot frame (forward, left)."""

    name: str
    version: str
    n_sensors: int
    separation_m: float
    table_offset_m: tuple[float, float]


class Rig(Protocol):
    """What a mapping session needs from a robot."""

    info: RigInfo

    def drive(self, u) -> np.ndarray:
        """Drive the increment ``u = (dx_m, dy_m, dtheta_rad)`` (robot frame) and return what
        the odometry measured, shape (3,)."""

    def scan(self, start_mdeg: int, step_mdeg: int, count: int) -> ScanReading:
        """Step the table through ``start + k * step`` (k < count) and read every sensor."""

    def close(self) -> None:
        """Release the rig."""


def scan_angles_rad(start_mdeg: int, step_mdeg: int, count: int) -> np.ndarray:
    """The commanded table angles (count,) of a scan."""
    return np.radians((int(start_mdeg) + int(step_mdeg) * np.arange(int(count))) / 1000.0)


def quantise_reading(v: np.ndarray) -> np.ndarray:
    """Volts to whole millivolts and back, as the wire carries readings."""
    return np.round(np.asarray(v, dtype=float) * 1000.0) / 1000.0


def quantise_odometry(u) -> np.ndarray:
    """An odometry increment to whole micrometres and microradians, as the wire carries it."""
    return np.round(np.asarray(u, dtype=float) * 1e6) / 1e6


@dataclass(frozen=True)
class OdometryNoise:
    """Odometry errors, zero-mean Gaussian and independent per axis, for one move of length
    ``d = hypot(dx_m, dy_m)`` and turn ``dtheta_rad`` (robot frame at the start of the move):

    - sigma_forward = forward_fraction * d + forward_m_per_rad * |dtheta| + forward_const_m
    - sigma_lateral = lateral_fraction * d + lateral_const_m
    - sigma_heading = heading_per_rad * |dtheta| + heading_per_m * d + heading_const_rad

    The per-axis form ``a * d + b`` with the two cross terms of the standard odometry motion
    model (the heading's error grows with the distance driven, the forward error with the
    turn made). The constant terms are a per-move jitter however short the move (a zero move
    still has them); with all four defaults at 0 this is the proportional model that came
    before, number for number.

    The model is per move, so its numbers hold for the moves a session makes: a distance
    ``d`` driven as n equal moves has forward variance ``n * (forward_fraction * d / n +
    forward_const_m) ** 2`` (before the heading errors turn into lateral ones), the
    proportional part shrinking as 1/n and the constant part growing as n.
    """

    forward_fraction: float
    lateral_fraction: float
    heading_per_rad: float
    heading_per_m: float
    forward_const_m: float = 0.0
    lateral_const_m: float = 0.0
    heading_const_rad: float = 0.0
    forward_m_per_rad: float = 0.0

    def __post_init__(self):
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"OdometryNoise.{name}: expected a finite value >= 0, got {value!r}")

    def sigmas(self, u) -> np.ndarray:
        """(3,) standard deviations (forward m, lateral m, heading rad) for the move ``u``."""
        d, turn = math.hypot(u[0], u[1]), abs(u[2])
        # the terms are added in this order so that zero new terms leave the old sums bit for bit
        return np.array([self.forward_fraction * d + self.forward_m_per_rad * turn + self.forward_const_m,
                         self.lateral_fraction * d + self.lateral_const_m,
                         self.heading_per_rad * turn + self.heading_per_m * d + self.heading_const_rad])

    def covariance(self, u) -> np.ndarray:
        """(3, 3) covariance of the odometry's error for the move ``u`` (robot frame at the
        start of the move); diagonal, each standard deviation floored at 1e-9."""
        return np.diag(np.maximum(self.sigmas(u), 1e-9) ** 2)

    @classmethod
    def from_section(cls, o) -> "OdometryNoise":
        """The model of a config's ``odometry:`` section (an :class:`irmap_robot.config.Section`).

        Required: ``forward_percent``, ``lateral_percent`` (of the distance driven),
        ``heading_percent_of_turn``, ``heading_deg_per_m`` (heading per metre driven).
        Optional, 0 by default: ``forward_const_mm``, ``lateral_const_mm``,
        ``heading_const_deg`` (per move, however short) and ``forward_mm_per_deg_of_turn``.
        Each has a physical maximum (percents 100, constants 1 m and 90 deg, 90 deg per metre,
        10 mm per degree of turn), so an absurd value is refused with its key named.
        """
        out = cls(o.number("forward_percent", minimum=0.0, maximum=100.0) / 100.0,
                  o.number("lateral_percent", minimum=0.0, maximum=100.0) / 100.0,
                  o.number("heading_percent_of_turn", minimum=0.0, maximum=100.0) / 100.0,
                  math.radians(o.number("heading_deg_per_m", minimum=0.0, maximum=90.0)),
                  forward_const_m=o.number("forward_const_mm", 0.0, minimum=0.0, maximum=1000.0) / 1000.0,
                  lateral_const_m=o.number("lateral_const_mm", 0.0, minimum=0.0, maximum=1000.0) / 1000.0,
                  heading_const_rad=math.radians(o.number("heading_const_deg", 0.0, minimum=0.0, maximum=90.0)),
                  forward_m_per_rad=math.degrees(o.number("forward_mm_per_deg_of_turn", 0.0, minimum=0.0,
                                                           maximum=10.0)) / 1000.0)
        o.done()
        return out


class SimulatedRig:
    """The physics simulator on a robot that drives exactly what it is told, while its odometry
    reports each move with errors (the inverse view of wheel slip: the estimate drifts, the
    truth follows the plan).

    Parameters
    ----------
    world, sensor : the scene and the sensor model
    n_sensors : 1 or 2
    start_pose : (3,) the robot's true starting pose
    table_offset_m : (forward, left) of the table's axis on the robot
    odometry : its error model
    seed : seeds the scan noise and the odometry errors (independent streams)
    """

    def __init__(self, world: World, sensor: SensorConfig, n_sensors: int, start_pose,
                 table_offset_m, odometry: OdometryNoise, seed: int):
        scan_seq, odo_seq = np.random.SeedSequence(seed).spawn(2)
        self.simulator = Simulator(sensor, world, n_sensors, rng=np.random.default_rng(scan_seq))
        self.odometry = odometry
        self._odo_rng = np.random.default_rng(odo_seq)
        self.true_pose = np.asarray(start_pose, dtype=float).copy()
        self.info = RigInfo("simulated", "1", n_sensors, float(sensor.separation_m),
                            (float(table_offset_m[0]), float(table_offset_m[1])))

    def table_pose(self, pose=None) -> np.ndarray:
        """The table axis' pose in the world for a robot pose (the true one by default)."""
        return compose(self.true_pose if pose is None else pose, (*self.info.table_offset_m, 0.0))

    def drive(self, u) -> np.ndarray:
        u = quantise_odometry(u)                  # the command as the wire carries it, too
        self.true_pose = compose(self.true_pose, u)
        noise = self._odo_rng.multivariate_normal(np.zeros(3), self.odometry.covariance(u))
        return quantise_odometry(u + noise)

    def scan(self, start_mdeg: int, step_mdeg: int, count: int) -> ScanReading:
        angles = scan_angles_rad(start_mdeg, step_mdeg, count)
        r = self.simulator.scan(angles, self.table_pose())
        return ScanReading(angles, quantise_reading(r.intensity_v), quantise_reading(r.intensity_std_v))

    def close(self) -> None:
        pass
