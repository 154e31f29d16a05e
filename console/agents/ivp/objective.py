"""Objective functions over the decision domain, for a batch of agents.

An objective holds one utility function per agent (MOOS convention: 0..100, higher is
better). It is either *separable* — a course part (n, C) and a speed part (n, S) coupled
by sum or max, as a MOOS behaviour builds from two ZAIC functions — or a full grid
(n, C, S). Separable objectives stay in their compact form until the solver needs
the grid: the solver can then decompose the argmax and never build it at all.
"""

from __future__ import annotations

from dataclasses import dataclass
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


@dataclass(frozen=True)
class Objective:
    """Utilities of n agents over the domain.

    f_i(c, s) = course[i, c] + speed[i, s]  (coupling "sum"; a missing part counts 0),
    f_i(c, s) = max(course[i, c], speed[i, s])  (coupling "max"; needs both parts),
    f_i(c, s) = grid[i, c, s]  (a grid objective; course and speed are None).

    Attributes:
        course: course utilities, (n, C) float32, or None.
        speed: speed utilities, (n, S) float32, or None.
        grid: full utilities, (n, C, S) float32, or None.
        coupling: how course and speed parts combine ("sum" or "max").
    """

    course: np.ndarray | None = None
    speed: np.ndarray | None = None
    grid: np.ndarray | None = None
    coupling: Coupling = "sum"

    def __post_init__(self) -> None:
        course = _as_rows("course", self.course, 2)
        speed = _as_rows("speed", self.speed, 2)
        grid = _as_rows("grid", self.grid, 3)
        object.__setattr__(self, "course", course)
        object.__setattr__(self, "speed", speed)
        object.__setattr__(self, "grid", grid)
        if self.coupling not in ("sum", "max"):
            raise ValueError(f"coupling must be 'sum' or 'max', got {self.coupling!r}")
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
        if self.coupling == "max" and (course is None or speed is None):
            raise ValueError("coupling 'max' needs both a course and a speed part")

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
        obj.__dict__.update(course=course, speed=speed, grid=grid, coupling=coupling)
        return obj

    # -- queries ------------------------------------------------------------------
    @property
    def n_agents(self) -> int:
        """Number of agents (rows)."""
        a = self.grid if self.grid is not None else (
            self.course if self.course is not None else self.speed)
        if a is None:
            raise AssertionError("unreachable: validated in __post_init__")
        return a.shape[0]

    @property
    def separable(self) -> bool:
        """True when the objective is course/speed parts rather than a grid."""
        return self.grid is None

    def check_domain(self, domain: IvPDomain) -> None:
        """Raise ValueError unless the objective's shapes fit ``domain``."""
        C, S = domain.shape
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

        def pick(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[rows]

        return Objective(pick(self.course), pick(self.speed), pick(self.grid), self.coupling)
