"""An outside capture-the-flag team, as a lab would write one: not part of the package.

``cbpa batch ctf --red ctf_outside_team:make_team`` loads it (tests/ is on ``sys.path``
under pytest); ``not_a_team`` and ``NUMBER`` are the factories that must be refused.
"""

from __future__ import annotations

import numpy as np

PLAYED: list[int] = []
"""The team number of every game the outside team was reset for (0 blue, 1 red)."""
FORWARD: list[float] = []
"""At every decision, how far forward (own frame, m) the team's leading boat is."""

NUMBER = 3


class Rush:
    """Everyone at the enemy flag and straight home with it."""

    def reset(self, team, n_boats, rules, rng):
        PLAYED.append(team)

    def act(self, obs):
        FORWARD.append(float(obs.own_position[:, 0].max()))
        target = np.where(obs.own_has_flag[:, None], obs.own_flag, obs.enemy_flag)
        d = target - obs.own_position
        return np.degrees(np.arctan2(d[:, 0], d[:, 1])) % 360, obs.own_max_speed.copy()


def make_team() -> Rush:
    """The factory ``--red ctf_outside_team:make_team`` names."""
    return Rush()


def not_a_team() -> str:
    """A factory whose product has no ``reset`` / ``act``."""
    return "rush"
