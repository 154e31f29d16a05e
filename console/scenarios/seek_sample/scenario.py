"""``seek_sample``: adaptive seek and sample with migration (paper §IX, Experiment 3).

Two 300 × 350 m zones, X-ray (east) and Yankee (west); eight Herons with a 160 m comm
range start in X-ray. Blooms appear at random places in either zone and grow for
10 minutes; each holds ``n_samples`` sample locations that must be visited (and dwelt
at) before the bloom ends. From time to time a storm crosses a zone; a vehicle inside
its footprint — or the one the operator's migration button signals — raises a
migration input.

Options and behaviours (A_c):

- **search** — Voronoi dispersal over one's zone among the searching boats, plus a
  waypoint to the best cell of an MDP with a maximum-value-information reward inside
  one's own Voronoi region, both computed on the belief grid and followed by waypoints;
- **sample** — a waypoint to the location the Hungarian assignment gives the ego agent;
- **migrate** — MoveToRegion to the other zone.

Inputs, from local information only (own rows, own belief, own inbox):

- f_search = η10 (J̄2|i searches − J̄2|i samples) + η12 − battery term, J2 the summed best
  discounted MDP value of the searchers' Voronoi regions as agent i sees them;
- f_sample = η11 (J̄1|i searches − J̄1|i samples) + battery term, J1 the iterated
  Hungarian completion cost of the known samples (see :mod:`.assignment`);
- f_migrate = ``f_migrate`` while the agent itself perceives a migration signal (the
  storm over it, or the operator), plus the cooperative migrate coupling below.

Option structure: search/sample is a two-option dissensus (γ < 0 in the homogeneous
tensor the runtime integrates). Migration must spread by *agreement*, so the tensor
gets one more, cooperative entry on the migrate option, A_ik^mm = γ + ``gamma_migrate``
> 0; the runtime only integrates the homogeneous form, so the extra term
u_i tanh(γ_m Σ_k z_k,migrate) is added through the input channel (it uses only agent
i's attention and the opinions in its inbox, as the runtime's own coupling does). With
dynamic attention, u_i sits near u_min (self-reinforcement α u_min < d: no latching)
until a neighbour's opinion grows strong; then it rises toward u_max (α u_max > d), the
migrate opinion latches and the cascade crosses the fleet.

``allocation=kemna`` is the baseline after Kemna et al. (2017): the same Voronoi search,
no search/sample teams; a vehicle samples what it detected itself.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.sparse.csgraph import minimum_spanning_tree

from console.agents.behaviors import AvoidCollision, MoveToRegion, Waypoint
from console.agents.comms import CommsConfig
from console.agents.contacts import Contacts
from console.agents.dynamics import get_model
from console.agents.ivp import Behavior, HelmContext, Objective
from console.agents.nod import NODParams
from console.commands import Command, CommandError, Signal
from console.runtime import Simulation
from console.scenarios.base import Scenario, VehicleSpec, vehicle_name
from console.scenarios.config import param
from console.scenarios.seek_sample.assignment import marginal_sample
from console.scenarios.seek_sample.belief import (
    BeliefGrid,
    BeliefParams,
    best_discounted,
    mdp_value,
    mvi_reward,
    voronoi_labels,
)
from console.scenarios.seek_sample.world import (
    ZONE_NAMES,
    Bloom,
    Storm,
    Zone,
    disc,
    draw_blooms,
    draw_storms,
    make_zones,
)

SEARCH, SAMPLE, MIGRATE = 0, 1, 2
ZONE_KEYS = ("xray", "yankee")


@dataclass(frozen=True)
class SeekSampleConfig:
    """Parameters of the seek-and-sample mission (defaults: ``seek_sample.toml``)."""

    vehicles: int = param(8, min=2, max=30, help="number of Herons")
    duration: float = param(1800.0, unit="s", min=1.0, max=86_400.0,
                            help="default run length for cbpa run")
    allocation: str = param("cbpa", choices=("cbpa", "kemna"),
                            help="cbpa: search/sample teams by NOD; kemna: everyone searches "
                                 "and samples what it found (Kemna et al. 2017)")
    zone_width: float = param(300.0, unit="m", min=50.0, max=5000.0, help="zone size east-west")
    zone_height: float = param(350.0, unit="m", min=50.0, max=5000.0,
                               help="zone size north-south")
    zone_gap: float = param(100.0, unit="m", min=0.0, max=5000.0, help="gap between the zones")
    start_zone: str = param("xray", choices=ZONE_KEYS, help="zone the fleet starts in")
    start_spread: float = param(40.0, unit="m", min=0.0, max=500.0,
                                help="half-width of the start box at the zone centre")
    start_battery_min: float = param(0.85, min=0.05, max=1.0,
                                     help="start battery, lower bound (fraction)")
    comm_range: float = param(160.0, unit="m", min=1.0, max=10_000.0, help="comm range")
    drop_probability: float = param(0.0, min=0.0, max=1.0, help="message drop probability")
    # world
    n_samples: int = param(8, min=1, max=50, help="sample locations per bloom")
    bloom_zones: str = param("both", choices=("both", *ZONE_KEYS),
                             help="where blooms appear (the field run: both zones)")
    max_blooms: int = param(30, min=1, max=500, help="blooms drawn for the run")
    first_bloom: float = param(60.0, unit="s", min=0.0, max=1e6, help="first bloom appears")
    bloom_interval: float = param(150.0, unit="s", min=1.0, max=1e6,
                                  help="mean time between blooms (both zones)")
    bloom_growth: float = param(600.0, unit="s", min=1.0, max=1e5,
                                help="time a bloom grows to full size")
    bloom_lifetime: float = param(900.0, unit="s", min=1.0, max=1e6,
                                  help="a bloom and its samples end this long after it appears")
    bloom_radius: float = param(40.0, unit="m", min=1.0, max=500.0, help="full bloom radius")
    bloom_falloff: float = param(30.0, unit="m", min=1.0, max=500.0,
                                 help="φ outside a bloom: 0.8 exp(−distance/falloff)")
    sample_radius: float = param(8.0, unit="m", min=0.5, max=100.0,
                                 help="a vehicle this close samples a location")
    sample_time: float = param(45.0, unit="s", min=0.0, max=3600.0,
                               help="dwell needed to take a sample")
    storms: bool = param(True, help="false: no storms (migration by operator only)")
    storm_first: float = param(1200.0, unit="s", min=0.0, max=1e6,
                               help="first storm enters the start zone")
    storm_interval: float = param(1800.0, unit="s", min=1.0, max=1e6,
                                  help="mean quiet time between storms")
    storm_radius: float = param(60.0, unit="m", min=1.0, max=1000.0, help="storm footprint")
    storm_speed: float = param(1.0, unit="m/s", min=0.05, max=20.0, help="storm speed")
    # sensing and belief
    grid_resolution: float = param(10.0, unit="m", min=2.0, max=100.0, help="belief cell size")
    sensor_sigma: float = param(0.1, min=0.001, max=1.0, help="sensor noise of φ (std)")
    belief_relax: float = param(600.0, unit="s", min=1.0, max=1e6,
                                help="time constant of relaxation to 0.5 ± 0.25")
    value_hz: float = param(1.0, unit="Hz", min=0.05, max=10.0,
                            help="how often beliefs, values and inputs are recomputed")
    mdp_depth: int = param(3, min=0, max=8, help="MDP tree depth (8-connected moves)")
    mdp_discount: float = param(0.9, min=0.0, max=1.0, help="MDP discount per move")
    mvi_level: float = param(0.75, min=0.0, max=1.0,
                             help="τ of the reward E[(φ − τ)⁺]")
    link_keep: float = param(0.8, min=0.1, max=10.0,
                             help="search targets stay within this × comm range of neighbours")
    value_distance_scale: float = param(80.0, unit="m", min=1.0, max=10_000.0,
                                        help="cell value / (1 + distance / scale)")
    # speeds
    search_speed: float = param(1.8, unit="m/s", min=0.1, max=2.0, tunable=True,
                                help="search transit speed")
    sample_speed: float = param(1.5, unit="m/s", min=0.1, max=2.0, tunable=True,
                                help="sampling transit speed")
    migrate_speed: float = param(2.0, unit="m/s", min=0.1, max=2.0, tunable=True,
                                 help="migration speed")
    # inputs
    eta10: float = param(10.0, min=0.0, max=1000.0, tunable=True,
                         help="η10: gain of f_search (per unit MVI value)")
    eta11: float = param(0.004, min=0.0, max=10.0, tunable=True,
                         help="η11: gain of f_sample (per m of J1)")
    eta12: float = param(0.0, min=-10.0, max=10.0, tunable=True,
                         help="η12: bias toward search (1/s)")
    eta_battery: float = param(2.0, min=0.0, max=100.0, tunable=True,
                               help="battery-balancing gain (as η1 in HVU)")
    unserved_cost: float = param(300.0, unit="m", min=0.0, max=1e5, tunable=True,
                                 help="J1 of a sample nobody is assigned to")
    f_migrate: float = param(3.0, unit="1/s", min=0.0, max=100.0, tunable=True,
                             help="migration input while a signal is perceived")
    commit_opinion: float = param(1.0, min=0.0, max=100.0,
                                  help="a migrate opinion this strong keeps the migrate input on")
    migrate_cooldown: float = param(120.0, unit="s", min=0.0, max=1e5,
                                    help="after arriving, migrate is unavailable this long")
    # opinion dynamics
    d: float = param(1.0, unit="1/s", min=1e-3, max=100.0, help="resistance d")
    alpha: float = param(0.6, min=0.0, max=10.0, help="self-reinforcement α")
    gamma: float = param(-0.3, min=-10.0, max=10.0,
                         help="neighbour same-option coupling γ (< 0: dissensus)")
    gamma_migrate: float = param(0.15, min=0.0, max=10.0,
                                 help="cooperative neighbour coupling on migrate (A^mm)")
    allocation_input_max: float = param(0.4, unit="1/s", min=0.0, max=100.0, tunable=True,
                                        help="cap on |search − sample| input (keeps u low)")
    decision_threshold: float = param(0.2, min=0.0, max=10.0,
                                      help="strongest opinion needed to change option")
    dynamic_attention: bool = param(True, help="false: static attention u = u_min")
    tau_u: float = param(5.0, unit="s", min=0.01, max=1000.0, help="attention time constant")
    u_min: float = param(0.5, unit="1/s", min=0.0, max=100.0, help="attention at rest")
    u_max: float = param(2.5, unit="1/s", min=0.0, max=100.0, help="attention when aroused")
    u_th: float = param(3.0, min=1e-6, max=100.0, help="Hill threshold of S_u")
    n_hill: float = param(6.0, min=1.0, max=20.0, help="Hill exponent of S_u")

    def __post_init__(self) -> None:
        if self.u_max < self.u_min:
            raise ValueError("u_max must be ≥ u_min")
        if self.max_blooms * self.n_samples > 5000:
            raise ValueError("max_blooms × n_samples must be ≤ 5000")


def local_mst_neighbours(own: np.ndarray, nbrs: np.ndarray) -> np.ndarray:
    """Positions of own neighbours in the Euclidean MST of {own} ∪ nbrs, (k, 2) m."""
    nb = np.asarray(nbrs, dtype=float).reshape(-1, 2)
    if len(nb) <= 1:
        return nb
    P = np.vstack([np.asarray(own, dtype=float).reshape(1, 2), nb])
    D = np.hypot(P[:, None, 0] - P[None, :, 0], P[:, None, 1] - P[None, :, 1])
    T = minimum_spanning_tree(D + 1e-9).toarray()  # +ε: coincident boats stay an edge
    linked = (T[0, 1:] > 0) | (T[1:, 0] > 0)
    return nb[linked]


class _Gate(Behavior):
    """Runs ``inner`` only for the agents where ``mask`` is set (zone or destination)."""

    def __init__(self, inner: Behavior) -> None:
        super().__init__(inner.name, inner.priority)
        self.inner = inner
        self.mask = np.zeros(0, dtype=bool)

    def reset(self, n_agents: int) -> None:
        """Reset the inner behaviour; nobody enabled."""
        super().reset(n_agents)
        self.inner.reset(n_agents)
        self.mask = np.zeros(n_agents, dtype=bool)

    def active(self, ctx: HelmContext, agents: np.ndarray) -> np.ndarray:
        """The mask and the inner behaviour's own condition."""
        self._require_reset(ctx)
        on = self.mask[agents].copy()
        if on.any():
            on[on] = self.inner.active(ctx, agents[on])
        return on

    def objective(self, ctx: HelmContext, agents: np.ndarray) -> Objective:
        """The inner behaviour's objective."""
        return self.inner.objective(ctx, agents)


class SeekSampleScenario(Scenario):
    """Search for blooms, sample them, migrate away from storms."""

    name = "seek_sample"
    title = "Adaptive seek and sample with migration"
    Config = SeekSampleConfig
    options = ("search", "sample", "migrate")
    option_colors = ("#e377c2", "#d62728", "#7f7f7f")
    actions = ("signal",)
    signals = ("migrate",)

    config: SeekSampleConfig

    def __init__(self, config: SeekSampleConfig | None = None) -> None:
        super().__init__(config)
        self.render_belief = False
        """Set True (e.g. by the console's toggle) to put belief grids in render()."""
        c = self.config
        self.zones: tuple[Zone, Zone] = make_zones(c.zone_width, c.zone_height, c.zone_gap)
        self.grid_shape = (max(1, math.ceil(c.zone_height / c.grid_resolution - 1e-9)),
                           max(1, math.ceil(c.zone_width / c.grid_resolution - 1e-9)))
        res = c.grid_resolution
        self.xs = [z.xmin + (np.arange(self.grid_shape[1]) + 0.5) * res for z in self.zones]
        self.ys = [z.ymin + (np.arange(self.grid_shape[0]) + 0.5) * res for z in self.zones]

    # -- structure -----------------------------------------------------------------------

    def vehicles(self, rng: np.random.Generator) -> list[VehicleSpec]:
        """The fleet in a box at the start zone's centre (connected at 160 m)."""
        c = self.config
        cx, cy = self.zones[ZONE_KEYS.index(c.start_zone)].centre
        xy = rng.uniform(-c.start_spread, c.start_spread, size=(c.vehicles, 2))
        head = rng.uniform(0, 360, size=c.vehicles)
        batt = rng.uniform(c.start_battery_min, 1.0, size=c.vehicles)
        return [VehicleSpec(vehicle_name(i), "heron", float(cx + x), float(cy + y),
                            float(h), float(b))
                for i, ((x, y), h, b) in enumerate(zip(xy, head, batt, strict=True))]

    def nod_params(self) -> NODParams:
        """Search/sample dissensus; attention starts at u_min (dynamic unless switched off)."""
        c = self.config
        base = NODParams(d=c.d, u=c.u_min, alpha=c.alpha, beta=0.0, gamma=c.gamma, delta=0.0)
        if not c.dynamic_attention:
            return base
        return NODParams(d=c.d, u=c.u_min, alpha=c.alpha, beta=0.0, gamma=c.gamma, delta=0.0,
                         tau_u=c.tau_u, u_min=c.u_min, u_max=c.u_max, u_th=c.u_th,
                         n_hill=c.n_hill)

    def decision_threshold(self) -> float:
        """Hysteresis: a boat keeps its option until another opinion is this strong."""
        return self.config.decision_threshold

    def comms_config(self) -> CommsConfig:
        """Range-limited comms (the field run's 160 m)."""
        return CommsConfig(comm_range=self.config.comm_range,
                           drop_probability=self.config.drop_probability)

    def behaviors(self) -> tuple[list[Behavior], np.ndarray]:
        """Voronoi dispersal + MDP search; sample tour; own samples (kemna); migrate; avoid.

        The Voronoi region and the MDP's best cell are computed on the belief grid at
        ``value_hz`` (a discrete Voronoi partition of the zone's cells among the boats
        one hears from), and followed with waypoint behaviours: this keeps the helm cheap
        (no polygon clipping at 4 Hz).
        """
        c = self.config
        self.b_disperse = Waypoint(name="voronoi_disperse", priority=60.0,
                                   speed=c.search_speed, capture_radius=8.0, slip_radius=12.0)
        self.b_mdp = Waypoint(name="mdp_search", priority=100.0, speed=c.search_speed,
                              capture_radius=c.grid_resolution / 2,
                              slip_radius=c.grid_resolution)
        self.b_sample = Waypoint(name="sample_assigned", priority=100.0, speed=c.sample_speed,
                                 capture_radius=2.0, slip_radius=4.0)
        self.b_own = Waypoint(name="sample_own", priority=200.0, speed=c.sample_speed,
                              capture_radius=2.0, slip_radius=4.0)
        self.b_migrate = [_Gate(MoveToRegion(zn.polygon, name=f"migrate_to_{zk}",
                                             priority=100.0, speed=c.migrate_speed))
                          for zk, zn in zip(ZONE_KEYS, self.zones, strict=True)]
        self.b_avoid = AvoidCollision(name="avoid_vehicles", priority=60.0,
                                      pwt_outer_dist=40.0, pwt_inner_dist=12.0,
                                      min_util_cpa_dist=4.0, max_util_cpa_dist=20.0,
                                      cpa_horizon_s=20.0)
        behaviors: list[Behavior] = [self.b_disperse, self.b_mdp, self.b_sample, self.b_own,
                                     *self.b_migrate, self.b_avoid]
        A_c = np.array([
            [1, 1, 0, 1, 0, 0, 1],  # search (+ own samples in kemna mode)
            [0, 0, 1, 0, 0, 0, 1],  # sample
            [0, 0, 0, 0, 1, 1, 1],  # migrate
        ])
        return behaviors, A_c

    # -- per run -------------------------------------------------------------------------

    def reset(self, sim: Simulation, rng: np.random.Generator) -> None:
        """Draw the blooms and storms; empty beliefs; everyone in the start zone."""
        super().reset(sim, rng)
        c = self.config
        n = sim.n_agents
        # Independent streams: the world schedule must not depend on the vehicles.
        s_bloom, s_storm, s_sensor = (np.random.default_rng(s) for s in
                                      rng.integers(0, 2**63 - 1, size=3))
        self.sensor_rng = s_sensor
        where = (self.zones if c.bloom_zones == "both"
                 else (self.zones[ZONE_KEYS.index(c.bloom_zones)],))
        self.blooms, self.sample_xy = draw_blooms(
            s_bloom, where, count=c.max_blooms, first_s=c.first_bloom,
            interval_s=c.bloom_interval, growth_s=c.bloom_growth, lifetime_s=c.bloom_lifetime,
            radius=c.bloom_radius, n_samples=c.n_samples)
        start = ZONE_KEYS.index(c.start_zone)
        self.storms: list[Storm] = (draw_storms(
            s_storm, self.zones, first_zone=start, first_s=c.storm_first,
            interval_s=c.storm_interval, speed=c.storm_speed, radius=c.storm_radius,
            horizon_s=max(c.duration, c.storm_first) * 4) if c.storms else [])
        if c.bloom_zones != "both":  # draw_blooms numbered the zones it was given
            zi = ZONE_KEYS.index(c.bloom_zones)
            self.blooms = [dataclasses.replace(b, zone=zi) for b in self.blooms]
        S = len(self.sample_xy)
        self.slot_bloom = np.repeat(np.arange(len(self.blooms)), c.n_samples)
        self.slot_zone = np.array([self.blooms[b].zone for b in self.slot_bloom], dtype=np.int64)
        self.slot_t0 = np.array([self.blooms[b].t0 for b in self.slot_bloom])
        self.slot_t1 = np.array([self.blooms[b].t1 for b in self.slot_bloom])
        self.sampled_at = np.full(S, np.nan)
        self.sampled_by = np.full(S, -1, dtype=np.int64)
        self.dwell = np.zeros(S)
        self.bloom_detected = np.full(len(self.blooms), np.nan)
        self.bloom_occupied = np.zeros(len(self.blooms), dtype=bool)
        self.bloom_seen = np.zeros(len(self.blooms), dtype=bool)
        # agent state (row i is agent i's own knowledge)
        self.zone = np.full(n, start, dtype=np.int64)
        self.known = np.zeros((n, S), dtype=bool)
        self.done = np.zeros((n, S), dtype=bool)
        self.own = np.zeros((n, S), dtype=bool)
        self.signal = np.zeros(n, dtype=bool)
        self.committed = np.zeros(n, dtype=bool)
        self.arrived_t = np.full(n, -np.inf)
        self.detect_msg = np.zeros((n, 3))  # x, y, 1 if detecting now
        self.belief = BeliefGrid(n, 2, self.grid_shape, BeliefParams(
            relax_s=c.belief_relax, sensor_var=c.sensor_sigma ** 2))
        self.value = np.zeros((n, *self.grid_shape))
        self.f_search = np.zeros(n)
        self.f_sample = np.zeros(n)
        self.target = np.full(n, -1, dtype=np.int64)
        self._last_value_t = -math.inf
        self._wp_slot = {"sample": np.full(n, -1, dtype=np.int64),
                         "own": np.full(n, -1, dtype=np.int64)}
        heron = get_model("heron")
        p_s, p_m = heron.power_w(c.search_speed), heron.power_w(c.sample_speed)
        self.dkappa_dz = float((p_s - p_m) / p_s)
        self.centroid_target = np.array([self.zones[z].centre for z in self.zone])
        self.search_target = self.centroid_target.copy()
        # metrics
        self.migrations: list[dict[str, Any]] = []
        self.degree_history: list[list[float]] = []
        self.history: list[tuple[float, np.ndarray, float]] = []
        self.option_time = np.zeros((n, 3))

    def set_config(self, config: Any) -> None:
        """Tunable fields: speeds and gains."""
        super().set_config(config)
        for wp in (getattr(self, "b_disperse", None), getattr(self, "b_mdp", None)):
            if wp is not None:
                wp.speed = config.search_speed
        for g in getattr(self, "b_migrate", ()):
            g.inner.speed = config.migrate_speed
        for wp in (getattr(self, "b_sample", None), getattr(self, "b_own", None)):
            if wp is not None:
                wp.speed = config.sample_speed

    # -- world ---------------------------------------------------------------------------

    def phi_true(self, xy: np.ndarray, t: float) -> np.ndarray:
        """The true field φ at points (M, 2): 1 inside a bloom, decaying outside."""
        p = np.asarray(xy, dtype=float).reshape(-1, 2)
        out = np.zeros(len(p))
        for b in self.blooms:
            r = b.radius_at(t)
            if r <= 0:
                continue
            d = np.hypot(p[:, 0] - b.x, p[:, 1] - b.y)
            out = np.maximum(out, np.where(d <= r, 1.0,
                                           0.8 * np.exp(-(d - r) / self.config.bloom_falloff)))
        return out

    def active_storm(self, t: float) -> Storm | None:
        """The storm over a zone at time t, if any."""
        for s in self.storms:
            if s.active(t):
                return s
        return None

    def pending(self, t: float) -> np.ndarray:
        """Sample slots that exist now and are not yet sampled, (S,) bool (world truth)."""
        return (self.slot_t0 <= t) & (t <= self.slot_t1) & np.isnan(self.sampled_at)

    def world_update(self, sim: Simulation, dt: float) -> None:
        """Blooms grow, vehicles detect and sample, the storm moves, arrivals, metrics."""
        c = self.config
        t = sim.t
        pos = sim.position
        n = sim.n_agents
        self.detect_msg[:, 2] = 0.0
        for k, b in enumerate(self.blooms):
            if not b.alive(t):
                continue
            if not self.bloom_seen[k]:
                self.bloom_seen[k] = True
                self.bloom_occupied[k] = bool(self.zones[b.zone].contains(pos).any())
            r = b.radius_at(t)
            inside = np.hypot(pos[:, 0] - b.x, pos[:, 1] - b.y) <= r
            if inside.any():
                slots = list(b.slots)
                for i in np.flatnonzero(inside):
                    self.known[i, slots] = True
                    self.own[i, slots] = True
                self.detect_msg[inside, :2] = pos[inside]
                self.detect_msg[inside, 2] = 1.0
                if np.isnan(self.bloom_detected[k]):
                    self.bloom_detected[k] = t
        self._sample(pos, t, dt)
        storm = self.active_storm(t)
        if storm is not None:
            cx, cy = storm.centre_at(t)
            hit = np.hypot(pos[:, 0] - cx, pos[:, 1] - cy) <= storm.radius
            for i in np.flatnonzero(hit & ~self.signal & (self.zone == storm.zone)):
                if t - self.arrived_t[i] >= c.migrate_cooldown:
                    self._raise_signal(sim, int(i), "storm")
        # An agent whose migrate opinion has become decisive treats its own decision as
        # the signal it perceives: it keeps the migrate input until it arrives.
        self.committed |= (sim.option == MIGRATE) & (sim.Z[:, MIGRATE] >= c.commit_opinion)
        for i in range(n):
            dest = 1 - self.zone[i]
            if sim.option[i] == MIGRATE and self.zones[dest].contains(pos[i])[0]:
                self.zone[i] = dest
                self.signal[i] = False
                self.committed[i] = False
                self.arrived_t[i] = t
        self._track(sim, dt)

    def _sample(self, pos: np.ndarray, t: float, dt: float) -> None:
        c = self.config
        live = np.flatnonzero(self.pending(t))
        if live.size:
            sp = self.sample_xy[live]
            d = np.hypot(pos[:, None, 0] - sp[None, :, 0], pos[:, None, 1] - sp[None, :, 1])
            near = (d <= c.sample_radius) & self.known[:, live]
            busy = near.any(axis=0)
            self.dwell[live[busy]] += dt
            finished = busy & (self.dwell[live] >= c.sample_time)
            for j in np.flatnonzero(finished):
                k = live[j]
                self.sampled_at[k] = t
                self.sampled_by[k] = int(np.argmin(np.where(near[:, j], d[:, j], np.inf)))
        # Anyone at a location that is already sampled sees it is done.
        done_slots = np.flatnonzero(~np.isnan(self.sampled_at) & (self.slot_t1 >= t))
        if done_slots.size:
            sp = self.sample_xy[done_slots]
            d = np.hypot(pos[:, None, 0] - sp[None, :, 0], pos[:, None, 1] - sp[None, :, 1])
            at = d <= c.sample_radius
            self.done[:, done_slots] |= at

    def _raise_signal(self, sim: Simulation, i: int, trigger: str) -> None:
        self.signal[i] = True
        if not self.migrations or self.migrations[-1]["t_done"] is not None or \
                self.migrations[-1].get("failed"):
            self.migrations.append({
                "t_signal": round(sim.t, 3), "trigger": trigger, "agent": sim.names[i],
                "from": ZONE_NAMES[int(self.zone[i])], "to": ZONE_NAMES[int(1 - self.zone[i])],
                "_to": int(1 - self.zone[i]), "t_done": None, "duration_s": None,
                "connected_throughout": True, "ticks_disconnected": 0})

    def _track(self, sim: Simulation, dt: float) -> None:
        self.option_time[np.arange(sim.n_agents), sim.option] += dt
        if self.migrations and self.migrations[-1]["t_done"] is None:
            ev = self.migrations[-1]
            if sim.comms_state is not None and not sim.comms_state.connected:
                ev["connected_throughout"] = False
                ev["ticks_disconnected"] += 1
            if self.zones[ev["_to"]].contains(sim.position).all():
                ev["t_done"] = round(sim.t, 3)
                ev["duration_s"] = round(sim.t - ev["t_signal"], 3)
        every = max(1, round(10.0 / sim.dt))
        if sim.tick_count % every == 0:
            deg = sim.contacts.degree()
            self.degree_history.append([round(sim.t, 3), round(float(deg.mean()), 3),
                                        int(deg.min()), int(deg.max())])
        if sim.tick_count % max(1, round(5.0 / sim.dt)) == 0:
            self.history.append((sim.t, sim.option.copy(),
                                 float(sim.contacts.degree().mean())))

    # -- agents --------------------------------------------------------------------------

    def message_extras(self, sim: Simulation) -> dict[str, np.ndarray]:
        """Zone, detections (x, y, flag), and the sample locations known and done."""
        return {"zone": self.zone.astype(float), "detect": self.detect_msg.copy(),
                "known": self.known.copy(), "done": self.done.copy()}

    def _my_pending(self, t: float) -> np.ndarray:
        """Per agent: locations it knows of, not known done, not past their deadline, in
        its own zone, (N, S) bool (a sample request carries its deadline)."""
        live = (self.slot_t1 >= t)[None, :]
        return self.known & ~self.done & live & (self.slot_zone[None, :] == self.zone[:, None])

    def available_options(self, sim: Simulation) -> np.ndarray:
        """Sample exists while one knows a pending location (cbpa only); migrate not right
        after arriving."""
        avail = np.ones((sim.n_agents, 3), dtype=bool)
        if self.config.allocation == "kemna":
            avail[:, SAMPLE] = False
        else:
            avail[:, SAMPLE] = self._my_pending(sim.t).any(axis=1)
        avail[:, MIGRATE] = sim.t - self.arrived_t >= self.config.migrate_cooldown
        return avail

    def inputs(self, sim: Simulation, contacts: Contacts) -> np.ndarray:
        """f_search, f_sample (recomputed at value_hz), f_migrate with its coupling."""
        c = self.config
        self._gossip(contacts)
        if sim.t - self._last_value_t >= 1.0 / c.value_hz - 1e-9:
            self._update_values(sim, contacts)
        f_mig = c.f_migrate * (self.signal | self.committed)
        coupling = self.coupling_correction(sim, contacts)
        if c.allocation == "kemna":
            zero = np.zeros(sim.n_agents)
            return np.column_stack([zero, zero, f_mig]) + coupling
        kappa = np.clip(1.0 - sim.state.battery, 0.0, 1.0)
        f_bat = c.eta_battery * self.dkappa_dz * kappa
        # The allocation input acts on the search − sample difference only, so migrate
        # stays neutral (z_m ≈ 0) in normal operations and a cascade starts from there.
        x = np.clip(0.5 * (self.f_search + c.eta12 - self.f_sample) - f_bat,
                    -c.allocation_input_max, c.allocation_input_max)
        return np.column_stack([x, -x, f_mig]) + coupling

    def coupling_correction(self, sim: Simulation, contacts: Contacts) -> np.ndarray:
        """The heterogeneous-tensor social term minus the homogeneous one the runtime adds.

        Wanted (β = δ = 0): search and sample compete only on their *difference*,
        F_s = u tanh(α z_s + γ D), F_sample = u tanh(α z_sample − γ D) with
        D = Σ_k (z_ks − z_k,sample)/2 over the neighbours that are allocating, so a
        neighbour's strong migrate opinion (which lowers its search and sample opinions)
        does not push one away from migrate;
        and migrate is cooperative, F_m = u tanh(α z_m + γ_m Σ_k z_km), γ_m > 0. The runtime
        integrates u tanh(α z_j + γ Σ_k z_kj) for every j; this returns the difference,
        evaluated at the tick's start from agent i's own row and inbox (N, 3) (1/s).
        """
        c = self.config
        n = sim.n_agents
        if not len(contacts):
            return np.zeros((n, 3))
        M = contacts.neighbor_sum(contacts.z)
        p = sim.params
        al, ga, u = p.alpha[:, None], p.gamma[:, None], sim.u[:, None]
        Z = sim.Z
        # A neighbour's search − sample preference counts only while it is choosing
        # between them: not when it migrates, nor when its sample option is unavailable
        # (z_sample held at exactly 0), where "search < 0" only means "migrate > 0".
        zk = contacts.z
        allocating = (contacts.option != MIGRATE) & (zk[:, SAMPLE] != 0.0)
        D = contacts.neighbor_sum(np.where(allocating, 0.5 * (zk[:, SEARCH] - zk[:, SAMPLE]),
                                           0.0))
        wanted = np.column_stack([ga[:, 0] * D, -ga[:, 0] * D, c.gamma_migrate * M[:, MIGRATE]])
        corr = u * (np.tanh(al * Z + wanted) - np.tanh(al * Z + ga * M))
        return np.where(sim.available, corr, 0.0)

    def _gossip(self, contacts: Contacts) -> None:
        """Merge the known and done sample sets heard from neighbours."""
        if not len(contacts) or "known" not in contacts.extras:
            return
        n = self.known.shape[0]
        for key, arr in (("known", self.known), ("done", self.done)):
            cnt = np.zeros(arr.shape, dtype=np.int64)
            np.add.at(cnt, contacts.owner, contacts.extras[key].astype(np.int64))
            arr |= cnt[:n] > 0

    def _cell(self, zone: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        res = self.config.grid_resolution
        ox = np.array([z.xmin for z in self.zones])[zone]
        oy = np.array([z.ymin for z in self.zones])[zone]
        col = np.floor((xy[:, 0] - ox) / res).astype(np.int64)
        row = np.floor((xy[:, 1] - oy) / res).astype(np.int64)
        return row, col

    def _update_values(self, sim: Simulation, contacts: Contacts) -> None:
        """Belief update, MDP values, f_search and f_sample, sample targets (all local)."""
        c = self.config
        t = sim.t
        n = sim.n_agents
        dt = 0.0 if not math.isfinite(self._last_value_t) else t - self._last_value_t
        self._last_value_t = t
        bel = self.belief
        bel.relax(dt)
        pos = sim.position
        # own sensor
        phi = self.phi_true(pos, t)
        meas = np.clip(phi + self.sensor_rng.normal(0.0, c.sensor_sigma, n), 0.0, 1.0)
        det = self.detect_msg[:, 2] > 0
        meas = np.where(det, 1.0, meas)
        var = np.where(det, bel.params.detection_var, bel.params.sensor_var)
        r, col = self._cell(self.zone, pos)
        bel.observe(np.arange(n), self.zone, r, col, meas, var)
        # neighbours: in a cell without detection → 0.5 ± 0.1; detections → 1
        if len(contacts) and "detect" in contacts.extras:
            own_zone = self.zone[contacts.owner]
            dmsg = contacts.extras["detect"]
            flag = dmsg[:, 2] > 0
            xy = np.where(flag[:, None], dmsg[:, :2], contacts.position)
            r, col = self._cell(own_zone, xy)
            val = np.where(flag, 1.0, bel.params.neighbour_mean)
            v = np.where(flag, bel.params.detection_var, bel.params.neighbour_var)
            bel.observe(contacts.owner, own_zone, r, col, val, v)
        reward = mvi_reward(bel.mean[np.arange(n), self.zone], bel.var[np.arange(n), self.zone],
                            c.mvi_level)
        pend = self._my_pending(t)
        kemna = c.allocation == "kemna"
        starts = contacts.starts
        for i in range(n):
            z = int(self.zone[i])
            xs, ys = self.xs[z], self.ys[z]
            rows = slice(int(starts[i]), int(starts[i + 1]))
            nb_opt = contacts.option[rows]
            nb_zone = (contacts.extras["zone"][rows].astype(np.int64)
                       if "zone" in contacts.extras else np.full(len(nb_opt), z))
            nb_pos = contacts.position[rows]
            searchers = nb_pos[(nb_opt == SEARCH) & (nb_zone == z)]
            P = np.vstack([pos[i:i + 1], searchers])
            j2_with, V0, mask0 = self._j2(reward[i], P, xs, ys)
            self.value[i] = V0
            self._search_targets(i, V0, mask0, pos[i], nb_pos, xs, ys)
            if kemna:
                self.f_search[i] = 0.0
                mine = np.flatnonzero(pend[i] & self.own[i])
                self.target[i] = (mine[np.argmin(np.hypot(*(self.sample_xy[mine] - pos[i]).T))]
                                  if mine.size else -1)
                continue
            j2_without = self._j2(reward[i], P[1:], xs, ys)[0] if len(P) > 1 else 0.0
            self.f_search[i] = c.eta10 * (j2_with - j2_without)
            slots = np.flatnonzero(pend[i])
            if slots.size:
                # Second-order guess of the team: the neighbours already sampling, and
                # those closer to the work than i (they will find joining worth more).
                sp = self.sample_xy[slots]
                d_nb = np.hypot(nb_pos[:, None, 0] - sp[None, :, 0],
                                nb_pos[:, None, 1] - sp[None, :, 1]).min(axis=1, initial=np.inf)
                d_i = float(np.hypot(*(sp - pos[i]).T).min())
                team = (nb_zone == z) & ((nb_opt == SAMPLE)
                                         | ((nb_opt == SEARCH) & (d_nb < d_i)))
                samplers = nb_pos[team]
                marg, first = marginal_sample(pos[i], samplers, self.sample_xy[slots],
                                              dwell_m=c.sample_time * c.sample_speed,
                                              unserved_cost_m=c.unserved_cost)
                self.f_sample[i] = c.eta11 * marg
                self.target[i] = slots[first] if first >= 0 else -1
            else:
                self.f_sample[i] = 0.0
                self.target[i] = -1

    def _search_targets(self, i: int, V: np.ndarray, mask: np.ndarray, own: np.ndarray,
                        nbrs: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> None:
        """Agent i's Voronoi centroid and best MDP cell inside its own region.

        The best cell is the highest V / (1 + distance / scale) among the region's cells
        that stay within ``link_keep`` × comm range of its neighbours in the local
        minimum spanning tree of itself and the boats it hears (LMST, Li et al. 2003: if
        the comm graph is connected, the LMST links alone keep it connected), so
        searching does not tear the graph apart (fallback: the whole region). The
        dispersal target is moved into the same set.
        """
        c = self.config
        X, Y = np.meshgrid(xs, ys)
        if not mask.any():
            self.centroid_target[i] = own
            self.search_target[i] = own
            return
        self.centroid_target[i] = (X[mask].mean(), Y[mask].mean())
        ok = mask.copy()
        keep = c.link_keep * c.comm_range
        for p in local_mst_neighbours(own, nbrs):
            ok &= np.hypot(X - p[0], Y - p[1]) <= keep
        if not ok.any():
            ok = mask
        cx, cy = self.centroid_target[i]
        if not ok[min(int((cy - ys[0]) // c.grid_resolution + 0.5), len(ys) - 1),
                  min(int((cx - xs[0]) // c.grid_resolution + 0.5), len(xs) - 1)]:
            k = int(np.argmin(np.where(ok, np.hypot(X - cx, Y - cy), np.inf)))
            self.centroid_target[i] = (X.flat[k], Y.flat[k])
        score = np.where(ok, V / (1.0 + np.hypot(X - own[0], Y - own[1])
                                  / c.value_distance_scale), -np.inf)
        k = int(np.argmax(score))
        self.search_target[i] = (X.flat[k], Y.flat[k])

    def _j2(self, reward: np.ndarray, P: np.ndarray, xs: np.ndarray,
            ys: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """J̄2 of searchers at P (first = ego) on one belief; the ego's value grid and
        region mask."""
        c = self.config
        labels = voronoi_labels(P, xs, ys)
        masks = labels[None, :, :] == np.arange(len(P))[:, None, None]
        V = mdp_value(np.broadcast_to(reward, masks.shape), masks, c.mdp_depth, c.mdp_discount)
        best = best_discounted(V, masks, P, xs, ys, c.value_distance_scale)
        return float(best.sum()), V[0], masks[0]

    def configure_helm(self, sim: Simulation, ctx: HelmContext) -> None:
        """Zone gates, migrate destinations, each sampler's assigned location."""
        for z in range(2):
            self.b_migrate[z].mask = (1 - self.zone) == z
        self.b_disperse.set_targets(self.centroid_target)
        self.b_mdp.set_targets(self.search_target)
        wp, key = (self.b_own, "own") if self.config.allocation == "kemna" else (
            self.b_sample, "sample")
        slots = self._wp_slot[key]
        for i in range(sim.n_agents):
            k = int(self.target[i])
            if k >= 0 and self.done[i, k]:
                k = -1
            far = k >= 0 and wp.done[i] and math.hypot(
                *(self.sample_xy[k] - ctx.position[i])) > 0.8 * self.config.sample_radius
            if k != slots[i] or far:
                wp.set_points(i, self.sample_xy[k:k + 1] if k >= 0 else np.zeros((0, 2)))
                slots[i] = k

    # -- operator ------------------------------------------------------------------------

    def handle(self, sim: Simulation, command: Command) -> None:
        """The migration signal, to one vehicle (None: the one nearest the storm, or 0)."""
        if not isinstance(command, Signal):
            raise CommandError(f"scenario seek_sample does not accept {command.kind}")
        if command.name != "migrate":
            raise CommandError(f"unknown signal {command.name!r}; known: migrate")
        if command.agent is None:
            storm = self.active_storm(sim.t)
            if storm is None:
                i = 0
            else:
                cx, cy = storm.centre_at(sim.t)
                i = int(np.argmin(np.hypot(sim.state.x - cx, sim.state.y - cy)))
        else:
            i = sim.index_of(command.agent)
        self.arrived_t[i] = -np.inf  # the operator overrides the cooldown
        self._raise_signal(sim, i, "operator")

    # -- outputs -------------------------------------------------------------------------

    def metrics(self, sim: Simulation) -> dict[str, Any]:
        """Unsampled fraction, per-bloom times, switches, degree, migration times."""
        t = sim.t
        appeared = self.slot_t0 <= t
        total = int(appeared.sum())
        sampled = int((appeared & ~np.isnan(self.sampled_at)).sum())
        occ = appeared & self.bloom_occupied[self.slot_bloom]
        occ_total = int(occ.sum())
        occ_sampled = int((occ & ~np.isnan(self.sampled_at)).sum())
        ended = self.slot_t1 <= t
        n_ended = int(ended.sum())
        ended_sampled = int((ended & ~np.isnan(self.sampled_at)).sum())
        blooms = []
        for k, b in enumerate(self.blooms):
            if b.t0 > t:
                continue
            got = self.sampled_at[list(b.slots)]
            first = np.nanmin(got) if np.isfinite(got).any() else None
            blooms.append({
                "name": b.name, "zone": ZONE_NAMES[b.zone], "t0": round(b.t0, 3),
                "occupied": bool(self.bloom_occupied[k]),
                "detected_after_s": (None if np.isnan(self.bloom_detected[k])
                                     else round(float(self.bloom_detected[k] - b.t0), 3)),
                "first_sample_after_s": None if first is None else round(float(first - b.t0), 3),
                "sampled": int(np.isfinite(got).sum()), "samples": len(b.slots)})
        firsts = [b["first_sample_after_s"] for b in blooms if b["first_sample_after_s"]
                  is not None]
        done = [m for m in self.migrations if m["t_done"] is not None]
        deg = np.array([d[1] for d in self.degree_history]) if self.degree_history else None
        return {
            "allocation": self.config.allocation,
            "samples_appeared": total,
            "samples_taken": sampled,
            "unsampled_fraction": round(1.0 - sampled / total, 6) if total else None,
            "samples_appeared_occupied": occ_total,
            "unsampled_fraction_occupied": (round(1.0 - occ_sampled / occ_total, 6)
                                            if occ_total else None),
            "samples_ended": n_ended,
            "unsampled_fraction_ended": (round(1.0 - ended_sampled / n_ended, 6) if n_ended
                                         else None),
            "blooms": blooms,
            "first_sample_after_s_mean": (round(float(np.mean(firsts)), 3) if firsts
                                          else None),
            "option_switches": {nm: int(v) for nm, v in
                                zip(sim.names, sim.option_switches, strict=True)},
            "option_time_s": {nm: {o: round(float(v), 2) for o, v in
                                   zip(self.options, row, strict=True)}
                              for nm, row in zip(sim.names, self.option_time, strict=True)},
            "degree_history": [list(d) for d in self.degree_history],
            "mean_degree": round(float(deg.mean()), 4) if deg is not None else None,
            "migrations": [{k: v for k, v in m.items() if not k.startswith("_")}
                           for m in self.migrations],
            "migration_time_s": done[0]["duration_s"] if done else None,
            "zone": {nm: ZONE_NAMES[int(z)] for nm, z in zip(sim.names, self.zone, strict=True)},
        }

    def render(self, sim: Simulation) -> dict[str, Any]:
        """Zones, blooms, sample points, the storm, sampler lines, HUD (+ beliefs)."""
        t = sim.t
        regions: list[dict[str, Any]] = [
            {"name": f"zone {zn.name}", "points": zn.corners(), "color": "#4d4d4d",
             "fill": False} for zn in self.zones]
        objects: list[dict[str, Any]] = []
        for b in self.blooms:
            if not b.alive(t):
                continue
            regions.append({"name": b.name, "points": disc(b.x, b.y, b.radius_at(t)),
                            "color": "#ffd92f", "fill": True})
            for k in b.slots:
                taken = bool(np.isfinite(self.sampled_at[k]))
                objects.append({"name": f"{b.name}/s{k - b.slots[0] + 1}", "kind": "sample",
                                "x": round(float(self.sample_xy[k, 0]), 2),
                                "y": round(float(self.sample_xy[k, 1]), 2), "heading": 0.0,
                                "sampled": taken, "known": bool(self.known[:, k].any()),
                                "color": "#31a354" if taken else "#e31a1c"})
        storm = self.active_storm(t)
        if storm is not None:
            cx, cy = storm.centre_at(t)
            regions.append({"name": "storm", "points": disc(float(cx), float(cy), storm.radius),
                            "color": "#3f007d", "fill": True})
            objects.append({"name": "storm", "kind": "storm", "x": round(float(cx), 2),
                            "y": round(float(cy), 2), "radius": storm.radius,
                            "heading": round(math.degrees(math.atan2(*storm.velocity)) % 360, 2),
                            "color": "#3f007d"})
        lines = []
        for i, name in enumerate(sim.names):
            k = int(self.target[i])
            wanted = SEARCH if self.config.allocation == "kemna" else SAMPLE
            if k >= 0 and sim.option[i] == wanted:
                lines.append({"name": f"{name} sample", "color": "#d62728",
                              "points": [[float(sim.state.x[i]), float(sim.state.y[i])],
                                         self.sample_xy[k].round(2).tolist()]})
        mig = self.migrations[-1] if self.migrations else None
        state = ("none" if mig is None else
                 f"{mig['from']}→{mig['to']} done in {mig['duration_s']:.0f} s"
                 if mig["t_done"] is not None else f"{mig['from']}→{mig['to']} under way")
        counts = {zn.name: int((self.zone == z).sum()) for z, zn in enumerate(self.zones)}
        xmin = min(z.xmin for z in self.zones) - 30
        xmax = max(z.xmax for z in self.zones) + 30
        ymin = min(z.ymin for z in self.zones) - 30
        ymax = max(z.ymax for z in self.zones) + 30
        out: dict[str, Any] = {
            "regions": regions, "objects": objects, "lines": lines,
            "bounds": [xmin, ymin, xmax, ymax],
            "hud": {"zone": counts, "migration": state, "storm": storm is not None,
                    "signals": [n for n, s in zip(sim.names, self.signal, strict=True) if s],
                    "allocation": self.config.allocation},
        }
        if self.render_belief:
            z = int(np.bincount(self.zone, minlength=2).argmax())
            zn = self.zones[z]
            out["belief"] = {
                "zone": zn.name, "origin": [zn.xmin, zn.ymin],
                "resolution": self.config.grid_resolution, "shape": list(self.grid_shape),
                "mean": {nm: np.round(self.belief.mean[i, z], 3).ravel().tolist()
                         for i, nm in enumerate(sim.names)}}
        return out

    def plots(self, sim: Simulation, outdir: Path) -> list[Path]:
        """Options per vehicle over time and the mean network degree."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        outdir.mkdir(parents=True, exist_ok=True)
        fig, (ax, ax2) = plt.subplots(2, 1, figsize=(9, 5.5), dpi=120, sharex=True,
                                      gridspec_kw={"height_ratios": [3, 1]})
        if self.history:
            ts = np.array([h[0] for h in self.history]) / 60.0
            opt = np.array([h[1] for h in self.history])
            for j, color in enumerate(self.option_colors):
                for i in range(sim.n_agents):
                    m = opt[:, i] == j
                    ax.scatter(ts[m], np.full(m.sum(), i), s=6, color=color, marker="s",
                               label=self.options[j] if i == 0 else None)
            ax2.plot(ts, [h[2] for h in self.history], color="#333333")
        ax.set_yticks(range(sim.n_agents), sim.names)
        ax.legend(loc="upper right", ncol=3, frameon=False)
        ax.set_title("Option of each vehicle")
        ax2.set_ylabel("mean degree")
        ax2.set_xlabel("mission time (min)")
        fig.tight_layout()
        png = outdir / "seek_sample_options.png"
        fig.savefig(png)
        plt.close(fig)
        return [png]


__all__ = ["MIGRATE", "SAMPLE", "SEARCH", "Bloom", "SeekSampleConfig", "SeekSampleScenario",
           "Storm", "Zone"]
