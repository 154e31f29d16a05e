"""The console's server side: the only package that touches the network and the UI.

Its public face, by concern (each name is imported on first use, so that importing one
part, e.g. the recorder in ``cbpa run``, does not start viser or FastAPI):

* running: :class:`Runner` (the clock owner and its one command queue),
  :func:`make_simulation`;
* serving: :class:`ConsoleServer` (viser UI + REST API in one process), :func:`serve`,
  :func:`create_app` (the FastAPI app over a runner);
* recording: :class:`Recorder` (MCAP), :func:`open_log` and :class:`ReplaySource` (a
  recorded run as the console's source), :func:`verify_log`;
* subpackages by concern: ``console.server.ui`` (the viser console),
  ``console.server.recording`` (MCAP recording and replay), ``console.server.mavlink``
  (real and SITL boats); the API is ``console.server.api``.
"""

from __future__ import annotations

from console.server._lazy import lazy_attributes

__getattr__, __all__ = lazy_attributes(__name__, {
    "console.server.runner": ("Runner", "make_simulation"),
    "console.server.app": ("ConsoleServer", "serve"),
    "console.server.api": ("create_app",),
    "console.server.recording": ("Recorder", "open_log", "ReplaySource", "verify_log"),
})
