"""The operator command vocabulary, shared by the viser UI, the REST API and replay.

Every operator action is one of these frozen dataclasses. They enter one queue, take
effect at the next tick boundary (:meth:`console.runtime.Simulation.apply`), are logged
with their sim time and recorded, so a recorded run replays exactly. Each command has a
``kind`` string; :func:`command_from_dict` and :func:`command_to_dict` convert to and
from plain JSON-able dicts.

Clock commands (pause, resume, step, warp, reset) are carried out by whoever owns the
clock (the server's run loop); the simulation logs them but they change no model state.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar


class CommandError(ValueError):
    """A command was refused; nothing was changed."""


def _finite(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise CommandError(f"{name}: expected a number, got {v!r}")
    if not math.isfinite(v):
        raise CommandError(f"{name}: must be finite, got {v!r}")
    return float(v)


@dataclass(frozen=True)
class Command:
    """Base of all operator commands."""

    kind: ClassVar[str] = "command"
    clock: ClassVar[bool] = False  # carried out by the clock owner, not the model


@dataclass(frozen=True)
class AddIntruder(Command):
    """Drop an intruder at (x, y) m, heading in nautical degrees, speed in m/s."""

    kind: ClassVar[str] = "add_intruder"
    x: float = 0.0
    y: float = 0.0
    heading: float = 0.0
    speed: float = 1.0
    name: str | None = None

    def __post_init__(self) -> None:
        for n in ("x", "y", "heading", "speed"):
            _finite(n, getattr(self, n))
        if not 0 <= self.speed <= 10:
            raise CommandError(f"speed: must be within 0..10 m/s, got {self.speed}")


@dataclass(frozen=True)
class Signal(Command):
    """A named scenario signal (e.g. ``migrate``), to one agent or (None) the first."""

    kind: ClassVar[str] = "signal"
    name: str = "migrate"
    agent: int | None = None


@dataclass(frozen=True)
class SetNOD(Command):
    """Set opinion-dynamics parameters for some agents (None = the whole fleet).

    ``values`` keys: d, u, alpha, beta, gamma, delta, tau_u, u_min, u_max, u_th, n_hill,
    dynamic_attention (bool), threshold.
    """

    kind: ClassVar[str] = "set_nod"
    values: dict[str, Any] = field(default_factory=dict)
    agents: tuple[int, ...] | None = None


@dataclass(frozen=True)
class SetScenario(Command):
    """Set tunable scenario parameters (input gains η…, speeds…) by key."""

    kind: ClassVar[str] = "set_scenario"
    values: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class SetComms(Command):
    """Set comms parameters: comm_range, critical_range, drop_probability, staleness_s."""

    kind: ClassVar[str] = "set_comms"
    values: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ResetDefaults(Command):
    """Put every tunable parameter (NOD, scenario, comms) back to its default."""

    kind: ClassVar[str] = "reset_defaults"


@dataclass(frozen=True)
class CutComms(Command):
    """Cut one vehicle's radio: it neither sends nor receives."""

    kind: ClassVar[str] = "cut_comms"
    agent: int = 0


@dataclass(frozen=True)
class RestoreComms(Command):
    """Restore one vehicle's radio."""

    kind: ClassVar[str] = "restore_comms"
    agent: int = 0


@dataclass(frozen=True)
class Hold(Command):
    """HOLD (stop in place) one vehicle, or the whole fleet when agent is None."""

    kind: ClassVar[str] = "hold"
    agent: int | None = None
    on: bool = True


@dataclass(frozen=True)
class Pause(Command):
    """Stop the clock."""

    kind: ClassVar[str] = "pause"
    clock: ClassVar[bool] = True


@dataclass(frozen=True)
class Resume(Command):
    """Start the clock again."""

    kind: ClassVar[str] = "resume"
    clock: ClassVar[bool] = True


@dataclass(frozen=True)
class Step(Command):
    """Advance a paused clock by ``ticks`` ticks."""

    kind: ClassVar[str] = "step"
    clock: ClassVar[bool] = True
    ticks: int = 1

    def __post_init__(self) -> None:
        if isinstance(self.ticks, bool) or not isinstance(self.ticks, int) or not (
            1 <= self.ticks <= 10_000
        ):
            raise CommandError(f"ticks: must be an integer in 1..10000, got {self.ticks!r}")


@dataclass(frozen=True)
class Warp(Command):
    """Run the clock at ``factor`` × real time (1 to 50)."""

    kind: ClassVar[str] = "warp"
    clock: ClassVar[bool] = True
    factor: float = 1.0

    def __post_init__(self) -> None:
        f = _finite("factor", self.factor)
        if not 1.0 <= f <= 50.0:
            raise CommandError(f"factor: must be within 1..50, got {self.factor}")


@dataclass(frozen=True)
class Reset(Command):
    """Restart the run with a seed, optionally on another scenario."""

    kind: ClassVar[str] = "reset"
    clock: ClassVar[bool] = True
    seed: int = 0
    scenario: str | None = None

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise CommandError(f"seed: must be a non-negative integer, got {self.seed!r}")


COMMANDS: dict[str, type[Command]] = {
    c.kind: c
    for c in (AddIntruder, Signal, SetNOD, SetScenario, SetComms, ResetDefaults, CutComms,
              RestoreComms, Hold, Pause, Resume, Step, Warp, Reset)
}


def command_to_dict(cmd: Command) -> dict[str, Any]:
    """``{"kind": ..., **fields}`` with tuples as lists."""
    out: dict[str, Any] = {"kind": cmd.kind}
    for f in dataclasses.fields(cmd):
        v = getattr(cmd, f.name)
        out[f.name] = list(v) if isinstance(v, tuple) else v
    return out


def command_from_dict(data: dict[str, Any]) -> Command:
    """The command a dict describes; :class:`CommandError` if it is not one."""
    if not isinstance(data, dict):
        raise CommandError(f"a command must be an object, got {type(data).__name__}")
    kind = data.get("kind")
    cls = COMMANDS.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise CommandError(f"unknown command kind {kind!r}; known: {', '.join(COMMANDS)}")
    names = {f.name for f in dataclasses.fields(cls)}
    extra = sorted(set(data) - names - {"kind"})
    if extra:
        raise CommandError(f"{kind}: unknown field {extra[0]!r}")
    kw = {k: v for k, v in data.items() if k != "kind"}
    if "agents" in kw and kw["agents"] is not None:
        kw["agents"] = tuple(kw["agents"])
    try:
        return cls(**kw)
    except TypeError as exc:
        raise CommandError(f"{kind}: {exc}") from None
