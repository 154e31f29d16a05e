"""``cbpa nod`` through console.cli.main (and once as a real process)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from console.cli import main


def _png_has_content(path: Path) -> bool:
    """The figure exists, is a PNG, and is not a blank canvas."""
    import matplotlib.image as mpimg

    img = mpimg.imread(path)
    return img.ndim == 3 and float(np.std(img[..., :3])) > 0.01


def test_critical_prints_u_star(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["nod", "critical", "--graph", "ring:8", "--gamma", "1", "--d", "1"]) == 0
    out = capsys.readouterr().out
    assert "consensus" in out and "u*           0.5 " in out


def test_critical_json_dissensus(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["nod", "critical", "--graph", "ring:6", "--gamma", "-1", "--alpha", "0.2",
               "--json"])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    assert data["mode"] == "dissensus"
    assert data["u_star"] == pytest.approx(1 / (0.2 + 2.0))
    v = np.array(data["eigenvector"])
    assert np.all(v[::2] * v[1::2] < 0)


def test_critical_heterogeneous_d(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["nod", "critical", "--graph", "path:3", "--d", "1,2,1", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    # −D + u A singular: det = 0 gives u* = 1/sqrt(1/2 + 1/2) = 1.
    assert data["u_star"] == pytest.approx(1.0)


def test_bifurcation_figure_and_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                     ) -> None:
    out = tmp_path / "bif.png"
    rc = main(["nod", "bifurcation", "--graph", "ring:5", "--u-range", "0:2:21",
               "--out", str(out), "--json"])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    labels = [b["label"] for b in data["branches"]]
    assert labels == ["neutral", "+", "−"]
    neutral = data["branches"][0]
    u_star = data["critical"]["u_star"]
    assert all(s == (u < u_star) for u, s in zip(neutral["u"], neutral["stable"], strict=True))
    assert all(data["branches"][1]["stable"])
    assert _png_has_content(out)


def test_simulate_cascade(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sim.png"
    rc = main(["nod", "simulate", "--graph", "ring:12", "--input", "0:0:0.4",
               "--t-end", "150", "--dt", "0.2", "--u-min", "0.3", "--u-max", "1.0",
               "--out", str(out), "--json"])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    assert data["option"] == [0] * 12
    assert min(data["u"][-1]) > 0.9  # attention rose from u_min = 0.3
    assert data["u"][0] == [0.3] * 12
    assert _png_has_content(out)


def test_simulate_text_summary(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["nod", "simulate", "--graph", "complete:4", "--options", "3", "--u", "1.0",
               "--input", "1:2:0.5", "--input", "2:2:0.5", "--t-end", "30", "--dt", "0.1"])
    assert rc == 0
    assert "agents per option [0, 0, 4]" in capsys.readouterr().out


@pytest.mark.parametrize("argv,message", [
    (["critical", "--graph", "hexagon:5"], "unknown graph spec"),
    (["critical", "--graph", "geometric:30:1:1"], "disconnected"),
    (["critical", "--graph", "ring:5", "--alpha", "nan"], "--alpha must be a finite"),
    (["critical", "--graph", "ring:5", "--d", "-1"], "--d (resistance)"),
    (["critical", "--graph", "ring:5", "--d", "1,2"], "the graph has 5 agents"),
    (["critical", "--graph", "ring:5", "--options", "1"], "--options must be ≥ 2"),
    (["critical", "--graph", "ring:5", "--gamma", "0"], "no bifurcation"),
    (["bifurcation", "--graph", "ring:5", "--u-range", "3:1:5"], "--u-range"),
    (["simulate", "--graph", "ring:5", "--input", "9:0:1"], "agent index 9"),
    (["simulate", "--graph", "ring:5", "--input", "1:2:1"], "option index 2"),
    (["simulate", "--graph", "ring:5", "--input", "1:0"], "AGENT:OPTION:VALUE"),
    (["simulate", "--graph", "ring:5", "--t-end", "inf"], "--t-end must be a finite"),
])
def test_bad_arguments_exit_2_with_one_line(argv: list[str], message: str,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["nod", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err
    assert len(err.splitlines()) == 1 and "Traceback" not in err


def test_real_process_exit_code_on_bad_input() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "console", "nod", "critical", "--graph", "random:10:0.01:1"],
        capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().startswith("cbpa nod: error:")
