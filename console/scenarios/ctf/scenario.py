"""``ctf``: capture the flag, the one engine of the console and of headless games.

The blue boats are the :class:`~console.runtime.Simulation`'s agents. With ``blue =
"cbpa"`` (or its ablation ``no-nod``) the runtime runs their NOD (options attack /
defend) on the inputs of the paper's heuristic and their IvP helm with the
attack/defend behaviours (A_c), all from
:class:`~console.scenarios.ctf.cbpa_team.CBPATeamLogic`. Any other team policy (a
:class:`~console.scenarios.ctf.policy.TeamPolicy`: ``default``, ``rule-based``, or one
given to the constructor) drives the same boats through the same helm with one
behaviour, :class:`~console.scenarios.ctf.behaviors.Steer`, peaking at the policy's
course and speed. The red team lives in the world: :meth:`CTFScenario.world_update`
lets its policy decide at ``red_decision_hz``, moves it with the Heron dynamics and
applies the Aquaticus rules to both teams. ``render()`` draws the field, the flags (home
or carried), the scrimmage line and the red boats, with the score and the game clock
in ``render()["hud"]``; :meth:`CTFScenario.result` is the game's outcome, which
``cbpa batch ctf`` (:func:`~console.scenarios.ctf.game.play_game`) collects.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

import numpy as np

from console.agents.comms import CommsConfig
from console.agents.contacts import Contacts
from console.agents.dynamics import STATE_FIELDS, FleetDynamics, FleetState, get_model
from console.agents.ivp import Behavior, HelmContext
from console.agents.nod import NODParams
from console.scenarios.base import Scenario, VehicleSpec, disc, vehicle_name
from console.scenarios.config import param
from console.scenarios.ctf.behaviors import Steer
from console.scenarios.ctf.cbpa_team import OPTIONS, CBPAParams, CBPATeamLogic, cbpa_params_of
from console.scenarios.ctf.opponents import POLICIES, make_policy
from console.scenarios.ctf.policy import (
    TeamObservation,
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
    GameResult,
    GameState,
    TeamMotion,
    apply_rules,
    start_poses,
    steer_tagged_home,
    team_boats,
    winner,
)

if TYPE_CHECKING:
    from console.messages import Line, MapObject, Region, RenderData
    from console.runtime import Simulation

BLUE_COLOR, RED_COLOR = "#1f5fbf", "#c8102e"

CBPA_TEAMS = ("cbpa", "no-nod")
"""Blue policies that are the runtime's own NOD and helm (the others steer the helm)."""


@dataclass(frozen=True)
class CTFConfig(CBPAParams, CTFRules):
    """The ``ctf`` scenario: every rule parameter, the CBPA team's, and both teams.

    Attributes:
        blue: our team's policy: ``cbpa`` (the runtime's NOD and helm), ``no-nod``
            (the same with the couplings at 0), or ``default`` / ``rule-based``, which
            steer our boats' helm to their courses and speeds.
        red: the red team's policy (``rule-based``, ``default``, ``no-nod``, ``cbpa``).
        red_decision_hz: how often the red policy decides (Hz).
    """

    blue: str = param("cbpa", choices=tuple(POLICIES), help="our team's policy")
    red: str = param("rule-based", choices=tuple(POLICIES), help="the red team's policy")
    red_decision_hz: float = param(4.0, unit="Hz", min=0.1, max=10.0,
                                   help="how often the red policy decides")


def rules_of(config: Any) -> CTFRules:
    """The :class:`CTFRules` part of a config."""
    return CTFRules(**{f.name: getattr(config, f.name) for f in fields(CTFRules)})


def _status_note(g: GameState, b: int) -> str:
    """What boat b's map label adds to its name: "⚑" carrying a flag, "(tagged)"."""
    return " ".join((["⚑"] if g.has_flag[b] else []) + (["(tagged)"] if g.tagged[b] else []))


_POSE = slice(0, 4)
"""The state rows the game reads of each team's fleet: x, y, heading, speed."""
if STATE_FIELDS[_POSE] != ("x", "y", "heading", "speed"):
    raise RuntimeError(f"FleetState rows changed order: {STATE_FIELDS}")


class CTFScenario(Scenario[CTFConfig]):
    """Aquaticus capture the flag: our boats (CBPA or a team policy) against a red policy.

    Args:
        config: the scenario's parameters (defaults if None).
        blue_policy: a team policy that drives our boats instead of ``config.blue``.
        red_policy: a team policy for red instead of ``config.red``.
    """

    name = "ctf"
    title = "Capture the flag (Aquaticus)"
    options = OPTIONS
    # Neither red nor blue: those are the teams' colours (red boats, halves, flags).
    option_colors = ("#f59e0b", "#16a34a")
    legend_markers = (("red team, flags", RED_COLOR), ("red, tagged", "#f4a6b0"),
                      ("blue flag", BLUE_COLOR))

    def __init__(self, config: CTFConfig | None = None, *,
                 blue_policy: TeamPolicy | None = None,
                 red_policy: TeamPolicy | None = None) -> None:
        super().__init__(config)
        self.rules = rules_of(self.config)
        self._given = (blue_policy, red_policy)
        self.logic: CBPATeamLogic | None = None

    @property
    def steered(self) -> bool:
        """Our boats follow a team policy's commands (not the runtime's CBPA team)."""
        return self._given[BLUE] is not None or self.config.blue not in CBPA_TEAMS

    @property
    def team_names(self) -> tuple[str, str]:
        """The two teams' policy names (a given policy's class name)."""
        blue, red = self._given
        return (self.config.blue if blue is None else type(blue).__name__,
                self.config.red if red is None else type(red).__name__)

    # -- structure -----------------------------------------------------------------------
    def vehicles(self, rng: np.random.Generator) -> list[VehicleSpec]:
        """Blue boats at their starts; red starts are drawn now too and kept for reset."""
        self.rules = rules_of(self.config)
        pos, heading = start_poses(self.rules, rng)
        n = self.rules.team_size
        self._red_start = (pos[n:].copy(), heading[n:].copy())
        return [VehicleSpec(vehicle_name(i), self.rules.model, float(pos[i, 0]),
                            float(pos[i, 1]), float(heading[i])) for i in range(n)]

    def nod_params(self) -> NODParams:
        """The authors' attack/defend dissensus (see :class:`CBPAParams`); all couplings
        0 for ``no-nod``."""
        return self.config.nod(influence=self.config.blue != "no-nod")

    def comms_config(self) -> CommsConfig:
        """Team comms at ``comm_range``."""
        return CommsConfig(comm_range=self.config.comm_range)

    def behaviors(self) -> tuple[list[Behavior], np.ndarray]:
        """The CBPA team's behaviours and A_c, or one :class:`Steer` for a team policy."""
        if self.steered:
            self.logic = None
            self.steer = Steer("steer", priority=100.0)
            return [self.steer], np.ones((len(OPTIONS), 1), dtype=int)
        self.logic = CBPATeamLogic(cbpa_params_of(self.config), self.rules,
                                   influence=self.config.blue != "no-nod")
        return self.logic.behaviors((self.rules.field_length, self.rules.field_width))

    # -- per run -----------------------------------------------------------------------
    def reset(self, sim: Simulation, rng: np.random.Generator) -> None:
        """The game state for both teams and fresh team policies."""
        super().reset(sim, rng)
        r, n = self.rules, self.rules.team_size
        self.game = GameState.start(r, rng)
        red_pos, red_heading = self._red_start
        self.red_fleet = FleetState.at(red_pos, red_heading)
        model = get_model(r.model)
        self.red_dynamics = FleetDynamics([model] * n)
        self.max_speed = np.full(2 * n, model.max_speed)
        # Red moves inside the world step, at its last commands (held between decisions).
        self.red = TeamMotion(RED, self.red_fleet, self.red_dynamics, red_heading.copy(),
                              np.zeros(n))
        params = cbpa_params_of(self.config)
        blue, red = self._given
        self.red_policy: TeamPolicy = make_policy(self.config.red, params) if red is None else red
        self.red_policy.reset(RED, n, r, np.random.default_rng(rng.integers(2**63)))
        # None: our boats are the runtime's CBPA team.
        self.blue_policy: TeamPolicy | None = None
        if self.steered:
            self.blue_policy = make_policy(self.config.blue, params) if blue is None else blue
            self.blue_policy.reset(BLUE, n, r, np.random.default_rng(rng.integers(2**63)))
        self.next_red_decision = 0.0
        self.log: list[tuple[float, str, int, int]] = []
        self._obs: tuple[int, TeamObservation] | None = None
        self._b: np.ndarray | None = None
        # Made once: every option is open to our boats, and a steered team has no inputs.
        self._every_option = np.ones((n, len(OPTIONS)), dtype=bool)
        self._no_inputs = np.zeros((n, len(OPTIONS)))
        self._sync(sim)

    def _sync(self, sim: Simulation) -> None:
        """Copy the teams' poses (ours: the runtime's fleet) into the game state."""
        rows, n = self.game.fleet.rows, self.rules.team_size
        rows[_POSE, :n] = sim.state.rows[_POSE]
        rows[_POSE, n:] = self.red_fleet.rows[_POSE]

    def _commands(self, team: int, policy: TeamPolicy, obs: TeamObservation
                  ) -> tuple[np.ndarray, np.ndarray]:
        """A team policy's answer to ``obs`` as world-frame commands (deg, m/s), each (n,)."""
        vmax = self.max_speed[team_boats(self.rules, team)]
        c, s = check_action(*policy.act(obs), self.rules.team_size, vmax)
        return mirror_course(team, c).copy(), s

    def world_update(self, sim: Simulation, dt: float) -> None:
        """Red decides (when due); then one compiled world step (:func:`apply_rules` with
        red moving): red's tagged boats steered home, red's dynamics, and the rules for
        everyone."""
        g, r = self.game, self.rules
        if g.done:
            return
        self._sync(sim)
        if g.t >= self.next_red_decision - 1e-9:
            obs = observe(g, r, RED, self.max_speed)
            self.red.course, self.red.speed = self._commands(RED, self.red_policy, obs)
            self.next_red_decision += 1.0 / self.config.red_decision_hz
        ev = apply_rules(g, r, dt, self.red)
        if ev:
            t = round(g.t, 6)
            self.log += [(t, "oob", b, -1) for b in ev.oob]
            self.log += [(t, "tag", b, a) for a, b in ev.tags]
            self.log += [(t, "grab", b, -1) for b in ev.grabs]
            self.log += [(t, "capture", b, -1) for b in ev.captures]

    def _observation(self, sim: Simulation) -> TeamObservation:
        """Blue's view this tick (cached per tick)."""
        if self._obs is None or self._obs[0] != sim.tick_count:
            self._sync(sim)
            self._obs = (sim.tick_count, observe(self.game, self.rules, BLUE, self.max_speed))
        return self._obs[1]

    def inputs(self, sim: Simulation, contacts: Contacts) -> np.ndarray:
        """b_i = (f_i, −f_i): the paper's f_ave / f_net heuristic from the game state
        (0 when a team policy steers our boats: their opinions steer nothing).

        The team reads the game at its decision rate, as red does: the inputs are
        computed at the ticks where the helm decides (4 Hz) and held in between.
        """
        if self.logic is None:
            return self._no_inputs
        if self._b is None or sim.t >= sim.next_helm_t - 1e-9:
            f = self.logic.inputs(self._observation(sim))
            self._b = np.column_stack([f, -f])
        return self._b

    def available_options(self, sim: Simulation) -> np.ndarray:
        """Attack and defend are always open to each of our boats, (N, 2) bool (one array,
        made at reset; the runtime reads it and changes nothing in it)."""
        return self._every_option

    def configure_helm(self, sim: Simulation, ctx: HelmContext) -> None:
        """Targets and masks of the attack/defend behaviours for this tick, or the team
        policy's courses and speeds."""
        obs = self._observation(sim)
        if self.blue_policy is not None:
            course, speed = self._commands(BLUE, self.blue_policy, obs)
            # Tagged boats run home whatever the policy asks.
            steer_tagged_home(self.game, self.rules, BLUE, course, speed,
                              self.max_speed[: self.rules.team_size])
            self.steer.set_command(course, speed)
            self.steer.set_enabled(np.ones(sim.n_agents, dtype=bool))
            return
        assert self.logic is not None  # not steered: the CBPA team's logic
        self.logic.configure(obs, np.asarray(ctx.option))

    def set_config(self, config: Any) -> None:
        """Tunable CBPA parameters change the team logic at the next tick."""
        super().set_config(config)
        if self.logic is not None:
            self.logic.params = cbpa_params_of(config)

    def finished(self, sim: Simulation) -> bool:
        """The game clock ran out."""
        return bool(getattr(self, "game", None) is not None and self.game.done)

    # -- outputs ---------------------------------------------------------------------------
    def metrics(self, sim: Simulation) -> dict[str, Any]:
        """Score, grabs, captures, tags and out-of-bounds per team, the winner so far."""
        g = self.game

        def team(a: np.ndarray) -> dict[str, int]:
            return {"blue": int(a[BLUE]), "red": int(a[RED])}

        return {"game_time_s": round(g.t, 3), "score": team(g.score), "grabs": team(g.grabs),
                "captures": team(g.captures), "tags": team(g.tags), "oob": team(g.oob),
                "winner": winner(g), "done": bool(g.done), "blue_policy": self.team_names[0],
                "red_policy": self.team_names[1], "events": self.events(sim)}

    def _boat_name(self, sim: Simulation, b: int) -> str:
        """Boat b's name: ours by the runtime's names, theirs ``red-1`` …"""
        n = self.rules.team_size
        return sim.names[b] if b < n else f"red-{b - n + 1}"

    def events(self, sim: Simulation) -> list[dict[str, Any]]:
        """Every grab, capture, tag and out-of-bounds so far, in order, as
        {t (s), kind, boat (name), by (the tagger's name, tags only)}."""
        out: list[dict[str, Any]] = []
        for t, kind, b, by in self.log:
            e: dict[str, Any] = {"t": t, "kind": kind}
            if by >= 0:
                e["by"] = self._boat_name(sim, by)
            e["boat"] = self._boat_name(sim, b)
            out.append(e)
        return out

    def result(self, sim: Simulation) -> GameResult:
        """The game's outcome so far (the run's seed, both policies' names)."""
        g = self.game

        def pair(a: np.ndarray) -> tuple[int, int]:
            return int(a[BLUE]), int(a[RED])

        team = g.team
        events = tuple((t, kind, TEAM_NAMES[team[b if by < 0 else by]], b)
                       for t, kind, b, by in self.log)
        return GameResult(sim.seed, *self.team_names, pair(g.score), pair(g.grabs),
                          pair(g.captures), pair(g.tags), pair(g.oob), winner(g),
                          round(g.t, 6), events)

    def summary(self, metrics: dict[str, Any]) -> str:
        """Score and winner (or the clock, mid-game), then grabs, captures, tags and
        out-of-bounds as blue/red."""
        def pair(key: str) -> str:
            return f"{metrics[key]['blue']}/{metrics[key]['red']}"

        sc, lead = metrics["score"], metrics["winner"]
        clock = f"game clock {metrics['game_time_s']:.0f} s"
        if metrics["done"]:
            verdict = "tie" if lead == "tie" else f"{lead} wins"
        else:
            verdict = clock if lead == "tie" else f"{clock}, {lead} ahead"
        return (f"blue {sc['blue']} – {sc['red']} red ({verdict}) against "
                f"{metrics['red_policy']}; blue/red grabs {pair('grabs')}, captures "
                f"{pair('captures')}, tags {pair('tags')}, out of bounds {pair('oob')}")

    def mission_duration(self) -> float | None:
        """The config's ``duration`` (s)."""
        return float(self.config.duration)

    def render(self, sim: Simulation) -> RenderData:
        """Field, halves, flags (home or carried), scrimmage line, red boats, HUD."""
        g, r, n = self.game, self.rules, self.rules.team_size
        L, W, s = r.field_length, r.field_width, r.scrimmage_x
        regions: list[Region] = [
            {"name": "blue half", "color": BLUE_COLOR, "fill": True,
             "points": [[0.0, 0.0], [s, 0.0], [s, W], [0.0, W]]},
            {"name": "red half", "color": RED_COLOR, "fill": True,
             "points": [[s, 0.0], [L, 0.0], [L, W], [s, W]]},
        ]
        for k, color, label in ((BLUE, BLUE_COLOR, "blue"), (RED, RED_COLOR, "red")):
            fx, fy = r.flags[k]
            regions.append({"name": f"{label} grab zone", "label": "", "color": color,
                            "fill": False, "points": disc(float(fx), float(fy), r.grab_radius,
                                                          32)})
        objects: list[MapObject] = []
        for k, color, label in ((BLUE, BLUE_COLOR, "blue flag"), (RED, RED_COLOR, "red flag")):
            carrier = int(g.flag_carrier[k])
            x, y = (r.flags[k] if carrier < 0 else (g.fleet.x[carrier], g.fleet.y[carrier]))
            objects.append({"name": label, "kind": "flag", "x": float(x), "y": float(y),
                            "heading": 0.0, "color": color, "home": carrier < 0,
                            "carried_by": (None if carrier < 0
                                           else self._boat_name(sim, carrier)),
                            # a carried flag rides on its carrier, whose label has the ⚑
                            "label": None if carrier < 0 else "",
                            "radius": r.grab_radius})
        for j in range(n):
            b = n + j
            # Tagged boats are drawn pale, carriers carry the flag in their name.
            note = _status_note(g, b)
            label = f"red-{j + 1}" + (f" {note}" if note else "")
            objects.append({"name": label, "kind": "boat", "team": "red",
                            "x": float(g.fleet.x[b]), "y": float(g.fleet.y[b]),
                            "heading": float(g.fleet.heading[b]),
                            "speed": float(g.fleet.speed[b]),
                            "color": self.legend_markers[1][1] if g.tagged[b] else RED_COLOR,
                            "tagged": bool(g.tagged[b]), "has_flag": bool(g.has_flag[b]),
                            "tag_ready": bool(g.cooldown[b] >= r.tag_cooldown)})
        lines: list[Line] = [
            {"name": "scrimmage", "color": "#ffffff", "points": [[s, 0.0], [s, W]]},
            {"name": "boundary", "color": "#888888",
             "points": [[0.0, 0.0], [L, 0.0], [L, W], [0.0, W], [0.0, 0.0]]}]
        left = max(0.0, r.duration - g.t)

        def mmss(seconds: float) -> str:
            whole = round(seconds)
            return f"{whole // 60:d}:{whole % 60:02d}"

        hud = {
            "score": {"blue": int(g.score[BLUE]), "red": int(g.score[RED])},
            "game_clock": (f"{mmss(g.t)} (final)" if g.done
                           else f"{mmss(g.t)} ({mmss(left)} left)"),
            "grabs": {"blue": int(g.grabs[BLUE]), "red": int(g.grabs[RED])},
            "captures": {"blue": int(g.captures[BLUE]), "red": int(g.captures[RED])},
            "tags": {"blue": int(g.tags[BLUE]), "red": int(g.tags[RED])},
            "blue_tagged": [sim.names[i] for i in range(n) if g.tagged[i]],
            "blue_has_flag": [sim.names[i] for i in range(n) if g.has_flag[i]],
            "red_tagged": [f"red-{j + 1}" for j in range(n) if g.tagged[n + j]],
            "red_has_flag": [f"red-{j + 1}" for j in range(n) if g.has_flag[n + j]],
            "attack_defend": {sim.names[i]: float(sim.Z[i, 0]) for i in range(n)},
            "blue_policy": self.team_names[0], "red_policy": self.team_names[1],
        }
        # Our boats' map labels say what the red boats' names say: carrying, tagged.
        notes = {sim.names[i]: _status_note(g, i) for i in range(n)
                 if g.has_flag[i] or g.tagged[i]}
        return {"regions": regions, "objects": objects, "lines": lines,
                "bounds": [-10.0, -10.0, L + 10.0, W + 10.0], "hud": hud,
                "vehicle_notes": notes}
