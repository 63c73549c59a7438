"""Target differentiation and localisation: the papers' methods and irmap's own.

>>> from irmap.classify import METHODS
>>> METHODS
('rules', 'ls-maxdip', 'ls-cog', 'matched', 'best')

``Classifier(refs, method).classify(dataset)`` returns one :class:`~irmap.detection.Detection`
per scan, each with a posterior over the four types and a (range, azimuth) covariance from
the method's calibration on the references.
"""

from __future__ import annotations

import math

import numpy as np

from ..dataset import DatasetError, ScanSet
from ..detection import TARGET_TYPES, UNDECIDED, Detection
from ..references import ReferenceLibrary
from .base import Estimate, estimate_many
from .best import TemplateFit
from .calibration import Calibration, calibrate, to_detection
from .paper_a import LeastSquares, MatchedFilter
from .paper_b import Rules, RuleThresholds

__all__ = ["METHODS", "Classifier", "make_method", "RuleThresholds"]

METHODS = ("rules", "ls-maxdip", "ls-cog", "matched", "best")
_MIN_POSITIONS = 16
# ``best``'s prior on a scan's gain relative to its references (TemplateFit.gain_sigma), chosen
# on seeds 10-14 of the four protocols (docs/classification.md)
BEST_GAIN_SIGMA = 0.01


def make_method(name: str, **options):
    if name == "rules":
        return Rules(options.get("thresholds", "learned"))
    if name == "ls-maxdip":
        return LeastSquares("maxdip")
    if name == "ls-cog":
        return LeastSquares("cog")
    if name == "matched":
        return MatchedFilter()
    if name == "best":
        return TemplateFit(gain_sigma=BEST_GAIN_SIGMA, batched=True)
    raise ValueError(f"unknown method {name!r}; expected one of {', '.join(METHODS)}")


class Classifier:
    """One method with its reference library and calibration.

    Parameters
    ----------
    refs : reference dataset (or a library built from one)
    method : one of ``METHODS``
    calibrated : learn posteriors and covariances from the references (leave-one-out);
        otherwise use broad defaults
    """

    def __init__(self, refs: ScanSet | ReferenceLibrary, method: str, calibrated: bool = True, **options):
        self.library = refs if isinstance(refs, ReferenceLibrary) else ReferenceLibrary(refs)
        self.method = make_method(method, **options)
        if method == "rules" and self.library.n_sensors != 2:
            raise DatasetError("the rules method needs two-sensor references and scans")
        self.calibration = calibrate(self.method, self.library) if calibrated else Calibration.uncalibrated(self.library)
        # a scan whose every reading stays within 10 noise sigmas of nothing shows nothing (noise
        # from the references; without noise, a tenth of the dimmest reference's centre)
        dimmest = min(float(self.library[t].central_v.min()) for t in TARGET_TYPES)
        self.floor_v = 10 * self.library.noise_v if self.library.noise_v > 0 else 0.1 * dimmest

    def classify_scan(self, angles_rad: np.ndarray, scan: np.ndarray) -> Detection:
        """One scan ``(n_sensors, p)`` on the grid ``angles_rad``."""
        lib = self.library.on_grid(angles_rad)
        scan = np.asarray(scan, float)
        est = self.method.estimate(lib, np.asarray(angles_rad, float), scan)
        return to_detection(self._screen(est, scan), self.calibration)

    def classify(self, scans: ScanSet) -> list[Detection]:
        self.check(scans)
        lib = self.library.on_grid(scans.scan_angle_rad)
        a = scans.scan_angle_rad
        batch = getattr(self.method, "estimate_many", None)
        estimates = batch(lib, a, scans.intensity_v) if batch else estimate_many(self.method, lib, a, scans.intensity_v)
        return [to_detection(self._screen(e, s), self.calibration) for e, s in zip(estimates, scans.intensity_v)]

    def _screen(self, est: Estimate, scan: np.ndarray) -> Estimate:
        """Nothing in view, or nothing that fits: undecided, not guessed."""
        if float(np.max(scan)) < self.floor_v or est.type not in TARGET_TYPES or not math.isfinite(est.range_m):
            return Estimate(UNDECIDED, math.nan, est.azimuth_rad if math.isfinite(est.azimuth_rad) else math.nan)
        return est

    def check(self, scans: ScanSet) -> None:
        """Refuse scans this library cannot judge, with the reason."""
        where = scans.source or scans.meta.get("protocol") or "dataset"
        if scans.n_sensors != self.library.n_sensors:
            raise DatasetError(f"{where}: {scans.n_sensors}-sensor scans, but the references have "
                               f"{self.library.n_sensors} sensor(s)")
        a, r = scans.scan_angle_rad, self.library.angles_rad
        if a.size < _MIN_POSITIONS:
            raise DatasetError(f"{where}: scans of {a.size} positions are too short (at least {_MIN_POSITIONS})")
        overlap = max(0.0, min(a[-1], r[-1]) - max(a[0], r[0]))
        if overlap < 0.5 * (a[-1] - a[0]):
            raise DatasetError(f"{where}: the scan grid {math.degrees(a[0]):.1f}..{math.degrees(a[-1]):.1f} deg "
                               f"does not match the references' {math.degrees(r[0]):.1f}..{math.degrees(r[-1]):.1f} deg")
