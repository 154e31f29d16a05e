"""The scenario contract: one class per mission on this small base.

A scenario declares its options, the option structure (NOD parameters and comms), the
option inputs f_opt, the behaviours per option (A_c), the world rules, the operator
actions it accepts and its metrics. The runtime (:class:`console.runtime.Simulation`)
owns the fleet arrays and calls the hooks once per tick, in this order:

1. :meth:`Scenario.world_update` — world rules (move intruders, grow blooms, score).
2. comms — :meth:`Scenario.message_extras` adds scenario fields to each broadcast.
3. agents — :meth:`Scenario.available_options`, :meth:`Scenario.inputs` (b = f_opt),
   NOD, the strongest option, :meth:`Scenario.configure_helm`, the IvP helm.
4. vehicles — the backend moves (or commands) the boats.

Locality: :meth:`inputs` and :meth:`configure_helm` must compute agent i's values from
agent i's own rows of the fleet arrays, what agent i can sense of the world, and the
``contacts`` rows whose owner is i. ``check_scenario`` tests this.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from console.agents.comms import CommsConfig
from console.agents.contacts import Contacts
from console.agents.ivp import Behavior, HelmContext
from console.agents.nod import NODParams
from console.commands import Command, CommandError

if TYPE_CHECKING:
    from console.runtime import Simulation


@dataclass(frozen=True)
class VehicleSpec:
    """One CBPA agent's vehicle at the start of a run.

    Attributes:
        name: unique display name ("abe", "ben", …).
        model: dynamics model name (``heron``, ``sr_surveyor``, ``wamv``).
        x: start position east (m).
        y: start position north (m).
        heading: start heading, nautical degrees.
        battery: start battery, fraction remaining (0..1].
    """

    name: str
    model: str
    x: float
    y: float
    heading: float = 0.0
    battery: float = 1.0


VEHICLE_NAMES = (
    "abe", "ben", "cal", "deb", "eve", "fin", "gus", "hal", "ike", "jim", "kay", "lou",
    "max", "ned", "oak", "pip", "quy", "rex", "sam", "tom", "ula", "val", "wes", "xia",
    "yin", "zed",
)


def disc(x: float, y: float, r: float, n: int = 24) -> list[list[float]]:
    """A polygon approximating a disc for :meth:`Scenario.render` (m), ``n`` vertices."""
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return [[round(x + r * math.sin(a), 2), round(y + r * math.cos(a), 2)] for a in th]


def vehicle_name(i: int) -> str:
    """A short unique name for vehicle i (MOOS-IvP style three-letter names)."""
    base = VEHICLE_NAMES[i % len(VEHICLE_NAMES)]
    return base if i < len(VEHICLE_NAMES) else f"{base}{i // len(VEHICLE_NAMES)}"


class Scenario(ABC):
    """Base class of a mission. Subclasses set the class variables and hooks.

    Class variables:
        name: the name it is loaded by (``cbpa run NAME``).
        title: a human title for the console.
        Config: the frozen configuration dataclass (fields made with ``param``).
        options: option names, in the order of the opinion vector.
        option_colors: one CSS hex colour per option, for the console and plots.
        actions: operator actions accepted, by command kind (``add_intruder``,
            ``signal``), used by the console to show or hide controls.
        signals: signal names accepted by :meth:`handle` (``migrate``).
    """

    name: ClassVar[str]
    title: ClassVar[str] = ""
    Config: ClassVar[type]
    options: ClassVar[tuple[str, ...]]
    option_colors: ClassVar[tuple[str, ...]] = ("#1f77b4", "#ff7f0e", "#d62728", "#2ca02c")
    actions: ClassVar[tuple[str, ...]] = ()
    signals: ClassVar[tuple[str, ...]] = ()

    def __init__(self, config: Any | None = None) -> None:
        self.config = self.Config() if config is None else config
        if not isinstance(self.config, self.Config):
            raise TypeError(f"{self.name} needs a {self.Config.__name__}")

    @property
    def n_options(self) -> int:
        """N_o."""
        return len(self.options)

    # -- structure ------------------------------------------------------------------------

    @abstractmethod
    def vehicles(self, rng: np.random.Generator) -> list[VehicleSpec]:
        """The CBPA agents and their start states (drawn from ``rng`` if random)."""

    @abstractmethod
    def nod_params(self) -> NODParams:
        """The option structure: fleet-wide default NOD parameters."""

    def comms_config(self) -> CommsConfig:
        """The comms model's parameters (uFldNodeComms defaults unless overridden)."""
        return CommsConfig()

    def decision_threshold(self) -> float:
        """Below this strongest opinion an agent is undecided and keeps its option."""
        return 0.0

    @abstractmethod
    def behaviors(self) -> tuple[list[Behavior], np.ndarray]:
        """Fresh behaviour objects and A_c (N_o × N_b, 0/1) mapping options to them."""

    def initial_opinions(self, n_agents: int, rng: np.random.Generator) -> np.ndarray:
        """Opinions at t = 0 (N, N_o): small seeded noise that breaks symmetry."""
        Z = rng.normal(0.0, 0.01, size=(n_agents, self.n_options))
        return Z - Z.mean(axis=1, keepdims=True)

    # -- per-run state ----------------------------------------------------------------------

    def reset(self, sim: Simulation, rng: np.random.Generator) -> None:
        """Build the world for a new run (called after the fleet exists)."""
        self.rng = rng

    def world_update(self, sim: Simulation, dt: float) -> None:
        """Step 1 of the tick: world rules, from the true state of everything."""

    def message_extras(self, sim: Simulation) -> dict[str, np.ndarray]:
        """Scenario fields each agent broadcasts this tick, each (N, ...)."""
        return {}

    def available_options(self, sim: Simulation) -> np.ndarray:
        """Which options each agent may hold now, (N, N_o) bool (all by default).

        An unavailable option's opinion is held at 0 and the others' dynamics run on
        the remaining options (e.g. HVU intercept exists only while intruders are known).
        """
        return np.ones((sim.n_agents, self.n_options), dtype=bool)

    @abstractmethod
    def inputs(self, sim: Simulation, contacts: Contacts) -> np.ndarray:
        """Step 3: option inputs b = f_opt (N, N_o) in 1/s, from local information."""

    def configure_helm(self, sim: Simulation, ctx: HelmContext) -> None:
        """Step 3: set behaviour targets for this tick from ``ctx`` (own rows + contacts)."""

    def handle(self, sim: Simulation, command: Command) -> None:
        """Carry out a scenario action (AddIntruder, Signal, …) or refuse it.

        Raises:
            CommandError: the action is not one this scenario accepts, or is invalid.
        """
        raise CommandError(f"scenario {self.name} does not accept {command.kind}")

    def set_config(self, config: Any) -> None:
        """Apply a new (validated) config while running; tunable fields only change."""
        self.config = config

    # -- outputs ---------------------------------------------------------------------------

    def metrics(self, sim: Simulation) -> dict[str, Any]:
        """The mission's metrics so far, as JSON-able values."""
        return {}

    def summary(self, metrics: dict[str, Any]) -> str:
        """The run's headline results in one line for a terminal, from :meth:`metrics`'s
        document ('' when there is nothing beyond the census to say)."""
        return ""

    def render(self, sim: Simulation) -> dict[str, Any]:
        """What to draw besides the fleet, as plain JSON-able data.

        Keys used by the console:

        * ``regions``: list of {name, points [[x, y], …], color, fill, optional label};
        * ``objects``: list of {name, kind, x, y, heading, color, optional label}; kinds
          ``boat``, ``intruder`` and ``hvu`` are drawn as hulls, others as markers;
        * ``lines``: list of {name, points, color};
        * ``bounds``: [xmin, ymin, xmax, ymax];
        * ``vehicle_notes``: {vehicle name: short text shown after its map label};
        * ``hud``: heads-up values (scalars, lists, or dicts of scalars).

        A ``label`` is the map text when it is not the name ('' for none).
        """
        return {}

    def finished(self, sim: Simulation) -> bool:
        """True when the mission is over (a game's clock ran out)."""
        return False
