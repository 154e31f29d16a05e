"""``ctf``: the console adapter of capture the flag.

The blue CBPA boats are the :class:`~console.runtime.Simulation`'s agents: the runtime
runs their NOD (options attack / defend) on the inputs of the paper's heuristic and
their IvP helm with the attack/defend behaviours (A_c), all from
:class:`~console.scenarios.ctf.cbpa_team.CBPATeamLogic` — the same code the fast
headless game uses. The red team lives in the world: :meth:`CTFScenario.world_update`
lets its policy decide at 4 Hz, moves it with the Heron dynamics and applies the
Aquaticus rules to both teams. ``render()`` draws the field, the flags (home or
carried), the scrimmage line and the red boats, with the score and the game clock in
``render()["hud"]``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

import numpy as np

from console.agents.comms import CommsConfig
from console.agents.contacts import Contacts
from console.agents.dynamics import FleetDynamics, FleetState, get_model
from console.agents.ivp import Behavior, HelmContext
from console.agents.nod import NODParams
from console.scenarios.base import Scenario, VehicleSpec, disc, vehicle_name
from console.scenarios.config import param
from console.scenarios.ctf.cbpa_team import OPTIONS, CBPAParams, CBPATeamLogic, cbpa_params_of
from console.scenarios.ctf.game import POLICIES, make_policy
from console.scenarios.ctf.policy import TeamObservation, check_action, mirror_course, observe
from console.scenarios.ctf.rules import (
    BLUE,
    RED,
    CTFRules,
    GameState,
    apply_rules,
    start_poses,
    steer_tagged_home,
    winner,
)

if TYPE_CHECKING:
    from console.runtime import Simulation

BLUE_COLOR, RED_COLOR = "#1f5fbf", "#c8102e"


@dataclass(frozen=True)
class CTFConfig(CBPAParams, CTFRules):
    """The ``ctf`` scenario: every rule parameter, the CBPA team's, and the opponent.

    Attributes:
        red: the red team's policy (``rule-based``, ``default``, ``no-nod``, ``cbpa``).
        red_decision_hz: how often the red policy decides (Hz).
    """

    red: str = param("rule-based", choices=tuple(POLICIES), help="the red team's policy")
    red_decision_hz: float = param(4.0, unit="Hz", min=0.1, max=10.0,
                                   help="how often the red policy decides")


def rules_of(config: Any) -> CTFRules:
    """The :class:`CTFRules` part of a config."""
    return CTFRules(**{f.name: getattr(config, f.name) for f in fields(CTFRules)})


def _status_note(g: GameState, b: int) -> str:
    """What boat b's map label adds to its name: "⚑" carrying a flag, "(tagged)"."""
    return " ".join((["⚑"] if g.has_flag[b] else []) + (["(tagged)"] if g.tagged[b] else []))


class CTFScenario(Scenario):
    """Aquaticus capture the flag: blue CBPA boats against a red team policy."""

    name = "ctf"
    title = "Capture the flag (Aquaticus)"
    Config = CTFConfig
    options = OPTIONS
    # Neither red nor blue: those are the teams' colours (red boats, halves, flags).
    option_colors = ("#f59e0b", "#16a34a")

    config: CTFConfig

    def __init__(self, config: CTFConfig | None = None) -> None:
        super().__init__(config)
        self.rules = rules_of(self.config)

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
        """The authors' attack/defend dissensus (see :class:`CBPAParams`)."""
        return self.config.nod()

    def comms_config(self) -> CommsConfig:
        """Team comms at ``comm_range``."""
        return CommsConfig(comm_range=self.config.comm_range)

    def behaviors(self) -> tuple[list[Behavior], np.ndarray]:
        """The CBPA team's behaviours and A_c."""
        self.logic = CBPATeamLogic(cbpa_params_of(self.config), self.rules)
        return self.logic.behaviors((self.rules.field_length, self.rules.field_width))

    # -- per run -----------------------------------------------------------------------
    def reset(self, sim: Simulation, rng: np.random.Generator) -> None:
        """The game state for both teams and a fresh red policy."""
        super().reset(sim, rng)
        r, n = self.rules, self.rules.team_size
        self.game = GameState.start(r, rng)
        red_pos, red_heading = self._red_start
        self.red_fleet = FleetState.at(red_pos, red_heading)
        model = get_model(r.model)
        self.red_dynamics = FleetDynamics([model] * n)
        self.max_speed = np.full(2 * n, model.max_speed)
        self.red_policy = make_policy(self.config.red, cbpa_params_of(self.config))
        self.red_policy.reset(RED, n, r, np.random.default_rng(rng.integers(2**63)))
        self.red_course = red_heading.copy()
        self.red_speed = np.zeros(n)
        self.next_red_decision = 0.0
        self.events: list[dict[str, Any]] = []
        self._obs: tuple[int, TeamObservation] | None = None
        self._sync(sim)

    def _sync(self, sim: Simulation) -> None:
        """Copy both fleets' poses into the game state."""
        n, f = self.rules.team_size, self.game.fleet
        st, red = sim.state, self.red_fleet
        f.x[:n], f.y[:n], f.heading[:n], f.speed[:n] = st.x, st.y, st.heading, st.speed
        f.x[n:], f.y[n:], f.heading[n:], f.speed[n:] = red.x, red.y, red.heading, red.speed

    def world_update(self, sim: Simulation, dt: float) -> None:
        """Red decides (when due) and moves; then the rules for everyone."""
        g, r, n = self.game, self.rules, self.rules.team_size
        if g.done:
            return
        self._sync(sim)
        if g.t >= self.next_red_decision - 1e-9:
            obs = observe(g, r, RED, self.max_speed)
            c, s = self.red_policy.act(obs)
            c, s = check_action(c, s, n, self.max_speed[n:])
            self.red_course, self.red_speed = mirror_course(RED, c), s
            self.next_red_decision += 1.0 / self.config.red_decision_hz
        course, speed = self.red_course.copy(), self.red_speed.copy()
        sub = GameState(self.red_fleet, g.team[n:], g.tagged[n:], g.has_flag[n:],
                        g.cooldown[n:])
        steer_tagged_home(sub, r, course, speed, self.max_speed[n:])
        self.red_dynamics.step(self.red_fleet, course, speed, dt)
        self._sync(sim)
        ev = apply_rules(g, r, dt)
        if ev:
            def name(b: int) -> str:
                return sim.names[b] if b < n else f"red-{b - n + 1}"

            t = round(g.t, 3)
            for b in ev.oob:
                self.events.append({"t": t, "kind": "oob", "boat": name(b)})
            for a, b in ev.tags:
                self.events.append({"t": t, "kind": "tag", "by": name(a), "boat": name(b)})
            for b in ev.grabs:
                self.events.append({"t": t, "kind": "grab", "boat": name(b)})
            for b in ev.captures:
                self.events.append({"t": t, "kind": "capture", "boat": name(b)})

    def _observation(self, sim: Simulation) -> TeamObservation:
        """Blue's view this tick (cached per tick)."""
        if self._obs is None or self._obs[0] != sim.tick_count:
            self._sync(sim)
            self._obs = (sim.tick_count, observe(self.game, self.rules, BLUE, self.max_speed))
        return self._obs[1]

    def inputs(self, sim: Simulation, contacts: Contacts) -> np.ndarray:
        """b_i = (f_i, −f_i): the paper's f_ave / f_net heuristic from the game state."""
        f = self.logic.inputs(self._observation(sim))
        return np.column_stack([f, -f])

    def configure_helm(self, sim: Simulation, ctx: HelmContext) -> None:
        """Targets and masks of the attack/defend behaviours for this tick."""
        self.logic.configure(self._observation(sim), np.asarray(ctx.option))

    def set_config(self, config: Any) -> None:
        """Tunable CBPA parameters change the team logic at the next tick."""
        super().set_config(config)
        if hasattr(self, "logic"):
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
                "winner": winner(g), "done": bool(g.done), "red_policy": self.config.red,
                "events": list(self.events)}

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

    def render(self, sim: Simulation) -> dict[str, Any]:
        """Field, halves, flags (home or carried), scrimmage line, red boats, HUD."""
        g, r, n = self.game, self.rules, self.rules.team_size
        L, W, s = r.field_length, r.field_width, r.scrimmage_x
        regions = [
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
        objects: list[dict[str, Any]] = []
        for k, color, label in ((BLUE, BLUE_COLOR, "blue flag"), (RED, RED_COLOR, "red flag")):
            carrier = int(g.flag_carrier[k])
            x, y = (r.flags[k] if carrier < 0 else (g.fleet.x[carrier], g.fleet.y[carrier]))
            objects.append({"name": label, "kind": "flag", "x": float(x), "y": float(y),
                            "heading": 0.0, "color": color, "home": carrier < 0,
                            "carried_by": None if carrier < 0 else (
                                sim.names[carrier] if carrier < n else f"red-{carrier - n + 1}"),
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
                            "color": "#f4a6b0" if g.tagged[b] else RED_COLOR,
                            "tagged": bool(g.tagged[b]), "has_flag": bool(g.has_flag[b]),
                            "tag_ready": bool(g.cooldown[b] >= r.tag_cooldown)})
        lines = [{"name": "scrimmage", "color": "#ffffff", "points": [[s, 0.0], [s, W]]},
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
            "red_policy": self.config.red,
        }
        # Our boats' map labels say what the red boats' names say: carrying, tagged.
        notes = {sim.names[i]: _status_note(g, i) for i in range(n)
                 if g.has_flag[i] or g.tagged[i]}
        return {"regions": regions, "objects": objects, "lines": lines,
                "bounds": [-10.0, -10.0, L + 10.0, W + 10.0], "hud": hud,
                "vehicle_notes": notes}
