"""Every registered scenario: the conformance check, its shipped TOML equal to its
dataclass defaults, and a spec that tells the truth about the class."""

from __future__ import annotations

import pytest

from console.scenarios import (
    CAPABILITIES,
    REGISTRY,
    Scenario,
    check_scenario,
    default_config_file,
    scenario_class,
)
from console.scenarios.config import load_toml


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_scenario_passes_the_conformance_check(name: str) -> None:
    check_scenario(scenario_class(name), ticks=20)


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_shipped_toml_is_the_dataclass_defaults(name: str) -> None:
    cls = scenario_class(name).Config
    path = default_config_file(name)
    assert path.exists(), f"{name} ships no {path.name}"
    assert load_toml(cls, path) == cls()


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_spec_matches_the_class(name: str) -> None:
    spec = REGISTRY[name]
    cls = scenario_class(name)
    assert cls.name == spec.name == name
    assert spec.capabilities <= CAPABILITIES
    assert spec.default_duration > 0
    assert ("plots" in spec.capabilities) == (cls.plots is not Scenario.plots)
    duration = cls().mission_duration()
    assert duration is None or duration > 0


def test_register_refuses_a_taken_name_a_bad_entry_point_or_capability() -> None:
    from console.scenarios import ScenarioSpec, register
    from console.scenarios.config import ConfigError

    before = dict(REGISTRY)
    with pytest.raises(ConfigError, match="already registered"):
        register(ScenarioSpec("demo", "console.scenarios.demo:DemoScenario"))
    with pytest.raises(ConfigError, match="module:Class"):
        register(ScenarioSpec("nowhere", "console.scenarios.demo"))
    with pytest.raises(ConfigError, match="capabilities"):
        register(ScenarioSpec("flying", "console.scenarios.demo:DemoScenario",
                              capabilities=frozenset({"wings"})))
    assert before == REGISTRY
