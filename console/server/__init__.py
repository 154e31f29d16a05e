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

_PUBLIC = {
    "Runner": "console.server.runner",
    "make_simulation": "console.server.runner",
    "ConsoleServer": "console.server.app",
    "serve": "console.server.app",
    "create_app": "console.server.api",
    "Recorder": "console.server.recording",
    "open_log": "console.server.recording",
    "ReplaySource": "console.server.recording",
    "verify_log": "console.server.recording",
}

__all__ = sorted(_PUBLIC)

__getattr__ = lazy_attributes(__name__, _PUBLIC)
