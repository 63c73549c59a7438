"""Emitter radiation and detector acceptance patterns, and the ray fan that integrates them.

A pattern gives the relative radiant intensity (emitter) or sensitivity (detector) at an angle
``psi_rad`` off the optical axis, 1 on the axis and 1/2 at the half-power angle:

- ``cos_power``: ``cos(psi)**m`` with ``m = ln(1/2) / ln(cos(half_power))`` (generalised
  Lambertian lobe; m = 1 is a Lambertian emitter);
- ``gaussian``: ``exp(-psi**2 / (2 sigma**2))`` with ``sigma = half_power / sqrt(2 ln 2)``.

The sensor's emitter and detector sit together and look the same way, so a ray leaving at
``psi`` comes back at ``psi``: the fan weight is the product of the two patterns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Pattern", "RayFan", "ray_fan"]

PATTERN_KINDS = ("cos_power", "gaussian")


@dataclass(frozen=True)
class Pattern:
    """An axially symmetric beam pattern (in the 2-D scan plane)."""

    kind: str
    half_power_angle_rad: float

    def __post_init__(self):
        if self.kind not in PATTERN_KINDS:
            raise ValueError(f"pattern kind must be one of {PATTERN_KINDS}, got {self.kind!r}")
        if not 0.0 < self.half_power_angle_rad < math.pi / 2:
            raise ValueError("half_power_angle_rad must lie in (0, pi/2)")

    @property
    def cos_exponent(self) -> float:
        """m of the cos**m lobe with this half-power angle."""
        return math.log(0.5) / math.log(math.cos(self.half_power_angle_rad))

    def gain(self, psi_rad: np.ndarray) -> np.ndarray:
        """Relative intensity at angles off axis. ``psi_rad : (...)`` -> same shape, in [0, 1]."""
        psi = np.asarray(psi_rad, dtype=float)
        if self.kind == "cos_power":
            c = np.clip(np.cos(psi), 0.0, None)
            return c ** self.cos_exponent
        sigma = self.half_power_angle_rad / math.sqrt(2.0 * math.log(2.0))
        return np.exp(-0.5 * (psi / sigma) ** 2)


@dataclass(frozen=True)
class RayFan:
    """Quadrature of the beam: ray offsets from the optical axis and their weights.

    offsets_rad : (n_rays,) angles off the sensor axis, counter-clockwise positive
    weights : (n_rays,) emitter gain x detector gain x ray spacing, normalised to sum to 1,
        so that a surface filling the beam returns the beam's mean of f(i) / d**2
    """

    offsets_rad: np.ndarray
    weights: np.ndarray


def ray_fan(emitter: Pattern, detector: Pattern, ray_step_rad: float, cutoff: float) -> RayFan:
    """Rays spaced ``ray_step_rad`` apart out to where the two-way pattern drops below ``cutoff``.

    The fan is symmetric about the axis and always holds the axial ray; trapezoid weights.
    """
    if ray_step_rad <= 0 or not 0 < cutoff < 1:
        raise ValueError("ray_step_rad must be > 0 and cutoff in (0, 1)")
    fine = np.linspace(0.0, math.pi / 2, 20001)
    two_way = emitter.gain(fine) * detector.gain(fine)
    beyond = np.nonzero(two_way < cutoff)[0]
    extent = fine[beyond[0]] if beyond.size else math.pi / 2
    n_half = max(1, math.ceil(extent / ray_step_rad))
    offsets = np.arange(-n_half, n_half + 1) * ray_step_rad
    weights = emitter.gain(offsets) * detector.gain(offsets) * ray_step_rad
    weights[[0, -1]] *= 0.5
    weights /= weights.sum()
    return RayFan(offsets_rad=offsets, weights=weights)
