"""The REST API: the console's commands and state for scripts and other tools (FastAPI).

Every endpoint turns its (pydantic-validated) request into commands from
:mod:`console.commands` and hands them to :meth:`Runner.submit`, exactly as the viser
UI does; reads come from :meth:`Runner.latest_snapshot`. Invalid input — unknown
vehicle, NaN or inf, out-of-range values, invalid text, wrong types, unknown keys — gets
a 422 with a message naming the parameter, and changes nothing; the request models use
the bounds of :mod:`console.commands`, which checks them again. Every error answer is an
:class:`ErrorBody`, as the OpenAPI spec (``/docs``) declares. :class:`RequestGuard` runs
before anything else: Host/Origin (403), JSON-only bodies (415), the body cap (413).

No endpoint reads or writes files.

* :mod:`~console.server.api.routes` — :func:`create_app` and the endpoints;
* :mod:`~console.server.api.models` — the request and response models;
* :mod:`~console.server.api.guard` — :class:`RequestGuard`;
* :mod:`~console.server.api.gateway` — :class:`Gateway`, the endpoints' one way to the
  simulation.
"""

from console.server.api.guard import MAX_BODY_BYTES, RequestGuard
from console.server.api.models import ErrorBody, IntruderRequest, WarpRequest
from console.server.api.routes import COMMAND_TIMEOUT_S, create_app

__all__ = [
    "COMMAND_TIMEOUT_S",
    "MAX_BODY_BYTES",
    "ErrorBody",
    "IntruderRequest",
    "RequestGuard",
    "WarpRequest",
    "create_app",
]
