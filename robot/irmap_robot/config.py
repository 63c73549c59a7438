"""Strict, typed reading of YAML configuration.

YAML is loaded once, at the edge, into frozen dataclasses; degrees and centimetres are
converted to radians and metres here and nowhere else. Every error names the file, the key
path, the value and what was expected, in one line, as a :class:`ConfigError`.

A config is read as data from anyone: it must be UTF-8 text of at most 4 MiB, each
mapping's keys unique (YAML says so; PyYAML alone would keep the last), its aliases expanding
to at most :data:`MAX_VALUES` values, its nesting at most :data:`MAX_DEPTH` deep, and its
values plain data (no timestamps, binary or sets); :func:`parse_yaml` checks it all before
anything is built.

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

__all__ = ["ConfigError", "Section", "load_yaml", "parse_yaml", "text_section", "read_text", "default_config_path", "MAX_CONFIG_BYTES",
           "MAX_VALUES", "MAX_DEPTH", "MAX_COORDINATE_CM"]

MAX_CONFIG_BYTES = 4 * 2 ** 20     # a config file, or a text a session log carries (the shipped ones: ~5 KiB)
MAX_VALUES = 100_000               # values in a document once its aliases are expanded (room.yaml: ~200)
MAX_DEPTH = 32                     # nested mappings and lists
MAX_COORDINATE_CM = 1e8            # a point farther than 1000 km from the origin is not in a room


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range."""


def default_config_path(name: str) -> Path:
    """Path of a default config shipped with irmap (the files of the repository's configs/)."""
    from importlib.resources import files

    return Path(str(files("irmap.configs") / name))


class _Refused(Exception):
    """A document irmap does not read: the key path inside it, and why."""

    def __init__(self, key: str, message: str):
        super().__init__(f"{key}: {message}" if key else message)


# the tags of plain data; a timestamp, binary, set or ordered map is nothing irmap reads
_PLAIN = {f"tag:yaml.org,2002:{t}" for t in ("str", "int", "float", "bool", "null", "seq", "map", "merge")}


class _StrictLoader(yaml.SafeLoader):
    """PyYAML's safe loader that also refuses, before building anything, a mapping with a key
    twice (YAML forbids it; PyYAML would keep the last), a document whose aliases expand to
    more than :data:`MAX_VALUES` values (an alias bomb) or that refers to itself, nesting
    deeper than :data:`MAX_DEPTH` and values that are not plain data."""

    def construct_document(self, node):
        _check_nodes(node)
        return super().construct_document(node)


def _check_nodes(root) -> None:
    sizes: dict[int, int] = {}
    active: set[int] = set()

    def size(node, key: str, depth: int) -> int:
        if id(node) in sizes:
            return sizes[id(node)]
        if id(node) in active:
            raise _Refused(key, "an alias that refers to itself")
        if depth > MAX_DEPTH:
            raise _Refused(key, f"nested deeper than {MAX_DEPTH} levels")
        if node.tag not in _PLAIN:
            tag = node.tag.replace("tag:yaml.org,2002:", "!!")
            raise _Refused(key, f"a {tag} value: irmap reads plain text, numbers, lists and mappings "
                                "(quote it to make it text)")
        active.add(id(node))
        n = 1
        if isinstance(node, yaml.SequenceNode):
            for i, child in enumerate(node.value):
                n += size(child, f"{key}[{i}]", depth + 1)
        elif isinstance(node, yaml.MappingNode):
            first: dict = {}
            for k, v in node.value:
                name = k.value if isinstance(k, yaml.ScalarNode) else "?"
                inner = f"{key}.{name}" if key else str(name)
                if isinstance(k, yaml.ScalarNode) and k.tag != "tag:yaml.org,2002:merge":
                    ident = (k.tag, k.value)
                    if ident in first:
                        raise _Refused(inner, f"a duplicate key (line {k.start_mark.line + 1}; first at line "
                                              f"{first[ident] + 1}): YAML keys must be unique")
                    first[ident] = k.start_mark.line
                n += size(k, inner, depth + 1) + size(v, inner, depth + 1)
        active.discard(id(node))
        if n > MAX_VALUES:
            raise _Refused(key, f"holds more than {MAX_VALUES} values once its aliases are expanded")
        sizes[id(node)] = n
        return n

    size(root, "", 0)


def parse_yaml(text: str, where: str) -> Any:
    """The data of a YAML text (any type), read strictly (:class:`_StrictLoader`); a
    :class:`ConfigError` naming ``where``, and the line or key, for what fails."""
    if len(text) > MAX_CONFIG_BYTES:
        raise ConfigError(f"{where}: larger than {MAX_CONFIG_BYTES:,} bytes: not a config")
    try:
        return yaml.load(text, Loader=_StrictLoader)
    except _Refused as exc:
        raise ConfigError(f"{where}: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{where}: nested deeper than {MAX_DEPTH} levels") from None
    except ValueError as exc:                    # an integer beyond Python's digit limit, say
        raise ConfigError(f"{where}: {exc}") from None
    except yaml.reader.ReaderError as exc:
        char = exc.character if isinstance(exc.character, int) else ord(exc.character[:1] or "\0")
        raise ConfigError(f"{where}: character {exc.position + 1}: #x{char:04x} is not text a config "
                          "holds") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" line {mark.line + 1} column {mark.column + 1}:" if mark else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ConfigError(f"{where}:{at} {problem}") from None


def read_text(path: str | Path) -> str:
    """The text of a config file: UTF-8, at most :data:`MAX_CONFIG_BYTES`; else a
    :class:`ConfigError` naming the file."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if len(data) > MAX_CONFIG_BYTES:
        raise ConfigError(f"{path}: larger than {MAX_CONFIG_BYTES:,} bytes: not a config")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start}): not a config") from None


def load_yaml(path: str | Path) -> "Section":
    """Read a YAML file whose top level is a mapping; return it as a :class:`Section`. The
    file must be UTF-8 text of at most :data:`MAX_CONFIG_BYTES`, read as :func:`parse_yaml`
    reads a text."""
    path = Path(path)
    return text_section(read_text(path), str(path))


def text_section(text: str, where: str) -> "Section":
    """A YAML text whose top level is a mapping, read as :func:`parse_yaml` reads it, as a
    :class:`Section` named ``where`` in its messages (a file's path, or a log's field)."""
    data = parse_yaml(text, where)
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: the top level must be a mapping of keys, got {type(data).__name__}")
    return Section(data, where)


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
        try:
            value = float(value)
        except OverflowError:                    # an integer of hundreds of digits
            raise self.error(key, "expected a number, got an integer too large for one") from None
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
        """One [x, y] pair in centimetres (within :data:`MAX_COORDINATE_CM`), returned in metres."""
        value = self.raw(key)
        if not _is_point(value):
            raise self.error(key, f"expected [x, y] in cm within {MAX_COORDINATE_CM:g}, got {value!r}")
        return value[0] / 100.0, value[1] / 100.0

    def points(self, key: str, *, minimum: int = 1) -> list[tuple[float, float]]:
        """A list of [x, y] pairs in centimetres (within :data:`MAX_COORDINATE_CM`), returned in metres."""
        value = self.raw(key)
        if not isinstance(value, list) or len(value) < minimum:
            raise self.error(key, f"expected a list of at least {minimum} [x, y] points, got {value!r}")
        out = []
        for i, p in enumerate(value):
            if not _is_point(p):
                raise self.error(f"{key}[{i}]", f"expected [x, y] in cm within {MAX_COORDINATE_CM:g}, got {p!r}")
            out.append((p[0] / 100.0, p[1] / 100.0))
        return out


def _is_point(p) -> bool:
    return (isinstance(p, (list, tuple)) and len(p) == 2
            and all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)
                    and abs(c) <= MAX_COORDINATE_CM for c in p))
