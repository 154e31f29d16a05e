"""Parameter sweeps: a grid over any scenario key × seeds (× CTF opponents) as task specs."""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from console.experiments.tasks import TaskSpec, resolve_config
from console.scenarios.config import ConfigError


def parse_grid(items: Iterable[str]) -> dict[str, list[str]]:
    """``["u=0.5,0.7", "d=1"]`` → ``{"u": ["0.5", "0.7"], "d": ["1"]}`` (checked: one
    ``key=v1,v2,…`` per item, no key twice, no empty value)."""
    grid: dict[str, list[str]] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--grid expects key=v1,v2,…, got {item!r}")
        key, values = item.split("=", 1)
        key = key.strip()
        vals = [v.strip() for v in values.split(",")]
        if not key or not vals or any(not v for v in vals):
            raise ConfigError(f"--grid expects key=v1,v2,…, got {item!r}")
        if key in grid:
            raise ConfigError(f"--grid {key} is given twice")
        if len(set(vals)) != len(vals):
            raise ConfigError(f"--grid {key}: a value is repeated in {values!r}")
        grid[key] = vals
    return grid


def runner_of(scenario: str) -> str:
    """The runner a sweep uses: the fast headless game for CTF, a Simulation otherwise."""
    return "ctf_game" if scenario == "ctf" else "simulation"


def grid_points(grid: Mapping[str, Sequence[str]]) -> list[dict[str, str]]:
    """Every combination of the grid's values, the first key varying slowest."""
    keys = list(grid)
    return [dict(zip(keys, combo, strict=True))
            for combo in itertools.product(*(grid[k] for k in keys))] or [{}]


def sweep_specs(scenario: str, grid: Mapping[str, Sequence[str]], *, seeds: int, seed: int = 0,
                overrides: dict[str, Any] | None = None, config_file: str | None = None,
                reds: Sequence[str] | None = None, blue: str = "cbpa",
                runner: str | None = None) -> list[TaskSpec]:
    """The tasks of a sweep: each grid point (× each red opponent for CTF) × seeds
    ``seed … seed + seeds − 1``, with every configuration validated first.

    Args:
        scenario: the scenario name.
        grid: key → values (strings, as on the command line).
        seeds: seeds per grid point (≥ 1).
        seed: the first seed.
        overrides: ``--set`` values applied under every grid point.
        config_file: a scenario TOML file under the overrides.
        reds: CTF opponents (a grid dimension over the config's ``red``).
        blue: CTF blue team policy.
        runner: the runner (default :func:`runner_of`).

    Raises:
        ConfigError: a bad key or value (named), or options that do not fit the scenario.
    """
    if isinstance(seeds, bool) or int(seeds) != seeds or seeds < 1:
        raise ConfigError(f"--seeds must be ≥ 1, got {seeds}")
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ConfigError(f"--seed must be ≥ 0, got {seed}")
    overrides = dict(overrides or {})
    overlap = sorted(set(grid) & set(overrides))
    if overlap:
        raise ConfigError(f"{overlap[0]} is both swept (--grid) and set (--set)")
    runner = runner or runner_of(scenario)
    if scenario != "ctf" and reds:
        raise ConfigError("--red is for the ctf scenario only")
    if reds and ("red" in grid or "red" in overrides):
        raise ConfigError("give the opponents with --red or with red=…, not both")
    shipped: tuple[str, ...] = ()
    if runner == "ctf_game":
        from console.scenarios.ctf.opponents import POLICIES, check_policy

        shipped = tuple(POLICIES)
        for name in [blue, *(reds or [])]:
            try:
                check_policy(name)
            except ValueError as exc:
                raise ConfigError(str(exc)) from None
    opponents: list[str | None] = list(reds) if reds else [None]
    specs: list[TaskSpec] = []
    for point in grid_points(grid):
        for red in opponents:
            # An outside red team (module:factory) travels with the runner's arguments;
            # the config names only shipped policies.
            outside = red is not None and red not in shipped
            values = {**overrides, **point, **({"red": red} if red and not outside else {})}
            config = resolve_config(scenario, config_file, values)
            extra = ({"blue": blue, **({"red": red} if outside else {})}
                     if runner == "ctf_game" else {})
            labels = ({"red": red if outside else config["red"], "blue": blue}
                      if runner == "ctf_game" else {})
            for s in range(seed, seed + int(seeds)):
                specs.append(TaskSpec.make(runner, scenario, s, config, extra=extra,
                                           labels=labels,
                                           params={k: config[k] for k in point}))
    return specs


__all__ = ["grid_points", "parse_grid", "runner_of", "sweep_specs"]
