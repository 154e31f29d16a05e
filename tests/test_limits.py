"""Each limit is stated once: the scenario files, live commands, the API and the console's
controls all take it from the same declaration."""

from __future__ import annotations

import pytest

from console.commands import SPEED_MAX_MPS, WARP_MAX, WARP_MIN, CommandError, SetNOD, Warp
from console.runtime import Simulation
from console.scenarios import REGISTRY, make_scenario, scenario_class
from console.scenarios.config import NOD_RANGES, ConfigError, build, describe
from console.server.ui import controls as ui_controls


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_scenario_nod_fields_carry_the_one_nod_range(name: str) -> None:
    cls = scenario_class(name).Config
    nod_fields = [f for f in describe(cls) if f.name in NOD_RANGES]
    assert nod_fields or name == "ctf"  # ctf's NOD fields sit on its team config
    for f in nod_fields:
        r = NOD_RANGES[f.name]
        assert (f.min, f.max, f.unit) == (r.min, r.max, r.unit), f.name
        with pytest.raises(ConfigError, match=f.name):
            build(cls, {f.name: r.max * 2 + 1})
        top = {"u_max": NOD_RANGES["u_max"].max} if f.name == "u_min" else {}
        assert getattr(build(cls, {**top, f.name: r.max}), f.name) == r.max


def test_ctf_team_nod_fields_carry_the_one_nod_range() -> None:
    from console.scenarios.ctf.cbpa_team import CBPAParams

    fields = [f for f in describe(CBPAParams) if f.name in NOD_RANGES]
    assert {f.name for f in fields} >= {"d", "alpha", "beta", "gamma", "delta"}
    for f in fields:
        assert (f.min, f.max) == (NOD_RANGES[f.name].min, NOD_RANGES[f.name].max)


@pytest.mark.parametrize("key", sorted(NOD_RANGES))
def test_set_nod_accepts_the_range_and_refuses_beyond(key: str) -> None:
    sim = Simulation(make_scenario("demo"), seed=0)
    r = NOD_RANGES[key]
    # u_max ≥ u_min must hold at the top of either one's range
    top = {"u_max": NOD_RANGES["u_max"].max} if key == "u_min" else {}
    sim.apply(SetNOD(values={**top, key: r.max}))
    before = sim.params.copy()
    with pytest.raises(CommandError, match=key):
        sim.apply(SetNOD(values={key: r.max + abs(r.max) + 1.0}))
    with pytest.raises(CommandError, match=key):
        sim.apply(SetNOD(values={key: r.min - abs(r.min) - 1.0}))
    for k in NOD_RANGES:
        attr = "u_static" if k == "u" else k
        assert (getattr(sim.params, attr) == getattr(before, attr)).all()


def test_console_sliders_lie_inside_the_limits() -> None:
    for key, _label, lo, hi, _step in ui_controls.NOD_CONTROLS:
        r = NOD_RANGES[key]
        assert r.min <= lo < hi <= r.max, key
    assert {k for k, *_ in ui_controls.NOD_CONTROLS} == {
        k for k, r in NOD_RANGES.items() if r.slider is not None}
    Warp(factor=WARP_MIN)
    Warp(factor=WARP_MAX)
    with pytest.raises(CommandError):
        Warp(factor=WARP_MAX + 1)


def test_api_bounds_are_the_command_bounds() -> None:
    from pydantic import ValidationError

    from console.server.api import IntruderRequest, WarpRequest

    IntruderRequest(x=0.0, y=0.0, speed=SPEED_MAX_MPS)
    WarpRequest(factor=WARP_MIN)
    WarpRequest(factor=WARP_MAX)
    for bad in (lambda: IntruderRequest(x=0.0, y=0.0, speed=SPEED_MAX_MPS + 0.1),
                lambda: WarpRequest(factor=WARP_MAX + 0.1),
                lambda: WarpRequest(factor=WARP_MIN - 0.1)):
        with pytest.raises(ValidationError):
            bad()
