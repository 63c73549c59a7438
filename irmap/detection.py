"""What a classifier reports for one target return."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from irmap_robot.world import TARGET_TYPES

__all__ = ["Detection", "TARGET_TYPES", "UNDECIDED"]

UNDECIDED = "undecided"


@dataclass(frozen=True)
class Detection:
    """A classified, located target return.

    type : one of ``TARGET_TYPES``, or ``"undecided"`` when the method cannot tell
    range_m : range from the table's axis (conventions of docs/formats.md); NaN if unknown
    azimuth_rad : direction, counter-clockwise, in the scan's frame
    posterior : (4,) probability of each of ``TARGET_TYPES``
    covariance : (2, 2) of (range_m, azimuth_rad), from the method's calibration
    """

    type: str
    range_m: float
    azimuth_rad: float
    posterior: np.ndarray = field(default_factory=lambda: np.full(4, 0.25))
    covariance: np.ndarray = field(default_factory=lambda: np.diag([1e-4, 1e-4]))

    @property
    def confidence(self) -> float:
        """Posterior probability of the reported type (0 when undecided)."""
        if self.type not in TARGET_TYPES:
            return 0.0
        return float(self.posterior[TARGET_TYPES.index(self.type)])

    def as_json(self) -> dict:
        """The CLI's record: type, range_cm, azimuth_deg, confidence (nulls when unknown)."""
        def num(x, scale):
            return None if not math.isfinite(x) else round(x * scale, 4)

        return {"type": self.type, "range_cm": num(self.range_m, 100.0),
                "azimuth_deg": num(self.azimuth_rad, 180.0 / math.pi), "confidence": round(self.confidence, 4)}
