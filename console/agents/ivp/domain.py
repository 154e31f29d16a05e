"""The helm's decision domain: a uniform grid of courses × speeds (MOOS ``ivp_domain``)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class IvPDomain:
    """Course × speed grid searched by the helm.

    The MOOS-IvP default ``course:0:359:360, speed:0:v_max:21``: courses are shared by
    the fleet, speeds are scaled per vehicle to its own maximum.

    Attributes:
        course_points: number of course values C, evenly spaced over [0, 360) (deg).
        speed_points: number of speed values S, evenly spaced over [0, v_max] (m/s), ≥ 2.
    """

    course_points: int = 360
    speed_points: int = 21

    def __post_init__(self) -> None:
        if int(self.course_points) != self.course_points or self.course_points < 1:
            raise ValueError(f"course_points must be a positive integer, got {self.course_points}")
        if int(self.speed_points) != self.speed_points or self.speed_points < 2:
            raise ValueError(f"speed_points must be an integer ≥ 2, got {self.speed_points}")

    @property
    def shape(self) -> tuple[int, int]:
        """(C, S)."""
        return (self.course_points, self.speed_points)

    @property
    def size(self) -> int:
        """C · S, the number of decision points per agent."""
        return self.course_points * self.speed_points

    @property
    def courses(self) -> np.ndarray:
        """Course values (deg, nautical), (C,) float64: ``arange(C) * 360 / C``."""
        return np.arange(self.course_points) * (360.0 / self.course_points)

    @cached_property
    def course_values(self) -> np.ndarray:
        """:attr:`courses` made once and read-only, for code that only reads it (deg)."""
        c = self.courses
        c.flags.writeable = False
        return c

    @cached_property
    def speed_fractions(self) -> np.ndarray:
        """``arange(S) / (S − 1)``, read-only: the speed grid of a vehicle of top speed 1."""
        f = np.arange(self.speed_points) / (self.speed_points - 1)
        f.flags.writeable = False
        return f

    def speed_grid(self, speed_max: np.ndarray) -> np.ndarray:
        """Speed values of each agent (m/s), (n, S): ``linspace(0, speed_max_i, S)``.

        Args:
            speed_max: each agent's maximum speed (m/s), (n,) or scalar, ≥ 0 and finite.
        """
        v = np.atleast_1d(np.asarray(speed_max, dtype=float))
        if v.ndim != 1:
            raise ValueError(f"speed_max must be (n,) or a scalar, got shape {v.shape}")
        if not np.all(np.isfinite(v)) or np.any(v < 0):
            raise ValueError("speed_max must be finite and ≥ 0")
        return v[:, None] * self.speed_fractions[None, :]

    def course_index(self, course_deg: np.ndarray) -> np.ndarray:
        """Index of the grid course nearest to ``course_deg`` (deg), wrapping at 360."""
        step = 360.0 / self.course_points
        c = np.mod(np.asarray(course_deg, dtype=float), 360.0)
        return np.rint(c / step).astype(np.int64) % self.course_points
