"""Conformance check for scenarios (in the spirit of Gymnasium's ``check_env``).

``check_scenario(MyScenario)`` builds the scenario with its defaults, runs a short
seeded rollout and asserts the contract every part of the console relies on:

- the configuration refuses unknown keys and survives a TOML round trip;
- options, colours and A_c have consistent shapes;
- every tick keeps opinions finite and on the sum-zero subspace, attention ≥ 0,
  desired headings in [0, 360) and desired speeds within [0, v_max];
- the same seed gives identical state and metrics twice, and a different seed differs;
- snapshots, metrics and render data are JSON-serialisable;
- locality: changing the opinion and heading of an agent that is not a neighbour of
  agent i leaves i's next opinion, option and desired heading and speed unchanged.
"""

from __future__ import annotations

import copy
import json
from typing import Any

import numpy as np

from console.runtime import Simulation
from console.scenarios.base import Scenario
from console.scenarios.config import ConfigError, build, to_toml


class ScenarioCheckError(AssertionError):
    """A scenario broke the contract; the message says which part."""


def _fail(msg: str) -> None:
    raise ScenarioCheckError(msg)


def _sim(cls: type[Scenario], config: Any, seed: int) -> Simulation:
    return Simulation(cls(config), seed=seed)


def _state_bytes(sim: Simulation) -> bytes:
    parts = [sim.Z, sim.u, sim.state.x, sim.state.y, sim.state.heading, sim.state.speed,
             sim.state.battery, sim.option.astype(float)]
    return b"".join(np.ascontiguousarray(p, dtype=float).tobytes() for p in parts)


def check_scenario(cls: type[Scenario], *, config: Any | None = None, seed: int = 0,
                   ticks: int = 60) -> None:
    """Run the conformance check; raises :class:`ScenarioCheckError` on a breach."""
    config = cls.Config() if config is None else config
    # configuration
    try:
        build(cls.Config, {"__no_such_key__": 1})
    except ConfigError:
        pass
    else:
        _fail("Config accepted an unknown key")
    import tomllib

    text = to_toml(config, cls.name)
    data = tomllib.loads(text)
    data.pop("scenario", None)
    if build(cls.Config, data) != config:
        _fail("Config does not survive a TOML round trip")
    # structure
    if not cls.options or len(set(cls.options)) != len(cls.options):
        _fail("options must be non-empty and unique")
    if len(cls.option_colors) < len(cls.options):
        _fail("option_colors needs one colour per option")
    sim = _sim(cls, config, seed)
    n, no = sim.n_agents, sim.n_options
    A_c = sim.helm.option_behaviors
    if A_c.shape != (no, len(sim.behaviors)) or not np.isin(A_c, (0, 1)).all():
        _fail(f"A_c must be a 0/1 array of shape ({no}, {len(sim.behaviors)})")
    # rollout
    for _ in range(ticks):
        sim.tick()
        if not (np.all(np.isfinite(sim.Z)) and np.all(np.isfinite(sim.u))):
            _fail(f"non-finite opinions or attention at t={sim.t}")
        if np.abs(sim.Z.sum(axis=1)).max() > 1e-9:
            _fail(f"opinions left the sum-zero subspace at t={sim.t}")
        if np.any(sim.u < 0):
            _fail("negative attention")
        h, s = sim.desired_heading, sim.desired_speed
        if not (np.all((h >= 0) & (h < 360))):
            _fail("desired heading outside [0, 360)")
        if not np.all((s >= 0) & (s <= sim.speed_max + 1e-9)):
            _fail("desired speed outside [0, v_max]")
        pos = sim.position
        if not np.all(np.isfinite(pos)):
            _fail("non-finite vehicle position")
    try:
        json.dumps(sim.snapshot())
    except (TypeError, ValueError) as exc:
        _fail(f"snapshot/metrics/render are not JSON-serialisable: {exc}")
    # determinism
    again = _sim(cls, config, seed)
    other = _sim(cls, config, seed + 1)
    for _ in range(ticks):
        again.tick()
        other.tick()
    if _state_bytes(again) != _state_bytes(sim):
        _fail("the same seed gave a different run")
    if json.dumps(again.scenario.metrics(again), sort_keys=True) != json.dumps(
            sim.scenario.metrics(sim), sort_keys=True):
        _fail("the same seed gave different metrics")
    if _state_bytes(other) == _state_bytes(sim):
        _fail("a different seed gave the identical run")
    _check_locality(sim)
    if n < 1:
        _fail("no agents")


def _check_locality(sim: Simulation) -> None:
    """Perturb a non-neighbour of some agent i and compare i's next step."""
    contacts = sim.contacts
    for i in range(sim.n_agents):
        nbrs = set(contacts.neighbors_of(i).tolist()) | {i}
        others = [j for j in range(sim.n_agents) if j not in nbrs]
        if not others:
            continue
        j = others[0]
        a, b = copy.deepcopy(sim), copy.deepcopy(sim)
        b.Z[j] = b.Z[j][::-1].copy()
        b.state.heading[j] = (b.state.heading[j] + 137.0) % 360.0
        a.tick()
        b.tick()
        if j in set(b.contacts.neighbors_of(i).tolist()):
            continue  # j came into range this tick: nothing to compare
        same = (np.array_equal(a.Z[i], b.Z[i]) and a.option[i] == b.option[i]
                and a.desired_heading[i] == b.desired_heading[i]
                and a.desired_speed[i] == b.desired_speed[i])
        if not same:
            _fail(f"agent {i}'s decision changed when non-neighbour {j}'s state changed")
        return
