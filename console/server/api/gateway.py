"""The API's one way to the simulation: commands through the runner's queue, queries on
its clock thread, answers as HTTP statuses."""

from __future__ import annotations

import concurrent.futures
import math
from collections.abc import Callable
from typing import Any

from fastapi import HTTPException
from fastapi.responses import JSONResponse

from console.commands import NAME_MAX, Command, CommandError, RateLimitError, text_problem
from console.runtime import Simulation
from console.server.api.models import CommandResult
from console.server.runner import BusyError, Runner


def is_index(ref: str) -> bool:
    """True for a vehicle index in a path: 1–6 ASCII digits (``"٣"`` is not one)."""
    return ref.isascii() and ref.isdigit() and len(ref) <= 6


class Gateway:
    """What every endpoint uses to reach the simulation (never ``runner.sim``).

    Args:
        runner: the clock owner.
        timeout_s: how long a request waits for its command or query (s).
    """

    def __init__(self, runner: Runner, timeout_s: float) -> None:
        self.runner = runner
        self.timeout_s = float(timeout_s)

    @staticmethod
    def refused(exc: CommandError) -> HTTPException:
        """The HTTP answer of a refused command: 503 busy, 429 rate-limited, else 422."""
        if isinstance(exc, BusyError):
            return HTTPException(status_code=503, detail=str(exc))
        if isinstance(exc, RateLimitError):
            return HTTPException(status_code=429, detail=str(exc), headers={
                "Retry-After": str(max(1, math.ceil(exc.retry_after_s)))})
        return HTTPException(status_code=422, detail=str(exc))

    def run(self, *commands: Command) -> Any:
        """Apply ``commands`` together through the self.runner's queue; a CommandResult (200),
        a 202 JSONResponse for a long step still under way, or an HTTPException."""
        fut = self.runner.submit_all(list(commands))
        try:
            res = fut.result(timeout=self.timeout_s)
        except CommandError as exc:
            raise self.refused(exc) from None
        except concurrent.futures.TimeoutError:
            if fut.cancel():  # never started: it never will be, so 503 means not done
                raise HTTPException(
                    status_code=503, detail="the clock thread is busy: the command was not "
                    "applied and has been cancelled; try again") from None
            try:  # started: a step under way is answered now, anything else shortly
                res = fut.result(timeout=0.0 if self.runner.step_progress() else self.timeout_s)
            except CommandError as exc:
                raise self.refused(exc) from None
            except concurrent.futures.TimeoutError:
                snap = self.runner.latest_snapshot()
                left = self.runner.step_progress()
                detail = (f"stepping: {left[0]} of {left[1]} ticks still to go; pause to "
                          "stop" if left else "still being applied")
                body = CommandResult(kind=[c.kind for c in commands] if len(commands) > 1
                                     else commands[0].kind, t=snap["t"], tick=snap["tick"],
                                     done=False, detail=detail)
                return JSONResponse(body.model_dump(), status_code=202)
        return CommandResult(kind=res["kind"], t=res["t"], tick=res["tick"])

    def query(self, fn: Callable[[Simulation], Any]) -> Any:
        """``fn(sim)`` on the clock thread, between ticks (503 if it is too busy)."""
        fut = self.runner.call(fn)
        try:
            return fut.result(timeout=self.timeout_s)
        except concurrent.futures.TimeoutError:
            fut.cancel()
            raise HTTPException(status_code=503,
                                detail="the clock thread is busy; try again") from None

    def vehicle(self, ref: str | int) -> str | int:
        """A path segment as a name, or as an index when it is ASCII digits and not a name."""
        if isinstance(ref, str):
            problem = text_problem(ref, NAME_MAX)
            if problem is not None:
                raise HTTPException(status_code=422, detail=f"vehicle: {problem}")
            if ref not in self.runner.scenario_info().vehicles and is_index(ref):
                return int(ref)
        return ref

    @staticmethod
    def make(cls: type[Command], **kw: Any) -> Command:
        """``cls(**kw)``, a 422 when the command refuses its fields."""
        try:
            return cls(**kw)
        except CommandError as exc:
            raise HTTPException(status_code=422, detail=str(exc)) from None

