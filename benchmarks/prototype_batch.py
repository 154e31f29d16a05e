"""The two ways to speed up many small games, measured: a batch axis vs compiled kernels.

Issue 15 asked for a measured prototype of each before choosing:

(a) **batch axis** — many games stepped as one array program (the VMAS way): the fleet
    dynamics of B six-boat games as one (6·B)-boat array update, and the team NOD of B
    three-boat teams as one block-diagonal network;
(b) **compiled kernels** — the same update compiled (numba), called once per game.

Run it on the commit you want to measure; on a commit before the compiled kernels
(c189ca0) the same calls run the numpy array code that was there:

    python benchmarks/prototype_batch.py                       # this checkout
    git worktree add /tmp/old c189ca0
    PYTHONPATH=/tmp/old python benchmarks/prototype_batch.py   # the numpy array code

Each figure is the best of ``--repeats`` runs of ``--ticks`` steps, in ns per boat-step
(dynamics) or agent-step (NOD). docs/architecture.md has the figures and the decision.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from console.agents.dynamics import FleetDynamics, FleetState, get_model
from console.scenarios.ctf.cbpa_team import CBPAParams


def _best(fn: Callable[[], object], ticks: int, repeats: int) -> float:
    """Best wall time (s) of ``ticks`` calls of fn, over ``repeats`` runs."""
    fn()
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(ticks):
            fn()
        best = min(best, time.perf_counter() - t0)
    return best


def dynamics(boats: int, games: int, ticks: int, repeats: int) -> dict[str, float]:
    """ns per boat-step: one call per game vs one call for the whole batch."""
    step_name = "step_unchecked" if hasattr(FleetDynamics, "step_unchecked") else "step"
    heron = get_model("heron")

    def fleet(n: int) -> Callable[[], None]:
        dyn = FleetDynamics([heron] * n)
        st = FleetState.at(np.zeros((n, 2)), np.zeros(n))
        course, speed = np.linspace(0.0, 350.0, n), np.full(n, 2.0)
        step = getattr(dyn, step_name)
        return lambda: step(st, course, speed, 0.1)

    one = fleet(boats)
    batch = fleet(boats * games)
    batch_ticks = max(1, ticks // games)
    per_game = _best(one, ticks, repeats) / (ticks * boats)
    batched = _best(batch, batch_ticks, repeats) / (batch_ticks * boats * games)
    return {"per_game_ns": per_game * 1e9, "batched_ns": batched * 1e9}


def team_nod(boats: int, games: int, ticks: int, repeats: int) -> dict[str, float]:
    """ns per agent-step of the CTF team's RK4 opinion step, per team vs block-diagonal."""
    try:
        from console.agents.nod import AgentParams
        from console.scenarios.ctf.cbpa_team import team_nod_step

        def stepper(n: int, A: np.ndarray) -> Callable[[], object]:
            p = AgentParams.from_nod(CBPAParams().nod(), n)
            z, u, f = np.full(n, 0.1), np.full(n, 0.7), np.zeros(n)
            return lambda: team_nod_step(z, u, f, A, p, 0.25)
    except ImportError:  # before the one integrator: the numpy scalar step
        from console.scenarios.ctf.cbpa_team import scalar_nod_step

        def stepper(n: int, A: np.ndarray) -> Callable[[], object]:
            p = CBPAParams().nod()
            z, u, f = np.full(n, 0.1), np.full(n, 0.7), np.zeros(n)
            return lambda: scalar_nod_step(z, u, f, A, p, 0.25)

    team = np.ones((boats, boats)) - np.eye(boats)
    one = stepper(boats, team)
    batch = stepper(boats * games, np.kron(np.eye(games), team))
    batch_ticks = max(1, ticks // games)
    per_game = _best(one, ticks, repeats) / (ticks * boats)
    batched = _best(batch, batch_ticks, repeats) / (batch_ticks * boats * games)
    return {"per_game_ns": per_game * 1e9, "batched_ns": batched * 1e9}


def main(argv: list[str] | None = None) -> None:
    """Print both prototypes' figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--games", type=int, default=200)
    ap.add_argument("--ticks", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    d = dynamics(6, args.games, args.ticks, args.repeats)
    z = team_nod(3, args.games, args.ticks, args.repeats)
    print(f"{'ns per boat-step':<34} {'one game per call':>18} {'batch of ' + str(args.games):>14}")
    print(f"{'fleet dynamics, 6 boats a game':<34} {d['per_game_ns']:>18.0f} "
          f"{d['batched_ns']:>14.0f}")
    print(f"{'team NOD (RK4), 3 boats a team':<34} {z['per_game_ns']:>18.0f} "
          f"{z['batched_ns']:>14.0f}")


if __name__ == "__main__":
    main()
