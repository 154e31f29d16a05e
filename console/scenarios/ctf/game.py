"""The fast headless game: two team policies, Heron dynamics, the rules.

Physics and rules run every ``dt`` (0.1 s); the policies decide at ``decision_hz``
(4 Hz, like the MOOS helm) and their last commands hold in between. Tagged boats are
steered home by the game whatever their policy asks. Nothing here draws or sleeps: a
600 s 3 v 3 game runs 80–430 × faster than real time on one core, by the machine
(``benchmarks/bench_ctf.py`` measures it; ``docs/ctf.md`` has the figures).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from console.agents.dynamics import FleetDynamics, get_model
from console.scenarios.ctf.cbpa_team import CBPAParams, CBPATeam
from console.scenarios.ctf.opponents import DefaultTeam, RuleBasedTeam
from console.scenarios.ctf.policy import (
    TeamPolicy,
    check_action,
    mirror_course,
    observe,
)
from console.scenarios.ctf.rules import (
    BLUE,
    RED,
    TEAM_NAMES,
    CTFRules,
    GameState,
    apply_rules,
    steer_tagged_home,
    winner,
)

POLICIES: dict[str, Callable[[], TeamPolicy]] = {
    "cbpa": lambda: CBPATeam(),
    "no-nod": lambda: CBPATeam(influence=False),
    "default": DefaultTeam,
    "rule-based": RuleBasedTeam,
}
"""Team policies by name: the CBPA team, its no-NOD ablation and the two opponents."""


def make_policy(name: str, params: CBPAParams | None = None) -> TeamPolicy:
    """A fresh policy by name (``cbpa``, ``no-nod``, ``default``, ``rule-based``).

    Args:
        name: the policy's name.
        params: CBPA parameters for ``cbpa`` / ``no-nod`` (defaults otherwise).

    Raises:
        ValueError: an unknown name.
    """
    if name not in POLICIES:
        raise ValueError(f"unknown team policy {name!r}; known: {', '.join(POLICIES)}")
    if params is not None and name in ("cbpa", "no-nod"):
        return CBPATeam(params, influence=name == "cbpa")
    return POLICIES[name]()


@dataclass(frozen=True)
class GameResult:
    """The outcome of one game (per-team pairs are (blue, red)).

    Attributes:
        seed: the game's seed.
        blue, red: the teams' policy names.
        score, grabs, captures, tags, oob: per team.
        winner: ``blue``, ``red`` or ``tie``.
        duration: game time played (s).
        events: (t, kind, team, boat) for every grab, capture, tag and oob, in order.
    """

    seed: int
    blue: str
    red: str
    score: tuple[int, int]
    grabs: tuple[int, int]
    captures: tuple[int, int]
    tags: tuple[int, int]
    oob: tuple[int, int]
    winner: str
    duration: float
    events: tuple[tuple[float, str, str, int], ...] = field(default=(), compare=True)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able values."""
        return {
            "seed": self.seed, "blue": self.blue, "red": self.red,
            "score": list(self.score), "grabs": list(self.grabs),
            "captures": list(self.captures), "tags": list(self.tags), "oob": list(self.oob),
            "winner": self.winner, "duration": self.duration,
            "events": [list(e) for e in self.events],
        }


class Game:
    """One game between two policies, stepped by :meth:`step` or run by :meth:`play`.

    Args:
        blue, red: the team policies (or names from :data:`POLICIES`).
        rules: the rules.
        seed: seeds the starts and each policy's generator.
        dt: physics and rules step (s).
        decision_hz: how often the policies decide (Hz).
    """

    def __init__(self, blue: TeamPolicy | str, red: TeamPolicy | str,
                 rules: CTFRules | None = None, *, seed: int = 0, dt: float = 0.1,
                 decision_hz: float = 4.0) -> None:
        if not (np.isfinite(dt) and 0 < dt <= 1.0):
            raise ValueError(f"dt must be within (0, 1] s, got {dt}")
        if not (np.isfinite(decision_hz) and 0 < decision_hz <= 1.0 / dt + 1e-9):
            raise ValueError(f"decision_hz must be within (0, 1/dt] Hz, got {decision_hz}")
        if isinstance(seed, bool) or int(seed) != seed or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        self.rules = rules or CTFRules()
        self.names = (blue if isinstance(blue, str) else type(blue).__name__,
                      red if isinstance(red, str) else type(red).__name__)
        self.policies = (make_policy(blue) if isinstance(blue, str) else blue,
                         make_policy(red) if isinstance(red, str) else red)
        self.seed = int(seed)
        self.dt = float(dt)
        self.decision_period = 1.0 / decision_hz
        streams = np.random.SeedSequence(self.seed).spawn(3)
        rng_start, rng_blue, rng_red = (np.random.default_rng(s) for s in streams)
        r = self.rules
        self.state = GameState.start(r, rng_start)
        model = get_model(r.model)
        self.dynamics = FleetDynamics([model] * r.n_boats)
        self.max_speed = np.full(r.n_boats, model.max_speed)
        n = r.team_size
        self._team_slices = (slice(0, n), slice(n, 2 * n))
        for team, pol, rng in ((BLUE, self.policies[0], rng_blue),
                               (RED, self.policies[1], rng_red)):
            pol.reset(team, r.team_size, r, rng)
        self.course = self.state.fleet.heading.copy()
        self.speed = np.zeros(r.n_boats)
        self.next_decision = 0.0
        self.events: list[tuple[float, str, str, int]] = []

    def decide(self) -> None:
        """Ask both policies for commands (world frame) from the current state."""
        n = self.rules.team_size
        for team, pol in ((BLUE, self.policies[0]), (RED, self.policies[1])):
            obs = observe(self.state, self.rules, team, self.max_speed)
            c, s = pol.act(obs)
            sl = self._team_slices[team]
            c, s = check_action(c, s, n, self.max_speed[sl])
            self.course[sl] = mirror_course(team, c)
            self.speed[sl] = s

    def step(self) -> None:
        """Decide if due, steer tagged boats home, move every boat, apply the rules."""
        st = self.state
        if st.done:
            return
        if st.t >= self.next_decision - 1e-9:
            self.decide()
            self.next_decision += self.decision_period
        course, speed = self.course, self.speed
        if True in st.tagged.tolist():
            course, speed = course.copy(), speed.copy()
            steer_tagged_home(st, self.rules, course, speed, self.max_speed)
        self.dynamics.step(st.fleet, course, speed, self.dt)
        ev = apply_rules(st, self.rules, self.dt)
        if ev:
            t = round(st.t, 6)
            team = st.team
            for b in ev.oob:
                self.events.append((t, "oob", TEAM_NAMES[team[b]], b))
            for a, b in ev.tags:
                self.events.append((t, "tag", TEAM_NAMES[team[a]], b))
            for b in ev.grabs:
                self.events.append((t, "grab", TEAM_NAMES[team[b]], b))
            for b in ev.captures:
                self.events.append((t, "capture", TEAM_NAMES[team[b]], b))

    def play(self) -> GameResult:
        """Run to the end and report."""
        while not self.state.done:
            self.step()
        return self.result()

    def result(self) -> GameResult:
        """The outcome so far."""
        st = self.state

        def pair(a: np.ndarray) -> tuple[int, int]:
            return int(a[0]), int(a[1])

        return GameResult(self.seed, self.names[0], self.names[1], pair(st.score),
                          pair(st.grabs), pair(st.captures), pair(st.tags), pair(st.oob),
                          winner(st), round(st.t, 6), tuple(self.events))


def play_game(blue: TeamPolicy | str, red: TeamPolicy | str, rules: CTFRules | None = None,
              *, seed: int = 0, dt: float = 0.1, decision_hz: float = 4.0) -> GameResult:
    """Play one whole game headless; see :class:`Game`."""
    return Game(blue, red, rules, seed=seed, dt=dt, decision_hz=decision_hz).play()
