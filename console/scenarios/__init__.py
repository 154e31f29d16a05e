"""Missions: one module per scenario, each one class on :class:`Scenario`, loaded by name.

``make_scenario("hvu", config_file=..., overrides={"protectors": "12"})`` builds one with
its configuration validated; :func:`check_scenario` is the conformance check every
scenario's tests call.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from console.scenarios.base import Scenario, VehicleSpec, vehicle_name
from console.scenarios.config import ConfigError, build, describe, load_toml, param


@dataclass(frozen=True)
class ScenarioSpec:
    """A registered scenario, known without importing it (as Gymnasium's ``EnvSpec``).

    Attributes:
        name: the name it is loaded by (``cbpa run NAME``); its TOML is ``NAME.toml``.
        entry_point: ``"module:Class"``, imported on demand so that one scenario's bug
            cannot break the rest.
        default_duration: how long ``cbpa run`` runs it (s) when neither ``--duration``
            nor the scenario's ``mission_duration()`` says.
        capabilities: what it offers beyond the base contract: ``"plots"`` (figures for
            ``cbpa run --plots``).
    """

    name: str
    entry_point: str
    default_duration: float = 600.0
    capabilities: frozenset[str] = frozenset()


REGISTRY: dict[str, ScenarioSpec] = {spec.name: spec for spec in (
    ScenarioSpec("demo", "console.scenarios.demo:DemoScenario"),
    ScenarioSpec("hvu", "console.scenarios.hvu:HVUScenario", capabilities=frozenset({"plots"})),
    ScenarioSpec("ctf", "console.scenarios.ctf:CTFScenario"),
    ScenarioSpec("seek_sample", "console.scenarios.seek_sample:SeekSampleScenario",
                 capabilities=frozenset({"plots"})),
)}
"""Every scenario, by name. Adding one: its module, its TOML and one entry here."""

CAPABILITIES = frozenset({"plots"})
"""The capabilities a spec may list."""


def register(spec: ScenarioSpec) -> None:
    """Add a scenario to :data:`REGISTRY` (a plug-in's, or an example's), by its spec.

    Raises:
        ConfigError: the name is taken, or the entry point is not ``"module:Class"``.
    """
    if spec.name in REGISTRY:
        raise ConfigError(f"scenario {spec.name!r} is already registered")
    module, _, cls = spec.entry_point.partition(":")
    if not module or not cls:
        raise ConfigError(f"entry point must be 'module:Class', got {spec.entry_point!r}")
    unknown = spec.capabilities - CAPABILITIES
    if unknown:
        raise ConfigError(f"unknown capabilities {sorted(unknown)}; known: "
                          f"{', '.join(sorted(CAPABILITIES))}")
    REGISTRY[spec.name] = spec


def available() -> list[str]:
    """Scenario names whose module is present in this installation."""
    return [name for name, spec in REGISTRY.items() if _importable(spec.entry_point)]


def _importable(entry_point: str) -> bool:
    module = entry_point.split(":")[0]
    # a module already imported (a running script's __main__) has no spec to find
    return module in sys.modules or importlib.util.find_spec(module) is not None


def spec(name: str) -> ScenarioSpec:
    """The registry entry of ``name``; :class:`ConfigError` if there is none."""
    if name not in REGISTRY or name not in available():
        raise ConfigError(f"unknown scenario {name!r}; available: {', '.join(available())}")
    return REGISTRY[name]


def scenario_class(name: str) -> type[Scenario[Any]]:
    """The scenario class registered under ``name``."""
    module, cls = spec(name).entry_point.split(":")
    found: type[Scenario[Any]] = getattr(importlib.import_module(module), cls)
    return found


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
                  overrides: dict[str, Any] | None = None) -> Scenario[Any]:
    """A scenario by name with its configuration validated."""
    return scenario_class(name)(make_config(name, config_file, overrides))


def check_scenario(cls: type[Scenario[Any]], **kwargs: Any) -> None:
    """The conformance check of a scenario class; see :mod:`console.scenarios.checks`."""
    from console.scenarios.checks import check_scenario as _check

    _check(cls, **kwargs)


__all__ = [
    "CAPABILITIES",
    "REGISTRY",
    "ConfigError",
    "Scenario",
    "ScenarioSpec",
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
    "register",
    "scenario_class",
    "spec",
    "vehicle_name",
]
