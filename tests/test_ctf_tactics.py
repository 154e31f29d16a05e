"""The CBPA team's tactics: waves that outnumber the guards, defenders kept on our side."""

from __future__ import annotations

import dataclasses

import numpy as np
from test_ctf_game import _obs

from console.agents.contacts import Contacts
from console.agents.ivp import Helm, HelmContext, IvPDomain
from console.scenarios.ctf.cbpa_team import (
    ATTACK,
    DEFEND,
    CBPAParams,
    CBPATeamLogic,
    enemy_reach_time,
    guard_times,
    plan_wave,
)

EAST = [90.0] * 6


def test_two_runners_beat_one_guard_but_not_two():
    # Two of ours at the line; one enemy at its flag, two deep on our side.
    obs, r = _obs([(76.0, 30.0), (76.0, 50.0), (20.0, 40.0)],
                  [(135.0, 40.0), (30.0, 20.0), (30.0, 60.0)])
    assert list(plan_wave(obs, r, CBPAParams())) == [True, True, False]
    # The same with a second enemy back at its flag: no wave can win the race.
    obs, r = _obs([(76.0, 30.0), (76.0, 50.0), (20.0, 40.0)],
                  [(135.0, 40.0), (130.0, 30.0), (30.0, 60.0)])
    assert not plan_wave(obs, r, CBPAParams()).any()
    assert not plan_wave(obs, r, CBPAParams(wave=False)).any()


def test_a_guard_on_cooldown_does_not_count_until_it_is_over():
    blue = [(76.0, 30.0), (76.0, 50.0), (20.0, 40.0)]
    red = [(135.0, 40.0), (130.0, 30.0), (30.0, 60.0)]
    cooldown = [60.0] * 4 + [5.0, 60.0]  # red boat 4 tagged 5 s ago: 55 s to go
    obs, r = _obs(blue, red, cooldown=cooldown)
    g = guard_times(obs, r)
    assert g[1] == 55.0 and g[0] == 0.0
    assert list(plan_wave(obs, r, CBPAParams())) == [True, True, False]


def test_no_wave_leaves_our_flag_open_to_an_intruder_but_trailing_late_sends_all():
    blue = [(76.0, 30.0), (76.0, 50.0), (70.0, 40.0)]
    red = [(135.0, 40.0), (60.0, 20.0), (40.0, 60.0)]  # two intruders on our side
    obs, r = _obs(blue, red)
    wave = plan_wave(obs, r, CBPAParams())
    assert wave.sum() <= 2
    late, r = _obs(blue, red, score=[0, 1])
    late = dataclasses.replace(late, time_left=30.0)
    assert plan_wave(late, r, CBPAParams()).all()


def test_wave_members_are_ranked_first_and_go_straight_in():
    obs, r = _obs([(76.0, 30.0), (76.0, 50.0), (20.0, 40.0)],
                  [(135.0, 40.0), (30.0, 20.0), (30.0, 60.0)])
    logic = CBPATeamLogic(CBPAParams(), r)
    logic.behaviors((r.field_length, r.field_width))
    f = logic.inputs(obs)
    assert f[0] > f[2] and f[1] > f[2]
    logic.configure(obs, np.array([ATTACK, ATTACK, DEFEND]))
    assert logic.dash[:2].all() and not logic.evade.enabled.any()


def _chasing_defender_course(*, own_side: bool) -> float:
    """Course of our defender 1 m short of the line, its intruder just across heading home."""
    obs, r = _obs([(79.0, 40.0), (20.0, 40.0), (20.0, 60.0)],
                  [(82.0, 45.0), (150.0, 10.0), (150.0, 70.0)], heading=EAST)
    logic = CBPATeamLogic(CBPAParams(), r)
    behaviors, A_c = logic.behaviors((r.field_length, r.field_width))
    if not own_side:
        A_c = A_c.copy()
        A_c[:, behaviors.index(logic.own_side)] = 0
    helm = Helm(IvPDomain(), behaviors, A_c)
    helm.reset(3)
    option = np.array([DEFEND, DEFEND, DEFEND])
    logic.configure(obs, option)
    ctx = HelmContext(t=0.0, position=obs.own_position, heading=np.full(3, 90.0),
                      speed=np.full(3, 2.0), speed_max=obs.own_max_speed, option=option,
                      contacts=Contacts.empty(3, 2), domain=helm.domain)
    return float(helm.decide(ctx).course[0])


def test_a_defender_chasing_along_the_line_does_not_cross_it():
    course = _chasing_defender_course(own_side=True)
    assert np.sin(np.radians(course)) < 0.3  # (almost) no eastward component


def test_without_the_own_side_row_the_same_defender_would_cross():
    assert np.sin(np.radians(_chasing_defender_course(own_side=False))) > 0.3


def test_everyone_attacks_once_no_enemy_can_reach_our_flag_before_the_end():
    blue = [(76.0, 30.0), (76.0, 50.0), (20.0, 40.0)]
    red = [(135.0, 40.0), (130.0, 30.0), (120.0, 60.0)]
    obs, r = _obs(blue, red)
    assert not plan_wave(obs, r, CBPAParams()).any()
    assert enemy_reach_time(obs, r) > 40.0
    end = dataclasses.replace(obs, time_left=40.0)
    assert plan_wave(end, r, CBPAParams()).all()
    # A tagged enemy must go home first: it is further away in time.
    near = [(60.0, 40.0), (130.0, 30.0), (120.0, 60.0)]
    untagged, r = _obs(blue, near)
    assert enemy_reach_time(untagged, r) == (40.0 - 10.0) / 2.0
    tagged, r = _obs(blue, near, tagged=[False] * 3 + [True, False, False])
    assert enemy_reach_time(tagged, r) > 40.0
