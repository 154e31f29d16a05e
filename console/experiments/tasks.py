"""One experiment task: a spec that names one game or run, and :func:`run_task`.

This module is the only place where the experiment layer calls the model. A
:class:`TaskSpec` holds everything a task needs — the runner, the scenario, the seed, the
scenario's *resolved* configuration (every key, as plain values) and the runner's own
arguments — so that a worker anywhere (a local process, a Ray worker on another machine)
computes the same result from the spec alone: nothing is read from the worker's files or
environment, and nothing but the spec seeds it.

Runners (the model's public entry points today):

* ``ctf_game`` — one headless capture-the-flag game,
  :func:`console.scenarios.ctf.game.play_game`, blue from ``extra["blue"]`` with the
  config's CBPA parameters, red the config's ``red`` policy or an outside team
  ``extra["red"]`` (``module:factory``), the rules from the config; a red ``cbpa`` or
  ``no-nod`` takes the config's CBPA parameters too (the ablation is our team with zero
  couplings), ``default``, ``rule-based`` and outside teams their own;
* ``simulation`` — ``Simulation(scenario, seed).run(duration)`` and
  ``scenario.metrics(sim)``, for any scenario;
* ``hvu_study`` / ``seek_sample_study`` — one run of ``cbpa evaluate``'s studies (the
  same Simulation, plus the study's own measurements).

:func:`run_task` returns the task's *row*: identifiers, the metrics that are numbers (as
floats; nested dicts of numbers flattened with dots) and the whole record as JSON.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

RUNNERS = ("ctf_game", "simulation", "hvu_study", "seek_sample_study")
"""The runner names a :class:`TaskSpec` may carry."""

ROW_KEYS = ("task_id", "config_hash", "scenario", "runner", "seed", "labels", "params",
            "record", "wall_s", "model_version", "model_code")
"""The identifier and bookkeeping columns of every row; metrics are ``m.<name>``."""


def _canonical(obj: Any) -> str:
    """Stable JSON text of plain values (sorted keys, no spaces)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False,
                      default=_plain)


def _plain(v: Any) -> Any:
    """JSON fallback for numpy scalars and arrays and tuples."""
    if hasattr(v, "item") and callable(v.item) and getattr(v, "ndim", 1) == 0:
        return v.item()
    if hasattr(v, "tolist"):
        return v.tolist()
    if isinstance(v, set | frozenset):
        return sorted(v)
    raise TypeError(f"not JSON-able: {type(v).__name__}")


@dataclass(frozen=True)
class TaskSpec:
    """One game or run, complete: what a worker needs and nothing else.

    Attributes:
        runner: one of :data:`RUNNERS`.
        scenario: the scenario name (``ctf``, ``hvu``, ``seek_sample``, ``demo``).
        seed: the task's only source of randomness (non-negative integer).
        config: the scenario's resolved configuration, ``to_dict`` of its dataclass,
            as canonical JSON text (every key, so the worker reads no file).
        extra: the runner's arguments as canonical JSON text (``blue``, ``duration`` s,
            ``signal_at`` s, ``study``).
        labels: descriptive tags for tables (``red``, ``study``, ``chain``,
            ``iteration``), canonical JSON; not part of the identity.
        params: the swept or tuned keys and their values (canonical JSON), for tables
            and plots; the values are already in ``config``.
    """

    runner: str
    scenario: str
    seed: int
    config: str
    extra: str = "{}"
    labels: str = "{}"
    params: str = "{}"

    @classmethod
    def make(cls, runner: str, scenario: str, seed: int, config: dict[str, Any], *,
             extra: dict[str, Any] | None = None, labels: dict[str, Any] | None = None,
             params: dict[str, Any] | None = None) -> TaskSpec:
        """A spec from plain dicts (checked: a known runner, a seed ≥ 0)."""
        if runner not in RUNNERS:
            raise ValueError(f"unknown runner {runner!r}; known: {', '.join(RUNNERS)}")
        if isinstance(seed, bool) or int(seed) != seed or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        return cls(runner, scenario, int(seed), _canonical(config), _canonical(extra or {}),
                   _canonical(labels or {}), _canonical(params or {}))

    @property
    def config_hash(self) -> str:
        """Hash of what determines the result besides the seed: runner, scenario, the
        resolved config, the runner's arguments and the model version (16 hex digits)."""
        from console.runtime import MODEL_VERSION

        text = _canonical({"runner": self.runner, "scenario": self.scenario,
                           "config": json.loads(self.config), "extra": json.loads(self.extra),
                           "model_version": MODEL_VERSION})
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def task_id(self) -> str:
        """The task's identity in a results store: config hash and seed (20 hex digits)."""
        return hashlib.sha256(f"{self.config_hash}:{self.seed}".encode()).hexdigest()[:20]


def resolve_config(scenario: str, config_file: str | None = None,
                   overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """A scenario's validated configuration as plain values: the shipped TOML, then
    ``config_file``, then ``overrides`` (raises ``ConfigError`` naming a bad key)."""
    from console.scenarios import make_config
    from console.scenarios.config import to_dict

    return to_dict(make_config(scenario, config_file, overrides))


def _config_object(spec: TaskSpec) -> Any:
    from console.scenarios import scenario_class
    from console.scenarios.config import build

    return build(scenario_class(spec.scenario).Config, json.loads(spec.config))


# -- runners -------------------------------------------------------------------------------

def _ctf_game(spec: TaskSpec, extra: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    from console.scenarios.ctf.cbpa_team import cbpa_params_of
    from console.scenarios.ctf.game import play_game
    from console.scenarios.ctf.scenario import rules_of

    config = _config_object(spec)
    params = cbpa_params_of(config)
    blue = str(extra.get("blue", "cbpa"))
    red = str(extra.get("red", config.red))  # an outside red team is in extra
    # The config's CBPA parameters (``--set``) reach both CBPA sides: a red ``cbpa`` or
    # ``no-nod`` (the ablation differs from our team only by its zero couplings);
    # ``default``, ``rule-based`` and outside teams keep their own.
    # Blue goes by name, so our team is the runtime's agents (comms, NOD every tick,
    # the helm), the one our boats run in the console; ``make_policy(blue)`` would play
    # the ``CBPATeam`` policy wrapper, which integrates its own NOD at its decisions
    # and gives other games. An outside ``module:factory`` blue is loaded by ``Game``.
    result = play_game(blue, red, rules_of(config), seed=spec.seed, params=params)
    record = {**result.to_dict(), "blue": blue, "red": red}
    s, g, c, t, o = result.score, result.grabs, result.captures, result.tags, result.oob
    metrics = {"win": result.winner == "blue", "tie": result.winner == "tie",
               "loss": result.winner == "red", "score": s[0], "score_allowed": s[1],
               "grabs": g[0], "grabs_allowed": g[1], "captures": c[0],
               "captures_allowed": c[1], "tags": t[0], "tags_allowed": t[1], "oob": o[0],
               "oob_allowed": o[1], "duration_s": result.duration}
    return metrics, record


def _duration(config: Any, extra: dict[str, Any]) -> float:
    d = extra.get("duration")
    return float(d if d is not None else getattr(config, "duration", 600.0))


def _simulation(spec: TaskSpec, extra: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    from console.runtime import Simulation
    from console.scenarios import scenario_class

    config = _config_object(spec)
    sim = Simulation(scenario_class(spec.scenario)(config), seed=spec.seed)
    sim.run(_duration(config, extra))
    m = json.loads(_canonical(sim.scenario.metrics(sim)))
    return m, {"duration_s": round(sim.t, 6), **m}


def _hvu_study(spec: TaskSpec, extra: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    from console.runtime import Simulation
    from console.scenarios.hvu import HVUScenario

    config = _config_object(spec)
    duration = _duration(config, extra)
    hvu = HVUScenario(config)
    sim = Simulation(hvu, seed=spec.seed)
    sim.run(duration)
    m = hvu.metrics(sim)
    loiter_s = {n: round(float(v), 1) for n, v in zip(sim.names, hvu.loiter_time, strict=True)}
    patrol_s = {n: round(float(v), 1) for n, v in zip(sim.names, hvu.patrol_time, strict=True)}
    record = {"study": extra.get("study"), "seed": spec.seed,
              "overrides": extra.get("overrides", {}),
              "intrusions": m["intrusions"], "match_rate": m["intercept_match_rate"],
              "battery_variance_final": m["battery_variance_final"],
              "patrol_share": m["patrol_share"], "loiter_s": loiter_s, "patrol_s": patrol_s,
              "duration": duration}
    record = json.loads(_canonical(record))
    metrics = {"intercept_match_rate": m["intercept_match_rate"],
               "battery_variance_final": m["battery_variance_final"],
               "intrusions": len(m["intrusions"]),
               "intrusions_matched": sum(bool(e["match"]) for e in m["intrusions"])}
    return metrics, record


def _seek_sample_study(spec: TaskSpec, extra: dict[str, Any]
                       ) -> tuple[dict[str, Any], dict[str, Any]]:
    import numpy as np

    from console.commands import Signal
    from console.runtime import Simulation
    from console.scenarios import scenario_class

    config = _config_object(spec)
    study, duration = extra.get("study"), _duration(config, extra)
    signal_at = extra.get("signal_at")
    overrides = extra.get("overrides", {})
    sim = Simulation(scenario_class(spec.scenario)(config), seed=spec.seed)
    if signal_at is None:
        sim.run(duration)
        m = sim.scenario.metrics(sim)
        zones: dict[str, int] = {}
        for z in m["zone"].values():
            zones[z] = zones.get(z, 0) + 1
        times = np.array([[v[o] for o in sim.scenario.options]
                          for v in m["option_time_s"].values()])
        record = {"study": study, "seed": spec.seed, "overrides": overrides,
                  "duration": duration,
                  **{k: m[k] for k in ("unsampled_fraction", "unsampled_fraction_ended",
                                       "unsampled_fraction_occupied", "samples_appeared",
                                       "samples_taken", "samples_ended",
                                       "first_sample_after_s_mean", "mean_degree",
                                       "migrations")},
                  "blooms": m["blooms"],
                  "switches": m["option_switches"],
                  "switches_per_vehicle": float(np.mean(list(m["option_switches"].values()))),
                  "option_share": {o: round(float(times[:, j].sum() / times.sum()), 4)
                                   for j, o in enumerate(sim.scenario.options)},
                  # [t, mean, min, max] every 60 s (the metrics keep every 10 s)
                  "degree_history": [d for d in m["degree_history"]
                                     if round(d[0]) % 60 == 0],
                  "zone_end": zones,
                  # [t, vehicles undecided] every 10 s, and the first detection (s)
                  **{k: m.get(k) for k in ("undecided_history", "first_detection_t",
                                           "undecided_after_detection_mean")}}
        record = json.loads(_canonical(record))
        metrics = {k: record[k] for k in ("unsampled_fraction", "unsampled_fraction_ended",
                                          "unsampled_fraction_occupied", "samples_appeared",
                                          "samples_taken", "first_sample_after_s_mean",
                                          "mean_degree", "switches_per_vehicle")}
        return metrics, record
    signal_at = float(signal_at)
    sim.run(signal_at)
    connected_at_signal = bool(sim.comms_state.connected) if sim.comms_state else False
    agent = spec.seed % sim.n_agents
    sim.apply(Signal(name="migrate", agent=agent))
    end = signal_at + duration
    ev: dict[str, Any] = {}
    while sim.t < end - 1e-9:
        sim.run(min(end, sim.t + 10.0))
        ev = sim.scenario.metrics(sim)["migrations"][-1]
        if ev["t_done"] is not None:
            break
    zone_of = sim.scenario.metrics(sim)["zone"]
    record = {"study": study, "seed": spec.seed, "overrides": overrides,
              "signal_at": signal_at, "window_s": duration, "agent": sim.names[agent],
              "connected_at_signal": connected_at_signal,
              "arrived": ev.get("t_done") is not None,
              "duration_s": ev.get("duration_s"),
              "connected_throughout": ev.get("connected_throughout"),
              "ticks_disconnected": ev.get("ticks_disconnected"),
              "in_new_zone": sum(z == ev.get("to") for z in zone_of.values()),
              "left_behind": sorted(n for n, z in zone_of.items() if z != ev.get("to")),
              "vehicles": len(zone_of)}
    record = json.loads(_canonical(record))
    metrics = {k: record[k] for k in ("arrived", "duration_s", "connected_throughout",
                                      "connected_at_signal", "in_new_zone")}
    return metrics, record


_RUNNERS: dict[str, Callable[[TaskSpec, dict[str, Any]],
                             tuple[dict[str, Any], dict[str, Any]]]] = {
    "ctf_game": _ctf_game,
    "simulation": _simulation,
    "hvu_study": _hvu_study,
    "seek_sample_study": _seek_sample_study,
}


def ctf_game_result(record: dict[str, Any] | str) -> Any:
    """The :class:`~console.scenarios.ctf.game.GameResult` of a ``ctf_game`` row's
    record (JSON text or parsed), for the CTF batch's table."""
    from console.scenarios.ctf.game import GameResult

    r = json.loads(record) if isinstance(record, str) else record
    return GameResult(int(r["seed"]), r["blue"], r["red"], tuple(r["score"]),
                      tuple(r["grabs"]), tuple(r["captures"]), tuple(r["tags"]),
                      tuple(r["oob"]), r["winner"], float(r["duration"]),
                      tuple(tuple(e) for e in r.get("events", ())))


def flatten_metrics(metrics: dict[str, Any], prefix: str = "m.") -> dict[str, float]:
    """The metrics that are numbers, as floats (bools 0/1, None NaN); a dict of numbers
    is flattened one level with dots (``grabs.blue``); lists and strings are left out
    (they stay in the record)."""
    out: dict[str, float] = {}
    for k, v in metrics.items():
        if v is None or isinstance(v, bool | int | float):
            out[f"{prefix}{k}"] = math.nan if v is None else float(v)
        elif isinstance(v, dict) and v and all(
                x is None or isinstance(x, bool | int | float) for x in v.values()):
            for kk, x in v.items():
                out[f"{prefix}{k}.{kk}"] = math.nan if x is None else float(x)
    return out


def run_task(spec: TaskSpec) -> dict[str, Any]:
    """Run one task and return its row: ``task_id``, ``config_hash``, ``scenario``,
    ``runner``, ``seed``, ``labels``/``params`` (JSON), ``record`` (the whole result as
    JSON), ``wall_s`` (s of this worker's wall clock, the only value that is not
    deterministic), ``model_version``, ``model_code`` (:func:`model_code` of the code
    that ran it) and one ``m.<metric>`` float per numeric metric."""
    from console.runtime import MODEL_VERSION

    if spec.runner not in _RUNNERS:
        raise ValueError(f"unknown runner {spec.runner!r}; known: {', '.join(RUNNERS)}")
    t0 = time.perf_counter()
    metrics, record = _RUNNERS[spec.runner](spec, json.loads(spec.extra))
    return {"task_id": spec.task_id, "config_hash": spec.config_hash,
            "scenario": spec.scenario, "runner": spec.runner, "seed": spec.seed,
            "labels": spec.labels, "params": spec.params,
            "record": _canonical(record), "wall_s": round(time.perf_counter() - t0, 4),
            "model_version": MODEL_VERSION, "model_code": model_code(),
            **flatten_metrics(metrics)}


MODEL_SOURCES = ("agents", "scenarios", "runtime.py", "messages.py", "commands.py",
                 "experiments/tasks.py")
"""What a task's numbers depend on besides its spec, relative to the ``console`` package:
the model (``agents/``, ``scenarios/``, ``runtime.py`` and the ``messages`` and
``commands`` modules it imports) and this adapter, which runs it and turns its results
into rows. Every ``.py`` file under them is hashed by :func:`model_code`."""


@functools.cache
def model_code() -> str:
    """The fingerprint of the model code this process runs: 16 hex digits of a SHA-256
    over the path and bytes of every ``.py`` file of :data:`MODEL_SOURCES` (which hold
    ``console.runtime.MODEL_VERSION``, so a new model version is new code too). Any edit
    to those files changes it, a comment's too: parsing them to ignore comments costs
    about 1 s, reading them about 10 ms, once per process, without importing the model.
    A results store keeps it on every row, so that rows made by other code are not
    taken for this code's."""
    from pathlib import Path

    import console

    root = Path(console.__file__).parent
    files: list[Path] = []
    for name in MODEL_SOURCES:
        path = root / name
        files += sorted(path.rglob("*.py")) if path.is_dir() else [path]
    return _source_hash(root, files)


def _source_hash(root: Any, files: list[Any]) -> str:
    """16 hex digits of a SHA-256 over the path (relative to ``root``) and bytes of each
    of ``files``, in the order given."""
    h = hashlib.sha256()
    for p in files:
        h.update(p.relative_to(root).as_posix().encode() + b"\0")
        h.update(p.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


def code_fingerprint() -> dict[str, Any]:
    """What a worker runs: the package's version, the model version, the folder it is
    imported from and a hash of every ``.py`` file of the package (so that a driver can
    refuse workers that would compute other numbers)."""
    from pathlib import Path

    import console
    from console.runtime import MODEL_VERSION

    root = Path(console.__file__).parent
    return {"version": console.__version__, "model_version": MODEL_VERSION,
            "path": str(root), "code": _source_hash(root, sorted(root.rglob("*.py")))}


@dataclass
class TaskList:
    """Specs in order, without duplicates (a repeated task id is kept once).

    Attributes:
        specs: the unique specs, in the order first given.
    """

    specs: list[TaskSpec] = field(default_factory=list)

    def add(self, spec: TaskSpec) -> None:
        """Append ``spec`` unless a spec with its task id is already in the list."""
        if spec.task_id not in self._ids:
            self._ids.add(spec.task_id)
            self.specs.append(spec)

    def __post_init__(self) -> None:
        self._ids: set[str] = set()
        specs, self.specs = self.specs, []
        for s in specs:
            self.add(s)

    def __len__(self) -> int:
        return len(self.specs)
