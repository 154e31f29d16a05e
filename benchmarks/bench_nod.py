"""One NOD step through the one integrator (``nod_step``), against floors of the same run.

Homogeneous model, static attention, N_o = 3, sparse random geometric graph of mean
degree ≈ 8, for 16, 1,000 and 100,000 agents. Cross-option coupling δ ≠ 0, so both
saturations are evaluated (the general homogeneous case). Timed, in ns per agent-step:

* ``held rk4``    — the runtime's step: RK4 with the neighbour sums as received (computed
  once here as ``A @ Z``, as an inbox gives them) held over the step;
* ``graph euler`` — Euler with the sums from the network (``OpinionNetwork.step``'s path);
* ``graph rk4``   — RK4 with the sums recomputed at each stage (the analysis path).

Each is compared with the floor of what that step must at least compute, measured on the
same arrays: ``k_mv`` sparse products ``A @ Z`` and ``k_tanh`` calls of ``np.tanh`` on an
N × N_o array (two saturations, same-option and cross-option, per rate evaluation):

    held rk4:    1 mat-vec + 8 tanh      graph euler: 1 mat-vec + 2 tanh
    graph rk4:   4 mat-vec + 8 tanh

Each figure is the median of ``--repeats`` batches timed with ``time.perf_counter``.

Run: ``python benchmarks/bench_nod.py [--agents 16 1000 100000] [--repeats 9]``
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import numpy as np
from _timing import batch_times

from console.agents.graphs import random_geometric
from console.agents.nod import HeldCoupling, NODParams, OpinionNetwork, nod_step, project

N_OPTIONS = 3
MEAN_DEGREE = 8.0
DT = 0.05

# (name, method, held sums?, mat-vecs, tanh calls) of each timed step
CASES = (("held rk4", "rk4", True, 1, 8), ("graph euler", "euler", False, 1, 2),
         ("graph rk4", "rk4", False, 4, 8))


def _median_time(fn: Callable[[], object], repeats: int, min_time: float = 0.02) -> float:
    """Median per-call time (s) over ``repeats`` batches."""
    return float(np.median(batch_times(fn, repeats, min_time)))


def bench_one(n: int, repeats: int, rng: np.random.Generator) -> dict[str, float]:
    """Time the three steps and the floors for one fleet size; ns per agent-step."""
    A = random_geometric(n, MEAN_DEGREE, rng)
    params = NODParams(d=1.0, u=0.4, alpha=0.2, beta=0.0, gamma=1.0, delta=-0.3)
    net = OpinionNetwork(A, params, n_options=N_OPTIONS)
    Z = project(0.1 * rng.standard_normal((n, N_OPTIONS)))
    b = 0.01 * project(rng.standard_normal((n, N_OPTIONS)))
    u = net.initial_attention()
    adj, p = net.adjacency, net.agent_params

    def held_step() -> object:
        held = HeldCoupling.of(adj @ Z)  # static attention: no attention sums needed
        return nod_step(Z, u, b, p, held, DT)

    steps: dict[str, Callable[[], object]] = {
        "held rk4": held_step,
        "graph euler": lambda: nod_step(Z, u, b, p, net.coupling, DT, method="euler"),
        "graph rk4": lambda: net.step(Z, u, b, DT),
    }
    t_mv = _median_time(lambda: adj @ Z, repeats)
    t_tanh = _median_time(lambda: np.tanh(Z), repeats)
    ns = 1e9 / n
    row: dict[str, float] = {"agents": n, "edges": adj.nnz // 2,
                             "matvec_ns": t_mv * ns, "tanh_ns": t_tanh * ns}
    for name, _, _, k_mv, k_tanh in CASES:
        t = _median_time(steps[name], repeats)
        floor = k_mv * t_mv + k_tanh * t_tanh
        row[f"{name}_ns"] = t * ns
        row[f"{name}_floor_ns"] = floor * ns
        row[f"{name}_vs_floor"] = t / floor
    return row


def main(argv: list[str] | None = None) -> dict[str, list[dict[str, float]]]:
    """Run the benchmark, print a table and return the figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, nargs="+", default=[16, 1000, 100_000])
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    rows = [bench_one(n, args.repeats, rng) for n in args.agents]
    print(f"NOD step through nod_step, N_o = {N_OPTIONS}, geometric graph mean degree ≈ "
          f"{MEAN_DEGREE:g}; ns per agent-step (median); floor = mat-vecs + tanh calls")
    head = f"{'agents':>8} {'edges':>8} {'A@Z':>7} {'tanh':>7}"
    for name, *_ in CASES:
        head += f" {name:>12} {'floor':>8} {'×':>5}"
    print(head)
    for r in rows:
        line = (f"{r['agents']:>8} {r['edges']:>8} {r['matvec_ns']:>7.1f} "
                f"{r['tanh_ns']:>7.1f}")
        for name, *_ in CASES:
            line += (f" {r[f'{name}_ns']:>12.1f} {r[f'{name}_floor_ns']:>8.1f} "
                     f"{r[f'{name}_vs_floor']:>5.2f}")
        print(line)
    return {"rows": rows}


if __name__ == "__main__":
    main()
