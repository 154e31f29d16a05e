"""Missions: one module per scenario, each one class on :class:`Scenario`, loaded by name.

``make_scenario("hvu", config_file=..., overrides={"protectors": "12"})`` builds one with
its configuration validated; :func:`check_scenario` is the conformance check every
scenario's tests call.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

from console.scenarios.base import Scenario, VehicleSpec, vehicle_name
from console.scenarios.config import ConfigError, build, describe, load_toml, param

# name -> "module:Class"; imported on demand so one scenario's bug cannot break the rest.
REGISTRY: dict[str, str] = {
    "demo": "console.scenarios.demo:DemoScenario",
    "hvu": "console.scenarios.hvu:HVUScenario",
    "ctf": "console.scenarios.ctf:CTFScenario",
    "seek_sample": "console.scenarios.seek_sample:SeekSampleScenario",
}


def available() -> list[str]:
    """Scenario names whose module is present in this installation."""
    out = []
    for name, target in REGISTRY.items():
        module = target.split(":")[0]
        if importlib.util.find_spec(module) is not None:
            out.append(name)
    return out


def scenario_class(name: str) -> type[Scenario]:
    """The scenario class registered under ``name``."""
    if name not in REGISTRY or name not in available():
        raise ConfigError(f"unknown scenario {name!r}; available: {', '.join(available())}")
    module, cls = REGISTRY[name].split(":")
    return getattr(importlib.import_module(module), cls)


def default_config_file(name: str) -> Path:
    """The TOML file that holds a scenario's shipped defaults."""
    return Path(__file__).with_name(f"{name}.toml")


def make_config(name: str, config_file: str | Path | None = None,
                overrides: dict[str, Any] | None = None) -> Any:
    """A validated config: the shipped TOML defaults, then ``config_file``, then overrides."""
    cls = scenario_class(name).Config
    base = None
    shipped = default_config_file(name)
    if shipped.exists():
        base = load_toml(cls, shipped)
    if config_file is not None:
        import tomllib

        try:
            named = tomllib.loads(Path(config_file).read_text()).get("scenario")
        except (OSError, tomllib.TOMLDecodeError):
            named = None  # load_toml reports the problem
        if named is not None and named != name:
            raise ConfigError(f"{config_file} is a {named!r} scenario file, not {name!r}")
        base = load_toml(cls, config_file, base=base)
    return build(cls, overrides or {}, base=base)


def make_scenario(name: str, config_file: str | Path | None = None,
                  overrides: dict[str, Any] | None = None) -> Scenario:
    """A scenario by name with its configuration validated."""
    return scenario_class(name)(make_config(name, config_file, overrides))


def check_scenario(cls: type[Scenario], **kwargs: Any) -> None:
    """The conformance check of a scenario class; see :mod:`console.scenarios.checks`."""
    from console.scenarios.checks import check_scenario as _check

    _check(cls, **kwargs)


__all__ = [
    "REGISTRY",
    "ConfigError",
    "Scenario",
    "VehicleSpec",
    "available",
    "build",
    "check_scenario",
    "default_config_file",
    "describe",
    "load_toml",
    "make_config",
    "make_scenario",
    "param",
    "scenario_class",
    "vehicle_name",
]
