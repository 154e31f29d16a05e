"""The operator command vocabulary, shared by the viser UI, the REST API and replay.

Every operator action is one of these frozen dataclasses. They enter one queue, take
effect at the next tick boundary (:meth:`console.runtime.Simulation.apply`), are logged
with their sim time and recorded, so a recorded run replays exactly. Each command has a
``kind`` string; :func:`command_from_dict` and :func:`command_to_dict` convert to and
from plain JSON-able dicts.

Every command validates itself when it is built, whoever builds it (the UI, the REST
API, ``/api/commands``, replay): strings must be valid text (no lone surrogates, no
control characters) of bounded length, numbers finite and within the bounds below, a
seed a 63-bit unsigned integer. The REST API's request models use the same constants,
so both edges refuse the same inputs. A refused command raises :class:`CommandError`
and nothing changes.

Clock commands (pause, resume, step, warp, reset) are carried out by whoever owns the
clock (the server's run loop); the simulation logs them but they change no model state.
"""

from __future__ import annotations

import dataclasses
import math
import unicodedata
from dataclasses import dataclass, field
from typing import Any, ClassVar

NAME_MAX = 40
"""Longest name (characters): intruders, signals, scenarios, vehicles."""
KEY_MAX = 64
"""Longest parameter key (characters)."""
TEXT_MAX = 200
"""Longest free-form string value inside parameter values (characters)."""
SEED_MAX = 2**63 - 1
"""Largest seed: seeds are integers in 0..2^63 − 1."""
COORD_MAX_M = 1e6
"""Largest |x| or |y| of a dropped intruder (m)."""
HEADING_MIN_DEG, HEADING_MAX_DEG = -360.0, 720.0
"""Accepted intruder headings (nautical degrees), normalised to [0, 360)."""
SPEED_MAX_MPS = 10.0
"""Fastest dropped intruder (m/s)."""
INTRUDER_HEADING_DEG = 180.0
"""Heading of a dropped intruder when none is given (nautical degrees: due south), in the
command, the REST API and the console's slider alike."""
STEP_TICKS_MAX = 10_000
"""Most ticks one step command may ask for."""
WARP_MIN, WARP_MAX = 1.0, 50.0
"""Time warp bounds (× real time)."""
VEHICLE_INDEX_MAX = 100_000
"""Largest vehicle index a command may name (the simulation checks the real count)."""
AGENTS_MAX = 1_000
"""Most vehicles one set_nod may list."""
VALUES_MAX = 64
"""Most keys in one values object."""
LIST_MAX = 256
"""Longest list inside parameter values."""
DEPTH_MAX = 4
"""Deepest nesting of lists and objects inside parameter values."""
NUMBER_MAX = 1e12
"""Largest |number| inside free-form parameter values (the model checks tighter bounds)."""
COMMS_LIMITS: dict[str, tuple[float, float]] = {
    "comm_range": (0.0, 10_000.0),        # m, as the scenario files allow
    "critical_range": (0.0, 10_000.0),    # m
    "drop_probability": (0.0, 1.0),
    "staleness_s": (1e-3, 3_600.0),       # s
    "latency_ticks": (0, 1_000),          # ticks (an integer)
}
"""Live comms parameters and their bounds (units in the comments)."""

_BIDI_CONTROLS = frozenset("\u202a\u202b\u202c\u202d\u202e\u2066\u2067\u2068\u2069")


class CommandError(ValueError):
    """A command was refused; nothing was changed."""


class RateLimitError(CommandError):
    """A command was refused because too many of its kind came too fast; nothing was
    changed. ``retry_after_s``: seconds until one more would be accepted."""

    def __init__(self, message: str, retry_after_s: float) -> None:
        super().__init__(message)
        self.retry_after_s = float(retry_after_s)


def show(v: Any, limit: int = 60) -> str:
    """``repr(v)`` cut to ``limit`` characters: safe to put in an error message (the
    repr escapes lone surrogates and control characters)."""
    text = repr(v)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def text_problem(v: str, max_len: int) -> str | None:
    """Why ``v`` is not acceptable text, or None when it is.

    Acceptable: at most ``max_len`` characters, encodable as UTF-8 (no lone surrogates),
    no control characters (C0, DEL, C1) and no bidirectional-override characters.
    """
    if len(v) > max_len:
        return f"must be at most {max_len} characters, got {len(v)}"
    for ch in v:
        cat = unicodedata.category(ch)
        if cat == "Cs":
            return f"must be valid text, got a lone surrogate U+{ord(ch):04X}"
        if cat == "Cc" or ch in _BIDI_CONTROLS:
            return f"must not contain control characters, got U+{ord(ch):04X}"
    return None


def check_text(name: str, v: Any, max_len: int = NAME_MAX) -> str:
    """``v`` if it is a string of valid, bounded text; :class:`CommandError` if not."""
    if not isinstance(v, str):
        raise CommandError(f"{name}: expected a string, got {show(v)}")
    problem = text_problem(v, max_len)
    if problem is not None:
        raise CommandError(f"{name}: {problem}")
    return v


def _finite(name: str, v: Any, lo: float = -math.inf, hi: float = math.inf) -> float:
    """``v`` as a float if it is a finite number within [lo, hi]."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise CommandError(f"{name}: expected a number, got {show(v)}")
    if isinstance(v, int) and abs(v) > 1e300:
        raise CommandError(f"{name}: must be finite, got an integer of {len(str(abs(v)))} "
                           "digits")
    f = float(v)
    if not math.isfinite(f):
        raise CommandError(f"{name}: must be finite, got {show(v)}")
    if not lo <= f <= hi:
        raise CommandError(f"{name}: must be within {lo:g}..{hi:g}, got {show(v)}")
    return f


def _integer(name: str, v: Any, lo: int, hi: int) -> int:
    """``v`` if it is an int (not a bool) within lo..hi."""
    if isinstance(v, bool) or not isinstance(v, int):
        raise CommandError(f"{name}: expected an integer, got {show(v)}")
    if not lo <= v <= hi:
        raise CommandError(f"{name}: must be an integer in {lo}..{hi}, got {show(v)}")
    return v


def check_vehicle_ref(name: str, v: Any) -> str | int:
    """A vehicle by index (an int in 0..VEHICLE_INDEX_MAX) or by name (text)."""
    if isinstance(v, str):
        return check_text(name, v)
    if isinstance(v, bool) or not isinstance(v, int):
        raise CommandError(f"{name}: expected a vehicle name or index, got {show(v)}")
    return _integer(name, v, 0, VEHICLE_INDEX_MAX)


def check_value(name: str, v: Any, depth: int = 0) -> None:
    """Refuse anything but bounded JSON data: finite numbers, valid text, short lists
    and objects with text keys, nested at most DEPTH_MAX deep."""
    if v is None or isinstance(v, bool):
        return
    if isinstance(v, int | float):
        _finite(name, v, -NUMBER_MAX, NUMBER_MAX)
    elif isinstance(v, str):
        check_text(name, v, TEXT_MAX)
    elif isinstance(v, list | tuple | dict):
        if depth >= DEPTH_MAX:
            raise CommandError(f"{name}: nested deeper than {DEPTH_MAX} levels")
        if isinstance(v, dict):
            _check_values_object(name, v, depth + 1)
        else:
            if len(v) > LIST_MAX:
                raise CommandError(f"{name}: at most {LIST_MAX} items, got {len(v)}")
            for i, x in enumerate(v):
                check_value(f"{name}[{i}]", x, depth + 1)
    else:
        raise CommandError(f"{name}: not a JSON value: {show(v)}")


def _check_values_object(name: str, values: Any, depth: int = 0, *,
                         non_empty: bool = False) -> None:
    if not isinstance(values, dict):
        raise CommandError(f"{name}: expected an object, got {show(values)}")
    if non_empty and not values:
        raise CommandError(f"{name}: give at least one parameter")
    if len(values) > VALUES_MAX:
        raise CommandError(f"{name}: at most {VALUES_MAX} keys, got {len(values)}")
    for k, x in values.items():
        check_text(f"{name} key", k, KEY_MAX)
        check_value(f"{name}.{k}", x, depth)


@dataclass(frozen=True)
class Command:
    """Base of all operator commands."""

    kind: ClassVar[str] = "command"
    clock: ClassVar[bool] = False  # carried out by the clock owner, not the model


@dataclass(frozen=True)
class _ValuesCommand(Command):
    """A command that sets parameters by key: ``values`` is a non-empty object of
    bounded JSON data (see :func:`check_value`); subclasses check the keys further."""

    values: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _check_values_object("values", self.values, non_empty=True)


@dataclass(frozen=True)
class _VehicleCommand(Command):
    """A command to one vehicle, by fleet index or name."""

    agent: int | str = 0

    def __post_init__(self) -> None:
        check_vehicle_ref("agent", self.agent)


@dataclass(frozen=True)
class AddIntruder(Command):
    """Drop an intruder at (x, y) m, heading in nautical degrees, speed in m/s.

    |x|, |y| ≤ COORD_MAX_M; heading within HEADING_MIN_DEG..HEADING_MAX_DEG, kept
    normalised to [0, 360); speed 0..SPEED_MAX_MPS; name optional text ≤ NAME_MAX.
    """

    kind: ClassVar[str] = "add_intruder"
    x: float = 0.0
    y: float = 0.0
    heading: float = INTRUDER_HEADING_DEG
    speed: float = 1.0
    name: str | None = None

    def __post_init__(self) -> None:
        _finite("x", self.x, -COORD_MAX_M, COORD_MAX_M)
        _finite("y", self.y, -COORD_MAX_M, COORD_MAX_M)
        h = _finite("heading", self.heading, HEADING_MIN_DEG, HEADING_MAX_DEG)
        object.__setattr__(self, "heading", h % 360.0)
        _finite("speed", self.speed, 0.0, SPEED_MAX_MPS)
        if self.name is not None:
            check_text("name", self.name)


@dataclass(frozen=True)
class Signal(Command):
    """A named scenario signal (e.g. ``migrate``), to one agent or (None) the first."""

    kind: ClassVar[str] = "signal"
    name: str = "migrate"
    agent: int | str | None = None

    def __post_init__(self) -> None:
        check_text("name", self.name)
        if self.agent is not None:
            check_vehicle_ref("agent", self.agent)


@dataclass(frozen=True)
class SetNOD(_ValuesCommand):
    """Set opinion-dynamics parameters for some agents (None = the whole fleet).

    ``values`` keys: d, u, alpha, beta, gamma, delta, tau_u, u_min, u_max, u_th, n_hill,
    dynamic_attention (bool), threshold; values are finite numbers or booleans (the
    simulation checks each key's own range).
    """

    kind: ClassVar[str] = "set_nod"
    agents: tuple[int | str, ...] | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        for k, v in self.values.items():
            if not isinstance(v, bool):
                _finite(f"values.{k}", v, -NUMBER_MAX, NUMBER_MAX)
        if self.agents is not None:
            if not isinstance(self.agents, tuple) or not 1 <= len(self.agents) <= AGENTS_MAX:
                raise CommandError(f"agents: 1..{AGENTS_MAX} vehicles, got {show(self.agents)}")
            for i, a in enumerate(self.agents):
                check_vehicle_ref(f"agents[{i}]", a)


@dataclass(frozen=True)
class SetScenario(_ValuesCommand):
    """Set tunable scenario parameters (input gains η…, speeds…) by key.

    Values are bounded JSON data (see :func:`check_value`); the scenario's Config checks
    each key's type and range.
    """

    kind: ClassVar[str] = "set_scenario"


@dataclass(frozen=True)
class SetComms(_ValuesCommand):
    """Set comms parameters within COMMS_LIMITS: comm_range and critical_range (m),
    drop_probability (0..1), staleness_s (s), latency_ticks (an integer)."""

    kind: ClassVar[str] = "set_comms"

    def __post_init__(self) -> None:
        super().__post_init__()
        for k, v in self.values.items():
            if k not in COMMS_LIMITS:
                raise CommandError(f"unknown comms parameter {show(k)}; known: "
                                   f"{', '.join(COMMS_LIMITS)}")
            lo, hi = COMMS_LIMITS[k]
            if isinstance(lo, int) and isinstance(hi, int):
                _integer(k, v, lo, hi)
            else:
                _finite(k, v, lo, hi)


@dataclass(frozen=True)
class ShowLayer(Command):
    """Switch one of the scenario's optional render layers (``Scenario.layers``, e.g.
    seek and sample's ``belief`` grids) on or off: it changes what is drawn and
    recorded as the world, never the model."""

    kind: ClassVar[str] = "show_layer"
    name: str = ""
    on: bool = True

    def __post_init__(self) -> None:
        check_text("name", self.name)
        if not isinstance(self.on, bool):
            raise CommandError(f"on: expected true or false, got {show(self.on)}")


@dataclass(frozen=True)
class ResetDefaults(Command):
    """Put every tunable parameter (NOD, scenario, comms) back to its default."""

    kind: ClassVar[str] = "reset_defaults"


@dataclass(frozen=True)
class CutComms(_VehicleCommand):
    """Cut one vehicle's radio: it neither sends nor receives."""

    kind: ClassVar[str] = "cut_comms"


@dataclass(frozen=True)
class RestoreComms(_VehicleCommand):
    """Restore one vehicle's radio."""

    kind: ClassVar[str] = "restore_comms"


@dataclass(frozen=True)
class Hold(Command):
    """HOLD (stop in place) one vehicle, or the whole fleet when agent is None."""

    kind: ClassVar[str] = "hold"
    agent: int | str | None = None
    on: bool = True

    def __post_init__(self) -> None:
        if self.agent is not None:
            check_vehicle_ref("agent", self.agent)
        if not isinstance(self.on, bool):
            raise CommandError(f"on: expected true or false, got {show(self.on)}")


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
    """Advance a paused clock by ``ticks`` ticks (1..STEP_TICKS_MAX)."""

    kind: ClassVar[str] = "step"
    clock: ClassVar[bool] = True
    ticks: int = 1

    def __post_init__(self) -> None:
        _integer("ticks", self.ticks, 1, STEP_TICKS_MAX)


@dataclass(frozen=True)
class Warp(Command):
    """Run the clock at ``factor`` × real time (WARP_MIN to WARP_MAX)."""

    kind: ClassVar[str] = "warp"
    clock: ClassVar[bool] = True
    factor: float = 1.0

    def __post_init__(self) -> None:
        _finite("factor", self.factor, WARP_MIN, WARP_MAX)


@dataclass(frozen=True)
class Reset(Command):
    """Restart the run with a seed (0..SEED_MAX), optionally on another scenario."""

    kind: ClassVar[str] = "reset"
    clock: ClassVar[bool] = True
    seed: int = 0
    scenario: str | None = None

    def __post_init__(self) -> None:
        _integer("seed", self.seed, 0, SEED_MAX)
        if self.scenario is not None:
            check_text("scenario", self.scenario)


COMMANDS: dict[str, type[Command]] = {
    c.kind: c
    for c in (AddIntruder, Signal, SetNOD, SetScenario, SetComms, ShowLayer, ResetDefaults,
              CutComms, RestoreComms, Hold, Pause, Resume, Step, Warp, Reset)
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
        raise CommandError(f"unknown command kind {show(kind)}; known: {', '.join(COMMANDS)}")
    names = {f.name for f in dataclasses.fields(cls)}
    extra = sorted(set(data) - names - {"kind"})
    if extra:
        raise CommandError(f"{kind}: unknown field {show(extra[0])}")
    kw = {k: v for k, v in data.items() if k != "kind"}
    if "agents" in kw and kw["agents"] is not None:
        if not isinstance(kw["agents"], list | tuple):
            raise CommandError(f"{kind}: agents: expected a list, got {show(kw['agents'])}")
        kw["agents"] = tuple(kw["agents"])
    try:
        return cls(**kw)
    except TypeError as exc:
        raise CommandError(f"{kind}: {exc}") from None
