"""Experiments at scale: sweeps, tournaments, evaluations and tuning on Ray, resumable.

This package is orchestration, not model: it runs the model's public entry points
(:mod:`console.experiments.tasks` is the one adapter) on an embedded local Ray, an
existing Ray cluster or a local process pool (:mod:`~console.experiments.engine`), keeps
one row per finished game or run in a Parquet store that survives interruption
(:mod:`~console.experiments.store`), summarises and plots it
(:mod:`~console.experiments.analysis`) and tunes gains
(:mod:`~console.experiments.tune`). The ``cbpa batch``, ``evaluate``, ``sweep``, ``tune``
and ``results`` commands are its command line; ``docs/experiments.md`` the guide.
"""

from console.experiments.engine import Engine, EngineConfig, EngineError, run_tasks
from console.experiments.store import ResultStore, StoreError
from console.experiments.tasks import TaskSpec, resolve_config, run_task

__all__ = [
    "Engine",
    "EngineConfig",
    "EngineError",
    "ResultStore",
    "StoreError",
    "TaskSpec",
    "resolve_config",
    "run_task",
    "run_tasks",
]
