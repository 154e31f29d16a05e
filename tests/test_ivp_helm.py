"""The helm: A_c and run conditions select behaviours; the decision is the solve of those."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from console.agents.behaviors import SteeringBehavior
from console.agents.contacts import Contacts
from console.agents.ivp import (
    Behavior,
    Helm,
    HelmContext,
    IvPDomain,
    Objective,
    solve,
)
from console.agents.ivp.steer import Aim

SETTINGS = settings(max_examples=30, deadline=None, derandomize=True)


class FixedBehavior(Behavior):
    """Returns a fixed per-agent objective (grid or separable) and records who asked."""

    def __init__(self, name: str, priority: float, full: Objective,
                 run: np.ndarray | None = None) -> None:
        super().__init__(name, priority)
        self.full = full
        self.run = run
        self.asked: list[np.ndarray] = []

    def objective(self, ctx: HelmContext, agents: np.ndarray) -> Objective:
        self.asked.append(agents.copy())
        return self.full.take(agents)

    def active(self, ctx: HelmContext, agents: np.ndarray) -> np.ndarray:
        if self.run is None:
            return super().active(ctx, agents)
        return self.run[agents]


def _ctx(domain: IvPDomain, option: np.ndarray, rng: np.random.Generator) -> HelmContext:
    n = len(option)
    return HelmContext(
        t=0.0, position=rng.uniform(-50, 50, (n, 2)), heading=rng.uniform(0, 360, n),
        speed=np.zeros(n), speed_max=np.full(n, 2.0), option=option,
        contacts=Contacts.empty(n), domain=domain,
    )


def _random_full(rng, kind: str, n: int, domain: IvPDomain) -> Objective:
    C, S = domain.shape
    c = rng.integers(0, 4, (n, C)).astype(np.float32)
    s = rng.integers(0, 4, (n, S)).astype(np.float32)
    if kind == "grid":
        return Objective.of_grid(rng.integers(0, 4, (n, C, S)).astype(np.float32))
    return Objective.couple(c, s, coupling=kind)


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 6), n_options=st.integers(1, 3),
       kinds=st.lists(st.sampled_from(["sum", "max", "grid"]), min_size=1, max_size=4))
def test_helm_activates_only_the_chosen_options_behaviours(seed, n, n_options, kinds):
    rng = np.random.default_rng(seed)
    domain = IvPDomain(16, 4)
    A = rng.integers(0, 2, (n_options, len(kinds)))
    run = rng.random((len(kinds), n)) < 0.8
    behaviors = [
        FixedBehavior(f"b{q}", float(rng.integers(1, 5)), _random_full(rng, k, n, domain), run[q])
        for q, k in enumerate(kinds)
    ]
    helm = Helm(domain, behaviors, A)
    option = rng.integers(0, n_options, n)
    ctx = _ctx(domain, option, rng)
    res = helm.decide(ctx)

    expected_active = A[option].astype(bool) & run.T
    np.testing.assert_array_equal(res.active, expected_active)
    pr = np.array([b.priority for b in behaviors])
    np.testing.assert_array_equal(res.weights, pr * expected_active)
    for q, b in enumerate(behaviors):  # objectives evaluated only where the behaviour runs
        asked = b.asked[0] if b.asked else np.zeros(0, dtype=int)
        np.testing.assert_array_equal(asked, np.flatnonzero(expected_active[:, q]))

    # Same decision as solving all objectives with weights priority × active.
    ref = solve(domain, [b.full for b in behaviors], res.weights, ctx.speed_max)
    idle = ~expected_active.any(axis=1)
    np.testing.assert_array_equal(res.course[~idle], ref.course[~idle])
    np.testing.assert_array_equal(res.speed[~idle], ref.speed[~idle])
    np.testing.assert_array_equal(res.utility[~idle], ref.utility[~idle])
    np.testing.assert_array_equal(res.course[idle], ctx.heading[idle])
    np.testing.assert_array_equal(res.speed[idle], 0.0)


def test_inspect_matches_decide():
    rng = np.random.default_rng(3)
    domain = IvPDomain(36, 5)
    n = 4
    behaviors = [FixedBehavior("a", 2.0, _random_full(rng, "sum", n, domain)),
                 FixedBehavior("b", 1.0, _random_full(rng, "grid", n, domain)),
                 FixedBehavior("c", 3.0, _random_full(rng, "max", n, domain))]
    helm = Helm(domain, behaviors, np.array([[1, 1, 0], [0, 1, 1]]))
    ctx = _ctx(domain, np.array([0, 1, 0, 1]), rng)
    res = helm.decide(ctx)
    for i in range(n):
        ins = helm.inspect(ctx, i)
        assert ins.decision == (res.course[i], res.speed[i])
        flat = int(ins.combined.argmax())
        c, s = divmod(flat, domain.speed_points)
        assert (domain.courses[c], 2.0 * s / 4) == ins.decision
        assert ins.combined.max() == pytest.approx(res.utility[i])
        off = "c" if ctx.option[i] == 0 else "a"
        assert ins.weights[off] == 0.0 and not ins.shares[off].any()
        np.testing.assert_allclose(sum(ins.shares.values()), ins.combined)


def test_helm_rejects_bad_configuration():
    domain = IvPDomain(8, 3)
    b = FixedBehavior("a", 1.0, Objective.of_course(np.zeros((1, 8))))
    with pytest.raises(ValueError, match="option_behaviors"):
        Helm(domain, [b], np.ones((2, 2)))
    with pytest.raises(ValueError, match="0 or 1"):
        Helm(domain, [b], np.full((1, 1), 2))
    with pytest.raises(ValueError, match="unique"):
        Helm(domain, [b, b], np.ones((1, 2)))
    helm = Helm(domain, [b], np.ones((1, 1)))
    with pytest.raises(ValueError, match="option"):
        helm.decide(_ctx(domain, np.array([1]), np.random.default_rng(0)))
    with pytest.raises(ValueError, match="priority"):
        FixedBehavior("x", -1.0, b.full)
    with pytest.raises(ValueError, match="position"):
        HelmContext(0.0, np.zeros((2, 3)), np.zeros(2), np.zeros(2), np.ones(2),
                    np.zeros(2, int), Contacts.empty(2), domain)


class FixedAim(SteeringBehavior):
    """Hands the helm fixed per-agent targets (an aim) and records who asked."""

    def __init__(self, name: str, priority: float, targets: np.ndarray,
                 speed: np.ndarray, capture: float | None, basewidth: float) -> None:
        super().__init__(name, priority)
        self.targets, self.speed = targets, speed
        self.capture, self.basewidth = capture, basewidth
        self.asked: list[np.ndarray] = []

    def aim(self, ctx: HelmContext, agents: np.ndarray) -> Aim:
        self.asked.append(agents.copy())
        return Aim(self.targets[agents], self.speed[agents], capture_radius=self.capture,
                   course_basewidth_deg=self.basewidth)


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 6),
       kinds=st.lists(st.sampled_from(["aim", "sum", "grid"]), min_size=1, max_size=4))
def test_a_steering_behaviours_aim_decides_as_its_objective(seed, n, kinds):
    # The helm hands the solve each steering behaviour's aim, which the compiled solve
    # completes with the agents' positions and top speeds; the decision is the solve of
    # the objectives the same behaviours give (objective(): the aim's steering rows),
    # bit for bit, beside other kinds of objective and with agents inside the capture.
    rng = np.random.default_rng(seed)
    domain = IvPDomain(36, 6)
    A = rng.integers(0, 2, (2, len(kinds)))
    A[:, 0] = 1
    behaviors: list[Behavior] = []
    for q, k in enumerate(kinds):
        if k == "aim":
            behaviors.append(FixedAim(
                f"b{q}", float(rng.integers(1, 5)), rng.uniform(-60, 60, (n, 2)),
                rng.uniform(-0.5, 3.0, n), [None, 30.0][int(rng.integers(0, 2))],
                float(rng.uniform(10, 180))))
        else:
            behaviors.append(FixedBehavior(f"b{q}", float(rng.integers(1, 5)),
                                           _random_full(rng, k, n, domain)))
    helm = Helm(domain, behaviors, A)
    option = rng.integers(0, 2, n)
    ctx = HelmContext(t=0.0, position=rng.uniform(-50, 50, (n, 2)),
                      heading=rng.uniform(0, 360, n), speed=np.zeros(n),
                      speed_max=rng.uniform(0.5, 2.5, n), option=option,
                      contacts=Contacts.empty(n), domain=domain)
    res = helm.decide(ctx)
    for q, b in enumerate(behaviors):  # asked only where the behaviour runs
        if isinstance(b, FixedAim):
            np.testing.assert_array_equal(b.asked[0] if b.asked else np.zeros(0, int),
                                          np.flatnonzero(res.active[:, q]))
    for i in range(n):  # each agent: the solve of its running behaviours' objectives
        ran = [b for q, b in enumerate(behaviors) if res.active[i, q]]
        ref = solve(domain, [b.objective(ctx, np.array([i])) for b in ran],
                    np.array([[b.priority for b in ran]]), ctx.speed_max[[i]])
        assert (res.course[i], res.speed[i], res.utility[i]) == (
            ref.course[0], ref.speed[0], ref.utility[0])
    for i in range(n):  # the inspector renders the aims as the same objective
        assert helm.inspect(ctx, i).decision == (res.course[i], res.speed[i])


def test_an_aim_that_is_not_finite_or_not_an_aim_is_refused_by_name():
    domain = IvPDomain(8, 3)
    rng = np.random.default_rng(0)
    ctx = _ctx(domain, np.zeros(2, dtype=int), rng)
    good = FixedAim("good", 1.0, np.ones((2, 2)), np.ones(2), None, 180.0)
    for targets, speed, what in ((np.array([[0.0, 1.0], [np.nan, 0.0]]), np.ones(2),
                                  "targets must be finite"),
                                 (np.ones((2, 2)), np.array([1.0, np.inf]),
                                  "speed must be finite")):
        bad = FixedAim("bad", 1.0, targets, speed, None, 180.0)
        helm = Helm(domain, [good, bad], np.ones((1, 2)))
        with pytest.raises(ValueError, match=f"behaviour 'bad': {what}"):
            helm.decide(ctx)
        with pytest.raises(ValueError, match=what):
            bad.objective(ctx, np.arange(2))

    class Wrong(FixedAim):
        def aim(self, ctx: HelmContext, agents: np.ndarray) -> Aim:
            return Objective.of_course(np.zeros((len(agents), 8)))  # not an Aim

    helm = Helm(domain, [Wrong("wrong", 1.0, np.ones((2, 2)), np.ones(2), None, 1.0)],
                np.ones((1, 1)))
    with pytest.raises(ValueError, match="'wrong': aim\\(\\) returned Objective"):
        helm.decide(ctx)
    with pytest.raises(ValueError, match="targets must be"):
        Aim(np.ones(2), 1.0)
    with pytest.raises(ValueError, match="speed must be a scalar"):
        Aim(np.ones((3, 2)), np.ones(2))
    with pytest.raises(ValueError, match="course_basewidth_deg"):
        Aim(np.ones((3, 2)), 1.0, course_basewidth_deg=-1.0)
    with pytest.raises(AttributeError, match="immutable"):
        Aim(np.ones((3, 2)), 1.0).capture = 2.0  # type: ignore[misc]
