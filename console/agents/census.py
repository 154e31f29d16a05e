"""The paper's per-agent census: what one agent counts of its neighbours' opinions.

In census-based population autonomy an agent needs no global picture: its *census* is
the weighted count of its neighbours' opinions, read from its own inbox,

    c_ij = Σ_k a_ik z_kj        (the sum the NOD coupling of eq. op_dynam1 sees),

together with how many of those neighbours hold each option, Σ_k a_ik [option_k = j].
Every term comes from the reports agent i holds (:class:`~console.agents.contacts.Contacts`,
a_ik = 1 for each fresh report), so two agents with different inboxes have different
censuses. This is not the operator's fleet count (``Simulation.fleet_count()``), which
counts the true options of the whole fleet and which no agent sees.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from console.agents.contacts import Contacts, _owner_sums


@dataclass(frozen=True)
class AgentCensus:
    """Every agent's census, from its own inbox.

    Attributes:
        opinion_sum: Σ_k a_ik z_kj, the weighted count of the neighbours' opinions
            (dimensionless, as z), (N, N_o).
        option_count: Σ_k a_ik [option_k = j], the weighted number of neighbours that
            report holding option j, (N, N_o).
        neighbors: Σ_k a_ik, the weighted number of fresh reports each agent holds, (N,).
    """

    opinion_sum: np.ndarray
    option_count: np.ndarray
    neighbors: np.ndarray

    def of(self, agent: int, options: tuple[str, ...] | list[str]) -> dict[str, Any]:
        """Agent ``agent``'s census as plain JSON-ready data, keyed by option name."""
        n, no = self.opinion_sum.shape
        if not 0 <= agent < n:
            raise ValueError(f"agent index {agent} out of range 0..{n - 1}")
        if len(options) != no:
            raise ValueError(f"{len(options)} option names for {no} options")
        return {"neighbors": float(self.neighbors[agent]),
                "opinion_sum": {o: float(v) for o, v in
                                zip(options, self.opinion_sum[agent], strict=True)},
                "option_count": {o: float(v) for o, v in
                                 zip(options, self.option_count[agent], strict=True)}}


def agent_census(contacts: Contacts, n_options: int,
                 weights: np.ndarray | None = None) -> AgentCensus:
    """Each agent's census from the reports it holds.

    Args:
        contacts: the fleet's inboxes (one row per held report).
        n_options: N_o ≥ 2.
        weights: a_ik of each report row, (E,) ≥ 0; None for 1 (the runtime's graph).

    Raises:
        ValueError: bad ``n_options``, reports with another number of options, or
            weights of the wrong shape, negative or not finite.
    """
    if int(n_options) != n_options or n_options < 2:
        raise ValueError(f"n_options must be an integer ≥ 2, got {n_options}")
    no = int(n_options)
    e = len(contacts)
    w: np.ndarray | None = None
    if weights is not None:
        w = np.asarray(weights, dtype=float)
        if w.shape != (e,) or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError(f"weights must be finite, ≥ 0 and ({e},)")
    n = contacts.n_agents
    if e == 0:  # nobody heard anybody (before the first tick, or every radio cut)
        return AgentCensus(opinion_sum=np.zeros((n, no)), option_count=np.zeros((n, no)),
                           neighbors=np.zeros(n))
    z = np.ascontiguousarray(contacts.z, dtype=float).reshape(e, -1)
    if z.shape[1] != no:
        raise ValueError(f"reports carry {z.shape[1]} options, expected {no}")
    opt = np.asarray(contacts.option, dtype=np.int64)
    if opt.min() < 0 or opt.max() >= no:
        raise ValueError(f"reported options must be in 0..{no - 1}")
    # The opinion sums as one per-owner sum (a compiled pass over the reports); the
    # counts as bincounts (integer counts when unweighted).
    owner = np.asarray(contacts.owner, dtype=np.int64)
    opinion_sum = _owner_sums(owner, z if w is None else w[:, None] * z, n)
    option_count = np.bincount(owner * no + opt, weights=w, minlength=n * no
                               ).astype(float).reshape(n, no)
    neighbors = np.bincount(owner, weights=w, minlength=n).astype(float)
    return AgentCensus(opinion_sum=opinion_sum, option_count=option_count,
                       neighbors=neighbors)


__all__ = ["AgentCensus", "agent_census"]
