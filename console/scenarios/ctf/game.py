"""Headless games: the ``ctf`` scenario on the runtime, ticked to the end.

There is one engine. A headless game is ``Simulation(CTFScenario(config))`` — the same
tick the console runs (world rules and red's decisions, comms, our boats' NOD and helm,
the vehicles) — played as fast as the machine allows, with nothing drawn. :class:`Game`
sets it up from two policies (names or :class:`~console.scenarios.ctf.policy.TeamPolicy`
objects) and the rules; :func:`play_game` plays one to the end and returns its
:class:`~console.scenarios.ctf.rules.GameResult`, which ``cbpa batch ctf`` collects.
"""

from __future__ import annotations

import math
from dataclasses import fields

from console.runtime import Simulation
from console.scenarios.ctf.cbpa_team import CBPAParams
from console.scenarios.ctf.opponents import POLICIES, make_policy
from console.scenarios.ctf.policy import TeamPolicy
from console.scenarios.ctf.rules import CTFRules, GameResult, GameState
from console.scenarios.ctf.scenario import CTFConfig, CTFScenario

__all__ = ["POLICIES", "Game", "GameResult", "make_policy", "play_game"]


def game_config(blue: str, red: str, rules: CTFRules | None = None,
                params: CBPAParams | None = None, *, decision_hz: float = 4.0) -> CTFConfig:
    """The ``ctf`` scenario's config for a game between two named policies.

    Args:
        blue, red: policy names (:data:`POLICIES`).
        rules: the rules (defaults if None).
        params: the CBPA team's parameters (defaults if None).
        decision_hz: how often red decides (Hz); our helm runs at the runtime's rate.

    Raises:
        ValueError: an unknown policy name.
    """
    for name in (blue, red):
        if name not in POLICIES:
            raise ValueError(f"unknown team policy {name!r}; known: {', '.join(POLICIES)}")
    values = {f.name: getattr(rules or CTFRules(), f.name) for f in fields(CTFRules)}
    values.update({f.name: getattr(params or CBPAParams(), f.name) for f in fields(CBPAParams)})
    return CTFConfig(**values, blue=blue, red=red, red_decision_hz=decision_hz)


class Game:
    """One game between two policies on the runtime: :meth:`step` a tick, :meth:`play` all.

    Args:
        blue, red: the team policies (names from :data:`POLICIES`, ``module:factory``
            for an outside team, or policy objects).
        rules: the rules.
        seed: the run's seed (starts, comms, opinions, the policies' generators).
        dt: physics and rules step (s).
        decision_hz: how often the teams decide (Hz): red's policy, and our helm at
            the runtime's rate for it (every round(1 / (decision_hz · dt)) ticks).
        params: the CBPA team's parameters (defaults if None).
    """

    def __init__(self, blue: TeamPolicy | str, red: TeamPolicy | str,
                 rules: CTFRules | None = None, *, seed: int = 0, dt: float = 0.1,
                 decision_hz: float = 4.0, params: CBPAParams | None = None) -> None:
        if not (math.isfinite(dt) and 0 < dt <= 1.0):
            raise ValueError(f"dt must be within (0, 1] s, got {dt}")
        if not (math.isfinite(decision_hz) and 0 < decision_hz <= 1.0 / dt + 1e-9):
            raise ValueError(f"decision_hz must be within (0, 1/dt] Hz, got {decision_hz}")
        # An outside team ("module:factory") plays as a policy object: the scenario's
        # config (which the console's API also takes) names only the shipped policies.
        blue, red = (make_policy(p) if isinstance(p, str) and p not in POLICIES else p
                     for p in (blue, red))
        config = game_config(blue if isinstance(blue, str) else "cbpa",
                             red if isinstance(red, str) else "rule-based", rules, params,
                             decision_hz=decision_hz)
        self.scenario = CTFScenario(
            config, blue_policy=None if isinstance(blue, str) else blue,
            red_policy=None if isinstance(red, str) else red)
        self.sim = Simulation(self.scenario, seed, dt=dt, helm_hz=decision_hz)
        self.rules = self.scenario.rules

    @property
    def state(self) -> GameState:
        """The game's true state (both teams, blue first)."""
        return self.scenario.game

    def step(self) -> None:
        """One tick of the runtime (nothing once the game is over)."""
        if not self.state.done:
            self.sim.tick()

    def play(self) -> GameResult:
        """Run to the end and report."""
        while not self.state.done:
            self.sim.tick()
        return self.result()

    def result(self) -> GameResult:
        """The outcome so far."""
        return self.scenario.result(self.sim)


def play_game(blue: TeamPolicy | str, red: TeamPolicy | str, rules: CTFRules | None = None,
              *, seed: int = 0, dt: float = 0.1, decision_hz: float = 4.0,
              params: CBPAParams | None = None) -> GameResult:
    """Play one whole game headless; see :class:`Game`."""
    return Game(blue, red, rules, seed=seed, dt=dt, decision_hz=decision_hz,
                params=params).play()
