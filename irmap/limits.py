"""The Cramér-Rao bound of range and azimuth: what a protocol's scans allow at best.

For one scan, the readings are independent Gaussians about the forward model's mean
``mu(x)``, with ``x`` the target's range and azimuth and the nuisances (gain, face
reflectivities, yaw, table offset, specular lobe). The Fisher information of the data is

    F = J^T diag(1 / var) J,    J = d mu / d x   (finite differences of the forward model)

and the nuisances, unknown but drawn from a known spread, add their prior's information
``1 / prior_var`` on the diagonal (the hybrid bound: range and azimuth deterministic,
nuisances random). The bound on the covariance of any unbiased estimator is ``inv(F + P)``;
range and azimuth are its first two diagonal entries. A nuisance that is fixed (off) is left
out of ``x``; one the data cannot see (a face the beam never meets) is held by its prior.

The per-position variance is the averaged sample noise, the A/D's quantisation (dithered by
that noise) and the table's positioning jitter through the scan's slope:

    var = (sigma_sample^2 + lsb^2 / 12) / n_samples + (d mu / d angle)^2 sigma_jitter^2

Only the mean carries information here: the jitter's variance also depends on the
parameters (through the slope), but an estimator cannot reasonably draw on that, so it is
left out (the bound is the one for an estimator that uses the mean).

A mean absolute error is compared with ``sqrt(2 / pi) * sigma`` (the mean absolute error of
an efficient unbiased estimator, Gaussian): :func:`expected_abs_error`.

The functions here are pure, on arrays; :func:`scan_bounds` takes the forward model as a
callable, so it works for any physics (``irmap.protocol.Lab.bound_model`` is the simulator's).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

__all__ = ["jacobian", "fisher_information", "bound_covariance", "reading_variance", "expected_abs_error",
           "scan_bounds", "BOUND_SCALE"]

BOUND_SCALE = math.sqrt(2.0 / math.pi)     # E|e| / sigma for a Gaussian error e


def jacobian(model: Callable[[np.ndarray], np.ndarray], x: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """Central finite differences ``(m, q)`` of ``model (m,) -> (q,)`` at ``x (m,)``, with
    ``steps (m,)`` (each parameter's half-step)."""
    x = np.asarray(x, float)
    cols = []
    for i, h in enumerate(np.asarray(steps, float)):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((np.asarray(model(x + e), float).ravel() - np.asarray(model(x - e), float).ravel()) / (2 * h))
    return np.stack(cols)


def fisher_information(jac: np.ndarray, variance: np.ndarray) -> np.ndarray:
    """``jac (m, q)``, the mean's derivatives at q independent readings of ``variance (q,)``:
    the Fisher information ``(m, m)``. Readings of zero or non-finite variance carry none."""
    var = np.asarray(variance, float).ravel()
    w = np.where(np.isfinite(var) & (var > 0), 1.0 / np.where(var > 0, var, 1.0), 0.0)
    return (jac * w) @ jac.T


def bound_covariance(fisher: np.ndarray, prior_var: np.ndarray) -> np.ndarray:
    """``inv(F + diag(1 / prior_var))``, ``(m, m)``; a prior variance of inf (a parameter
    with no prior, such as range) adds nothing. A parameter the data and its prior leave
    undetermined gets an infinite bound."""
    prior = np.asarray(prior_var, float)
    info = fisher + np.diag(np.where(np.isfinite(prior), 1.0 / np.maximum(prior, 1e-300), 0.0))
    scale = np.sqrt(np.maximum(np.diag(info), 1e-300))
    norm = info / np.outer(scale, scale)                     # better conditioned
    if np.linalg.cond(norm) > 1e14:
        return np.full_like(info, np.inf)
    return np.linalg.inv(norm) / np.outer(scale, scale)


def reading_variance(sample_sigma_v: float, lsb_v: float, n_samples: int, slope_v_rad: np.ndarray,
                     jitter_rad: float) -> np.ndarray:
    """Variance of one position's mean reading (see the module's docstring): ``slope_v_rad``
    the mean's derivative in table angle, any shape; the result has its shape."""
    return (sample_sigma_v ** 2 + lsb_v ** 2 / 12.0) / n_samples + (np.asarray(slope_v_rad) * jitter_rad) ** 2


def expected_abs_error(sigma: np.ndarray) -> np.ndarray:
    """The mean absolute error of an efficient unbiased estimator whose standard deviation
    is ``sigma``: ``sqrt(2 / pi) sigma``."""
    return BOUND_SCALE * np.asarray(sigma, float)


def scan_bounds(model: Callable[[np.ndarray], np.ndarray], x: np.ndarray, steps: np.ndarray,
                prior_var: np.ndarray, variance: np.ndarray) -> np.ndarray:
    """The bound's covariance ``(m, m)`` of one scan: ``model`` maps the parameters ``x (m,)``
    (range and azimuth first, then the nuisances) to the mean readings, ``variance`` the
    readings' variances (same size), ``prior_var (m,)`` (inf for range and azimuth)."""
    jac = jacobian(model, x, steps)
    return bound_covariance(fisher_information(jac, variance), prior_var)
