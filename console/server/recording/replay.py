"""A recorded run as the console's source: :class:`ReplaySource` gives snapshots of a
:class:`~console.server.recording.log.RunLog` at a timeline position that plays, pauses,
changes speed and seeks (read-only: model commands are refused)."""

from __future__ import annotations

import bisect
import concurrent.futures
import dataclasses
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from console.commands import (
    Command,
    CommandError,
    Pause,
    Reset,
    Resume,
    Step,
    Warp,
    command_from_dict,
)
from console.messages import (
    EVENTS_IN_SNAPSHOT,
    ClockState,
    Event,
    PublishedSnapshot,
    ReplayState,
    ScenarioInfo,
    to_wire,
)
from console.server.recording.log import RunLog
from console.server.recording.recorder import (
    scenario_info,
)
from console.server.recording.scan import LogError
from console.server.recording.verify import rebuild_simulation

#: Replay speeds the viewer accepts (× sim time per wall time).
SPEED_MIN, SPEED_MAX = 0.25, 20.0


# -- the viewer's data source ----------------------------------------------------------------

TUNING_KINDS = frozenset({"set_nod", "set_scenario", "set_comms", "reset_defaults"})
"""Recorded commands that change the tunable parameters (what the Tune tab shows)."""


class ReplaySource:
    """A ``SnapshotSource`` that plays a :class:`RunLog` on a timeline.

    The console UI asks for :meth:`latest_snapshot` as it would of a live run; the
    timeline position advances with wall time × :attr:`speed` while playing. Operator
    commands are refused except the clock ones, which drive the timeline (Pause, Resume,
    Step, Warp → speed, Reset → back to the start).

    Args:
        log: the run to play.
        speed: initial playback speed (× real time), 0.25 to 20.
        playing: start playing at once.
        clock: the wall clock (s), injectable for tests.
    """

    read_only = True
    """The console offers no model controls (seed, scenario, vehicle actions) and shows
    the tuning read-only."""

    def __init__(self, log: RunLog, *, speed: float = 1.0, playing: bool = False,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not len(log):
            raise LogError(f"{log.path} holds no complete tick to replay")
        self.log = log
        self._clock = clock
        self._lock = threading.Lock()
        self._pos = log.start
        self._anchor = clock()
        self._playing = bool(playing)
        self._speed = 1.0
        self.set_speed(speed)
        self._tuning = [c for c in log.commands
                        if c["command"].get("kind") in TUNING_KINDS and not c.get("error")]
        self._tuning_t = [float(c["t"]) for c in self._tuning]
        self._params: tuple[int, Any, dict[str, Any]] | None = None  # (applied, sim, doc)
        self.seeks = 0
        """How many times the timeline jumped (seek, tick step, replay from the start):
        the console rebuilds its plots and trails from the log at each one."""

    # -- timeline ------------------------------------------------------------------------------

    @property
    def start(self) -> float:
        """First sim time of the log (s)."""
        return self.log.start

    @property
    def end(self) -> float:
        """Last sim time of the log (s)."""
        return self.log.duration

    @property
    def speed(self) -> float:
        """Playback speed (× real time)."""
        return self._speed

    @property
    def playing(self) -> bool:
        """True while the timeline advances (it stops by itself at the end)."""
        with self._lock:
            self._advance()
            return self._playing

    def position(self) -> float:
        """The timeline position, sim time (s)."""
        with self._lock:
            self._advance()
            return self._pos

    def _advance(self) -> None:
        now = self._clock()
        if self._playing:
            self._pos = min(self.end, self._pos + (now - self._anchor) * self._speed)
            if self._pos >= self.end:
                self._playing = False
        self._anchor = now

    def play(self) -> None:
        """Start (or continue) playing; from the start if at the end."""
        with self._lock:
            self._advance()
            if self._pos >= self.end:
                self._pos = self.start
                self.seeks += 1
            self._playing = True

    def pause(self) -> None:
        """Stop the timeline where it is."""
        with self._lock:
            self._advance()
            self._playing = False

    def set_speed(self, speed: float) -> None:
        """Playback speed, 0.25 to 20 × real time."""
        if isinstance(speed, bool) or not isinstance(speed, int | float) or not (
                math.isfinite(speed) and SPEED_MIN <= speed <= SPEED_MAX):
            raise ValueError(f"speed must be within {SPEED_MIN}..{SPEED_MAX}, got {speed!r}")
        with self._lock:
            self._advance()
            self._speed = float(speed)

    def seek(self, t: float) -> None:
        """Jump to sim time t (s), clamped to the log."""
        if isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t):
            raise ValueError(f"t must be a finite number of seconds, got {t!r}")
        with self._lock:
            self._advance()
            self._pos = min(max(float(t), self.start), self.end)
            self.seeks += 1

    def step(self, ticks: int = 1) -> None:
        """Pause and move by ``ticks`` recorded ticks (negative goes back)."""
        with self._lock:
            self._advance()
            self._playing = False
            k = min(max(self.log.index_at(self._pos) + int(ticks), 0), len(self.log) - 1)
            self._pos = float(self.log.t[k])
            self.seeks += 1

    # -- SnapshotSource ------------------------------------------------------------------------

    def latest_snapshot(self) -> dict[str, Any]:
        """The snapshot at the timeline position, with the live runner's extra fields.

        ``clock`` reads paused/warp/finished from the timeline, ``events`` holds the
        operator commands recorded up to the position, and ``replay`` the timeline
        itself (position, start, end, playing, speed, file).
        """
        with self._lock:
            self._advance()
            pos, playing, speed = self._pos, self._playing, self._speed
        model = self.log.snapshot_message(pos)
        done = self.log.commands_until(model.t)
        published = PublishedSnapshot(
            **{f.name: getattr(model, f.name) for f in dataclasses.fields(model)},
            clock=ClockState(paused=not playing, warp=speed,
                             finished=pos >= self.end and not playing),
            events=[_event(c) for c in done[-EVENTS_IN_SNAPSHOT:]],
            run=0, params_version=self._tuning_applied(pos),
            replay=ReplayState(position=pos, start=self.start, end=self.end,
                               playing=playing, speed=speed, file=str(self.log.path),
                               complete=self.log.complete, damaged=self.log.damaged,
                               note=self.log.report.note()))
        snap: dict[str, Any] = to_wire(published)
        return snap

    def window(self, t: float, period: float, points: int) -> dict[str, Any]:
        """Recorded state sampled every ``period`` sim seconds up to t, oldest first:
        what the console's plots and trails are rebuilt from after a scrub.

        Returns arrays ``t`` (K,) s, ``xy`` (K, N, 2) m, ``z`` (K, N, N_o), ``u`` (K, N),
        ``option`` (K, N) and ``undecided`` (K, N), K ≤ ``points``: the recorded ticks at
        or before t, t − period, … (back to the log's start).
        """
        if not (math.isfinite(t) and math.isfinite(period) and period > 0 and points > 0):
            raise ValueError(f"window: t, period > 0 and points > 0 must be finite, got "
                             f"{t!r}, {period!r}, {points!r}")
        log = self.log
        want = float(t) - float(period) * np.arange(int(points))[::-1]
        want = want[want >= log.start - 1e-9]
        k = np.unique(np.clip(np.searchsorted(log.t, want + 1e-9, side="right") - 1, 0,
                              len(log) - 1))
        return {"t": log.t[k], "xy": np.stack([log.x[k], log.y[k]], axis=-1), "z": log.z[k],
                "u": log.u[k], "option": log.option[k], "undecided": log.undecided[k]}

    def _tuning_applied(self, t: float) -> int:
        """How many recorded (accepted) tuning commands came at or before sim time t."""
        return bisect.bisect_right(self._tuning_t, t + 1e-9)

    def parameters(self) -> dict[str, Any] | None:
        """The tunable parameters in force at the timeline position, as the live
        runner's ``parameters()`` gives them: the recorded run's config rebuilt, with
        every accepted tuning command up to the position applied. None when the run
        cannot be rebuilt (a scenario this install does not have, say).
        """
        k = self._tuning_applied(self.position())
        cached = self._params
        if cached is not None and cached[0] == k:
            return cached[2]
        from console.server.runner import parameters_of

        try:
            if cached is None or cached[0] > k:  # backwards: start again from the config
                sim, applied = rebuild_simulation(self.log.meta), 0
            else:
                sim, applied = cached[1], cached[0]
            for c in self._tuning[applied:k]:
                sim.apply(command_from_dict(c["command"]))
        except (KeyError, TypeError, ValueError):
            return None
        doc = parameters_of(sim)
        self._params = (k, sim, doc)
        return doc

    def submit(self, cmd: Command) -> concurrent.futures.Future:
        """Clock commands drive the timeline; anything else is refused (read-only).

        Returns a finished future, as the live runner's ``submit`` does: its result is
        ``{"t", "kind"}``, or it holds the :class:`CommandError` of a refusal.
        """
        fut: concurrent.futures.Future = concurrent.futures.Future()
        try:
            if isinstance(cmd, Pause):
                self.pause()
            elif isinstance(cmd, Resume):
                self.play()
            elif isinstance(cmd, Step):
                self.step(cmd.ticks)
            elif isinstance(cmd, Warp):
                self.set_speed(min(SPEED_MAX, cmd.factor))
            elif isinstance(cmd, Reset):
                self.seek(self.start)
            else:
                raise CommandError(f"{cmd.kind}: a replay is read-only")
        except ValueError as exc:
            fut.set_exception(exc if isinstance(exc, CommandError) else CommandError(str(exc)))
            return fut
        fut.set_result({"t": self.position(), "kind": cmd.kind})
        return fut

    def scenario_info(self) -> ScenarioInfo:
        """What the UI needs to lay out its panels, from the log's header
        (:func:`~console.server.recording.scenario_info` of a replay: no actions,
        signals or tunable fields, as a replay accepts no model commands)."""
        world = self.log.world[0][1] if self.log.world else {}
        return scenario_info(self.log.meta, bounds=world.get("bounds"), run=0,
                             timeline=(self.start, self.end))



def _event(recorded: dict[str, Any]) -> Event:
    """A recorded operator command as a snapshot's event (with its refusal, if any)."""
    event = Event(t=recorded["t"], tick=recorded["tick"], command=recorded["command"])
    if recorded.get("error"):
        event["error"] = recorded["error"]
    return event
