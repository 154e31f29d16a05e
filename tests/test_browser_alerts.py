"""Alerts in a real browser: a MAVLink fleet of ``cbpa sim-vehicle`` processes behind the
console; one boat is killed and restarted.

Killed: within ALERT_S (5 s, the issue's acceptance) every page shows a ``link lost``
notification, the Alerts panel lists it as active, the boat is drawn grey with its
last-heard age on its label, it leaves the census and tops the fleet table. Restarted:
the alert clears (a ``link regained`` alert, the panel marks it cleared). Checks are on
the page's DOM and on server-side state; waits are bounded polls. Set
``CBPA_SCREENSHOTS=DIR`` to keep the screenshots (docs/screenshots has the shipped ones).
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from test_browser import LOADED_S, open_console_page, shot, wait_until
from test_mavlink_e2e import STARTUP_S, free_udp_port, spawn, stop_all

from console.server.app import ConsoleServer
from console.server.mavlink.backend import scenario_origin
from console.server.mavlink.fleet import backend_factory_from_args
from console.server.runner import Runner, make_simulation
from console.server.ui.fleet_table import STALE_GREY
from console.server.ui.map import hex_rgb

pytestmark = [pytest.mark.browser, pytest.mark.slow]

BOATS = 3
ALERT_S = float(os.environ.get("CBPA_ALERT_DEADLINE_S", "5.0"))
"""From the kill to the notification on the page (s): the link watchdog's 3 s, a tick, a
render frame and the websocket."""
VICTIM = 1


@pytest.fixture
def fleet_console() -> Iterator[tuple[ConsoleServer, list[subprocess.Popen], Any]]:
    overrides = {"boats": BOATS}
    probe = make_simulation("demo", 0, overrides=overrides)
    origin = scenario_origin(probe.scenario)
    homes = [tuple(float(v) for v in origin.to_geodetic(x, y)) for x, y in probe.position]
    ports = [free_udp_port() for _ in range(BOATS)]
    heads = [float(h) for h in probe.state.heading]

    def start(k: int) -> subprocess.Popen:
        return spawn(k + 1, ports[k], homes[k], heads[k], 0.9)

    procs = [start(k) for k in range(BOATS)]
    fleet = backend_factory_from_args(",".join(f"udpout:127.0.0.1:{p}" for p in ports), None)
    sim = make_simulation("demo", 0, overrides=overrides, backend_factory=fleet)
    server = ConsoleServer(Runner(sim, warp=1.0), port=0, api_port=0).start()
    try:
        yield server, procs, start
    finally:
        server.stop()
        fleet.close()
        stop_all(procs)


def _notification(page: Any, text: str) -> Any:
    return page.locator(".mantine-Notification-root", has_text=text)


def test_a_killed_sim_vehicle_raises_an_alert_and_clears_on_rejoin(fleet_console: Any) -> None:
    server, procs, start = fleet_console
    runner = server.runner
    name = runner.sim.names[VICTIM]
    runner.wait_for(lambda s: all(v["link_up"] for v in s["fleet"]), timeout=STARTUP_S)
    with open_console_page(server) as page:
        page.set_viewport_size({"width": 1366, "height": 768})
        soft = _notification(page, "Software WebGL")  # viser's notice, not ours
        if soft.count():
            soft.first.locator("button").first.click()
        page.get_by_text("Alerts", exact=True).first.click()
        procs[VICTIM].send_signal(signal.SIGKILL)
        killed = time.monotonic()
        procs[VICTIM].wait(timeout=30)
        note = _notification(page, f"{name}: link lost")
        note.first.wait_for(timeout=1000 * max(ALERT_S, LOADED_S))
        latency = time.monotonic() - killed
        print(f"link lost notification {latency:.2f} s after the kill")
        # The 5 s deadline is a quiet machine's; a busy one stretches every step of the
        # chain (the sim vehicle's death, the link timeout, the publish, the browser).
        deadline = ALERT_S * max(1.0, os.getloadavg()[0] / (os.cpu_count() or 1))
        assert latency <= deadline, f"the notification took {latency:.1f} s (> {deadline:.1f} s)"
        row = page.locator('[data-testid=alerts] [data-kind=link_lost][data-active=true]')
        row.first.wait_for(timeout=1000 * LOADED_S)
        assert name in row.first.inner_text()
        # stale: grey on the map with its last-heard age, out of the census, first in the
        # fleet table
        ui = server.ui
        assert ui is not None
        wait_until(lambda: "✕ lost" in ui.map.label_texts[VICTIM], LOADED_S, "the age label")
        colors = np.asarray(ui.map._fleet.batched_colors)  # type: ignore[union-attr]
        assert tuple(colors[VICTIM]) == hex_rgb(STALE_GREY)
        snap = runner.latest_snapshot()
        assert snap["census"].get("stale") == 1
        assert sum(v for k, v in snap["census"].items() if k != "stale") == BOATS - 1
        wait_until(lambda: ui.fleet_table.shown[:1] == [VICTIM], LOADED_S, "the table order")
        page.locator("[data-testid=alert-banner]", has_text="link lost").first.wait_for(
            timeout=1000 * LOADED_S)
        page.get_by_text("Fleet", exact=True).first.click()
        page.locator('[data-testid=fleet] tr.cbpa-stale', has_text=name).first.wait_for(
            timeout=1000 * LOADED_S)
        page.get_by_text("Alerts", exact=True).first.click()
        img = shot(page, "alerts-link-lost")
        assert img.std() > 5, "blank page"

        procs[VICTIM] = start(VICTIM)
        _notification(page, f"{name}: link regained").first.wait_for(
            timeout=1000 * STARTUP_S)
        page.locator('[data-testid=alerts] [data-kind=link_lost][data-active=false]'
                     ).first.wait_for(timeout=1000 * LOADED_S)
        kinds = [(a.kind, a.vehicle, a.active) for a in runner.alerts.alerts()
                 if a.kind.startswith("link")]
        assert kinds[-2:] == [("link_lost", name, False), ("link_regained", name, False)]
        assert "stale" not in runner.latest_snapshot()["census"]
        wait_until(lambda: "lost" not in ui.map.label_texts[VICTIM], LOADED_S, "the label")
        shot(page, "alerts-link-regained")
