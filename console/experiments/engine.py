"""Where tasks run: an embedded local Ray (default), an existing Ray cluster, or a local
process pool — and :func:`run_tasks`, which skips what a store already holds and
appends every finished task to it.

Ray is started, or reached, only on 127.0.0.1 unless ``address`` names another host:
the embedded instance runs with ``_node_ip_address="127.0.0.1"``, no dashboard, no usage
reporting and a small object store, and Ray is told not to swap the loopback address
for the machine's network address (``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``, which on
Linux keeps every Ray socket on 127.0.0.1). Its workers run at the caller's niceness,
as the pool's do (Ray's own default is nice 15). Workers import ``console`` from the
environment their node was started in; before the first task the driver compares a
fingerprint of the code the workers import with its own and refuses a mismatch, since
other code would give other numbers.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any

from console.experiments.progress import ProgressBar
from console.experiments.store import ResultStore
from console.experiments.tasks import TaskSpec, code_fingerprint, model_code, run_task

ENGINES = ("ray", "local")


class EngineError(RuntimeError):
    """The engine cannot start or reach its cluster, or a task failed."""


WORKER_NICENESS_ENV = "RAY_worker_niceness"
"""The environment variable the raylet reads for the increment it adds to its workers'
niceness (default 15; the raylet itself runs at the caller's niceness)."""


def _is_loopback(address: str | None) -> bool:
    """True for the embedded instance, ``auto`` and addresses on 127.x / localhost."""
    if address is None or address == "auto":
        return True
    host = address.removeprefix("ray://").rsplit(":", 1)[0].strip("[]")
    return host in ("localhost", "::1") or host.startswith("127.")


@dataclass(frozen=True)
class EngineConfig:
    """How to run tasks.

    Attributes:
        engine: ``ray`` (embedded local Ray, or ``address``) or ``local`` (a process
            pool on this machine). With one worker and no address the tasks run in this
            process, one after another, whichever the engine.
        workers: CPUs of the embedded Ray / processes of the pool (default: every
            core); ignored with ``address`` (the cluster has its own).
        address: an existing Ray cluster: ``ray://host:10001`` (Ray Client),
            ``host:6379`` (its GCS) or ``auto`` (the one ``ray start`` left on this
            machine).
    """

    engine: str = "ray"
    workers: int | None = None
    address: str | None = None

    def __post_init__(self) -> None:
        if self.engine not in ENGINES:
            raise ValueError(f"--engine must be one of {', '.join(ENGINES)}, got "
                             f"{self.engine!r}")
        if self.workers is not None and (isinstance(self.workers, bool)
                                         or int(self.workers) != self.workers
                                         or self.workers < 1):
            raise ValueError(f"--workers must be ≥ 1, got {self.workers}")
        if self.address is not None and self.engine != "ray":
            raise ValueError("--address needs --engine ray")
        if self.address is not None and not self.address.strip():
            raise ValueError("--address is empty")

    @property
    def n_workers(self) -> int:
        """The worker count asked for (every core if not given)."""
        return int(self.workers or os.cpu_count() or 1)

    @property
    def inline(self) -> bool:
        """One worker and no cluster: the tasks run one after another in this process
        (whatever ``engine``: neither Ray nor a pool would add anything)."""
        return self.address is None and self.n_workers == 1

    def describe(self) -> str:
        """One line for the output: where the tasks ran."""
        if self.inline:
            return "this process (1 worker)"
        if self.engine == "local":
            return f"local pool, {self.n_workers} process(es)"
        if self.address:
            return f"Ray cluster at {self.address}"
        return f"embedded Ray, {self.n_workers} CPU(s)"


class Engine:
    """An engine (a context manager that stops what it started): :meth:`imap` runs specs
    and yields the rows of the tasks as they finish, in batches (the tasks finished at
    the same moment); it starts the engine on first use.

    Args:
        config: the engine to start.
    """

    def __init__(self, config: EngineConfig | None = None) -> None:
        self.config = config or EngineConfig()
        self._ray: Any = None
        self._owns_ray = False
        self._remote: Any = None
        self._pool: ProcessPoolExecutor | None = None
        self.cpus = self.config.n_workers
        self._started = False

    def describe(self) -> str:
        """One line for the output: where the tasks ran (with the cluster's CPUs)."""
        if self.config.address:
            plural = "s" if self.cpus != 1 else ""
            return f"Ray cluster at {self.config.address} ({self.cpus} CPU{plural})"
        return self.config.describe()

    # -- life cycle --------------------------------------------------------------------
    def __enter__(self) -> Engine:
        return self

    def start(self) -> None:
        """Start Ray (or reach the cluster) or the pool, unless started already. Called
        by the first :meth:`imap` with work to do, so a run that finds everything in its
        store starts nothing."""
        if self._started:
            return
        if self.config.inline:
            pass
        elif self.config.engine == "ray":
            self._start_ray()
        else:
            self._pool = ProcessPoolExecutor(max_workers=self.cpus)
        self._started = True

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop what this engine started (the embedded Ray, the pool)."""
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
        if self._ray is not None and self._owns_ray:
            self._ray.shutdown()
        self._ray = None
        self._started = False

    def _start_ray(self) -> None:
        cfg = self.config
        if cfg.address not in (None, "auto"):
            _check_reachable(cfg.address)
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        loopback = _is_loopback(cfg.address)
        if loopback:
            os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
        try:
            import ray
        except ImportError as exc:
            raise EngineError(f"Ray is not installed ({exc}); pip install ray, or use "
                              "--engine local") from None
        self._ray = ray
        if ray.is_initialized():  # someone in this process started it: use, do not stop
            self._owns_ray = False
        else:
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                      "logging_level": logging.WARNING}
            if cfg.address is None:
                kwargs.update(num_cpus=self.cpus, _node_ip_address="127.0.0.1",
                              object_store_memory=256 * 1024 * 1024)
                # Ray's raylet raises its workers' niceness by 15 unless told otherwise,
                # so on a machine with anything else to do an embedded run would starve
                # while the pool (whose processes inherit ours) would not. The setting is
                # an increment on the raylet's own niceness, which is ours: 0 keeps ours.
                os.environ.setdefault(WORKER_NICENESS_ENV, "0")
            elif cfg.address.startswith("ray://"):
                kwargs = {"logging_level": logging.WARNING}
            elif loopback:
                kwargs["_node_ip_address"] = "127.0.0.1"
            try:
                ray.init(address=cfg.address, **kwargs)
            except Exception as exc:
                where = cfg.address or "an embedded instance"
                raise EngineError(f"cannot start or reach Ray ({where}): "
                                  f"{str(exc).splitlines()[0] if str(exc) else exc}") from None
            self._owns_ray = True
        if cfg.address is not None:
            self.cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._remote = ray.remote(num_cpus=1, max_retries=2)(run_task)
        self._check_workers()

    def _check_workers(self) -> None:
        """Refuse workers that import other code than this driver."""
        ray = self._ray
        mine = code_fingerprint()
        try:
            theirs = ray.get(ray.remote(num_cpus=1)(code_fingerprint).remote())
        except Exception as exc:
            raise EngineError(f"Ray workers cannot run cbpa-console's code: "
                              f"{str(exc).splitlines()[0]}") from None
        self.worker_code = theirs
        if (theirs["code"], theirs["model_version"]) != (mine["code"], mine["model_version"]):
            raise EngineError(
                f"Ray workers import other code (console at {theirs['path']}, code "
                f"{theirs['code']}) than this driver ({mine['path']}, code {mine['code']}); "
                "start the cluster's nodes in an environment with the same cbpa-console")

    # -- running -----------------------------------------------------------------------
    def imap(self, specs: Sequence[TaskSpec]) -> Iterator[list[dict[str, Any]]]:
        """Run ``specs``; yield the rows of finished tasks as they come (any order).

        At most about twice as many tasks as CPUs are queued at a time, so that an
        interrupted run leaves little work submitted; on interruption (or if the
        consumer stops early) what is queued is cancelled.
        """
        if not specs:
            return
        self.start()
        if self._ray is not None:
            yield from self._imap_ray(specs)
        elif self._pool is None:
            for spec in specs:
                yield [run_task(spec)]
        else:
            yield from self._imap_pool(specs)

    def _imap_ray(self, specs: Sequence[TaskSpec]) -> Iterator[list[dict[str, Any]]]:
        ray = self._ray

        def finished(refs: list[Any]) -> list[Any]:
            ready, rest = ray.wait(refs, num_returns=1)
            if rest:  # and whatever else is done by now
                ready += ray.wait(rest, num_returns=len(rest), timeout=0)[0]
            return ready

        def cancel(refs: list[Any]) -> None:
            # An embedded Ray is shut down by close(), which stops its workers;
            # cancelling here as well races the replies of the running tasks, which
            # crashes the driver in Ray's task submitter (a RAY_CHECK; seen once in CI
            # as exit 1 with a C++ stack instead of the 130 of an interrupted run). On a
            # cluster that outlives this driver, cancel what is queued to free its CPUs.
            if not self._owns_ray:
                for ref in refs:
                    with contextlib.suppress(Exception):  # finished or gone already
                        ray.cancel(ref, force=False)

        yield from _windowed(specs, self.cpus, self._remote.remote, finished, ray.get,
                             cancel)

    def _imap_pool(self, specs: Sequence[TaskSpec]) -> Iterator[list[dict[str, Any]]]:
        pool = self._pool
        assert pool is not None

        def finished(futures: list[Future[dict[str, Any]]]) -> list[Future[dict[str, Any]]]:
            return list(wait(futures, return_when=FIRST_COMPLETED)[0])

        def cancel(futures: list[Future[dict[str, Any]]]) -> None:
            for fut in futures:
                fut.cancel()

        yield from _windowed(specs, self.cpus, lambda spec: pool.submit(run_task, spec),
                             finished, lambda fut: fut.result(), cancel)


def _windowed(specs: Sequence[TaskSpec], cpus: int, submit: Callable[[TaskSpec], Any],
              finished: Callable[[list[Any]], list[Any]],
              result: Callable[[Any], dict[str, Any]],
              cancel: Callable[[list[Any]], None]) -> Iterator[list[dict[str, Any]]]:
    """Keep about twice as many tasks as CPUs submitted; yield the rows of each batch of
    finished ones; cancel what is still pending if interrupted or closed early.

    ``submit`` returns a handle (a Ray object ref, a future); ``finished`` blocks until
    at least one of the handles given is done and returns the done ones; ``result``
    returns a done handle's row or raises the task's error.
    """
    window = max(2, 2 * cpus)
    todo = iter(specs)
    pending: dict[Any, TaskSpec] = {}

    def fill() -> None:
        for spec in todo:
            pending[submit(spec)] = spec
            if len(pending) >= window:
                break

    try:
        fill()
        while pending:
            rows = []
            for handle in finished(list(pending)):
                spec = pending.pop(handle)
                try:
                    rows.append(result(handle))
                except Exception as exc:
                    raise EngineError(_task_failed(spec, exc)) from None
            fill()
            yield rows
    finally:
        cancel(list(pending))


def _check_reachable(address: str, timeout_s: float = 3.0) -> None:
    """Fail fast (Ray itself retries for minutes) when nothing listens at ``address``
    (``[ray://]host:port``)."""
    import socket

    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        raise EngineError(f"--address {address}: expected [ray://]HOST:PORT or auto")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise EngineError(f"cannot start or reach Ray ({address}): nothing answers there "
                          f"({exc.strerror or exc})") from None


def _task_failed(spec: TaskSpec, exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    last = text[-1] if text else type(exc).__name__
    return (f"a task failed ({spec.runner} {spec.scenario} seed {spec.seed}, labels "
            f"{spec.labels}, params {spec.params}): {last}")


def run_tasks(specs: Sequence[TaskSpec], store: ResultStore, engine: Engine, *,
              label: str = "", unit: str = "tasks", progress: bool | None = None,
              reuse_stale: bool = False) -> list[dict[str, Any]]:
    """Run the specs the store does not hold yet, appending each batch of finished
    tasks to it as it comes, and return the rows of every spec in spec order.

    A repeated spec (same task id) runs once. Interrupted (Ctrl-C), the store keeps every
    batch written before; running the same specs again runs only the rest.

    A task whose rows were all made by other model code (their ``model_code`` is not
    this process's :func:`~console.experiments.tasks.model_code`, or is unknown: a row
    from before the column) is *stale*: it runs again, and its new row is the one read
    from then on; the old row stays in the store. The first call on a store that meets
    stale rows says so on stderr (once per store object).

    Args:
        specs: the tasks.
        store: where results are kept and looked up.
        engine: a started :class:`Engine`.
        label: the progress bar's label.
        unit: what a task is called in the bar (``games``).
        progress: draw the bar (default: when stderr is a terminal).
        reuse_stale: count stale rows as done instead (for a change known to leave the
            numbers as they were, e.g. checked with ``scripts/same_runs.py``).
    """
    unique: dict[str, TaskSpec] = {}
    for s in specs:
        unique.setdefault(s.task_id, s)
    code = model_code()
    held = store.codes()
    stale = [tid for tid in unique if tid in held and code not in held[tid]]
    if stale:
        _tell_stale(store, unit, len(stale), len(unique),
                    sum(held[tid] == {None} for tid in stale), reuse_stale)
    todo = [s for tid, s in unique.items()
            if tid not in held or (code not in held[tid] and not reuse_stale)]
    bar = ProgressBar(len(unique), label, done=len(unique) - len(todo), enabled=progress,
                      unit=unit)
    try:
        for rows in engine.imap(todo):
            store.append(rows)
            bar.update(len(rows))
    finally:
        bar.close()
    by_id = {r["task_id"]: r for r in store.rows() if r["task_id"] in unique}
    missing = [tid for tid in unique if tid not in by_id]
    if missing:  # pragma: no cover - the loop above writes every task or raises
        raise EngineError(f"{len(missing)} task(s) finished without a row in {store.path}")
    return [by_id[s.task_id] for s in specs]


def _tell_stale(store: ResultStore, unit: str, n: int, of: int, unknown: int,
                reuse: bool) -> None:
    """Say once per store object that ``n`` of the ``of`` tasks asked for have rows from
    other model code only (``unknown`` of them: code not recorded)."""
    if store.told_stale:
        return
    store.told_stale = True
    why = (f" ({unknown} from before the store recorded the code)" if unknown == n else
           f" ({unknown} of them from before the store recorded the code)" if unknown
           else "")
    what = ("kept, as --reuse-stale asks" if reuse else
            "they are run again; pass --reuse-stale to keep them instead")
    print(f"{store.path}: {n} of the {of} {unit} asked for have rows made by other model "
          f"code{why}: {what}", file=sys.stderr)


__all__ = ["ENGINES", "Engine", "EngineConfig", "EngineError", "run_tasks"]
