"""Config fields that several scenarios declare alike, each range stated here once.

Each function returns a :func:`~console.scenarios.config.param` field; a scenario's
config dataclass uses them beside its own ``param`` fields::

    from console.scenarios import fields

    @dataclass(frozen=True)
    class MyConfig:
        duration: float = fields.duration(900.0)
        transit_speed: float = fields.speed(1.8, help="waypoint speed")
        comm_range: float = fields.comm_range(160.0)
"""

from __future__ import annotations

from typing import Any

from console.agents.dynamics import get_model
from console.scenarios.config import param


def duration(default: float) -> Any:
    """The mission's default run length for ``cbpa run`` (s), 1 s to a day."""
    return param(default, unit="s", min=1.0, max=86_400.0, help="default run length for cbpa run")


def speed(default: float, *, help: str) -> Any:
    """A Heron transit speed the console may tune live (m/s), from 0.1 m/s to the
    Heron's top speed (its dynamics model's ``max_speed``, 2.0 m/s)."""
    return param(default, unit="m/s", min=0.1, max=get_model("heron").max_speed,
                 tunable=True, help=help)


def comm_range(default: float, *, help: str = "comm range") -> Any:
    """The radio range between vehicles (m), 1 m to 10 km."""
    return param(default, unit="m", min=1.0, max=10_000.0, help=help)


def drop_probability() -> Any:
    """The chance that a message is lost on a link (0 to 1; default 0: none)."""
    return param(0.0, min=0.0, max=1.0, help="message drop probability")


def start_battery(*, help: str) -> Any:
    """The lower bound of the vehicles' random start battery (fraction, 0.05 to 1;
    default 0.85); the upper bound is a full battery."""
    return param(0.85, min=0.05, max=1.0, help=help)


def couplings(default: str, *, help: str) -> Any:
    """How the NOD's neighbour couplings are chosen: ``hessian`` (derived from the
    mission cost, paper §VI) or ``tuned`` (the configured γ)."""
    return param(default, choices=("hessian", "tuned"), help=help)


def option_input(default: float, *, help: str) -> Any:
    """A live-tunable option input magnitude or cap (1/s), 0 to 100 (the bound of
    every NOD rate in :data:`~console.scenarios.config.NOD_RANGES`)."""
    return param(default, unit="1/s", min=0.0, max=100.0, tunable=True, help=help)


def first_event(default: float, *, help: str) -> Any:
    """When the first of a scripted series of events (intrusions, blooms, storms)
    happens (s after the start), 0 to 10⁶ s."""
    return param(default, unit="s", min=0.0, max=1e6, help=help)


def event_interval(default: float, *, help: str, min: float = 1.0) -> Any:
    """The mean time between two events of a scripted series (s), ``min`` to 10⁶ s."""
    return param(default, unit="s", min=min, max=1e6, help=help)
