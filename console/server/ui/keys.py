"""Keyboard shortcuts of the console and the Help tab that lists them.

viser (1.1) sends no raw key events to the server, but its command palette (Ctrl/Cmd+K)
takes a hotkey per command and calls the server back with the browser that pressed it;
each shortcut here is one such command. The browser ignores them while the focus is in
a text or number field. Keys: space pause/resume, + (or =) faster, − slower, f follow
the selected vehicle, Esc clear the selection and the measuring tool's points. Follow,
the selection and the measurement are the pressing browser's own; pause and warp command
the shared run.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import viser

from console.server.ui import panels

if TYPE_CHECKING:
    from console.server.ui.console import ConsoleUI
    from console.server.ui.view import ClientView


@dataclass(frozen=True)
class Shortcut:
    """One keyboard shortcut: what the Help tab shows and the hotkeys that trigger it."""

    keys: str
    """As the Help tab shows them."""
    does: str
    """What it does."""
    hotkeys: tuple[tuple[str, str | None], ...]
    """(key, modifier) pairs as viser's ``add_command`` takes them."""


SHORTCUTS: dict[str, Shortcut] = {
    "pause": Shortcut("Space", "pause / resume the clock (in a replay: the timeline)",
                      (("space", None),)),
    "faster": Shortcut("+ or =", "one time-warp step faster (1, 2, 5, 10, 20, 50×; a "
                       "replay: its next speed)", (("[plus]", "shift"), ("=", None))),
    "slower": Shortcut("−", "one time-warp step slower", (("-", None),)),
    "follow": Shortcut("F", "follow the selected vehicle with this browser's camera "
                       "(again: stop)", (("F", None),)),
    "clear": Shortcut("Esc", "clear this browser's selection (and stop following) and "
                      "its measurement",
                      (("escape", None),)),
}
"""The shortcuts, by action."""


def help_html() -> str:
    """The Help tab: the shortcuts and what belongs to whom."""
    rows = "".join(f"<tr><td><kbd>{panels.esc(s.keys)}</kbd></td><td>{panels.esc(s.does)}"
                   "</td></tr>" for s in SHORTCUTS.values())
    return ('<div class="cbpa" data-testid="help"><b>Keyboard</b> (click the map first; '
            "keys do nothing while a text or number field has the focus)"
            f'<table class="cbpa-table"><tbody>{rows}</tbody></table>'
            '<div class="cbpa-dim">Ctrl/⌘+K opens the command palette with the same '
            "actions.</div>"
            "<div><b>Yours and shared.</b> The selected vehicle, the inspector, the plots, "
            "the map toggles and follow are this browser's own: another operator's "
            "click does not change them. Commands (clock, warp, reset, intruders, "
            "signals, tuning, radio, HOLD) change the run for everyone and are logged."
            "</div></div>")


class KeyBindings:
    """The console's shortcuts as viser commands, and the Help tab's text.

    Args:
        ui: the console (its Help tab receives the list).
    """

    def __init__(self, ui: ConsoleUI) -> None:
        self.ui = ui
        self.commands: list[Any] = []
        actions: dict[str, Callable[[Any], None]] = {
            "pause": lambda client: ui.toggle_pause(),
            "faster": lambda client: ui.speed_step(+1),
            "slower": lambda client: ui.speed_step(-1),
            "follow": self._follow,
            "clear": self._clear,
        }
        gui = ui.server.gui
        for name, shortcut in SHORTCUTS.items():
            for key, modifier in shortcut.hotkeys:
                cmd = gui.add_command(shortcut.does[:1].upper() + shortcut.does[1:],
                                      description=f"key {shortcut.keys}",
                                      hotkey=cast(Any, key), modifier=cast(Any, modifier))
                cmd.on_trigger(self._handler(actions[name]))
                self.commands.append(cmd)
        with ui.tab_help:
            self.help = gui.add_html(help_html(), order=0)

    def _handler(self, action: Callable[[Any], None]) -> Callable[[Any], None]:
        ui = self.ui

        def cb(event: Any) -> None:
            client = getattr(event, "client", None)
            if client is None:
                return
            ui._caller.client = client  # a refusal's notice goes to this browser
            try:
                action(client)
            except Exception as exc:
                ui._notify(client, "Shortcut failed", str(exc))
        return cb

    def _view(self, client: viser.ClientHandle, fn: Callable[[ClientView], object]) -> None:
        view = self.ui.view_of(client)
        if view is not None:
            fn(view)

    def _clear(self, client: viser.ClientHandle) -> None:
        self._view(client, lambda v: v.select(None))
        readout = self.ui.readouts.get(client)
        if readout is not None:
            readout.clear()

    def _follow(self, client: viser.ClientHandle) -> None:
        view = self.ui.view_of(client)
        if view is None:
            return
        if view.state.selected is None:
            self.ui._notify(client, "No vehicle", "Select a vehicle to follow first.")
            return
        view.set_follow(not view.state.follow)


__all__ = ["SHORTCUTS", "KeyBindings", "Shortcut", "help_html"]
