"""Capture the flag: wall time of a whole 600 s game, and how it grows with team size.

    python benchmarks/bench_ctf.py [--duration 600] [--sizes 3 6 10] [--red rule-based] [--cpu]

For each team size it plays one seeded game (blue CBPA against ``--red``) on the one
engine the console runs — ``Simulation(CTFScenario)`` ticked to the end at 10 Hz: red's
policy at 4 Hz, our helm at the runtime's rate, comms, NOD, dynamics and rules every
tick — in this process on one core, and measures in the same run the floor the game
cannot go below: the Heron dynamics of the same fleet stepped alone for the same number
of ticks with the same arrays. ``decide s`` is the time in both teams' decisions (our
inputs, behaviour set-up and helm; red's policy), also printed by part.

A second floor, the **loop floor**, is the same game with both teams holding still
(every boat's command is course 0, speed 0 at every decision): the runtime's tick —
world and rules, comms, NOD, the helm on one steering behaviour, the dynamics — with
no team logic. What the game takes above it is what the two teams' decisions cost.

The physics floor steps the dynamics the way the game does: ``FleetDynamics.step``, one
call of the compiled fleet kernel per tick for every boat of the game. It is far lower
than the per-boat Python loop it replaced (one session's ``×floor`` figures are not
comparable with those measured before it). Before anything is timed, the first 60 s of
the same game (and 5 s of the idle one) load the compiled kernels from numba's cache.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from console.agents.dynamics import FleetDynamics, FleetState, get_model
from console.scenarios.ctf.game import Game
from console.scenarios.ctf.rules import CTFRules

clock: Callable[[], float] = time.perf_counter
"""The clock every figure is read from (``--cpu``: the process's CPU time, which on a
shared machine leaves out the time spent waiting for a core; the game is one thread)."""


def _floor(n_boats: int, ticks: int, dt: float) -> float:
    """Seconds to step the fleet's dynamics alone ``ticks`` times, as the game does."""
    dyn = FleetDynamics([get_model("heron")] * n_boats)
    state = FleetState.at(np.zeros((n_boats, 2)), np.zeros(n_boats))
    course = np.linspace(0.0, 350.0, n_boats)
    speed = np.full(n_boats, 2.0)
    t0 = clock()
    for _ in range(ticks):
        dyn.step(state, course, speed, dt)
    return clock() - t0


class _HoldStill:
    """A team policy that asks every boat for course 0, speed 0 (the loop floor)."""

    def reset(self, team: int, n_boats: int, rules: CTFRules,
              rng: np.random.Generator) -> None:
        self.n = n_boats

    def act(self, obs: object) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(self.n), np.zeros(self.n)


def _loop_floor(team_size: int, duration: float, seed: int) -> float:
    """Seconds to play the game with both teams holding still."""
    game = Game(_HoldStill(), _HoldStill(), CTFRules(team_size=team_size, duration=duration),
                seed=seed)
    t0 = clock()
    game.play()
    return clock() - t0


LOOP_STAGES = ("world", "comms", "agents", "helm", "vehicles")
"""The stages of the loop floor's tick that ``--stages`` times (the rest is the runtime's
own bookkeeping): the scenario's world update (red's decision, the compiled world step),
the comms exchange, the agents' NOD step, the helm (its set-up and decision), the
vehicles' dynamics."""


def _loop_stages(team_size: int, duration: float, seed: int) -> dict[str, float]:
    """µs a tick of each stage of the loop floor's game (:data:`LOOP_STAGES`, and
    ``rest``, ``tick``), timed by wrappers around each stage's call (a few tenths of a
    µs each of their own)."""
    game = Game(_HoldStill(), _HoldStill(), CTFRules(team_size=team_size, duration=duration),
                seed=seed)
    sc, sim = game.scenario, game.sim
    spent = dict.fromkeys(LOOP_STAGES, 0.0)
    for stage, obj, name in (("world", sc, "world_update"), ("comms", sim.comms, "exchange"),
                             ("agents", sim, "_agents_update"),
                             ("helm", sc, "configure_helm"), ("helm", sim.helm, "decide"),
                             ("vehicles", sim.backend, "step")):
        setattr(obj, name, _timed(spent, stage, getattr(obj, name)))
    t0 = clock()
    game.play()
    total = clock() - t0
    per_tick = 1e6 / sim.tick_count
    out = {k: v * per_tick for k, v in spent.items()}
    out["rest"] = (total - sum(spent.values())) * per_tick
    out["tick"] = total * per_tick
    return out


def _timed(spent: dict[str, float], part: str, fn: Callable[..., Any]) -> Callable[..., Any]:
    """``fn``, adding the seconds each call takes to ``spent[part]``."""
    def run(*args: Any, **kwargs: Any) -> Any:
        t = clock()
        out = fn(*args, **kwargs)
        spent[part] += clock() - t
        return out
    return run


def _time_decisions(game: Game) -> dict[str, float]:
    """Accumulate, in the returned dict, the seconds the teams spend deciding, by part:
    our inputs, our behaviours' set-up (``configure_helm``), our helm, red's policy."""
    spent = dict.fromkeys(DECISION_PARTS, 0.0)
    sc, sim = game.scenario, game.sim
    for part, obj, name in (("inputs", sc, "inputs"), ("configure", sc, "configure_helm"),
                            ("helm", sim.helm, "decide"), ("red", sc.red_policy, "act")):
        setattr(obj, name, _timed(spent, part, getattr(obj, name)))
    return spent


DECISION_PARTS = ("inputs", "configure", "helm", "red")
"""The parts of ``decide s``: our inputs, our behaviours' set-up, our helm, red's policy."""


def _warm_up(team_size: int, red: str, seed: int) -> None:
    """Play the first 60 s of the same game (the teams meet) and 5 s of the idle one: the
    compiled kernels they call are loaded from numba's cache (tens of ms each, once per
    process) before anything is timed."""
    Game("cbpa", red, CTFRules(team_size=team_size, duration=60.0), seed=seed).play()
    Game(_HoldStill(), _HoldStill(), CTFRules(team_size=team_size, duration=5.0),
         seed=seed).play()


def bench(team_size: int, duration: float, red: str, seed: int = 0, *,
          stages: bool = False) -> dict[str, float]:
    """One game's wall time and its physics floor (and with ``stages``, the loop floor's
    tick by stage, µs: ``loop_<stage>_us``)."""
    _warm_up(team_size, red, seed)
    rules = CTFRules(team_size=team_size, duration=duration)
    game = Game("cbpa", red, rules, seed=seed)
    decide = _time_decisions(game)
    t0 = clock()
    res = game.play()
    wall = clock() - t0
    ticks = round(duration / game.sim.dt)
    floor = _floor(rules.n_boats, ticks, game.sim.dt)
    loop = _loop_floor(team_size, duration, seed)
    split = ({f"loop_{k}_us": v for k, v in _loop_stages(team_size, duration, seed).items()}
             if stages else {})
    return {**split, "team_size": team_size, "wall_s": wall, "decide_s": sum(decide.values()),
            **{f"{part}_s": decide[part] for part in DECISION_PARTS},
            "physics_floor_s": floor, "loop_floor_s": loop, "ratio_to_floor": wall / floor,
            "realtime_factor": duration / wall, "ticks": ticks,
            "boat_steps_per_s": ticks * rules.n_boats / wall,
            "score_blue": res.score[0], "score_red": res.score[1]}


def main(argv: list[str] | None = None) -> dict[str, object]:
    """Run the benchmark, print a table and return the figures."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=600.0, help="game length (s)")
    ap.add_argument("--sizes", type=int, nargs="+", default=[3, 6, 10], help="team sizes")
    ap.add_argument("--red", default="rule-based", help="red team policy")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cpu", action="store_true",
                    help="time with the process's CPU clock instead of the wall clock")
    ap.add_argument("--stages", action="store_true",
                    help="also time the loop floor's tick by stage (µs a tick)")
    args = ap.parse_args(argv)
    global clock
    clock = time.process_time if args.cpu else time.perf_counter
    rows = [bench(n, args.duration, args.red, args.seed, stages=args.stages)
            for n in args.sizes]
    print(f"CTF: one {args.duration:.0f} s game, blue cbpa vs red {args.red}, one core, "
          f"{'CPU' if args.cpu else 'wall'} seconds")
    game = "cpu s" if args.cpu else "wall s"
    print(f"{'team':>5} {game:>8} {'decide s':>9} {'loop s':>7} {'floor s':>8} "
          f"{'×floor':>7} {'×real':>7} {'boat-steps/s':>13}")
    for r in rows:
        print(f"{r['team_size']:>3}v{r['team_size']:<2}{r['wall_s']:>8.2f} "
              f"{r['decide_s']:>9.2f} {r['loop_floor_s']:>7.2f} {r['physics_floor_s']:>8.2f} "
              f"{r['ratio_to_floor']:>7.2f} {r['realtime_factor']:>7.0f} "
              f"{r['boat_steps_per_s']:>13.0f}")
    print("decide s by part: " + ", ".join(
        f"{r['team_size']}v{r['team_size']} "
        + " ".join(f"{part} {r[f'{part}_s']:.2f}" for part in DECISION_PARTS) for r in rows))
    if args.stages:
        print("loop floor, µs a tick by stage: " + "; ".join(
            f"{r['team_size']}v{r['team_size']} " + " ".join(
                f"{k} {r[f'loop_{k}_us']:.1f}" for k in (*LOOP_STAGES, "rest", "tick"))
            for r in rows))
    base = rows[0]["wall_s"]
    for r in rows[1:]:
        print(f"{r['team_size']}v{r['team_size']} takes {r['wall_s'] / base:.2f}× the "
              f"{rows[0]['team_size']}v{rows[0]['team_size']} game")
    return {"duration_s": args.duration, "red": args.red, "rows": rows}


if __name__ == "__main__":
    main()
