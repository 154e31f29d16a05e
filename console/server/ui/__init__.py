"""The operator console (viser): the only part of the server that draws.

* :mod:`~console.server.ui.console` — :class:`ConsoleUI`, the panels and controls over a
  snapshot source (the live runner or a replay);
* :mod:`~console.server.ui.replay` — :class:`ReplayConsole`, the console on a recorded
  run with a timeline;
* :mod:`~console.server.ui.map` (the top-down map), :mod:`~console.server.ui.panels`
  (HTML panels), :mod:`~console.server.ui.controls` (control builders),
  :mod:`~console.server.ui.analysis` (the bifurcation worker).
"""

from __future__ import annotations

from console.server._lazy import lazy_attributes

__getattr__, __all__ = lazy_attributes(__name__, {
    "console.server.ui.console": ("ConsoleUI", "SnapshotSource"),
    "console.server.ui.replay": ("ReplayConsole",),
})
