"""The runner (clock, one command queue, snapshots) and the console's pure helpers."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import make_action_sim
from hypothesis import given, settings
from hypothesis import strategies as st

from console import commands as cmd
from console.runtime import Simulation
from console.server import security
from console.server.runner import Runner, make_simulation, recording_path
from console.server.ui.analysis import adjacency_from_edges, analyse, operating_point
from console.server.ui.map import fleet_extent, hex_rgb, ray_to_ground, yaw_wxyz
from console.server.ui.panels import History, metrics_html, plotted_agents, utility_image


def test_make_simulation_validates() -> None:
    sim = make_simulation("demo", 3, overrides={"boats": "4"})
    assert sim.n_agents == 4 and sim.seed == 3
    with pytest.raises(ValueError, match="unknown scenario"):
        make_simulation("nope")
    with pytest.raises(ValueError, match="boats"):
        make_simulation("demo", overrides={"boats": "0"})


def test_commands_apply_while_paused(runner: Runner) -> None:
    assert runner.paused
    res = runner.submit(cmd.Step(ticks=4)).result(10)
    assert res == {"t": pytest.approx(0.4), "tick": 4, "kind": "step"}
    assert runner.latest_snapshot()["tick"] == 4
    runner.submit(cmd.SetNOD(values={"u": 1.3}, agents=(1,))).result(10)
    assert runner.sim.params.u_static.tolist() == [2.0, 1.3, 2.0, 2.0, 2.0]
    assert runner.latest_snapshot()["fleet"][1]["u"] == 1.3
    assert runner.latest_snapshot()["tick"] == 4  # applied between ticks, clock still stopped


def test_refused_command_changes_nothing(runner: Runner) -> None:
    before = runner.parameters()
    with pytest.raises(cmd.CommandError, match="u_max"):
        runner.submit(cmd.SetNOD(values={"u_max": 0.1, "u_min": 0.2})).result(10)
    with pytest.raises(cmd.CommandError, match="unknown vehicle"):
        runner.submit(cmd.CutComms(agent=42)).result(10)
    assert runner.parameters() == before
    assert not runner.sim.radio_cut.any()
    assert runner.sim.events == []


def test_batches_are_all_or_nothing(runner: Runner) -> None:
    before = runner.parameters()
    fut = runner.submit_all([cmd.SetNOD(values={"u": 0.7}),
                             cmd.SetComms(values={"comm_range": 50.0}),
                             cmd.Hold(agent=0, on=True),
                             cmd.SetScenario(values={"input_gain": 99.0})])
    with pytest.raises(cmd.CommandError, match="input_gain"):
        fut.result(10)
    assert runner.parameters() == before
    assert not runner.sim.held.any() and runner.sim.events == []
    runner.submit_all([cmd.SetNOD(values={"u": 0.7}), cmd.SetComms(values={"comm_range": 50.0})]
                      ).result(10)
    p = runner.parameters()
    assert p["nod"]["fleet"]["u"] == 0.7 and p["comms"]["comm_range"] == 50.0
    assert [e["command"]["kind"] for e in runner.sim.events] == ["set_nod", "set_comms"]


def test_achieved_rate_never_spans_a_reset(runner: Runner) -> None:
    # Sim time restarts at a reset; a rate measured across it came out negative.
    runner.submit(cmd.Warp(factor=50.0)).result(10)
    runner.submit(cmd.Resume()).result(10)
    runner.wait_for(lambda s: s["t"] >= 2.0, timeout=30)
    # Run on until the whole 1.5 s rate window lies after t = 2 s, then reset.
    w0 = time.monotonic()
    runner.wait_for(lambda s: time.monotonic() - w0 > 1.6, timeout=30)
    runner.submit_all([cmd.Reset(seed=0), cmd.Warp(factor=2.0)]).result(10)
    runner.wait_for(lambda s: 0.3 <= s["t"] < 1.5, timeout=30)  # after the reset
    rtf = runner.real_time_factor()
    assert rtf is None or rtf > 0.0
    runner.submit(cmd.Pause()).result(10)


def test_clock_runs_pauses_and_warps(runner: Runner) -> None:
    runner.submit(cmd.Warp(factor=50.0)).result(10)
    runner.submit(cmd.Resume()).result(10)
    assert not runner.paused
    snap = runner.wait_for(lambda s: s["t"] >= 2.0, timeout=30)
    clock = snap["clock"]
    assert (clock["paused"], clock["warp"], clock["finished"]) == (False, 50.0, False)
    rtf = runner.wait_for(lambda s: s["clock"]["real_time_factor"] is not None,
                          timeout=30)["clock"]["real_time_factor"]
    assert 0.0 < rtf <= 60.0  # sim time advances, never faster than asked (+ jitter)
    runner.submit(cmd.Pause()).result(10)
    t = runner.latest_snapshot()["t"]
    with pytest.raises(TimeoutError):
        runner.wait_for(lambda s: s["t"] > t, timeout=0.5)
    assert runner.sim.t == t
    kinds = [e["command"]["kind"] for e in runner.sim.events]
    assert kinds == ["warp", "resume", "pause"]


def test_reset_with_seed_and_scenario_switch(runner: Runner) -> None:
    runner.submit(cmd.Step(ticks=3)).result(10)
    runner.submit(cmd.Reset(seed=5)).result(10)
    snap = runner.latest_snapshot()
    assert (snap["t"], snap["seed"], snap["run"]) == (0.0, 5, 1)
    assert runner.sim.scenario.name == "demo"
    with pytest.raises(cmd.CommandError, match="unknown scenario"):
        runner.submit(cmd.Reset(seed=1, scenario="nope")).result(10)
    assert runner.latest_snapshot()["seed"] == 5
    runner.submit(cmd.Reset(seed=2, scenario="demo")).result(10)
    assert runner.latest_snapshot()["seed"] == 2


def test_same_seed_same_run() -> None:
    def run(seed: int) -> list[float]:
        r = Runner(make_action_sim(seed), paused=True)
        r.submit(cmd.Step(ticks=30)).result(10)
        return [v["x"] for v in r.latest_snapshot()["fleet"]]

    assert run(4) == run(4)
    assert run(4) != run(5)


def test_scenario_actions_reach_the_model(runner: Runner) -> None:
    runner.submit(cmd.AddIntruder(x=3.0, y=4.0, heading=90.0, speed=2.0)).result(10)
    runner.submit(cmd.Signal(name="migrate")).result(10)
    sc = runner.sim.scenario
    assert sc.intruders[0]["x"] == 3.0 and sc.signals_received == [("migrate", None)]
    objs = runner.latest_snapshot()["world"]["objects"]
    assert objs[0]["name"] == "intruder1"


def test_hooks_and_recorder_see_ticks_and_commands() -> None:
    seen: dict[str, list[Any]] = {"tick": [], "cmd": [], "closed": []}

    class FakeRecorder:
        path = Path("runs/fake.mcap")

        def __init__(self, sim: Simulation) -> None:
            seen["closed"].append(False)

        def on_tick(self, sim: Simulation) -> None:
            seen["tick"].append(sim.tick_count)

        def on_command(self, sim: Simulation, command: Any, error: Any = None) -> None:
            seen["cmd"].append((command.kind, error is None))

        def close(self) -> None:
            seen["closed"][-1] = True

        def on_alert(self, sim: Simulation, alert: Any) -> None:
            pass

        def status(self) -> dict[str, Any]:
            return {"recording": True, "path": str(self.path), "files": [str(self.path)],
                    "error": None, "error_t": None, "bytes": 0}

    r = Runner(make_action_sim(), paused=True, recorder_factory=FakeRecorder)
    r.submit(cmd.Step(ticks=2)).result(10)
    with pytest.raises(cmd.CommandError):
        r.submit(cmd.SetNOD(values={"d": -1.0})).result(10)
    r.submit(cmd.Reset(seed=1)).result(10)
    assert seen["tick"] == [1, 2]
    assert seen["cmd"] == [("step", True), ("set_nod", False), ("reset", True)]
    assert seen["closed"] == [True, False]  # one recorder per run
    assert r.latest_snapshot()["recording"] == "runs/fake.mcap"
    r.stop()
    assert seen["closed"] == [True, True]


def test_a_recording_failure_reaches_the_operator_and_outlives_a_reset() -> None:
    """A recorder that fails mid-run: the snapshot, the status line and /api/health say
    so, and still do after a reset whose new recording works."""
    from fastapi.testclient import TestClient

    from console.server.api import create_app
    from console.server.ui.panels import status_html

    class FlakyRecorder:
        made = 0

        def __init__(self, sim: Simulation) -> None:
            FlakyRecorder.made += 1
            self.path = Path(f"runs/run{FlakyRecorder.made}.mcap")
            self.error: str | None = None
            self.ticks = 0

        def on_tick(self, sim: Simulation) -> None:
            self.ticks += 1
            if FlakyRecorder.made == 1 and self.ticks == 2:
                self.error = "OSError: [Errno 28] No space left on device"

        def on_command(self, sim: Simulation, command: Any, error: Any = None) -> None:
            pass

        def on_alert(self, sim: Simulation, alert: Any) -> None:
            pass

        def close(self) -> None:
            pass

        def status(self) -> dict[str, Any]:
            return {"recording": self.error is None, "path": str(self.path),
                    "files": [str(self.path)], "error": self.error, "error_t": None,
                    "bytes": 0}

    r = Runner(make_action_sim(), paused=True, recorder_factory=FlakyRecorder)
    try:
        r.submit(cmd.Step(ticks=1)).result(10)
        assert r.latest_snapshot()["recording_error"] is None
        r.submit(cmd.Step(ticks=2)).result(10)
        snap = r.latest_snapshot()
        assert snap["recording_status"]["error"].startswith("OSError")
        assert "run1.mcap" in snap["recording_error"] and "No space" in snap["recording_error"]
        assert "recording failed" in status_html(snap)
        r.submit(cmd.Reset(seed=1)).result(10)
        snap = r.latest_snapshot()
        assert snap["recording"].endswith("run2.mcap") and snap["recording_status"]["error"] is None
        assert "run1.mcap" in snap["recording_error"]  # not forgotten by the reset
        health = TestClient(create_app(r)).get("/api/health").json()
        assert "No space" in health["recording_error"]
    finally:
        r.stop()


def test_tick_error_pauses_and_reports(runner: Runner) -> None:
    def boom(sim: Simulation, contacts: Any) -> np.ndarray:
        raise FloatingPointError("opinion state became non-finite")

    runner.sim.scenario.inputs = boom  # type: ignore[method-assign]
    runner.submit(cmd.Step(ticks=3)).result(10)
    snap = runner.latest_snapshot()
    assert runner.paused and "non-finite" in snap["error"] and snap["tick"] == 0


def test_submit_from_many_threads(runner: Runner) -> None:
    errors: list[BaseException] = []

    def worker(k: int) -> None:
        try:
            for _ in range(10):
                runner.submit(cmd.SetNOD(values={"u": 1.0 + 0.01 * k}, agents=(k,))).result(10)
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(5)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert runner.sim.params.u_static.tolist() == pytest.approx([1.0, 1.01, 1.02, 1.03, 1.04])
    assert len(runner.sim.events) == 50


def test_recording_path_names_the_run() -> None:
    from datetime import UTC, datetime

    sim = make_action_sim(seed=9)
    p = recording_path("runs", sim, now=datetime(2026, 1, 2, 3, 4, 5, 678000, tzinfo=UTC))
    assert p == Path("runs/demo-seed9-20260102T030405-678Z.mcap")


# -- security ---------------------------------------------------------------------------


def test_tokens() -> None:
    assert security.is_loopback("127.0.0.1") and security.is_loopback("localhost")
    assert security.is_loopback("::1") and not security.is_loopback("0.0.0.0")
    assert security.resolve_token("127.0.0.1", None) is None
    generated = security.resolve_token("0.0.0.0", None)
    assert generated is not None and len(generated) >= 32
    assert security.resolve_token("0.0.0.0", "a-long-token") == "a-long-token"
    with pytest.raises(ValueError, match="token"):
        security.resolve_token("127.0.0.1", "short")
    assert security.token_matches("abcdefgh", "abcdefgh")
    assert not security.token_matches("abcdefgh", "abcdefgX")
    assert not security.token_matches("abcdefgh", None)
    got = security.presented_token({"authorization": "Bearer t0k"}, {}, {})
    assert got == "t0k"
    assert security.presented_token({}, {"token": "q"}, {"cbpa_token": "c"}) == "q"
    assert security.presented_token({}, {}, {"cbpa_token": "c"}) == "c"


def test_console_server_refuses_open_host_without_token() -> None:
    from console.server.app import ConsoleServer

    with pytest.raises(ValueError, match="token"):
        ConsoleServer(Runner(make_action_sim()), host="0.0.0.0")


# -- map and panel helpers --------------------------------------------------------------


@given(st.floats(-500, 500), st.floats(-500, 500), st.floats(10, 2000),
       st.floats(-0.9, 0.9), st.floats(-0.9, 0.9))
@settings(max_examples=60, deadline=None)
def test_ray_meets_the_water_where_it_points(x: float, y: float, h: float, dx: float,
                                             dy: float) -> None:
    d = np.array([dx, dy, -1.0])
    d /= np.linalg.norm(d)
    hit = ray_to_ground((x, y, h), tuple(d))
    assert hit is not None
    assert hit[0] == pytest.approx(x + dx * h, abs=1e-6 * (1 + h))
    assert hit[1] == pytest.approx(y + dy * h, abs=1e-6 * (1 + h))
    assert ray_to_ground((x, y, h), (dx, dy, 1.0)) is None  # pointing at the sky


def test_boat_orientation_follows_nautical_heading() -> None:
    # A boat mesh points +x; heading 0 (north) must turn it to +y, 90 (east) keep +x.
    for heading, expected in ((0.0, (0, 1)), (90.0, (1, 0)), (180.0, (0, -1)),
                              (270.0, (-1, 0))):
        w, _, _, z = yaw_wxyz(np.array([heading]))[0]
        yaw = 2 * math.atan2(z, w)
        assert (round(math.cos(yaw), 9), round(math.sin(yaw), 9)) == expected


def test_small_helpers() -> None:
    assert hex_rgb("#1f77b4") == (31, 119, 180) and hex_rgb("#abc") == (170, 187, 204)
    assert hex_rgb("nonsense") == (150, 150, 150)
    assert fleet_extent([0, 0, 10, 10], []) == [0.0, 0.0, 10.0, 10.0]
    assert fleet_extent(None, [{"x": 1.0, "y": 2.0}]) == [-49.0, -48.0, 51.0, 52.0]
    assert plotted_agents(5, None) == [0, 1, 2, 3, 4]
    assert plotted_agents(40, 33) == [*range(11), 33]


def test_history_keeps_a_bounded_window() -> None:
    h = History(period=1.0, points=10)
    for k in range(50):
        h.add({"t": 0.5 * k, "fleet": [{"z": [0.1 * k, -0.1 * k], "u": 1.0}]})
    t, Z, U = h.arrays()
    assert len(t) == 10 and t[-1] == 24.0 and np.all(np.diff(t) >= 1.0)
    assert Z.shape == (10, 1, 2) and U.shape == (10, 1)
    h.add({"t": 0.0, "fleet": [{"z": [0.0, 0.0], "u": 1.0}]})  # a reset starts over
    assert len(h.arrays()[0]) == 1


def test_metrics_render_tables_and_numbers() -> None:
    html = metrics_html({
        "battery_variance_final": 0.0123,
        "intrusions": [{"time": 12.0, "target": "red-1", "costs": {"abe": 40.0, "ben": 80.0},
                        "chosen": ["abe"], "optimal": ["abe"]}],
        "per_vehicle": {"abe": {"d": 1.0, "u": 2.0}, "ben": {"d": 1.5, "u": 2.5}},
        "battery_variance": [[0.0, 0.1], [1.0, 0.2]],
    })
    assert "0.012" in html and "red-1" in html and "abe: 40" in html
    assert html.count("<table") == 2 and "latest of 2" in html
    assert "No metrics" in metrics_html({})


def test_utility_image_marks_the_decision() -> None:
    grid = np.zeros((360, 21), dtype=np.float32)
    grid[90, 20] = 1.0  # best: due east at top speed
    img = utility_image(grid, np.linspace(0, 2, 21), decision=(90.0, 2.0),
                        actual=(0.0, 0.0), size=101)
    assert img.shape == (101, 101, 3) and img.dtype == np.uint8
    assert tuple(img[50, 99]) == (255, 255, 255)  # the white decision dot, east rim
    assert img.std() > 10


def test_bifurcation_analysis_on_a_graph() -> None:
    ring = [[0, 1], [1, 2], [2, 3], [3, 4], [0, 4]]
    nod = {"d": 1.0, "alpha": 0.2, "beta": 0.0, "gamma": -0.6, "delta": 0.0, "u": 2.0}
    A = adjacency_from_edges(5, ring)
    assert (A != A.T).nnz == 0 and A.sum() == 10
    res = analyse(5, ring, nod, 2, u_points=15)
    lam_min = float(np.linalg.eigvalsh(A.toarray())[0])
    assert res["u_star"] == pytest.approx(1.0 / (0.2 - 0.6 * lam_min))
    assert {b["label"] for b in res["branches"]} == {"neutral", "+", "−"}
    snap = {"fleet": [{"u": 2.0, "z": list(r)} for r in res["axis"]]}
    u, amp = operating_point(res, snap)
    assert u == 2.0 and amp == pytest.approx(1.0)
    split = analyse(5, [[0, 1]], nod, 2)
    assert split["u_star"] is None and "split" in split["error"]


@pytest.mark.parametrize("argv,message", [
    (["serve", "--scenario", "nope"], "unknown scenario"),
    (["serve", "--scenario", "demo", "--warp", "99"], "--warp"),
    (["serve", "--scenario", "demo", "--port", "8000", "--api-port", "8000"], "differ"),
    (["serve", "--scenario", "demo", "--set", "boats=0"], "boats"),
    (["serve", "--scenario", "demo", "--token", "short"], "token"),
    (["serve", "--scenario", "demo", "--allow-origin", "evil.example"], "--allow-origin"),
])
def test_serve_cli_refuses_bad_flags(argv: list[str], message: str,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    from console.cli import main

    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_token_relay_guards_the_ui_and_the_api() -> None:
    import asyncio

    import httpx
    import viser
    import websockets.asyncio.client as wsc

    from console.server.app import ConsoleServer

    token = "relay-token-1234"
    server = ConsoleServer(Runner(make_action_sim(), paused=True), port=0, api_port=0,
                           token=token).start()
    try:
        ui = f"http://127.0.0.1:{server.port}"
        assert server.urls.ui.endswith(f"?token={token}")
        assert httpx.get(ui + "/").status_code == 401
        assert httpx.get(ui + "/?token=wrong").status_code == 401
        ok = httpx.get(f"{ui}/?token={token}")
        assert ok.status_code == 200 and "<html" in ok.text.lower()
        assert ok.cookies.get("cbpa_token") == token
        api = f"http://127.0.0.1:{server.api_port}/api/health"
        assert httpx.get(api).status_code == 401
        assert httpx.get(api, headers={"Authorization": f"Bearer {token}"}).status_code == 200

        async def first_message(cookie: str | None) -> int:
            headers = {"Cookie": f"cbpa_token={cookie}"} if cookie else {}
            async with wsc.connect(f"ws://127.0.0.1:{server.port}/",
                                   subprotocols=[f"viser-v{viser.__version__}"],
                                   additional_headers=headers, max_size=None) as ws:
                return len(await asyncio.wait_for(ws.recv(), 10))

        assert asyncio.run(first_message(token)) > 0  # the relay forwards viser's stream
        with pytest.raises(Exception):  # noqa: B017 - closed or refused, either is a refusal
            asyncio.run(first_message("wrong"))
    finally:
        server.stop()


def test_map_draws_vessels_as_hulls_and_the_rest_as_markers() -> None:
    """A CTF frame on the map layer of a real viser server (no browser): boats one
    batch of hulls, flags another of markers; labels follow ``label`` and the notes."""
    import viser

    from console.runtime import Simulation
    from console.scenarios import make_scenario
    from console.server.ui.map import MapLayer

    sim = Simulation(make_scenario("ctf", overrides={"red": "default"}), seed=0)
    sim.run(1.0)
    sc = sim.scenario
    sc.game.has_flag[0], sc.game.flag_carrier[1] = True, 0  # abe carries the red flag
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        layer = MapLayer(server)
        snap = sim.snapshot()
        layer.reset(snap)
        layer.update(snap)
        meshes = layer._object_meshes
        assert set(meshes) == {"hull", "marker"}
        assert len(meshes["hull"].batched_positions) == sc.rules.team_size  # red boats
        assert len(meshes["marker"].batched_positions) == 2  # the flags
        assert "red flag" not in layer.object_label_texts  # carried: abe's label says it
        assert "blue flag" in layer.object_label_texts
        assert layer.label_texts[0] == f"{sim.names[0]} ⚑"
    finally:
        server.stop()


def test_stop_waits_for_a_slow_tick_before_it_closes_anything() -> None:
    """A tick still running when ``stop``'s timeout ends is waited for: the runner's
    thread has ended when ``stop`` returns (before, ``stop`` returned after its timeout
    and closed the recorder under the running tick)."""
    entered, gate = threading.Event(), threading.Event()

    def slow(sim: Simulation) -> None:
        entered.set()
        gate.wait(60.0)

    r = Runner(make_action_sim(), paused=False)
    r.on_tick.append(slow)
    r.start()
    thread = r._thread
    assert thread is not None and entered.wait(60.0)
    release = threading.Timer(1.0, gate.set)  # well after stop's 0.05 s timeout
    release.start()
    try:
        r.stop(timeout=0.05)
        assert not thread.is_alive(), "stop returned while the tick was still running"
        assert gate.is_set()
    finally:
        gate.set()
        release.cancel()
        thread.join(60.0)
