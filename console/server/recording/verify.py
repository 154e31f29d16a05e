"""Deterministic re-run of a recorded run: :func:`verify_log` rebuilds the scenario from the
log's ``/run/meta``, re-applies the recorded operator commands before the ticks they
preceded, and compares opinions, attention and poses."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from console.commands import (
    Command,
    CommandError,
    command_from_dict,
)
from console.runtime import MODEL_VERSION, SimulatedBackend
from console.server.recording.log import RunLog

# -- deterministic re-run --------------------------------------------------------------------

@dataclass(frozen=True)
class VerifyResult:
    """The outcome of re-running a log.

    Attributes:
        ok: True when every compared tick matches within ``tolerance``.
        ticks_compared: recorded ticks compared.
        max_dz: largest |Δz| over all ticks, agents and options.
        max_du: largest |Δu|.
        max_dpos: largest |Δx|, |Δy| (m), informative.
        option_mismatches: (tick, agent) pairs whose option differed.
        first_bad_tick: the first tick beyond tolerance, or None.
        commands_applied: operator commands re-applied.
        tolerance: the tolerance used.
        reason: why verification could not run or failed, in words.
    """

    ok: bool
    ticks_compared: int
    max_dz: float
    max_du: float
    max_dpos: float
    option_mismatches: int
    first_bad_tick: int | None
    commands_applied: int
    tolerance: float
    reason: str = ""


def rebuild_scenario(meta: dict[str, Any]) -> Any:
    """A fresh scenario of the recorded name and config."""
    from console.scenarios import scenario_class
    from console.scenarios.config import build

    cls = scenario_class(meta["scenario"])
    return cls(build(cls.Config, meta["config"]))


def rebuild_simulation(meta: dict[str, Any]) -> Any:
    """A fresh simulation of the recorded scenario, config, seed, dt and substeps."""
    from console.runtime import Simulation

    return Simulation(rebuild_scenario(meta), seed=int(meta["seed"]), dt=float(meta["dt"]),
                      nod_substeps=int(meta.get("nod_substeps", 1)))


def verify_log(log: RunLog, *, tolerance: float = 1e-9,
               progress: Callable[[float], None] | None = None) -> VerifyResult:
    """Re-run ``log`` from its seed, config and commands; compare opinions per tick.

    Accepted non-clock commands are applied, in recorded order, just before the tick
    that followed them (``sim.tick_count`` equal to the recorded ``tick``).
    """
    if not (math.isfinite(tolerance) and tolerance >= 0):
        raise ValueError(f"tolerance must be a non-negative number, got {tolerance}")
    meta = log.meta

    def fail(reason: str, **kw: Any) -> VerifyResult:
        base: dict[str, Any] = dict(
            ok=False, ticks_compared=0, max_dz=math.nan, max_du=math.nan, max_dpos=math.nan,
            option_mismatches=0, first_bad_tick=None, commands_applied=0,
            tolerance=tolerance, reason=reason)
        base.update(kw)
        return VerifyResult(**base)

    recorded_model = int(meta.get("model_version", 1))
    if recorded_model != MODEL_VERSION:
        return fail(f"recorded with model version {recorded_model} (cbpa "
                    f"{meta.get('version', '?')}); this build runs model version "
                    f"{MODEL_VERSION}, whose numerics differ: the log still replays and "
                    "exports, but cannot be re-run to the bit")
    simulated = SimulatedBackend.__name__  # run_meta records type(sim.backend).__name__
    if meta.get("backend", simulated) != simulated:
        return fail(f"the run used the {meta['backend']} backend; only simulated "
                    "fleets re-run deterministically")
    if int(meta.get("start_tick", 0)) != 0:
        return fail(f"recording started at tick {meta['start_tick']}, not at the start")
    if not len(log):
        return fail("the log holds no complete tick")
    sim = rebuild_simulation(meta)
    if sim.names != log.names:
        return fail(f"the rebuilt fleet {sim.names} differs from the log's {log.names}")
    pending: dict[int, list[Command]] = {}
    for c in log.commands:
        if c.get("error") or c.get("clock"):
            continue
        pending.setdefault(int(c["tick"]), []).append(command_from_dict(c["command"]))
    index = {int(tk): k for k, tk in enumerate(log.ticks)}
    end = int(log.ticks[-1])
    max_dz = max_du = max_dpos = 0.0
    mism, compared, applied = 0, 0, 0
    first_bad: int | None = None

    def compare() -> None:
        nonlocal max_dz, max_du, max_dpos, mism, compared, first_bad
        k = index.get(sim.tick_count)
        if k is None:
            return
        dz = float(np.max(np.abs(sim.Z - log.z[k]))) if sim.Z.size else 0.0
        du = float(np.max(np.abs(sim.u - log.u[k])))
        dp = float(max(np.max(np.abs(sim.state.x - log.x[k])),
                       np.max(np.abs(sim.state.y - log.y[k]))))
        bad_opt = int(np.sum(sim.option != log.option[k]))
        if not (dz <= tolerance and du <= tolerance and bad_opt == 0) and first_bad is None:
            first_bad = sim.tick_count
        max_dz, max_du, max_dpos = max(max_dz, dz), max(max_du, du), max(max_dpos, dp)
        mism += bad_opt
        compared += 1

    compare()
    while sim.tick_count < end:
        for cmd in pending.pop(sim.tick_count, []):
            try:
                sim.apply(cmd)
                applied += 1
            except CommandError as exc:
                return fail(f"recorded command {cmd.kind} at tick {sim.tick_count} was "
                            f"refused on re-run: {exc}", commands_applied=applied)
        sim.tick()
        compare()
        if progress is not None and sim.tick_count % 100 == 0:
            progress(sim.t)
    ok = first_bad is None and compared == len(log)
    reason = "" if ok else (
        f"tick {first_bad}: opinions differ beyond {tolerance:g}" if first_bad is not None
        else f"compared {compared} of {len(log)} recorded ticks")
    return VerifyResult(ok=ok, ticks_compared=compared, max_dz=max_dz, max_du=max_du,
                        max_dpos=max_dpos, option_mismatches=mism, first_bad_tick=first_bad,
                        commands_applied=applied, tolerance=tolerance, reason=reason)
