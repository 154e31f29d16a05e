"""Shared fixtures for the server tests: a demo fleet that also accepts operator actions."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
import viser

from console.commands import AddIntruder, Command, CommandError, Signal
from console.runtime import Simulation
from console.scenarios.demo import DemoScenario
from console.server.runner import Runner


def poll_until(pred: Callable[[], Any], what: str, timeout: float = 30.0,
               poll: float = 0.02) -> None:
    """Wait until ``pred()`` is true, polling every ``poll`` s; fail naming ``what`` after
    ``timeout`` s (tests wait on conditions, never a fixed sleep)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(poll)
    raise AssertionError(f"not {what} within {timeout} s")


def pytest_sessionstart(session: pytest.Session) -> None:
    """Build the compiled kernels before any test, so that no test (nor a process it
    spawns) compiles them while timing something (a few seconds once cached)."""
    from console.runtime import warm_up

    warm_up()


class ActionDemo(DemoScenario):
    """The demo scenario plus the two operator actions the console offers.

    Intruders only sit where they were dropped and a ``migrate`` signal is only
    remembered: enough to check that UI and API commands reach the model.
    """

    actions = ("add_intruder", "signal")
    signals = ("migrate",)
    # Colours no region uses, so a test can find the boats' pixels on the map.
    option_colors = ("#1b9e77", "#7b3294")

    TARGET = (0.0, 100.0)
    """Centre (m) of a magenta square drawn on the map, where the browser test clicks."""

    def reset(self, sim: Simulation, rng: Any) -> None:
        super().reset(sim, rng)
        self.intruders: list[dict[str, Any]] = []
        self.signals_received: list[tuple[str, int | None]] = []

    def handle(self, sim: Simulation, command: Command) -> None:
        if isinstance(command, AddIntruder):
            name = command.name or f"intruder{len(self.intruders) + 1}"
            self.intruders.append({"name": name, "kind": "intruder", "x": command.x,
                                   "y": command.y, "heading": command.heading,
                                   "color": "#d62728"})
        elif isinstance(command, Signal) and command.name in self.signals:
            self.signals_received.append((command.name, command.agent))
        else:
            raise CommandError(f"scenario {self.name} does not accept {command.kind}")

    def render(self, sim: Simulation) -> dict[str, Any]:
        out = super().render(sim)
        out["objects"] = list(self.intruders)
        x, y = self.TARGET
        r = 12.0
        out["regions"] = [*out["regions"], {
            "name": "", "color": "#ff00ff", "fill": False,
            "points": [[x - r, y - r], [x + r, y - r], [x + r, y + r], [x - r, y + r]]}]
        return out

    def metrics(self, sim: Simulation) -> dict[str, Any]:
        out = super().metrics(sim)
        out["signals"] = len(self.signals_received)
        return out


def make_action_sim(seed: int = 0, **config: Any) -> Simulation:
    """A seeded ActionDemo simulation."""
    cfg = DemoScenario.Config(**config) if config else None
    return Simulation(ActionDemo(cfg), seed)


@pytest.fixture
def runner() -> Iterator[Runner]:
    """A started, paused runner on the action demo (commands still apply)."""
    r = Runner(make_action_sim(), paused=True).start()
    try:
        yield r
    finally:
        r.stop()


@pytest.fixture
def server() -> Iterator[viser.ViserServer]:
    """A bare viser server (no console) on a free loopback port, stopped after the test."""
    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        yield s
    finally:
        s.stop()
