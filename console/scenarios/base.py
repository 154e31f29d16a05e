"""The scenario contract: one class per mission on this small base.

A scenario declares its options, the option structure (NOD parameters and comms), the
option inputs f_opt, the behaviors per option (A_c), the world rules, the operator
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
import typing
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Generic, TypeVar

import numpy as np

from console.agents.comms import CommsConfig
from console.agents.contacts import Contacts
from console.agents.ivp import Behavior, HelmContext
from console.agents.nod import NODParams
from console.commands import Command, CommandError, ShowLayer

if TYPE_CHECKING:
    from console.messages import RenderData
    from console.runtime import Simulation

C = TypeVar("C")
"""A scenario's configuration dataclass."""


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


class Scenario(ABC, Generic[C]):
    """Base class of a mission, generic in its configuration dataclass ``C``.

    Subclasses set the class variables and the hooks: the abstract ones, and any of the
    optional ones whose default does not fit (:meth:`render`, :meth:`mission_duration`,
    :meth:`plots`, :meth:`intruders_out`, :meth:`origin`, :meth:`handle`, …). Each
    optional hook's docstring has an example.

    Class variables:
        name: the name it is loaded by (``cbpa run NAME``).
        title: a human title for the console.
        Config: the frozen configuration dataclass (fields made with ``param``); taken
            from the generic argument, so ``class S(Scenario[SConfig])`` sets it.
        options: option names, in the order of the opinion vector.
        option_colors: one CSS hex colour per option, for the console and plots.
        actions: operator actions accepted, by command kind (``add_intruder``,
            ``signal``), used by the console to show or hide controls.
        signals: signal names accepted by :meth:`handle` (``migrate``).
        layers: optional render layers a client may switch on with the ``show_layer``
            command (costly data such as belief grids); ``()`` for none.
        legend_markers: (label, CSS hex colour) of each kind of map object the
            console's legend explains, e.g. ``(("intruder (detected)", "#7a0177"),)``;
            keep their hues off the option colours.
        coupling_fields: Config fields that shape the coupling matrices of
            :meth:`nod_params` (``NODParams.self_coupling`` / ``neighbour_coupling``); a
            live ``set_scenario`` of one rebuilds the matrices the model integrates.
            ``()`` for a scenario on the homogeneous α…δ (tuned with ``set_nod``).
    """

    name: ClassVar[str]
    title: ClassVar[str] = ""
    Config: ClassVar[type[Any]]
    options: ClassVar[tuple[str, ...]]
    option_colors: ClassVar[tuple[str, ...]] = ("#1f77b4", "#ff7f0e", "#d62728", "#2ca02c")
    actions: ClassVar[tuple[str, ...]] = ()
    signals: ClassVar[tuple[str, ...]] = ()
    layers: ClassVar[tuple[str, ...]] = ()
    legend_markers: ClassVar[tuple[tuple[str, str], ...]] = ()
    coupling_fields: ClassVar[tuple[str, ...]] = ()

    config: C

    def __init_subclass__(cls, **kwargs: Any) -> None:
        """Set :attr:`Config` from the class's ``Scenario[SConfig]`` base."""
        super().__init_subclass__(**kwargs)
        for base in cls.__dict__.get("__orig_bases__", ()):
            if typing.get_origin(base) is Scenario:
                (config_class,) = typing.get_args(base)
                if isinstance(config_class, type):
                    cls.Config = config_class

    def __init__(self, config: C | None = None) -> None:
        self.config = self.Config() if config is None else config
        if not isinstance(self.config, self.Config):
            raise TypeError(f"{self.name} needs a {self.Config.__name__}")
        self.layers_shown: frozenset[str] = frozenset()
        """The :attr:`layers` switched on (:meth:`show_layer`)."""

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
        """Fresh behavior objects and A_c (N_o × N_b, 0/1) mapping options to them."""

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
        """Step 3: set behavior targets for this tick from ``ctx`` (own rows + contacts)."""

    def handle(self, sim: Simulation, command: Command) -> None:
        """Carry out a scenario action (AddIntruder, Signal, …) or refuse it.

        The base carries out ``show_layer`` (:meth:`show_layer`) and refuses the rest; an
        override hands the commands it does not know to ``super().handle``.

        Example::

            def handle(self, sim, command):
                if not isinstance(command, Signal):
                    return super().handle(sim, command)
                ...

        Raises:
            CommandError: the action is not one this scenario accepts, or is invalid.
        """
        if isinstance(command, ShowLayer):
            self.show_layer(command.name, command.on)
            return
        raise CommandError(f"scenario {self.name} does not accept {command.kind}")

    def show_layer(self, name: str, on: bool) -> None:
        """Switch one of :attr:`layers` on or off; :meth:`render` reads
        :attr:`layers_shown`. Changes what is drawn, never the model.

        Example (``layers = ("belief",)``)::

            def render(self, sim):
                out = {...}
                if "belief" in self.layers_shown:
                    out["belief"] = {...}
                return out

        Raises:
            CommandError: ``name`` is not one of :attr:`layers`.
        """
        if name not in self.layers:
            known = ", ".join(self.layers) or "none"
            raise CommandError(f"scenario {self.name} has no layer {name!r}; layers: {known}")
        self.layers_shown = (self.layers_shown | {name}) if on else (self.layers_shown - {name})

    def set_config(self, config: Any) -> None:
        """Apply a new (validated) config while running; tunable fields only change."""
        self.config = config

    def unread_fields(self) -> dict[str, str]:
        """Tunable config fields the current config does not read, each with why, so that
        a live change of one would do nothing: the runtime refuses it (naming the
        reason) and the console shows no control for it. Empty by default.

        Example::

            def unread_fields(self) -> dict[str, str]:
                if self.config.couplings == "hessian":
                    return {"gamma": "the Hessian derives it (couplings = hessian)"}
                return {}
        """
        return {}

    # -- outputs ---------------------------------------------------------------------------

    def metrics(self, sim: Simulation) -> dict[str, Any]:
        """The mission's metrics so far, as JSON-able values."""
        return {}

    def summary(self, metrics: dict[str, Any]) -> str:
        """The run's headline results in one line for a terminal, from :meth:`metrics`'s
        document ('' when there is nothing beyond the census to say)."""
        return ""

    def render(self, sim: Simulation) -> RenderData:
        """What to draw besides the fleet, as plain JSON-able data: a
        :class:`console.messages.RenderData` (regions, objects, lines, bounds,
        vehicle_notes, hud; every key optional; see its field docstrings).

        Example::

            def render(self, sim):
                return {"regions": [{"name": "station", "color": "#2b8cbe", "fill": True,
                                     "points": [[0, 0], [10, 0], [10, 10], [0, 10]]}],
                        "bounds": [-50.0, -50.0, 50.0, 50.0]}
        """
        return {}

    def mission_duration(self) -> float | None:
        """How long the mission runs (s) when no duration is asked for (``cbpa run``
        without ``--duration``); None: the registry's ``ScenarioSpec.default_duration``.

        Example (a config with a ``duration`` field)::

            def mission_duration(self) -> float | None:
                return self.config.duration
        """
        return None

    def plots(self, sim: Simulation, outdir: Path) -> list[Path]:
        """Write the mission's figures of a finished run into ``outdir`` (``cbpa run
        --plots DIR``); the files written. A scenario with figures lists ``"plots"`` in
        its registry spec's capabilities.

        Example::

            def plots(self, sim, outdir):
                outdir.mkdir(parents=True, exist_ok=True)
                path = outdir / "census.md"
                path.write_text(str(sim.fleet_count()))
                return [path]
        """
        return []

    def intruders_out(self) -> int | None:
        """How many intruders are out now (the server caps them); None: the server counts
        the ``add_intruder`` commands of the run instead.

        Example::

            def intruders_out(self) -> int | None:
                return len(self.intruders)
        """
        return None

    def origin(self) -> tuple[float, float] | None:
        """The geodetic origin (latitude, longitude in degrees) of the local frame, for
        MAVLink vehicles, the map's latitude/longitude and a background image; None:
        ``console.agents.geodesy.DEFAULT_ORIGIN``.

        Example::

            def origin(self) -> tuple[float, float] | None:
                return (42.3580, -71.0870)
        """
        return None

    def finished(self, sim: Simulation) -> bool:
        """True when the mission is over (a game's clock ran out)."""
        return False
