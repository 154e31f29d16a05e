"""The seek-and-sample world: two zones, growing blooms with sample locations, storms.

Everything here is the *true* world, drawn once per run from the world generator so the
schedule of blooms and storms depends only on the seed (the same for every allocation
method, which makes paired comparisons fair). Vehicles learn about it only by sensing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from shapely.geometry import Polygon, box

ZONE_NAMES = ("X-ray", "Yankee")


@dataclass(frozen=True)
class Zone:
    """An axis-aligned survey zone (m)."""

    name: str
    xmin: float
    ymin: float
    xmax: float
    ymax: float

    @property
    def polygon(self) -> Polygon:
        """The zone as a shapely polygon."""
        return box(self.xmin, self.ymin, self.xmax, self.ymax)

    @property
    def centre(self) -> np.ndarray:
        """Its centre (m), (2,)."""
        return np.array([(self.xmin + self.xmax) / 2, (self.ymin + self.ymax) / 2])

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """Which points (M, 2) lie inside (boundary included), (M,) bool."""
        p = np.asarray(xy, dtype=float).reshape(-1, 2)
        return ((p[:, 0] >= self.xmin) & (p[:, 0] <= self.xmax)
                & (p[:, 1] >= self.ymin) & (p[:, 1] <= self.ymax))

    def corners(self) -> list[list[float]]:
        """The four corners, counter-clockwise from the lower left."""
        return [[self.xmin, self.ymin], [self.xmax, self.ymin], [self.xmax, self.ymax],
                [self.xmin, self.ymax]]


def make_zones(width: float, height: float, gap: float) -> tuple[Zone, Zone]:
    """X-ray east of x = 0 and Yankee west of it, ``gap`` m apart, y from 0 to ``height``."""
    h = gap / 2.0
    return (Zone(ZONE_NAMES[0], h, 0.0, h + width, height),
            Zone(ZONE_NAMES[1], -h - width, 0.0, -h, height))


@dataclass(frozen=True)
class Bloom:
    """A region of interest: appears at t0, grows linearly for ``growth_s``, ends at t1.

    Attributes:
        name: display name.
        zone: index of its zone.
        x, y: centre (m).
        t0, t1: appearance and end (s).
        growth_s: time to reach the full radius (s).
        radius: full radius (m).
        slots: indices of its sample locations in the world's sample arrays.
    """

    name: str
    zone: int
    x: float
    y: float
    t0: float
    t1: float
    growth_s: float
    radius: float
    slots: tuple[int, ...]

    def radius_at(self, t: float) -> float:
        """Radius at time t (m): 0 before t0 and after t1."""
        if t < self.t0 or t > self.t1:
            return 0.0
        return self.radius * min(1.0, max((t - self.t0) / self.growth_s, 0.05))

    def alive(self, t: float) -> bool:
        """Whether it exists at time t."""
        return self.t0 <= t <= self.t1


@dataclass(frozen=True)
class Storm:
    """A disc that crosses a zone on a straight line at constant speed.

    Attributes:
        zone: index of the zone it crosses.
        t0, t1: when it enters and leaves (s).
        start: its centre at t0 (m), (x, y).
        velocity: (vx, vy) (m/s).
        radius: footprint radius (m).
    """

    zone: int
    t0: float
    t1: float
    start: tuple[float, float]
    velocity: tuple[float, float]
    radius: float

    def centre_at(self, t: float) -> np.ndarray:
        """Centre at time t (m), (2,)."""
        dt = t - self.t0
        return np.array([self.start[0] + self.velocity[0] * dt,
                         self.start[1] + self.velocity[1] * dt])

    def active(self, t: float) -> bool:
        """Whether it is over the zone at t."""
        return self.t0 <= t <= self.t1


def draw_blooms(rng: np.random.Generator, zones: tuple[Zone, ...], *, count: int,
                first_s: float, interval_s: float, growth_s: float, lifetime_s: float,
                radius: float, n_samples: int) -> tuple[list[Bloom], np.ndarray]:
    """A bloom schedule and every sample location, (count · n_samples, 2) m.

    Blooms arrive as a Poisson process (mean gap ``interval_s``) after ``first_s``, in a
    zone drawn at random, centred at least ``radius`` inside it; sample locations are
    uniform over the full-grown disc.
    """
    blooms: list[Bloom] = []
    pts = np.zeros((count * n_samples, 2))
    t = first_s
    for k in range(count):
        z = int(rng.integers(len(zones)))
        zn = zones[z]
        m = min(radius, (zn.xmax - zn.xmin) / 2 - 1, (zn.ymax - zn.ymin) / 2 - 1)
        x = float(rng.uniform(zn.xmin + m, zn.xmax - m))
        y = float(rng.uniform(zn.ymin + m, zn.ymax - m))
        r = radius * np.sqrt(rng.uniform(0.0, 1.0, n_samples))
        th = rng.uniform(0.0, 2 * np.pi, n_samples)
        slots = tuple(range(k * n_samples, (k + 1) * n_samples))
        pts[list(slots)] = np.column_stack([x + r * np.sin(th), y + r * np.cos(th)])
        blooms.append(Bloom(f"bloom-{k + 1}", z, x, y, t, t + lifetime_s, growth_s,
                            radius, slots))
        t += float(rng.exponential(interval_s))
    return blooms, pts


def draw_storms(rng: np.random.Generator, zones: tuple[Zone, ...], *, first_zone: int,
                first_s: float, interval_s: float, speed: float, radius: float,
                horizon_s: float) -> list[Storm]:
    """Storms until ``horizon_s``: the first over ``first_zone``, later ones anywhere.

    Each enters from a random side of its zone and crosses to the opposite side through
    a random point of the zone's middle third.
    """
    storms: list[Storm] = []
    t = first_s
    z = first_zone
    while t < horizon_s:
        zn = zones[z]
        w, h = zn.xmax - zn.xmin, zn.ymax - zn.ymin
        through = zn.centre + rng.uniform(-1 / 6, 1 / 6, 2) * np.array([w, h])
        ang = float(rng.uniform(0, 2 * np.pi))
        u = np.array([math.sin(ang), math.cos(ang)])
        half = 0.5 * math.hypot(w, h) + radius
        start = through - half * u
        dur = 2 * half / speed
        storms.append(Storm(z, t, t + dur, (float(start[0]), float(start[1])),
                            (float(speed * u[0]), float(speed * u[1])), radius))
        t += dur + float(rng.exponential(interval_s))
        z = int(rng.integers(len(zones)))
    return storms


__all__ = ["ZONE_NAMES", "Bloom", "Storm", "Zone", "draw_blooms", "draw_storms", "make_zones"]
