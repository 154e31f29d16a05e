"""Operator alerts (console/server/alerts.py): each kind raised and cleared from synthetic
snapshots, the command path, resets, stream subscribers, and the MCAP round trip."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from console.commands import Hold, Reset, SetNOD, Step
from console.runtime import VehicleLink, fleet_count_of
from console.server.alerts import AlertBook, AlertConfig, link_text, mode_text
from console.server.recording.log import open_log
from console.server.runner import Runner, mcap_recorder_factory
from tests.conftest import make_action_sim


class Clock:
    """A settable wall clock (Unix s)."""

    def __init__(self) -> None:
        self.now = 1_000_000.0

    def __call__(self) -> float:
        return self.now


def row(name: str = "abe", **kw: Any) -> dict[str, Any]:
    base = {"name": name, "battery": 0.9, "link_up": True, "held": False, "undecided": False,
            "option": "patrol", "source": "sim", "autopilot_mode": None, "override": False,
            "last_heard": None, "radio_cut": False}
    return {**base, **kw}


def snap(t: float, fleet: list[dict[str, Any]], *, run: int = 0, objects: Any = (),
         **kw: Any) -> dict[str, Any]:
    return {"t": t, "run": run, "fleet": fleet, "world": {"objects": list(objects)},
            "scenario": "hvu", "seed": 0, "recording": None, "recording_error": None,
            "recording_status": None, **kw}


def kinds(alerts: list[Any]) -> list[tuple[str, bool]]:
    return [(a.kind, a.active) for a in alerts]


@pytest.fixture
def book() -> AlertBook:
    return AlertBook(AlertConfig(battery_low_pct=20, battery_clear_pct=22,
                                 undecided_after_s=30, no_contact_after_s=5), clock=Clock())


def test_link_lost_is_raised_with_its_age_and_cleared_by_a_regained_alert(book: AlertBook) -> None:
    mav = {"source": "mavlink", "autopilot_mode": "GUIDED"}
    assert book.observe(snap(1.0, [row(**mav, last_heard=0.2)])) == []
    lost = book.observe(snap(5.0, [row(**mav, link_up=False, last_heard=3.4)]))
    assert kinds(lost) == [("link_lost", True)]
    assert lost[0].severity == "critical" and "last heard 3.4 s ago" in lost[0].message
    assert lost[0].vehicle == "abe"
    assert book.observe(snap(6.0, [row(**mav, link_up=False, last_heard=4.4)])) == []  # once
    book.clock.now += 12.0  # type: ignore[attr-defined]
    back = book.observe(snap(17.0, [row(**mav, last_heard=0.1)]))
    assert kinds(back) == [("link_lost", False), ("link_regained", False)]
    assert back[0].id == lost[0].id and back[0].cleared_t_sim == 17.0
    assert back[1].severity == "info" and "after 12 s" in back[1].message
    assert book.alerts(active=True) == []


def test_a_boat_never_heard_is_a_warning_only_after_the_grace(book: AlertBook) -> None:
    unheard = row(source="mavlink", link_up=False, last_heard=None)
    assert book.observe(snap(1.0, [unheard])) == []
    late = book.observe(snap(6.0, [unheard]))
    assert kinds(late) == [("link_lost", True)] and late[0].severity == "warning"
    assert "not heard" in late[0].message
    heard = book.observe(snap(7.0, [row(source="mavlink", last_heard=0.1)]))
    assert kinds(heard) == [("link_lost", False), ("link_regained", False)]
    assert heard[1].message == "abe: heard for the first time"


def test_battery_low_with_hysteresis(book: AlertBook) -> None:
    assert kinds(book.observe(snap(1.0, [row(battery=0.19)]))) == [("battery_low", True)]
    assert book.observe(snap(2.0, [row(battery=0.21)])) == []  # within the margin
    assert kinds(book.observe(snap(3.0, [row(battery=0.25)]))) == [("battery_low", False)]


def test_hold_by_operator_or_autopilot_and_failsafe(book: AlertBook) -> None:
    held = book.observe(snap(1.0, [row(held=True)]))
    assert kinds(held) == [("hold", True)] and "operator" in held[0].message
    assert kinds(book.observe(snap(2.0, [row()]))) == [("hold", False)]
    ap = book.observe(snap(3.0, [row(source="mavlink", autopilot_mode="HOLD", last_heard=0.1)]))
    assert kinds(ap) == [("hold", True)] and "autopilot" in ap[0].message
    fs = book.observe(snap(4.0, [row(source="mavlink", autopilot_mode="RTL", override=True,
                                     last_heard=0.1)]))
    assert kinds(fs) == [("hold", False), ("failsafe", True)]
    assert fs[1].severity == "critical" and "RTL" in fs[1].message
    assert kinds(book.observe(snap(5.0, [row(source="mavlink", autopilot_mode="GUIDED",
                                             last_heard=0.1)]))) == [("failsafe", False)]


def test_undecided_only_after_T_seconds(book: AlertBook) -> None:
    assert book.observe(snap(0.0, [row(undecided=True)])) == []
    assert book.observe(snap(29.0, [row(undecided=True)])) == []
    late = book.observe(snap(30.5, [row(undecided=True)]))
    assert kinds(late) == [("undecided", True)] and "30 s" in late[0].message
    assert kinds(book.observe(snap(31.0, [row()]))) == [("undecided", False)]
    assert book.observe(snap(32.0, [row(undecided=True)])) == []  # the timer restarted


def test_a_stale_vehicle_keeps_its_other_alerts_as_they_were(book: AlertBook) -> None:
    mav = {"source": "mavlink", "autopilot_mode": "GUIDED"}
    book.observe(snap(1.0, [row(**mav, battery=0.1, last_heard=0.1)]))
    lost = book.observe(snap(2.0, [row(**mav, battery=0.9, link_up=False, last_heard=3.1)]))
    assert kinds(lost) == [("link_lost", True)]  # battery_low not cleared by stale data
    assert {a.kind for a in book.active_for("abe")} == {"battery_low", "link_lost"}


def test_intrusion_once_per_intruder_cleared_when_gone(book: AlertBook) -> None:
    unknown = {"name": "t1", "kind": "intruder", "x": 10, "y": 20, "known": False}
    assert book.observe(snap(1.0, [row()], objects=[unknown])) == []
    seen = book.observe(snap(2.0, [row()], objects=[{**unknown, "known": True}]))
    assert kinds(seen) == [("intrusion", True)] and "(10, 20) m" in seen[0].message
    assert book.observe(snap(3.0, [row()], objects=[{**unknown, "known": True}])) == []
    assert kinds(book.observe(snap(4.0, [row()]))) == [("intrusion", False)]


def test_recording_error_raised_once_and_cleared_when_a_run_records_again(book: AlertBook
                                                                          ) -> None:
    bad = {"recording_error": "run 0 (a.mcap): disk full",
           "recording_status": {"recording": False, "error": "disk full"}}
    err = book.observe(snap(1.0, [row()], **bad))
    assert kinds(err) == [("recording_error", True)] and "disk full" in err[0].message
    assert book.observe(snap(2.0, [row()], **bad)) == []
    good = {"recording_error": bad["recording_error"], "recording": "b.mcap",
            "recording_status": {"recording": True, "error": None}}
    out = book.observe(snap(0.0, [row()], run=1, **good))
    assert kinds(out) == [("run_reset", False), ("recording_error", False)]
    assert "b.mcap" in out[0].message


def test_a_reset_clears_the_runs_alerts_and_the_history_goes_on(book: AlertBook) -> None:
    book.observe(snap(1.0, [row(held=True)]))
    out = book.observe(snap(0.0, [row()], run=1, recording="runs/hvu-seed3.mcap"))
    assert kinds(out) == [("hold", False), ("run_reset", False)]
    assert "run 1 started" in out[1].message and "runs/hvu-seed3.mcap" in out[1].message
    assert [a.id for a in book.newest_first()] == [2, 1]


def test_a_slow_subscriber_is_dropped_never_waited_for() -> None:
    book = AlertBook(AlertConfig(subscriber_queue=2), clock=Clock())
    slow, fast = book.subscribe(), book.subscribe()
    for k in range(3):
        book.command_refused({"kind": "warp"}, f"no {k}", t_sim=0.0, run=0)
        assert len(fast.drain()) == 1
    assert slow.dropped and slow.drain() == []
    book.command_refused({"kind": "warp"}, "again", t_sim=0.0, run=0)
    assert [a.message for a in fast.drain()] == ["warp refused: again"]


def test_config_is_checked() -> None:
    with pytest.raises(ValueError, match="battery_low_pct"):
        AlertConfig(battery_low_pct=150)
    with pytest.raises(ValueError, match="battery_clear_pct"):
        AlertConfig(battery_low_pct=30, battery_clear_pct=20)
    with pytest.raises(ValueError, match="undecided_after_s"):
        AlertConfig(undecided_after_s=float("nan"))


def test_link_and_mode_texts() -> None:
    assert link_text(row()) == "up"
    assert link_text(row(link_up=False, last_heard=12.3)) == "lost 12 s"
    assert link_text(row(link_up=False)) == "never heard"
    assert mode_text(row()) == "sim" and mode_text(row(held=True)) == "sim · HOLD"
    assert mode_text(row(source="mavlink", autopilot_mode="RTL", override=True)) == (
        "mavlink · RTL · override")


def test_census_leaves_stale_vehicles_out() -> None:
    option = np.array([0, 1, 1, 0])
    undecided = np.array([False, False, True, False])
    up = np.array([True, False, True, True])
    assert fleet_count_of(option, undecided, ["a", "b"]) == {"a": 2, "b": 1, "undecided": 1}
    assert fleet_count_of(option, undecided, ["a", "b"], counted=up) == {
        "a": 2, "b": 0, "undecided": 1, "stale": 1}


def test_a_link_reaches_the_snapshot_row() -> None:
    sim = make_action_sim()
    sim.link_up[1] = False
    sim.links[1] = VehicleLink(source="mavlink", mode="HOLD", override=False, last_heard=7.5)
    s = sim.snapshot(metrics=False)
    assert s["fleet"][0]["source"] == "sim" and s["fleet"][0]["last_heard"] is None
    assert {k: s["fleet"][1][k] for k in ("source", "autopilot_mode", "last_heard")} == {
        "source": "mavlink", "autopilot_mode": "HOLD", "last_heard": 7.5}
    assert s["census"]["stale"] == 1 and sum(s["census"].values()) == sim.n_agents


def test_the_runner_alerts_on_refusals_and_resets_and_records_them(tmp_path: Path) -> None:
    runner = Runner(make_action_sim(), paused=True,
                    recorder_factory=mcap_recorder_factory(tmp_path))
    try:
        runner.submit(Step(ticks=2)).result(10)
        with pytest.raises(Exception, match="d"):
            runner.submit(SetNOD(values={"d": -1.0})).result(10)
        runner.submit(Hold(agent=0, on=True)).result(10)
        first = runner.recording
        runner.submit(Reset(seed=1)).result(10)
        alerts = runner.alerts.alerts()
        assert [(a.kind, a.run) for a in alerts] == [
            ("command_refused", 0), ("hold", 0), ("run_reset", 1)]
        assert not alerts[1].active  # cleared by the reset
        assert str(runner.recording) in alerts[2].message
        second = runner.recording
    finally:
        runner.stop()
    assert first is not None and second is not None
    log = open_log(first)
    recorded = [(a["kind"], a["active"]) for a in log.alerts]
    assert recorded == [("command_refused", False), ("hold", True)]  # as the run ended
    # the reset's clear and the reset itself open the next run's file
    assert [(a["kind"], a["active"]) for a in open_log(second).alerts] == [
        ("hold", False), ("run_reset", False)]
    t_hold = log.alerts[1]["t_sim"]
    assert [a["active"] for a in log.alerts_until(t_hold)] == [False, True]
    assert log.alerts_until(-1.0) == []


def test_a_recording_that_fails_mid_run_is_a_critical_alert(tmp_path: Path) -> None:
    runner = Runner(make_action_sim(), paused=True,
                    recorder_factory=mcap_recorder_factory(tmp_path))
    try:
        runner.submit(Step(ticks=1)).result(10)
        assert runner.alerts.alerts() == []
        recorder = runner.recorder
        assert recorder is not None
        recorder._fail(OSError(28, "No space left on device"), runner.sim)  # type: ignore[attr-defined]
        runner.submit(Step(ticks=1)).result(10)
        [alert] = runner.alerts.alerts(active=True)
        assert alert.kind == "recording_error" and alert.severity == "critical"
        assert "No space left on device" in alert.message
        runner.submit(Reset(seed=2)).result(10)  # the next run records again
        assert runner.alerts.alerts(active=True) == []
        assert [a.kind for a in runner.alerts.alerts()] == ["recording_error", "run_reset"]
    finally:
        runner.stop()
