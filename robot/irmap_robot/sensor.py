"""The sensor description: beam patterns, the ray fan, electronics and the table, from YAML.

``configs/sensor.yaml`` holds every constant, units in the key names (degrees, centimetres,
volts); :func:`load_sensor_config` turns it into a frozen :class:`SensorConfig` in SI units.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

from .beam import PATTERN_KINDS, Pattern, RayFan, ray_fan
from .config import Section, default_config_path, load_yaml
from .electronics import Electronics

__all__ = ["SensorConfig", "load_sensor_config", "sensor_config_from_section"]


@dataclass(frozen=True)
class SensorConfig:
    """Every constant comes from the YAML (``load_sensor_config``); none is defaulted here."""

    emitter: Pattern
    detector: Pattern
    ray_step_rad: float
    ray_cutoff: float
    electronics: Electronics
    separation_m: float
    jitter_rad: float
    source: str = ""

    @cached_property
    def fan(self) -> RayFan:
        return ray_fan(self.emitter, self.detector, self.ray_step_rad, self.ray_cutoff)

    def as_dict(self) -> dict:
        """The configuration in the YAML's units, for dataset and log metadata."""
        import math

        e = self.electronics
        return {
            "emitter": {"pattern": self.emitter.kind,
                        "half_power_angle_deg": math.degrees(self.emitter.half_power_angle_rad)},
            "detector": {"pattern": self.detector.kind,
                         "half_power_angle_deg": math.degrees(self.detector.half_power_angle_rad)},
            "rays": {"step_deg": math.degrees(self.ray_step_rad), "cutoff": self.ray_cutoff},
            "electronics": {k: getattr(e, k) for k in e.__dataclass_fields__},
            "turntable": {"separation_cm": self.separation_m * 100, "jitter_deg": math.degrees(self.jitter_rad)},
        }


def _pattern(s: Section) -> Pattern:
    p = Pattern(s.choice("pattern", PATTERN_KINDS),
                s.angle("half_power_angle_deg", minimum=0.0, maximum=89.0, exclusive_minimum=True))
    s.done()
    return p


def sensor_config_from_section(root: Section) -> SensorConfig:
    emitter = _pattern(root.section("emitter"))
    detector = _pattern(root.section("detector"))
    rays = root.section("rays")
    ray_step = rays.angle("step_deg", minimum=0.0, maximum=5.0, exclusive_minimum=True)
    cutoff = rays.number("cutoff", minimum=0.0, maximum=0.5, exclusive_minimum=True)
    rays.done()
    el = root.section("electronics")
    values = dict(
        gain_v_m2=el.number("gain_v_m2", minimum=0.0, exclusive_minimum=True),
        offset_v=el.number("offset_v"),
        saturation_v=el.number("saturation_v", minimum=0.0, exclusive_minimum=True),
        floor_v=el.number("floor_v", 0.0),
        noise_sigma_v=el.number("noise_sigma_v", minimum=0.0),
        samples_per_position=el.integer("samples_per_position", minimum=1, maximum=100000),
        adc_bits=el.integer("adc_bits", minimum=1, maximum=24),
        adc_min_v=el.number("adc_min_v"),
        adc_max_v=el.number("adc_max_v"),
    )
    if not values["floor_v"] < values["saturation_v"]:
        raise el.error("floor_v", "must be below saturation_v")
    if not values["adc_min_v"] < values["adc_max_v"]:
        raise el.error("adc_max_v", "must be above adc_min_v")
    el.done()
    electronics = Electronics(**values)
    table = root.section("turntable")
    separation = table.length("separation_cm", minimum=0.0)
    jitter = table.angle("jitter_deg", minimum=0.0, maximum=5.0)
    table.done()
    root.done()
    return SensorConfig(emitter, detector, ray_step, cutoff, electronics, separation, jitter,
                        source=root._where)


def load_sensor_config(path: str | Path | None = None) -> SensorConfig:
    """Read a sensor YAML (the shipped ``sensor.yaml`` when ``path`` is None)."""
    return sensor_config_from_section(load_yaml(path or default_config_path("sensor.yaml")))
