"""The runtime: the tick of DESIGN.md §1 for any scenario, deterministic for a seed.

:class:`Simulation` owns the fleet's hot state as arrays (poses, opinions Z, attention u,
inputs b, options, desired heading and speed) and advances it one tick at a time:

1. ``scenario.world_update`` — world rules.
2. comms — every agent broadcasts its pose, opinion and option (plus scenario extras);
   the comms model decides who hears whom and fills each agent's inbox (``Contacts``).
3. agents — per agent, from its own rows and its inbox only: b_i = f_opt(…), an NOD
   step of z_i and u_i (neighbour opinions held at their received values), the
   strongest option → active behaviours (A_c) → IvP solve → desired heading and speed.
4. vehicles — the backend moves simulated boats or commands real ones.
5. observers — recorders and viewers see the finished tick.

It has no threads, clock or sockets: the server drives :meth:`Simulation.tick` from its
own loop, and operator commands are applied with :meth:`Simulation.apply` between ticks.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numba
import numpy as np

from console.agents.census import AgentCensus, agent_census
from console.agents.comms import CommsConfig, CommsModel, CommsState
from console.agents.contacts import Contacts, _opinion_sums
from console.agents.dynamics import FleetDynamics, FleetState, get_model
from console.agents.ivp import HelmContext, IvPDomain
from console.agents.ivp.helm import Helm, HelmResult
from console.agents.nod import (
    _P_ROWS,
    AgentParams,
    _checked_pairs,
    _step,
    _strongest,
    strongest_option,
)
from console.commands import (
    Command,
    CommandError,
    CutComms,
    Hold,
    ResetDefaults,
    RestoreComms,
    SetComms,
    SetNOD,
    SetScenario,
    command_to_dict,
)
from console.messages import Snapshot, VehicleRow, to_wire
from console.scenarios import config as cfg
from console.scenarios.base import Scenario

MODEL_VERSION = 5
"""The version of the tick's numerics. A recording re-runs to the bit (``cbpa replay
--verify``) only on the model version that made it. 1: numpy NOD and dynamics (cbpa
0.1.0 before the compiled kernels); 2: the compiled NOD step and fleet dynamics; 3: the
compiled comms exchange (message drops are drawn in (receiver, sender) order) and helm
argmax (an agent without a grid term takes its best course and best speed exactly); 4:
the CTF team reads its attack count off plateaus measured with the carrier's input (a
game with a grab decides otherwise from then on), and seek-and-sample's f_sample is the
fleet's total effort with deadlines and a sampler's team guess an order of precedence;
5: the rule-based CTF opponent's attack (rush together against the guards that can be
ready, wait behind the line otherwise, the carrier's lane home): every game against it
decides otherwise."""


_NOD_LIMITS: dict[str, tuple[float, float]] = {
    key: (r.min, r.max) for key, r in cfg.NOD_RANGES.items()}
"""What ``SetNOD`` accepts for each key (``console.scenarios.config.NOD_RANGES``)."""
HOMOGENEOUS_COUPLINGS = ("alpha", "beta", "gamma", "delta")
"""The homogeneous couplings, which option-pair matrices replace (``AgentParams.pairs``)."""


@dataclasses.dataclass(frozen=True, slots=True)
class VehicleLink:
    """What a vehicle backend reports of a boat it reaches over a link (``sim.links``)."""

    source: str
    """The link's kind (``mavlink``)."""
    mode: str | None
    """The autopilot's mode in its last HEARTBEAT (``GUIDED``, ``HOLD``…); None until
    heard."""
    override: bool
    """Someone else took the boat (failsafe, RC, another ground station)."""
    last_heard: float | None
    """Wall seconds since the last HEARTBEAT; None if never heard."""


class VehicleBackend(Protocol):
    """Moves or commands the vehicles (step 4 of the tick).

    ``step`` reads ``sim.desired_heading`` / ``sim.desired_speed`` and ``sim.enabled``
    (the tick's own reading of it: ``sim.step_enabled``)
    and updates ``sim.state`` (pose, speed, battery) and ``sim.link_up`` in place, and,
    for a boat reached over a link, ``sim.links[i]`` (a :class:`VehicleLink`).
    A simulated fleet integrates USV dynamics; a MAVLink fleet sends the targets and
    copies in its latest telemetry.
    """

    def step(self, sim: Simulation, dt: float) -> None:
        """Advance (or command) every vehicle by dt seconds."""
        ...


class SimulatedBackend:
    """In-process USV dynamics for every vehicle (the default backend)."""

    def __init__(self, dynamics: FleetDynamics) -> None:
        self.dynamics = dynamics

    def step(self, sim: Simulation, dt: float) -> None:
        """Integrate the boats' dynamics toward the helm's desired values."""
        self.dynamics.step(sim.state, sim.desired_heading, sim.desired_speed, dt,
                           enabled=sim.step_enabled)


Observer = Callable[["Simulation"], None]


class Simulation:
    """A fleet of CBPA agents in a scenario's world.

    Args:
        scenario: the mission (its config is used as given).
        seed: seeds every random draw of the run (world, comms, agents).
        dt: tick length (s).
        nod_substeps: NOD integration steps per tick (RK4 each).
        helm_hz: how often the IvP helm decides (Hz); MOOS-IvP helms run at 4 Hz. The
            helm runs at the first tick at or after each multiple of 1 / helm_hz seconds
            (every tick if that is shorter than dt; 4 Hz at dt = 0.1 s is the ticks at
            0, 0.3, 0.5, 0.8, 1.0 … s, four a second) and the
            vehicles track its last desired heading and speed in between.
        backend_factory: builds the vehicle backend for this fleet; simulated by
            default. Called at every reset with the simulation.
    """

    def __init__(
        self,
        scenario: Scenario,
        seed: int = 0,
        *,
        dt: float = 0.1,
        nod_substeps: int = 1,
        helm_hz: float = 4.0,
        backend_factory: Callable[[Simulation], VehicleBackend] | None = None,
    ) -> None:
        if not (math.isfinite(dt) and 0 < dt <= 1.0):
            raise ValueError(f"dt must be within (0, 1] s, got {dt}")
        if int(nod_substeps) != nod_substeps or nod_substeps < 1:
            raise ValueError(f"nod_substeps must be a positive integer, got {nod_substeps}")
        self.scenario = scenario
        self.dt = float(dt)
        self.nod_substeps = int(nod_substeps)
        if not (math.isfinite(helm_hz) and helm_hz > 0):
            raise ValueError(f"helm_hz must be > 0, got {helm_hz}")
        self.helm_period = 1.0 / helm_hz
        self.backend_factory = backend_factory
        self.observers: list[Observer] = []
        self.default_scenario_config = scenario.config
        self.reset(seed)

    # -- setup -------------------------------------------------------------------------------

    def reset(self, seed: int | None = None) -> None:
        """Start the run again from t = 0 with ``seed`` (or the current seed)."""
        if seed is not None:
            if isinstance(seed, bool) or int(seed) != seed or seed < 0:
                raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
            self.seed = int(seed)
        streams = np.random.SeedSequence(self.seed).spawn(3)
        self.rng_world, self.rng_comms, self.rng_agents = (
            np.random.default_rng(s) for s in streams)
        sc = self.scenario
        specs = sc.vehicles(self.rng_world)
        if not specs:
            raise ValueError(f"scenario {sc.name} produced no vehicles")
        names = [s.name for s in specs]
        if len(set(names)) != len(names):
            raise ValueError(f"scenario {sc.name} has duplicate vehicle names")
        self.specs = specs
        self.names: list[str] = names
        self.n_agents = n = len(specs)
        self.n_options = sc.n_options
        self.models = [get_model(s.model) for s in specs]
        self.dynamics = FleetDynamics(self.models)
        self.state = FleetState.at(
            np.array([[s.x, s.y] for s in specs], dtype=float),
            np.array([s.heading for s in specs], dtype=float),
            battery=np.array([s.battery for s in specs], dtype=float),
        )
        self.speed_max = np.array([m.max_speed for m in self.models], dtype=float)
        self.default_params = AgentParams.from_nod(sc.nod_params(), n,
                                                   sc.decision_threshold())
        self.params = self.default_params.copy()
        self.default_comms = sc.comms_config()
        self.comms = CommsModel(n, self.default_comms, self.dt)
        behaviors, A_c = sc.behaviors()
        self.behaviors = behaviors
        for b in behaviors:
            b.reset(n)
        self.domain = IvPDomain()
        self.helm = Helm(self.domain, behaviors, np.asarray(A_c))
        self.Z = np.asarray(sc.initial_opinions(n, self.rng_agents), dtype=float)
        if self.Z.shape != (n, self.n_options):
            raise ValueError(f"initial opinions must be ({n}, {self.n_options})")
        self.u = self.params.u_static.copy()
        self._self_weight = np.ones(n)
        """ā_ii² = 1 for every agent (an agent attends to its own opinion strength)."""
        self.b = np.zeros((n, self.n_options))
        self.available = np.ones((n, self.n_options), dtype=bool)
        self.option = strongest_option(self.Z).option
        self.undecided = np.ones(n, dtype=bool)
        self.option_switches = np.zeros(n, dtype=np.int64)
        self.desired_heading = self.state.heading.copy()
        self.desired_speed = np.zeros(n)
        self.helm_speed = np.zeros(n)
        """The helm's desired speed at its last decision (m/s), (N,); ``desired_speed`` is
        it with held and flat boats at 0."""
        self.link_up = np.ones(n, dtype=bool)
        self.links: list[VehicleLink | None] = [None] * n
        """Per vehicle: its link as the backend last reported it (None: simulated)."""
        self.radio_cut = np.zeros(n, dtype=bool)
        self.held = np.zeros(n, dtype=bool)
        self.step_enabled = self.enabled
        """:attr:`enabled` as this tick read it before the vehicle step, which moves
        these vehicles ((N,) bool; the backend reads it rather than compute it again)."""
        self.tick_count = 0
        self.t = 0.0
        self.events: list[dict[str, Any]] = []
        self.faults: dict[str, int] = {"nonfinite_inputs": 0}
        self.comms_state: CommsState | None = None
        self.contacts: Contacts = Contacts.empty(n, self.n_options)
        self.helm_result: HelmResult | None = None
        self.next_helm_t = 0.0
        self.helm_ctx: HelmContext | None = None
        sc.reset(self, self.rng_world)
        self.backend: VehicleBackend = (
            self.backend_factory(self) if self.backend_factory is not None
            else SimulatedBackend(self.dynamics))

    # -- properties -------------------------------------------------------------------------

    @property
    def position(self) -> np.ndarray:
        """True positions (N, 2) m."""
        return self.state.rows[:2].T.copy()

    @property
    def enabled(self) -> np.ndarray:
        """Vehicles that may move: not held and with battery left, (N,) bool."""
        return ~self.held & (self.state.battery > 0)

    def index_of(self, name_or_index: str | int) -> int:
        """Agent index by name or index; :class:`CommandError` if unknown."""
        if isinstance(name_or_index, bool):
            raise CommandError(f"unknown vehicle {name_or_index!r}")
        if isinstance(name_or_index, int | np.integer):
            if 0 <= int(name_or_index) < self.n_agents:
                return int(name_or_index)
        elif name_or_index in self.names:
            return self.names.index(name_or_index)
        raise CommandError(
            f"unknown vehicle {name_or_index!r}; vehicles: {', '.join(self.names)}")

    # -- the tick ---------------------------------------------------------------------------

    def tick(self) -> None:
        """Advance the whole fleet by one tick of dt seconds."""
        sc, n, dt = self.scenario, self.n_agents, self.dt
        sc.world_update(self, dt)

        # The comms model copies what it is sent: views of the state will do.
        rows = self.state.rows
        messages: dict[str, np.ndarray] = {
            "position": rows[:2].T, "heading": rows[2], "speed": rows[3],
            "option": self.option, "z": self.Z,
        }
        messages.update(sc.message_extras(self))
        self.comms_state = self.comms.exchange(
            self.tick_count, messages, self.rng_comms, link_up=self.link_up & ~self.radio_cut)
        contacts = self.comms_state.contacts
        self.contacts = contacts

        avail = np.asarray(sc.available_options(self), dtype=bool)
        if avail.shape != (n, self.n_options):  # one option per agent: _agents_step's check
            raise ValueError(_ONE_OPTION)
        b = np.array(sc.inputs(self, contacts), dtype=float)
        if b.shape != (n, self.n_options):
            raise ValueError(f"inputs must be ({n}, {self.n_options}), got {b.shape}")
        self._agents_update(contacts, avail, b)
        self.available = avail

        if self.t >= self.next_helm_t - 1e-9 or self.helm_result is None:
            # Next decision at the next multiple of the period (never two in one tick).
            self.next_helm_t = (math.floor(self.t / self.helm_period + 1e-9) + 1) * (
                self.helm_period)
            # The context's own checks, less what holds by construction: speed_max is
            # the models' (USVModel checks it), option and contacts are this tick's.
            st = self.state
            if not np.isfinite(st.rows[:4]).all():  # x, y, heading, speed
                raise ValueError("position, heading, speed and speed_max must be finite")
            ctx = HelmContext.unchecked(
                self.t, self.position, st.heading, st.speed, self.speed_max, self.option,
                contacts, self.domain)
            sc.configure_helm(self, ctx)
            result = self.helm.decide(ctx)
            self.helm_ctx, self.helm_result = ctx, result
            self.desired_heading = np.asarray(result.course, dtype=float)
            self.helm_speed = np.asarray(result.speed, dtype=float)
        on = self.enabled
        self.step_enabled = on
        # From the helm's last decision each tick, so a boat released from Hold moves on
        # at once, not at the next decision (up to 1 / helm_hz later).
        self.desired_speed = np.where(on, self.helm_speed, 0.0)

        self.backend.step(self, dt)
        self.tick_count += 1
        self.t = self.tick_count * dt
        for obs in self.observers:
            obs(self)

    def run(self, duration: float, progress: Callable[[float], None] | None = None) -> None:
        """Tick until sim time reaches ``duration`` seconds (or the scenario finishes)."""
        end = round(duration / self.dt)
        while self.tick_count < end and not self.scenario.finished(self):
            self.tick()
            if progress is not None and self.tick_count % 50 == 0:
                progress(self.t)

    def _agents_update(self, contacts: Contacts, avail: np.ndarray, b: np.ndarray) -> None:
        """Step 3 of the tick up to the helm, one compiled call (:func:`_agents_step`).

        Non-finite inputs ``b`` are counted in ``faults`` and taken as 0. Each agent
        integrates its own (z_i, u_i) over the tick from its own row and inbox: the
        neighbour sums Σ_k a_ik z_k use the opinions as received and are held fixed over
        the tick (as onboard); options unavailable to an agent have z_ij held at 0 and
        the projection acts on the available ones only. Then each agent takes its
        strongest available option (:func:`console.agents.nod.strongest_option`).
        """
        p = self.params
        use_pairs, pairs = _checked_pairs(p, self.n_options)
        z_reports = np.ascontiguousarray(contacts.z, dtype=float)
        # New arrays for the new state, made here and filled by the kernel (arrays a
        # compiled call returns cost more to hand back than to make).
        n = self.n_agents
        Z, u = np.empty_like(self.Z), np.empty(n)
        option, undecided = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.bool_)
        bad, status = _agents_step(
            self.Z, self.u, b, avail, contacts.owner, z_reports, p.rows, use_pairs, pairs,
            self._self_weight, self.dt / self.nod_substeps, self.nod_substeps, self.option,
            self.option_switches, Z, u, option, undecided)
        if status == _NO_OPTION:
            raise ValueError(_ONE_OPTION)
        if bad:
            self.faults["nonfinite_inputs"] += bad
        self.b = b
        if status == _NOT_FINITE:
            raise FloatingPointError("opinion state became non-finite")
        self.Z, self.u, self.option, self.undecided = Z, u, option, undecided

    # -- operator commands --------------------------------------------------------------------

    def apply(self, command: Command) -> None:
        """Carry out an operator command now (between ticks) and log it.

        Validates fully before changing anything: a refused command raises
        :class:`CommandError` (a ``ValueError``) and leaves the state untouched.
        """
        if command.clock:
            self._log(command)
            return
        if isinstance(command, SetNOD):
            self._set_nod(command)
        elif isinstance(command, SetScenario):
            new = _config_or_error(type(self.scenario.config), command.values,
                                   self.scenario.config, tunable_only=True)
            unread = self.scenario.unread_fields()
            for key in command.values:
                if key in unread:
                    raise CommandError(f"{key}: not read by {self.scenario.name} now: "
                                       f"{unread[key]}; nothing changed")
            self._set_scenario_config(new, retune=any(
                k in self.scenario.coupling_fields for k in command.values))
        elif isinstance(command, SetComms):
            new = _config_or_error(CommsConfig, command.values, self.comms.config)
            self.comms.set_config(new)
        elif isinstance(command, ResetDefaults):
            self.params = self.default_params.copy()
            self.u = np.where(self.params.dynamic, self.u, self.params.u_static)
            self.scenario.set_config(self.default_scenario_config)
            self.comms.set_config(self.default_comms)
        elif isinstance(command, CutComms):
            self.radio_cut[self.index_of(command.agent)] = True
        elif isinstance(command, RestoreComms):
            self.radio_cut[self.index_of(command.agent)] = False
        elif isinstance(command, Hold):
            if command.agent is None:
                self.held[:] = bool(command.on)
            else:
                self.held[self.index_of(command.agent)] = bool(command.on)
        else:
            self.scenario.handle(self, command)
        self._log(command)

    def _log(self, command: Command) -> None:
        self.events.append({"t": round(self.t, 6), "tick": self.tick_count,
                            "command": command_to_dict(command)})

    def _set_scenario_config(self, new: Any, *, retune: bool) -> None:
        """Apply a validated scenario config; with ``retune``, rebuild the option-pair
        coupling matrices every agent integrates from it (``Scenario.nod_params``), or
        change nothing and raise :class:`CommandError` if they cannot be built."""
        old = self.scenario.config
        self.scenario.set_config(new)
        if not retune or self.params.pairs is None:
            return
        try:
            p = self.scenario.nod_params()
            pair = np.stack(p.pair_couplings(self.n_options))
        except ValueError as exc:
            self.scenario.set_config(old)
            raise CommandError(f"couplings: {exc}") from None
        staged = self.params.copy()
        assert staged.pairs is not None
        staged.pairs[:] = pair  # the fleet-wide matrices, for every agent
        self.params = staged

    def _set_nod(self, cmd: SetNOD) -> None:
        agents = (np.arange(self.n_agents) if cmd.agents is None
                  else np.array([self.index_of(a) for a in cmd.agents], dtype=int))
        if not isinstance(cmd.values, dict) or not cmd.values:
            raise CommandError("set_nod needs a non-empty values object")
        staged = self.params.copy()
        for key, raw in cmd.values.items():
            if key == "dynamic_attention":
                if not isinstance(raw, bool):
                    raise CommandError(f"dynamic_attention: expected true or false, got {raw!r}")
                staged.dynamic[agents] = raw
                continue
            if key not in _NOD_LIMITS:
                raise CommandError(
                    f"unknown NOD parameter {key!r}; known: "
                    f"{', '.join([*_NOD_LIMITS, 'dynamic_attention'])}")
            if key in HOMOGENEOUS_COUPLINGS and staged.pairs is not None:
                fields = ", ".join(self.scenario.coupling_fields) or "its config"
                raise CommandError(
                    f"{key}: not read here: {self.scenario.name} integrates option-pair "
                    f"coupling matrices; set them with set_scenario ({fields})")
            if isinstance(raw, bool) or not isinstance(raw, int | float):
                raise CommandError(f"{key}: expected a number, got {raw!r}")
            v = float(raw)
            lo, hi = _NOD_LIMITS[key]
            if not math.isfinite(v) or not lo <= v <= hi:
                raise CommandError(f"{key}: must be a finite number in [{lo}, {hi}], got {raw!r}")
            getattr(staged, "u_static" if key == "u" else key)[agents] = v
        if np.any(staged.u_max < staged.u_min):
            raise CommandError("u_max must be ≥ u_min")
        self.params = staged
        static = staged.dynamic == 0.0
        self.u = np.where(static, staged.u_static, self.u)

    # -- views --------------------------------------------------------------------------------

    def fleet_count(self) -> dict[str, int]:
        """The operator's fleet count: how many agents hold each option (their true
        options, the whole fleet), how many are undecided, and how many are stale.

        Not the paper's census, which is each agent's own weighted count of the
        opinions it heard (:func:`console.agents.census.agent_census`, on
        :attr:`console.messages.VehicleRow.census`); no agent sees this count. Published
        under the wire key ``census`` (``Snapshot.census``, ``/metrics.census``)."""
        return fleet_count_of(self.option, self.undecided, self.scenario.options,
                         counted=self.link_up)

    def agent_census(self) -> AgentCensus:
        """The paper's per-agent census (§IV): what each agent counts of the opinions in
        its own inbox (:func:`console.agents.census.agent_census` of :attr:`contacts`;
        all zero before the first tick)."""
        contacts = (self.contacts if self.contacts is not None
                    else Contacts.empty(self.n_agents, self.n_options))
        return agent_census(contacts, self.n_options)

    def snapshot_message(self, *, metrics: bool = True) -> Snapshot:
        """The state a console or API client shows, as a typed message."""
        st, opts = self.state, self.scenario.options
        deg = self.contacts.degree() if self.contacts is not None else np.zeros(self.n_agents)
        active = self.helm_result.active if self.helm_result is not None else None
        heard = self.agent_census()
        c_sum, c_count = heard.opinion_sum.tolist(), heard.option_count.tolist()
        fleet = [VehicleRow(
            name=name, index=i, model=self.models[i].name,
            x=float(st.x[i]), y=float(st.y[i]), heading=float(st.heading[i]),
            speed=float(st.speed[i]), battery=float(st.battery[i]),
            option=opts[int(self.option[i])], option_index=int(self.option[i]),
            undecided=bool(self.undecided[i]),
            z=[float(v) for v in self.Z[i]], u=float(self.u[i]),
            b=[float(v) for v in self.b[i]],
            desired_heading=float(self.desired_heading[i]),
            desired_speed=float(self.desired_speed[i]),
            link_up=bool(self.link_up[i]), radio_cut=bool(self.radio_cut[i]),
            held=bool(self.held[i]), degree=int(deg[i]),
            active_behaviors=([bh.name for q, bh in enumerate(self.behaviors)
                               if active[i, q]] if active is not None else []),
            census=c_sum[i], census_count=c_count[i],
            **_link_fields(self.links[i]),
        ) for i, name in enumerate(self.names)]
        return Snapshot(
            scenario=self.scenario.name, seed=self.seed, t=self.t, tick=self.tick_count,
            dt=self.dt, options=list(opts),
            option_colors=list(self.scenario.option_colors[: len(opts)]),
            fleet=fleet, edges=comm_edges(self.comms_state), census=self.fleet_count(),
            connected=bool(self.comms_state.connected) if self.comms_state else False,
            world=self.scenario.render(self), faults=dict(self.faults),
            metrics=self.scenario.metrics(self) if metrics else {},
        )

    def snapshot(self, *, metrics: bool = True) -> dict[str, Any]:
        """:meth:`snapshot_message` as plain JSON-able data (:func:`to_wire`)."""
        wire: dict[str, Any] = to_wire(self.snapshot_message(metrics=metrics))
        return wire


_DYNAMIC, _U_STATIC, _THRESHOLD = (_P_ROWS.index(k) for k in ("dynamic", "u_static", "threshold"))
"""The rows of :attr:`AgentParams.rows` that :func:`_agents_step` reads itself."""


_OK, _NOT_FINITE, _NO_OPTION = 0, 1, 2
"""What :func:`_agents_step` reports: done; the opinion state became non-finite; an
agent has no option available."""
_ONE_OPTION = "available_options must be (N, N_o) with one option per agent"


@numba.njit(cache=True)
def _agents_step(Z: np.ndarray, u: np.ndarray, b: np.ndarray, avail: np.ndarray,
                 owner: np.ndarray, z_reports: np.ndarray, P: np.ndarray, use_pairs: bool,
                 pairs: np.ndarray, self_weight: np.ndarray, h: float, substeps: int,
                 previous: np.ndarray, switches: np.ndarray, Z_new: np.ndarray,
                 u_new: np.ndarray, option: np.ndarray, undecided: np.ndarray
                 ) -> tuple[int, int]:
    """The agents' part of a tick before the helm, for all N agents in one pass.

    0. Every agent must have an option available in ``avail`` (N, N_o); if one has
       none, nothing is done and the status is ``_NO_OPTION``.
    1. Non-finite inputs ``b`` (N, N_o) 1/s are set to 0 in place, and counted.
    2. The NOD step (:func:`console.agents.nod._step`, the one integrator): ``substeps``
       RK4 steps of h s from (Z, u), attention u (N,) 1/s replaced by ``u_static`` where
       it is static, the neighbour sums held at those of each agent's reports (``owner``
       (E,) and ``z_reports`` (E, N_o), as :meth:`Contacts.opinion_sums`).
    3. Each agent's strongest available option (:func:`console.agents.nod._strongest`,
       the previous option kept by an undecided agent if still available); an agent
       left with one available option is not undecided. ``switches`` (N,) counts the
       changes of option, in place.

    The new state goes into ``Z_new`` (N, N_o), ``u_new`` (N,), ``option`` (N,) int64 and
    ``undecided`` (N,) bool, which the caller makes. Returns (bad inputs, status): ``_OK``,
    or ``_NOT_FINITE`` if the opinion state became non-finite (``switches`` untouched,
    option and undecided not computed).
    """
    n, no = Z.shape
    for i in range(n):
        if not avail[i].any():
            return 0, _NO_OPTION
    bad = 0
    for i in range(n):
        for j in range(no):
            if not np.isfinite(b[i, j]):
                b[i, j] = 0.0
                bad += 1
    M, y = _opinion_sums(owner, z_reports, n)
    Z_new[:] = Z
    for i in range(n):
        u_new[i] = u[i] if P[_DYNAMIC, i] != 0.0 else P[_U_STATIC, i]
    no_int, no_float = np.zeros(1, dtype=np.int64), np.zeros(1)
    _step(Z_new, u_new, b, avail, True, M, y, no_int, no_int, no_float, no_int, no_int,
          no_float, self_weight, False, no_int, no_int, no_float, P, use_pairs, pairs, h,
          substeps, False)
    for i in range(n):
        if not np.isfinite(u_new[i]):
            return bad, _NOT_FINITE
        for j in range(no):
            if not np.isfinite(Z_new[i, j]):
                return bad, _NOT_FINITE
    _strongest(Z_new, avail, P[_THRESHOLD], previous, True, option, undecided)
    for i in range(n):
        n_av = 0
        for j in range(no):
            n_av += avail[i, j]
        # An agent left with one available option holds it: its opinion is 0 by the
        # projection (there is nothing to choose between), not for want of a choice.
        undecided[i] = undecided[i] and n_av > 1
        switches[i] += option[i] != previous[i]
    return bad, _OK


def fleet_count_of(option: np.ndarray, undecided: np.ndarray, options: Sequence[str], *,
              counted: np.ndarray | None = None) -> dict[str, int]:
    """The operator's fleet count: agents holding each option (decided ones), and how
    many are undecided (see :meth:`Simulation.fleet_count`).

    Args:
        counted: which agents count (default all): a vehicle whose link is lost is
            stale, its opinion unknown, so it is left out of the options and
            ``undecided`` and counted under ``stale`` (present only when some are).
    """
    mask = np.ones(len(option), dtype=bool) if counted is None else np.asarray(counted, bool)
    counts = {name: int(np.sum((option == j) & ~undecided & mask))
              for j, name in enumerate(options)}
    counts["undecided"] = int(np.sum(undecided & mask))
    stale = int(np.sum(~mask))
    if stale:
        counts["stale"] = stale
    return counts


def _link_fields(link: VehicleLink | None) -> dict[str, Any]:
    """The :class:`VehicleRow` fields of a vehicle's link (the defaults when simulated)."""
    if link is None:
        return {}
    return {"source": link.source, "autopilot_mode": link.mode, "override": link.override,
            "last_heard": link.last_heard}


def comm_edges(comms_state: CommsState | None) -> list[list[int]]:
    """The comm graph's undirected edges [i, j], i < j, sorted (none before a tick)."""
    if comms_state is None:
        return []
    A = comms_state.adjacency()
    n = A.shape[0]
    # straight from the CSR arrays: tocoo() and 2-D unique cost more than the rest
    rows = np.repeat(np.arange(n), np.diff(A.indptr))
    cols = np.asarray(A.indices)
    keep = rows != cols
    lo, hi = np.minimum(rows[keep], cols[keep]), np.maximum(rows[keep], cols[keep])
    if lo.size == 0:
        return []
    keys = np.unique(lo.astype(np.int64) * n + hi)
    edges: list[list[int]] = np.column_stack(np.divmod(keys, n)).tolist()
    return edges


def warm_up(seconds: float = 1.0) -> None:
    """Run every registered scenario and the NOD lab for a moment, so that the compiled
    kernels are built now (and cached on disk for every later process) rather than in
    the middle of a first run. Takes a few seconds once the cache exists."""
    from console.agents.nod import NODParams, OpinionNetwork
    from console.scenarios import available, make_scenario

    for name in available():
        Simulation(make_scenario(name), seed=0).run(seconds)
    net = OpinionNetwork(np.ones((3, 3)), NODParams(tau_u=5.0), n_options=3)
    net.simulate(np.zeros((3, 3)), None, 0.1, t_end=0.2, dt=0.1, method="euler")
    net.solve_ivp(np.zeros((3, 3)), None, 0.1, t_end=0.2)


def _config_or_error(cls: type, values: Any, base: Any, *, tunable_only: bool = False) -> Any:
    if not isinstance(values, dict) or not values:
        raise CommandError("expected a non-empty object of parameter values")
    if tunable_only:
        infos = {i.name: i for i in cfg.describe(cls)}
        for k in values:
            if k in infos and not infos[k].tunable:
                raise CommandError(f"{k}: cannot change while running (reset with a config)")
    try:
        return cfg.build(cls, values, base=base)
    except cfg.ConfigError as exc:
        raise CommandError(str(exc)) from None
