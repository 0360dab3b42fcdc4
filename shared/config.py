"""Config as data: TOML files mapped onto dataclasses, validated at load.

Every field name carries its unit (``wheel_radius_m``, ``rate_hz``). A key the
dataclass does not know, a value of the wrong type or outside its range raises
:class:`ConfigError` naming the file and the dotted key, e.g.
``deploy/sim.toml: services.wheels.rate_hz: expected float, got str`` or
``... services.wheels.rate_hz: must be > 0, got -5.0``.

Ranges are declared with the field's type: ``rate_hz: Positive = 50.0``, or
``Annotated[float, Range(ge=0, le=60)]`` (see :class:`Range` and the aliases
below); a class keeps a ``validate()`` only for rules between fields.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, TypeVar

import tomli_w

from shared.errors import ConfigError

T = TypeVar("T")


@dataclass(frozen=True)
class Range:
    """A number's allowed range, declared with its type: ``Annotated[float, Range(gt=0)]``."""
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None

    def problem(self, value: Any) -> str | None:
        """What is wrong with ``value`` (None when it is inside), for a number or each item of a sequence."""
        if isinstance(value, (list, tuple)):
            return next((p for p in map(self.problem, value) if p), None)
        inside = ((self.gt is None or value > self.gt) and (self.ge is None or value >= self.ge)
                  and (self.lt is None or value < self.lt) and (self.le is None or value <= self.le))
        return None if inside and math.isfinite(value) else f"must be {self.text()}, got {value!r}"

    def text(self) -> str:
        parts = [f"{s} {b:g}" for b, s in ((self.gt, ">"), (self.ge, ">="), (self.lt, "<"), (self.le, "<="))
                 if b is not None]
        return " and ".join(parts)


Positive = Annotated[float, Range(gt=0)]
NonNegative = Annotated[float, Range(ge=0)]
PositiveInt = Annotated[int, Range(gt=0)]
NonNegativeInt = Annotated[int, Range(ge=0)]
Probability = Annotated[float, Range(gt=0, lt=1)]      # open interval: a chi-square gate, a confidence
Fraction = Annotated[float, Range(ge=0, le=1)]


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning I/O and syntax errors into ConfigError."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _convert(value: Any, tp: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if origin is Annotated:
        base, *meta = typing.get_args(tp)
        return _convert(value, base, where)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {type(value).__name__}")
        return from_dict(tp, value, where)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(value, arg, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{where}: bad value")
    if origin is typing.Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise ConfigError(f"{where}: expected one of {list(allowed)}, got {value!r}")
        return value
    if origin in (list, tuple):
        if not isinstance(value, list):
            raise ConfigError(f"{where}: expected a list, got {type(value).__name__}")
        args = typing.get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(f"{where}: expected {len(args)} items, got {len(value)}")
            return tuple(_convert(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
        item = args[0] if args else Any
        out = [_convert(v, item, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(out) if origin is tuple else out
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {type(value).__name__}")
        _, vt = typing.get_args(tp) or (str, Any)
        return {k: _convert(v, vt, f"{where}.{k}") for k, v in value.items()}
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected float, got {type(value).__name__}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected int, got {type(value).__name__}")
        return value
    if tp in (str, bool):
        if not isinstance(value, tp):
            raise ConfigError(f"{where}: expected {_type_name(tp)}, got {type(value).__name__}")
        return value
    raise ConfigError(f"{where}: unsupported config type {tp!r}")


def _ranges(tp: Any) -> list[Range]:
    """The Range rules of a field's type (through Optional: None passes)."""
    if typing.get_origin(tp) is Annotated:
        return [m for m in typing.get_args(tp)[1:] if isinstance(m, Range)]
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return [_NoneOk(r) for a in typing.get_args(tp) for r in _ranges(a)]
    return []


@dataclass(frozen=True)
class _NoneOk:
    rule: Range

    def problem(self, value: Any) -> str | None:
        return None if value is None else self.rule.problem(value)


def _key(where: str, name: str) -> str:
    """Extend an error location by one key: 'f.toml: a.b' + 'c' -> 'f.toml: a.b.c'."""
    return f"{where} {name}" if where.endswith(":") else f"{where}.{name}"


def from_dict(cls: type[T], data: dict[str, Any], where: str) -> T:
    """Build dataclass ``cls`` from ``data``; ``where`` prefixes every error.

    Missing keys take the dataclass defaults; unknown keys are errors.
    """
    hints = typing.get_type_hints(cls, include_extras=True)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(sorted(fields))})")
    kwargs = {}
    for name, value in data.items():
        kwargs[name] = _convert(value, hints[name], _key(where, name))
    try:
        obj = cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    return checked(obj, where)


def checked(obj: T, where: str = "") -> T:
    """``obj`` after its declared ranges (defaults included) and its ``validate()``; ConfigError otherwise."""
    hints = typing.get_type_hints(type(obj), include_extras=True)
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):   # a nested section
            checked(value, _key(where, f.name) if where else f.name)
        for rule in _ranges(hints[f.name]):
            if (problem := rule.problem(getattr(obj, f.name))) is not None:
                raise ConfigError(f"{_key(where, f.name) if where else f.name}: {problem}")
    check = getattr(obj, "validate", None)
    if callable(check):
        try:
            check()
        except ValueError as exc:
            raise ConfigError(f"{where}: {exc}" if where else str(exc)) from None
    return obj


def load(cls: type[T], path: str | Path, section: str | None = None) -> T:
    """Load ``cls`` from a TOML file, optionally from one dotted section."""
    data = read_toml(path)
    where = f"{path}:"
    if section:
        for part in section.split("."):
            data = data.get(part, {})
            if not isinstance(data, dict):
                raise ConfigError(f"{path}: {section} must be a table")
        where = f"{path}: {section}"
    return from_dict(cls, data, where)


def to_dict(obj: Any) -> Any:
    """A dataclass (tree) as plain TOML-able data."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def _without_none(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _without_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [_without_none(v) for v in value]
    return value


def dump_toml(data: dict[str, Any]) -> str:
    """Write nested dicts as TOML (tomli-w); a None value is left out (TOML has no null)."""
    return tomli_w.dumps(_without_none(data))
