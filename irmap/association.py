"""Data association: which landmark each detection of one scan is, decided jointly.

Gates are squared Mahalanobis distances (chi-square values, 2 degrees of freedom), given
either as a value or as the probability that a true sighting falls inside.

One scan's detections are assigned together (global nearest neighbour: the Hungarian method,
scipy's ``linear_sum_assignment``) so that no two detections of a scan share a landmark: a
scan sees each landmark once. A detection inside the gate of no landmark left to it becomes
a new landmark if it is outside every compatible landmark's wider "new" gate, and is left
unused in between (too close to a landmark to be new, too far to be it).

>>> import numpy as np
>>> d2 = np.array([[1.0, 30.0], [2.0, 40.0]])      # two detections, both nearest landmark 0
>>> assign(d2, gate=9.21, new_gate=18.4)
([0, None], ['matched', 'unused'])
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.stats import chi2

__all__ = ["gate_value", "assign"]


def gate_value(probability: float | None = None, chi2_value: float | None = None, dof: int = 2) -> float:
    """A gate as a chi-square value: ``chi2_value`` itself, or the quantile of ``probability``."""
    if chi2_value is not None:
        if not (math.isfinite(chi2_value) and chi2_value > 0):
            raise ValueError(f"a chi-square gate must be a positive number, got {chi2_value!r}")
        return float(chi2_value)
    if probability is None or not (0.0 < probability < 1.0):
        raise ValueError(f"a gate probability must be in (0, 1), got {probability!r}")
    return float(chi2.ppf(probability, dof))


def assign(d2: np.ndarray, gate: float, new_gate: float, log_det: np.ndarray | None = None
           ) -> tuple[list[int | None], list[str]]:
    """Joint assignment of one scan's detections to landmarks.

    d2 : (n_detections, n_landmarks) squared Mahalanobis distances, ``inf`` where a pair is
    incompatible; log_det : the same shape, ln |S| of each pair's innovation covariance (None:
    all alike). Returns, per detection, the landmark's column (or None) and what it is:
    ``"matched"``, ``"new"`` (outside every landmark's ``new_gate``) or ``"unused"``.

    Only pairs inside ``gate`` can be matched, each landmark takes at most one detection, and
    as many detections are matched as can be; among such assignments the one of the least sum
    of d2 + ln |S| is taken, the pairs' negative log-likelihoods: by d2 alone, a broad new
    landmark would win the sightings of a settled one beside it.
    """
    d2 = np.asarray(d2, dtype=float)
    n, m = d2.shape
    cols: list[int | None] = [None] * n
    if m:
        inside = d2 <= gate
        rows_any = np.nonzero(inside.any(axis=1))[0]
        if rows_any.size:
            sub = d2[rows_any]
            nll = sub if log_det is None else sub + np.asarray(log_det, dtype=float)[rows_any]
            ok = sub <= gate
            spread = float(np.ptp(nll[ok])) if ok.any() else 0.0
            unmatched = spread + gate + 1.0                    # dearer than any gated pair
            cost = np.hstack([np.where(ok, nll - nll[ok].min(), 10 * unmatched),
                              np.full((len(rows_any), len(rows_any)), 10 * unmatched)])
            cost[:, m:][np.diag_indices(len(rows_any))] = unmatched
            r, c = linear_sum_assignment(cost)
            for i, j in zip(r, c):
                if j < m and ok[i, j]:
                    cols[int(rows_any[i])] = int(j)
    nearest = d2.min(axis=1) if m else np.full(n, np.inf)
    kinds = ["matched" if c is not None else ("unused" if nearest[i] <= new_gate else "new")
             for i, c in enumerate(cols)]
    return cols, kinds
