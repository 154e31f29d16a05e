"""USV dynamics for the simulated fleet, after MOOS-IvP's uSimMarine and pMarinePID.

Each tick the helm's desired heading and speed go through a controller and a plant,
vectorised over the fleet:

* **Controller** (as pMarinePID): rudder (%) from a PID on the heading error, taken the
  short way round; thrust (%) from the inverse thrust map of the desired speed plus a
  small PI correction on the speed error.
* **Speed** (as uSimMarine's SimEngine): the thrust map gives the speed the thrust holds
  in a straight line; a turn costs speed in proportion to the rudder
  (``speed · (1 − |rudder|/100 · turn_speed_loss)``); the change is limited by
  ``max_acceleration`` and ``max_deceleration``. Where uSimMarine jumps straight to the
  new speed when no acceleration limit is set, we lag it through a first-order response
  with ``speed_time_constant`` (the Heron's 5.2 s gives 12 s from rest to 90 % speed);
  a time constant of 0 is uSimMarine's instant response.
* **Heading**: the turn rate is ``rudder/100 · turn_rate · thrust/50`` (deg/s): full
  rudder at 50 % thrust turns at ``turn_rate``, full thrust at twice that, no thrust or
  no way on not at all — uSimMarine's thrust-scaled turn.
* **Position**: mid-point rule with the mean of the old and new speed and heading.
* **Battery**: electrical power P(v) = hotel_power + drag_power_coeff · v³ (W), so
  patrolling fast costs far more than loitering; a boat at 0 % coasts to a stop.

Units: metres, seconds, nautical degrees (0 = north, clockwise), m/s, thrust and rudder
in percent, energy in Wh.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "HERON",
    "MODELS",
    "SR_SURVEYOR",
    "USIM_MARINE",
    "WAMV",
    "FleetDynamics",
    "FleetState",
    "USVModel",
    "get_model",
]

_MAX_DT = 60.0  # s; one step longer than this is a caller bug, not a physics question
_STOPPED = 0.005  # m/s; a lagged speed decays forever, so below this with no thrust is rest


@dataclass(frozen=True)
class USVModel:
    """Parameters of one kind of USV: plant, controllers and battery.

    Attributes:
        name: short identifier used in scenario files ("heron", "sr_surveyor", ...).
        max_speed: highest speed the helm may ask for (m/s); desired speeds are clipped.
        thrust_map: (thrust %, speed m/s) pairs, thrust strictly increasing from 0 to at
            most 100, speed non-decreasing from 0; piecewise linear between points and
            flat beyond the last (as uSimMarine's ``thrust_map``).
        turn_rate: uSimMarine ``turn_rate`` (deg/s at full rudder and 50 % thrust,
            0..100); full rudder at full thrust turns at twice this.
        turn_speed_loss: fraction of speed lost at full rudder (0..1).
        max_acceleration: speed increase limit (m/s²); None for no limit, in which case
            the speed follows a first-order lag with ``speed_time_constant``.
        max_deceleration: speed decrease limit (m/s²); None for no limit.
        speed_time_constant: first-order speed time constant (s) used when
            ``max_acceleration`` is None; 0 jumps to the new speed at once.
        max_rudder: rudder limit (%, 0..100).
        heading_kp: heading PID proportional gain (% rudder per degree of error).
        heading_ki: heading PID integral gain (% rudder per degree-second).
        heading_kd: heading PID derivative gain on the measured turn rate
            (% rudder per deg/s); acting on the measurement avoids a kick when the
            desired heading jumps.
        heading_integral_limit: clamp on the integral term (% rudder).
        speed_kp: speed PI proportional gain (% thrust per m/s of error).
        speed_ki: speed PI integral gain (% thrust per m/s·s of error).
        speed_integral_limit: clamp on the integral term (% thrust).
        speed_integral_window: the speed integral only accumulates while the speed error
            is inside ±this (m/s), so a long acceleration does not wind it up.
        battery_capacity_wh: usable battery energy (Wh).
        hotel_power_w: power drawn by electronics whatever the speed (W).
        drag_power_coeff: propulsion power per (m/s)³ (W·s³/m³).
    """

    name: str
    max_speed: float
    thrust_map: tuple[tuple[float, float], ...]
    turn_rate: float
    turn_speed_loss: float = 0.85
    max_acceleration: float | None = None
    max_deceleration: float | None = 0.5
    speed_time_constant: float = 0.0
    max_rudder: float = 100.0
    heading_kp: float = 1.2
    heading_ki: float = 0.0
    heading_kd: float = 0.1
    heading_integral_limit: float = 20.0
    speed_kp: float = 5.0
    speed_ki: float = 0.5
    speed_integral_limit: float = 5.0
    speed_integral_window: float = 0.2
    battery_capacity_wh: float = 400.0
    hotel_power_w: float = 20.0
    drag_power_coeff: float = 40.0

    def __post_init__(self) -> None:
        def check(name: str, value: float, lo: float, hi: float = math.inf) -> None:
            if not (math.isfinite(value) and lo <= value <= hi):
                raise ValueError(f"USVModel.{name} must be in [{lo}, {hi}], got {value!r}")

        if not self.name:
            raise ValueError("USVModel.name must be a non-empty string")
        if not (math.isfinite(self.max_speed) and self.max_speed > 0):
            raise ValueError(f"USVModel.max_speed must be > 0 m/s, got {self.max_speed!r}")
        check("turn_rate", self.turn_rate, 0.0, 100.0)
        check("turn_speed_loss", self.turn_speed_loss, 0.0, 1.0)
        for name in ("max_acceleration", "max_deceleration"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"USVModel.{name} must be > 0 m/s² or None, got {value!r}")
        check("speed_time_constant", self.speed_time_constant, 0.0)
        check("max_rudder", self.max_rudder, 0.0, 100.0)
        for name in ("heading_kp", "heading_ki", "heading_kd", "heading_integral_limit",
                     "speed_kp", "speed_ki", "speed_integral_limit", "speed_integral_window",
                     "hotel_power_w", "drag_power_coeff"):
            check(name, getattr(self, name), 0.0)
        if not (math.isfinite(self.battery_capacity_wh) and self.battery_capacity_wh > 0):
            raise ValueError(
                f"USVModel.battery_capacity_wh must be > 0 Wh, got {self.battery_capacity_wh!r}"
            )
        tm = np.asarray(self.thrust_map, dtype=float)
        if tm.ndim != 2 or tm.shape[1] != 2 or tm.shape[0] < 2 or not np.all(np.isfinite(tm)):
            raise ValueError("USVModel.thrust_map must be two or more finite (thrust, speed) pairs")
        if tm[0, 0] != 0.0 or tm[0, 1] != 0.0:
            raise ValueError("USVModel.thrust_map must start at (0, 0): no thrust, no speed")
        if np.any(np.diff(tm[:, 0]) <= 0) or tm[-1, 0] > 100.0:
            raise ValueError("USVModel.thrust_map thrusts must increase strictly within 0..100 %")
        if np.any(np.diff(tm[:, 1]) < 0):
            raise ValueError("USVModel.thrust_map speeds must not decrease with thrust")
        if tm[-1, 1] <= 0:
            raise ValueError("USVModel.thrust_map must reach a positive speed")

    # -- the thrust map and its inverse ------------------------------------------------
    def _map_points(self) -> tuple[np.ndarray, np.ndarray]:
        tm = np.asarray(self.thrust_map, dtype=float)
        return tm[:, 0], tm[:, 1]

    def _inverse_points(self) -> tuple[np.ndarray, np.ndarray]:
        """(speed, thrust) knots of the inverse map: the least thrust for each speed."""
        thrust, speed = self._map_points()
        keep = np.concatenate([[True], np.diff(speed) > 0])  # drop flat stretches
        return speed[keep], thrust[keep]

    def speed_for_thrust(self, thrust: np.ndarray | float) -> np.ndarray:
        """Straight-line steady speed (m/s) that ``thrust`` (%) holds."""
        t, s = self._map_points()
        return np.interp(np.clip(thrust, 0.0, 100.0), t, s)

    def thrust_for_speed(self, speed: np.ndarray | float) -> np.ndarray:
        """Least thrust (%) whose steady speed is ``speed`` (m/s); clipped to the map."""
        s, t = self._inverse_points()
        return np.interp(speed, s, t)

    @property
    def full_thrust_speed(self) -> float:
        """Steady speed at 100 % thrust (m/s)."""
        return float(self.speed_for_thrust(100.0))

    @property
    def max_turn_rate(self) -> float:
        """Fastest possible turn (deg/s): full rudder at full thrust."""
        return self.turn_rate * (self.max_rudder / 100.0) * 2.0

    def power_w(self, speed: np.ndarray | float) -> np.ndarray:
        """Electrical power draw P(v) = hotel + k·v³ (W) at ``speed`` (m/s)."""
        v = np.asarray(speed, dtype=float)
        return self.hotel_power_w + self.drag_power_coeff * v**3

    def endurance_h(self, speed: float) -> float:
        """Hours from a full battery to empty at a constant ``speed`` (m/s)."""
        return float(self.battery_capacity_wh / self.power_w(speed))


# The Aquaticus Heron as MIT simulates it: 2.0 m/s, thrust map [0, 40, 100] → [0, 1, 2],
# turn_rate 60, turn loss 0.85, 0.5 m/s² braking, no acceleration limit (we lag it so that
# rest → 90 % speed takes 12 s). Battery: Clearpath quotes a ~400 Wh pack; with 20 W hotel
# load and 40 W/(m/s)³ it lasts 1.2 h flat out at 2 m/s, 6.7 h at 1 m/s, 19 h loitering
# at 0.3 m/s, so a 30-minute HVU mission patrolling at 1.6–2.0 m/s uses 23–43 % of it.
HERON = USVModel(
    name="heron",
    max_speed=2.0,
    thrust_map=((0.0, 0.0), (40.0, 1.0), (100.0, 2.0)),
    turn_rate=60.0,
    turn_speed_loss=0.85,
    max_acceleration=None,
    max_deceleration=0.5,
    speed_time_constant=12.0 / math.log(10.0),
    battery_capacity_wh=400.0,
    hotel_power_w=20.0,
    drag_power_coeff=40.0,
)

# SeaRobotics SR-Surveyor M1.8: 3.0 m/s, turn_rate 10, 0.15 m/s² up, 0.25 m/s² down.
# The linear thrust map, the milder turn loss, the stiffer heading gain (its turns are
# slow) and the 1.8 kWh battery are our own plausible choices, not published figures.
SR_SURVEYOR = USVModel(
    name="sr_surveyor",
    max_speed=3.0,
    thrust_map=((0.0, 0.0), (100.0, 3.0)),
    turn_rate=10.0,
    turn_speed_loss=0.5,
    max_acceleration=0.15,
    max_deceleration=0.25,
    heading_kp=2.0,
    battery_capacity_wh=1800.0,
    hotel_power_w=60.0,
    drag_power_coeff=35.0,
)

# WAM-V 16 (the high-value unit): a 5 m catamaran. Our estimates, not published figures:
# ~2.5 m/s top speed, slow turns (at most 30 °/s), gentle acceleration and braking, and a
# 4 kWh battery with 100 W hotel load.
WAMV = USVModel(
    name="wamv",
    max_speed=2.5,
    thrust_map=((0.0, 0.0), (100.0, 2.5)),
    turn_rate=15.0,
    turn_speed_loss=0.5,
    max_acceleration=0.25,
    max_deceleration=0.35,
    heading_kp=2.0,
    battery_capacity_wh=4000.0,
    hotel_power_w=100.0,
    drag_power_coeff=80.0,
)

# uSimMarine's own defaults (turn_rate 70, thrust map 0:0 … 100:5, 0.5 m/s² braking, no
# acceleration limit, instant speed response); the battery is the Heron's.
USIM_MARINE = USVModel(
    name="usim_marine",
    max_speed=5.0,
    thrust_map=((0.0, 0.0), (20.0, 1.0), (40.0, 2.0), (60.0, 3.0), (80.0, 5.0), (100.0, 5.0)),
    turn_rate=70.0,
    max_acceleration=None,
    max_deceleration=0.5,
    speed_time_constant=0.0,
)

MODELS: dict[str, USVModel] = {m.name: m for m in (HERON, SR_SURVEYOR, WAMV, USIM_MARINE)}
"""The preset models by name."""


def get_model(name: str) -> USVModel:
    """The preset model called ``name`` (see :data:`MODELS`)."""
    try:
        return MODELS[name]
    except KeyError:
        raise ValueError(
            f"unknown USV model {name!r}; known models: {', '.join(sorted(MODELS))}"
        ) from None


def _all(mask: np.ndarray) -> bool:
    """``mask.all()``; for a few boats a Python list answers sooner than numpy."""
    return False not in mask.tolist() if mask.shape[0] <= 32 else bool(mask.all())


def _any(mask: np.ndarray) -> bool:
    """``mask.any()``, as :func:`_all`."""
    return True in mask.tolist() if mask.shape[0] <= 32 else bool(mask.any())


def _finite_vector(name: str, value: np.ndarray | float, n: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (got NaN or infinity)")
    return arr


@dataclass
class FleetState:
    """The physical state of N simulated USVs, as fleet arrays (each (N,)).

    Attributes:
        x: east position (m).
        y: north position (m).
        heading: nautical degrees in [0, 360).
        speed: speed through the water (m/s, ≥ 0).
        thrust: last thrust command (%, 0..100).
        rudder: last rudder command (%, −100..100; positive turns right).
        battery: fraction of battery energy remaining (0..1).
        energy_wh: energy used since the state was made (Wh).
        yaw_rate: last turn rate (deg/s, positive to the right).
        heading_integral: heading PID integral term (% rudder).
        speed_integral: speed PI integral term (% thrust).
    """

    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    thrust: np.ndarray
    rudder: np.ndarray
    battery: np.ndarray
    energy_wh: np.ndarray
    yaw_rate: np.ndarray = field(default_factory=lambda: np.zeros(0))
    heading_integral: np.ndarray = field(default_factory=lambda: np.zeros(0))
    speed_integral: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        n = np.asarray(self.x).shape[0]
        for name in ("yaw_rate", "heading_integral", "speed_integral"):
            if np.asarray(getattr(self, name)).shape[0] == 0 and n:
                setattr(self, name, np.zeros(n))
        for name in ("x", "y", "heading", "speed", "thrust", "rudder", "battery", "energy_wh",
                     "yaw_rate", "heading_integral", "speed_integral"):
            setattr(self, name, _finite_vector(name, getattr(self, name), n).copy())
        if np.any(self.speed < 0):
            raise ValueError("speed must be ≥ 0 m/s")
        if np.any((self.battery < 0) | (self.battery > 1)):
            raise ValueError("battery must be a fraction in [0, 1]")
        self.heading = np.mod(self.heading, 360.0)
        self.heading[self.heading >= 360.0] = 0.0

    @classmethod
    def at(
        cls,
        positions: np.ndarray,
        headings: np.ndarray | float,
        battery: np.ndarray | float = 1.0,
    ) -> FleetState:
        """Boats at rest at ``positions`` (N, 2) m, facing ``headings`` (deg)."""
        p = np.asarray(positions, dtype=float)
        if p.ndim != 2 or p.shape[1] != 2:
            raise ValueError(f"positions must have shape (N, 2), got {p.shape}")
        n = p.shape[0]
        z = np.zeros(n)
        return cls(
            x=p[:, 0], y=p[:, 1], heading=_finite_vector("headings", headings, n),
            speed=z, thrust=z, rudder=z, battery=_finite_vector("battery", battery, n),
            energy_wh=z,
        )

    @property
    def n(self) -> int:
        """Number of vehicles."""
        return int(self.x.shape[0])

    @property
    def positions(self) -> np.ndarray:
        """(N, 2) x east, y north (m), a new array."""
        return np.column_stack([self.x, self.y])

    def copy(self) -> FleetState:
        """An independent copy."""
        return FleetState(**{k: np.copy(v) for k, v in self.__dict__.items()})


class FleetDynamics:
    """Steps the controllers and the plant of a fleet of (possibly mixed) USV models.

    Per-vehicle parameters are gathered into (N,) arrays once (an array operand is
    cheaper for numpy than a Python float); thrust-map lookups run once per distinct
    model with knots prepared up front. Constants that depend on the step length (the
    speed lag's exp(−dt/τ), the acceleration limits times dt) are kept for the last dt,
    so a fixed-step loop computes them once. ``models[i]`` is vehicle i's model.

    :meth:`step` validates its inputs; :meth:`step_unchecked` is the same update for
    callers that already hold clean arrays (the game loop), at a fraction of the cost
    for a small fleet. A fleet of one model of up to ``_LOOP_MAX_BOATS`` vehicles is
    stepped by a plain loop over the boats, which computes the array update to the bit
    (numpy's per-call cost dominates arrays of a few elements).
    """

    def __init__(self, models: Sequence[USVModel]) -> None:
        models = list(models)
        for i, m in enumerate(models):
            if not isinstance(m, USVModel):
                raise ValueError(f"models[{i}] must be a USVModel, got {type(m).__name__}")
        self.models: tuple[USVModel, ...] = tuple(models)
        self.n_agents = len(models)

        # One (model, index) group per distinct model; a homogeneous fleet uses a slice
        # so the lookups need no fancy indexing.
        groups: dict[USVModel, list[int]] = {}
        for i, m in enumerate(models):
            groups.setdefault(m, []).append(i)
        self._uniform = len(groups) == 1

        def arr(get: Callable[[USVModel], float]) -> np.ndarray:
            return np.array([get(m) for m in models], dtype=float)

        self._max_speed = arr(lambda m: m.max_speed)
        self._turn_rate = arr(lambda m: m.turn_rate)
        self._turn_loss = arr(lambda m: m.turn_speed_loss)
        self._max_acc = arr(lambda m: math.inf if m.max_acceleration is None
                            else m.max_acceleration)
        self._max_dec = arr(lambda m: math.inf if m.max_deceleration is None
                            else m.max_deceleration)
        self._tau = arr(lambda m: m.speed_time_constant if m.max_acceleration is None else 0.0)
        self._max_rudder = arr(lambda m: m.max_rudder)
        self._hkp = arr(lambda m: m.heading_kp)
        self._hki = arr(lambda m: m.heading_ki)
        self._hkd = arr(lambda m: m.heading_kd)
        self._hlim = arr(lambda m: m.heading_integral_limit)
        self._skp = arr(lambda m: m.speed_kp)
        self._ski = arr(lambda m: m.speed_ki)
        self._slim = arr(lambda m: m.speed_integral_limit)
        self._swin = arr(lambda m: m.speed_integral_window)
        self._cap = arr(lambda m: m.battery_capacity_wh)
        self._hotel = arr(lambda m: m.hotel_power_w)
        self._drag = arr(lambda m: m.drag_power_coeff)
        self._lagged = bool(np.any(self._tau > 0))
        self._neg_hlim, self._neg_max_rudder, self._neg_slim = (
            -self._hlim, -self._max_rudder, -self._slim)
        self._acc_limited = any(m.max_acceleration is not None for m in models)
        self._dec_limited = any(m.max_deceleration is not None for m in models)
        # (model's thrust knots, speed knots, inverse speed knots, inverse thrust knots)
        self._groups: list[tuple[slice | np.ndarray, np.ndarray, np.ndarray,
                                 np.ndarray, np.ndarray]] = []
        for m, ix in groups.items():
            t, v, vi, ti = (np.ascontiguousarray(a) for a in (*m._map_points(),
                                                               *m._inverse_points()))
            self._groups.append((slice(None) if self._uniform else np.array(ix), t, v, vi, ti))
        self._zeros = np.zeros(self.n_agents)
        self._loop = _LoopModel.of(models[0]) if (
            self._uniform and 0 < self.n_agents <= _LOOP_MAX_BOATS) else None
        self._dt_consts: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._loop_consts: tuple[float, float, float, float] | None = None

    def _speed_for_thrust(self, thrust: np.ndarray) -> np.ndarray:
        """Steady speed (m/s) of each vehicle at ``thrust`` (%, already within 0..100)."""
        if self._uniform:
            _, t, v, _, _ = self._groups[0]
            return np.interp(thrust, t, v)
        out = np.empty_like(thrust)
        for ix, t, v, _, _ in self._groups:
            out[ix] = np.interp(thrust[ix], t, v)
        return out

    def _thrust_for_speed(self, speed: np.ndarray) -> np.ndarray:
        """Least thrust (%) of each vehicle for the steady ``speed`` (m/s)."""
        if self._uniform:
            _, _, _, vi, ti = self._groups[0]
            return np.interp(speed, vi, ti)
        out = np.empty_like(speed)
        for ix, _, _, vi, ti in self._groups:
            out[ix] = np.interp(speed[ix], vi, ti)
        return out

    def _consts_for(self, dt: float) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """(dt, exp(−dt/τ), max_deceleration·dt, max_acceleration·dt) for this dt."""
        c = self._dt_consts
        if c is not None and c[0] == dt:
            return c
        with np.errstate(divide="ignore"):
            keep = np.exp(-dt / self._tau)  # τ = 0 gives exp(−inf) = 0: instant
        c = (dt, keep, self._max_dec * dt, self._max_acc * dt)
        self._dt_consts = c
        return c

    def _drain(self, state: FleetState, v_avg: np.ndarray, dt: float) -> None:
        """Battery: P(v) = hotel + k·v³ at the step's mean speed while charge is left."""
        need = (self._hotel + self._drag * v_avg**3) * dt / 3600.0
        cap = self._cap
        battery = state.battery
        empty = need >= battery * cap
        if _any(empty):
            state.energy_wh += np.where(empty, battery * cap, need)
            state.battery = np.where(empty, self._zeros,
                                     np.minimum(np.maximum(battery - need / cap, 0.0), 1.0))
        else:
            state.energy_wh += need
            state.battery = np.minimum(np.maximum(battery - need / cap, 0.0), 1.0)

    def step(
        self,
        state: FleetState,
        desired_heading: np.ndarray,
        desired_speed: np.ndarray,
        dt: float,
        *,
        enabled: np.ndarray | None = None,
    ) -> None:
        """Advance ``state`` by ``dt`` seconds in place.

        Args:
            state: the fleet's state, N vehicles (same order as the models).
            desired_heading: the helm's heading (nautical degrees, any finite value), (N,).
            desired_speed: the helm's speed (m/s), clipped to 0..max_speed, (N,).
            dt: time step (s), 0 < dt ≤ 60.
            enabled: (N,) bool; a False vehicle (held, or killed) gets no thrust or
                rudder and coasts to a stop. Vehicles with an empty battery are always
                disabled.

        Raises:
            ValueError: NaN or infinite desired values, wrong shapes, or a bad dt.
        """
        n = self.n_agents
        if state.n != n:
            raise ValueError(f"state has {state.n} vehicles, the dynamics {n}")
        if not (math.isfinite(dt) and 0.0 < dt <= _MAX_DT):
            raise ValueError(f"dt must be in (0, {_MAX_DT}] s, got {dt!r}")
        want_h = _finite_vector("desired_heading", desired_heading, n)
        want_v = _finite_vector("desired_speed", desired_speed, n)
        en = None
        if enabled is not None:
            en = np.asarray(enabled)
            if en.shape != (n,):
                raise ValueError(f"enabled must have shape ({n},), got {en.shape}")
            en = en.astype(bool)
        self.step_unchecked(state, want_h, want_v, float(dt), enabled=en)

    def step_unchecked(
        self,
        state: FleetState,
        desired_heading: np.ndarray,
        desired_speed: np.ndarray,
        dt: float,
        *,
        enabled: np.ndarray | None = None,
    ) -> None:
        """:meth:`step` without checking its inputs, for callers that hold clean arrays.

        The caller guarantees what :meth:`step` checks: ``state`` has N vehicles,
        ``desired_heading`` (deg) and ``desired_speed`` (m/s) are finite float (N,)
        arrays, ``enabled`` is None or a bool (N,) array, and 0 < ``dt`` ≤ 60 s. The
        update is exactly :meth:`step`'s.
        """
        if self._loop is not None:
            self._step_loop(state, desired_heading, desired_speed, dt, enabled)
            return
        h, v = state.heading, state.speed
        zero = self._zeros  # np.where picks from an array faster than from a float
        _, keep, dec_dt, acc_dt = self._consts_for(dt)
        want_h = np.mod(desired_heading, 360.0)
        want_v = np.minimum(np.maximum(desired_speed, 0.0), self._max_speed)
        on = state.battery > 0.0
        if enabled is not None:
            on &= enabled
        all_on = _all(on)

        # Heading PID (pMarinePID): error the short way round, in [−180, 180).
        err = np.mod(want_h - h + 180.0, 360.0) - 180.0
        h_int = np.minimum(np.maximum(state.heading_integral + self._hki * err * dt,
                                      self._neg_hlim), self._hlim)
        rudder = np.minimum(np.maximum(self._hkp * err + h_int - self._hkd * state.yaw_rate,
                                       self._neg_max_rudder), self._max_rudder)

        # Speed: feed-forward through the inverse thrust map plus a small PI correction.
        v_err = want_v - v
        s_old = state.speed_integral
        s_int = np.where(np.abs(v_err) < self._swin,
                         np.minimum(np.maximum(s_old + self._ski * v_err * dt, self._neg_slim),
                                    self._slim),
                         s_old)
        moving = want_v > 0.0
        thrust = np.where(moving,
                          np.minimum(np.maximum(self._thrust_for_speed(want_v)
                                                + self._skp * v_err + s_int, 0.0), 100.0),
                          zero)

        # A held or flat boat gets no commands and its controllers restart from zero.
        if all_on:
            s_int = np.where(moving, s_int, zero)
        else:
            rudder = np.where(on, rudder, zero)
            thrust = np.where(on, thrust, zero)
            h_int = np.where(on, h_int, zero)
            s_int = np.where(on & moving, s_int, zero)

        # Speed response (SimEngine::propagateSpeed): thrust map, turn loss, limits.
        target = self._speed_for_thrust(thrust) * (1.0 - np.abs(rudder) / 100.0
                                                   * self._turn_loss)
        new_v = target + (v - target) * keep if self._lagged else target
        if self._dec_limited:
            new_v = np.maximum(new_v, v - dec_dt)
        if self._acc_limited:
            new_v = np.minimum(new_v, v + acc_dt)
        new_v = np.where((new_v < _STOPPED) & (target <= 0.0), zero, new_v)
        np.maximum(new_v, 0.0, out=new_v)

        # Heading (SimEngine::propagateHeading): thrust-scaled turn, none without way on.
        yaw_rate = np.where(new_v > 0.0, rudder / 100.0 * self._turn_rate * thrust / 50.0, zero)
        turn = yaw_rate * dt
        new_h = np.mod(h + turn, 360.0)
        new_h = np.where(new_h >= 360.0, zero, new_h)  # mod of a tiny negative rounds to 360

        # Position: mid-point of speed and heading over the step.
        mid = np.radians(h + 0.5 * turn)
        v_avg = 0.5 * (v + new_v)
        state.x += v_avg * np.sin(mid) * dt
        state.y += v_avg * np.cos(mid) * dt

        self._drain(state, v_avg, dt)
        state.heading = new_h
        state.speed = new_v
        state.thrust = thrust
        state.rudder = rudder
        state.yaw_rate = yaw_rate
        state.heading_integral = h_int
        state.speed_integral = s_int

    def _step_loop(self, state: FleetState, desired_heading: np.ndarray,
                   desired_speed: np.ndarray, dt: float, enabled: np.ndarray | None) -> None:
        """The update of :meth:`step_unchecked` as a loop over the boats (one model).

        For a handful of boats plain float arithmetic beats numpy's per-call cost. It
        is the array update to the bit: the same operations in the same order, max/min
        written to pick the second operand on ties as np.maximum/np.minimum do (that
        only decides the sign of a zero), np.interp as numpy computes it, sin and cos
        from the math module (equal to numpy's), and the battery the same way but for v³,
        which numpy's power computes.
        """
        m = self._loop
        assert m is not None
        _, keep, dec_dt, acc_dt = self._loop_consts_for(dt)
        lagged, dec_limited, acc_limited = self._lagged, self._dec_limited, self._acc_limited
        H, V = state.heading.tolist(), state.speed.tolist()
        HI, SI, YR = (state.heading_integral.tolist(), state.speed_integral.tolist(),
                      state.yaw_rate.tolist())
        B = state.battery.tolist()
        DH, DS = desired_heading.tolist(), desired_speed.tolist()
        EN = None if enabled is None else enabled.tolist()
        sin, cos, radians = math.sin, math.cos, math.radians
        # the model's parameters as locals: read once per step, not once per boat
        max_speed, hki, hkp, hkd = m.max_speed, m.hki, m.hkp, m.hkd
        hlim, neg_hlim, max_rudder, neg_max_rudder = m.hlim, m.neg_hlim, m.max_rudder, (
            m.neg_max_rudder)
        swin, ski, skp, slim, neg_slim = m.swin, m.ski, m.skp, m.slim, m.neg_slim
        inv_speed, inv_thrust, inv_slope = m.inv_speed, m.inv_thrust, m.inv_slope
        map_thrust, map_speed, map_slope = m.thrust, m.speed, m.slope
        turn_loss, turn_rate = m.turn_loss, m.turn_rate
        rows = []  # per boat: (dx, dy, heading, speed, thrust, rudder, yaw, h_int, s_int, v_avg)
        for i in range(len(H)):
            h, v = H[i], V[i]
            wh = DH[i] % 360.0
            wv = DS[i] if DS[i] > 0.0 else 0.0
            wv = wv if wv < max_speed else max_speed
            on = B[i] > 0.0 and (EN is None or EN[i])
            # heading PID
            err = (wh - h + 180.0) % 360.0 - 180.0
            x = HI[i] + hki * err * dt
            x = x if x > neg_hlim else neg_hlim
            h_int = x if x < hlim else hlim
            x = hkp * err + h_int - hkd * YR[i]
            x = x if x > neg_max_rudder else neg_max_rudder
            rudder = x if x < max_rudder else max_rudder
            # speed feed-forward and PI
            v_err = wv - v
            s_int = SI[i]
            if abs(v_err) < swin:
                x = s_int + ski * v_err * dt
                x = x if x > neg_slim else neg_slim
                s_int = x if x < slim else slim
            moving = wv > 0.0
            if moving:
                x = _interp(wv, inv_speed, inv_thrust, inv_slope) + skp * v_err + s_int
                x = x if x > 0.0 else 0.0
                thrust = x if x < 100.0 else 100.0
            else:
                thrust = 0.0
            if not on:
                rudder = thrust = h_int = 0.0
            if not (on and moving):
                s_int = 0.0
            # speed response
            target = _interp(thrust, map_thrust, map_speed, map_slope) * (
                1.0 - abs(rudder) / 100.0 * turn_loss)
            w = target + (v - target) * keep if lagged else target
            if dec_limited:
                x = v - dec_dt
                w = w if w > x else x
            if acc_limited:
                x = v + acc_dt
                w = w if w < x else x
            if w < _STOPPED and target <= 0.0:
                w = 0.0
            w = w if w > 0.0 else 0.0
            # heading and position
            yaw = rudder / 100.0 * turn_rate * thrust / 50.0 if w > 0.0 else 0.0
            turn = yaw * dt
            new_h = (h + turn) % 360.0
            if new_h >= 360.0:
                new_h = 0.0
            mid = radians(h + 0.5 * turn)
            v_avg = 0.5 * (v + w)
            rows.append((v_avg * sin(mid) * dt, v_avg * cos(mid) * dt, new_h, w, thrust, rudder,
                         yaw, h_int, s_int, v_avg))
        dx, dy, nh, nv, th, ru, yr, hi, si, va = zip(*rows, strict=True)
        state.x += np.array(dx)
        state.y += np.array(dy)
        # _drain() on lists: v³ from numpy's power (whose values differ from math's)
        cube = (np.array(va) ** 3).tolist()
        hotel, drag, cap = m.hotel, m.drag, m.cap
        energy, battery = [], []
        for b, e, c in zip(B, state.energy_wh.tolist(), cube, strict=True):
            need = (hotel + drag * c) * dt / 3600.0
            if need >= b * cap:
                energy.append(e + b * cap)
                battery.append(0.0)
            else:
                energy.append(e + need)
                x = b - need / cap
                x = x if x > 0.0 else 0.0
                battery.append(x if x < 1.0 else 1.0)
        state.energy_wh[:] = energy
        state.battery = np.array(battery)
        state.heading = np.array(nh)
        state.speed = np.array(nv)
        state.thrust = np.array(th)
        state.rudder = np.array(ru)
        state.yaw_rate = np.array(yr)
        state.heading_integral = np.array(hi)
        state.speed_integral = np.array(si)

    def _loop_consts_for(self, dt: float) -> tuple[float, float, float, float]:
        """:meth:`_consts_for` as Python floats (one model: every entry is the same)."""
        c = self._loop_consts
        if c is not None and c[0] == dt:
            return c
        _, keep, dec, acc = self._consts_for(dt)
        c = (dt, float(keep[0]), float(dec[0]), float(acc[0]))
        self._loop_consts = c
        return c


_LOOP_MAX_BOATS = 12
"""Fleets of one model up to this size step in the per-boat loop: measured 3× faster
than the array update for 2 boats, 2× for 6, 1.4× for 12, even at about 18."""


def _interp(x: float, xp: list[float], fp: list[float], slope: list[float]) -> float:
    """np.interp(x, xp, fp) for one finite x, computed as numpy computes it."""
    if x > xp[-1]:
        return fp[-1]
    if x < xp[0]:
        return fp[0]
    j = 0
    last = len(xp) - 1
    while j < last and xp[j + 1] <= x:
        j += 1
    if j == last or xp[j] == x:
        return fp[j]
    return slope[j] * (x - xp[j]) + fp[j]


@dataclass(frozen=True)
class _LoopModel:
    """One model's parameters as Python floats and its thrust map as lists."""

    max_speed: float
    turn_rate: float
    turn_loss: float
    max_rudder: float
    neg_max_rudder: float
    hkp: float
    hki: float
    hkd: float
    hlim: float
    neg_hlim: float
    skp: float
    ski: float
    slim: float
    neg_slim: float
    swin: float
    thrust: list[float]
    speed: list[float]
    slope: list[float]
    inv_speed: list[float]
    inv_thrust: list[float]
    inv_slope: list[float]
    hotel: float
    drag: float
    cap: float

    @classmethod
    def of(cls, m: USVModel) -> _LoopModel:
        t, v = (a.tolist() for a in m._map_points())
        vi, ti = (a.tolist() for a in m._inverse_points())

        def slopes(xp: list[float], fp: list[float]) -> list[float]:
            # np.interp's: (fp[j+1] − fp[j]) / (xp[j+1] − xp[j])
            return [(fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j]) for j in range(len(xp) - 1)]

        return cls(float(m.max_speed), float(m.turn_rate), float(m.turn_speed_loss),
                   float(m.max_rudder), -float(m.max_rudder), float(m.heading_kp),
                   float(m.heading_ki), float(m.heading_kd), float(m.heading_integral_limit),
                   -float(m.heading_integral_limit), float(m.speed_kp), float(m.speed_ki),
                   float(m.speed_integral_limit), -float(m.speed_integral_limit),
                   float(m.speed_integral_window), t, v, slopes(t, v), vi, ti, slopes(vi, ti),
                   float(m.hotel_power_w), float(m.drag_power_coeff),
                   float(m.battery_capacity_wh))
