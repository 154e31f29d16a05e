"""The operator console in the browser (viser): map, actions, tuning, opinions, inspector.

:class:`ConsoleUI` renders only from snapshot dicts and sends only commands, through a
:class:`SnapshotSource` (the live :class:`~console.server.runner.Runner`, or later a
replay). No model logic lives in a callback: each one builds a command from
:mod:`console.commands` and submits it; what the operator sees comes back through the
next snapshot. The controls that command the shared run live on the server (every
browser sees and drives them); what each operator looks at — the selected vehicle and
its inspector, the plots, the map toggles, camera follow — is that browser's own
:class:`~console.server.ui.view.ClientView`, created on connect and dropped on
disconnect.

Threads: viser runs callbacks in its thread pool; :class:`ConsoleUI` runs one render
thread (map at ``map_hz``, panels at ``panel_hz``), which also makes every per-browser
GUI element and scene node; the bifurcation analysis runs in its own worker
(:mod:`console.server.ui.analysis`).
"""

from __future__ import annotations

import concurrent.futures
import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np
import viser

from console.agents.geodesy import DEFAULT_ORIGIN, GeoOrigin
from console.commands import (
    INTRUDER_HEADING_DEG,
    SEED_MAX,
    SPEED_MAX_MPS,
    WARP_MAX,
    WARP_MIN,
    AddIntruder,
    Command,
    CommandError,
    CutComms,
    Hold,
    Pause,
    Reset,
    ResetDefaults,
    RestoreComms,
    Resume,
    SetComms,
    SetNOD,
    SetScenario,
    ShowLayer,
    Signal,
    Step,
    Warp,
)
from console.messages import ScenarioInfo
from console.runtime import HOMOGENEOUS_COUPLINGS
from console.scenarios.config import FieldInfo
from console.server.background import BackgroundLoop
from console.server.static import stylesheet_html
from console.server.ui import axes, controls, panels
from console.server.ui.alerts_panel import AlertsPanel, feed_of
from console.server.ui.analysis import BifurcationWorker, operating_point
from console.server.ui.fleet_table import FleetTable
from console.server.ui.keys import KeyBindings
from console.server.ui.map import (
    TRAIL_PERIOD_S,
    TRAIL_POINTS,
    MapLayer,
    fleet_rgb,
    frame_camera,
    ray_to_ground,
)
from console.server.ui.measure import MapReadouts
from console.server.ui.view import ClientView

log = logging.getLogger(__name__)


@runtime_checkable
class SnapshotSource(Protocol):
    """What the console needs from whatever runs (or replays) the fleet.

    Optional extras, used when present: ``parameters() -> dict`` (live tunables, as
    :meth:`Runner.parameters`) and ``call(fn) -> Future`` (run ``fn(sim)`` between ticks,
    for the helm inspection).
    """

    def latest_snapshot(self) -> dict[str, Any]:
        """The latest state (a :meth:`Simulation.snapshot` dict plus clock fields)."""
        ...

    def submit(self, command: Command) -> concurrent.futures.Future:
        """Queue an operator command; the future holds the result or the refusal."""
        ...

    def scenario_info(self) -> ScenarioInfo:
        """Options, colours, actions, signals, vehicles and Config fields."""
        ...


TABLES_INTERVAL_S = 2.0
"""Least wall time (s) between two refreshes of the Metrics and Events tables."""
BIFURCATION_INTERVAL_S = 2.0
"""Least wall time (s) between two redraws of the bifurcation diagram."""
WARP_STEPS = (1.0, 2.0, 5.0, 10.0, 20.0, 50.0)
"""Time warps the + and − keys step through (× real time)."""


class ConsoleUI:
    """The viser console over a snapshot source.

    Args:
        server: a viser server (its scene and GUI are shared by every client).
        source: the live runner or a replay.
        map_hz: map redraws per second.
        panel_hz: status, census, metrics, events and inspector updates per second (the
            plots go out only when a history sample is due: :mod:`~console.server.ui.view`).
    """

    def __init__(self, server: viser.ViserServer, source: SnapshotSource, *,
                 map_hz: float = 10.0, panel_hz: float = 2.0) -> None:
        self.server = server
        self.source = source
        self.map_hz = float(map_hz)
        self.panel_hz = float(panel_hz)
        self.map = MapLayer(server)
        self.readouts = MapReadouts(server)  # each browser's scale bar, click, measure
        self.history = panels.History()
        self.bifurcation = BifurcationWorker()
        self.views: dict[int, ClientView] = {}
        """Each connected browser's view, by viser client id."""
        self._arrivals: list[viser.ClientHandle] = []  # connected, view not built yet
        self._views_lock = threading.Lock()
        self._belief_on = False
        self.speed_step: Callable[[int], None] = self._warp_step
        """What the + and − keys do (one step faster / slower); a replay sets its own."""
        self._last_t = -math.inf
        self._seeks: int | None = -1  # the source's jump count (a replay's scrubs)
        self._info: ScenarioInfo | None = None
        self._last_edit = -math.inf  # wall time (monotonic s) of this console's last edit
        self._caller = threading.local()
        """``.client``: the browser whose callback this thread is running."""
        self._run_key: Any = None
        self._render_loop = BackgroundLoop("cbpa-ui", 1.0 / self.map_hz, self._render_once,
                                           what="console render")
        self._last_panels = -math.inf
        self._last_tables = -math.inf
        self._last_bif = -math.inf
        self._bif_version = -1
        self._bif_drawn: np.ndarray | None = None
        self._params_version = -1
        self._html_cache: dict[str, str] = {}
        self._scenario_controls: list[Any] = []
        self._scenario_keys: dict[str, Any] = {}
        self._nod_sliders: dict[str, Any] = {}
        self._comms_sliders: dict[str, Any] = {}
        self._model_controls: list[Any] = []  # Run/Vehicle tab model commands (hidden in a replay)
        self.read_only = bool(getattr(source, "read_only", False))  # a replay
        self._frames = 0
        self._build_layout()
        if self.read_only:
            for h in self._model_controls:
                h.visible = False
        self.keys = KeyBindings(self)
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)
        server.scene.on_click()(self._on_map_click)

    # -- life cycle ---------------------------------------------------------------------

    def start(self) -> ConsoleUI:
        """Start the render thread and the analysis worker."""
        self.bifurcation.start()
        self._render_once()
        self._render_loop.start()
        return self

    def stop(self) -> None:
        """Stop the render thread and the analysis worker."""
        self._render_loop.stop()
        self.bifurcation.stop()

    @property
    def frames(self) -> int:
        """Map frames drawn so far."""
        return self._frames

    # -- layout -------------------------------------------------------------------------

    def _build_layout(self) -> None:
        gui = self.server.gui
        gui.configure_theme(control_width="large", show_logo=False, show_share_button=False,
                            brand_color=(31, 95, 168))
        gui.main_panel.dock_left()
        gui.main_panel.set_width(370)
        # the console's stylesheet (static/console.css): its panels carry its classes
        gui.add_html(stylesheet_html(), order=-1)
        self.status = gui.add_html(panels.status_html({}), order=0)
        self.hud = gui.add_html("", order=0.5)
        self.legend = gui.add_html("", order=1)
        tabs = gui.add_tab_group(order=2)
        self.tab_run = tabs.add_tab("Run", viser.Icon.PLAYER_PLAY)
        self.tab_tune = tabs.add_tab("Tune", viser.Icon.ADJUSTMENTS)
        self.tab_vehicle = tabs.add_tab("Vehicle", viser.Icon.SPEEDBOAT)
        with self.tab_run:
            self._build_run_tab()
        with self.tab_tune:
            self._build_tune_tab()
        with self.tab_vehicle:
            self._build_vehicle_tab()

        self.side = gui.add_panel()
        self.tab_opinions = self.side.add_tab("Opinions", viser.Icon.CHART_LINE)
        self.tab_bif = self.side.add_tab("Bifurcation", viser.Icon.CHART_DOTS)
        self.tab_inspect = self.side.add_tab("Inspector", viser.Icon.ZOOM_IN)
        self.tab_metrics = self.side.add_tab("Metrics", viser.Icon.TABLE)
        self.tab_events = self.side.add_tab("Events", viser.Icon.LIST)
        self.tab_help = self.side.add_tab("Help", viser.Icon.KEYBOARD)
        with self.tab_opinions:
            self.fleet_count = gui.add_html("", order=0)
        with self.tab_bif:
            self.bif_image = gui.add_image(np.full((220, 360, 3), 250, np.uint8),
                                           label="equilibria z vs attention u",
                                           format="png", order=0)
            self.bif_text = gui.add_html("", order=1)
        with self.tab_metrics:
            self.metrics = gui.add_html("", order=0)
        with self.tab_events:
            self.events = gui.add_html("", order=0)
        self.alerts = AlertsPanel(self.server, feed_of(self.source),
                                  self.side.add_tab("Alerts", viser.Icon.ALERT_TRIANGLE))
        with self.side.add_tab("Fleet", viser.Icon.LIST_DETAILS):
            self.fleet_table = FleetTable(self.server, self._select_for, self._submit)
        # One column at the left for both panels: the map gets the rest of the window,
        # full height (at 1366 px wide ~1000 px of map, where two side columns left 588).
        self.side.dock_below(gui.main_panel)

    def _build_run_tab(self) -> None:
        gui = self.server.gui
        self.clock_folder = gui.add_folder("Clock", order=0)
        with self.clock_folder:
            clock = gui.add_button_group("Clock", ("Pause", "Resume", "Step"))
            clock.on_click(self._on_clock)
            self.warp = gui.add_slider("Time warp ×", WARP_MIN, WARP_MAX, 1.0, 1.0)
            self.warp.on_update(self._guarded(lambda h: self._submit(Warp(factor=h.value))))
            self.seed = gui.add_number("Seed", 0, min=0, max=SEED_MAX, step=1,
                                       hint="an integer, 0 to 2^63 − 1")
            self.scenario_dd = gui.add_dropdown("Scenario", ("…",))
            self._model_controls += [self.seed, self.scenario_dd]
            reset = gui.add_button("Reset run", icon=viser.Icon.REFRESH)
            reset.on_click(self._on_reset)
        self.actions_folder = gui.add_folder("Operator actions", order=1)
        with self.actions_folder:
            self.drop_mode = gui.add_checkbox("Click map drops an intruder", True)
            self.intr_heading = gui.add_slider("Intruder heading (°)", 0, 359, 1,
                                              INTRUDER_HEADING_DEG)
            self.intr_speed = gui.add_slider("Intruder speed (m/s)", 0.0, SPEED_MAX_MPS, 0.1,
                                            1.0)
        self.signals_folder = gui.add_folder("Signals", order=2)
        # its toggles are each browser's own (ClientView)
        self.map_folder = gui.add_folder("Map", order=3)

    def _build_tune_tab(self) -> None:
        gui = self.server.gui
        self.target = gui.add_dropdown("Apply to", (controls.FLEET,), order=0)
        self.target.on_update(lambda _: self._sync_controls(force=True))
        read_only = self.read_only
        shown = read_only and self._parameters() is not None
        if read_only:
            text = ("A replay is read-only: these are the values in force at the timeline "
                    "position (the recorded run's, with its tuning commands applied)."
                    if shown else "A replay is read-only, and this run's parameters cannot "
                    "be rebuilt here.")
            gui.add_html('<div class="cbpa-banner" data-testid="read-only">'
                         f"{text} The tuning commands are in the Events tab.</div>", order=0.5)
        nod_folder = gui.add_folder("Opinion dynamics (NOD)", order=1)
        with nod_folder:
            self.dynamic = gui.add_checkbox("Dynamic attention", False)
            self.dynamic.on_update(self._guarded(
                lambda h: self._submit(SetNOD(values={"dynamic_attention": h.value},
                                              agents=self._agents()))))
            for key, label, lo, hi, step in controls.NOD_CONTROLS:
                s = gui.add_slider(label, lo, hi, step, lo)
                s.on_update(self._guarded(self._nod_setter(key)))
                self._nod_sliders[key] = s
            # shown instead of α…δ when the scenario integrates option-pair matrices
            self.pair_note = gui.add_html("")
            self.pair_note.visible = False
        self.scenario_folder = gui.add_folder("Scenario inputs", order=2)
        comms_folder = gui.add_folder("Comms", order=3)
        with comms_folder:
            for key, label, lo, hi, step in controls.COMMS_CONTROLS:
                s = gui.add_slider(label, lo, hi, step, lo)
                s.on_update(self._guarded(self._comms_setter(key)))
                self._comms_sliders[key] = s
        defaults = gui.add_button("Reset to defaults", icon=viser.Icon.RESTORE, order=4)
        defaults.on_click(self._guarded(lambda _: self._submit(ResetDefaults())))
        if read_only:
            defaults.visible = False
            self.scenario_folder.visible = False  # a replay lists no scenario fields
            if shown:  # the values at the timeline position, greyed out
                for h in (self.dynamic, *self._nod_sliders.values(),
                          *self._comms_sliders.values()):
                    h.disabled = True
            else:
                for h in (self.target, nod_folder, comms_folder):
                    h.visible = False

    def _build_vehicle_tab(self) -> None:
        gui = self.server.gui  # the vehicle picker is each browser's own (ClientView)
        comms = gui.add_button_group("Radio", ("Cut comms", "Restore comms"))
        comms.on_click(self._on_radio)
        hold = gui.add_button_group("Hold", ("Hold", "Release"))
        hold.on_click(self._on_hold)
        fleet_hold = gui.add_button("HOLD whole fleet…", color="red", icon=viser.Icon.HAND_STOP)
        fleet_hold.on_click(self._on_fleet_hold)
        release = gui.add_button("Release whole fleet", icon=viser.Icon.HAND_OFF)
        release.on_click(self._guarded(lambda _: self._submit(Hold(agent=None, on=False))))
        self._model_controls += [comms, hold, fleet_hold, release]

    def _rebuild_for_scenario(self, snap: dict[str, Any]) -> None:
        """Controls, plots and map for a (new) scenario or run."""
        info = self.source.scenario_info()
        self._info = info
        gui = self.server.gui
        names = list(info.vehicles)
        self.scenario_dd.options = tuple(info.available or [info.name])
        self.scenario_dd.value = info.name  # type: ignore[misc]  # viser: setter apart from getter
        self.seed.value = int(snap.get("seed", 0))  # type: ignore[misc]  # viser: setter apart from getter
        self.target.options = (controls.FLEET, *names)
        self.legend.content = panels.legend_html(
            list(info.options), list(info.option_colors),
            markers=info.legend)
        self.actions_folder.visible = "add_intruder" in info.actions
        for h in self._scenario_controls:
            h.remove()
        self._scenario_controls = []
        self._scenario_keys = {}
        with self.signals_folder:
            for sig in info.signals:
                b = gui.add_button(f"Send “{sig}” signal", icon=viser.Icon.BROADCAST)
                b.on_click(self._guarded(self._signal_sender(sig)))
                self._scenario_controls.append(b)
        self.signals_folder.visible = bool(info.signals)
        with self.scenario_folder:
            for f in info.fields:
                if f.name in info.unread_fields:
                    continue  # this config does not read it: a control would do nothing
                h = self._scenario_control(f)
                if h is not None:
                    self._scenario_controls.append(h)
        self.scenario_folder.visible = any(f.tunable for f in info.fields)
        self._show_couplings(info.name)
        self.history.clear()
        self.map.reset(snap)
        self.readouts.set_map(GeoOrigin(*info.origin) if info.origin else DEFAULT_ORIGIN,
                              self.map.cell_m)
        self._each_view(lambda v: v.rebuild(snap, names, belief="belief" in info.layers))
        for client in self.server.get_clients().values():
            self._start_framing(client)  # re-frame every browser on the new map
        self._params_version = -1
        self._sync_controls(force=True)

    def _show_couplings(self, scenario: str) -> None:
        """The NOD folder's α…δ sliders for the homogeneous model; for a scenario that
        integrates option-pair matrices (seek and sample) a note naming the scenario
        fields that set them instead (``controls.pair_couplings_html``)."""
        params = self._parameters()
        fleet = params["nod"]["fleet"] if params else {}
        pairs = "neighbour_coupling" in fleet
        for key in HOMOGENEOUS_COUPLINGS:
            self._nod_sliders[key].visible = not pairs
        self.pair_note.visible = pairs
        info = self._info
        fields = ([f for f in info.coupling_fields if f not in info.unread_fields]
                  if info is not None else [])
        self._set_html(self.pair_note, "pairs",
                       controls.pair_couplings_html(scenario, fleet, fields) if pairs else "")

    def _scenario_control(self, f: FieldInfo) -> Any:
        """A control for one tunable Config field, submitting SetScenario on change."""
        h = controls.scenario_control(self.server.gui, f)
        if h is None:
            return None
        name, cast = f.name, controls.caster(f.type)
        def send(handle: Any) -> None:
            self._submit(SetScenario(values={name: cast(handle.value)}))

        h.on_update(self._guarded(send))
        self._scenario_keys[name] = h  # to show the live value when it changes elsewhere
        return h

    # -- callbacks (each one only builds and submits a command) -------------------------

    def _signal_sender(self, signal: str) -> Callable[[Any], None]:
        """A button callback sending scenario signal ``signal``."""
        def send(_: Any) -> None:
            self._submit(Signal(name=signal))
        return send

    def _guarded(self, fn: Callable[[Any], object]) -> Callable[[Any], None]:
        """Run ``fn(handle)`` for browser events only: programmatic syncs also fire
        ``on_update`` (with no client), and must not echo back as commands."""
        def cb(event: Any) -> None:
            if getattr(event, "client", None) is None:
                return
            self._caller.client = event.client
            try:
                fn(event.target)
            except Exception as exc:
                log.exception("UI callback failed")
                self._notify(event.client, "Error", str(exc))
        return cb

    def _submit(self, command: Command, client: Any = None) -> concurrent.futures.Future:
        # the browser whose event this is: viser runs callbacks in a thread pool, so the
        # client is kept per thread (two operators never get each other's notices)
        client = client if client is not None else getattr(self._caller, "client", None)
        fut = self.source.submit(command)
        self._last_edit = time.monotonic()

        def done(f: concurrent.futures.Future) -> None:
            exc = f.exception()
            if exc is not None and client is not None:
                self._notify(client, f"{command.kind} refused", str(exc))
        fut.add_done_callback(done)
        return fut

    @staticmethod
    def _notify(client: Any, title: str, body: str) -> None:
        try:
            client.add_notification(title, body, color="red", auto_close_seconds=6.0)
        except Exception:
            log.warning("%s: %s", title, body)

    def _agents(self) -> tuple[int, ...] | None:
        names = self._info.vehicles if self._info is not None else []
        v = self.target.value
        return None if v == controls.FLEET or v not in names else (names.index(v),)

    def _nod_setter(self, key: str) -> Callable[[Any], None]:
        def set_value(h: Any) -> None:
            self._submit(SetNOD(values={key: float(h.value)}, agents=self._agents()))
        return set_value

    def _comms_setter(self, key: str) -> Callable[[Any], None]:
        def set_value(h: Any) -> None:
            self._submit(SetComms(values={key: float(h.value)}))
        return set_value

    def _warp_step(self, direction: int) -> None:
        """One step of :data:`WARP_STEPS` faster (+1) or slower (−1) than now."""
        warp = float((self.source.latest_snapshot().get("clock") or {}).get("warp", 1.0))
        faster = [w for w in WARP_STEPS if w > warp + 1e-9]
        slower = [w for w in WARP_STEPS if w < warp - 1e-9]
        target = (faster[0] if faster else WARP_STEPS[-1]) if direction > 0 else (
            slower[-1] if slower else WARP_STEPS[0])
        self._submit(Warp(factor=target))

    def toggle_pause(self) -> None:
        """Pause a running clock, resume a paused one (the space key)."""
        paused = bool((self.source.latest_snapshot().get("clock") or {}).get("paused"))
        self._submit(Resume() if paused else Pause())

    def _on_clock(self, event: Any) -> None:
        if event.client is None:
            return
        self._caller.client = event.client
        cmd = {"Pause": Pause(), "Resume": Resume(), "Step": Step(ticks=1)}[event.target.value]
        self._submit(cmd)

    def _on_reset(self, event: Any) -> None:
        if event.client is None:
            return
        self._caller.client = event.client
        name = self.scenario_dd.value
        current = self._info.name if self._info is not None else None
        try:
            cmd = Reset(seed=controls.seed_value(self.seed.value),
                        scenario=None if name == current else name)
        except CommandError as exc:
            self._notify(event.client, "reset refused", str(exc))
            return
        self._submit(cmd)

    def _select_for(self, index: int | None, client: Any) -> None:
        """Select vehicle ``index`` in ``client``'s view (the Fleet tab's Select)."""
        view = self.view_of(client)
        if view is not None:
            view.select(index)

    def _selected_for(self, event: Any) -> int | None:
        """The selected vehicle for a browser's vehicle action, or None (with a notice to
        that browser when none is selected; nothing for a programmatic event)."""
        if event.client is None:
            return None
        self._caller.client = event.client
        view = self.view_of(event.client)
        selected = view.state.selected if view is not None else None
        if selected is None:
            self._notify(event.client, "No vehicle", "Pick a vehicle first.")
        return selected

    def _on_radio(self, event: Any) -> None:
        agent = self._selected_for(event)
        if agent is not None:
            cls = CutComms if event.target.value == "Cut comms" else RestoreComms
            self._submit(cls(agent=agent))

    def _on_hold(self, event: Any) -> None:
        agent = self._selected_for(event)
        if agent is not None:
            self._submit(Hold(agent=agent, on=event.target.value == "Hold"))

    def _on_fleet_hold(self, event: Any) -> None:
        client = event.client
        if client is None:
            return
        with client.gui.add_modal("Hold the whole fleet?") as modal:
            client.gui.add_markdown("Every vehicle stops in place until released.")
            yes = client.gui.add_button("HOLD all vehicles", color="red")
            no = client.gui.add_button("Cancel")

            @yes.on_click
            def _(_: Any) -> None:
                self._submit(Hold(agent=None, on=True), client)
                modal.close()

            @no.on_click
            def _(_: Any) -> None:
                modal.close()

    def _on_map_click(self, event: Any) -> None:
        hit = ray_to_ground(event.ray_origin, event.ray_direction)
        if hit is None:
            return
        snap = self.source.latest_snapshot()
        x, y = hit
        if self.readouts.on_click(event.client, x, y):
            return  # the operator is measuring
        near = self.map.nearest_vehicle(snap, x, y)
        self._caller.client = event.client
        view = self.view_of(event.client)
        if near is not None:
            if view is not None:
                view.select(near)
            return
        if self.drop_mode.value and self._info is not None and "add_intruder" in self._info.actions:
            try:  # a client's ray or slider values are its own: checked like any input
                cmd = AddIntruder(x=x, y=y, heading=float(self.intr_heading.value),
                                  speed=float(self.intr_speed.value))
            except (CommandError, TypeError, ValueError) as exc:
                if event.client is not None:
                    self._notify(event.client, "add_intruder refused", str(exc))
                return
            self._submit(cmd, event.client)
        elif view is not None:
            view.select(None)

    # -- browsers -------------------------------------------------------------------------

    def view_of(self, client: Any) -> ClientView | None:
        """The view of a browser (None for an unknown or not yet laid out client)."""
        cid = getattr(client, "client_id", None)
        with self._views_lock:
            return self.views.get(cid) if cid is not None else None

    def _views(self) -> list[ClientView]:
        with self._views_lock:
            return list(self.views.values())

    def _each_view(self, fn: Callable[[ClientView], object]) -> None:
        """``fn(view)`` for every browser's view; one that fails does not stop the rest,
        and one whose browser left meanwhile (its handles are removed) is skipped."""
        for view in self._views():
            try:
                fn(view)
            except Exception:
                if view.client.client_id in self.server.get_clients():
                    log.exception("drawing a browser's view failed")

    def _on_connect(self, client: viser.ClientHandle) -> None:
        # the view is built by the render thread (every per-browser element comes from it)
        with self._views_lock:
            self._arrivals.append(client)
        self._start_framing(client)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._views_lock:
            self.views.pop(client.client_id, None)
            self._arrivals = [c for c in self._arrivals if c.client_id != client.client_id]
        self.layers_changed()

    def _lay_out_arrivals(self, snap: dict[str, Any]) -> None:
        with self._views_lock:
            arrivals, self._arrivals = self._arrivals, []
        info = self._info
        names = list(info.vehicles) if info is not None else []
        for client in arrivals:
            if client.client_id not in self.server.get_clients():
                continue  # gone before its view was built
            view = ClientView(self, client)
            view.rebuild(snap, names, belief=info is not None and "belief" in info.layers)
            with self._views_lock:
                if client.client_id in self.server.get_clients():
                    self.views[client.client_id] = view

    def layers_changed(self) -> None:
        """Switch the scenario's belief layer on while some browser shows it, off when
        none does (``show_layer`` only changes what the run renders, not the run)."""
        want = any(v.state.belief for v in self._views())
        if want == self._belief_on or self._info is None or "belief" not in self._info.layers:
            return
        self._belief_on = want
        self._submit(ShowLayer(name="belief", on=want))

    def _start_framing(self, client: viser.ClientHandle) -> None:
        threading.Thread(target=self._frame, args=(client,), daemon=True).start()

    def _frame(self, client: viser.ClientHandle) -> None:
        """Point a client's camera down at the map, once its camera has reported.

        The canvas shrinks when the side panels dock a moment after the page loads, so
        the view is framed again if the client's aspect ratio changes soon after.
        """
        deadline = time.monotonic() + 10.0
        framed_aspect: float | None = None
        while time.monotonic() < deadline:
            try:
                aspect = float(client.camera.aspect)
                if framed_aspect is None or abs(aspect / framed_aspect - 1.0) > 0.03:
                    frame_camera(client, self.map.extent)
                    framed_aspect = aspect
                    deadline = min(deadline, time.monotonic() + 4.0)
            except AssertionError:
                pass  # the client has not sent its camera state yet
            except Exception:
                log.exception("could not set the camera")
                return
            time.sleep(0.1)

    # -- rendering ----------------------------------------------------------------------

    def _render_once(self) -> None:
        # the jump count first: a scrub between the two reads is caught next frame
        seeks = getattr(self.source, "seeks", None)
        snap = self.source.latest_snapshot()
        if not snap or not snap.get("fleet"):
            return
        key = (snap.get("scenario"), snap.get("run"), len(snap["fleet"]))
        if key != self._run_key:
            self._run_key = key
            self._rebuild_for_scenario(snap)
        self._lay_out_arrivals(snap)
        t = float(snap["t"])
        if seeks != self._seeks or t < self._last_t:
            self._seeks = seeks
            self._rebuild_from_source(t, snap)
        self._last_t = t
        self.map.update(snap)
        comm_range = self._comm_range()
        self._each_view(lambda v: v.draw_map(snap, comm_range))
        self.alerts.update()
        self._frames += 1
        now = time.monotonic()
        if now - self._last_panels >= 1.0 / self.panel_hz:
            self._last_panels = now
            self._update_panels(snap)

    def _rebuild_from_source(self, t: float, snap: dict[str, Any]) -> None:
        """After a jump of the source's timeline (a replay's scrub or tick step, counted
        by its ``seeks``), refill the plots' history and the trails from its record up
        to t, when it keeps one (``window``)."""
        window = getattr(self.source, "window", None)
        if not callable(window):
            return
        hist = window(t, self.history.period, self.history.points)
        self.history.seed(hist["t"], hist["z"], hist["u"])
        trail = window(t, TRAIL_PERIOD_S, TRAIL_POINTS)
        self.map.seed_trails(trail["t"], trail["xy"],
                             fleet_rgb(trail["option"], trail["undecided"],
                                       list(snap.get("option_colors") or [])))

    def _comm_range(self) -> float | None:
        params = self._parameters()
        if params is None:
            return None
        return float(params.get("comms", {}).get("comm_range", 0.0)) or None

    def _parameters(self) -> dict[str, Any] | None:
        fn = getattr(self.source, "parameters", None)
        return fn() if callable(fn) else None

    def _set_html(self, handle: Any, key: str, content: str) -> None:
        if self._html_cache.get(key) != content:
            self._html_cache[key] = content
            handle.content = content

    def _update_panels(self, snap: dict[str, Any]) -> None:
        options = list(snap.get("options") or [])
        colors = list(snap.get("option_colors") or [])
        self._set_html(self.status, "status", panels.status_html(snap))
        self._set_html(self.hud, "hud", panels.hud_html((snap.get("world") or {}).get("hud")))
        self._set_html(self.fleet_count, "census",
                       panels.fleet_count_html(snap["census"], options, colors))
        now = time.monotonic()
        if now - self._last_tables >= TABLES_INTERVAL_S:  # long tables: every 2 s
            self._last_tables = now
            self._set_html(self.metrics, "metrics",
                           panels.metrics_html(snap.get("metrics") or {}))
            self._set_html(self.events, "events", panels.events_html(snap.get("events") or []))
        self.fleet_table.update(snap, None)  # shared by every browser: no one's selection
        self.history.add(snap)
        res = self.bifurcation.result
        ustar = res.get("u_star") if res else None
        call = getattr(self.source, "call", None)
        u_star = ustar if ustar is None else float(ustar)
        self._each_view(lambda v: v.draw_panels(snap, self.history, u_star,
                                                call if callable(call) else None))
        self._sync_controls()
        warp = float((snap.get("clock") or {}).get("warp", self.warp.value))
        if abs(warp - float(self.warp.value)) > 1e-9 and (
                time.monotonic() - self._last_edit > 0.8):
            # set elsewhere (API, another browser)
            self.warp.value = warp  # type: ignore[misc]  # viser: setter apart from getter
        self._update_bifurcation(snap)

    def _update_bifurcation(self, snap: dict[str, Any]) -> None:
        params = self._parameters()
        self.bifurcation.request(snap, params["nod"]["fleet"] if params else None)
        now = time.monotonic()
        res = self.bifurcation.result
        if res is None or now - self._last_bif < BIFURCATION_INTERVAL_S:
            return
        self._last_bif = now
        point = operating_point(res, snap)
        u_lo, u_hi, a_lo, a_hi = panels.bifurcation_ranges(res, point)
        image = axes.cartesian(
            panels.bifurcation_image(res, point), (u_lo, u_hi, a_lo, a_hi),
            pad=panels.BIFURCATION_PAD_PX, xlabel="attention u (1/s)", ylabel="⟨z, φ⟩")
        if self._bif_drawn is None or not np.array_equal(image, self._bif_drawn):
            self.bif_image.image = image  # a PNG resent only when a pixel changed
            self._bif_drawn = image
        ustar = res.get("u_star")
        text = (f"u* = <b>{ustar:.4g}</b> 1/s ({panels.esc(res.get('title', ''))}) · fleet "
                f"mean u = <b>{point[0]:.3g}</b>, amplitude <b>{point[1]:.3g}</b>"
                if ustar is not None and point is not None else "")
        text += (f'<div class="cbpa-dim">x: attention u from {u_lo:g} to {u_hi:.3g} 1/s · '
                 f"y: amplitude ⟨z, φ⟩ from {a_lo:.3g} to {a_hi:.3g} · dotted: u* · "
                 "orange: the fleet now</div>")
        direction = res.get("direction")
        if direction is not None:  # option-pair couplings: which options the mode moves
            opts = list(snap.get("options") or [])
            parts = ", ".join(f"{panels.esc(o)} {x:+.2f}" for o, x in zip(opts, direction,
                                                                          strict=False)
                              if abs(x) > 5e-3)
            text += (f'<div data-testid="bif-direction">critical direction in option '
                     f"space: {parts}</div>")
        if res.get("error"):
            text += f'<div class="cbpa-dim">{panels.esc(res["error"])}</div>'
        text += ('<div class="cbpa-dim">Equilibria of the static-attention model on the '
                 "current comm graph (solid: stable, dashed: unstable); the dot is the "
                 "fleet now. Recomputed when the graph or NOD parameters change.</div>")
        self._set_html(self.bif_text, "bif", f'<div class="cbpa-small">{text}</div>')

    def _sync_controls(self, *, force: bool = False) -> None:
        """Show the live parameter values (they may change from the API or another
        browser), unless this console edited them a moment ago."""
        params = self._parameters()
        if params is None:
            return
        version = self.source.latest_snapshot().get("params_version", 0)
        if not force and version == self._params_version:
            return
        if not force and time.monotonic() - self._last_edit < 0.8:
            return
        self._params_version = version
        names = self._info.vehicles if self._info is not None else []
        target = self.target.value
        nod = (params["nod"]["agents"].get(target) if target in names
               else params["nod"]["fleet"])
        for key, s in self._nod_sliders.items():
            if key in nod:
                controls.set_slider(s, float(nod[key]))
        if self._info is not None:  # the matrices in use, when they replace α…δ
            self._show_couplings(self._info.name)
        self.dynamic.value = bool(nod.get("dynamic_attention", False))  # type: ignore[misc]  # viser: setter apart from getter
        for key, s in self._comms_sliders.items():
            if key in params.get("comms", {}):
                controls.set_slider(s, float(params["comms"][key]))
        values = params.get("scenario", {})
        for key, h in self._scenario_keys.items():
            if key in values:
                try:
                    h.value = (str(values[key]) if isinstance(h, viser.GuiDropdownHandle)
                               else values[key])
                except (TypeError, ValueError, AssertionError):
                    log.debug("cannot show %s = %r", key, values[key])
