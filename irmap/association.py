"""Data association: which landmark each detection of one scan is, decided jointly.

Gates are squared Mahalanobis distances (chi-square values, 2 degrees of freedom), given
either as a value or as the probability that a true sighting falls inside.

One scan's detections are assigned together (global nearest neighbour: the Hungarian method,
scipy's ``linear_sum_assignment``) so that no two detections of a scan share a landmark: a
scan sees each landmark once. A detection left without a landmark becomes a new landmark if
it is outside the wider "new" gate of every compatible landmark that no other detection of
the scan took, and is left unused in between (too close to a landmark to be new, too far to
be it).

>>> import numpy as np
>>> d2 = np.array([[1.0, 30.0], [2.0, 40.0]])      # two detections, both nearest landmark 0
>>> assign(d2, gate=9.21, new_gate=18.4)           # the first has it: the second is another
([0, None], ['matched', 'new'])
>>> assign(np.array([[1.0, 30.0], [2.0, 12.0]]), gate=9.21, new_gate=18.4)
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


def assign(d2: np.ndarray, gate: float, new_gate: float, log_det: np.ndarray | None = None,
           min_probability: float | None = None) -> tuple[list[int | None], list[str]]:
    """Joint assignment of one scan's detections to landmarks.

    d2 : (n_detections, n_landmarks) squared Mahalanobis distances, ``inf`` where a pair is
    incompatible; log_det : the same shape, ln |S| of each pair's innovation covariance (None:
    all alike). Returns, per detection, the landmark's column (or None) and what it is:
    ``"matched"``, ``"new"`` (outside the ``new_gate`` of every landmark that no other
    detection was matched to), ``"ambiguous"`` or ``"unused"``.

    Only pairs inside ``gate`` can be matched, each landmark takes at most one detection, and
    as many detections are matched as can be; among such assignments the one of the least sum
    of d2 + ln |S| is taken, the pairs' negative log-likelihoods: by d2 alone, a broad new
    landmark would win the sightings of a settled one beside it.

    With ``min_probability``, a matched pair is "ambiguous" (its column is returned, but it
    should not be fused) when its likelihood, exp(-(d2 + ln |S|) / 2), is less than that share
    of the sum over its detection's gated pairs with landmarks no other detection took (the
    landmarks it might be): far sightings of points closer together than the sensor resolves
    are set aside rather than pulling neighbours into one.
    """
    d2 = np.asarray(d2, dtype=float)
    n, m = d2.shape
    cols: list[int | None] = [None] * n
    ambiguous = set()
    ok = d2 <= gate
    rows = np.flatnonzero(ok.any(axis=1))
    if rows.size:
        # only the rows and columns with a gated pair take part
        cands = np.flatnonzero(ok[rows].any(axis=0))
        ok = ok[rows][:, cands]
        nll = d2[rows][:, cands]
        if log_det is not None:
            nll = nll + np.asarray(log_det, dtype=float)[rows][:, cands]
        k, mc = ok.shape
        if (ok.sum(axis=1) == 1).all() and (ok.sum(axis=0) == 1).all():
            # each detection gates with one landmark and each landmark with one detection: the
            # assignment is those pairs, and none of them is ambiguous (its likelihood is all
            # of its detection's)
            j_of = np.argmax(ok, axis=1).tolist()
            for i, j in zip(rows.tolist(), j_of):
                cols[i] = int(cands[j])
            return _kinds(d2, cols, set(), new_gate)
        gated = nll[ok]
        best = gated.min()
        # leaving a detection unmatched must cost more than any rearrangement of the others can
        # save (each of k pairs moves by at most the spread), so the most pairs are made
        unmatched = k * (gated.max() - best) + 1.0
        cost = np.full((k, mc + k), 10 * unmatched)
        cost[:, :mc] = np.where(ok, nll - best, 10 * unmatched)
        cost[:, mc:].flat[::k + 1] = unmatched
        r, c = linear_sum_assignment(cost)
        okl, rowl, candl = ok.tolist(), rows.tolist(), cands.tolist()
        pairs = [(i, j) for i, j in zip(r.tolist(), c.tolist()) if j < mc and okl[i][j]]
        for i, j in pairs:
            cols[rowl[i]] = candl[j]
        if min_probability is not None and pairs:
            # the landmarks a detection might be: those it gates with that no other detection took
            owner = np.full(mc, -1)
            owner[[j for _, j in pairs]] = [i for i, _ in pairs]
            mine = ok & ((owner < 0)[None, :] | (owner[None, :] == np.arange(k)[:, None]))
            # each row's likelihoods over its own best, so nothing underflows
            # (a row whose landmarks were all taken by others has none: it is in no pair)
            lo = nll.min(axis=1, keepdims=True, initial=np.inf, where=mine)
            with np.errstate(over="ignore", invalid="ignore"):
                w = np.where(mine, np.exp(-0.5 * (nll - lo)), 0.0)
            total = w.sum(axis=1)
            ambiguous = {rowl[i] for i, j in pairs if w[i, j] < min_probability * total[i]}
    return _kinds(d2, cols, ambiguous, new_gate)


def _kinds(d2: np.ndarray, cols: list[int | None], ambiguous: set, new_gate: float) -> tuple[list[int | None], list[str]]:
    """:func:`assign`'s answer from its assignment ``cols`` and the ``ambiguous`` rows."""
    n, m = d2.shape
    # a landmark another detection of this scan took (and is fused into) is not this one (a scan
    # sees it once): only the others can keep a detection from being new
    taken = [j for i, j in enumerate(cols) if j is not None and i not in ambiguous]
    if taken:
        free = d2.copy()
        free[:, taken] = np.inf
        nearest = free.min(axis=1).tolist()
    else:
        nearest = d2.min(axis=1).tolist() if m else [math.inf] * n
    kinds = [("ambiguous" if i in ambiguous else "matched") if j is not None
             else ("unused" if nearest[i] <= new_gate else "new") for i, j in enumerate(cols)]
    return cols, kinds
