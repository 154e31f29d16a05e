"""Typed scenario configuration: one frozen dataclass per scenario, TOML files, overrides.

A scenario's parameters are one frozen dataclass whose fields carry their unit, range
and help text in ``metadata`` (see :func:`param`). The same declaration drives the
command line (``--set key=value``), the TOML scenario files, the REST API and the
console's tuning controls. Unknown keys, wrong types, NaN and out-of-range values are
refused with a :class:`ConfigError` naming the key.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration value was refused; the message names the key."""


def param(
    default: Any,
    *,
    unit: str = "",
    min: float | None = None,
    max: float | None = None,
    help: str = "",
    choices: tuple[Any, ...] | None = None,
    tunable: bool = False,
) -> Any:
    """A dataclass field with unit, range and help metadata.

    Args:
        default: the default value (immutable: numbers, strings, bools or tuples).
        unit: the unit shown next to the value ("m", "s", "m/s", "1/s", "").
        min: inclusive lower bound for numbers.
        max: inclusive upper bound for numbers.
        help: one line for the UI and the docs.
        choices: the allowed values, for string or enum-like fields.
        tunable: True if the value may change while a run is live (the console shows
            a control and applies it at the next tick).
    """
    meta = {"unit": unit, "min": min, "max": max, "help": help, "choices": choices,
            "tunable": tunable}
    return dataclasses.field(default=default, metadata=meta)


@dataclass(frozen=True)
class LiveRange:
    """Bounds of one NOD parameter: for scenario files, live commands and the sliders.

    Attributes:
        min: inclusive lower bound.
        max: inclusive upper bound.
        unit: the unit shown next to the value.
        label: the console's slider label.
        slider: (low, high, step) the console's slider spans, None for no slider; a
            value set elsewhere that lies outside (up to min/max) widens the slider.
    """

    min: float
    max: float
    unit: str
    label: str
    slider: tuple[float, float, float] | None


NOD_RANGES: dict[str, LiveRange] = {
    "d": LiveRange(1e-6, 100.0, "1/s", "d (resistance)", (0.01, 5.0, 0.01)),
    "u": LiveRange(0.0, 100.0, "1/s", "u (static attention)", (0.0, 5.0, 0.01)),
    "alpha": LiveRange(0.0, 100.0, "", "α (self, same)", (0.0, 3.0, 0.01)),
    "beta": LiveRange(-100.0, 100.0, "", "β (self, cross)", (-3.0, 3.0, 0.01)),
    "gamma": LiveRange(-100.0, 100.0, "", "γ (neighbour, same)", (-3.0, 3.0, 0.01)),
    "delta": LiveRange(-100.0, 100.0, "", "δ (neighbour, cross)", (-3.0, 3.0, 0.01)),
    "tau_u": LiveRange(1e-3, 1e4, "s", "τ_u (s)", (0.1, 60.0, 0.1)),
    "u_min": LiveRange(0.0, 100.0, "1/s", "u_min", (0.0, 3.0, 0.01)),
    "u_max": LiveRange(0.0, 100.0, "1/s", "u_max", (0.0, 5.0, 0.01)),
    # u_th thresholds y = Σ z² over the heard opinions (squared opinion units): a fleet's
    # y reaches the hundreds (seek-and-sample's u_th is 500), so its range is wider.
    "u_th": LiveRange(1e-9, 1e4, "", "u_th", (0.01, 2.0, 0.01)),
    "n_hill": LiveRange(1.0, 20.0, "", "n (Hill exponent)", None),
    "threshold": LiveRange(0.0, 10.0, "", "decision threshold", None),
}
"""The one statement of each NOD parameter's range: a scenario's NOD fields
(:func:`nod_param`), ``SetNOD`` (console.runtime), ``PUT /api/parameters`` and the
console's NOD sliders all read it."""


def nod_param(key: str, default: float, *, help: str = "", tunable: bool = False) -> Any:
    """A scenario Config field for NOD parameter ``key`` (a :data:`NOD_RANGES` key), with
    that parameter's unit and range.

    Example::

        alpha: float = nod_param("alpha", 0.2, help="self same-option coupling α")
    """
    r = NOD_RANGES[key]
    return param(default, unit=r.unit, min=r.min, max=r.max, help=help, tunable=tunable)


@dataclass(frozen=True)
class FieldInfo:
    """What a UI or a doc needs to know about one parameter."""

    name: str
    type: str
    default: Any
    unit: str
    min: float | None
    max: float | None
    help: str
    choices: tuple[Any, ...] | None
    tunable: bool


def describe(cls: type) -> list[FieldInfo]:
    """The parameters of a config dataclass, in declaration order."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in fields(cls):
        m = f.metadata
        out.append(FieldInfo(
            name=f.name, type=_type_name(hints[f.name]), default=f.default,
            unit=m.get("unit", ""), min=m.get("min"), max=m.get("max"),
            help=m.get("help", ""), choices=m.get("choices"),
            tunable=bool(m.get("tunable", False)),
        ))
    return out


def _type_name(tp: Any) -> str:
    if isinstance(tp, type):
        return tp.__name__
    return str(tp).replace("typing.", "")


def _coerce(name: str, tp: Any, value: Any) -> Any:
    """Convert ``value`` (from TOML, JSON or a command-line string) to type ``tp``."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        is_none = value is None or (isinstance(value, str) and value.lower() in ("none", "null"))
        if is_none and type(None) in typing.get_args(tp):
            return None
        errors = []
        for a in args:
            try:
                return _coerce(name, a, value)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{name}: cannot read {value!r}")
    if tp is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "1", "yes", "on"):
            return True
        if isinstance(value, str) and value.lower() in ("false", "0", "no", "off"):
            return False
        raise ConfigError(f"{name}: expected true or false, got {value!r}")
    if tp is int:
        if isinstance(value, bool):
            raise ConfigError(f"{name}: expected an integer, got {value!r}")
        if isinstance(value, int):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        if isinstance(value, str):
            try:
                return int(value)
            except ValueError:
                pass
        raise ConfigError(f"{name}: expected an integer, got {value!r}")
    if tp is float:
        if isinstance(value, bool):
            raise ConfigError(f"{name}: expected a number, got {value!r}")
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ConfigError(f"{name}: expected a number, got {value!r}") from None
        if not math.isfinite(v):
            raise ConfigError(f"{name}: must be finite, got {value!r}")
        return v
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name}: expected a string, got {value!r}")
        return value
    if origin is tuple:
        parts = typing.get_args(tp)
        if isinstance(value, str):
            raise ConfigError(f"{name}: expected a list, got {value!r}")
        try:
            items = list(value)
        except TypeError:
            raise ConfigError(f"{name}: expected a list, got {value!r}") from None
        if len(parts) == 2 and parts[1] is Ellipsis:
            return tuple(_coerce(f"{name}[{i}]", parts[0], v) for i, v in enumerate(items))
        if len(items) != len(parts):
            raise ConfigError(f"{name}: expected {len(parts)} values, got {len(items)}")
        return tuple(_coerce(f"{name}[{i}]", a, v) for i, (a, v) in
                     enumerate(zip(parts, items, strict=True)))
    return value


def _check_range(info: FieldInfo, value: Any) -> None:
    if info.choices is not None and value not in info.choices:
        raise ConfigError(f"{info.name}: must be one of {list(info.choices)}, got {value!r}")
    if isinstance(value, bool) or not isinstance(value, int | float):
        return
    if info.min is not None and value < info.min:
        raise ConfigError(f"{info.name}: must be ≥ {info.min}{_u(info)}, got {value}")
    if info.max is not None and value > info.max:
        raise ConfigError(f"{info.name}: must be ≤ {info.max}{_u(info)}, got {value}")


def _u(info: FieldInfo) -> str:
    return f" {info.unit}" if info.unit else ""


def build(cls: type[T], values: Mapping[str, Any] | None = None,
          base: T | None = None) -> T:
    """A config of type ``cls`` from ``values`` (over ``base`` or the defaults).

    Raises:
        ConfigError: for an unknown key, a wrong type, NaN/inf or an out-of-range value.
    """
    values = dict(values or {})
    infos = {i.name: i for i in describe(cls)}
    unknown = sorted(set(values) - set(infos))
    if unknown:
        raise ConfigError(
            f"unknown key {unknown[0]!r}; known keys: {', '.join(sorted(infos))}"
        )
    hints = typing.get_type_hints(cls)
    current = {f.name: getattr(base, f.name) if base is not None else f.default
               for f in fields(cls)}  # type: ignore[arg-type]  # cls is a dataclass
    for key, raw in values.items():
        v = _coerce(key, hints[key], raw)
        _check_range(infos[key], v)
        current[key] = v
    try:
        return cls(**current)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(str(exc)) from None


def parse_overrides(items: Iterable[str]) -> dict[str, str]:
    """``["a=1", "b=x"]`` -> ``{"a": "1", "b": "x"}``, refusing malformed items."""
    out: dict[str, str] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set expects key=value, got {item!r}")
        k, v = item.split("=", 1)
        k = k.strip()
        if not k:
            raise ConfigError(f"--set expects key=value, got {item!r}")
        out[k] = v.strip()
    return out


def load_toml(cls: type[T], path: str | Path, base: T | None = None) -> T:
    """Read a scenario TOML file: a flat table of this scenario's keys.

    A top-level ``scenario = "name"`` entry is allowed and ignored here (the caller
    checks it names the right scenario).
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {p}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    data.pop("scenario", None)
    return build(cls, data, base=base)


def to_dict(config: Any) -> dict[str, Any]:
    """A config as plain JSON-able values (tuples become lists)."""
    def plain(v: Any) -> Any:
        if isinstance(v, tuple):
            return [plain(x) for x in v]
        return v
    return {f.name: plain(getattr(config, f.name)) for f in fields(config)}


def to_toml(config: Any, scenario: str | None = None) -> str:
    """A config as TOML text (flat keys), with units and help as comments."""
    lines = [f'scenario = "{scenario}"', ""] if scenario else []
    for info in describe(type(config)):
        v = getattr(config, info.name)
        if v is None:  # TOML has no null: an absent key keeps the default (None)
            continue
        note = " ".join(x for x in (f"[{info.unit}]" if info.unit else "", info.help) if x)
        if note:
            lines.append(f"# {note}")
        lines.append(f"{info.name} = {_toml_value(v)}")
    return "\n".join(lines) + "\n"


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, tuple | list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if v is None:
        raise ConfigError("TOML cannot hold None values")
    return repr(v)
