"""The simulated rigs of the test matrix: the built-in sensor and surfaces changed as another
maker's rig would differ (``configs/rigs/*.yaml``), for measuring irmap away from the rig it
was built on (``benchmarks/rigs.py``).

A rig file lays its ``sensor:`` keys over ``configs/sensor.yaml``, multiplies every
material's specular lobe by ``specular_factor`` (another surface law), and may give the scan
plan its sessions use (``scan:``) and the grid its references are calibrated on
(``calibrate:``, ``irmap calibrate``'s ``--step-deg`` and ``--half-width-deg``).

>>> rig_names()[:2]
['default', 'coarse-matte']
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from irmap_robot.config import ConfigError, default_config_path, load_yaml

__all__ = ["TestRig", "rig_names", "load_rig", "DEFAULT"]

DEFAULT = "default"


@dataclass(frozen=True)
class TestRig:
    """A rig of the matrix: its name and description, the texts of its sensor and targets
    files, its scan plan ({start_deg, step_deg, count}, or None for the sessions' own) and
    its calibration grid ({step_deg, half_width_deg})."""

    name: str
    description: str
    sensor_text: str
    targets_text: str
    scan: dict | None = None
    calibrate: dict = field(default_factory=dict)

    def write(self, folder: Path) -> tuple[Path, Path]:
        """Its sensor and targets files in ``folder`` (made if missing); returns their paths."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        sensor, targets = folder / "sensor.yaml", folder / "targets.yaml"
        sensor.write_text(self.sensor_text, encoding="utf-8")
        targets.write_text(self.targets_text, encoding="utf-8")
        return sensor, targets


def _folder() -> Path:
    return default_config_path("rigs")


def rig_names() -> list[str]:
    """The rigs of the matrix: the built-in one (``default``) and every ``configs/rigs/*.yaml``."""
    return [DEFAULT] + sorted(p.stem for p in _folder().glob("*.yaml"))


def _merged(base: dict, over: dict, where: str, path: str = "") -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        here = f"{path}.{k}" if path else k
        if k not in out:
            raise ConfigError(f"{where}: sensor.{here}: unknown key (not in configs/sensor.yaml)")
        if isinstance(v, dict):
            if not isinstance(out[k], dict):
                raise ConfigError(f"{where}: sensor.{here}: expected a value, got a section")
            out[k] = _merged(out[k], v, where, here)
        else:
            out[k] = v
    return out


def load_rig(name: str) -> TestRig:
    """The rig ``name`` (see :func:`rig_names`)."""
    sensor = yaml.safe_load(default_config_path("sensor.yaml").read_text(encoding="utf-8"))
    targets = yaml.safe_load(default_config_path("targets.yaml").read_text(encoding="utf-8"))
    if name == DEFAULT:
        return TestRig(DEFAULT, "the built-in rig", yaml.safe_dump(sensor), yaml.safe_dump(targets))
    path = _folder() / f"{name}.yaml"
    if not path.is_file():
        raise ConfigError(f"no rig {name!r} (known: {', '.join(rig_names())})")
    root = load_yaml(path)
    where = str(path)
    description = root.string("description")
    over = root.raw("sensor", {})
    if not isinstance(over, dict):
        raise root.error("sensor", "expected a section of configs/sensor.yaml's keys")
    sensor = _merged(sensor, over, where)
    factor = root.number("specular_factor", 1.0, minimum=0.0, maximum=100.0)
    for m in targets["materials"].values():
        m["specular"] = m.get("specular", 0.0) * factor
    scan = None
    if root.has("scan"):
        s = root.section("scan")
        scan = {k: s.number(k) for k in ("start_deg", "step_deg", "count")}
        scan["count"] = int(scan["count"])
        s.done()
    cal = root.section("calibrate", None)
    calibrate = {k: cal.number(k, minimum=0.001) for k in ("step_deg", "half_width_deg") if cal.has(k)}
    cal.done()
    root.done()
    return TestRig(name, description, yaml.safe_dump(sensor), yaml.safe_dump(targets), scan, calibrate)

