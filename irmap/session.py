"""A mapping session: drive, scan, detect, map; one :class:`Step` per stop.

Step records are what the session log, the Rerun view and the summary read: they hold the
raw scan, the odometry, the detections and the map after the step, never anything the
viewers must recompute.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from irmap_robot.simulator import ScanReading

from .mapper import LandmarkEstimate

__all__ = ["Step", "MappedDetection"]


@dataclass(frozen=True)
class MappedDetection:
    """One detection of a scan and what the mapper made of it.

    type : a target type or "undecided"; range_m, azimuth_rad : from the table's axis, the
    azimuth counter-clockwise from the robot's heading; covariance : (2, 2) of (range_m,
    azimuth_rad); posterior : (4,) over ``TARGET_TYPES``; landmark : the id it was fused
    into, or None; position_m : (2,) where the detection puts the target's reference point
    (wall: the foot of the normal; cylinder: its centre) in the world frame, at the pose
    estimate before the update
    """

    type: str
    range_m: float
    azimuth_rad: float
    covariance: np.ndarray
    posterior: np.ndarray
    landmark: int | None
    position_m: np.ndarray


@dataclass(frozen=True)
class Step:
    """One stop of the robot.

    index : 0, 1, ...; time_s : session time at the scan
    odometry : (3,) the increment measured since the previous stop (robot frame)
    pose, pose_covariance : (3,), (3, 3) the estimate after this step's update (world frame)
    true_pose : (3,) when the truth is known (simulation), else None
    scan : the raw scan (table angles, intensities (n_sensors, p))
    detections : this scan's detections
    landmarks : the whole map after the step (tentative landmarks too: see ``confirmed``)
    nis : normalised innovation squared of each of this step's associations
    nees : the pose's normalised estimation error squared when the truth is known, else None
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
