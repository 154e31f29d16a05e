"""The CTF game loop, the team-policy interface, the CBPA team, batches and the
console adapter (conformance check and a short seeded rollout)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from console.scenarios import check_scenario, make_scenario
from console.scenarios.ctf import (
    CBPAParams,
    CTFConfig,
    CTFRules,
    CTFScenario,
    Game,
    TeamObservation,
    TeamPolicy,
    format_table,
    make_policy,
    play_game,
    run_batch,
    summarise,
)
from console.scenarios.ctf.batch import bootstrap_mean, wilson
from console.scenarios.ctf.cbpa_team import (
    ATTACK,
    DEFEND,
    CBPATeamLogic,
    attack_count_table,
    f_ave_for,
    team_nod_step,
)
from console.scenarios.ctf.policy import mirror_course, observe
from console.scenarios.ctf.rules import BLUE as BLUE_TEAM
from console.scenarios.ctf.rules import RED as RED_TEAM
from console.scenarios.ctf.rules import GameState

SHORT = CTFRules(duration=20.0)


class AllIn:
    """Everyone at the enemy flag and back (the docs' example policy)."""

    def __init__(self) -> None:
        self.seen: list[TeamObservation] = []

    def reset(self, team, n_boats, rules, rng):
        self.team = team

    def act(self, obs):
        self.seen.append(obs)
        target = np.where(obs.own_has_flag[:, None], obs.own_flag, obs.enemy_flag)
        d = target - obs.own_position
        return np.degrees(np.arctan2(d[:, 0], d[:, 1])) % 360, np.full(obs.n_own, 2.0)


def test_a_seeded_game_is_deterministic_and_seeds_differ():
    a = play_game("cbpa", "rule-based", SHORT, seed=3)
    b = play_game("cbpa", "rule-based", SHORT, seed=3)
    c = play_game("cbpa", "rule-based", SHORT, seed=4)
    assert a == b
    assert a.duration == pytest.approx(20.0)
    g1, g2 = Game("cbpa", "default", SHORT, seed=3), Game("cbpa", "default", SHORT, seed=4)
    g1.play()
    g2.play()
    assert not np.array_equal(g1.state.fleet.x, g2.state.fleet.x)
    assert c.seed == 4


def test_outside_policy_plugs_in_and_sees_its_own_frame():
    blue, red = AllIn(), AllIn()
    assert isinstance(blue, TeamPolicy)
    res = Game(blue, red, CTFRules(duration=5.0), seed=0).play()
    assert res.blue == "AllIn" and res.red == "AllIn"
    # Both teams decide at 4 Hz: red in the world update, our helm on the runtime's
    # schedule (the first tick at or after each quarter second).
    assert len(red.seen) == 20 and len(blue.seen) == 20
    for obs in (blue.seen[0], red.seen[0]):
        # Each team sees its own flag on the left, the enemy's on the right.
        assert obs.own_flag[0] < obs.scrimmage_x < obs.enemy_flag[0]
        assert (obs.own_position[:, 0] < obs.scrimmage_x).all()
        assert np.allclose(obs.own_heading, 90.0)  # facing the enemy in its own frame
    # Mirrored red: boats heading for the enemy flag move toward lower world x.
    g = Game(AllIn(), AllIn(), CTFRules(duration=10.0, starts="fixed"), seed=0)
    x0 = g.state.fleet.x.copy()
    g.play()
    n = g.rules.team_size
    assert (g.state.fleet.x[:n] > x0[:n]).all() and (g.state.fleet.x[n:] < x0[n:]).all()


@pytest.mark.parametrize(("blue", "red", "seed"), [("cbpa", "rule-based", 0),
                                                   ("rule-based", "default", 1)])
def test_a_batch_game_is_the_console_scenario_run_through_the_runtime(blue, red, seed):
    """One engine: the game ``cbpa batch ctf`` plays is the console's ``ctf`` scenario
    ticked by the runtime — same events, same score."""
    from console.runtime import Simulation

    rules = CTFRules(duration=60.0)
    (batch,) = run_batch(blue, red, games=1, seed=seed, rules=rules)
    sc = make_scenario("ctf", overrides={"duration": "60", "blue": blue, "red": red})
    sim = Simulation(sc, seed=seed)
    sim.run(600.0)
    assert sc.finished(sim) and sim.t == pytest.approx(60.0, abs=0.11)
    assert sc.result(sim) == batch
    assert batch.events, "the game should have something to compare"
    m = sc.metrics(sim)
    assert (m["score"]["blue"], m["score"]["red"]) == batch.score
    kinds = [(e["t"], e["kind"]) for e in m["events"]]
    assert kinds == [(t, kind) for t, kind, _, _ in batch.events]


def test_who_drives_our_boats():
    """cbpa: the runtime's NOD with the authors' couplings and the attack/defend
    behaviours; no-nod: the same without couplings; a named policy: one Steer."""
    cbpa, ablation = Game("cbpa", "default", SHORT), Game("no-nod", "default", SHORT)
    assert (cbpa.sim.params.gamma == -0.55).all() and (ablation.sim.params.gamma == 0).all()
    assert (ablation.sim.params.alpha == 0).all() and (ablation.sim.params.beta == 0).all()
    assert "attack_waypoint" in [b.name for b in ablation.sim.behaviors]
    steered = Game("rule-based", "default", SHORT)
    assert [b.name for b in steered.sim.behaviors] == ["steer"]
    assert steered.scenario.logic is None and steered.result().blue == "rule-based"


def test_mirror_is_its_own_inverse():
    c = np.array([0.0, 45.0, 90.0, 271.5])
    assert np.allclose(mirror_course(1, mirror_course(1, c)), c)
    assert np.allclose(mirror_course(1, np.array([90.0])), [270.0])
    assert np.allclose(mirror_course(0, c), c)


class Broken(AllIn):
    def act(self, obs):
        return np.full(obs.n_own, np.nan), np.zeros(obs.n_own)


def test_bad_policy_output_is_refused():
    with pytest.raises(ValueError, match="NaN"):
        Game(Broken(), "default", SHORT, seed=0).play()
    with pytest.raises(ValueError, match="unknown team policy"):
        make_policy("nobody")
    with pytest.raises(ValueError, match="seed"):
        Game("cbpa", "default", SHORT, seed=-1)


def test_tagged_boats_are_driven_home_whatever_the_policy():
    g = Game(AllIn(), AllIn(), CTFRules(duration=60.0), seed=0)
    g.state.tagged[0] = True
    g.sim.state.x[0], g.sim.state.y[0] = 70.0, 40.0
    for _ in range(500):
        g.step()
        if not g.state.tagged[0]:
            break
    assert not g.state.tagged[0]
    assert np.hypot(g.state.fleet.x[0] - 20.0, g.state.fleet.y[0] - 40.0) < 10.0


def test_team_nod_spreads_roles_and_follows_the_input():
    """Competitive coupling splits three boats with no common input (dissensus); a strong
    common input sends all of them one way."""
    from console.agents.nod import AgentParams

    p = AgentParams.from_nod(CBPAParams().nod(), 3)
    A = np.ones((3, 3)) - np.eye(3)
    z, u = np.zeros(3), np.full(3, CBPAParams().u)
    rank = np.array([0.05, 0.0, -0.05])
    for _ in range(160):
        z, u = team_nod_step(z, u, rank, A, p, 0.25)
    assert (z > 0).any() and (z < 0).any()
    z = np.zeros(3)
    for _ in range(160):
        z, u = team_nod_step(z, u, rank + 3.0, A, p, 0.25)
    assert (z > 0).all()


def test_f_ave_sets_how_many_attack_for_three_boats():
    table = attack_count_table(3, CBPAParams())
    counts = {c for _, c in table}
    assert counts == {0, 1, 2, 3}
    # Small positive f_ave: one attacker; small negative: two (the dissensus plateaus).
    assert f_ave_for(1, table) > 0 > f_ave_for(2, table)
    assert f_ave_for(0, table) < f_ave_for(2, table) and f_ave_for(3, table) > f_ave_for(1,
                                                                                          table)
    # Without coupling every boat just follows the sign of its input: beyond f_net's
    # spread all attack or none, and inside it (resolved by the uncoupled table's finer
    # grid) f_ave still sets how many, between two of f_net's components (±0.07).
    p = CBPAParams()
    plain = attack_count_table(3, p, influence=False)
    assert {c for f, c in plain if abs(f) >= 0.2} == {0, 3}
    assert {c for _, c in plain} == {0, 1, 2, 3}
    spread = p.select_gain / np.sqrt(2.0)
    assert -spread < f_ave_for(1, plain) < 0.0 < f_ave_for(2, plain) < spread


def _obs(blue, red, heading=None, **state):
    r = CTFRules(team_size=len(blue))
    g = GameState.start(r, np.random.default_rng(0))
    g.fleet.x[:] = [p[0] for p in blue + red]
    g.fleet.y[:] = [p[1] for p in blue + red]
    if heading is not None:
        g.fleet.heading[:] = heading
    for k, v in state.items():
        getattr(g, k)[:] = v
    return observe(g, r, 0, np.full(2 * len(blue), 2.0)), r


def test_defenders_share_intruders_with_staggered_leads():
    obs, r = _obs([(30.0, 30.0), (32.0, 50.0), (60.0, 40.0)],
                  [(50.0, 40.0), (150.0, 10.0), (150.0, 70.0)])
    logic = CBPATeamLogic(CBPAParams(), r)
    logic.behaviors((r.field_length, r.field_width))
    option = np.array([DEFEND, DEFEND, ATTACK])
    logic.configure(obs, option)
    assert list(logic.intercept.enabled) == [True, True, False]
    assert not logic.guard.enabled.any()
    # Both chase the one intruder; the nearer aims lead_first ahead, the other further.
    h = np.radians(obs.enemy_heading[0])
    ahead = (logic.intercept.targets[:2] - obs.enemy_position[0]) @ np.array(
        [np.sin(h), np.cos(h)])
    d = np.hypot(*(obs.own_position[:2] - obs.enemy_position[0]).T)
    near, far = np.argsort(d)
    assert ahead[near] == pytest.approx(logic.params.lead_first)
    assert ahead[far] == pytest.approx(logic.params.lead_first + logic.params.lead_step)
    assert logic.attack.enabled[2] and not logic.home.enabled.any()


def test_tagged_boat_runs_nothing_but_home():
    obs, r = _obs([(60.0, 30.0), (32.0, 50.0), (60.0, 40.0)],
                  [(150.0, 40.0), (150.0, 10.0), (150.0, 70.0)],
                  tagged=[True, False, False, False, False, False])
    logic = CBPATeamLogic(CBPAParams(), r)
    logic.behaviors((r.field_length, r.field_width))
    logic.configure(obs, np.array([ATTACK, DEFEND, ATTACK]))
    assert list(logic.home.enabled) == [True, False, False]
    for b in (logic.attack, logic.intercept, logic.guard, logic.evade):
        assert not b.enabled[0]


def test_cbpa_team_decides_within_the_domain():
    g = Game("cbpa", "rule-based", CTFRules(duration=10.0), seed=2)
    g.play()
    sim = g.sim
    assert np.isfinite(sim.Z).all() and set(sim.option) <= {ATTACK, DEFEND}
    assert ((sim.desired_heading >= 0) & (sim.desired_heading < 360)).all()
    assert ((sim.desired_speed >= 0) & (sim.desired_speed <= 2.0)).all()


def test_batch_is_seeded_and_summarised():
    res = run_batch("default", "default", games=2, seed=5, workers=1, rules=SHORT)
    assert [r.seed for r in res] == [5, 6]
    s = summarise(res)
    assert s.games == 2 and s.wins + s.ties + s.losses == 2
    assert 0 <= s.win_rate.ci[0] <= s.win_rate.value <= s.win_rate.ci[1] <= 1
    row = s.to_dict()
    assert row["win_rate"] == s.win_rate.value and row["grabs_allowed_ci"] == list(
        s.grabs_allowed.ci)
    text = format_table([s])
    assert "default" in text and "Win %" in text
    json.dumps(s.to_dict())
    lo, hi = wilson(89, 100)
    assert lo < 0.89 < hi and hi - lo < 0.15
    assert wilson(0, 10)[0] == 0.0
    lo, hi = bootstrap_mean(np.array([1.0, 2.0, 3.0, 4.0]))
    assert 1.0 <= lo < 2.5 < hi <= 4.0
    with pytest.raises(ValueError, match="games"):
        run_batch("cbpa", "default", games=0)


def test_cli_batch_prints_the_table(tmp_path, capsys):
    from console.cli import main

    out = tmp_path / "r.json"
    rc = main(["batch", "ctf", "--games", "2", "--blue", "default", "--red",
               "default,rule-based", "--workers", "1", "--set", "duration=10",
               "--out", str(out), "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "rule-based" in text and "Capt. allowed" in text
    doc = json.loads(out.read_text())
    assert len(doc["results"]["default"]) == 2 and len(doc["rows"]) == 2
    assert main(["batch", "ctf", "--red", "nobody", "--games", "1"]) == 2


def test_team_gains_tune_live_and_rules_do_not():
    """The inputs' gains reach the running team logic (and move the inputs); the rules
    and the behaviours' fixed parameters are refused while a game runs."""
    from console.commands import CommandError, SetScenario
    from console.runtime import Simulation

    sim = Simulation(make_scenario("ctf", overrides={"red": "default"}), seed=4)
    sim.run(20.0)
    sc = sim.scenario
    obs = sc._observation(sim)
    before = sc.logic.inputs(obs)
    sim.apply(SetScenario(values={"select_gain": 0.05, "carrier_input": 1.0}))
    assert sc.logic.params.select_gain == 0.05 and sc.logic.params.carrier_input == 1.0
    after = sc.logic.inputs(obs)
    # f = f_ave + f_net (length select_gain) + c·carrier: a shorter f_net pulls the
    # inputs together.
    assert np.ptp(after) < np.ptp(before)
    for bad in ({"tag_radius": 5.0}, {"evade_range": 50.0}, {"select_gain": 11.0},
                {"select_gain": float("nan")}):
        with pytest.raises(CommandError):
            sim.apply(SetScenario(values=bad))
    assert sc.config.tag_radius == 10.0 and sc.logic.params.select_gain == 0.05
    sim.run(25.0)  # and the game goes on with the new gains
    assert np.all(np.isfinite(sim.Z))


@pytest.mark.parametrize("blue", ["cbpa", "rule-based"])
def test_scenario_conformance(blue):
    check_scenario(CTFScenario, config=CTFConfig(blue=blue), ticks=40)


def test_scenario_plays_the_game_and_renders_it():
    from console.runtime import Simulation

    sc = make_scenario("ctf", overrides={"duration": "30", "red": "default"})
    sim = Simulation(sc, seed=1)
    sim.run(1000.0)
    assert sc.finished(sim) and sim.t == pytest.approx(30.0)
    m = sc.metrics(sim)
    assert m["done"] and set(m["score"]) == {"blue", "red"}
    w = sim.snapshot()["world"]
    hud = w["hud"]
    assert hud["game_clock"] == "0:30 (final)" and hud["score"] == m["score"]
    assert {o["name"] for o in w["objects"]} >= {"blue flag", "red flag", "red-1", "red-3"}
    assert any(line["name"] == "scrimmage" for line in w["lines"])
    assert set(hud["attack_defend"]) == set(sim.names)
    json.dumps(sim.snapshot())


def test_render_marks_tagged_boats_and_carriers_of_both_teams():
    """The HUD lists who is tagged and who carries a flag; our boats' map labels say it
    too (the red boats' names already do), and the carried flag rides on its carrier."""
    from console.runtime import Simulation

    sc = make_scenario("ctf", overrides={"red": "default"})
    sim = Simulation(sc, seed=2)
    sim.run(1.0)
    g, n = sc.game, sc.rules.team_size
    g.has_flag[0] = True
    g.flag_carrier[RED_TEAM] = 0  # abe carries the red flag
    g.tagged[1] = True  # ben is tagged
    g.has_flag[n + 2] = True
    g.flag_carrier[BLUE_TEAM] = n + 2  # red-3 carries ours
    g.tagged[n] = True
    w = sc.render(sim)
    hud = w["hud"]
    assert hud["blue_has_flag"] == [sim.names[0]] and hud["blue_tagged"] == [sim.names[1]]
    assert hud["red_has_flag"] == ["red-3"] and hud["red_tagged"] == ["red-1"]
    assert w["vehicle_notes"] == {sim.names[0]: "⚑", sim.names[1]: "(tagged)"}
    names = {o["name"] for o in w["objects"]}
    assert {"red-1 (tagged)", "red-3 ⚑"} <= names
    flags = {o["name"]: o for o in w["objects"] if o["kind"] == "flag"}
    assert flags["red flag"]["carried_by"] == sim.names[0]
    assert (flags["red flag"]["x"], flags["red flag"]["y"]) == (g.fleet.x[0], g.fleet.y[0])
    assert flags["blue flag"]["carried_by"] == "red-3"
    # A carried flag has no label of its own: it would sit on its carrier's.
    assert flags["red flag"]["label"] == "" and flags["blue flag"]["label"] == ""
    g.has_flag[0], g.flag_carrier[RED_TEAM] = False, -1
    assert {o["name"]: o for o in sc.render(sim)["objects"]}["red flag"]["label"] is None
    assert hud["game_clock"] == "0:01 (9:59 left)"
    # Each flag's grab zone is drawn at home, unlabelled (the flag's label names it).
    zones = {z["name"]: z for z in w["regions"] if z["name"].endswith("grab zone")}
    assert set(zones) == {"blue grab zone", "red grab zone"}
    for name, (fx, fy) in (("blue grab zone", sc.rules.flags[BLUE_TEAM]),
                           ("red grab zone", sc.rules.flags[RED_TEAM])):
        assert zones[name]["label"] == ""
        r = np.hypot(*(np.array(zones[name]["points"]) - (fx, fy)).T)
        assert np.allclose(r, sc.rules.grab_radius, atol=0.01)


def test_process_mapper_matches_sequential_order() -> None:
    from console.batch import process_mapper

    seq = run_batch("default", "default", games=2, seed=5, workers=1, rules=SHORT)
    par = run_batch("default", "default", games=2, seed=5, workers=2, rules=SHORT,
                    mapper=process_mapper(2))
    assert [g.to_dict() for g in seq] == [g.to_dict() for g in par]


def test_cli_batch_checks_its_output_and_workers_first(tmp_path, capsys):
    """A bad --out or --workers is refused before any game is played."""
    from console.cli import main

    folder = tmp_path / "a_folder"
    folder.mkdir()
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for argv, message in (
            (["--out", str(folder)], "is a folder"),
            (["--out", str(blocker / "r.json")], "cannot make its folder"),
            (["--workers", "0"], "--workers must be ≥ 1"),
    ):
        assert main(["batch", "ctf", "--games", "1", "--quiet", *argv]) == 2
        err = capsys.readouterr()
        assert message in err.err and "games in" not in err.out


def test_split_trace_follows_the_game_state():
    """The trace logs the split whenever the wanted count or the census changes, and
    every event; the opinions follow the wanted count within the game."""
    from console.scenarios.ctf.batch import split_trace

    rows = split_trace("default", seed=3, until=90.0)
    assert rows[0]["t"] <= 0.3 and rows[-1]["t"] <= 90.0
    assert all(0 <= r["wanted"] <= 3 and len(r["attack"]) <= 3 for r in rows)
    assert len({r["wanted"] for r in rows}) >= 2  # the game state moved f_ave
    # the census reaches the wanted count (the NOD settles on f_ave's plateau)
    assert any(len(r["attack"]) == r["wanted"] for r in rows[1:])
    assert json.dumps(rows)


def test_summary_nets_wins_against_losses():
    res = run_batch("default", "default", games=2, seed=5, workers=1, rules=SHORT)
    s = summarise(res)
    assert s.net.value == (s.wins - s.losses) / s.games
    assert s.net.ci[0] <= s.net.value <= s.net.ci[1]
    assert "(W − L) / games" in format_table([s])


@pytest.mark.parametrize("team", [BLUE_TEAM, RED_TEAM])
def test_an_observation_sets_every_field_as_its_init(team):
    r = CTFRules(team_size=2)
    g = GameState.start(r, np.random.default_rng(0))
    g.fleet.x[:] = [10.0, 20.0, 150.0, 140.0]
    g.fleet.y[:] = [5.0, 6.0, 7.0, 8.0]
    g.fleet.heading[:] = [0.0, 90.0, 271.5, 180.0]
    g.fleet.speed[:] = [0.5, 1.0, 1.5, 2.0]
    g.cooldown[:] = [r.tag_cooldown, 1.0, 2.0, r.tag_cooldown]
    g.tagged[:] = [False, True, False, True]
    g.has_flag[:] = [True, False, False, False]
    g.flag_carrier[:] = [-1, 0]
    g.score[:], g.grabs[:], g.captures[:], g.tags[:] = [3, 4], [5, 6], [1, 2], [7, 8]
    g.t = 12.5
    vmax = np.array([2.0, 2.1, 2.2, 2.3])
    obs = observe(g, r, team, vmax)
    fields = {f.name for f in dataclasses.fields(TeamObservation)}
    assert set(vars(obs)) == fields  # every field, nothing else
    own, enemy = ([0, 1], [2, 3]) if team == BLUE_TEAM else ([2, 3], [0, 1])
    o, e = team, 1 - team
    L = r.field_length
    x = np.array([10.0, 20.0, 150.0, 140.0]) if team == BLUE_TEAM else L - np.array(
        [10.0, 20.0, 150.0, 140.0])
    hdg = [0.0, 90.0, 271.5, 180.0] if team == BLUE_TEAM else [0.0, 270.0, 88.5, 180.0]
    for side, idx in (("own", own), ("enemy", enemy)):
        assert np.array_equal(getattr(obs, f"{side}_position"),
                              np.column_stack([x[idx], np.array([5.0, 6.0, 7.0, 8.0])[idx]]))
        assert np.array_equal(getattr(obs, f"{side}_heading"), np.array(hdg)[idx])
        assert np.array_equal(getattr(obs, f"{side}_speed"), g.fleet.speed[idx])
        assert np.array_equal(getattr(obs, f"{side}_tagged"), g.tagged[idx])
        assert np.array_equal(getattr(obs, f"{side}_has_flag"), g.has_flag[idx])
        assert np.array_equal(getattr(obs, f"{side}_tag_ready"),
                              g.cooldown[idx] >= r.tag_cooldown)
        assert np.array_equal(getattr(obs, f"{side}_cooldown_left"),
                              r.tag_cooldown - g.cooldown[idx])
    assert np.array_equal(obs.own_max_speed, vmax[own])
    flags = r.flags
    assert np.array_equal(obs.own_flag, [flags[o, 0] if o == BLUE_TEAM else L - flags[o, 0],
                                         flags[o, 1]])
    assert np.array_equal(obs.enemy_flag, [flags[e, 0] if o == BLUE_TEAM else L - flags[e, 0],
                                           flags[e, 1]])
    assert (obs.own_flag_taken, obs.enemy_flag_taken) == ((False, True) if team == BLUE_TEAM
                                                          else (True, False))
    counts = {"score": [3, 4], "grabs": [5, 6], "captures": [1, 2], "tags": [7, 8]}
    for k, v in counts.items():
        assert (getattr(obs, f"own_{k}"), getattr(obs, f"enemy_{k}")) == (v[o], v[e])
        assert type(getattr(obs, f"own_{k}")) is int
    assert (obs.team, obs.t, obs.time_left, obs.rules) == (team, 12.5, r.duration - 12.5, r)
    assert obs.field == (r.field_length, r.field_width)
    assert obs.scrimmage_x == (r.scrimmage_x if team == BLUE_TEAM else L - r.scrimmage_x)
    # copies: the live state moving on changes nothing in the observation
    before = obs.own_position.copy()
    g.fleet.x[:] += 1.0
    g.tagged[:] = True
    assert np.array_equal(obs.own_position, before)
    assert list(obs.own_tagged) == [False, True]  # boats 0, 1 or 2, 3
    with pytest.raises(dataclasses.FrozenInstanceError):
        obs.t = 0.0  # type: ignore[misc]


def test_an_observation_refuses_top_speeds_of_the_wrong_size():
    r = CTFRules(team_size=2)
    g = GameState.start(r, np.random.default_rng(0))
    with pytest.raises(ValueError, match="max_speed must be"):
        observe(g, r, BLUE_TEAM, np.full(3, 2.0))
