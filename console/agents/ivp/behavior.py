"""What a behaviour sees each tick, and the base class every behaviour implements.

Locality rule: when a behaviour computes agent i's objective it may read only row i
of the context arrays, the :class:`~console.agents.contacts.Contacts` rows whose
``owner`` is i, and its own parameters/state for agent i. That is what makes the
fleet-wide (vectorised) helm equal to N independent onboard helms.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass

import numpy as np

from console.agents.contacts import Contacts
from console.agents.ivp.domain import IvPDomain
from console.agents.ivp.objective import Objective


def _finite(a: np.ndarray) -> bool:
    """Every value of ``a`` is finite (for a few values, a Python loop beats numpy)."""
    if a.size <= 64:
        return all(map(math.isfinite, a.ravel().tolist()))
    return bool(np.isfinite(a).all())


@dataclass(frozen=True)
class HelmContext:
    """One tick's inputs to the helm, for the whole fleet of N agents.

    Attributes:
        t: sim time (s).
        position: own position, x east and y north (m), (N, 2).
        heading: own heading, nautical degrees (0 = north, clockwise), (N,).
        speed: own speed (m/s), (N,).
        speed_max: maximum speed (m/s), (N,); scales each agent's speed domain.
        option: the option each agent chose by NOD this tick, (N,) int.
        contacts: each agent's fresh reports of its comm neighbours.
        domain: the decision domain.
    """

    t: float
    position: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    speed_max: np.ndarray
    option: np.ndarray
    contacts: Contacts
    domain: IvPDomain

    def __post_init__(self) -> None:
        pos = np.asarray(self.position, dtype=float)
        if pos.ndim != 2 or pos.shape[1] != 2:
            raise ValueError(f"position must be (N, 2), got shape {pos.shape}")
        n = pos.shape[0]
        d = self.__dict__  # frozen: fields are set through the instance dict
        d["position"] = pos
        for name, dtype in (("heading", float), ("speed", float), ("speed_max", float),
                            ("option", np.int64)):
            a = np.asarray(d[name], dtype=dtype)
            if a.shape != (n,):
                raise ValueError(f"{name} must be ({n},), got shape {a.shape}")
            d[name] = a
        if not (_finite(pos) and _finite(d["heading"]) and _finite(d["speed"])
                and _finite(d["speed_max"])):
            raise ValueError("position, heading, speed and speed_max must be finite")
        if n and min(d["speed_max"].tolist() if n <= 32 else [d["speed_max"].min()]) < 0:
            raise ValueError("speed_max must be ≥ 0")
        if self.contacts.n_agents != n:
            raise ValueError(f"contacts are for {self.contacts.n_agents} agents, context has {n}")

    @classmethod
    def unchecked(cls, t: float, position: np.ndarray, heading: np.ndarray,
                  speed: np.ndarray, speed_max: np.ndarray, option: np.ndarray,
                  contacts: Contacts, domain: IvPDomain) -> HelmContext:
        """A context from arrays its maker vouches for, without the checks.

        For callers holding clean arrays: position float (N, 2), heading, speed and
        speed_max float (N,), all finite, speed_max ≥ 0, option int64 (N,), contacts
        for N agents. Saves the conversions and scans, which cost more than a few
        agents' helm decision.
        """
        ctx = object.__new__(cls)
        ctx.__dict__.update(t=t, position=position, heading=heading, speed=speed,
                            speed_max=speed_max, option=option, contacts=contacts,
                            domain=domain)
        return ctx

    def with_contacts(self, contacts: Contacts) -> HelmContext:
        """The same context with other ``contacts`` (for the same N agents).

        Cheaper than ``dataclasses.replace``: the other fields were checked already.
        """
        if contacts.n_agents != self.n_agents:
            raise ValueError(f"contacts are for {contacts.n_agents} agents, "
                             f"context has {self.n_agents}")
        ctx = object.__new__(HelmContext)
        ctx.__dict__.update(self.__dict__)
        ctx.__dict__["contacts"] = contacts
        return ctx

    @property
    def n_agents(self) -> int:
        """N."""
        return int(self.position.shape[0])


class Behavior(abc.ABC):
    """A helm behaviour: an objective function over the domain per agent, a priority
    weight w_q and a run condition.

    Per-agent parameters (targets, polygons) are set by the scenario through plain
    methods of the subclass; per-agent state lives in arrays of length N created by
    :meth:`reset`.

    Attributes:
        name: unique name within a helm (shown in the console).
        priority: the weight w_q (MOOS ``priority``), ≥ 0.
        steers: class attribute, True for a behaviour that hands the helm an
            :class:`~console.agents.ivp.steer.Aim` (``aim(ctx, agents)``) instead of an
            objective (``console.agents.behaviors.SteeringBehavior``); the helm registers
            which behaviours do when it is made.
    """

    name: str
    priority: float
    steers: bool = False

    def __init__(self, name: str, priority: float) -> None:
        if not name:
            raise ValueError("behaviour name must be non-empty")
        if not np.isfinite(priority) or priority < 0:
            raise ValueError(f"behaviour priority must be finite and ≥ 0, got {priority}")
        self.name = name
        self.priority = float(priority)
        self.n_agents = 0

    def reset(self, n_agents: int) -> None:
        """(Re)create per-agent state for a fleet of ``n_agents``; subclasses extend this."""
        if n_agents < 0:
            raise ValueError(f"n_agents must be ≥ 0, got {n_agents}")
        self.n_agents = int(n_agents)

    def _require_reset(self, ctx: HelmContext) -> None:
        """Reset lazily when first used with a fleet of a new size."""
        if self.n_agents != ctx.n_agents:
            self.reset(ctx.n_agents)

    @abc.abstractmethod
    def objective(self, ctx: HelmContext, agents: np.ndarray) -> Objective:
        """The objective for the agents with indices ``agents`` (k,), one row each, in order.

        Example:
            ``Objective.couple(course_peak(ctx.domain, bearing[agents], peakwidth=0,
            basewidth=180), speed_peak(ctx.domain.speed_grid(ctx.speed_max[agents]),
            2.0, peakwidth=0.2, basewidth=1.0))``
        """

    def active(self, ctx: HelmContext, agents: np.ndarray) -> np.ndarray:
        """Run condition for the agents ``agents`` (k,): (k,) bool. Default: all run."""
        return np.ones(len(agents), dtype=bool)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, priority={self.priority})"
