"""Load TOML files into dataclasses, with errors that name the file, the key and the problem.

Each parameter dataclass declares its fields with defaults (the paper's values) and, where a
range matters, `field(metadata=spec(min=..., max=..., unit=..., doc=...))`. `load(cls, path)`
reads a file whose tables mirror nested dataclasses; unknown keys, wrong types, non-finite
numbers and out-of-range values raise `ConfigError("file: key: problem")`.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration file (or dict) is wrong. `str()` reads 'file: key: problem'."""

    def __init__(self, source: str, key: str, problem: str) -> None:
        self.source, self.key, self.problem = source, key, problem
        super().__init__(f"{source}: {key or '<top>'}: {problem}")


def spec(
    *,
    min: float | None = None,
    max: float | None = None,
    unit: str = "",
    doc: str = "",
    choices: tuple[Any, ...] | None = None,
    exclusive_min: bool = False,
) -> dict[str, Any]:
    """Field metadata for validation and for the generated parameter tables."""
    return {
        "min": min,
        "max": max,
        "unit": unit,
        "doc": doc,
        "choices": choices,
        "exclusive_min": exclusive_min,
    }


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file; a missing or malformed file raises ConfigError."""
    p = Path(path)
    try:
        with p.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(str(p), "", "file not found") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(str(p), "", f"not valid TOML: {e}") from None
    except OSError as e:
        raise ConfigError(str(p), "", f"cannot read: {e.strerror}") from None


def load(cls: type[T], path: str | Path) -> T:
    """Read `path` and build `cls` from it (defaults for what the file leaves out)."""
    return from_dict(cls, read_toml(path), source=str(path))


def from_dict(cls: type[T], data: dict[str, Any], source: str = "<dict>", prefix: str = "") -> T:
    """Build dataclass `cls` from a (nested) dict, validating every key."""
    if not isinstance(data, dict):
        raise ConfigError(source, prefix, f"expected a table, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        key = _join(prefix, unknown[0])
        raise ConfigError(source, key, f"unknown key (known: {', '.join(sorted(fields))})")
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        key = _join(prefix, name)
        kwargs[name] = _convert(hints[name], value, fields[name].metadata, source, key)
    try:
        obj = cls(**kwargs)
    except (TypeError, ValueError) as e:
        if isinstance(e, ConfigError):
            raise
        raise ConfigError(source, prefix, str(e)) from None
    check = getattr(obj, "validate", None)
    if callable(check):
        try:
            check()
        except ConfigError:
            raise
        except ValueError as e:
            raise ConfigError(source, prefix, str(e)) from None
    return obj


def to_dict(obj: Any) -> dict[str, Any]:
    """Dataclass -> plain dict (tuples as lists), suitable for TOML/JSON."""
    return _plain(dataclasses.asdict(obj))


def _plain(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    return v


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def _convert(tp: Any, value: Any, meta: Any, source: str, key: str) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, source, key)  # type: ignore[arg-type]
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        errors = []
        for a in args:
            try:
                return _convert(a, value, meta, source, key)
            except ConfigError as e:
                errors.append(e.problem)
        raise ConfigError(source, key, " or ".join(errors))
    if origin is typing.Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise ConfigError(source, key, f"{value!r} is not one of {list(allowed)}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(source, key, f"expected a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            items = [_convert(args[0], v, meta, source, f"{key}[{i}]") for i, v in enumerate(value)]
        else:
            if len(value) != len(args):
                raise ConfigError(source, key, f"expected {len(args)} values, got {len(value)}")
            items = [
                _convert(a, v, meta, source, f"{key}[{i}]")
                for i, (a, v) in enumerate(zip(args, value, strict=True))
            ]
        return tuple(items)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, key, f"expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, key, f"expected an integer, got {value!r}")
        _check_range(float(value), meta, source, key)
        choices = meta.get("choices") if meta else None
        if choices and value not in choices:
            raise ConfigError(source, key, f"{value!r} is not one of {list(choices)}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(source, key, f"expected a number, got {value!r}")
        v = float(value)
        if not math.isfinite(v):
            raise ConfigError(source, key, f"must be finite, got {value!r}")
        _check_range(v, meta, source, key)
        return v
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(source, key, f"expected a string, got {value!r}")
        choices = meta.get("choices") if meta else None
        if choices and value not in choices:
            raise ConfigError(source, key, f"{value!r} is not one of {list(choices)}")
        return value
    return value


def _check_range(v: float, meta: Any, source: str, key: str) -> None:
    if not meta:
        return
    lo, hi = meta.get("min"), meta.get("max")
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    if lo is not None:
        if meta.get("exclusive_min") and not v > lo:
            raise ConfigError(source, key, f"must be > {lo}{unit}, got {v:g}")
        if v < lo:
            raise ConfigError(source, key, f"must be >= {lo}{unit}, got {v:g}")
    if hi is not None and v > hi:
        raise ConfigError(source, key, f"must be <= {hi}{unit}, got {v:g}")
