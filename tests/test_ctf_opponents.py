"""The shipped opponents' rules, on hand-placed boats, and the helm behaviour through
which a team policy steers the runtime's boats."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_ctf_game import _obs

from console.agents.behaviors import avoid_collision
from console.agents.contacts import Contacts
from console.agents.ivp import Helm, HelmContext, IvPDomain
from console.scenarios.ctf.behaviors import EnemyAvoid, GoTo, KeepIn, Steer
from console.scenarios.ctf.opponents import DefaultTeam, RuleBasedTeam
from console.scenarios.ctf.rules import CTFRules


def _bearing(frm, to) -> float:
    d = np.asarray(to, dtype=float) - np.asarray(frm, dtype=float)
    return float(np.degrees(np.arctan2(d[0], d[1])) % 360.0)


def _rule_based(obs, r) -> tuple[np.ndarray, np.ndarray]:
    team = RuleBasedTeam()
    team.reset(0, obs.n_own, r, np.random.default_rng(0))
    return team.act(obs)


def _off(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def test_rule_based_chases_our_flag_carrier_with_all_but_one():
    # Red boat 3 carries our flag home, heading east; we are spread over our half.
    blue = [(40.0, 20.0), (30.0, 60.0), (70.0, 40.0)]
    red = [(50.0, 40.0), (150.0, 10.0), (150.0, 70.0)]
    obs, r = _obs(blue, red, heading=[90.0] * 6, has_flag=[False] * 3 + [True, False, False],
                  flag_carrier=[3, -1])
    course, speed = _rule_based(obs, r)
    # The two nearest our flag (boats 0 and 1) chase; the third attacks: alone against
    # the two guards at home, it waits on its lane behind the line.
    for i in (0, 1):
        assert _off(course[i], _bearing(blue[i], red[0])) < 45.0
    assert _off(course[2], _bearing(blue[2], (80.0 - 6.0, 40.0 + 20.0))) < 1.0
    assert (speed == 2.0).all()


def test_rule_based_defenders_take_different_intruders_nearest_first():
    # Two intruders deep on our side; the boats nearest the flag defend.
    blue = [(25.0, 30.0), (25.0, 50.0), (60.0, 40.0)]
    red = [(40.0, 20.0), (40.0, 60.0), (150.0, 40.0)]
    obs, r = _obs(blue, red)
    # Half the team defends (one of three) … unless it leads on score: then two.
    course, _ = _rule_based(obs, r)
    assert _off(course[0], _bearing(blue[0], red[0])) < 20.0
    assert _off(course[1], _bearing(blue[1], obs.enemy_flag)) < 30.0
    ahead, r = _obs(blue, red, score=[1, 0])
    course, _ = _rule_based(ahead, r)
    assert _off(course[0], _bearing(blue[0], red[0])) < 20.0
    assert _off(course[1], _bearing(blue[1], red[1])) < 20.0


def test_rule_based_guard_loiters_at_its_station():
    # No intruder: one defender, which sits at its station 12 m toward the nearest enemy.
    station = (20.0 + 12.0, 40.0)
    blue = [(station[0] + 1.0, station[1]), (70.0, 20.0), (70.0, 60.0)]
    red = [(100.0, 40.0), (150.0, 10.0), (150.0, 70.0)]
    obs, r = _obs(blue, red)
    course, speed = _rule_based(obs, r)
    assert speed[0] == pytest.approx(0.3)
    assert _off(course[0], 270.0) < 1.0  # back onto the station, due west


def test_rule_based_attacker_goes_round_a_ready_defender():
    # Our attacker heads east for the flag; a ready red defender sits 12 m in front.
    blue = [(100.0, 40.0), (20.0, 30.0), (20.0, 50.0)]
    red = [(112.0, 41.0), (150.0, 10.0), (150.0, 70.0)]
    obs, r = _obs(blue, red)
    course, _ = _rule_based(obs, r)
    direct = _bearing(blue[0], obs.enemy_flag)
    assert _off(course[0], direct) > 30.0  # swings wide …
    assert _off(course[0], direct) < 120.0  # … but not back home
    # Without the defender it goes straight.
    calm, r = _obs(blue, [(150.0, 41.0), (150.0, 10.0), (150.0, 70.0)])
    course, _ = _rule_based(calm, r)
    assert _off(course[0], direct) < 1.0


def test_default_team_keeps_its_roles():
    blue = [(30.0, 40.0), (20.0, 30.0), (20.0, 50.0)]
    red = [(140.0, 40.0), (150.0, 10.0), (60.0, 70.0)]
    obs, r = _obs(blue, red)
    team = DefaultTeam()
    team.reset(0, 3, r, np.random.default_rng(0))
    course, _ = team.act(obs)
    # Two of three attack: straight for the flag with no defender near …
    assert _off(course[0], _bearing(blue[0], obs.enemy_flag)) < 1.0
    assert _off(course[1], _bearing(blue[1], obs.enemy_flag)) < 1.0
    # … and the defender chases the intruder on our side (red boat 3).
    assert _off(course[2], _bearing(blue[2], red[2])) < 1.0
    one = DefaultTeam(n_attack=1)
    one.reset(0, 3, r, np.random.default_rng(0))
    assert _off(one.act(obs)[0][1], _bearing(blue[1], red[2])) < 1.0


def test_default_attacker_goes_round_a_ready_defender_and_home_with_the_flag():
    blue = [(100.0, 40.0), (20.0, 30.0), (20.0, 50.0)]
    red = [(115.0, 40.0), (150.0, 10.0), (150.0, 70.0)]  # a ready defender dead ahead
    team = DefaultTeam(avoid_range=30.0)
    team.reset(0, 3, CTFRules(), np.random.default_rng(0))
    obs, _ = _obs(blue, red)
    plain = DefaultTeam()
    plain.reset(0, 3, CTFRules(), np.random.default_rng(0))
    assert _off(plain.act(obs)[0][0], 90.0) < 1.0  # the shipped one goes straight
    course = team.act(obs)[0][0]
    assert 20.0 < _off(course, 90.0) < 90.0  # round it, not back
    cooling, _ = _obs(blue, red, cooldown=[30.0] * 3 + [1.0, 30.0, 30.0])
    assert _off(team.act(cooling)[0][0], 90.0) < 1.0  # a cooling one is harmless
    carrying, _ = _obs([(130.0, 40.0), (20.0, 30.0), (20.0, 50.0)],
                       [(150.0, 20.0), (150.0, 10.0), (150.0, 70.0)],
                       has_flag=[True] + [False] * 5)
    carrying = dataclasses.replace(carrying, enemy_flag_taken=True)
    courses = team.act(carrying)[0]
    # the carrier back over the line, the other attacker to our flag
    assert _off(courses[0], 270.0) < 1.0
    assert _off(courses[1], _bearing((20.0, 30.0), obs.own_flag)) < 1.0


@pytest.mark.parametrize(("course", "speed"), [(123.0, 1.2), (359.6, 0.0), (0.2, 2.0),
                                               (271.0, 0.75)])
def test_steer_makes_the_helm_answer_the_commanded_course_and_speed(course, speed):
    helm = Helm(IvPDomain(), [Steer()], np.ones((2, 1), dtype=int))
    helm.reset(2)
    helm.behaviors[0].set_command(np.array([course, 10.0]), np.array([speed, 1.0]))
    helm.behaviors[0].set_enabled(np.array([True, True]))
    ctx = HelmContext(t=0.0, position=np.zeros((2, 2)), heading=np.zeros(2),
                      speed=np.zeros(2), speed_max=np.full(2, 2.0),
                      option=np.zeros(2, dtype=np.int64), contacts=Contacts.empty(2, 2),
                      domain=helm.domain)
    res = helm.decide(ctx)
    # the nearest grid point: 1° courses, 0.1 m/s speeds on 0 … 2 m/s
    assert _off(res.course[0], course) <= 0.5
    assert abs(res.speed[0] - speed) <= 0.05 + 1e-9
    assert res.course[1] == pytest.approx(10.0) and res.speed[1] == pytest.approx(1.0)


def test_keep_in_runs_in_the_margin_band_and_turns_boats_back_in():
    keep = KeepIn(160.0, 80.0, margin_m=8.0)
    # mid-field, 5 m from the east edge, 2 m from the south edge, just outside the west
    pos = np.array([[80.0, 40.0], [155.0, 40.0], [80.0, 2.0], [-1.0, 40.0]])
    ctx = HelmContext(t=0.0, position=pos, heading=np.zeros(4), speed=np.zeros(4),
                      speed_max=np.full(4, 2.0), option=np.zeros(4, dtype=np.int64),
                      contacts=Contacts.empty(4, 2), domain=IvPDomain())
    assert list(keep.active(ctx, np.arange(4))) == [False, True, True, True]
    assert list(keep.active(ctx, np.array([3, 0]))) == [True, False]
    course = keep.objective(ctx, np.array([1, 2, 3])).course
    c = ctx.domain.course_values
    east, west, north, south = (int(np.argmin(np.abs(c - a))) for a in (90, 270, 0, 180))
    assert course[0, east] < course[0, west] == 100.0  # out of the east edge costs
    assert course[1, south] < course[1, north] == 100.0
    assert course[2, west] == 0.0 and course[2, east] == 100.0  # out: west is worthless


def test_enemy_avoid_selects_the_threats_once_a_decision_and_anew_when_they_change(monkeypatch):
    calls = []
    select = avoid_collision._report_ranges

    def counted(*args):
        calls.append(1)
        return select(*args)

    monkeypatch.setattr(avoid_collision, "_report_ranges", counted)
    evade = EnemyAvoid(pwt_outer_dist=30.0, pwt_inner_dist=10.0, min_util_cpa_dist=5.0,
                       max_util_cpa_dist=20.0, cpa_horizon_s=10.0)
    evade.reset(2)
    evade.set_enabled(np.array([True, True]))
    pos = np.array([[10.0, 10.0], [100.0, 10.0]])
    ctx = HelmContext(t=0.0, position=pos, heading=np.zeros(2), speed=np.zeros(2),
                      speed_max=np.full(2, 2.0), option=np.zeros(2, dtype=np.int64),
                      contacts=Contacts.empty(2, 2), domain=IvPDomain())
    # boat 0 has an enemy 10 m north, heading south at it
    evade.set_threats(np.array([0]), np.array([[10.0, 20.0]]), np.array([180.0]),
                      np.array([1.0]))
    agents = np.arange(2)
    assert list(evade.active(ctx, agents)) == [True, False]
    grid = evade.objective(ctx, np.array([0])).grid
    assert len(calls) == 1
    assert grid.min() < 100.0
    # new threats on the same context: selected again, and boat 0's gone
    evade.set_threats(np.array([1]), np.array([[100.0, 25.0]]), np.array([180.0]),
                      np.array([1.0]))
    assert list(evade.active(ctx, agents)) == [False, True]
    assert len(calls) == 2
    # a new context with the same threats: selected again
    ctx2 = dataclasses.replace(ctx, t=0.25)
    assert list(evade.active(ctx2, agents)) == [False, True]
    assert len(calls) == 3


@pytest.mark.parametrize(("targets", "speed"), [
    ([[1.0, 2.0], [np.nan, 0.0]], 1.0), ([[1.0, 2.0], [3.0, np.inf]], 1.0),
    ([[1.0, 2.0], [3.0, 4.0]], [1.0, -0.1]), ([[1.0, 2.0], [3.0, 4.0]], [1.0, np.nan]),
    ([[1.0, 2.0], [3.0, 4.0]], -1.0), ([[1.0, 2.0], [3.0, 4.0]], [1.0, 2.0, 3.0]),
    ([1.0, 2.0], 1.0)])
def test_goto_refuses_bad_targets_or_speeds_and_changes_nothing(targets, speed):
    goto = GoTo("go")
    goto.set_targets(np.array([[5.0, 6.0], [7.0, 8.0]]), np.array([0.5, 0.0]))
    with pytest.raises(ValueError, match="must be finite"):
        goto.set_targets(np.array(targets), speed)
    assert goto.targets.tolist() == [[5.0, 6.0], [7.0, 8.0]]
    assert goto.speed.tolist() == [0.5, 0.0]


@pytest.mark.parametrize(("course", "speed"), [
    ([10.0, np.nan], 1.0), ([np.inf, 0.0], 1.0), ([[1.0, 2.0]], 1.0), ([1.0, 2.0], -0.5),
    ([1.0, 2.0], [1.0, np.nan])])
def test_steer_refuses_a_bad_course_or_speed_and_changes_nothing(course, speed):
    steer = Steer()
    steer.set_command(np.array([10.0, 20.0]), np.array([1.0, 0.0]))
    with pytest.raises(ValueError, match="must be finite"):
        steer.set_command(np.array(course), speed)
    assert steer.course.tolist() == [10.0, 20.0] and steer.speed.tolist() == [1.0, 0.0]


def test_rule_based_attackers_rush_together_past_a_lone_guard():
    # Two attackers of ours on their side, one ready enemy guard near its flag, its other
    # boats on our side (intruders: they cannot tag here). Two against one: both go
    # straight for the flag; the old potential field swung them round the guard.
    blue = [(25.0, 40.0), (110.0, 30.0), (110.0, 50.0)]
    red = [(122.0, 40.0), (60.0, 20.0), (60.0, 60.0)]
    obs, r = _obs(blue, red)
    course, speed = _rule_based(obs, r)
    for i in (1, 2):
        assert _off(course[i], _bearing(blue[i], obs.enemy_flag)) < 1.0
        assert speed[i] == 2.0
    # A second ready guard makes it two against two: neither rushes, each keeps off.
    two, r = _obs(blue, [(122.0, 40.0), (150.0, 40.0), (60.0, 60.0)])
    course, _ = _rule_based(two, r)
    for i in (1, 2):
        assert _off(course[i], _bearing(blue[i], two.enemy_flag)) > 10.0


def test_rule_based_lone_attacker_waits_behind_the_line_until_the_guard_cools():
    # One attacker (the third boat is tagged) against one ready guard: it waits on its
    # lane 6 m behind the line, 20 m north of the flag's y, where it cannot be tagged.
    blue = [(25.0, 38.0), (75.0, 40.0), (40.0, 70.0)]
    red = [(135.0, 40.0), (100.0, 5.0), (100.0, 75.0)]  # two far from their flag
    tagged = [False, False, True, False, False, False]
    obs, r = _obs(blue, red, tagged=tagged)
    course, _ = _rule_based(obs, r)
    assert _off(course[1], _bearing(blue[1], (74.0, 60.0))) < 1.0
    # The guard has just tagged (its cooldown runs 30 s): the attacker reaches the
    # grab zone in 27.5 s, before the guard can tag again, so it goes now.
    cooling, r = _obs(blue, red, tagged=tagged, cooldown=[30.0] * 3 + [0.0, 30.0, 30.0])
    course, _ = _rule_based(cooling, r)
    assert _off(course[1], _bearing(blue[1], cooling.enemy_flag)) < 1.0
    # A guard on its way home to be untagged counts as ready too.
    back, r = _obs(blue, [(150.0, 40.0), (100.0, 5.0), (100.0, 75.0)],
                   tagged=[*tagged[:3], True, False, False])
    assert _off(_rule_based(back, r)[0][1], _bearing(blue[1], (74.0, 60.0))) < 1.0


def test_rule_based_carrier_runs_home_by_the_lane_the_defenders_leave_open():
    # Our carrier at (125, 40); a ready enemy sits on the straight way home, 30 m off
    # (outside the potential field's 30 m), two more behind. It takes an outer lane.
    blue = [(125.0, 40.0), (25.0, 30.0), (25.0, 50.0)]
    red = [(95.0, 40.0), (150.0, 10.0), (150.0, 70.0)]
    obs, r = _obs(blue, red, has_flag=[True] + [False] * 5, flag_carrier=[-1, 0])
    course, _ = _rule_based(obs, r)
    assert 20.0 < _off(course[0], 270.0) < 80.0
    # With nobody between it and the line it runs straight across.
    clear, r = _obs(blue, [(150.0, 40.0), (150.0, 10.0), (150.0, 70.0)],
                    has_flag=[True] + [False] * 5, flag_carrier=[-1, 0])
    assert _off(_rule_based(clear, r)[0][0], 270.0) < 5.0


@pytest.mark.parametrize("kw", [{"home_lanes": 0}, {"guard_zone": -1.0},
                                {"rush_margin": float("nan")}, {"stage_offset": np.inf}])
def test_rule_based_refuses_bad_settings(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        RuleBasedTeam(**kw)
