"""Outside teams from the command line: ``cbpa batch ctf --red module:factory``."""

from __future__ import annotations

import json

import ctf_outside_team
import pytest

from console.cli import main
from console.scenarios.ctf.opponents import check_policy, make_policy


def test_an_outside_team_plays_through_cbpa_batch(tmp_path, capsys):
    ctf_outside_team.PLAYED.clear()
    ctf_outside_team.FORWARD.clear()
    out = tmp_path / "r.json"
    rc = main(["batch", "ctf", "--games", "2", "--blue", "default", "--red",
               "ctf_outside_team:make_team,default", "--workers", "1",
               "--set", "duration=30", "--out", str(out), "--quiet"])
    assert rc == 0
    assert ctf_outside_team.PLAYED == [1, 1]  # both games, as red
    text = capsys.readouterr().out
    assert "ctf_outside_team:make_team" in text
    doc = json.loads(out.read_text())
    games = doc["results"]["ctf_outside_team:make_team"]
    assert [g["seed"] for g in games] == [0, 1] and all(g["duration"] == 30.0 for g in games)
    # It decided at 4 Hz through both 30 s games, and its boats went for the flag.
    assert len(ctf_outside_team.FORWARD) == 2 * 120
    assert ctf_outside_team.FORWARD[119] > ctf_outside_team.FORWARD[0] + 40.0
    # and as blue
    ctf_outside_team.PLAYED.clear()
    assert main(["batch", "ctf", "--games", "1", "--blue", "ctf_outside_team:make_team",
                 "--red", "default", "--workers", "1", "--set", "duration=5",
                 "--quiet"]) == 0
    assert ctf_outside_team.PLAYED == [0]


@pytest.mark.parametrize(("spec", "message"), [
    ("no_such_module_xyz:make", "cannot import module 'no_such_module_xyz'"),
    ("ctf_outside_team:missing", "has no attribute 'missing'"),
    ("ctf_outside_team:NUMBER", "is a int, not a factory"),
    ("ctf_outside_team:not_a_team", "returned a str, not a TeamPolicy"),
    ("ctf_outside_team:", "module:factory"),
    ("nobody", "unknown team policy 'nobody'"),
])
def test_a_bad_outside_team_is_refused_by_name(spec, message, capsys):
    with pytest.raises(ValueError, match=message):
        check_policy(spec)
    ctf_outside_team.PLAYED.clear()
    assert main(["batch", "ctf", "--games", "1", "--red", spec, "--quiet"]) == 2
    assert message in capsys.readouterr().err
    assert ctf_outside_team.PLAYED == []  # no game was played


def test_the_scenario_config_names_only_shipped_policies():
    """The console's API takes the scenario config: it never imports a module by name."""
    from console.scenarios import make_scenario
    from console.scenarios.config import ConfigError

    with pytest.raises(ConfigError, match="red"):
        make_scenario("ctf", overrides={"red": "ctf_outside_team:make_team"})
    assert type(make_policy("ctf_outside_team:make_team")).__name__ == "Rush"
