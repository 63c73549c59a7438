"""Strict, typed reading of YAML configuration.

YAML is loaded once, at the edge, into frozen dataclasses; degrees and centimetres are
converted to radians and metres here and nowhere else. Every error names the file, the key
path, the value and what was expected, in one line, as a :class:`ConfigError`.

>>> r = Section({"step_deg": 0.5}, "sensor.yaml")
>>> round(r.angle("step_deg", minimum=0.0), 6)
0.008727
>>> r.done()
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

__all__ = ["ConfigError", "Section", "load_yaml", "default_config_path"]


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range."""


def default_config_path(name: str) -> Path:
    """Path of a default config shipped with irmap (the files of the repository's configs/)."""
    from importlib.resources import files

    return Path(str(files("irmap.configs") / name))


def load_yaml(path: str | Path) -> "Section":
    """Read a YAML file whose top level is a mapping; return it as a :class:`Section`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1} column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ConfigError(f"{path}:{where}: {problem}") from None
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path}: the top level must be a mapping of keys, got {type(data).__name__}")
    return Section(data, str(path))


class Section:
    """A mapping read key by key; :meth:`done` rejects the keys nobody asked for.

    Parameters
    ----------
    data : mapping from the YAML file
    where : file name, then the dotted path of this section inside it
    """

    def __init__(self, data: Mapping[str, Any], where: str, path: str = ""):
        self._data = dict(data)
        self._where = where
        self._path = path
        self._used: set[str] = set()

    # -- plumbing ---------------------------------------------------------------------
    def _name(self, key: str) -> str:
        return f"{self._path}.{key}" if self._path else key

    def error(self, key: str, message: str) -> ConfigError:
        return ConfigError(f"{self._where}: {self._name(key)}: {message}")

    def has(self, key: str) -> bool:
        return key in self._data

    def keys(self) -> list[str]:
        return list(self._data)

    def raw(self, key: str, default: Any = ...) -> Any:
        self._used.add(key)
        if key not in self._data:
            if default is ...:
                raise self.error(key, "missing")
            return default
        return self._data[key]

    def done(self) -> None:
        """Raise on the first key that was not read: a typo must not pass silently."""
        unknown = [k for k in self._data if k not in self._used]
        if unknown:
            known = ", ".join(sorted(self._used)) or "none"
            raise self.error(str(unknown[0]), f"unknown key (known here: {known})")

    # -- typed readers ----------------------------------------------------------------
    def section(self, key: str, default: Mapping | None | type(...) = ...) -> "Section":
        value = self.raw(key, {} if default is None else default)
        if not isinstance(value, Mapping):
            raise self.error(key, f"expected a mapping, got {value!r}")
        return Section(value, self._where, self._name(key))

    def number(self, key: str, default: float | type(...) = ..., *, minimum: float | None = None,
               maximum: float | None = None, exclusive_minimum: bool = False) -> float:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(key, f"expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.error(key, f"expected a finite number, got {value!r}")
        if minimum is not None and (value < minimum or (exclusive_minimum and value == minimum)):
            rel = ">" if exclusive_minimum else ">="
            raise self.error(key, f"expected a value {rel} {minimum:g}, got {value:g}")
        if maximum is not None and value > maximum:
            raise self.error(key, f"expected a value <= {maximum:g}, got {value:g}")
        return value

    def integer(self, key: str, default: int | type(...) = ..., *, minimum: int | None = None,
                maximum: int | None = None) -> int:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"expected an integer, got {value!r}")
        if minimum is not None and value < minimum:
            raise self.error(key, f"expected an integer >= {minimum}, got {value}")
        if maximum is not None and value > maximum:
            raise self.error(key, f"expected an integer <= {maximum}, got {value}")
        return value

    def angle(self, key: str, default: float | type(...) = ..., **bounds: Any) -> float:
        """A value given in degrees in the file, returned in radians (bounds in degrees)."""
        return math.radians(self.number(key, default, **bounds))

    def length(self, key: str, default: float | type(...) = ..., **bounds: Any) -> float:
        """A value given in centimetres in the file, returned in metres (bounds in cm)."""
        return self.number(key, default, **bounds) / 100.0

    def choice(self, key: str, options: tuple[str, ...], default: str | type(...) = ...) -> str:
        value = self.raw(key, default)
        if value not in options:
            raise self.error(key, f"expected one of {', '.join(options)}, got {value!r}")
        return value

    def string(self, key: str, default: str | type(...) = ...) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str) or not value:
            raise self.error(key, f"expected a non-empty string, got {value!r}")
        return value

    def points_one(self, key: str) -> tuple[float, float]:
        """One [x, y] pair in centimetres, returned in metres."""
        value = self.raw(key)
        ok = (isinstance(value, (list, tuple)) and len(value) == 2
              and all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in value))
        if not ok:
            raise self.error(key, f"expected [x, y] in cm, got {value!r}")
        return value[0] / 100.0, value[1] / 100.0

    def points(self, key: str, *, minimum: int = 1) -> list[tuple[float, float]]:
        """A list of [x, y] pairs in centimetres, returned in metres."""
        value = self.raw(key)
        if not isinstance(value, list) or len(value) < minimum:
            raise self.error(key, f"expected a list of at least {minimum} [x, y] points, got {value!r}")
        out = []
        for i, p in enumerate(value):
            ok = (isinstance(p, (list, tuple)) and len(p) == 2
                  and all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in p))
            if not ok:
                raise self.error(f"{key}[{i}]", f"expected [x, y] in cm, got {p!r}")
            out.append((p[0] / 100.0, p[1] / 100.0))
        return out
