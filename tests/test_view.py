"""The per-browser view's pure parts and the shared map's increments, without a browser:
trail steps, world translation, plot series, the replay's window, the keyboard's
warp ladder and the Help text."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import viser
from test_replay import record

from console.commands import Warp
from console.server.recording.log import open_log
from console.server.recording.replay import ReplaySource
from console.server.runner import Runner, make_simulation
from console.server.ui import panels
from console.server.ui.keys import SHORTCUTS, help_html
from console.server.ui.map import TRAIL_PERIOD_S, TRAIL_POINTS, MapLayer, fleet_rgb
from console.server.ui.view import plot_data


def test_fleet_rgb_is_the_option_colour_pale_while_undecided() -> None:
    rgb = fleet_rgb(np.array([[0, 1, 2]]), np.array([[False, True, False]]),
                    ["#ff0000", "#0000ff"])
    assert rgb.shape == (1, 3, 3) and rgb.dtype == np.uint8
    assert rgb[0, 0].tolist() == [255, 0, 0] and rgb[0, 2].tolist() == [255, 0, 0]
    assert rgb[0, 1].tolist() == [140, 140, 255]  # 0.45 · blue + 0.55 · white


def test_trail_steps_are_increments_that_age_out(server: viser.ViserServer) -> None:
    m = MapLayer(server)
    rgb = np.zeros((2, 3), np.uint8)
    for k in range(TRAIL_POINTS + 10):
        m.add_trail_point(k * TRAIL_PERIOD_S, np.array([[k, 0.0], [0.0, k]]), rgb)
    steps = m.trail_steps
    assert len(steps) == TRAIL_POINTS - 1  # about 40 s of track
    assert [s.id for s in steps] == sorted({s.id for s in steps})
    last = steps[-1].segments
    assert last.shape == (2, 2, 3) and last.dtype == np.float32
    assert np.allclose(last[0, :, :2], [[TRAIL_POINTS + 8, 0], [TRAIL_POINTS + 9, 0]])
    # A point within a trail period adds nothing; time going back starts again.
    m.add_trail_point((TRAIL_POINTS + 9.5) * TRAIL_PERIOD_S, np.zeros((2, 2)), rgb)
    assert m.trail_steps[-1] is steps[-1]
    m.add_trail_point(0.0, np.zeros((2, 2)), rgb)
    assert m.trail_steps == []


def test_seeded_trails_follow_the_recorded_positions(server: viser.ViserServer) -> None:
    m = MapLayer(server)
    t = np.arange(5.0) * TRAIL_PERIOD_S
    xy = np.stack([np.column_stack([t, -t]), np.column_stack([t, t])], axis=1)  # (K, 2, 2)
    m.seed_trails(t, xy, np.zeros((5, 2, 3), np.uint8))
    assert len(m.trail_steps) == 4
    for k, s in enumerate(m.trail_steps):
        assert np.allclose(s.segments[:, 0, :2], xy[k]) and np.allclose(
            s.segments[:, 1, :2], xy[k + 1])


def _world(dx: float) -> dict[str, Any]:
    square = [[0.0 + dx, 0.0], [10.0 + dx, 0.0], [10.0 + dx, 10.0], [dx, 10.0]]
    return {"bounds": [-50, -50, 50, 50],
            "regions": [{"name": "zone", "color": "#888888", "fill": True,
                         "points": square}],
            "lines": [{"points": [[dx, -5.0], [dx + 5.0, -5.0]]}]}


def test_translated_regions_move_by_position_only(server: viser.ViserServer) -> None:
    m = MapLayer(server)
    fleet = [{"name": "a", "x": 0.0, "y": 0.0, "heading": 0.0}]
    m.reset({"fleet": fleet, "world": _world(0.0)})
    before = [h for _, hs in m._world_items for h in hs]
    m._world_checked = -np.inf
    m._refresh_world(_world(3.0))  # the regions followed something 3 m east
    after = [h for _, hs in m._world_items for h in hs]
    assert after == before  # the same nodes, not redrawn
    outline = before[0]
    assert np.allclose(outline.position, [3.0, 0.0, 0.0])
    # A shape that changed otherwise is redrawn.
    changed = _world(3.0)
    changed["regions"][0]["points"][0] = [-20.0, -20.0]
    m._world_checked = -np.inf
    m._refresh_world(changed)
    assert m._world_items[0][1][0] is not outline


def test_plot_data_is_float32_with_u_star_last() -> None:
    h = panels.History(period=1.0, points=5)
    for k in range(8):
        h.add({"t": float(k), "fleet": [{"z": [0.1 * k, -0.1 * k], "u": 1.0 + k},
                                        {"z": [0.0, 0.0], "u": 2.0}]})
    version = h.version
    data = plot_data(h, [0, 1], [0], ustar=1.5)
    assert data is not None and len(data) == 2  # one z plot, then u
    t, z0, z1 = data[0]
    assert t.dtype == np.float32 and t.tolist() == [3.0, 4.0, 5.0, 6.0, 7.0]
    assert np.allclose(z0, 0.1 * t) and np.allclose(z1, 0.0)
    assert np.allclose(data[1][-1], 1.5) and len(data[1]) == 4
    assert not h.add({"t": 7.5, "fleet": [{"z": [0, 0], "u": 0}, {"z": [0, 0], "u": 0}]})
    assert h.version == version  # no sample, nothing to resend
    h.seed(np.array([0.0, 1.0]), np.zeros((2, 2, 2)), np.ones((2, 2)))
    assert h.version > version and list(h.t) == [0.0, 1.0]
    assert plot_data(panels.History(), [0], [0], None) is None


def test_replay_window_samples_the_log_and_counts_jumps(tmp_path: Path) -> None:
    src = ReplaySource(open_log(record(tmp_path / "run.mcap", ticks=200)))
    log = src.log
    w = src.window(15.0, 2.0, 5)
    assert np.allclose(w["t"], [7.0, 9.0, 11.0, 13.0, 15.0])
    k = [log.index_at(t) for t in w["t"]]
    assert np.allclose(w["xy"][..., 0], log.x[k]) and np.allclose(w["z"], log.z[k])
    assert w["option"].shape == w["undecided"].shape == log.u[k].shape
    assert src.window(3.0, 2.0, 10)["t"][0] >= log.start  # not before the log
    with pytest.raises(ValueError, match="window"):
        src.window(float("nan"), 2.0, 5)
    n = src.seeks
    src.seek(5.0)
    src.step(-1)
    assert src.seeks == n + 2


def test_keys_warp_ladder_and_help(server: viser.ViserServer) -> None:
    from console.server.ui.console import ConsoleUI

    runner = Runner(make_simulation("demo", 0), paused=True).start()
    try:
        ui = ConsoleUI(server, runner)
        ui.speed_step(+1)
        runner.wait_for(lambda s: s["clock"]["warp"] == 2.0, timeout=10)
        runner.submit(Warp(factor=7.0)).result(10)
        ui.speed_step(-1)
        runner.wait_for(lambda s: s["clock"]["warp"] == 5.0, timeout=10)
        ui.toggle_pause()
        runner.wait_for(lambda s: not s["clock"]["paused"], timeout=10)
        assert len(ui.keys.commands) == sum(len(s.hotkeys) for s in SHORTCUTS.values())
    finally:
        runner.stop()
    text = help_html()
    assert all(panels.esc(s.keys) in text for s in SHORTCUTS.values())
