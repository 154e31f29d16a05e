"""Steering as a few numbers an agent: MOOS BHV_Waypoint's pair of ZAIC peaks.

A steering objective (course peaked at a wanted course, speed peaked at a wanted speed,
coupled by sum) is fully described per agent by five numbers, one row of a (k, 5)
float64 array:

* ``STEER_COURSE``: the wanted course (deg, nautical);
* ``STEER_SUMMIT``: the speed of the speed peak (m/s), already clipped to
  [0, ``STEER_VMAX``] (0 for an agent content to stop);
* ``STEER_VMAX``: the agent's top speed (m/s), which scales its speed grid;
* ``STEER_BASEWIDTH``: how far from the wanted course the course utility reaches 0 (deg);
* ``STEER_ARRIVED``: 1.0 for an agent content to stop (a flat course utility), else 0.0.

Course utility: ZAIC_PEAK without plateau at the wanted course, falling linearly from
``HALF`` to 0 over the basewidth (deg, wrapping at 360); ``HALF`` everywhere when
arrived. Speed utility: ZAIC_PEAK at the summit over the agent's speed grid
(vmax · fraction, m/s), falling from ``HALF`` to 0 over max(vmax, 1e-6). Both parts are
rounded to float32 once, and the sum spans 0..100.

A behaviour that steers toward a point hands the helm an :class:`Aim` instead: a
target point and a wanted speed an agent, a capture radius and a course basewidth for
all of them. The agent's own position and top speed complete it into the steering row
(:func:`_aim_row`: the bearing, the capture, the clipping), inside the helm's one
compiled solve; :meth:`Aim.objective` builds the same rows for whoever wants an
:class:`~console.agents.ivp.objective.Objective`.

The solver (:func:`console.agents.ivp.solver._solve_rows`) evaluates these rows where it
adds them, so a steering behaviour hands it no (k, C) or (k, S) arrays;
:func:`_steer_parts` renders the same values as arrays for whoever asks for them
(``Objective.course`` / ``.speed``, the console's inspector). Both call the two
functions below: one implementation of the peaks.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from console.agents.ivp.domain import IvPDomain
from console.agents.ivp.objective import Objective
from console.agents.ivp.pieces import _wrap_360, _zaic_peak

HALF = 50.0
"""Course and speed parts each peak at 50 so the coupled sum spans 0..100."""

STEER_COURSE, STEER_SUMMIT, STEER_VMAX, STEER_BASEWIDTH, STEER_ARRIVED = range(5)
"""Columns of a steering row (see the module docstring)."""

STEER_COLUMNS = 5
"""Numbers per steering row."""

@numba.njit(cache=True)
def _steer_row(rows: np.ndarray, i: int) -> tuple[float, float, bool, float, float]:
    """Row i of steering rows (k, 5) as (want (deg), basewidth (deg), arrived, vmax
    (m/s), summit (m/s)): the one place that reads the columns."""
    return (rows[i, STEER_COURSE], rows[i, STEER_BASEWIDTH], rows[i, STEER_ARRIVED] != 0.0,
            rows[i, STEER_VMAX], rows[i, STEER_SUMMIT])


@numba.njit(cache=True)
def _set_steer_row(rows: np.ndarray, i: int, want: float, summit: float, vmax: float,
                   basewidth: float, arrived: bool) -> None:
    """Write row i of steering rows (k, 5): the wanted course (deg), the summit (m/s,
    already clipped), the top speed (m/s), the course basewidth (deg), arrived; the one
    place that writes the columns."""
    rows[i, STEER_COURSE] = want
    rows[i, STEER_SUMMIT] = summit
    rows[i, STEER_VMAX] = vmax
    rows[i, STEER_BASEWIDTH] = basewidth
    rows[i, STEER_ARRIVED] = 1.0 if arrived else 0.0


@numba.njit(cache=True, error_model="numpy")  # _zaic_peak guards its divisions
def _steer_course_value(course: float, want: float, basewidth: float, arrived: bool
                        ) -> np.float32:
    """Course utility at ``course`` (deg) of a row wanting ``want`` (deg) with this
    ``basewidth`` (deg), flat if ``arrived``, float32."""
    if arrived:
        return np.float32(HALF)
    d = abs(_wrap_360(course - want + 180.0) - 180.0)
    return np.float32(_zaic_peak(d, 0.0, basewidth, 0.0, 0.0, HALF))


@numba.njit(cache=True, error_model="numpy")  # _zaic_peak guards its divisions
def _steer_speed_value(fraction: float, vmax: float, summit: float) -> np.float32:
    """Speed utility at ``fraction`` of the top speed ``vmax`` (m/s) of a row peaking at
    ``summit`` (m/s), float32."""
    return np.float32(_zaic_peak(abs(vmax * fraction - summit), 0.0, max(vmax, 1e-6), 0.0,
                                 0.0, HALF))


@numba.njit(cache=True)
def _steer_parts(courses: np.ndarray, fractions: np.ndarray, rows: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The course (k, C) and speed (k, S) float32 parts of k steering rows (k, 5), over
    ``courses`` (deg) and speed ``fractions`` of each row's top speed."""
    k, n_c, n_s = rows.shape[0], courses.shape[0], fractions.shape[0]
    course = np.empty((k, n_c), dtype=np.float32)
    speed = np.empty((k, n_s), dtype=np.float32)
    for i in range(k):
        want, bw, arrived, vmax, summit = _steer_row(rows, i)
        for j in range(n_c):
            course[i, j] = _steer_course_value(courses[j], want, bw, arrived)
        for j in range(n_s):
            speed[i, j] = _steer_speed_value(fractions[j], vmax, summit)
    return course, speed


@numba.njit(cache=True)
def _aim_row(x: float, y: float, v: float, capture: float, basewidth: float, ox: float,
             oy: float, vmax: float) -> tuple[float, float, bool, float, float]:
    """An aim's row (target (x, y) (m), speed v (m/s), this ``capture`` radius (m; < 0:
    never) and course ``basewidth`` (deg)) for an agent at (ox, oy) (m) with top speed
    ``vmax`` (m/s), as the steering row it makes: (want (deg), basewidth (deg), arrived,
    vmax (m/s), summit (m/s)), as :func:`_steer_row` reads one. The wanted course is the
    nautical bearing [0, 360) to the target; the agent has arrived within the capture
    radius; the summit is the speed clipped to [0, vmax], 0 if arrived. A target or
    speed that is not finite gives a course or summit that is not (the callers check,
    :func:`_aim_fault`)."""
    dx, dy = x - ox, y - oy
    want = np.mod(np.degrees(np.arctan2(dx, dy)), 360.0)
    stop = capture >= 0.0 and np.hypot(dx, dy) <= capture
    if not np.isfinite(v):
        return want, basewidth, stop, vmax, v
    return want, basewidth, stop, vmax, 0.0 if stop else min(max(v, 0.0), vmax)


def checked_basewidth(course_basewidth_deg: float) -> float:
    """A steering objective's course basewidth (deg) as a float, or ValueError unless it
    is finite and ≥ 0."""
    bw = float(course_basewidth_deg)
    if not (math.isfinite(bw) and bw >= 0):
        raise ValueError(f"course_basewidth_deg must be finite and ≥ 0, got {bw}")
    return bw


class Aim:
    """What a steering behaviour hands the helm for k agents: a target point and a
    wanted speed each, a capture radius and a course basewidth (this module's
    docstring); the solve completes each row with the agent's own position and top
    speed (:func:`_aim_row`).

    Args:
        targets: the point each agent heads for (m), (k, 2) float64.
        speed: wanted speed (m/s), scalar or (k,); clipped to [0, speed_max].
        capture_radius: within this distance (m) of its target an agent stops and has no
            course preference; None: never.
        course_basewidth_deg: the course utility reaches 0 this far from the bearing
            (deg), finite and ≥ 0.

    Raises:
        ValueError: a shape or the basewidth is wrong (a target or speed that is not
            finite is named by the solve, or by :meth:`objective`).

    Attributes:
        targets: (k, 2) float64 (m).
        speeds: (k,) float64 (m/s), or a float for one speed for all.
        capture: the capture radius (m), −1.0 for never.
        basewidth: the course basewidth (deg).
    """

    __slots__ = ("basewidth", "capture", "speeds", "targets")

    targets: np.ndarray
    speeds: float | np.ndarray
    capture: float
    basewidth: float

    def __init__(self, targets: np.ndarray, speed: np.ndarray | float, *,
                 capture_radius: float | None = None,
                 course_basewidth_deg: float = 180.0) -> None:
        aim = np.ascontiguousarray(targets, dtype=float)
        if aim.ndim != 2 or aim.shape[1] != 2:
            raise ValueError(f"targets must be (k, 2) positions in m, got shape {aim.shape}")
        v: float | np.ndarray
        if isinstance(speed, (float, int)):
            v = float(speed)
        else:
            v = np.asarray(speed, dtype=float).reshape(-1)
            if v.size != 1 and v.size != aim.shape[0]:
                raise ValueError(f"speed must be a scalar or ({aim.shape[0]},), "
                                 f"got {v.size} values")
            if v.size == 1 and aim.shape[0] != 1:
                v = float(v[0])
        bw = checked_basewidth(course_basewidth_deg)
        setattr_ = object.__setattr__
        setattr_(self, "targets", aim)
        setattr_(self, "speeds", v)
        setattr_(self, "capture", -1.0 if capture_radius is None else float(capture_radius))
        setattr_(self, "basewidth", bw)

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError(f"Aim is immutable: cannot set {name!r}")

    def __repr__(self) -> str:
        return f"Aim(n_agents={self.n_agents})"

    @property
    def n_agents(self) -> int:
        """Number of agents (rows)."""
        return int(self.targets.shape[0])

    def objective(self, position: np.ndarray, speed_max: np.ndarray, domain: IvPDomain
                  ) -> Objective:
        """The steering objective of these k agents at ``position`` (m), (k, 2), with
        top speeds ``speed_max`` (m/s), (k,): the rows the solve makes of them."""
        rows = np.empty((self.n_agents, STEER_COLUMNS))
        speeds = self.speeds
        if isinstance(speeds, float):
            speeds = np.full(self.n_agents, speeds)
        fault = _aim_steer_rows(self.targets, speeds, self.capture, self.basewidth,
                                np.ascontiguousarray(position, dtype=float),
                                np.ascontiguousarray(speed_max, dtype=float), rows)
        if fault:
            raise ValueError(AIM_FAULTS[fault])
        return Objective.steering(rows, domain)


AIM_FAULTS = {1: "targets must be finite", 2: "speed must be finite"}
"""What a fault code of :func:`_aim_fault` means."""


@numba.njit(cache=True)
def _aim_fault(want: float, summit: float) -> int:
    """0, or 1 (the course, from the target) or 2 (the speed) not finite."""
    if not np.isfinite(want):
        return 1
    if not np.isfinite(summit):
        return 2
    return 0


@numba.njit(cache=True)
def _aim_steer_rows(targets: np.ndarray, speeds: np.ndarray, capture: float,
                    basewidth: float, position: np.ndarray, vmax: np.ndarray,
                    rows: np.ndarray) -> int:
    """Fill ``rows`` (k, 5), the steering rows of an aim's k rows (:class:`Aim`'s
    attributes, speeds (k,)) for agents at ``position`` (m), (k, 2), with top speeds ``vmax`` (m/s),
    (k,). Returns 0 or the first fault (:func:`_aim_fault`), the rows then partly
    filled."""
    for r in range(targets.shape[0]):
        want, bw, stop, top, summit = _aim_row(
            targets[r, 0], targets[r, 1], speeds[r], capture,
            basewidth, position[r, 0], position[r, 1], vmax[r])
        fault = _aim_fault(want, summit)
        if fault:
            return fault
        _set_steer_row(rows, r, want, summit, top, bw, stop)
    return 0
