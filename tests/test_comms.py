"""The message layer: range, drops, staleness, latency, link loss, and locality."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from console.agents.comms import CommsConfig, CommsModel, CommsState
from console.agents.contacts import Contacts

DT = 0.1


def _messages(pos: np.ndarray, tick: int = 0, **extra: np.ndarray) -> dict[str, np.ndarray]:
    """Messages whose heading carries the tick so a report's age can be read back."""
    n = pos.shape[0]
    return {
        "position": np.asarray(pos, float),
        "heading": np.full(n, float(tick)),
        "speed": np.arange(n, dtype=float),
        "option": np.arange(n) % 2,
        "z": np.column_stack([np.arange(n), -np.arange(n)]).astype(float),
        **extra,
    }


def _line(*xs: float) -> np.ndarray:
    return np.column_stack([np.asarray(xs, float), np.zeros(len(xs))])


def test_range_cut_off() -> None:
    m = CommsModel(3, CommsConfig(comm_range=100.0), DT)
    s = m.exchange(0, _messages(_line(0.0, 99.9, 200.1)), np.random.default_rng(0))
    d = s.delivered.toarray()
    assert d[0, 1] and d[1, 0]
    assert not d[0, 2] and not d[2, 0]
    assert d[1, 2] == (200.1 - 99.9 <= 100.0)
    assert not d.diagonal().any()
    np.testing.assert_array_equal(s.contacts.neighbors_of(0), [1])
    assert not s.connected and s.n_components == 2


def test_critical_range_is_immune_to_drops() -> None:
    cfg = CommsConfig(comm_range=100.0, critical_range=30.0, drop_probability=1.0)
    m = CommsModel(3, cfg, DT)
    rng = np.random.default_rng(1)
    for t in range(50):
        s = m.exchange(t, _messages(_line(0.0, 29.0, 90.0), t), rng)
        d = s.delivered.toarray()
        assert d[0, 1] and d[1, 0]  # inside critical range: always
        assert not d[1, 2] and not d[2, 1] and not d[0, 2]  # in comm range: always dropped


def test_critical_range_beyond_comm_range_still_connects() -> None:
    m = CommsModel(2, CommsConfig(comm_range=10.0, critical_range=30.0), DT)
    s = m.exchange(0, _messages(_line(0.0, 25.0)), np.random.default_rng(0))
    assert s.delivered.nnz == 2


def test_drop_rate_matches_probability_and_links_drop_independently() -> None:
    p = 0.3
    m = CommsModel(2, CommsConfig(drop_probability=p, staleness_s=DT), DT)
    rng = np.random.default_rng(2)
    got = np.array([m.exchange(t, _messages(_line(0.0, 60.0), t), rng).delivered.toarray()
                    [[0, 1], [1, 0]] for t in range(2000)])
    rate = got.mean()
    assert rate == pytest.approx(1 - p, abs=0.03)
    both = np.mean(got[:, 0] & got[:, 1])
    assert both == pytest.approx((1 - p) ** 2, abs=0.03)


def test_report_outlives_its_link_for_exactly_the_staleness_time() -> None:
    cfg = CommsConfig(staleness_s=1.0)
    m = CommsModel(2, cfg, DT)
    rng = np.random.default_rng(3)
    pos = _line(0.0, 50.0)
    for t in range(10):
        s = m.exchange(t, _messages(pos, t), rng)
    assert len(s.contacts) == 2
    last_sent = 9
    up = np.array([True, False])  # vehicle 1's radio goes off
    seen = []
    for t in range(10, 30):
        s = m.exchange(t, _messages(pos, t), rng, link_up=up)
        seen.append(len(s.contacts))
        if len(s.contacts):
            # Both still hold the old report, ageing, with the values sent at tick 9.
            np.testing.assert_allclose(s.contacts.heading, last_sent)
            np.testing.assert_allclose(s.contacts.age, (t - last_sent) * DT)
    # Fresh while age ≤ 1.0 s, i.e. through tick 19; gone from tick 20.
    assert seen == [2] * 10 + [0] * 10
    assert s.degree.tolist() == [0, 0] and s.n_components == 2


def test_latency_delivers_what_was_sent_latency_ticks_ago() -> None:
    L = 3
    m = CommsModel(2, CommsConfig(latency_ticks=L), DT)
    rng = np.random.default_rng(4)
    for t in range(12):
        s = m.exchange(t, _messages(_line(0.0, 10.0 + t), t), rng)
        if t < L:
            assert len(s.contacts) == 0
        else:
            np.testing.assert_allclose(s.contacts.heading, t - L)
            np.testing.assert_allclose(s.contacts.age, L * DT)
            # Position as sent then, not where the sender is now.
            np.testing.assert_allclose(s.contacts.position[0], [10.0 + t - L, 0.0])


def test_range_is_judged_at_send_time() -> None:
    m = CommsModel(2, CommsConfig(latency_ticks=1), DT)
    rng = np.random.default_rng(5)
    m.exchange(0, _messages(_line(0.0, 50.0), 0), rng)
    s = m.exchange(1, _messages(_line(0.0, 500.0), 1), rng)  # moved apart after sending
    assert s.delivered.nnz == 2
    s = m.exchange(2, _messages(_line(0.0, 50.0), 2), rng)  # sent at 1, out of range then
    assert s.delivered.nnz == 0


def test_link_down_isolates_a_vehicle_both_ways() -> None:
    m = CommsModel(3, CommsConfig(staleness_s=DT), DT)
    rng = np.random.default_rng(6)
    pos = _line(0.0, 20.0, 40.0)  # all inside critical range of each other
    s = m.exchange(0, _messages(pos), rng, link_up=np.array([True, False, True]))
    d = s.delivered.toarray()
    assert not d[1].any() and not d[:, 1].any()
    assert d[0, 2] and d[2, 0]
    s = m.exchange(1, _messages(pos), rng)
    assert s.delivered.nnz == 6


def test_link_down_at_send_time_blocks_delivery_after_latency() -> None:
    m = CommsModel(2, CommsConfig(latency_ticks=2), DT)
    rng = np.random.default_rng(7)
    pos = _line(0.0, 10.0)
    m.exchange(0, _messages(pos), rng, link_up=np.array([False, True]))
    m.exchange(1, _messages(pos), rng)
    s = m.exchange(2, _messages(pos), rng)  # 0's tick-0 message never left
    np.testing.assert_array_equal(s.delivered.toarray(), [[False, True], [False, False]])


def test_extras_are_carried_row_for_row() -> None:
    m = CommsModel(3, CommsConfig(), DT)
    extra = np.arange(9.0).reshape(3, 3)
    battery = np.array([0.9, 0.5, 0.1])
    s = m.exchange(0, _messages(_line(0.0, 10.0, 20.0), battery=battery, cell=extra),
                   np.random.default_rng(0))
    c = s.contacts
    np.testing.assert_array_equal(c.extras["battery"], battery[c.index])
    np.testing.assert_array_equal(c.extras["cell"], extra[c.index])
    np.testing.assert_array_equal(c.option, (np.arange(3) % 2)[c.index])
    np.testing.assert_array_equal(c.z[:, 0], c.index)


def _run(seed: int, ticks: int = 60) -> list[CommsState]:
    rng_world = np.random.default_rng(100)
    m = CommsModel(12, CommsConfig(drop_probability=0.4, staleness_s=0.5), DT)
    rng = np.random.default_rng(seed)
    out = []
    pos = rng_world.uniform(0, 150, (12, 2))
    for t in range(ticks):
        pos = pos + rng_world.normal(0, 2, pos.shape)
        out.append(m.exchange(t, _messages(pos, t), rng))
    return out


def test_same_seed_same_run_and_another_seed_differs() -> None:
    a, b, c = _run(11), _run(11), _run(12)
    for sa, sb in zip(a, b, strict=True):
        assert (sa.delivered != sb.delivered).nnz == 0
        np.testing.assert_array_equal(sa.contacts.age, sb.contacts.age)
    assert any((sa.delivered != sc.delivered).nnz for sa, sc in zip(a, c, strict=True))


@settings(max_examples=25, deadline=None)
@given(
    st.integers(2, 15),
    st.floats(0.0, 0.9),
    st.integers(0, 3),
    st.floats(0.05, 1.0),
    st.integers(0, 2**31 - 1),
)
def test_reports_are_exactly_what_the_sender_sent(
    n: int, p: float, latency: int, staleness: float, seed: int
) -> None:
    cfg = CommsConfig(comm_range=60.0, critical_range=15.0, drop_probability=p,
                      staleness_s=staleness, latency_ticks=latency)
    m = CommsModel(n, cfg, DT)
    rng = np.random.default_rng(seed)
    world = np.random.default_rng(seed + 1)
    sent: list[dict[str, np.ndarray]] = []
    pos = world.uniform(0, 100, (n, 2))
    for t in range(25):
        pos = pos + world.normal(0, 5, pos.shape)
        msg = {"position": pos.copy(), "heading": world.uniform(0, 360, n),
               "speed": world.uniform(0, 2, n), "option": world.integers(0, 3, n),
               "z": world.normal(size=(n, 3)), "battery": world.uniform(0, 1, n)}
        sent.append(msg)
        s = m.exchange(t, msg, rng)
        c = s.contacts
        assert np.all(np.diff(c.owner) >= 0)
        same_owner = np.diff(c.owner) == 0
        assert np.all(np.diff(c.index)[same_owner] > 0)
        assert np.all(c.owner != c.index)
        assert np.all(c.age <= staleness + 1e-9) and np.all(c.age >= latency * DT - 1e-9)
        ticks_sent = t - np.rint(c.age / DT).astype(int)
        for row in range(len(c)):
            src = sent[ticks_sent[row]]
            k = c.index[row]
            np.testing.assert_array_equal(c.position[row], src["position"][k])
            assert c.heading[row] == src["heading"][k]
            assert c.speed[row] == src["speed"][k]
            assert c.option[row] == src["option"][k]
            np.testing.assert_array_equal(c.z[row], src["z"][k])
            assert c.extras["battery"][row] == src["battery"][k]
        adj = s.adjacency().toarray()
        expect = np.zeros((n, n))
        expect[c.owner, c.index] = 1.0
        np.testing.assert_array_equal(adj, expect)
        np.testing.assert_array_equal(s.degree, adj.sum(axis=1))


def test_connectivity_of_a_chain() -> None:
    m = CommsModel(4, CommsConfig(comm_range=100.0), DT)
    s = m.exchange(0, _messages(_line(0.0, 80.0, 160.0, 240.0)), np.random.default_rng(0))
    assert s.connected and s.n_components == 1
    assert s.degree.tolist() == [1, 2, 2, 1]
    m2 = CommsModel(4, CommsConfig(comm_range=100.0), DT)
    s2 = m2.exchange(0, _messages(_line(0.0, 80.0, 260.0, 340.0)), np.random.default_rng(0))
    assert not s2.connected and s2.n_components == 2


def test_set_config_applies_at_the_next_exchange() -> None:
    m = CommsModel(2, CommsConfig(comm_range=100.0, critical_range=0.0), DT)
    rng = np.random.default_rng(0)
    pos = _line(0.0, 150.0)
    assert m.exchange(0, _messages(pos), rng).delivered.nnz == 0
    m.set_config(CommsConfig(comm_range=200.0, critical_range=0.0))
    assert m.config.comm_range == 100.0  # not yet
    assert m.exchange(1, _messages(pos), rng).delivered.nnz == 2
    assert m.config.comm_range == 200.0


def test_shrinking_then_growing_staleness_keeps_only_readable_reports() -> None:
    m = CommsModel(2, CommsConfig(staleness_s=2.0), DT)
    rng = np.random.default_rng(0)
    pos = _line(0.0, 10.0)
    for t in range(5):
        m.exchange(t, _messages(pos, t), rng)
    off = np.array([False, True])
    m.set_config(CommsConfig(staleness_s=0.2))
    for t in range(5, 8):
        s = m.exchange(t, _messages(pos, t), rng, link_up=off)
    assert len(s.contacts) == 0  # reports from tick 4 are 0.3 s old
    m.set_config(CommsConfig(staleness_s=5.0))
    s = m.exchange(8, _messages(pos, 8), rng, link_up=off)
    # The tick-4 message fell out of the short ring: it must not come back to life.
    assert len(s.contacts) == 0
    s = m.exchange(9, _messages(pos, 9), rng)
    np.testing.assert_allclose(s.contacts.heading, 9.0)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"comm_range": -1.0}, "comm_range"),
        ({"critical_range": float("inf")}, "critical_range"),
        ({"drop_probability": 1.5}, "drop_probability"),
        ({"staleness_s": 0.0}, "staleness_s"),
        ({"latency_ticks": -1}, "latency_ticks"),
        ({"latency_ticks": 1.5}, "latency_ticks"),
    ],
)
def test_config_validation_names_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        CommsConfig(**kwargs)


def test_bad_exchange_input() -> None:
    m = CommsModel(2, CommsConfig(), DT)
    rng = np.random.default_rng(0)
    msg = _messages(_line(0.0, 10.0))
    with pytest.raises(ValueError, match="'z'"):
        m.exchange(0, {k: v for k, v in msg.items() if k != "z"}, rng)
    with pytest.raises(ValueError, match="position"):
        m.exchange(0, msg | {"position": np.zeros((2, 3))}, rng)
    with pytest.raises(ValueError, match="position"):
        m.exchange(0, msg | {"position": np.array([[0.0, np.nan], [1.0, 1.0]])}, rng)
    with pytest.raises(ValueError, match="link_up"):
        m.exchange(0, msg, rng, link_up=np.ones(3, bool))
    with pytest.raises(ValueError, match="tick"):
        m.exchange(-1, msg, rng)
    m.exchange(0, msg, rng)
    with pytest.raises(ValueError, match="tick"):
        m.exchange(0, msg, rng)
    with pytest.raises(ValueError, match=r"\['z'\] changed shape"):
        m.exchange(1, msg | {"z": np.zeros((2, 3))}, rng)
    # The refused message left the stored tick-0 reports intact.
    s = m.exchange(2, msg | {"heading": np.full(2, 7.0)}, rng)
    np.testing.assert_array_equal(s.contacts.heading, [7.0, 7.0])
    with pytest.raises(ValueError, match="fields changed"):
        m.exchange(3, msg | {"battery": np.ones(2)}, rng)
    with pytest.raises(ValueError, match="n_agents"):
        CommsModel(0, CommsConfig(), DT)
    with pytest.raises(ValueError, match="dt"):
        CommsModel(2, CommsConfig(), 0.0)


def test_a_staleness_window_too_long_to_store_is_refused() -> None:
    with pytest.raises(ValueError, match="staleness_s"):
        CommsModel(1000, CommsConfig(staleness_s=1e7), DT)  # refused before allocating
    m = CommsModel(1000, CommsConfig(staleness_s=2000.0), DT)  # 20 MB of link flags: fine
    pos = _line(*(1000.0 * np.arange(1000)))  # far apart: no links to compute
    with pytest.raises(ValueError, match="staleness_s"):
        m.exchange(0, _messages(pos), np.random.default_rng(0))  # + 20,001 × 56 kB messages
    m2 = CommsModel(1000, CommsConfig(), DT)
    m2.exchange(0, _messages(pos), np.random.default_rng(0))
    with pytest.raises(ValueError, match="GiB"):
        m2.set_config(CommsConfig(staleness_s=2000.0))
    m2.exchange(1, _messages(pos), np.random.default_rng(0))  # still running, as before
    assert m2.config == CommsConfig()


@pytest.mark.parametrize(("spread", "reach"), [(300.0, 40.0), (1e7, 1.0), (50.0, 0.0),
                                               (10.0, 500.0), (3.0, 5.0)])
def test_links_are_every_pair_within_reach(spread: float, reach: float) -> None:
    # Clustered and scattered boats, some on the same spot, some a hair beyond the reach.
    rng = np.random.default_rng(11)
    pos = np.vstack([rng.uniform(-spread, spread, (40, 2)), np.zeros((3, 2)),
                     [[reach, 0.0], [2 * reach + 1e-6, 0.0]]])
    n = pos.shape[0]
    m = CommsModel(n, CommsConfig(comm_range=reach, critical_range=0.0), DT)
    got = m.exchange(0, _messages(pos), rng).delivered.toarray()
    dist = np.hypot(*(pos[:, None, :] - pos[None, :, :]).transpose(2, 0, 1))
    np.testing.assert_array_equal(got, (dist <= reach) & ~np.eye(n, dtype=bool))


def test_neighbour_sums_are_over_each_holders_reports() -> None:
    m = CommsModel(3, CommsConfig(comm_range=15.0, critical_range=0.0), DT)
    c = m.exchange(0, _messages(_line(0.0, 10.0, 20.0)), np.random.default_rng(0)).contacts
    z = np.column_stack([np.arange(3), -np.arange(3)]).astype(float)  # as _messages sends
    expected = np.array([z[1], z[0] + z[2], z[1]])
    M, y = c.opinion_sums()
    np.testing.assert_array_equal(M, expected)
    np.testing.assert_array_equal(c.neighbor_sum(c.z), expected)
    np.testing.assert_array_equal(y, [2.0, 8.0, 2.0])
    np.testing.assert_array_equal(c.neighbor_sum(c.speed), [1.0, 2.0, 1.0])


def test_a_non_finite_position_is_refused_and_the_tick_can_be_sent_again() -> None:
    model, rng = CommsModel(2, CommsConfig(comm_range=50.0), dt=0.1), np.random.default_rng(0)
    msgs = {"position": np.array([[0.0, 0.0], [10.0, 0.0]]), "heading": np.array([0.0, 90.0]),
            "speed": np.array([1.0, 2.0]), "option": np.array([0, 1]),
            "z": np.array([[0.5, -0.5], [-0.25, 0.25]])}
    model.exchange(0, msgs, rng)
    bad = dict(msgs, position=np.array([[0.0, 0.0], [np.nan, 0.0]]), heading=np.array([7.0, 7.0]))
    with pytest.raises(ValueError, match="position"):
        model.exchange(1, bad, rng)
    # The refusal did not advance the clock: the same tick goes through afterwards.
    c = model.exchange(1, msgs, rng).contacts
    assert c.heading.tolist() == [90.0, 0.0] and c.position.tolist() == [[10.0, 0.0], [0.0, 0.0]]
    assert c.option.tolist() == [1, 0] and c.z.tolist() == [[-0.25, 0.25], [0.5, -0.5]]


def test_an_exchanges_contacts_carry_every_field_of_the_dataclass() -> None:
    # The exchange builds its Contacts without the dataclass's __init__: a field added to
    # Contacts must be filled there too.
    m = CommsModel(3, CommsConfig(comm_range=15.0, critical_range=0.0), DT)
    c = m.exchange(0, _messages(_line(0.0, 10.0, 20.0)), np.random.default_rng(0)).contacts
    assert set(vars(c)) == {f.name for f in dataclasses.fields(Contacts)}
    again = dataclasses.replace(c)
    assert again.n_agents == 3 and np.array_equal(again.owner, [0, 1, 1, 2])
    assert np.array_equal(c.index, [1, 0, 2, 1]) and c.z.flags.c_contiguous
