"""The ``cbpa`` command line itself: lazy subcommands, help, one-line errors."""

from __future__ import annotations

import os
import pkgutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import console.cli
from console.cli import COMMANDS, main

HEAVY = ("numpy", "scipy", "shapely", "viser", "fastapi", "console.scenarios",
         "console.agents", "console.server")


def test_top_level_help_imports_no_subcommand_and_nothing_heavy() -> None:
    # in a fresh interpreter: this test process has imported everything already
    code = textwrap.dedent(f"""
        import sys
        from console.cli import main
        try:
            main(["--help"])
        except SystemExit as exc:
            assert exc.code == 0, exc.code
        heavy = [m for m in {HEAVY!r} if m in sys.modules]
        subs = [m for m in sys.modules if m.startswith("console.cli.")]
        print("LOADED", heavy + subs, file=sys.stderr)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, env={**os.environ})
    assert out.returncode == 0, out.stderr
    assert "LOADED []" in out.stderr
    for name in COMMANDS:  # every subcommand is still listed, with its help
        assert name in out.stdout
    assert COMMANDS["replay"] in out.stdout


def test_every_module_with_register_is_a_listed_command() -> None:
    modules = set()
    for info in pkgutil.iter_modules(console.cli.__path__):
        if info.name.startswith("_"):
            continue
        mod = __import__(f"console.cli.{info.name}", fromlist=["register"])
        if hasattr(mod, "register"):
            modules.add(info.name)
    assert modules == {console.cli.command_module(name) for name in COMMANDS}


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_command_help_gives_its_options(name: str, capsys: pytest.CaptureFixture[str]
                                        ) -> None:
    with pytest.raises(SystemExit) as exc:
        main([name, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: cbpa {name}")
    assert "-h, --help" in out and "options:" in out
    assert f"``cbpa {name}" in out  # the module's docstring is the description


def test_full_parser_matches_the_table() -> None:
    parser = console.cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    listed = {a.dest: a.help for a in sub._choices_actions}
    assert listed == COMMANDS


def test_unknown_command_is_refused_in_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["no-such-command"])
    assert exc.value.code == 2
    assert "invalid choice: 'no-such-command'" in capsys.readouterr().err


def test_a_subcommand_that_cannot_be_imported_is_one_line(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(COMMANDS, "ghost", "a missing subcommand")
    assert main(["ghost"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "subcommand 'ghost' unavailable" in err
    assert main(["nod"]) == 0  # the others still work


@pytest.mark.parametrize("argv", [["run", "demo", "--duration", "1", "--no-record"],
                                  ["serve", "--scenario", "demo", "--no-record"],
                                  ["agent", "--scenario", "demo", "--sysid", "1",
                                   "--vehicle", "udpout:127.0.0.1:9", "--peers",
                                   "udpout:127.0.0.1:9"]])
def test_config_that_is_a_folder_or_missing_is_one_line(
        argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # before: IsADirectoryError with a traceback
    assert main([*argv, "--config", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"--config {tmp_path} is a folder" in err
    assert main([*argv, "--config", str(tmp_path / "nope.toml")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no such file" in err


def test_other_file_errors_are_one_line(capsys: pytest.CaptureFixture[str],
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    import console.cli.run as run_cmd

    def fail(args: object) -> int:
        raise PermissionError(13, "Permission denied", "/some/file")

    monkeypatch.setattr(run_cmd, "run", fail)
    assert main(["run", "demo"]) == 2  # the parser was built with the patched func
    assert capsys.readouterr().err == "cbpa run: error: /some/file: Permission denied\n"
