"""The ``cbpa`` command line.

Every subcommand is one module of this package (``sim-vehicle``: ``sim_vehicle.py``),
listed in :data:`COMMANDS` with its one-line help. The module's docstring is the
command's ``--help`` description; its ``register(parser)`` adds the command's options to
the parser made for it and sets ``func`` on it to a callable taking the parsed namespace
and returning an exit code. Errors a user can fix raise :class:`CLIError` (or
``ValueError``) and are printed as one line, without a traceback.

Subcommands are imported lazily: ``cbpa --help`` lists them from :data:`COMMANDS` and
imports none, and ``cbpa COMMAND …`` imports only that command's module, so that the
model's imports (numpy, scipy, shapely, viser, FastAPI) are paid only by the commands
that use them.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from console import __version__


class CLIError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


def output_path(path: str | Path, flag: str = "--out") -> Path:
    """The file a command will write at the end, checked before the work starts.

    Makes its folder; raises :class:`CLIError` when it is a folder or cannot be
    written, so that a long run does not fail only once it is done.
    """
    p = Path(path)
    if p.is_dir():
        raise CLIError(f"{flag} {p} is a folder; give a file name")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CLIError(f"{flag} {p}: cannot make its folder ({exc.strerror or exc})") from None
    if not os.access(p.parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise CLIError(f"{flag} {p}: not writable")
    return p


def config_file(path: str | None, flag: str = "--config") -> str | None:
    """A scenario file given on the command line, checked before it is read.

    Raises:
        CLIError: it does not exist, is a folder, or cannot be read.
    """
    if path is None:
        return None
    p = Path(path)
    if p.is_dir():
        raise CLIError(f"{flag} {p} is a folder; give a scenario TOML file")
    if not p.is_file():
        raise CLIError(f"{flag} {p}: no such file")
    if not os.access(p, os.R_OK):
        raise CLIError(f"{flag} {p}: not readable")
    return str(p)


def add_mavlink_options(p: argparse.ArgumentParser, *, status_at_zero: str) -> None:
    """``--signing-passphrase`` and ``--status-every``, which every command that runs a
    MAVLink process (``agent``, ``sim-vehicle``) takes; ``status_at_zero`` says what
    ``--status-every 0`` prints."""
    p.add_argument("--signing-passphrase", default=None,
                   help="MAVLink 2 signing passphrase (key = sha256 of it, as MAVProxy)")
    p.add_argument("--status-every", type=float, default=0.0, metavar="S",
                   help=f"print a JSON status line every S seconds (0: {status_at_zero})")


#: Every subcommand: name → its one-line help for ``cbpa --help``.
COMMANDS: dict[str, str] = {
    "agent": "run one CBPA agent onboard, beside its autopilot",
    "batch": "play many seeded games in parallel and print the results table",
    "evaluate": "long evaluations behind the acceptance figures",
    "export": "export a recorded run (MCAP) as CSV or Parquet tables",
    "nod": "nonlinear opinion dynamics lab",
    "replay": "replay a recorded run (MCAP) in the console, or verify it",
    "results": "tables with confidence intervals and plots of an experiment store",
    "run": "run a scenario headless and write its metrics",
    "serve": "open the operator console (browser UI + REST API)",
    "sim-vehicle": "run a simulated ArduRover boat that speaks MAVLink",
    "sweep": "sweep scenario parameters × seeds on Ray into a resumable store",
    "tune": "tune gains (the paper's VPG, or Optuna) and write them as TOML",
}


def command_module(name: str) -> str:
    """The module of subcommand ``name`` in this package (``sim-vehicle`` → ``sim_vehicle``)."""
    return name.replace("-", "_")


def _top_parser() -> tuple[argparse.ArgumentParser, argparse._SubParsersAction]:
    parser = argparse.ArgumentParser(
        prog="cbpa",
        description=(
            "cbpa-console: run, watch and tune fleets of robots that decide with "
            "census-based population autonomy (nonlinear opinion dynamics + IvP helm)."
        ),
    )
    parser.add_argument("--version", action="version", version=f"cbpa {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    return parser, sub


def _register(sub: argparse._SubParsersAction, name: str) -> None:
    """Import subcommand ``name``'s module and add its full parser: the module's
    docstring as its description, the options its ``register`` adds.

    Raises:
        CLIError: the module cannot be imported (a dependency is missing, say).
    """
    module_name = f"{__name__}.{command_module(name)}"
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise CLIError(f"subcommand {name!r} unavailable: {exc}") from None
    parser = sub.add_parser(name, help=COMMANDS[name], description=module.__doc__,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    module.register(parser)


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The top-level parser, with the subcommands ``argv`` needs registered in full.

    With ``argv`` None every subcommand is imported and registered. Otherwise only the
    one ``argv`` names (its first word that is not an option) is; every other appears
    by name and help only, which is all ``cbpa --help`` shows.

    Raises:
        CLIError: the named subcommand cannot be imported.
    """
    parser, sub = _top_parser()
    wanted: str | None = None
    if argv is not None:
        wanted = next((a for a in argv if not a.startswith("-")), None)
    for name, text in COMMANDS.items():
        if argv is None or name == wanted:
            _register(sub, name)
        else:
            sub.add_parser(name, help=text, add_help=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``cbpa`` console script."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        parser = build_parser(argv)
    except CLIError as exc:
        print(f"cbpa: error: {exc}", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 0
    try:
        return int(func(args) or 0)
    except (CLIError, ValueError) as exc:
        print(f"cbpa {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file or folder the command was pointed at: one line too
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"cbpa {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"cbpa {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
