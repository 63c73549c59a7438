"""Paper A (Aytaç & Barshan, IROS 2002): one sensor against reference scans.

Check saturation first. Unsaturated scans are compared with one reference per type, the
ones whose central intensities are nearest to the observed scan's (a sorted search, so the
cost does not grow with the number of references):

- least squares: the reference interpolated between the two whose central intensities
  bracket the observed one, aligned on the centre angle (max/dip, or centre of gravity);
  the smallest squared error wins; range by linear interpolation on the type's
  central-intensity-against-distance curve, azimuth from the centre angle;
- matched filter: cross-correlation with the nearest reference, normalised by the square
  root of its energy; the highest peak wins, its lag is the azimuth, and the range comes from
  the intensity at that azimuth on the curve.

Saturated scans are compared with every saturated reference; the best match gives the type
and its range (accuracy limited to the reference step). Several sensors are used jointly
(errors and correlations summed over sensors).
"""

from __future__ import annotations

import math

import numpy as np

from ..detection import TARGET_TYPES, UNDECIDED
from ..references import ReferenceLibrary
from .base import Estimate, scan_centre, shift, summarize_many

__all__ = ["LeastSquares", "MatchedFilter"]


class LeastSquares:
    """Least squares against interpolated references; ``variant`` is "maxdip" or "cog"."""

    def __init__(self, variant: str = "maxdip"):
        if variant not in ("maxdip", "cog"):
            raise ValueError(f"variant must be maxdip or cog, got {variant!r}")
        self.variant = variant
        self.name = f"ls-{variant}"

    def _centred(self, lib: ReferenceLibrary, kind: str) -> np.ndarray:
        """The type's reference scans each moved so that its centre lies at 0 (cached)."""
        key = (self.name, "centred", kind)
        if key not in lib.derived:
            r = lib[kind]
            centres = r.cog_rad if self.variant == "cog" else r.centre_rad
            lib.derived[key] = np.stack([shift(lib.angles_rad, sc, -c) for sc, c in zip(r.scans, centres)])
        return lib.derived[key]

    def estimate(self, lib: ReferenceLibrary, angles: np.ndarray, scan: np.ndarray, summary=None) -> Estimate:
        theta, level, _ = scan_centre(angles, scan, lib.noise_v, self.variant, summary)
        saturated = level >= lib.saturation_v - lib.saturation_tol_v
        curve = "cog" if self.variant == "cog" else "central"
        errors, ranges, azimuths = np.full(4, np.inf), np.full(4, np.nan), np.full(4, np.nan)
        for k, kind in enumerate(TARGET_TYPES):
            r = lib[kind]
            centres = r.cog_rad if self.variant == "cog" else r.centre_rad
            if saturated:
                cands = np.nonzero(r.saturated)[0]
                if cands.size == 0:
                    continue
                # all saturated references at once, each centred on 0, against the centred scan
                centred = shift(angles, scan, -theta)
                errs = np.sum((centred[None] - self._centred(lib, kind)[cands]) ** 2, axis=(1, 2))
                best = int(np.argmin(errs))
                errors[k], ranges[k] = errs[best], r.range_m[cands[best]]
                azimuths[k] = theta - centres[cands[best]]
                continue
            lo, hi, t = lib.bracket(kind, level, curve)
            ref = lib.blend(kind, lo, hi, t)
            tc = min(max(t, 0.0), 1.0)
            centre = (1 - tc) * centres[lo] + tc * centres[hi]
            errors[k] = np.sum((scan - shift(angles, ref, theta - centre)) ** 2)
            ranges[k] = lib.range_from_central(kind, level, curve)
            azimuths[k] = theta - centre
        k = int(np.argmin(errors))
        if not np.isfinite(errors[k]):                 # saturated, and no saturated reference
            return Estimate(UNDECIDED, math.nan, theta, None, saturated)
        scores = -errors / max(float(errors[k]), 1e-12)
        return Estimate(TARGET_TYPES[k], float(ranges[k]), float(azimuths[k]), scores, saturated)


class MatchedFilter:
    """Cross-correlation with the nearest reference of each type."""

    name = "matched"

    def _spectra_of(self, lib: ReferenceLibrary, kind: str, idx: np.ndarray, n: int):
        """Conjugate spectra ``(m, s, f)`` and sqrt(energy) ``(m,)`` of references ``idx``
        (computed once per library, grid and type)."""
        key = ("matched", "spectra", kind, n)
        if key not in lib.derived:
            refs = lib[kind].scans
            lib.derived[key] = (np.conj(np.fft.rfft(refs, n, axis=-1)), np.sqrt(np.sum(refs ** 2, axis=(1, 2))))
        conj, energy = lib.derived[key]
        return conj[idx], energy[idx]

    def estimate(self, lib: ReferenceLibrary, angles: np.ndarray, scan: np.ndarray, summary=None) -> Estimate:
        return self.estimate_many(lib, angles, scan[None], None if summary is None else [summary])[0]

    def estimate_many(self, lib: ReferenceLibrary, angles: np.ndarray, scans: np.ndarray,
                      summaries=None) -> list[Estimate]:
        """All scans at once: one FFT of every scan, one inverse FFT per type for the
        unsaturated ones; saturated scans go through every saturated reference."""
        summaries = summaries or summarize_many(angles, scans, lib.noise_v)
        step = float(np.median(np.diff(angles)))
        n_scans, _, p = scans.shape
        n = 1 << int(np.ceil(np.log2(2 * p)))
        spec = np.fft.rfft(scans, n, axis=-1)                                  # (N, s, f)
        centres = [scan_centre(angles, s, lib.noise_v, summary=m) for s, m in zip(scans, summaries)]
        levels = np.array([c[1] for c in centres])
        saturated = levels >= lib.saturation_v - lib.saturation_tol_v
        peaks = np.full((n_scans, 4), -np.inf)
        lags = np.zeros((n_scans, 4))
        ranges = np.full((n_scans, 4), np.nan)
        live = np.nonzero(~saturated)[0]
        for k, kind in enumerate(TARGET_TYPES):
            r = lib[kind]
            if live.size:
                near = np.array([lib.nearest(kind, levels[i]) for i in live])
                conj, energy = self._spectra_of(lib, kind, near, n)             # (m, s, f), (m,)
                corr = np.fft.irfft(np.einsum("msf,msf->mf", spec[live], conj), n)
                corr = np.concatenate([corr[:, -(p - 1):], corr[:, :p]], axis=1) / np.maximum(energy, 1e-12)[:, None]
                best = np.argmax(corr, axis=1)
                peaks[live, k] = corr[np.arange(live.size), best]
                lags[live, k] = [b - (p - 1) + _vertex(c, b) for c, b in zip(corr, best)]
            for i in np.nonzero(saturated)[0]:
                cands = np.nonzero(r.saturated)[0]
                if cands.size == 0:
                    continue
                conj, energy = self._spectra_of(lib, kind, cands, n)
                corr = np.fft.irfft(np.einsum("sf,msf->mf", spec[i], conj), n)
                corr = np.concatenate([corr[:, -(p - 1):], corr[:, :p]], axis=1) / np.maximum(energy, 1e-12)[:, None]
                m, j = np.unravel_index(int(np.argmax(corr)), corr.shape)
                peaks[i, k], lags[i, k] = corr[m, j], j - (p - 1) + _vertex(corr[m], j)
                ranges[i, k] = r.range_m[cands[m]]
        out = []
        for i in range(n_scans):
            k = int(np.argmax(peaks[i]))
            if not np.isfinite(peaks[i, k]):
                out.append(Estimate(UNDECIDED, math.nan, math.nan, None, bool(saturated[i])))
                continue
            kind = TARGET_TYPES[k]
            azimuth = lags[i, k] * step
            range_m = ranges[i, k]
            if not saturated[i]:
                if scans.shape[1] == 1:     # the paper: the intensity at the azimuth estimate
                    at = float(np.interp(azimuth, angles, scans[i, 0]))
                else:                       # a pair reads its centre off both sensors
                    at = levels[i]
                range_m = lib.range_from_central(kind, at)
            out.append(Estimate(kind, float(range_m), float(azimuth), peaks[i] / max(float(peaks[i, k]), 1e-12),
                                bool(saturated[i])))
        return out


def _vertex(y: np.ndarray, i: int) -> float:
    """Offset of the parabola's vertex through y[i-1], y[i], y[i+1] from i (0 at the ends)."""
    if 0 < i < y.size - 1:
        a, b, c = y[i - 1], y[i], y[i + 1]
        den = a - 2 * b + c
        if den < 0:
            return float(0.5 * (a - c) / den)
    return 0.0
