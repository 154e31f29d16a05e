"""The Alerts panel, the active-alert banner and the alert notifications (viser).

:class:`AlertsPanel` shows an alert feed: the live server's
:class:`~console.server.alerts.AlertBook` (:class:`LiveFeed`), or a recording's alerts as
they stood at the replay position (:class:`ReplayFeed`). Live, every new alert is also a
notification to every connected browser, in its severity's colour. The HTML comes from
:func:`alerts_html` and :func:`banner_html`, pure functions of alert dicts.
"""

from __future__ import annotations

import bisect
import logging
from collections.abc import Callable
from typing import Any, Protocol

import viser

from console.messages import to_wire
from console.server.alerts import SEVERITY_COLORS, AlertBook
from console.server.ui.panels import esc

log = logging.getLogger(__name__)

PANEL_LIMIT = 60
"""Alerts listed in the panel (newest first); the REST API has them all."""
SEVERITY_CSS = {"info": "#2870c8", "warning": "#d99a00", "critical": "#c62828"}
"""Chip colour per severity in the panel (the notification colours' shades)."""
AUTO_CLOSE_S = {"info": 6.0, "warning": 12.0, "critical": 30.0}
"""How long a notification stays (s); the panel keeps every alert."""
BURST = 3
"""Most notifications one update sends; more new alerts at once (a fleet-wide HOLD of 100
boats) make one summary notification for the rest."""
_RANK = {"critical": 0, "warning": 1, "info": 2}


class AlertFeed(Protocol):
    """Alerts for the panel: a cheap version to poll, and the alerts (oldest first)."""

    live: bool
    """New alerts are notified (a replay's are not)."""

    def version(self) -> Any:
        """Changes whenever :meth:`items` would."""
        ...

    def items(self) -> list[dict[str, Any]]:
        """Every alert as a wire dict (:class:`~console.messages.Alert`), oldest first."""
        ...


class LiveFeed:
    """A live server's alert book."""

    live = True

    def __init__(self, book: AlertBook) -> None:
        self.book = book

    def version(self) -> Any:
        return self.book.version

    def items(self) -> list[dict[str, Any]]:
        return [to_wire(a) for a in self.book.alerts()]


class ReplayFeed:
    """A recording's alerts at the replay position (``position()``, sim s)."""

    live = False

    def __init__(self, log: Any, position: Callable[[], float]) -> None:
        self.log, self.position = log, position
        self._times = sorted(
            float(a.get("t_sim", 0.0) if a.get("active") else a.get("cleared_t_sim") or 0.0)
            for a in log.alerts)

    def version(self) -> Any:
        return bisect.bisect_right(self._times, self.position() + 1e-9)

    def items(self) -> list[dict[str, Any]]:
        return list(self.log.alerts_until(self.position()))


def feed_of(source: Any) -> AlertFeed | None:
    """The alert feed of a snapshot source: a runner's book, a replay's log, or None."""
    book = getattr(source, "alerts", None)
    if isinstance(book, AlertBook):
        return LiveFeed(book)
    log_ = getattr(source, "log", None)
    position = getattr(source, "position", None)
    if log_ is not None and hasattr(log_, "alerts_until") and callable(position):
        return ReplayFeed(log_, lambda: float(position()))
    return None


def _chip(severity: str) -> str:
    color = SEVERITY_CSS.get(severity, "#888888")
    return (f'<span class="cbpa-chip" style="background:{color}">'
            f"{esc(severity)}</span>")


def alerts_html(alerts: list[dict[str, Any]], *, limit: int = PANEL_LIMIT) -> str:
    """The Alerts panel: a count of active ones, then every alert newest first, each with
    its severity, whether it is still active, its sim time and its message."""
    if not alerts:
        return '<div class="cbpa cbpa-dim" data-testid="alerts">No alerts.</div>'
    active = sum(1 for a in alerts if a.get("active"))
    rows = []
    for a in reversed(alerts[-limit:]):
        on = bool(a.get("active"))
        state = ('<b class="cbpa-alert">● active</b>' if on else
                 '<span class="cbpa-dim">cleared</span>' if a.get("kind") in _LASTING
                 else "")
        rows.append(
            f'<div class="cbpa-alert-row{" on" if on else ""}" data-kind="{esc(a.get("kind"))}"'
            f' data-active="{str(on).lower()}">{_chip(str(a.get("severity")))}'
            f'<span class="cbpa-dim cbpa-num">run {esc(a.get("run", 0))} · '
            f't={float(a.get("t_sim", 0.0)):.1f} s</span> {state}'
            f"<div>{esc(a.get('message', ''))}</div></div>")
    more = (f'<div class="cbpa-dim">… {len(alerts) - limit} older in GET /api/alerts</div>'
            if len(alerts) > limit else "")
    return (f'<div class="cbpa" data-testid="alerts"><b>{active} active</b> of '
            f"{len(alerts)} alerts (newest first){''.join(rows)}{more}</div>")


_LASTING = frozenset({"link_lost", "battery_low", "hold", "failsafe", "intrusion",
                      "undecided", "recording_error"})
"""Kinds that last until their condition ends (the others are born cleared)."""


def banner_html(alerts: list[dict[str, Any]], *, limit: int = 3) -> str:
    """The active critical and warning alerts in a line or three, for the left panel
    ('' when none)."""
    order = {"critical": 0, "warning": 1}
    on = sorted((a for a in alerts if a.get("active") and a.get("severity") in order),
                key=lambda a: (order[str(a["severity"])], -int(a.get("id", 0))))
    if not on:
        return ""
    lines = "".join(f"<div>{_chip(str(a['severity']))}{esc(a.get('message', ''))}</div>"
                    for a in on[:limit])
    more = (f'<div class="cbpa-dim">+ {len(on) - limit} more in the Alerts tab</div>'
            if len(on) > limit else "")
    return f'<div class="cbpa cbpa-alert-banner" data-testid="alert-banner">{lines}{more}</div>'


class AlertsPanel:
    """The Alerts tab's content and the banner, kept up to date from a feed.

    Build it where the banner goes (the left panel); the list goes into ``tab``.

    Args:
        server: the viser server (its clients get the notifications).
        feed: the alerts to show; None when the source keeps none.
        tab: the Alerts tab.
        banner_order: the banner's place in the left panel.
    """

    def __init__(self, server: viser.ViserServer, feed: AlertFeed | None, tab: Any, *,
                 banner_order: float = 0.25) -> None:
        self.server, self.feed = server, feed
        self.banner = server.gui.add_html("", order=banner_order)
        with tab:
            self.html = server.gui.add_html(
                alerts_html([]) if feed is not None else
                '<div class="cbpa cbpa-dim">This source keeps no alerts.</div>', order=0)
        self._version: Any = None
        self._notified = 0
        if isinstance(feed, LiveFeed):
            self._notified = feed.book.last_id  # history from before this UI: no pop-ups
        self.notifications = 0
        """Notifications sent so far (every client counts one)."""
        self._open: dict[int, list[Any]] = {}  # active alert id -> its notifications

    def update(self) -> None:
        """Redraw when the feed changed; notify every client of each new live alert."""
        feed = self.feed
        if feed is None:
            return
        version = feed.version()
        if version == self._version:
            return
        self._version = version
        items = feed.items()
        self.html.content = alerts_html(items)
        self.banner.content = banner_html(items)
        if feed.live:
            fresh = [a for a in items if int(a["id"]) > self._notified]
            if fresh:
                self._notified = max(int(a["id"]) for a in fresh)
            fresh.sort(key=lambda a: (_RANK.get(str(a.get("severity")), 3), int(a["id"])))
            for a in fresh[:BURST]:
                self._notify(a)
            if len(fresh) > BURST:
                self._summarise(fresh[BURST:])
            self._close_cleared(items)

    def _notify(self, alert: dict[str, Any]) -> None:
        severity = str(alert.get("severity", "info"))
        title = f"{severity.upper()} · {str(alert.get('kind', '')).replace('_', ' ')}"
        handles = []
        for client in list(self.server.get_clients().values()):
            try:
                handles.append(client.add_notification(
                    title, str(alert.get("message", "")), with_close_button=True,
                    auto_close_seconds=AUTO_CLOSE_S.get(severity, 10.0),
                    color=SEVERITY_COLORS.get(severity, "gray")))
                self.notifications += 1
            except Exception:
                log.warning("could not notify a client of %s", title)
        if alert.get("active") and handles:
            self._open[int(alert["id"])] = handles

    def _summarise(self, rest: list[dict[str, Any]]) -> None:
        """One notification for alerts beyond the burst, in the colour of the worst."""
        counts: dict[str, int] = {}
        for a in rest:
            counts[str(a.get("severity"))] = counts.get(str(a.get("severity")), 0) + 1
        worst = min(counts, key=lambda k: _RANK.get(k, 3))
        text = ", ".join(f"{n} {k}" for k, n in sorted(counts.items(),
                                                     key=lambda kv: _RANK.get(kv[0], 3)))
        self._notify({"severity": worst, "kind": f"{len(rest)} more alerts",
                      "message": f"{text}: see the Alerts tab", "active": False})

    def _close_cleared(self, items: list[dict[str, Any]]) -> None:
        """An alert whose condition ended takes its notifications off the screens (the
        panel keeps it, marked cleared)."""
        if not self._open:
            return
        active = {int(a["id"]) for a in items if a.get("active")}
        for i in [i for i in self._open if i not in active]:
            for h in self._open.pop(i):
                try:
                    h.remove()
                except Exception:  # the client may have closed it or gone
                    log.debug("notification of alert %d already gone", i)


__all__ = ["AlertFeed", "AlertsPanel", "LiveFeed", "ReplayFeed", "alerts_html", "banner_html",
           "feed_of"]
