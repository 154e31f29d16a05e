"""The ``cbpa`` command line.

Every module in this package that defines ``register(subparsers)`` adds one subcommand;
``register`` adds a parser and sets ``func`` on it to a callable taking the parsed
namespace and returning an exit code. Errors a user can fix raise :class:`CLIError` (or
``ValueError``) and are printed as one line, without a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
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


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every discovered subcommand."""
    parser = argparse.ArgumentParser(
        prog="cbpa",
        description=(
            "cbpa-console: run, watch and tune fleets of robots that decide with "
            "census-based population autonomy (nonlinear opinion dynamics + IvP helm)."
        ),
    )
    parser.add_argument("--version", action="version", version=f"cbpa {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        try:
            module = importlib.import_module(f"{__name__}.{info.name}")
        except ImportError as exc:  # one broken subcommand must not take down the rest
            print(f"cbpa: subcommand {info.name!r} unavailable: {exc}", file=sys.stderr)
            continue
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``cbpa`` console script."""
    parser = build_parser()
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
    except KeyboardInterrupt:
        print(f"cbpa {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
