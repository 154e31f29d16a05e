"""Command-line options every experiment command shares: the engine and the store."""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator

from console.experiments.engine import ENGINES, EngineConfig, EngineError


def add_engine_options(p: argparse.ArgumentParser, *, workers_default: int | None = None
                       ) -> None:
    """``--engine``, ``--workers``, ``--address`` and the store's ``--reuse-stale``."""
    p.add_argument("--engine", choices=ENGINES, default="ray",
                   help="ray (default: an embedded local Ray, or --address) or local (a "
                        "process pool on this machine)")
    p.add_argument("--workers", type=int, default=workers_default,
                   help="CPUs of the embedded Ray / processes of the local pool (default: "
                        "every core)")
    p.add_argument("--address", default=None,
                   help="run on an existing Ray cluster: ray://HOST:10001, HOST:6379 or "
                        "auto (the one `ray start` left on this machine)")
    p.add_argument("--reuse-stale", action="store_true",
                   help="count the store's rows made by other model code as done instead "
                        "of running those tasks again (for a change known to leave the "
                        "numbers as they were)")


def add_scenario_options(p: argparse.ArgumentParser, *, red_help: str, set_help: str,
                         config_help: str) -> None:
    """``--red``, ``--blue`` (ctf's teams), ``--config`` and ``--set``, which every
    experiment command over a scenario takes."""
    p.add_argument("--red", default=None, help=red_help)
    p.add_argument("--blue", default="cbpa", help="ctf: the blue team policy")
    p.add_argument("--config", default=None, help=config_help)
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE", help=set_help)


def engine_config(args: argparse.Namespace) -> EngineConfig:
    """The engine the options ask for (raises ``ValueError`` with a one-line message)."""
    return EngineConfig(engine=args.engine, workers=args.workers, address=args.address)


@contextlib.contextmanager
def one_line_errors() -> Iterator[None]:
    """Turn an :class:`EngineError` into the CLI's one-line error."""
    from console.cli import CLIError

    try:
        yield
    except EngineError as exc:
        raise CLIError(str(exc)) from None
