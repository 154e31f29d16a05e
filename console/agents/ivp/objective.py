"""Objective functions over the decision domain, for a batch of agents.

An objective holds one utility function per agent (MOOS convention: 0..100, higher is
better). It is either *separable* — a course part (n, C) and a speed part (n, S) coupled
by sum or max, as a MOOS behaviour builds from two ZAIC functions — or a full grid
(n, C, S). Separable objectives stay in their compact form until the solver needs
the grid: the solver can then decompose the argmax and never build it at all.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from console.agents.ivp.domain import IvPDomain

Coupling = Literal["sum", "max"]


def _as_rows(name: str, a: np.ndarray | None, ndim: int) -> np.ndarray | None:
    if a is None:
        return None
    arr = np.asarray(a, dtype=np.float32)
    if arr.ndim != ndim:
        raise ValueError(f"objective {name} must be {ndim}-D (agents first), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"objective {name} has NaN or infinite utilities")
    return arr


class Objective:
    """Utilities of n agents over the domain.

    f_i(c, s) = course[i, c] + speed[i, s]  (coupling "sum"; a missing part counts 0),
    f_i(c, s) = max(course[i, c], speed[i, s])  (coupling "max"; needs both parts),
    f_i(c, s) = grid[i, c, s]  (a grid objective; course and speed are None).

    A *steering* objective (:meth:`steering`) is the sum-coupled pair of ZAIC peaks of
    :mod:`console.agents.ivp.steer`, held as its five numbers an agent (``steer``,
    (n, 5)); the solver evaluates them where it adds them, and ``course`` / ``speed``
    render them (once) only when read.

    Immutable: the attributes cannot be set after construction.

    Attributes:
        course: course utilities, (n, C) float32, or None.
        speed: speed utilities, (n, S) float32, or None.
        grid: full utilities, (n, C, S) float32, or None.
        coupling: how course and speed parts combine ("sum" or "max").
        steer: the steering rows, (n, 5) float64, or None (any other objective).
    """

    __slots__ = ("_course", "_domain", "_speed", "coupling", "grid", "steer")

    grid: np.ndarray | None
    coupling: Coupling
    steer: np.ndarray | None

    def __init__(self, course: np.ndarray | None = None, speed: np.ndarray | None = None,
                 grid: np.ndarray | None = None, coupling: Coupling = "sum") -> None:
        course = _as_rows("course", course, 2)
        speed = _as_rows("speed", speed, 2)
        grid = _as_rows("grid", grid, 3)
        _init(self, course, speed, grid, coupling, None, None)
        if coupling not in ("sum", "max"):
            raise ValueError(f"coupling must be 'sum' or 'max', got {coupling!r}")
        if grid is not None:
            if course is not None or speed is not None:
                raise ValueError("an objective is either a grid or course/speed parts, not both")
            return
        if course is None and speed is None:
            raise ValueError("an objective needs a course part, a speed part or a grid")
        if course is not None and speed is not None and course.shape[0] != speed.shape[0]:
            raise ValueError(
                f"course and speed parts disagree on agents: {course.shape[0]} vs {speed.shape[0]}"
            )
        if coupling == "max" and (course is None or speed is None):
            raise ValueError("coupling 'max' needs both a course and a speed part")

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError(f"Objective is immutable: cannot set {name!r}")

    def __reduce__(self) -> tuple[object, tuple[object, ...]]:
        # pickle and copy rebuild through _init (the slots cannot be set afterwards).
        return (_rebuilt, (self._course, self._speed, self.grid, self.coupling, self.steer,
                           self._domain))

    def __repr__(self) -> str:
        kind = ("steering" if self.steer is not None else "grid" if self.grid is not None
                else f"separable, {self.coupling}")
        return f"Objective({kind}, n_agents={self.n_agents})"

    @property
    def course(self) -> np.ndarray | None:
        """Course utilities, (n, C) float32, or None."""
        if self._course is None and self.steer is not None:
            self._render_steer()
        return self._course

    @property
    def speed(self) -> np.ndarray | None:
        """Speed utilities, (n, S) float32, or None."""
        if self._speed is None and self.steer is not None:
            self._render_steer()
        return self._speed

    def _render_steer(self) -> None:
        from console.agents.ivp.steer import _steer_parts  # steer imports pieces, pieces us

        assert self.steer is not None and self._domain is not None
        course, speed = _steer_parts(self._domain.course_values,
                                     self._domain.speed_fractions, self.steer)
        course.flags.writeable = False
        speed.flags.writeable = False
        object.__setattr__(self, "_course", course)
        object.__setattr__(self, "_speed", speed)

    # -- constructors -------------------------------------------------------------
    @classmethod
    def of_course(cls, course: np.ndarray) -> Objective:
        """Utility that depends on course only, (n, C)."""
        return cls(course=course)

    @classmethod
    def of_speed(cls, speed: np.ndarray) -> Objective:
        """Utility that depends on speed only, (n, S)."""
        return cls(speed=speed)

    @classmethod
    def couple(
        cls, course: np.ndarray, speed: np.ndarray, coupling: Coupling = "sum"
    ) -> Objective:
        """Course (n, C) and speed (n, S) parts coupled by ``coupling``."""
        return cls(course=course, speed=speed, coupling=coupling)

    @classmethod
    def of_grid(cls, grid: np.ndarray) -> Objective:
        """A full utility grid, (n, C, S)."""
        return cls(grid=grid)

    @classmethod
    def unchecked(cls, course: np.ndarray | None = None, speed: np.ndarray | None = None,
                grid: np.ndarray | None = None, coupling: Coupling = "sum") -> Objective:
        """An objective from parts its maker vouches for, without the checks.

        For behaviours that compute utilities from checked, finite inputs: the parts
        must be float32 arrays of the shapes the constructor requires, finite, and
        combined as the constructor allows. Saves the constructor's conversions and
        finiteness scans, which cost more than the utilities of a few agents.
        """
        obj = object.__new__(cls)
        _init(obj, course, speed, grid, coupling, None, None)
        return obj

    @classmethod
    def steering(cls, rows: np.ndarray, domain: IvPDomain) -> Objective:
        """The steering objective of :mod:`console.agents.ivp.steer` from its rows.

        Args:
            rows: one steering row an agent, (n, 5) float64, finite, with the summit in
                [0, vmax], vmax ≥ 0, basewidth ≥ 0 and arrived 0 or 1 (its maker
                vouches for them: ``console.agents.behaviors.steer_course`` checks).
            domain: the domain the parts render over.
        """
        obj = object.__new__(cls)
        _init(obj, None, None, None, "sum", rows, domain)
        return obj

    # -- queries ------------------------------------------------------------------
    @property
    def n_agents(self) -> int:
        """Number of agents (rows)."""
        a = self.grid if self.grid is not None else (
            self.steer if self.steer is not None else
            self._course if self._course is not None else self._speed)
        if a is None:
            raise AssertionError("unreachable: validated in __init__")
        return a.shape[0]

    @property
    def separable(self) -> bool:
        """True when the objective is course/speed parts rather than a grid."""
        return self.grid is None

    def check_domain(self, domain: IvPDomain) -> None:
        """Raise ValueError unless the objective's shapes fit ``domain``."""
        C, S = domain.shape
        if self.steer is not None:
            if self._domain is not domain and self._domain != domain:
                raise ValueError(f"steering objective is over {self._domain}, not {domain}")
            return
        if self.grid is not None and self.grid.shape[1:] != (C, S):
            raise ValueError(f"grid objective has shape {self.grid.shape[1:]}, domain is {(C, S)}")
        if self.course is not None and self.course.shape[1] != C:
            raise ValueError(f"course part has {self.course.shape[1]} points, domain has {C}")
        if self.speed is not None and self.speed.shape[1] != S:
            raise ValueError(f"speed part has {self.speed.shape[1]} points, domain has {S}")

    def render(self, domain: IvPDomain) -> np.ndarray:
        """The full utility grid, (n, C, S) float32 (a new array)."""
        self.check_domain(domain)
        if self.grid is not None:
            return self.grid.copy()
        n = self.n_agents
        C, S = domain.shape
        out = np.zeros((n, C, S), dtype=np.float32)
        if self.coupling == "max":
            np.maximum(self.course[:, :, None], self.speed[:, None, :], out=out)
            return out
        if self.course is not None:
            out += self.course[:, :, None]
        if self.speed is not None:
            out += self.speed[:, None, :]
        return out

    def take(self, rows: np.ndarray) -> Objective:
        """The objective of a subset of agents, ``rows`` an index or boolean array."""
        rows = np.asarray(rows)
        if self.steer is not None:
            assert self._domain is not None
            return Objective.steering(self.steer[rows], self._domain)

        def pick(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[rows]

        return Objective(pick(self.course), pick(self.speed), pick(self.grid), self.coupling)


def _rebuilt(course: np.ndarray | None, speed: np.ndarray | None, grid: np.ndarray | None,
             coupling: Coupling, steer: np.ndarray | None, domain: IvPDomain | None
             ) -> Objective:
    """An objective with these slots (for pickle and copy)."""
    obj = object.__new__(Objective)
    _init(obj, course, speed, grid, coupling, steer, domain)
    return obj


def _init(obj: Objective, course: np.ndarray | None, speed: np.ndarray | None,
          grid: np.ndarray | None, coupling: Coupling, steer: np.ndarray | None,
          domain: IvPDomain | None) -> None:
    """Set every slot of a new (immutable) objective."""
    setattr_ = object.__setattr__
    setattr_(obj, "_course", course)
    setattr_(obj, "_speed", speed)
    setattr_(obj, "grid", grid)
    setattr_(obj, "coupling", coupling)
    setattr_(obj, "steer", steer)
    setattr_(obj, "_domain", domain)
