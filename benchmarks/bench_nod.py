"""One NOD Euler step per agent, against a floor measured on the same arrays.

Homogeneous model, static attention, N_o = 3, sparse random geometric graph of mean
degree ≈ 8, for 16, 1,000 and 100,000 agents. Cross-option coupling δ ≠ 0, so both
saturations are evaluated (the general homogeneous case). Timed, in ns per agent-step:

* ``step``     — ``OpinionNetwork.step(..., method="euler")``, the plain reference step;
* ``stepper``  — ``HomogeneousStepper.advance``, the preallocated in-place kernel;
* ``floor``    — one sparse product ``A @ Z`` plus one ``np.tanh`` on an N × N_o array:
  what any step of this model must at least do.

Each figure is the median of ``--repeats`` batches timed with ``time.perf_counter``.

Run: ``python benchmarks/bench_nod.py [--agents 16 1000 100000] [--repeats 9]``
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import numpy as np
from _timing import batch_times

from console.agents.graphs import random_geometric
from console.agents.nod import HomogeneousStepper, NODParams, OpinionNetwork, project

N_OPTIONS = 3
MEAN_DEGREE = 8.0
DT = 0.05


def _median_time(fn: Callable[[], object], repeats: int, min_time: float = 0.02) -> float:
    """Median per-call time (s) over ``repeats`` batches."""
    return float(np.median(batch_times(fn, repeats, min_time)))


def bench_one(n: int, repeats: int, rng: np.random.Generator) -> dict[str, float]:
    """Time the three variants for one fleet size; returns ns per agent-step."""
    A = random_geometric(n, MEAN_DEGREE, rng)
    params = NODParams(d=1.0, u=0.4, alpha=0.2, beta=0.0, gamma=1.0, delta=-0.3)
    net = OpinionNetwork(A, params, n_options=N_OPTIONS)
    Z = project(0.1 * rng.standard_normal((n, N_OPTIONS)))
    b = 0.01 * project(rng.standard_normal((n, N_OPTIONS)))
    u = net.initial_attention()
    adj = net.adjacency
    stepper = HomogeneousStepper(net, DT)
    Zk = Z.copy()

    # The kernel must compute the reference step, or its time means nothing.
    ref, _ = net.step(Z, u, b, DT, method="euler")
    mine, _ = stepper.step(Z, None, b)
    err = float(np.max(np.abs(ref - mine)))
    if err > 1e-12:
        raise AssertionError(f"stepper differs from OpinionNetwork.step by {err:g}")

    floor = _median_time(lambda: np.tanh(adj @ Z), repeats)
    plain = _median_time(lambda: net.step(Z, u, b, DT, method="euler"), repeats)
    kernel = _median_time(lambda: stepper.advance(Zk, None, b), repeats)
    ns = 1e9 / n
    return {
        "agents": n,
        "edges": adj.nnz // 2,
        "floor_ns": floor * ns,
        "step_ns": plain * ns,
        "stepper_ns": kernel * ns,
        "step_vs_floor": plain / floor,
        "stepper_vs_floor": kernel / floor,
    }


def main(argv: list[str] | None = None) -> dict[str, list[dict[str, float]]]:
    """Run the benchmark, print a table and return the figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, nargs="+", default=[16, 1000, 100_000])
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    rows = [bench_one(n, args.repeats, rng) for n in args.agents]
    print(f"NOD Euler step, N_o = {N_OPTIONS}, geometric graph mean degree ≈ {MEAN_DEGREE:g}; "
          "ns per agent-step (median)")
    print(f"{'agents':>8} {'edges':>8} {'floor':>9} {'step':>9} {'stepper':>9} "
          f"{'step/floor':>11} {'stepper/floor':>14}")
    for r in rows:
        print(f"{r['agents']:>8} {r['edges']:>8} {r['floor_ns']:>9.1f} {r['step_ns']:>9.1f} "
              f"{r['stepper_ns']:>9.1f} {r['step_vs_floor']:>11.2f} "
              f"{r['stepper_vs_floor']:>14.2f}")
    return {"rows": rows}


if __name__ == "__main__":
    main()
