"""The bifurcation panel's analysis, off the tick thread and off the render loop.

:class:`BifurcationWorker` recomputes the z-vs-u diagram of the current comm graph
(``console.agents.analysis``) in its own thread, only when the graph or the NOD
parameters change, and at most once every ``min_period_s``. The render loop just hands
it the latest snapshot and parameters and reads :attr:`BifurcationWorker.result`.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.sparse as sp

from console.agents.analysis import (
    bifurcation_diagram,
    critical_attention,
    pair_critical_attention,
)
from console.agents.graphs import is_connected
from console.agents.nod import NODParams

log = logging.getLogger(__name__)


def adjacency_from_edges(n: int, edges: list[list[int]]) -> sp.csr_matrix:
    """The undirected 0/1 adjacency (N, N) of a snapshot's edge list."""
    if not edges:
        return sp.csr_matrix((n, n))
    e = np.asarray(edges, dtype=int)
    rows = np.concatenate([e[:, 0], e[:, 1]])
    cols = np.concatenate([e[:, 1], e[:, 0]])
    A = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(n, n))
    A.data[:] = 1.0
    return A


def analyse(n: int, edges: list[list[int]], nod: dict[str, Any], n_options: int, *,
            max_agents: int = 30, u_points: int = 50) -> dict[str, Any]:
    """u*, the branches and the critical direction φ for one graph and parameter set.

    Returns a dict with ``u_star`` (or None), ``mode``, ``branches`` (list of
    {label, u, amplitude, stable}), ``axis`` (φ, (N, N_o) array or None), ``title`` and
    ``error`` (a sentence for the panel when there is no diagram).
    """
    out: dict[str, Any] = {"u_star": None, "mode": None, "branches": [], "axis": None,
                           "error": None, "title": ""}
    if n < 2:
        out["error"] = "one agent: no graph to analyse"
        return out
    A = adjacency_from_edges(n, edges)
    if not is_connected(A):
        out["error"] = ("comm graph is split: u* assumes a connected graph "
                        "(paper Assumption 1)")
        out["title"] = "graph split — no diagram"
        return out
    if "neighbour_coupling" in nod or "self_coupling" in nod:
        return _analyse_pairs(A, edges, nod, n_options, out)
    params = NODParams(d=float(nod["d"]), u=float(nod.get("u", 1.0)),
                       alpha=float(nod["alpha"]), beta=float(nod["beta"]),
                       gamma=float(nod["gamma"]), delta=float(nod["delta"]))
    crit = _critical(out, lambda: critical_attention(A, params))
    if crit is None:
        return out
    out["title"] = f"{crit.mode}, λ = {crit.eigenvalue:.3g}, {len(edges)} links"
    if n > max_agents:
        out["title"] += f" (branches drawn up to {max_agents} agents)"
        return out
    u_hi = max(2.2 * crit.u_star, 1.1 * float(nod.get("u_max", 0.0) or 0.0),
               1.1 * float(nod.get("u", 0.0)))
    try:
        diag = bifurcation_diagram(A, params, n_options, np.linspace(0.0, u_hi, u_points),
                                   rng=np.random.default_rng(0))
    except (ValueError, np.linalg.LinAlgError) as exc:
        out["error"] = f"continuation failed: {exc}"
        return out
    out["axis"] = diag.axis
    out["branches"] = [{"label": b.label, "u": b.u.tolist(), "amplitude": b.amplitude.tolist(),
                        "stable": b.stable.tolist()} for b in diag.branches]
    return out


def _critical(out: dict[str, Any], compute: Callable[[], Any]) -> Any:
    """Run ``compute`` (a critical-attention analysis); put its u* and mode in ``out``
    and return it, or, if it refuses the model (ValueError), put the reason in ``out``
    and return None."""
    try:
        crit = compute()
    except ValueError as exc:
        out["error"] = str(exc)
        out["title"] = "no bifurcation"
        return None
    out["u_star"] = float(crit.u_star)
    out["mode"] = crit.mode
    return crit


def _analyse_pairs(A: sp.csr_matrix, edges: list[list[int]], nod: dict[str, Any],
                   n_options: int, out: dict[str, Any]) -> dict[str, Any]:
    """u* and the critical mode from the option-pair matrices the model integrates
    (``pair_critical_attention``): φ = v ⊗ w, the critical mode over agents and options,
    as ``axis`` (so the fleet's amplitude ⟨Z, φ⟩ shows), w in ``direction``; no branches
    (their continuation is the homogeneous model's)."""
    eye = np.eye(n_options).tolist()
    crit = _critical(out, lambda: pair_critical_attention(
        A, nod.get("self_coupling", eye), nod.get("neighbour_coupling", eye), float(nod["d"])))
    if crit is None:
        return out
    out["direction"] = crit.direction.tolist()
    out["axis"] = np.outer(crit.agents, crit.direction)  # φ: the critical mode, (N, N_o)
    out["title"] = (f"option-pair couplings: {crit.mode}, λ = {crit.eigenvalue:.3g}, "
                    f"{len(edges)} links")
    out["error"] = ("Branches are drawn for the homogeneous α…δ only; u* here is from the "
                    "option-pair matrices this scenario integrates (Tune tab).")
    return out


def operating_point(result: dict[str, Any] | None, snap: dict[str, Any]
                    ) -> tuple[float, float] | None:
    """The fleet's point on the diagram: (mean u, ⟨Z, φ⟩), or None without a diagram."""
    if result is None:
        return None
    fleet = snap.get("fleet") or []
    if not fleet:
        return None
    u = float(np.mean([v["u"] for v in fleet]))
    axis = result.get("axis")
    if axis is None:
        return (u, 0.0) if result.get("u_star") is not None else None
    Z = np.array([v["z"] for v in fleet], dtype=float)
    if Z.shape != np.shape(axis):
        return None
    return u, float(np.sum(Z * axis))


class BifurcationWorker:
    """Recomputes the diagram in a background thread when its inputs change.

    Args:
        min_period_s: at most one recomputation per this many wall seconds.
        max_agents: above this fleet size only u* is computed (continuation is costly).
    """

    def __init__(self, *, min_period_s: float = 3.0, max_agents: int = 30) -> None:
        self.min_period_s = float(min_period_s)
        self.max_agents = int(max_agents)
        self.result: dict[str, Any] | None = None
        self.version = 0
        self._pending: tuple[Any, ...] | None = None
        self._key: Any = None
        self._last = -np.inf
        self._cv = threading.Condition()
        self._stop = False
        self._thread = threading.Thread(target=self._loop, name="cbpa-bifurcation",
                                        daemon=True)

    def start(self) -> BifurcationWorker:
        self._thread.start()
        return self

    def stop(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)

    def request(self, snap: dict[str, Any], nod: dict[str, Any] | None) -> None:
        """Offer the latest inputs; cheap, never blocks on the computation."""
        if nod is None:
            return
        n = len(snap.get("fleet") or [])
        edges = [tuple(e) for e in snap.get("edges") or []]
        n_options = len(snap.get("options") or [])
        keys = ("d", "alpha", "beta", "gamma", "delta", "u", "u_max")
        pairs = tuple(tuple(map(tuple, nod.get(k) or ()))
                      for k in ("self_coupling", "neighbour_coupling"))
        key = (n, n_options, tuple(edges), tuple(float(nod.get(k, 0.0)) for k in keys),
               pairs)
        if key == self._key:
            return
        with self._cv:
            self._pending = (key, n, [list(e) for e in edges], dict(nod), n_options)
            self._cv.notify_all()

    def _loop(self) -> None:
        while True:
            with self._cv:
                while self._pending is None and not self._stop:
                    self._cv.wait(1.0)
                if self._stop:
                    return
                wait = self._last + self.min_period_s - time.monotonic()
            if wait > 0:
                with self._cv:
                    self._cv.wait(wait)
                    if self._stop:
                        return
            with self._cv:
                job, self._pending = self._pending, None
            if job is None:
                continue
            key, n, edges, nod, n_options = job
            self._last = time.monotonic()
            try:
                res = analyse(n, edges, nod, n_options, max_agents=self.max_agents)
            except Exception as exc:  # the panel shows it; the console carries on
                log.exception("bifurcation analysis failed")
                res = {"u_star": None, "branches": [], "axis": None,
                       "error": f"{type(exc).__name__}: {exc}", "title": "analysis failed"}
            self._key = key
            self.result = res
            self.version += 1
