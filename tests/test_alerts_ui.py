"""The Alerts panel, its notifications and the Fleet table, on a viser server without a
browser (the browser test is test_browser_alerts.py)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import viser

from console.commands import Hold, SetNOD, Step
from console.server.alerts import AlertBook
from console.server.recording.log import open_log
from console.server.recording.replay import ReplaySource
from console.server.runner import Runner, mcap_recorder_factory
from console.server.ui.alerts_panel import AlertsPanel, LiveFeed, alerts_html, banner_html, feed_of
from console.server.ui.fleet_table import FleetTable, attention, fleet_html, fleet_rows
from tests.conftest import make_action_sim


class Note:
    def __init__(self, title: str, body: str, kw: dict[str, Any]) -> None:
        self.title, self.body, self.kw, self.removed = title, body, kw, False

    def remove(self) -> None:
        self.removed = True


class Client:
    def __init__(self) -> None:
        self.notes: list[Note] = []

    def add_notification(self, title: str, body: str, **kw: Any) -> Note:
        self.notes.append(Note(title, body, kw))
        return self.notes[-1]


def test_every_client_is_notified_once_per_alert_and_a_clear_closes_it(
        server: viser.ViserServer, monkeypatch: pytest.MonkeyPatch) -> None:
    book = AlertBook()
    book.command_refused({"kind": "warp"}, "old", t_sim=0.0, run=0)  # before the UI
    a, b = Client(), Client()
    monkeypatch.setattr(server, "get_clients", lambda: {1: a, 2: b})
    tab = server.gui.add_folder("Alerts")
    panel = AlertsPanel(server, LiveFeed(book), tab)
    panel.update()
    assert a.notes == [] and b.notes == []  # the history is in the panel, not popped up
    rows = [{"name": "abe", "battery": 0.9, "held": True, "link_up": True}]
    book.observe({"t": 1.0, "run": 0, "fleet": rows})
    panel.update()
    panel.update()  # nothing new: nothing sent
    assert [n.body for n in a.notes] == [n.body for n in b.notes] == ["abe: in HOLD (by the "
                                                                      "operator)"]
    assert a.notes[0].kw["color"] == "yellow" and a.notes[0].title == "WARNING · hold"
    assert 'data-kind="hold" data-active="true"' in panel.html.content
    assert "abe: in HOLD" in panel.banner.content
    book.observe({"t": 2.0, "run": 0, "fleet": [{**rows[0], "held": False}]})
    panel.update()
    assert a.notes[0].removed and b.notes[0].removed  # off the screens once cleared
    assert 'data-kind="hold" data-active="false"' in panel.html.content
    assert panel.banner.content == ""


def test_a_burst_of_alerts_is_a_few_notifications_and_a_summary(
        server: viser.ViserServer, monkeypatch: pytest.MonkeyPatch) -> None:
    book = AlertBook()
    a = Client()
    monkeypatch.setattr(server, "get_clients", lambda: {1: a})
    panel = AlertsPanel(server, LiveFeed(book), server.gui.add_folder("Alerts"))
    rows = [{"name": f"b{i}", "battery": 0.9, "held": True} for i in range(100)]
    rows[50].update(link_up=False, last_heard=4.0)
    book.observe({"t": 1.0, "run": 0, "fleet": rows})  # a fleet-wide HOLD, one boat lost
    panel.update()
    assert [n.title for n in a.notes] == ["CRITICAL · link lost", "WARNING · hold",
                                          "WARNING · hold", "WARNING · 97 more alerts"]
    assert a.notes[-1].body == "97 warning: see the Alerts tab"


def test_alert_html_lists_newest_first_and_escapes() -> None:
    alerts = [{"id": 1, "kind": "command_refused", "severity": "warning", "run": 0,
               "t_sim": 1.0, "active": False, "message": "<b>x</b>"},
              {"id": 2, "kind": "link_lost", "severity": "critical", "run": 0, "t_sim": 2.0,
               "active": True, "message": "abe: link lost"}]
    html = alerts_html(alerts)
    assert html.index("abe: link lost") < html.index("&lt;b&gt;x&lt;/b&gt;")
    assert "1 active</b> of 2" in html and "<b>x</b>" not in html
    assert "abe: link lost" in banner_html(alerts) and banner_html(alerts[:1]) == ""
    assert "No alerts" in alerts_html([])


def _fleet(n: int) -> dict[str, Any]:
    rows = [{"name": f"b{i:03d}", "index": i, "battery": 0.9, "link_up": True, "held": False,
             "undecided": False, "option": "patrol", "option_index": 0, "z": [0.4, -0.4],
             "speed": 1.0, "source": "sim"} for i in range(n)]
    marks = {57: {"link_up": False, "source": "mavlink", "last_heard": 12.0},
             3: {"held": True}, 80: {"battery": 0.1}, 9: {"undecided": True}}
    for i, mark in marks.items():
        if i < n:
            rows[i].update(mark)
    return {"fleet": rows, "options": ["patrol", "loiter"],
            "option_colors": ["#1f77b4", "#ff7f0e"]}


def test_the_fleet_is_sorted_by_attention() -> None:
    order = [r["index"] for r in fleet_rows(_fleet(100))]
    assert order[:4] == [57, 80, 3, 9] and len(order) == 100
    assert attention({"name": "x", "override": True})[0] == 1
    html = fleet_html(fleet_rows(_fleet(100))[:10], ["patrol", "loiter"], ["#1f77b4", "#f00"],
                      first=0, total=100, selected=3)
    assert "1–10 of 100, attention first" in html
    assert 'class="cbpa-stale" data-vehicle="b057"' in html and "lost 12 s" in html
    assert 'class="cbpa-selected" data-vehicle="b003"' in html and "sim · HOLD" in html


def test_fleet_table_pages_and_row_buttons_select_and_hold(server: viser.ViserServer) -> None:
    picked: list[tuple[int | None, Any]] = []
    sent: list[Any] = []
    table = FleetTable(server, lambda i, client: picked.append((i, client)),
                       lambda cmd, client: sent.append((cmd, client)))
    table.update(_fleet(100), None)
    assert table.page.visible and table.page.max == 10
    assert table.shown[:4] == [57, 80, 3, 9] and len(table.shown) == 10
    slots = table._slots
    assert slots[0].label == "b057 ⚠" and slots[2].options == ("Select", "Release")

    class Ev:
        client = object()

        def __init__(self, value: str) -> None:
            self.target = type("T", (), {"value": value})()

    slots[0]._impl.update_cb[0](Ev("Select"))
    slots[1]._impl.update_cb[0](Ev("HOLD"))
    slots[2]._impl.update_cb[0](Ev("Release"))
    assert picked == [(57, Ev.client)]  # the clicking browser's selection
    assert [c for c, _ in sent] == [Hold(agent=80, on=True), Hold(agent=3, on=False)]
    table.page.value = 10
    table.update(_fleet(100), None)
    assert len(table.shown) == 10 and all(slot.visible for slot in slots)
    table.update(_fleet(7), None)
    assert not table.page.visible and len(table.shown) == 7
    assert [s.visible for s in slots] == [True] * 7 + [False] * 3


def test_fleet_numbers_are_resent_at_most_every_refresh_but_a_lost_link_at_once(
        server: viser.ViserServer) -> None:
    now = [0.0]
    table = FleetTable(server, lambda i, c: None, lambda c, k: None, refresh_s=2.0,
                       clock=lambda: now[0])
    snap = _fleet(7)
    table.update(snap, None)
    first = table.html.content
    snap["fleet"][5]["speed"] = 1.7
    now[0] = 1.0
    table.update(snap, None)
    assert table.html.content == first  # numbers only: wait for the refresh
    now[0] = 2.5
    table.update(snap, None)
    assert "1.7" in table.html.content
    snap["fleet"][6].update(link_up=False, source="mavlink", last_heard=3.0)
    now[0] = 2.6
    table.update(snap, None)
    assert 'class="cbpa-stale" data-vehicle="b006"' in table.html.content


def test_a_replay_shows_the_alerts_as_they_stood(tmp_path: Path) -> None:
    runner = Runner(make_action_sim(), paused=True,
                    recorder_factory=mcap_recorder_factory(tmp_path))
    try:
        runner.submit(Step(ticks=5)).result(10)
        runner.submit(Hold(agent=0, on=True)).result(10)
        runner.submit(Step(ticks=5)).result(10)
        runner.submit(Hold(agent=0, on=False)).result(10)
        with pytest.raises(Exception, match="d"):
            runner.submit(SetNOD(values={"d": -1.0})).result(10)
        runner.submit(Step(ticks=5)).result(10)
        path = runner.recording
    finally:
        runner.stop()
    assert path is not None
    source = ReplaySource(open_log(path))
    feed = feed_of(source)
    assert feed is not None and not feed.live
    source.seek(0.2)
    assert feed.items() == []
    source.seek(0.7)
    v = feed.version()
    assert [(a["kind"], a["active"]) for a in feed.items()] == [("hold", True)]
    source.seek(1.4)
    assert feed.version() != v
    assert [(a["kind"], a["active"]) for a in feed.items()] == [
        ("hold", False), ("command_refused", False)]


def test_the_alerts_panel_survives_a_reset(server: viser.ViserServer, tmp_path: Path) -> None:
    from console.commands import Reset
    from console.server.ui.console import ConsoleUI

    runner = Runner(make_action_sim(), paused=True,
                    recorder_factory=mcap_recorder_factory(tmp_path))
    ui = ConsoleUI(server, runner)
    try:
        runner.submit(Hold(agent=0, on=True)).result(10)
        ui._render_once()
        assert 'data-kind="hold" data-active="true"' in ui.alerts.html.content
        runner.submit(Reset(seed=4)).result(10)
        ui._render_once()
        html = ui.alerts.html.content
        assert 'data-kind="hold" data-active="false"' in html  # the history goes on
        assert f"run 1 started: demo, seed 4, recording {runner.recording}" in html
    finally:
        ui.bifurcation.stop()
        runner.stop()
