"""Posteriors and covariances for any method, learned from the reference set alone.

Leave-one-out: each reference scan (up to ``per_type`` of each type, evenly spread over
range) is classified with a library that lacks it. From those answers:

- score methods get a softmax temperature ``beta`` that maximises the log-likelihood of the
  true types: posterior = softmax(beta * scores);
- decision-only methods (the rules) get the leave-one-out confusion matrix: posterior =
  P(true type | decided type), with one pseudo-count per cell;
- every method gets, per decided type, the mean squared range and azimuth errors, as a
  diagonal (range, azimuth) covariance. Leaving a reference out doubles the gap the method
  must bridge, so these are conservative.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from irmap_robot.geometry import wrap
from ..detection import TARGET_TYPES, UNDECIDED, Detection
from ..references import ReferenceLibrary
from .base import Estimate

__all__ = ["Calibration", "calibrate", "to_detection"]

_RANGE_FLOOR_M = 0.001
_AZIMUTH_FLOOR_RAD = math.radians(0.1)


@dataclass(frozen=True)
class Calibration:
    beta: float
    confusion: np.ndarray          # (4, 4) counts, rows true, columns decided, plus one each
    range_var_m2: np.ndarray       # (4,) per decided type
    azimuth_var_rad2: np.ndarray   # (4,)

    @classmethod
    def uncalibrated(cls, lib: ReferenceLibrary) -> "Calibration":
        step = lib.range_step_m()
        return cls(10.0, np.ones((4, 4)) + 9 * np.eye(4), np.full(4, step ** 2 / 12 + _RANGE_FLOOR_M ** 2),
                   np.full(4, math.radians(1.0) ** 2))


def calibrate(method, lib: ReferenceLibrary, per_type: int = 8) -> Calibration:
    answers: list[tuple[int, Estimate, float]] = []
    for k, kind in enumerate(TARGET_TYPES):
        r = lib[kind]
        n = r.range_m.size
        if n < 3:
            continue
        for j in np.unique(np.linspace(1, n - 2, min(per_type, n - 2)).round().astype(int)):
            est = method.estimate(lib.without(kind, int(j)), lib.angles_rad, r.scans[j])
            answers.append((k, est, float(r.range_m[j])))
    if not answers:
        return Calibration.uncalibrated(lib)
    confusion = np.ones((4, 4))
    range_sq = [[] for _ in range(4)]
    az_sq = [[] for _ in range(4)]
    for k, est, true_range in answers:
        if est.type in TARGET_TYPES:
            d = TARGET_TYPES.index(est.type)
            confusion[k, d] += 1
            if math.isfinite(est.range_m):
                range_sq[d].append((est.range_m - true_range) ** 2)
            az_sq[d].append(est.azimuth_rad ** 2)        # references lie at azimuth 0
    beta = 10.0
    scored = [(k, e.scores) for k, e, _ in answers if e.scores is not None]
    if scored:
        grid = np.logspace(-1, 4, 51)
        ll = [sum(_log_softmax(b * s)[k] for k, s in scored) for b in grid]
        beta = float(grid[int(np.argmax(ll))])
    step_var = lib.range_step_m() ** 2 / 12
    rv = np.array([np.mean(x) if x else step_var for x in range_sq]) + _RANGE_FLOOR_M ** 2
    av = np.array([np.mean(x) if x else math.radians(1.0) ** 2 for x in az_sq]) + _AZIMUTH_FLOOR_RAD ** 2
    return Calibration(beta, confusion, rv, av)


def _log_softmax(x: np.ndarray) -> np.ndarray:
    x = np.where(np.isfinite(x), x, -1e300)
    m = x.max()
    return x - m - math.log(np.exp(x - m).sum())


def to_detection(est: Estimate, cal: Calibration) -> Detection:
    if est.type not in TARGET_TYPES:
        post = np.full(4, 0.25)
        cov = np.diag([np.inf, float(cal.azimuth_var_rad2.max())])
        return Detection(UNDECIDED, est.range_m, est.azimuth_rad, post, cov)
    d = TARGET_TYPES.index(est.type)
    est = Estimate(est.type, est.range_m, wrap(est.azimuth_rad), est.scores, est.saturated)
    if est.scores is not None:
        post = np.exp(_log_softmax(cal.beta * est.scores))
    else:
        col = cal.confusion[:, d]
        post = col / col.sum()
    cov = np.diag([cal.range_var_m2[d], cal.azimuth_var_rad2[d]])
    return Detection(est.type, est.range_m, est.azimuth_rad, post, cov)
