"""Operator alerts: typed, derived from the published snapshots and the command path.

:class:`AlertBook` watches every snapshot the runner publishes (:meth:`AlertBook.observe`)
and every refused command (:meth:`AlertBook.command_refused`), and keeps one history of
:class:`~console.messages.Alert` for the server's whole life: a reset starts a new run,
the history goes on (with a ``run_reset`` alert naming the new recording). A condition
raises an alert when it starts and clears it (a new version of the same alert,
``active`` False) when it ends:

==================  ==========  ======================================================
kind                severity    raised while / when
==================  ==========  ======================================================
``link_lost``       critical    a vehicle's link is down (warning: never heard yet)
``link_regained``   info        a lost vehicle is heard again (born cleared)
``battery_low``     warning     battery below ``battery_low_pct``
``hold``            warning     held by the operator, or its autopilot is in HOLD
``failsafe``        critical    the autopilot left GUIDED without the console asking
``intrusion``       warning     an intruder is known to the fleet (until it is gone)
``undecided``       warning     an agent undecided for ``undecided_after_s``
``recording_error`` critical    the run's recording failed (until a run records again)
``command_refused`` warning     a command was refused (born cleared)
``run_reset``       info        a reset started a new run (born cleared)
==================  ==========  ======================================================

A vehicle whose link is lost is *stale*: its last report is all there is, so its
battery, hold and undecided alerts are left as they were until it is heard again.

Listeners (the recorder) get every new or changed alert on the thread that observed it;
subscribers (the REST event stream) get them through a bounded :class:`Subscription`
each: one that falls ``subscriber_queue`` alerts behind is dropped, never waited for.

No viser, FastAPI or threads of its own: every function here is testable with plain
snapshot dicts.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable, Iterable
from typing import Any, Literal

from console.messages import Alert, AlertSeverity

log = logging.getLogger(__name__)

AlertListener = Callable[[Alert], None]


@dataclasses.dataclass(frozen=True, kw_only=True)
class AlertConfig:
    """Thresholds of the alerts (units in each field's docstring)."""

    battery_low_pct: float = 20.0
    """Battery below this (% of full) raises ``battery_low``."""
    battery_clear_pct: float = 22.0
    """…which clears at or above this (%, ≥ battery_low_pct: no flicker at the line)."""
    undecided_after_s: float = 60.0
    """An agent undecided this long (sim s) raises ``undecided``."""
    no_contact_after_s: float = 10.0
    """A link-backed vehicle not heard this long (sim s) after a run starts raises
    ``link_lost`` (a warning: it may still be starting)."""
    history: int = 1000
    """Alerts kept (the oldest cleared ones go first)."""
    subscriber_queue: int = 256
    """Alerts a stream subscriber may fall behind before it is dropped."""

    def __post_init__(self) -> None:
        for name in ("battery_low_pct", "battery_clear_pct"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 100.0):
                raise ValueError(f"{name} must be within 0..100 %, got {v}")
        if self.battery_clear_pct < self.battery_low_pct:
            raise ValueError("battery_clear_pct must be ≥ battery_low_pct")
        for name in ("undecided_after_s", "no_contact_after_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be ≥ 0 s, got {v}")
        if self.history < 10 or self.subscriber_queue < 1:
            raise ValueError("history must be ≥ 10 and subscriber_queue ≥ 1")


NotificationColor = Literal["blue", "yellow", "red", "gray"]
SEVERITY_COLORS: dict[str, NotificationColor] = {"info": "blue", "warning": "yellow",
                                                 "critical": "red"}
"""viser notification colour per severity."""


def is_stale(row: dict[str, Any]) -> bool:
    """A vehicle whose link is lost: drawn grey, left out of the fleet count."""
    return not row.get("link_up", True)


def link_text(row: dict[str, Any]) -> str:
    """A vehicle's link in a few words: ``up``, ``lost 12 s``, ``never heard``,
    ``radio cut``."""
    if row.get("radio_cut"):
        return "radio cut"
    if row.get("link_up", True):
        return "up"
    age = row.get("last_heard")
    return "never heard" if age is None else f"lost {age:.0f} s"


def mode_text(row: dict[str, Any]) -> str:
    """``sim`` or ``mavlink``, the autopilot's mode, and HOLD or an override."""
    if row.get("source", "sim") == "sim":
        return "sim · HOLD" if row.get("held") else "sim"
    mode = row.get("autopilot_mode") or "?"
    return f"mavlink · {mode}" + (" · override" if row.get("override") else "")


class Subscription:
    """A bounded queue of alerts for one stream client (thread-safe, never blocks the
    producer: a full queue drops the subscriber)."""

    def __init__(self, maxsize: int) -> None:
        self.maxsize = int(maxsize)
        self.dropped = False
        self._items: deque[Alert] = deque()
        self._lock = threading.Lock()

    def push(self, alert: Alert) -> bool:
        """Queue ``alert``; False (and :attr:`dropped`) when the client fell behind."""
        with self._lock:
            if self.dropped:
                return False
            if len(self._items) >= self.maxsize:
                self.dropped = True
                self._items.clear()
                return False
            self._items.append(alert)
            return True

    def drain(self) -> list[Alert]:
        """Everything queued, oldest first (and empties the queue)."""
        with self._lock:
            out = list(self._items)
            self._items.clear()
            return out


class AlertBook:
    """The alert history and the conditions it tracks (see the module docstring).

    Args:
        config: thresholds.
        clock: Unix wall time source (s), replaceable in tests.
    """

    def __init__(self, config: AlertConfig | None = None, *,
                 clock: Callable[[], float] = time.time) -> None:
        self.config = config or AlertConfig()
        self.clock = clock
        self.listeners: list[AlertListener] = []
        self._lock = threading.RLock()
        self._alerts: OrderedDict[int, Alert] = OrderedDict()
        self._active: dict[tuple[str, str], int] = {}  # (kind, subject) -> alert id
        self._next_id = 1
        self.version = 0
        """Counts changes (new or cleared alerts): a view redraws when it moves."""
        self._subs: list[Subscription] = []
        self._run: int | None = None
        self._undecided_since: dict[str, float] = {}
        self._lost_since: dict[str, float] = {}  # wall time each vehicle was marked lost
        self._intruders_seen: set[str] = set()
        self._recording_error: str | None = None

    # -- reading ---------------------------------------------------------------------------

    def alerts(self, *, active: bool | None = None, since: int = 0) -> list[Alert]:
        """Alerts with ``id > since`` (oldest first), only active (or only cleared) ones
        when ``active`` is given."""
        with self._lock:
            return [a for a in self._alerts.values()
                    if a.id > since and (active is None or a.active == active)]

    def newest_first(self, limit: int | None = None) -> list[Alert]:
        """The history, newest first (at most ``limit``)."""
        with self._lock:
            out = list(reversed(self._alerts.values()))
        return out if limit is None else out[:limit]

    def active_for(self, vehicle: str) -> list[Alert]:
        """The active alerts about one vehicle."""
        with self._lock:
            return [self._alerts[i] for (_, subject), i in self._active.items()
                    if subject == vehicle and i in self._alerts]

    @property
    def last_id(self) -> int:
        """The id of the newest alert (0 before any)."""
        return self._next_id - 1

    @property
    def subscribers(self) -> int:
        """Stream subscribers being fed now."""
        with self._lock:
            return len(self._subs)

    def subscribe(self) -> Subscription:
        """A new stream subscriber (:meth:`unsubscribe` it when done)."""
        sub = Subscription(self.config.subscriber_queue)
        with self._lock:
            self._subs.append(sub)
        return sub

    def unsubscribe(self, sub: Subscription) -> None:
        """Stop feeding ``sub`` (idempotent)."""
        with self._lock:
            if sub in self._subs:
                self._subs.remove(sub)

    # -- inputs ----------------------------------------------------------------------------

    def observe(self, snap: dict[str, Any]) -> list[Alert]:
        """Raise and clear alerts from one published snapshot; returns what changed."""
        fleet = snap.get("fleet") or []
        t = float(snap.get("t", 0.0))
        run = int(snap.get("run", 0))
        changed: list[Alert] = []
        with self._lock:
            if self._run is not None and run != self._run:
                changed += self._new_run(snap, t, run)
            self._run = run
            for row in fleet:
                changed += self._vehicle(row, t, run)
            changed += self._intrusions((snap.get("world") or {}).get("objects") or [], t, run)
            changed += self._recording(snap, t, run)
        self._emit(changed)
        return changed

    def command_refused(self, command: dict[str, Any], error: str, *, t_sim: float,
                        run: int) -> Alert:
        """Record a refused operator command (from the runner's command path)."""
        kind = str(command.get("kind", "?"))
        with self._lock:
            alert = self._make("command_refused", "warning", None,
                               f"{kind} refused: {error}", t_sim, run, active=False)
        self._emit([alert])
        return alert

    # -- conditions ------------------------------------------------------------------------

    def _vehicle(self, row: dict[str, Any], t: float, run: int) -> list[Alert]:
        name = str(row.get("name", "?"))
        out: list[Alert] = []
        stale = is_stale(row)
        age = row.get("last_heard")
        if stale:
            if age is None and row.get("source", "sim") != "sim":
                if t >= self.config.no_contact_after_s:
                    out += self._raise(("link_lost", name), "warning", name,
                                       f"{name}: not heard since the run started", t, run)
            else:
                heard = f"last heard {age:.1f} s ago" if age is not None else "no reports"
                self._lost_since.setdefault(name, self.clock())
                out += self._raise(("link_lost", name), "critical", name,
                                   f"{name}: link lost, {heard}", t, run)
            return out  # stale: its other conditions are as last reported
        if ("link_lost", name) in self._active:
            out += self._clear(("link_lost", name), t)
            since = self._lost_since.pop(name, None)
            text = (f"{name}: link regained after {self.clock() - since:.0f} s"
                    if since is not None else f"{name}: heard for the first time")
            out.append(self._make("link_regained", "info", name, text, t, run,
                                  active=False))
        c = self.config
        pct = 100.0 * float(row.get("battery", 1.0))
        key = ("battery_low", name)
        if pct < c.battery_low_pct:
            out += self._raise(key, "warning", name,
                               f"{name}: battery {pct:.0f} % (below {c.battery_low_pct:g} %)",
                               t, run)
        elif pct >= c.battery_clear_pct:
            out += self._clear(key, t)
        autopilot = row.get("autopilot_mode")
        if row.get("held") or autopilot == "HOLD":
            by = "the operator" if row.get("held") else "its autopilot"
            out += self._raise(("hold", name), "warning", name,
                               f"{name}: in HOLD (by {by})", t, run)
        else:
            out += self._clear(("hold", name), t)
        if row.get("override"):
            out += self._raise(("failsafe", name), "critical", name,
                               f"{name}: its autopilot left GUIDED (mode {autopilot or '?'}): "
                               "a failsafe, an RC switch or another ground station; the "
                               "console no longer drives it", t, run)
        else:
            out += self._clear(("failsafe", name), t)
        if row.get("undecided"):
            since_t = self._undecided_since.setdefault(name, t)
            if t - since_t >= c.undecided_after_s:
                out += self._raise(("undecided", name), "warning", name,
                                   f"{name}: undecided for {t - since_t:.0f} s (keeps "
                                   f"{row.get('option', '?')})", t, run)
        else:
            self._undecided_since.pop(name, None)
            out += self._clear(("undecided", name), t)
        return out

    def _intrusions(self, objects: Iterable[dict[str, Any]], t: float, run: int
                    ) -> list[Alert]:
        out: list[Alert] = []
        present = set()
        for o in objects:
            if o.get("kind") != "intruder":
                continue
            name = str(o.get("name", "intruder"))
            present.add(name)
            if o.get("known", True) and name not in self._intruders_seen:
                self._intruders_seen.add(name)
                out += self._raise(("intrusion", name), "warning", None,
                                   f"intruder {name} detected at ({float(o.get('x', 0)):.0f}, "
                                   f"{float(o.get('y', 0)):.0f}) m", t, run)
        for kind, subject in list(self._active):
            if kind == "intrusion" and subject not in present:
                out += self._clear((kind, subject), t)
        return out

    def _recording(self, snap: dict[str, Any], t: float, run: int) -> list[Alert]:
        err = snap.get("recording_error")
        status = snap.get("recording_status") or {}
        out: list[Alert] = []
        if err and err != self._recording_error:
            out += self._clear(("recording_error", "server"), t)
            out += self._raise(("recording_error", "server"), "critical", None,
                               f"recording failed: {err}", t, run)
        self._recording_error = err or None
        if status.get("recording") and not status.get("error"):
            out += self._clear(("recording_error", "server"), t)
        return out

    def _new_run(self, snap: dict[str, Any], t: float, run: int) -> list[Alert]:
        out: list[Alert] = []
        for key in list(self._active):
            if key[0] != "recording_error":
                out += self._clear(key, t)
        self._undecided_since.clear()
        self._lost_since.clear()
        self._intruders_seen.clear()
        rec = snap.get("recording")
        where = f"recording {rec}" if rec else "not recorded"
        out.append(self._make(
            "run_reset", "info", None,
            f"run {run} started: {snap.get('scenario', '?')}, seed {snap.get('seed', '?')}, "
            f"{where}", t, run, active=False))
        return out

    # -- bookkeeping -----------------------------------------------------------------------

    def _raise(self, key: tuple[str, str], severity: AlertSeverity, vehicle: str | None,
               message: str, t: float, run: int) -> list[Alert]:
        if key in self._active:
            return []
        alert = self._make(key[0], severity, vehicle, message, t, run, active=True)
        self._active[key] = alert.id
        return [alert]

    def _clear(self, key: tuple[str, str], t: float) -> list[Alert]:
        i = self._active.pop(key, None)
        if i is None or i not in self._alerts:
            return []
        cleared = dataclasses.replace(self._alerts[i], active=False, cleared_t_sim=t,
                                      cleared_wall_time=self.clock())
        self._alerts[i] = cleared
        self.version += 1
        return [cleared]

    def _make(self, kind: str, severity: AlertSeverity, vehicle: str | None, message: str,
              t: float, run: int, *, active: bool) -> Alert:
        now = self.clock()
        alert = Alert(id=self._next_id, kind=kind, severity=severity, vehicle=vehicle,
                      message=message, t_sim=round(t, 3), wall_time=now, run=run,
                      active=active, cleared_t_sim=None if active else round(t, 3),
                      cleared_wall_time=None if active else now)
        self._next_id += 1
        self._alerts[alert.id] = alert
        self.version += 1
        self._trim()
        return alert

    def _trim(self) -> None:
        excess = len(self._alerts) - self.config.history
        if excess <= 0:
            return
        for i in [i for i, a in self._alerts.items() if not a.active][:excess]:
            del self._alerts[i]

    def _emit(self, alerts: list[Alert]) -> None:
        if not alerts:
            return
        with self._lock:
            subs = list(self._subs)
        for a in alerts:
            for fn in list(self.listeners):
                try:
                    fn(a)
                except Exception:  # a listener's failure is its own (the recorder's status)
                    log.exception("alert listener failed")
            for sub in subs:
                if not sub.push(a):
                    self.unsubscribe(sub)


__all__ = [
    "SEVERITY_COLORS",
    "AlertBook",
    "AlertConfig",
    "AlertListener",
    "Subscription",
    "is_stale",
    "link_text",
    "mode_text",
]
