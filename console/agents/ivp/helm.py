"""The helm: which behaviours run (A_c and run conditions), their weights, the solve.

Paper §IV-B: U = e_{z_max}ᵀ A_c W [f_1 … f_{N_b}]ᵀ. The option each agent chose by NOD
selects a row of A_c (options × behaviours, 0/1); a behaviour's own run condition can
switch it off further; the surviving behaviours' objectives, weighted by their
priorities, are summed and maximised over the domain.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from console.agents.ivp.behavior import Behavior, HelmContext
from console.agents.ivp.domain import IvPDomain
from console.agents.ivp.objective import Objective
from console.agents.ivp.solver import AimError, HelmDecision, _Term, solve_terms
from console.agents.ivp.steer import Aim


@dataclass(frozen=True)
class HelmResult:
    """The helm's output for the fleet.

    Attributes:
        course: desired course (deg, nautical), (N,); the current heading when no
            behaviour is active.
        speed: desired speed (m/s), (N,); 0 when no behaviour is active.
        utility: combined utility at the decision, (N,); 0 when none is active.
        active: behaviour q ran for agent i (A_c row of its option and the run
            condition), (N, N_b) bool.
        weights: w_q applied to agent i (priority × active), (N, N_b).
    """

    course: np.ndarray
    speed: np.ndarray
    utility: np.ndarray
    active: np.ndarray
    weights: np.ndarray


@dataclass(frozen=True)
class HelmInspection:
    """One agent's combined utility and each behaviour's share, for display.

    Attributes:
        combined: Σ_q w_q f_q over the domain, (C, S) float32.
        shares: w_q f_q of each behaviour by name, (C, S) float32 (zeros when inactive).
        weights: w_q applied by name (0 when inactive).
        decision: (course deg, speed m/s) the helm chooses for this agent.
    """

    combined: np.ndarray
    shares: dict[str, np.ndarray]
    weights: dict[str, float]
    decision: tuple[float, float]


class Helm:
    """Behaviours plus the option → behaviour map A_c, solved for the whole fleet at once.

    Args:
        domain: the decision domain.
        behaviors: the N_b behaviours, with unique names.
        option_behaviors: A_c, (N_o, N_b) of 0/1: behaviour q may run under option j.
    """

    def __init__(
        self,
        domain: IvPDomain,
        behaviors: Sequence[Behavior],
        option_behaviors: np.ndarray,
    ) -> None:
        self.domain = domain
        self.behaviors = list(behaviors)
        names = [b.name for b in self.behaviors]
        if len(set(names)) != len(names):
            raise ValueError(f"behaviour names must be unique, got {names}")
        A = np.asarray(option_behaviors)
        if A.ndim != 2 or A.shape[1] != len(self.behaviors):
            raise ValueError(
                f"option_behaviors must be (N_o, N_b={len(self.behaviors)}), got shape {A.shape}"
            )
        if not np.all((A == 0) | (A == 1)):
            raise ValueError("option_behaviors entries must be 0 or 1")
        self.option_behaviors = A.astype(bool)
        self.priorities = np.array([b.priority for b in self.behaviors], dtype=float)
        self._steers = [bool(b.steers) for b in self.behaviors]
        """Which behaviours hand the helm an :class:`Aim` (registered once, here)."""

    @property
    def n_options(self) -> int:
        """N_o."""
        return int(self.option_behaviors.shape[0])

    def reset(self, n_agents: int) -> None:
        """Reset every behaviour's per-agent state for a fleet of ``n_agents``."""
        for b in self.behaviors:
            b.reset(n_agents)

    def _check(self, ctx: HelmContext) -> None:
        if ctx.domain is not self.domain and ctx.domain != self.domain:
            raise ValueError("context domain differs from the helm's domain")
        n = ctx.n_agents
        if n:
            opt = ctx.option.tolist() if n <= 32 else [ctx.option.min(), ctx.option.max()]
            if min(opt) < 0 or max(opt) >= self.n_options:
                raise ValueError(f"option indices must be in [0, {self.n_options})")

    def _run(self, ctx: HelmContext, agents: np.ndarray, *, every: bool = False
             ) -> tuple[np.ndarray, list[_Term]]:
        """Active mask (len(agents), N_b) and weighted terms for a subset of agents.

        ``every``: ``agents`` is arange(N), so that agents[idx] is idx.
        """
        k = len(agents)
        # One list of k flags per behaviour; plain lists are cheaper than numpy masks here.
        cols = self.option_behaviors[ctx.option[agents]].T.tolist()
        whole = agents if every else np.arange(k)
        terms: list[_Term] = []
        for b, col, steers in zip(self.behaviors, cols, self._steers, strict=True):
            if True not in col:
                continue
            if False in col:
                local = [i for i, a in enumerate(col) if a]
                idx = np.array(local, dtype=np.intp)
            else:
                local, idx = list(range(k)), whole
            if type(b).active is Behavior.active and "active" not in vars(b):
                # No run condition of its own (the default's are all True): nothing to ask.
                terms.append(self._term(b, ctx, idx if every else agents[idx], steers, idx, k))
                continue
            run = np.asarray(b.active(ctx, idx if every else agents[idx]), dtype=bool)
            if run.shape != (idx.size,):
                raise ValueError(
                    f"behaviour {b.name!r}: active() returned shape {run.shape}, "
                    f"expected ({idx.size},)"
                )
            ran = run.tolist()
            if False in ran:
                for i, r in zip(local, ran, strict=True):
                    if not r:
                        col[i] = False
                local = [i for i, r in zip(local, ran, strict=True) if r]
                if not local:
                    continue
                idx = np.array(local, dtype=np.intp)
            terms.append(self._term(b, ctx, idx if every else agents[idx], steers, idx, k))
        active = np.array(cols, dtype=bool).reshape(len(cols), k).T.copy()
        return active, terms

    def _term(self, b: Behavior, ctx: HelmContext, asked: np.ndarray, steers: bool,
              idx: np.ndarray, k: int) -> _Term:
        """Behaviour ``b``'s aim (a steering behaviour) or objective for the agents
        ``asked``, rows ``idx`` of k agents, checked, as a term."""
        obj: Objective | Aim
        if steers:
            obj = b.aim(ctx, asked)  # type: ignore[attr-defined]  # a SteeringBehavior
            if type(obj) is not Aim:
                raise ValueError(f"behaviour {b.name!r}: aim() returned {type(obj).__name__}, "
                                 "not an Aim")
        else:
            obj = b.objective(ctx, asked)
            obj.check_domain(self.domain)
        if obj.n_agents != idx.size:
            what = "aim" if steers else "objective"
            raise ValueError(
                f"behaviour {b.name!r}: {what} has {obj.n_agents} rows, expected {idx.size}"
            )
        return _Term(obj, None if idx.size == k else idx, np.float32(b.priority))

    def _solve(self, terms: list[_Term], active: np.ndarray, speed_max: np.ndarray,
               position: np.ndarray) -> HelmDecision:
        """The solve of ``terms`` for agents of these top speeds (m/s), (n,), at these
        positions (m), (n, 2), or ValueError naming the behaviour whose aim was not
        finite (``active``, (n, N_b): which behaviours made the terms)."""
        try:
            return solve_terms(self.domain, speed_max.shape[0], terms, speed_max, position)
        except AimError as fault:
            ran = [b.name for q, b in enumerate(self.behaviors) if active[:, q].any()]
            raise ValueError(f"behaviour {ran[fault.term]!r}: {fault}") from None

    def decide(self, ctx: HelmContext) -> HelmResult:
        """Desired course and speed of every agent this tick."""
        self._check(ctx)
        n = ctx.n_agents
        active, terms = self._run(ctx, np.arange(n), every=True)
        dec = self._solve(terms, active, ctx.speed_max, ctx.position)
        idle = ~active.any(axis=1)
        if True in idle.tolist():
            course = np.where(idle, ctx.heading, dec.course)
            speed = np.where(idle, 0.0, dec.speed)
            utility = np.where(idle, 0.0, dec.utility)
        else:
            course, speed, utility = dec.course, dec.speed, dec.utility
        return HelmResult(
            course=course,
            speed=speed,
            utility=utility,
            active=active,
            weights=self.priorities[None, :] * active,
        )

    def inspect(self, ctx: HelmContext, agent: int) -> HelmInspection:
        """Agent ``agent``'s combined utility grid and each behaviour's weighted share."""
        self._check(ctx)
        if not 0 <= agent < ctx.n_agents:
            raise ValueError(f"agent must be in [0, {ctx.n_agents}), got {agent}")
        agents = np.array([agent])
        active, terms = self._run(ctx, agents)
        C, S = self.domain.shape
        shares = {b.name: np.zeros((C, S), dtype=np.float32) for b in self.behaviors}
        weights = {b.name: 0.0 for b in self.behaviors}
        ran = [b for q, b in enumerate(self.behaviors) if active[0, q]]
        for b, term in zip(ran, terms, strict=True):
            obj = term.objective
            if isinstance(obj, Aim):
                obj = obj.objective(ctx.position[agents], ctx.speed_max[agents], self.domain)
            shares[b.name] = obj.render(self.domain)[0] * np.float32(b.priority)
            weights[b.name] = b.priority
        combined = np.zeros((C, S), dtype=np.float32)
        for grid in shares.values():
            combined += grid
        if not active.any():
            decision = (float(ctx.heading[agent]), 0.0)
        else:
            dec = self._solve(terms, active, ctx.speed_max[agents], ctx.position[agents])
            decision = (float(dec.course[0]), float(dec.speed[0]))
        return HelmInspection(combined, shares, weights, decision)
