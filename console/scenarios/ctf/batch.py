"""Many seeded games in parallel, and the paper's results table (Table II of §VIII).

``run_batch("cbpa", "rule-based", games=200, seed=0, workers=2)`` plays games with
seeds ``seed … seed + games − 1`` on a local process pool and summarises them from the
blue team's side: games, win %, tie %, mean grabs, grabs allowed, captures and
captures allowed, each with a 95 % confidence interval (Wilson for the rates, a seeded
percentile bootstrap for the means). :func:`evaluate` does it against several
opponents; ``cbpa batch ctf`` is the command line.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from itertools import product
from typing import Any

import numpy as np

from console.scenarios.ctf.cbpa_team import CBPAParams
from console.scenarios.ctf.game import POLICIES, Game, play_game
from console.scenarios.ctf.rules import CTFRules, GameResult
from console.stats import bootstrap_mean, wilson

PAPER_WIN_RATES = {"default": 0.890, "rule-based": 0.650, "no-nod": 0.506}
"""The paper's CBPA win rates over 200 simulated games (Table II)."""


@dataclass(frozen=True)
class Estimate:
    """A rate or a mean per game with its 95 % confidence interval (lo, hi)."""

    value: float
    ci: tuple[float, float]


@dataclass(frozen=True)
class Summary:
    """One row of the results table, from the blue team's side.

    Attributes:
        blue, red: policy names.
        games: games played.
        wins, ties, losses: counts.
        win_rate, tie_rate: fractions with Wilson 95 % intervals.
        grabs, grabs_allowed, captures, captures_allowed, tags, tags_allowed: means
            per game with bootstrap 95 % intervals.
        net: (wins − losses) / games, the mean of +1 a win, 0 a tie, −1 a loss, with
            a bootstrap 95 % interval (above 0: blue is the better team).
    """

    blue: str
    red: str
    games: int
    wins: int
    ties: int
    losses: int
    win_rate: Estimate
    tie_rate: Estimate
    grabs: Estimate
    grabs_allowed: Estimate
    captures: Estimate
    captures_allowed: Estimate
    tags: Estimate
    tags_allowed: Estimate
    net: Estimate

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able values: each estimate as ``name`` and ``name_ci`` [lo, hi]."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, Estimate):
                out[f.name], out[f"{f.name}_ci"] = v.value, list(v.ci)
            else:
                out[f.name] = v
        return out


def summarise(results: Sequence[GameResult]) -> Summary:
    """The table row of a set of games between the same two policies."""
    if not results:
        raise ValueError("summarise needs at least one game")
    n = len(results)
    wins = sum(r.winner == "blue" for r in results)
    ties = sum(r.winner == "tie" for r in results)
    means = {}
    # per counter, ours (side 0) and allowed (side 1); each bootstrap has its own seed
    for salt, (key, side) in enumerate(product(("grabs", "captures", "tags"), (0, 1)), 1):
        a = np.array([getattr(r, key)[side] for r in results], dtype=float)
        means[f"{key}_allowed" if side else key] = Estimate(float(a.mean()),
                                                            bootstrap_mean(a, seed=salt))
    outcome = np.array([{"blue": 1.0, "red": -1.0}.get(r.winner, 0.0) for r in results])
    net = Estimate(float(outcome.mean()), bootstrap_mean(outcome, seed=7))
    return Summary(results[0].blue, results[0].red, n, wins, ties, n - wins - ties,
                   Estimate(wins / n, wilson(wins, n)), Estimate(ties / n, wilson(ties, n)),
                   **means, net=net)


def _play(args: tuple[str, str, CTFRules, int]) -> GameResult:
    blue, red, rules, seed = args
    return play_game(blue, red, rules, seed=seed)


def run_batch(blue: str, red: str, *, games: int = 200, seed: int = 0, workers: int = 1,
              rules: CTFRules | None = None,
              progress: Callable[[int, int], None] | None = None,
              mapper: Callable[..., list[Any]] | None = None) -> list[GameResult]:
    """Play ``games`` seeded games (seeds seed … seed + games − 1), in parallel.

    Args:
        blue, red: policy names (see :data:`~console.scenarios.ctf.game.POLICIES`).
        games: how many games.
        seed: the first seed.
        workers: processes, used with ``mapper`` (the model itself starts none).
        rules: the rules (defaults if None).
        progress: called with (done, total) after each game.
        mapper: ``mapper(fn, jobs, progress) -> results in job order``; the default plays
            the games one after another here. ``console.batch.process_mapper(workers)``
            gives the parallel one (what ``cbpa batch`` uses).

    Returns:
        The results in seed order (independent of ``workers``).
    """
    for name in (blue, red):
        if name not in POLICIES:
            raise ValueError(f"unknown team policy {name!r}; known: {', '.join(POLICIES)}")
    if isinstance(games, bool) or int(games) != games or games < 1:
        raise ValueError(f"games must be a positive integer, got {games!r}")
    if isinstance(workers, bool) or int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    rules = rules or CTFRules()
    jobs = [(blue, red, rules, seed + k) for k in range(int(games))]
    if mapper is None:
        mapper = _sequential
    return list(mapper(_play, jobs, progress))


def _sequential(fn: Callable[[Any], GameResult], jobs: Sequence[Any],
                progress: Callable[[int, int], None] | None) -> list[GameResult]:
    out = []
    for k, job in enumerate(jobs, start=1):
        out.append(fn(job))
        if progress:
            progress(k, len(jobs))
    return out


def evaluate(opponents: Sequence[str] = ("default", "rule-based", "no-nod"), *,
             blue: str = "cbpa", games: int = 200, seed: int = 0, workers: int | None = None,
             rules: CTFRules | None = None,
             progress: Callable[[str, int, int], None] | None = None,
             mapper: Callable[..., list[Any]] | None = None,
             ) -> dict[str, tuple[Summary, list[GameResult]]]:
    """The paper's evaluation: ``blue`` against each opponent over ``games`` games.

    Returns:
        opponent → (table row, games).
    """
    workers = workers or max(1, (os.cpu_count() or 1))
    out = {}
    for red in opponents:
        cb = None if progress is None else (lambda d, t, r=red: progress(r, d, t))
        res = run_batch(blue, red, games=games, seed=seed, workers=workers, rules=rules,
                        progress=cb, mapper=mapper)
        out[red] = (summarise(res), res)
    return out


def split_trace(red: str, seed: int, *, rules: CTFRules | None = None,
                params: CBPAParams | None = None, until: float | None = None
                ) -> list[dict[str, Any]]:
    """How the CBPA team's split follows the game: one row at the start and at every
    helm decision where the wanted number of attackers or the census (z_i > 0: attack)
    changes, and one per grab, capture and tag, for one seeded game against ``red``.

    Each row: ``t`` (s), ``wanted`` (what f_ave asks for), ``attack`` (the boats whose
    opinion is attack), ``intruders`` (enemies the team counts as threats),
    ``own_flag_taken``, ``tagged`` (ours), ``score`` (blue, red) and ``event`` (the
    game's events since the last row).
    """
    from console.scenarios.ctf.cbpa_team import intruders, wanted_attackers

    game = Game("cbpa", red, rules, seed=seed, params=params)
    sim, sc = game.sim, game.scenario
    rows: list[dict[str, Any]] = []
    last: tuple[int, tuple[str, ...]] | None = None
    seen = 0
    end = game.rules.duration if until is None else until
    while not game.state.done and game.state.t < end - 1e-9:
        decide = sim.t >= sim.next_helm_t - 1e-9
        game.step()
        events = sc.log[seen:]
        seen = len(sc.log)
        if not (decide or events):
            continue
        obs = sc._observation(sim)
        wanted = wanted_attackers(obs, sc.logic.params)
        attack = tuple(sim.names[i] for i in np.flatnonzero(sim.Z[:, 0] > 0))
        if events or (wanted, attack) != last:
            rows.append({
                "t": round(sim.t, 2), "wanted": wanted, "attack": list(attack),
                "intruders": int(intruders(obs, sc.logic.params.threat_margin).sum()),
                "own_flag_taken": bool(obs.own_flag_taken),
                "tagged": [sim.names[i] for i in np.flatnonzero(obs.own_tagged)],
                "score": [int(v) for v in game.state.score],
                "event": [f"{kind} {sc._boat_name(sim, b)}" for _, kind, b, _ in events]})
            last = (wanted, attack)
    return rows


def format_table(rows: Sequence[Summary]) -> str:
    """The results table as text, one row per opponent (paper's columns, 95 % CIs)."""
    head = (f"{'Ours vs.':<12} {'Games':>5} {'Win %':>17} {'Tie %':>17} {'Grabs':>16} "
            f"{'Grabs allowed':>16} {'Captures':>16} {'Capt. allowed':>16} "
            f"{'(W − L) / games':>20}")
    lines = [head, "-" * len(head)]

    def pct(e: Estimate) -> str:
        return f"{100 * e.value:5.1f} [{100 * e.ci[0]:4.1f},{100 * e.ci[1]:5.1f}]"

    def mean(e: Estimate) -> str:
        return f"{e.value:4.2f} [{e.ci[0]:4.2f},{e.ci[1]:4.2f}]"

    for r in rows:
        lines.append(
            f"{r.red:<12} {r.games:>5} {pct(r.win_rate):>17} {pct(r.tie_rate):>17} "
            f"{mean(r.grabs):>16} {mean(r.grabs_allowed):>16} {mean(r.captures):>16} "
            f"{mean(r.captures_allowed):>16} "
            f"{r.net.value:+5.2f} [{r.net.ci[0]:+5.2f},{r.net.ci[1]:+5.2f}]")
    return "\n".join(lines)


__all__ = [
    "PAPER_WIN_RATES",
    "Estimate",
    "Summary",
    "bootstrap_mean",
    "evaluate",
    "format_table",
    "run_batch",
    "split_trace",
    "summarise",
    "wilson",
]
