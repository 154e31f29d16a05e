"""The replay viewer: the live console's panels over a :class:`ReplaySource`, plus a timeline.

:class:`ReplayConsole` puts the same :class:`~console.server.ui.ConsoleUI` (map, census,
opinion plots, bifurcation, inspector, metrics, events) on a recorded run and adds a
*Timeline* folder: play / pause / back to start, one tick back or forward, a speed choice
(0.25× to 20×) and a scrub slider over the whole log. It replaces the console's Clock
folder (one set of controls for one job); the keyboard's space and +/− drive the
timeline too. The source refuses every model command (a replay is read-only). After a
scrub, the console rebuilds its plots and trails from the log at the new position
(:meth:`ReplaySource.window`).
"""

from __future__ import annotations

import logging
import time
from typing import Any

import viser

from console.server.background import BackgroundLoop
from console.server.recording.replay import ReplaySource
from console.server.ui.console import ConsoleUI

log = logging.getLogger(__name__)

SPEEDS = ("0.25", "0.5", "1", "2", "5", "10", "20")


class ReplayConsole:
    """The console UI plus timeline controls, on one viser server.

    Args:
        server: the viser server.
        source: the replay to show.
        timeline_hz: how often the scrub slider follows the playing position (Hz).
    """

    def __init__(self, server: viser.ViserServer, source: ReplaySource, *,
                 timeline_hz: float = 4.0) -> None:
        self.server = server
        self.source = source
        self.timeline_hz = float(timeline_hz)
        self.ui = ConsoleUI(server, source)
        self.ui.clock_folder.visible = False  # the Timeline below is the replay's clock
        self.ui.speed_step = self.step_speed
        self._timeline_loop = BackgroundLoop("cbpa-replay-timeline", 1.0 / self.timeline_hz,
                                             self.sync, what="timeline update")
        self._build()

    def _build(self) -> None:
        gui, src = self.server.gui, self.source
        dt = float(src.log.meta.get("dt", 0.1))
        with gui.add_folder("Timeline", order=1.5):
            self.position_html = gui.add_html(self._position_text())
            self.transport = gui.add_button_group("Transport", ("Play", "Pause", "Start"))
            self.transport.on_click(lambda ev: self.on_transport(ev.target.value))
            self.stepper = gui.add_button_group("Tick", ("◀ 1 tick", "1 tick ▶"))
            self.stepper.on_click(lambda ev: self.on_step(ev.target.value))
            label = _speed_label(src.speed)
            options = SPEEDS if label in SPEEDS else tuple(
                sorted({*SPEEDS, label}, key=float))
            self.speed = gui.add_dropdown("Speed ×", options, initial_value=label)
            self.speed.on_update(self._from_client(lambda h: self.on_speed(h.value)))
            self.scrub = gui.add_slider("Time (s)", min=src.start, max=max(src.end,
                                        src.start + dt), step=dt, initial_value=src.start)
            self.scrub.on_update(self._from_client(lambda h: self.on_scrub(h.value)))

    @staticmethod
    def _from_client(fn: Any) -> Any:
        """Run ``fn`` only for a browser's change: our own slider moves also fire events."""
        def cb(event: Any) -> None:
            if event.client is None:
                return
            try:
                fn(event.target)
            except ValueError as exc:
                log.warning("timeline: %s", exc)
        return cb

    # -- actions (also called directly by tests) ------------------------------------------

    def on_transport(self, label: str) -> None:
        """Play, Pause or Start (back to the beginning, paused)."""
        if label == "Play":
            self.source.play()
        elif label == "Pause":
            self.source.pause()
        elif label == "Start":
            self.source.pause()
            self.source.seek(self.source.start)
        self.sync()

    def on_step(self, label: str) -> None:
        """One recorded tick back or forward (pauses)."""
        self.source.step(-1 if label.startswith("◀") else 1)
        self.sync()

    def on_speed(self, label: str) -> None:
        """Playback speed from the dropdown's label."""
        self.source.set_speed(float(label))
        self.sync()

    def step_speed(self, direction: int) -> None:
        """The next speed of :data:`SPEEDS` up (+1) or down (−1) (the + and − keys)."""
        speeds = [float(v) for v in SPEEDS]
        now = self.source.speed
        up = [v for v in speeds if v > now + 1e-9]
        down = [v for v in speeds if v < now - 1e-9]
        nxt = (up[0] if up else speeds[-1]) if direction > 0 else (down[-1] if down
                                                                  else speeds[0])
        self.source.set_speed(nxt)
        self.sync()

    def on_scrub(self, t: float) -> None:
        """Jump to sim time t (s)."""
        self.source.seek(float(t))
        self.sync()

    def sync(self) -> None:
        """Move the slider and the position text to the source's position."""
        pos = self.source.position()
        self.scrub.value = round(pos, 6)  # type: ignore[misc]  # viser: setter apart from getter
        self.position_html.content = self._position_text(pos)
        label = _speed_label(self.source.speed)
        if self.speed.value != label and label in self.speed.options:
            self.speed.value = label  # type: ignore[misc]  # viser: setter apart from getter

    def _position_text(self, pos: float | None = None) -> str:
        src = self.source
        pos = src.position() if pos is None else pos
        state = "playing" if src.playing else "paused"
        note = _log_note(src.log)
        return (f'<div class="cbpa-timeline" '
                f'data-testid="timeline">replay <b>{_clock(pos)}</b> / {_clock(src.end)} · '
                f"{state} {src.speed:g}×{note}</div>")

    # -- life cycle ---------------------------------------------------------------------

    def start(self) -> ReplayConsole:
        """Start the console's render thread and the timeline follower."""
        self.ui.start()
        self._timeline_loop.start()
        return self

    def stop(self) -> None:
        """Stop both threads."""
        self._timeline_loop.stop()
        self.ui.stop()


def _speed_label(speed: float) -> str:
    return f"{speed:g}"


def _log_note(log: Any) -> str:
    """The timeline's remark on a log that did not read back whole ("" if it did)."""
    if log.damaged:
        r = log.report
        of = f" of {r.messages_expected:,}" if r.messages_expected is not None else ""
        return f" · log damaged: recovered {r.messages:,}{of} messages"
    return "" if log.complete else " · log cut short"


def _clock(t: float) -> str:
    m, s = divmod(max(t, 0.0), 60.0)
    return f"{int(m):d}:{s:04.1f}"


def start_replay_viewer(source: ReplaySource, *, host: str = "127.0.0.1", port: int = 8080
                        ) -> tuple[viser.ViserServer, ReplayConsole]:
    """The replay viewer's viser server and console, started, with the console's guards:
    Host and Origin checked on the page and the websocket, no public share tunnel.

    Raises:
        PortInUseError: ``port`` is taken (nothing is left running).
    """
    from console.server import viser_events
    from console.server.app import (
        PortInUseError,
        _no_share_url,
        check_port_free,
        guard_viser_port,
        viser_guard,
    )
    from console.server.security import OriginPolicy

    check_port_free(host, port, "--port (replay viewer)")
    # The guard is in place before viser binds.
    guard_viser_port(port, viser_guard(OriginPolicy.for_server(host, (port,)), None))
    viser_events.install()  # before viser makes its message buffers
    server = viser.ViserServer(host=host, port=port, verbose=False)
    actual = server.get_port()
    if port and actual != port:  # viser moves on silently when the port is taken
        server.stop()
        guard_viser_port(port, None)
        raise PortInUseError(f"--port (replay viewer) port {port} on {host} is taken "
                             f"(viser moved to {actual}); stop what uses it or choose "
                             "another port")
    server.request_share_url = _no_share_url  # type: ignore[method-assign]
    return server, ReplayConsole(server, source).start()


def serve_replay(source: ReplaySource, *, host: str = "127.0.0.1", port: int = 8080) -> int:
    """Serve the replay viewer until interrupted (Ctrl-C); returns the exit status."""
    server, console = start_replay_viewer(source, host=host, port=port)
    print(f"replaying {source.log.path} at http://{host}:{server.get_port()} "
          f"({source.start:.1f}–{source.end:.1f} s); Ctrl-C to stop", flush=True)
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        console.stop()
        server.stop()
    return 0


__all__ = ["SPEEDS", "ReplayConsole", "serve_replay", "start_replay_viewer"]
