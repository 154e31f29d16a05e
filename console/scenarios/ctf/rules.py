"""Aquaticus capture-the-flag rules, as MIT's MOOS-IvP missions and pyquaticus play them.

The field is ``field_length`` × ``field_width`` metres with its origin at the lower-left
corner (x east, y north). Blue owns the half x < ``scrimmage_x``, red the rest. One
step of :func:`apply_rules` (after the boats have moved by dt) does, in this order:

1. the clock and every boat's tag cooldown advance by dt;
2. **out of bounds**: an untagged boat outside the field is tagged (it counts as a tag
   against its team: ``oob``), and drops any flag it carries;
3. **untag**: a tagged boat within ``untag_radius`` of its own flag is untagged;
4. **tag**: an untagged boat on its own side whose cooldown is full tags an untagged
   enemy in its half within ``tag_radius`` (nearest pairs first; one tag per tagger and
   per target each step); the tagger's cooldown restarts from 0, the target is tagged
   and drops the flag it carries (the flag goes back home);
5. **grab**: an untagged boat on the enemy side within ``grab_radius`` of the enemy flag,
   which is at home, grabs it (the nearest one if several could); ``grab_points``;
6. **capture**: a carrier back on its own side captures the flag (it goes home);
   ``capture_points``;
7. **time-out**: the game ends at ``duration``.

Tagged boats are steered home by the game (:func:`steer_tagged_home`); they cannot
tag, grab or be tagged until they are untagged. Everything is fleet arrays over both
teams, blue boats first.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from console.agents.dynamics import FleetState
from console.scenarios.config import param

BLUE, RED = 0, 1
TEAM_NAMES = ("blue", "red")


@dataclass(frozen=True)
class CTFRules:
    """Every rule parameter of an Aquaticus game (the defaults are MIT's).

    Attributes:
        team_size: Herons per team.
        field_length: field extent along x (east), m.
        field_width: field extent along y (north), m.
        blue_flag: blue flag home (x, y), m.
        red_flag: red flag home (x, y), m.
        scrimmage_x: the scrimmage line x = this, m; blue owns x below it.
        grab_radius: a flag is grabbed within this range of it, m.
        tag_radius: a tag happens within this range, m.
        untag_radius: a tagged boat is untagged within this range of its own flag, m.
        tag_cooldown: time after a tag before the tagger can tag again, s.
        oob_margin: a boat this far inside the boundary already counts as out, m.
        duration: game length, s.
        grab_points: points for a flag grab.
        capture_points: points for a flag capture.
        starts: ``fixed`` (a column across one's own back field) or ``random``.
        start_depth: random starts lie within this distance of one's own back line, m.
        model: the boats' dynamics model.
    """

    team_size: int = param(3, min=1, max=10, help="Herons per team")
    field_length: float = param(160.0, unit="m", min=20.0, max=2000.0,
                                help="field extent along x (east)")
    field_width: float = param(80.0, unit="m", min=10.0, max=2000.0,
                               help="field extent along y (north)")
    blue_flag: tuple[float, float] = param((20.0, 40.0), unit="m", help="blue flag home (x, y)")
    red_flag: tuple[float, float] = param((140.0, 40.0), unit="m", help="red flag home (x, y)")
    scrimmage_x: float = param(80.0, unit="m", min=0.0, max=2000.0,
                               help="scrimmage line x; blue owns the half below it")
    grab_radius: float = param(10.0, unit="m", min=0.1, max=100.0,
                               help="flag grab range")
    tag_radius: float = param(10.0, unit="m", min=0.1, max=100.0, help="tag range")
    untag_radius: float = param(10.0, unit="m", min=0.1, max=100.0,
                                help="a tagged boat is untagged this close to its own flag")
    tag_cooldown: float = param(60.0, unit="s", min=0.0, max=600.0,
                                help="time before a tagger can tag again")
    oob_margin: float = param(0.0, unit="m", min=0.0, max=20.0,
                              help="distance inside the boundary that already counts as out")
    duration: float = param(600.0, unit="s", min=1.0, max=7200.0, help="game length")
    grab_points: int = param(1, min=0, max=100, help="points for a flag grab")
    capture_points: int = param(2, min=0, max=100, help="points for a flag capture")
    starts: str = param("random", choices=("fixed", "random"),
                        help="start positions: a fixed column or random on one's own side")
    start_depth: float = param(30.0, unit="m", min=1.0, max=1000.0,
                               help="random starts lie this close to one's own back line")
    model: str = param("heron", choices=("heron", "sr_surveyor", "usim_marine"),
                       help="dynamics model of every boat")

    def __post_init__(self) -> None:
        L, W = self.field_length, self.field_width
        if not 0.0 < self.scrimmage_x < L:
            raise ValueError(f"scrimmage_x must lie inside the field (0, {L}) m, "
                             f"got {self.scrimmage_x}")
        for name, flag, lo, hi in (("blue_flag", self.blue_flag, 0.0, self.scrimmage_x),
                                   ("red_flag", self.red_flag, self.scrimmage_x, L)):
            x, y = flag
            if not (lo < x < hi and 0.0 < y < W):
                raise ValueError(f"{name} must lie inside its own half of the field, "
                                 f"got ({x}, {y}) m")
        if self.start_depth > min(self.scrimmage_x, L - self.scrimmage_x):
            raise ValueError("start_depth must not reach past the scrimmage line, "
                             f"got {self.start_depth} m")

    @property
    def flags(self) -> np.ndarray:
        """Flag homes (2, 2): row 0 blue, row 1 red (m)."""
        return np.array([self.blue_flag, self.red_flag], dtype=float)

    @property
    def n_boats(self) -> int:
        """Both teams together."""
        return 2 * self.team_size


@dataclass
class GameState:
    """The true state of a game, both teams as fleet arrays (blue boats first).

    Attributes:
        fleet: poses, speeds and controller state of all 2n boats.
        team: each boat's team (0 blue, 1 red), (2n,) int.
        tagged: the boat is tagged (steered home, harmless, immune), (2n,) bool.
        has_flag: the boat carries the enemy flag, (2n,) bool.
        cooldown: time since the boat last tagged, capped at ``tag_cooldown`` (s), (2n,).
        flag_carrier: per team, the boat carrying *that team's* flag, −1 at home, (2,).
        score, grabs, captures, tags, oob: per team counters, (2,) int. ``tags`` are
            tags a team made; ``oob`` its boats that went out of bounds.
        t: game clock (s).
        done: the game is over.
    """

    fleet: FleetState
    team: np.ndarray
    tagged: np.ndarray
    has_flag: np.ndarray
    cooldown: np.ndarray
    flag_carrier: np.ndarray = field(default_factory=lambda: np.full(2, -1, dtype=np.int64))
    score: np.ndarray = field(default_factory=lambda: np.zeros(2, dtype=np.int64))
    grabs: np.ndarray = field(default_factory=lambda: np.zeros(2, dtype=np.int64))
    captures: np.ndarray = field(default_factory=lambda: np.zeros(2, dtype=np.int64))
    tags: np.ndarray = field(default_factory=lambda: np.zeros(2, dtype=np.int64))
    oob: np.ndarray = field(default_factory=lambda: np.zeros(2, dtype=np.int64))
    t: float = 0.0
    done: bool = False

    @classmethod
    def start(cls, rules: CTFRules, rng: np.random.Generator) -> GameState:
        """Boats at rest at their starts (``rules.starts``), facing the enemy side."""
        pos, heading = start_poses(rules, rng)
        n = rules.team_size
        team = np.repeat(np.array([BLUE, RED], dtype=np.int64), n)
        return cls(
            fleet=FleetState.at(pos, heading),
            team=team,
            tagged=np.zeros(2 * n, dtype=bool),
            has_flag=np.zeros(2 * n, dtype=bool),
            cooldown=np.full(2 * n, rules.tag_cooldown),
        )

    @property
    def n_boats(self) -> int:
        """2n."""
        return int(self.team.shape[0])

    @property
    def position(self) -> np.ndarray:
        """(2n, 2) m."""
        return np.column_stack([self.fleet.x, self.fleet.y])

    def copy(self) -> GameState:
        """An independent copy."""
        return GameState(
            self.fleet.copy(), self.team.copy(), self.tagged.copy(), self.has_flag.copy(),
            self.cooldown.copy(), self.flag_carrier.copy(), self.score.copy(),
            self.grabs.copy(), self.captures.copy(), self.tags.copy(), self.oob.copy(),
            self.t, self.done)


@dataclass(frozen=True)
class StepEvents:
    """What happened in one rules step (boat indices into the game's arrays).

    Attributes:
        oob: boats tagged for leaving the field.
        untags: boats untagged at their flag.
        tags: (tagger, target) pairs.
        grabs: boats that grabbed the enemy flag.
        captures: boats that captured it.
    """

    oob: tuple[int, ...] = ()
    untags: tuple[int, ...] = ()
    tags: tuple[tuple[int, int], ...] = ()
    grabs: tuple[int, ...] = ()
    captures: tuple[int, ...] = ()

    def __bool__(self) -> bool:
        return bool(self.oob or self.untags or self.tags or self.grabs or self.captures)


NO_EVENTS = StepEvents()


def start_poses(rules: CTFRules, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Start positions (2n, 2) m and headings (2n,) deg, blue then red.

    ``fixed``: a column 10 m (or ``start_depth`` / 2 if less) in front of each back line,
    evenly spread across the field's width. ``random``: uniform within ``start_depth``
    of one's own back line, at least 5 m from the side lines. Blue faces east, red west.
    """
    n, L, W = rules.team_size, rules.field_length, rules.field_width
    if rules.starts == "fixed":
        depth = min(10.0, rules.start_depth / 2)
        y = W * (np.arange(n) + 1) / (n + 1)
        x = np.full(n, depth)
    else:
        margin = min(5.0, W / 4)
        x = rng.uniform(min(2.0, rules.start_depth), rules.start_depth, size=(2, n))
        y = rng.uniform(margin, W - margin, size=(2, n))
        x, y = x.ravel(), y.ravel()
        pos = np.column_stack([np.r_[x[:n], L - x[n:]], y])
        return pos, np.repeat([90.0, 270.0], n)
    pos = np.column_stack([np.r_[x, L - x], np.r_[y, y]])
    return pos, np.repeat([90.0, 270.0], n)


def on_own_side(x: np.ndarray, team: np.ndarray, rules: CTFRules) -> np.ndarray:
    """Each boat is in its own team's half, (2n,) bool (the line belongs to red)."""
    left = x < rules.scrimmage_x
    return np.where(team == BLUE, left, ~left)


def out_of_bounds(x: np.ndarray, y: np.ndarray, rules: CTFRules) -> np.ndarray:
    """Each boat is outside the field (less ``oob_margin``), (2n,) bool."""
    m = rules.oob_margin
    return (x < m) | (x > rules.field_length - m) | (y < m) | (y > rules.field_width - m)


def _drop(state: GameState, boats: np.ndarray) -> None:
    """The listed boats drop the flags they carry: those flags go home."""
    carrying = boats[state.has_flag[boats]]
    for b in carrying:
        state.flag_carrier[1 - state.team[b]] = -1
    state.has_flag[carrying] = False


def apply_rules(state: GameState, rules: CTFRules, dt: float) -> StepEvents:
    """Advance the game clock by ``dt`` seconds and apply every rule once, in place.

    Call it after the boats have moved. Returns what happened (``NO_EVENTS`` usually).

    Raises:
        ValueError: a non-positive or non-finite ``dt``.
    """
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    if state.done:
        return NO_EVENTS
    state.t += dt
    np.minimum(state.cooldown + dt, rules.tag_cooldown, out=state.cooldown)
    x, y, team = state.fleet.x, state.fleet.y, state.team
    tagged, has_flag = state.tagged, state.has_flag
    flags = rules.flags
    own = on_own_side(x, team, rules)

    # 2. out of bounds
    out = out_of_bounds(x, y, rules)
    new_out = out & ~tagged
    oob: tuple[int, ...] = ()
    if new_out.any():
        boats = np.flatnonzero(new_out)
        _drop(state, boats)
        tagged[boats] = True
        np.add.at(state.oob, team[boats], 1)
        oob = tuple(int(b) for b in boats)

    # 3. untag at one's own flag
    untags: tuple[int, ...] = ()
    if tagged.any():
        home = flags[team]
        near_home = np.hypot(x - home[:, 0], y - home[:, 1]) < rules.untag_radius
        back = tagged & near_home & ~out
        if back.any():
            tagged[back] = False
            untags = tuple(int(b) for b in np.flatnonzero(back))

    # 4. tags: tagger on its own side, cooldown full, untagged; target in tagger's half
    tags: tuple[tuple[int, int], ...] = ()
    ready = ~tagged & own & ~out & (state.cooldown >= rules.tag_cooldown)
    exposed = ~tagged & ~own
    if ready.any() and exposed.any():
        a = np.flatnonzero(ready)
        b = np.flatnonzero(exposed)
        dist = np.hypot(x[a, None] - x[None, b], y[a, None] - y[None, b])
        ok = (dist < rules.tag_radius) & (team[a, None] != team[None, b])
        if ok.any():
            ia, ib = np.nonzero(ok)
            order = np.argsort(dist[ia, ib], kind="stable")
            used_a: set[int] = set()
            used_b: set[int] = set()
            pairs = []
            for k in order:  # nearest pairs first; a handful at most
                tagger, target = int(a[ia[k]]), int(b[ib[k]])
                if tagger in used_a or target in used_b:
                    continue
                used_a.add(tagger)
                used_b.add(target)
                pairs.append((tagger, target))
            targets = np.array([p[1] for p in pairs], dtype=np.int64)
            taggers = np.array([p[0] for p in pairs], dtype=np.int64)
            _drop(state, targets)
            tagged[targets] = True
            state.cooldown[taggers] = 0.0
            np.add.at(state.tags, team[taggers], 1)
            tags = tuple(pairs)

    # 5. grabs: untagged, on the enemy side, near the enemy flag, which is at home
    grabs: tuple[int, ...] = ()
    enemy_flag = flags[1 - team]
    d_flag = np.hypot(x - enemy_flag[:, 0], y - enemy_flag[:, 1])
    can_grab = (~tagged & ~own & ~out & ~has_flag & (d_flag < rules.grab_radius)
                & (state.flag_carrier[1 - team] < 0))
    if can_grab.any():
        got = []
        for k in (BLUE, RED):
            cand = np.flatnonzero(can_grab & (team == k))
            if cand.size:
                b = int(cand[np.argmin(d_flag[cand])])
                has_flag[b] = True
                state.flag_carrier[1 - k] = b
                state.grabs[k] += 1
                state.score[k] += rules.grab_points
                got.append(b)
        grabs = tuple(got)

    # 6. captures: a carrier back on its own side
    captures: tuple[int, ...] = ()
    home_run = has_flag & own & ~tagged
    if home_run.any():
        boats = np.flatnonzero(home_run)
        for b in boats:
            k = int(team[b])
            state.captures[k] += 1
            state.score[k] += rules.capture_points
        _drop(state, boats)
        captures = tuple(int(b) for b in boats)

    # 7. time-out
    if state.t >= rules.duration - 1e-9:
        state.done = True
    if oob or untags or tags or grabs or captures:
        return StepEvents(oob, untags, tags, grabs, captures)
    return NO_EVENTS


def steer_tagged_home(state: GameState, rules: CTFRules, course: np.ndarray,
                      speed: np.ndarray, max_speed: np.ndarray) -> None:
    """Replace the commands of tagged boats, in place: full speed toward their own flag.

    Args:
        state: the game.
        rules: the rules (flag homes).
        course: desired course of every boat (deg), (2n,), changed in place.
        speed: desired speed of every boat (m/s), (2n,), changed in place.
        max_speed: each boat's top speed (m/s), (2n,).
    """
    t = state.tagged
    if not t.any():
        return
    home = rules.flags[state.team[t]]
    dx = home[:, 0] - state.fleet.x[t]
    dy = home[:, 1] - state.fleet.y[t]
    course[t] = np.mod(np.degrees(np.arctan2(dx, dy)), 360.0)
    speed[t] = max_speed[t]


def winner(state: GameState) -> str:
    """``blue``, ``red`` or ``tie`` by score."""
    b, r = int(state.score[BLUE]), int(state.score[RED])
    return "blue" if b > r else "red" if r > b else "tie"
