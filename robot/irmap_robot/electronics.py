"""The sensor's signal chain: gain, offset, rails, per-sample noise, A/D, averaging.

For a two-way return ``power`` (the beam-weighted mean of f(i) / d**2, in 1/m**2) each sample is

    v = clip(gain_v_m2 * power + offset_v + noise, floor_v, saturation_v)

then converted by an ``adc_bits`` A/D over [adc_min_v, adc_max_v]; a table position records the
mean (and standard deviation) of ``samples_per_position`` converted samples, as the papers' rig
does. The offset is negative: the output stage subtracts the dark level and rests on the 0 V
rail, so with the emitter off (or a target out of range) the reading is essentially zero, as
paper A reports, and the sensitivity setting fixes where weak returns vanish.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Electronics"]

_CHUNK_SAMPLES = 16384       # samples converted together by Electronics.read


@dataclass(frozen=True)
class Electronics:
    """The signal chain's constants, from ``configs/sensor.yaml`` (none defaulted here)."""

    gain_v_m2: float
    offset_v: float
    saturation_v: float
    floor_v: float
    noise_sigma_v: float
    samples_per_position: int
    adc_bits: int
    adc_min_v: float
    adc_max_v: float

    def __post_init__(self):
        if not self.floor_v < self.saturation_v:
            raise ValueError("floor_v must be below saturation_v")
        if not self.adc_min_v < self.adc_max_v:
            raise ValueError("adc_min_v must be below adc_max_v")
        if self.samples_per_position < 1 or not 1 <= self.adc_bits <= 24:
            raise ValueError("samples_per_position must be >= 1 and adc_bits in 1..24")

    @property
    def lsb_v(self) -> float:
        """One A/D step in volts."""
        return (self.adc_max_v - self.adc_min_v) / (2 ** self.adc_bits - 1)

    def analog_v(self, power: np.ndarray) -> np.ndarray:
        """Noise-free output voltage for a return ``power`` (any shape)."""
        return np.clip(self.gain_v_m2 * np.asarray(power) + self.offset_v, self.floor_v, self.saturation_v)

    def quantise(self, v: np.ndarray) -> np.ndarray:
        """What the A/D reports for voltages ``v`` (any shape), in volts."""
        top = 2 ** self.adc_bits - 1
        code = np.clip(np.rint((v - self.adc_min_v) / self.lsb_v), 0, top)
        return self.adc_min_v + code * self.lsb_v

    def read(self, power: np.ndarray, rng: np.random.Generator,
             samples: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation of ``samples`` noisy converted readings per element.

        power : (...) two-way return; returns two arrays of the same shape, in volts. With
        one sample the standard deviation is 0.

        The elements are read in order, a chunk of about _CHUNK_SAMPLES samples at a time (the
        samples stay in cache): the noise is drawn in the same order as in one draw of shape
        ``power.shape + (samples,)``, and each element's mean and deviation are its own.
        """
        n = self.samples_per_position if samples is None else int(samples)
        if n < 1:
            raise ValueError("samples must be >= 1")
        power = np.asarray(power, dtype=float)
        flat = power.reshape(-1)
        mean, std = np.empty(flat.size), np.empty(flat.size)
        step = max(1, _CHUNK_SAMPLES // n)
        for lo in range(0, flat.size, step):
            b = slice(lo, lo + step)
            clean = self.gain_v_m2 * flat[b] + self.offset_v
            noise = rng.normal(0.0, self.noise_sigma_v, size=clean.shape + (n,))
            q = self.quantise(np.clip(clean[:, None] + noise, self.floor_v, self.saturation_v))
            mean[b] = q.mean(axis=-1)
            if n > 1:
                std[b] = q.std(axis=-1, ddof=1)
        mean = mean.reshape(power.shape)[()]
        return mean, std.reshape(power.shape)[()] if n > 1 else np.zeros_like(mean)
