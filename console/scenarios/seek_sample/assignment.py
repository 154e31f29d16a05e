"""The sampling cost J1 by iterated Hungarian assignment, and its marginal f_sample.

Paper §IX (Sampling): J1 is the cost for the group to visit every known sample
location. The Hungarian algorithm assigns sampling agents to locations one round at a
time (each agent takes one location per round and then starts the next round from
there) until none are left. A round costs its *longest* assignment plus the dwell at
the location, so J1 is the completion "distance" along the critical path (metres of
travel at the sampling speed): with total distance instead, an extra sampler would never
look useful, since the point of sharing the samples is finishing sooner. With no
sampler at all every location costs ``unserved_cost_m``.

f_sample for agent i is J1 computed without i minus J1 with i (≥ 0 when i helps).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment


def _as_points(a: np.ndarray, name: str) -> np.ndarray:
    p = np.asarray(a, dtype=float).reshape(-1, 2)
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be finite (K, 2) positions in m")
    return p


def sampling_cost(agents: np.ndarray, samples: np.ndarray, *, dwell_m: float = 0.0,
                  unserved_cost_m: float = 300.0) -> tuple[float, np.ndarray]:
    """J1 (m) and each agent's first-round location (index into samples, −1 for none).

    Args:
        agents: sampling agents' positions (m), (k, 2).
        samples: sample locations still to visit (m), (m, 2).
        dwell_m: the time spent at a location, as metres of travel, added per round.
        unserved_cost_m: cost of each location when there is no sampler.
    """
    a, s = _as_points(agents, "agents"), _as_points(samples, "samples")
    first = np.full(len(a), -1, dtype=np.int64)
    if len(s) == 0:
        return 0.0, first
    if len(a) == 0:
        return float(unserved_cost_m) * len(s), first
    pos = a.copy()
    left = np.arange(len(s))
    total = 0.0
    rnd = 0
    while left.size:
        d = np.hypot(pos[:, None, 0] - s[None, left, 0], pos[:, None, 1] - s[None, left, 1])
        rows, cols = linear_sum_assignment(d)
        total += float(d[rows, cols].max()) + dwell_m
        if rnd == 0:
            first[rows] = left[cols]
        pos[rows] = s[left[cols]]
        left = np.delete(left, cols)
        rnd += 1
    return total, first


def marginal_sample(ego: np.ndarray, others: np.ndarray, samples: np.ndarray, *,
                    dwell_m: float = 0.0, unserved_cost_m: float = 300.0
                    ) -> tuple[float, int]:
    """J1 without the ego agent minus J1 with it (m), and the ego's first location (or −1).

    Args:
        ego: the ego agent's position (m), (2,).
        others: the other sampling agents it knows of (m), (k, 2).
        samples: the known locations still to visit (m), (m, 2).
    """
    o = _as_points(others, "others")
    e = _as_points(ego, "ego")[:1]
    with_ego, first = sampling_cost(np.vstack([e, o]), samples, dwell_m=dwell_m,
                                    unserved_cost_m=unserved_cost_m)
    without, _ = sampling_cost(o, samples, dwell_m=dwell_m, unserved_cost_m=unserved_cost_m)
    return without - with_ego, int(first[0])


__all__ = ["marginal_sample", "sampling_cost"]
