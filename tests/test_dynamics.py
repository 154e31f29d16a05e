"""USV dynamics: controllers, plant, battery, and input validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from console.agents.dynamics import (
    HERON,
    MODELS,
    SR_SURVEYOR,
    USIM_MARINE,
    WAMV,
    FleetDynamics,
    FleetState,
    USVModel,
    get_model,
)

DT = 0.1


def _run(model: USVModel, heading0: float, want_h: float, want_v: float, seconds: float):
    """Run one boat from rest and return the (heading, speed) trace and the final state."""
    dyn = FleetDynamics([model])
    s = FleetState.at(np.zeros((1, 2)), [heading0])
    hs, vs = [], []
    for _ in range(round(seconds / DT)):
        dyn.step(s, np.array([want_h]), np.array([want_v]), DT)
        hs.append(s.heading[0])
        vs.append(s.speed[0])
    return np.array(hs), np.array(vs), s


def test_heron_turns_to_east_at_full_thrust_no_faster_than_its_turn_rate() -> None:
    hs, _, s = _run(HERON, 0.0, 90.0, HERON.max_speed, 60.0)
    t = DT * np.arange(1, hs.size + 1)
    reached = np.flatnonzero(hs >= 88.0)
    assert reached.size, "never reached 88°"
    t88 = t[reached[0]]
    # The fastest possible turn is full rudder at full thrust.
    assert t88 >= 88.0 / HERON.max_turn_rate - 1e-9
    # Step by step the turn never beats the model's maximum rate, and does reach it
    # while the rudder is hard over at full thrust.
    steps = np.diff(np.concatenate([[0.0], hs]))
    assert steps.max() <= HERON.max_turn_rate * DT + 1e-9
    assert steps.max() >= 0.99 * HERON.max_turn_rate * DT
    # Settles on 90° ± 2° and stays there.
    settled = np.flatnonzero(np.abs(hs - 90.0) > 2.0)
    assert settled[-1] < hs.size - 100
    assert abs(s.heading[0] - 90.0) < 2.0
    assert abs(s.speed[0] - HERON.full_thrust_speed) < 0.1
    assert HERON.full_thrust_speed == pytest.approx(2.0)


def test_heron_speed_from_rest_reaches_90_percent_in_about_12_s() -> None:
    _, vs, _ = _run(HERON, 0.0, 0.0, 2.0, 30.0)
    t90 = DT * (np.flatnonzero(vs >= 0.9 * 2.0)[0] + 1)
    assert 10.0 <= t90 <= 14.0
    assert np.all(np.diff(vs) >= 0)  # no overshoot on the way up
    assert vs.max() <= 2.0 + 1e-9


def test_acceleration_limited_model_ramps_at_its_limit() -> None:
    _, vs, _ = _run(SR_SURVEYOR, 0.0, 0.0, 3.0, 30.0)
    dv = np.diff(np.concatenate([[0.0], vs])) / DT
    assert dv.max() <= SR_SURVEYOR.max_acceleration + 1e-9
    assert vs[round(10 / DT) - 1] == pytest.approx(1.5, abs=1e-6)  # 0.15 m/s² · 10 s


def test_braking_respects_max_deceleration() -> None:
    dyn = FleetDynamics([HERON])
    s = FleetState.at(np.zeros((1, 2)), [0.0])
    s.speed[:] = 2.0
    prev = 2.0
    for _ in range(400):
        dyn.step(s, np.array([0.0]), np.array([0.0]), DT)
        assert prev - s.speed[0] <= HERON.max_deceleration * DT + 1e-12
        prev = s.speed[0]
    assert s.speed[0] == 0.0  # stopped, not creeping forever


def test_heading_wraps_the_short_way_through_north() -> None:
    hs, _, _ = _run(HERON, 350.0, 10.0, 1.0, 10.0)
    # Every step turns right (clockwise) or holds: unwrap the trace and check.
    unwrapped = np.degrees(np.unwrap(np.radians(np.concatenate([[350.0], hs]))))
    assert np.all(np.diff(unwrapped) >= -1e-9)
    assert unwrapped.max() <= 370.0 + 2.0
    assert abs(((hs[-1] - 10.0 + 180) % 360) - 180) < 1.0
    assert np.all((hs >= 0) & (hs < 360))
    # And the mirror image turns left through 0.
    hs2, _, _ = _run(HERON, 10.0, 350.0, 1.0, 10.0)
    unwrapped2 = np.degrees(np.unwrap(np.radians(np.concatenate([[10.0], hs2]))))
    assert np.all(np.diff(unwrapped2) <= 1e-9)


def test_turn_costs_speed() -> None:
    # A boat circling hard (desired heading always 90° to its right) is slower.
    dyn = FleetDynamics([HERON])
    s = FleetState.at(np.zeros((1, 2)), [0.0])
    for _ in range(300):
        dyn.step(s, s.heading + 150.0, np.array([2.0]), DT)
    assert s.speed[0] < 0.5 * 2.0
    assert abs(s.rudder[0]) == pytest.approx(100.0)


def test_battery_drains_faster_fast_than_loitering() -> None:
    dyn = FleetDynamics([HERON, HERON])
    s = FleetState.at(np.zeros((2, 2)), [0.0, 0.0])
    for _ in range(3000):  # 5 minutes
        dyn.step(s, np.zeros(2), np.array([2.0, 0.3]), DT)
    fast, slow = s.energy_wh
    assert fast > 5 * slow
    assert s.battery[0] < s.battery[1] < 1.0
    np.testing.assert_allclose(1.0 - s.battery, s.energy_wh / HERON.battery_capacity_wh)


def test_heron_30_minute_patrol_uses_a_fifth_to_a_half_of_the_battery() -> None:
    for v in (1.6, 2.0):
        frac = float(HERON.power_w(v)) * 0.5 / HERON.battery_capacity_wh
        assert 0.2 <= frac <= 0.5
    assert float(HERON.power_w(0.3)) * 0.5 / HERON.battery_capacity_wh < 0.05


def test_empty_battery_stops_the_boat_and_draws_nothing_more() -> None:
    dyn = FleetDynamics([HERON])
    s = FleetState.at(np.zeros((1, 2)), [0.0], battery=0.001)  # 0.4 Wh: ~5 s flat out
    s.speed[:] = 2.0
    for _ in range(600):
        dyn.step(s, np.array([0.0]), np.array([2.0]), DT)
    assert s.battery[0] == 0.0
    assert s.thrust[0] == 0.0
    assert s.speed[0] == 0.0
    assert s.energy_wh[0] == pytest.approx(0.001 * HERON.battery_capacity_wh)
    y = s.y[0]
    dyn.step(s, np.array([0.0]), np.array([2.0]), DT)
    assert s.y[0] == y


def test_disabled_vehicle_coasts_to_a_stop_while_others_drive() -> None:
    dyn = FleetDynamics([HERON, HERON])
    s = FleetState.at(np.zeros((2, 2)), [0.0, 0.0])
    s.speed[:] = 1.5
    en = np.array([True, False])
    for _ in range(400):
        dyn.step(s, np.array([45.0, 45.0]), np.array([2.0, 2.0]), DT, enabled=en)
    assert s.speed[1] == 0.0 and s.thrust[1] == 0.0 and s.rudder[1] == 0.0
    assert s.heading[1] == 0.0  # no rudder: never turned
    assert s.y[1] > 0.0  # it drifted on before stopping
    assert s.speed[0] > 1.5 and abs(s.heading[0] - 45.0) < 2.0


def test_zero_desired_speed_means_zero_thrust_and_no_turning_at_rest() -> None:
    dyn = FleetDynamics([HERON])
    s = FleetState.at(np.zeros((1, 2)), [0.0])
    dyn.step(s, np.array([180.0]), np.array([0.0]), DT)
    assert s.thrust[0] == 0.0 and s.heading[0] == 0.0 and s.speed[0] == 0.0


def test_mixed_fleet_matches_homogeneous_fleets() -> None:
    models = [HERON, SR_SURVEYOR, WAMV, HERON, USIM_MARINE]
    rng = np.random.default_rng(3)
    pos = rng.uniform(-50, 50, (5, 2))
    hdg = rng.uniform(0, 360, 5)
    mixed = FleetState.at(pos, hdg)
    singles = [FleetState.at(pos[i : i + 1], hdg[i : i + 1]) for i in range(5)]
    dyn = FleetDynamics(models)
    dyns = [FleetDynamics([m]) for m in models]
    for _ in range(100):
        want_h = rng.uniform(0, 360, 5)
        want_v = rng.uniform(0, 3, 5)
        dyn.step(mixed, want_h, want_v, DT)
        for i in range(5):
            dyns[i].step(singles[i], want_h[i : i + 1], want_v[i : i + 1], DT)
    for i in range(5):
        assert mixed.x[i] == pytest.approx(singles[i].x[0], abs=1e-9)
        assert mixed.heading[i] == pytest.approx(singles[i].heading[0], abs=1e-9)


def test_thrust_map_inverse_picks_the_least_thrust_on_flat_stretches() -> None:
    assert float(USIM_MARINE.thrust_for_speed(5.0)) == pytest.approx(80.0)
    assert float(USIM_MARINE.speed_for_thrust(90.0)) == pytest.approx(5.0)
    assert float(HERON.thrust_for_speed(1.0)) == pytest.approx(40.0)
    assert float(HERON.thrust_for_speed(1.5)) == pytest.approx(70.0)
    t = np.linspace(0, 100, 101)
    for m in MODELS.values():
        v = m.speed_for_thrust(t)
        assert np.all(np.diff(v) >= 0)
        # Forward then inverse returns the least thrust with the same speed.
        np.testing.assert_allclose(m.speed_for_thrust(m.thrust_for_speed(v)), v, atol=1e-12)


def test_presets_and_lookup() -> None:
    assert get_model("heron") is HERON
    assert set(MODELS) >= {"heron", "sr_surveyor", "wamv"}
    with pytest.raises(ValueError, match=r"unknown USV model 'dinghy'.*heron"):
        get_model("dinghy")
    assert HERON.max_turn_rate == pytest.approx(120.0)
    assert WAMV.max_speed == pytest.approx(2.5)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"max_speed": 0.0}, "max_speed"),
        ({"turn_rate": 120.0}, "turn_rate"),
        ({"turn_speed_loss": 1.5}, "turn_speed_loss"),
        ({"max_acceleration": -1.0}, "max_acceleration"),
        ({"max_deceleration": math.nan}, "max_deceleration"),
        ({"thrust_map": ((0.0, 0.0), (50.0, 2.0), (40.0, 3.0))}, "thrust_map"),
        ({"thrust_map": ((0.0, 0.0), (50.0, 2.0), (100.0, 1.0))}, "thrust_map"),
        ({"thrust_map": ((10.0, 0.0), (100.0, 1.0))}, "thrust_map"),
        ({"battery_capacity_wh": 0.0}, "battery_capacity_wh"),
        ({"heading_kp": -1.0}, "heading_kp"),
    ],
)
def test_model_validation_names_the_field(change: dict, field: str) -> None:
    kwargs = {"name": "x", "max_speed": 2.0, "thrust_map": ((0.0, 0.0), (100.0, 2.0)),
              "turn_rate": 50.0} | change
    with pytest.raises(ValueError, match=field):
        USVModel(**kwargs)


def test_bad_inputs_are_rejected() -> None:
    dyn = FleetDynamics([HERON, HERON])
    s = FleetState.at(np.zeros((2, 2)), [0.0, 0.0])
    with pytest.raises(ValueError, match="desired_heading"):
        dyn.step(s, np.array([np.nan, 0.0]), np.ones(2), DT)
    with pytest.raises(ValueError, match="desired_speed"):
        dyn.step(s, np.zeros(2), np.array([1.0, np.inf]), DT)
    with pytest.raises(ValueError, match="desired_speed"):
        dyn.step(s, np.zeros(2), np.ones(3), DT)
    with pytest.raises(ValueError, match="dt"):
        dyn.step(s, np.zeros(2), np.ones(2), 0.0)
    with pytest.raises(ValueError, match="enabled"):
        dyn.step(s, np.zeros(2), np.ones(2), DT, enabled=np.ones(3, bool))
    with pytest.raises(ValueError, match="vehicles"):
        FleetDynamics([HERON]).step(s, np.zeros(2), np.ones(2), DT)
    with pytest.raises(ValueError, match="positions"):
        FleetState.at(np.zeros(3), [0.0])
    with pytest.raises(ValueError, match="battery"):
        FleetState.at(np.zeros((1, 2)), [0.0], battery=1.5)
    with pytest.raises(ValueError, match="models"):
        FleetDynamics(["heron"])  # type: ignore[list-item]


def test_state_constructor_normalises_headings() -> None:
    s = FleetState.at(np.zeros((3, 2)), [-90.0, 360.0, 725.0])
    np.testing.assert_allclose(s.heading, [270.0, 0.0, 5.0])
    assert s.positions.shape == (3, 2) and s.n == 3


finite = st.floats(min_value=-1e9, max_value=1e9, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(finite, finite, st.floats(0, 100)), min_size=1, max_size=6),
    st.floats(min_value=1e-3, max_value=60.0),
    st.sampled_from(list(MODELS.values())),
)
def test_never_nan_and_invariants_hold(cmds: list, dt: float, model: USVModel) -> None:
    n = len(cmds)
    dyn = FleetDynamics([model] * n)
    s = FleetState.at(np.zeros((n, 2)), np.zeros(n), battery=0.5)
    want = np.array(cmds)
    for _ in range(5):
        dyn.step(s, want[:, 0], want[:, 1], dt)
        for arr in (s.x, s.y, s.heading, s.speed, s.thrust, s.rudder, s.battery, s.energy_wh):
            assert np.all(np.isfinite(arr))
        assert np.all((s.heading >= 0) & (s.heading < 360))
        assert np.all((s.speed >= 0) & (s.speed <= model.full_thrust_speed + 1e-9))
        assert np.all((s.thrust >= 0) & (s.thrust <= 100))
        assert np.all(np.abs(s.rudder) <= model.max_rudder)
        assert np.all((s.battery >= 0) & (s.battery <= 0.5))
