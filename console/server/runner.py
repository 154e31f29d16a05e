"""The clock owner: one background thread that ticks the simulation and applies commands.

:class:`Runner` owns a :class:`~console.runtime.Simulation` and everything that changes
it. The UI and the REST API never touch the simulation: they call :meth:`Runner.submit`
(one thread-safe queue, applied between ticks, even while paused) and read
:meth:`Runner.latest_snapshot` (a plain dict published after ticks and commands).

The loop ticks at ``warp`` × real time, i.e. ``warp / dt`` ticks per wall second, and
sleeps on the command queue until each tick's deadline. Sleeping (rather than spinning)
matters: viser serves its page from a thread of this process, and a loop that never
releases the GIL starves it (viser issue 524).
"""

from __future__ import annotations

import collections
import concurrent.futures
import contextlib
import dataclasses
import logging
import math
import queue
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any, Protocol, cast

import numpy as np

from console.commands import (
    AddIntruder,
    Command,
    CommandError,
    Pause,
    RateLimitError,
    Reset,
    Resume,
    Step,
    Warp,
    command_to_dict,
)
from console.messages import (
    EVENTS_IN_SNAPSHOT,
    Alert,
    ClockState,
    Event,
    PublishedSnapshot,
    RecordingStatus,
    ScenarioInfo,
    Snapshot,
    json_safe,
    to_wire,
)
from console.runtime import Simulation, VehicleBackend
from console.scenarios import available, make_scenario
from console.scenarios.config import ConfigError, to_dict
from console.server.alerts import AlertBook
from console.server.recording.recorder import Recorder, default_run_path, run_meta, scenario_info

log = logging.getLogger(__name__)

SimulationFactory = Callable[[str, int], Simulation]
"""Builds a fresh simulation for (scenario name, seed): used by Reset with a scenario."""

TickHook = Callable[[Simulation], None]
CommandHook = Callable[[Simulation, Command, "Exception | None"], None]

MAX_INTRUDERS = 50
"""Most intruders out at a time (dropped or scripted): one more is refused."""
MAX_RESETS_PER_MINUTE = 10
"""Most resets accepted in any 60 s of wall time (each one starts a recording)."""
MAX_QUEUED = 1000
"""Most commands and queries waiting for the clock thread; one more is refused."""
STEP_SLICE_S = 0.05
"""Wall time (s) of ticks a step runs before the loop takes other commands again."""
STALL_AFTER_S = 3.0
"""The clock counts as stalled when the loop has not come round (or, running, has not
ticked) for this long (s)."""


class RecorderLike(Protocol):
    """What the runner needs of a recorder (``console.server.recording.Recorder``)."""

    def on_tick(self, sim: Simulation) -> None: ...

    def on_command(self, sim: Simulation, command: Command,
                   error: Exception | None = None) -> None: ...

    def close(self) -> None: ...

    def status(self) -> RecordingStatus: ...

    def on_alert(self, sim: Simulation, alert: Alert) -> None: ...


RecorderFactory = Callable[[Simulation], RecorderLike]


def make_simulation(
    scenario_name: str,
    seed: int = 0,
    config_file: str | Path | None = None,
    overrides: dict[str, Any] | None = None,
    *,
    dt: float = 0.1,
    backend_factory: Callable[[Simulation], VehicleBackend] | None = None,
) -> Simulation:
    """A simulation of a registered scenario with its configuration validated.

    Args:
        scenario_name: registry name (``hvu``, ``demo``, …).
        seed: seed of every random draw of the run.
        config_file: scenario TOML file over the shipped defaults.
        overrides: ``{key: value}`` over the file (strings are parsed).
        dt: tick length (s).
        backend_factory: vehicle backend (simulated boats when None).

    Raises:
        ConfigError: unknown scenario, bad file or bad override (a ``ValueError``).
    """
    scenario = make_scenario(scenario_name, config_file, overrides)
    return Simulation(scenario, seed, dt=dt, backend_factory=backend_factory)


def recording_path(out_dir: str | Path, sim: Simulation, *, now: datetime | None = None
                   ) -> Path:
    """Where a new run of ``sim`` is recorded in ``out_dir``
    (:func:`~console.server.recording.default_run_path`)."""
    return default_run_path(sim.scenario.name, sim.seed, out_dir, now=now)


def mcap_recorder_factory(out_dir: str | Path) -> RecorderFactory:
    """A factory writing each run to ``out_dir`` as MCAP (:func:`recording_path`)."""

    def factory(sim: Simulation) -> RecorderLike:
        path = recording_path(out_dir, sim)
        path.parent.mkdir(parents=True, exist_ok=True)
        return Recorder.for_simulation(sim, path)

    return factory


_SNAPSHOT_FIELDS = tuple(f.name for f in dataclasses.fields(Snapshot) if f.name != "metrics")


class BusyError(CommandError):
    """The command was not queued: too many are already waiting (nothing changed)."""


@dataclasses.dataclass
class _Job:
    """One queue entry: commands to apply atomically, or a query to run between ticks."""

    future: concurrent.futures.Future
    commands: tuple[Command, ...] = ()
    query: Callable[[Simulation], Any] | None = None


_STOP = object()


class Runner:
    """Owns a simulation and its clock in one background thread.

    Args:
        sim: the simulation to run.
        factory: builds a new simulation for ``Reset(seed, scenario=...)``; by default
            :func:`make_simulation` with the current backend factory.
        warp: start time warp (``console.commands.WARP_MIN`` to ``WARP_MAX`` × real time).
        paused: start with the clock stopped.
        metrics_period_s: wall seconds between metric refreshes in the snapshot.
        max_publish_hz: cap on snapshots published per wall second while running (at
            high warp not every tick is published; every tick reaches ``on_tick``).
        recorder_factory: opens a recorder for each run (None: no recording).
        max_intruders: most intruders out at a time; one more is refused.
        max_resets_per_minute: most resets in any 60 s (wall) while the clock thread
            runs; more are refused.
        stall_after_s: seconds without the loop coming round (or, while running, without
            a tick) after which :meth:`clock_health` reports a stall.
        alerts: the operator alerts, derived from every published snapshot and every
            refused command, recorded with the run; kept across resets.
    """

    def __init__(
        self,
        sim: Simulation,
        *,
        factory: SimulationFactory | None = None,
        warp: float = 1.0,
        paused: bool = False,
        metrics_period_s: float = 1.0,
        max_publish_hz: float = 30.0,
        recorder_factory: RecorderFactory | None = None,
        max_intruders: int = MAX_INTRUDERS,
        max_resets_per_minute: int = MAX_RESETS_PER_MINUTE,
        stall_after_s: float = STALL_AFTER_S,
        alerts: AlertBook | None = None,
    ) -> None:
        Warp(factor=warp)  # validates the range with the command's own message
        if max_intruders < 0 or max_resets_per_minute < 1:
            raise ValueError("max_intruders must be ≥ 0 and max_resets_per_minute ≥ 1")
        if not (math.isfinite(stall_after_s) and stall_after_s > 0):
            raise ValueError(f"stall_after_s must be > 0 s, got {stall_after_s}")
        self.max_intruders = int(max_intruders)
        self.max_resets_per_minute = int(max_resets_per_minute)
        self.stall_after_s = float(stall_after_s)
        self._reset_times: collections.deque[float] = collections.deque()
        self._step_left = self._step_total = 0
        self._step_kind: Any = "step"
        self._step_job: concurrent.futures.Future | None = None
        self._beat = self._last_tick_at = time.monotonic()
        self._started = False
        if not (math.isfinite(metrics_period_s) and metrics_period_s > 0):
            raise ValueError(f"metrics_period_s must be > 0 s, got {metrics_period_s}")
        if not (math.isfinite(max_publish_hz) and max_publish_hz > 0):
            raise ValueError(f"max_publish_hz must be > 0, got {max_publish_hz}")
        self.sim = sim
        backend = sim.backend_factory
        self.factory: SimulationFactory = factory or (
            lambda name, seed: make_simulation(name, seed, dt=sim.dt, backend_factory=backend))
        self._warp = float(warp)
        self._paused = bool(paused)
        self.metrics_period_s = float(metrics_period_s)
        self._publish_period = 1.0 / float(max_publish_hz)
        self.recorder_factory = recorder_factory
        self.recorder: RecorderLike | None = None
        self.recording: Path | None = None
        self.recording_error: str | None = None
        """The last recording failure of this server (any run), with its file: kept
        across resets so that the operator sees it even once a new run records."""
        self.on_tick: list[TickHook] = []
        self.on_command: list[CommandHook] = []
        self.on_reset: list[TickHook] = []
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=MAX_QUEUED)
        self._cond = threading.Condition()
        self._snapshot: dict[str, Any] = {}
        self._metrics: dict[str, Any] = {}
        self._metrics_at = -math.inf
        self._published_at = -math.inf
        self._params_cache: dict[str, Any] | None = None
        self.params_version = 0
        self.run_id = 0
        self.last_error: str | None = None
        self._thread: threading.Thread | None = None
        self._stopping = False
        self._tick_walls: list[float] = []
        # Enough samples to span the 1.5 s window even at 50× (500 ticks/s at dt 0.1 s):
        # with fewer, a fast machine never sees 0.2 s of history and the factor stays None.
        self._clock_samples: collections.deque[tuple[float, float]] = collections.deque(
            maxlen=2048)
        self._scenario_info = scenario_info(run_meta(sim), bounds=None, run=self.run_id)
        self.alerts = alerts if alerts is not None else AlertBook()
        self.alerts.listeners.append(self._record_alert)
        self._open_recorder()
        self._publish(force=True, metrics=True)

    # -- life cycle ---------------------------------------------------------------------

    def start(self) -> Runner:
        """Start the clock thread (idempotent)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._loop, name="cbpa-runner",
                                            daemon=True)
            self._beat = self._last_tick_at = time.monotonic()
            self._started = True
            self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the thread, fail pending commands, close the recorder.

        The recorder is closed only once the clock thread has ended: a tick or command
        still running after ``timeout`` seconds (a slow step on a loaded machine) is
        waited for, with a warning every ``timeout``, since closing the file under it
        would lose what it records.
        """
        thread = self._thread
        if thread is not None and thread.is_alive():
            with contextlib.suppress(queue.Full):
                self._queue.put(_STOP, timeout=timeout)  # the loop drains a full queue
            thread.join(timeout)
            while thread.is_alive():
                log.warning("the simulation thread has not stopped %.1f s after it was "
                            "asked to (a long tick or command); waiting for it", timeout)
                thread.join(timeout)
        self._thread = None
        self._started = False
        self._end_step()
        while True:
            try:
                job = self._queue.get_nowait()
            except queue.Empty:
                break
            if isinstance(job, _Job) and not job.future.done():
                job.future.set_exception(RuntimeError("the runner stopped"))
        self._close_recorder()

    def __enter__(self) -> Runner:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        """True while the clock thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    @property
    def paused(self) -> bool:
        """True while the clock is stopped."""
        return self._paused

    @property
    def warp(self) -> float:
        """Time warp (× real time)."""
        return self._warp

    # -- the one way in -------------------------------------------------------------------

    def submit(self, command: Command) -> concurrent.futures.Future:
        """Queue a command for the next tick boundary.

        Returns:
            A future resolved with ``{"t", "tick", "kind"}`` once applied, or with the
            :class:`CommandError` that refused it (nothing changed then).
        """
        return self.submit_all([command])

    def submit_all(self, commands: Sequence[Command]) -> concurrent.futures.Future:
        """Queue several commands applied together: all of them, or none on an error.

        A refused command rolls back the tunable state (NOD, scenario and comms
        parameters, holds and radio cuts) the earlier ones changed.
        """
        cmds = tuple(commands)
        for c in cmds:
            if not isinstance(c, Command):
                raise TypeError(f"not a command: {c!r}")
        fut: concurrent.futures.Future = concurrent.futures.Future()
        if not cmds:
            fut.set_exception(CommandError("no commands given"))
            return fut
        self._enqueue(_Job(fut, commands=cmds))
        return fut

    def call(self, query: Callable[[Simulation], Any]) -> concurrent.futures.Future:
        """Run ``query(sim)`` on the clock thread between ticks; its result on the future."""
        fut: concurrent.futures.Future = concurrent.futures.Future()
        self._enqueue(_Job(fut, query=query))
        return fut

    def _enqueue(self, job: _Job) -> None:
        if self._thread is None:
            # Not started (tests, scripts): carry it out now on the caller's thread.
            self._handle(job)
            return
        try:
            self._queue.put_nowait(job)
        except queue.Full:
            job.future.set_exception(BusyError(
                f"the clock thread has {self._queue.maxsize} commands waiting: this one "
                "was not queued; try again"))

    # -- views ----------------------------------------------------------------------------

    def latest_snapshot(self) -> dict[str, Any]:
        """The latest published state (do not mutate it; it is shared)."""
        return self._snapshot

    def wait_for(self, predicate: Callable[[dict[str, Any]], bool], timeout: float = 10.0
                 ) -> dict[str, Any]:
        """Block until a published snapshot satisfies ``predicate``; TimeoutError if not."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while not predicate(self._snapshot):
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError("no snapshot satisfied the condition in time")
                self._cond.wait(left)
            return self._snapshot

    def scenario_info(self) -> ScenarioInfo:
        """What a client needs to build its controls for the current scenario (from the
        run's header, kept when the run starts: no request reads the simulation)."""
        return self._scenario_info

    def parameters(self) -> dict[str, Any]:
        """The live tunable parameters: NOD (fleet and per agent), scenario, comms."""
        cache = self._params_cache
        if cache is None:
            cache = self._params_cache = parameters_of(self.sim)
        return cache

    def real_time_factor(self) -> float | None:
        """Sim seconds per wall second over the last second of running (None if idle).

        Below ``warp`` when the machine cannot tick as fast as asked.
        """
        if self._paused or len(self._clock_samples) < 2:
            return None
        now = time.monotonic()
        recent = [s for s in self._clock_samples if now - s[0] <= 1.5]
        if len(recent) < 2 or recent[-1][0] - recent[0][0] < 0.2:
            return None
        (w0, t0), (w1, t1) = recent[0], recent[-1]
        return round((t1 - t0) / (w1 - w0), 2)

    def clock_health(self) -> dict[str, Any]:
        """Is the clock thread coming round and, while running, ticking?

        Returns:
            ``{"status": "ok" | "stalled" | "error", "stalled_s": seconds or None,
            "detail": text or None}``: "stalled" when the loop has not come round for
            ``stall_after_s`` (a command or query holding it) or, with the clock
            running, no tick has happened for that long; "error" when the clock thread
            was started and is gone, or the last tick failed.
        """
        now = time.monotonic()
        if self._started and not self.running:
            return {"status": "error", "stalled_s": None,
                    "detail": "the clock thread is not running"}
        if self.last_error:
            return {"status": "error", "stalled_s": None, "detail": self.last_error}
        if not self._started:
            return {"status": "ok", "stalled_s": None, "detail": None}
        busy = now - self._beat
        if busy > self.stall_after_s:
            return {"status": "stalled", "stalled_s": round(busy, 3),
                    "detail": f"the clock thread has been busy for {busy:.1f} s"}
        if not self._paused and not self._finished():
            quiet = now - self._last_tick_at
            if quiet > max(self.stall_after_s, 20 * self.sim.dt / self._warp):
                return {"status": "stalled", "stalled_s": round(quiet, 3),
                        "detail": f"running, but no tick for {quiet:.1f} s"}
        return {"status": "ok", "stalled_s": None, "detail": None}

    def step_progress(self) -> tuple[int, int] | None:
        """(ticks left, ticks asked) of the step under way, or None."""
        if self._step_left <= 0 or self._step_job is None:
            return None
        return self._step_left, self._step_total

    def _finished(self) -> bool:
        try:
            return bool(self.sim.scenario.finished(self.sim))
        except Exception:
            return False

    def stats(self) -> dict[str, float]:
        """Wall time per tick over the last ticks (s): mean and max."""
        w = self._tick_walls[-200:]
        return {"tick_wall_mean_s": float(np.mean(w)) if w else 0.0,
                "tick_wall_max_s": float(np.max(w)) if w else 0.0}

    # -- the loop -------------------------------------------------------------------------

    def _loop(self) -> None:
        next_tick = time.monotonic()
        while True:
            now = self._beat = time.monotonic()
            if self._step_left > 0:
                timeout: float | None = 0.0005  # between slices of a step: let others in
            elif self._paused:
                timeout = 0.5
            else:
                # Always wait a little, even when behind, so other threads get the GIL.
                timeout = max(next_tick - now, 0.0005)
            try:
                item = self._queue.get(timeout=timeout)
            except queue.Empty:
                item = None
            if item is _STOP:
                return
            if item is not None:
                was_paused = self._paused
                self._handle(item)
                if was_paused and not self._paused:
                    next_tick = time.monotonic()
                # No `continue`: one command per round, then a due tick or step slice, so
                # a stream of commands cannot starve the clock.
            if self._step_left > 0:
                self._step_slice()
                continue
            if self._paused:
                if item is None:
                    self._publish(force=False)
                continue
            now = time.monotonic()
            if now >= next_tick:
                self._tick()
                next_tick += self.sim.dt / self._warp
                if time.monotonic() - next_tick > 0.5:
                    next_tick = time.monotonic()  # fell far behind: do not try to catch up
                self._publish(force=False)

    def _tick(self) -> None:
        sim = self.sim
        if sim.scenario.finished(sim):
            self._paused = True
            return
        t0 = time.perf_counter()
        try:
            sim.tick()
        except Exception as exc:  # keep the console alive; the operator sees the error
            self._paused = True
            self.last_error = f"tick {sim.tick_count}: {type(exc).__name__}: {exc}"
            log.error("tick failed, clock paused:\n%s", traceback.format_exc())
            return
        self._tick_walls.append(time.perf_counter() - t0)
        self._last_tick_at = time.monotonic()
        self._clock_samples.append((self._last_tick_at, sim.t))
        if len(self._tick_walls) > 1000:
            del self._tick_walls[:500]
        for hook in self._tick_hooks():
            try:
                hook(sim)
            except Exception:
                log.exception("on_tick hook failed")

    def _tick_hooks(self) -> list[TickHook]:
        hooks = list(self.on_tick)
        if self.recorder is not None:
            hooks.append(self.recorder.on_tick)
        return hooks

    def _handle(self, job: _Job) -> None:
        fut = job.future
        if not fut.set_running_or_notify_cancel():
            return
        if job.query is not None:
            try:
                fut.set_result(job.query(self.sim))
            except Exception as exc:
                fut.set_exception(exc)
            return
        if self._step_left > 0 and any(c.clock for c in job.commands):
            self._publish(force=True)
            self._end_step()  # a clock command ends a step under way, where it got to
        saved = _TunableState.save(self.sim)
        n_events = len(self.sim.events)
        done: list[Command] = []
        try:
            for cmd in job.commands:
                self._apply(cmd)
                done.append(cmd)
        except Exception as exc:
            if not isinstance(exc, CommandError):
                log.exception("command %s failed", job.commands)
                exc = CommandError(f"{type(exc).__name__}: {exc}")
            if done and not any(c.clock for c in done):
                saved.restore(self.sim)
                del self.sim.events[n_events:]
            failed = job.commands[len(done)]
            self._notify_command(failed, exc)
            self._publish(force=True)
            fut.set_exception(exc)
            return
        for cmd in done:
            self._notify_command(cmd, None)
        self._params_cache = None
        self.params_version += 1
        self._publish(force=True, metrics=True)
        result = {"t": self.sim.t, "tick": self.sim.tick_count,
                  "kind": [c.kind for c in done] if len(done) > 1 else done[0].kind}
        if self._step_left > 0 and any(isinstance(c, Step) for c in done):
            # This job began a step: its answer waits for the last tick (or interruption).
            self._step_job, self._step_kind = fut, result["kind"]
            return
        fut.set_result(result)

    def _step_slice(self) -> None:
        """Run ticks of the step under way for about STEP_SLICE_S of wall time."""
        deadline = time.perf_counter() + STEP_SLICE_S
        while self._step_left > 0:
            self._tick()
            self._step_left -= 1
            if self.last_error is not None:
                self._step_left = 0
            if time.perf_counter() >= deadline:
                break
        if self._step_left > 0:
            self._publish(force=False)
        else:
            self._publish(force=True, metrics=True)  # published before it is answered
            self._end_step()

    def _end_step(self) -> None:
        """Stop the step under way (if any) and answer it with where the clock is."""
        self._step_left = 0
        fut, self._step_job = self._step_job, None
        if fut is not None and not fut.done():
            fut.set_result({"t": self.sim.t, "tick": self.sim.tick_count,
                            "kind": self._step_kind})

    def _apply(self, cmd: Command) -> None:
        sim = self.sim
        if isinstance(cmd, Pause):
            self._paused = True
            sim.apply(cmd)
        elif isinstance(cmd, Resume):
            if sim.scenario.finished(sim):
                raise CommandError("the mission is over; reset to run again")
            self._paused = False
            self.last_error = None
            self._last_tick_at = time.monotonic()
            sim.apply(cmd)
        elif isinstance(cmd, Warp):
            self._warp = float(cmd.factor)
            sim.apply(cmd)
        elif isinstance(cmd, Step):
            self._paused = True
            sim.apply(cmd)
            if threading.current_thread() is self._thread:
                # Sliced by the loop, so other commands (a HOLD…) interleave.
                self._step_left, self._step_total = cmd.ticks, cmd.ticks
            else:  # not started (tests, scripts): all of it now, on the caller's thread
                for _ in range(cmd.ticks):
                    self._tick()
                    if self.last_error is not None:
                        break
        elif isinstance(cmd, Reset):
            self._check_reset_rate()
            self._reset(cmd)
            self._reset_times.append(time.monotonic())
        else:
            if isinstance(cmd, AddIntruder):
                self._check_intruder_cap()
            sim.apply(cmd)

    def _check_reset_rate(self) -> None:
        """Refuse a reset beyond max_resets_per_minute while the clock thread serves
        clients (a runner driven inline by a script, never started, is not limited)."""
        if not self._started:
            return
        now = time.monotonic()
        while self._reset_times and now - self._reset_times[0] >= 60.0:
            self._reset_times.popleft()
        if len(self._reset_times) >= self.max_resets_per_minute:
            wait = 60.0 - (now - self._reset_times[0])
            raise RateLimitError(f"too many resets: at most {self.max_resets_per_minute} a "
                              f"minute; try again in {wait:.0f} s", wait)

    def _check_intruder_cap(self) -> None:
        out = live_intruders(self.sim)
        if out >= self.max_intruders:
            raise CommandError(f"at most {self.max_intruders} intruders at a time: {out} "
                               "are out; wait for some to leave, or reset")

    def _reset(self, cmd: Reset) -> None:
        name = cmd.scenario or self.sim.scenario.name
        if name not in available():
            raise CommandError(
                f"unknown scenario {name!r}; available: {', '.join(available())}")
        if cmd.scenario is None or cmd.scenario == self.sim.scenario.name:
            new = None
        else:
            try:
                new = self.factory(name, cmd.seed)
            except (ConfigError, ValueError) as exc:
                raise CommandError(f"cannot start {name}: {exc}") from None
        self._close_recorder()
        self._clock_samples.clear()  # sim time restarts: no rate across the reset
        if new is None:
            self.sim.reset(cmd.seed)
        else:
            self.sim = new
        self.last_error = None
        self.run_id += 1
        self._last_tick_at = time.monotonic()
        self._metrics_at = -math.inf
        self.sim.apply(cmd)
        self._scenario_info = scenario_info(run_meta(self.sim), bounds=None, run=self.run_id)
        self._open_recorder()
        for hook in self.on_reset:
            hook(self.sim)

    def _notify_command(self, cmd: Command, error: Exception | None) -> None:
        if error is not None:
            self.alerts.command_refused(command_to_dict(cmd), str(error), t_sim=self.sim.t,
                                        run=self.run_id)
        hooks = list(self.on_command)
        if self.recorder is not None:
            hooks.append(self.recorder.on_command)
        for hook in hooks:
            try:
                hook(self.sim, cmd, error)
            except Exception:
                log.exception("on_command hook failed")

    def _record_alert(self, alert: Alert) -> None:
        if self.recorder is not None:
            self.recorder.on_alert(self.sim, alert)

    def _open_recorder(self) -> None:
        if self.recorder_factory is None:
            return
        try:
            self.recorder = self.recorder_factory(self.sim)
            self.recording = getattr(self.recorder, "path", None)
        except Exception as exc:
            log.exception("could not open the recorder: this run is not recorded")
            self.recorder = None
            self.recording = None
            self.recording_error = f"run {self.run_id} is not recorded: {exc}"

    def recording_status(self) -> RecordingStatus | None:
        """The current run's recording state (``Recorder.status``), None unrecorded by
        choice; a failure is also kept in :attr:`recording_error`."""
        if self.recorder is None:
            if self.recorder_factory is None:
                return None
            return {"recording": False, "path": None, "files": [],
                    "error": self.recording_error, "error_t": None, "bytes": 0}
        status = self.recorder.status()
        if status.get("error"):
            where = status.get("path") or self.recording or "?"
            self.recording_error = f"run {self.run_id} ({where}): {status['error']}"
        return status

    def _close_recorder(self) -> None:
        if self.recorder is not None:
            self.recording_status()  # keep a failure that happened during the run
            try:
                self.recorder.close()
            except Exception as exc:
                log.exception("closing the recorder failed")
                self.recording_error = f"run {self.run_id}: closing the recording failed: {exc}"
        self.recorder = None

    def _publish(self, *, force: bool, metrics: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._published_at < self._publish_period:
            return
        sim = self.sim
        if metrics or now - self._metrics_at >= self.metrics_period_s:
            try:
                self._metrics = json_safe(sim.scenario.metrics(sim))
            except Exception as exc:
                self._metrics = {"error": f"{type(exc).__name__}: {exc}"}
            self._metrics_at = now
        model: Snapshot = sim.snapshot_message(metrics=False)
        published = PublishedSnapshot(
            **{name: getattr(model, name) for name in _SNAPSHOT_FIELDS},
            metrics=self._metrics,
            clock=ClockState(paused=self._paused, warp=self._warp,
                             finished=bool(sim.scenario.finished(sim)),
                             real_time_factor=self.real_time_factor()),
            # the simulation's log entries are Events ({t, tick, command})
            events=cast(list[Event], sim.events[-EVENTS_IN_SNAPSHOT:]), run=self.run_id,
            params_version=self.params_version, error=self.last_error,
            recording=str(self.recording) if self.recording else None,
            recording_status=self.recording_status(),
            recording_error=self.recording_error)
        snap: dict[str, Any] = to_wire(published)
        bounds = snap["world"].get("bounds")
        if bounds != self._scenario_info.bounds:
            self._scenario_info = dataclasses.replace(self._scenario_info, bounds=bounds)
        with self._cond:
            self._snapshot = snap
            self._published_at = now
            self._cond.notify_all()
        self.alerts.observe(snap)


@dataclasses.dataclass
class _TunableState:
    """What a batch of commands may change, kept to roll back a refused batch."""

    params: Any
    u: np.ndarray
    scenario_config: Any
    comms_config: Any
    held: np.ndarray
    radio_cut: np.ndarray

    @classmethod
    def save(cls, sim: Simulation) -> _TunableState:
        return cls(sim.params.copy(), sim.u.copy(), sim.scenario.config, comms_config(sim),
                   sim.held.copy(), sim.radio_cut.copy())

    def restore(self, sim: Simulation) -> None:
        sim.params = self.params
        sim.u = self.u
        if sim.scenario.config is not self.scenario_config:
            sim.scenario.set_config(self.scenario_config)
        if comms_config(sim) is not self.comms_config:
            sim.comms.set_config(self.comms_config)
        sim.held[:] = self.held
        sim.radio_cut[:] = self.radio_cut


def live_intruders(sim: Simulation) -> int:
    """Intruders out now: the scenario's count (``Scenario.intruders_out``) when it keeps
    one, else the intruders dropped in this run (every add_intruder in the event log)."""
    kept = sim.scenario.intruders_out()
    if kept is not None:
        return kept
    return sum(1 for e in sim.events if e.get("command", {}).get("kind") == "add_intruder")


def comms_config(sim: Simulation) -> Any:
    """The comms parameters that rule the next exchange (a live edit waits for it)."""
    # CommsModel.set_config stages the change until the next exchange; the operator
    # should see what they set, so report the staged config when there is one.
    return sim.comms.next_config


def parameters_of(sim: Simulation) -> dict[str, Any]:
    """The tunable parameters of ``sim``: NOD (fleet, heterogeneous keys, per agent),
    the scenario's config and the comms config, as plain JSON-able values."""
    rows = {name: sim.params.row(i) for i, name in enumerate(sim.names)}
    first = rows[sim.names[0]]
    mixed = sorted(k for k in first if any(r[k] != first[k] for r in rows.values()))
    return {
        "nod": {"fleet": dict(first), "heterogeneous": mixed, "agents": rows},
        "scenario": json_safe(to_dict(sim.scenario.config)),
        "comms": json_safe(dataclasses.asdict(comms_config(sim))),
    }
