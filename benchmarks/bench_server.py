"""Console server costs on loopback: CPU at 10 Hz, bytes per second per client, latency.

For each fleet (HVU with 7 protectors, the demo with 7 and with 100 boats) at 1× real
time (dt = 0.1 s, so 10 ticks and up to 10 map frames per second):

* **floor** — the runner alone (simulation ticking, snapshots published): process CPU
  as % of one core. Measured in the same run on the same fleet.
* **console** — runner + viser UI + REST API with one websocket client attached (a
  subprocess, so its own CPU is not counted): process CPU, and the bytes per second
  that client receives. Measured *after the plots fill*: the run first goes at
  ``WARP_MAX`` to ``--fill-minutes`` of sim time (30 for the 7-boat fleets, at most 5
  for 100 boats: the plots' window is 120 s and the trails' 40 s, so both are full long
  before), then back to 1× with the client connected (it reports a camera, as a browser
  does, so viser counts it as connected and it gets its own view) and vehicle 0
  selected in that client's view; the window starts 3 s later.
* **latency** — a REST ``POST /api/intruders`` round trip, and (when Playwright and
  ``/usr/bin/chromium`` are present) a real browser click on the map until the intruder
  exists server-side.

Run ``python benchmarks/bench_server.py [--seconds 10] [--fill-minutes 30] [--no-browser]``;
a few minutes (the 30-minute fill at 50× takes ~40 s of wall time per fleet when the
machine keeps up).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from typing import Any

import numpy as np

from console.commands import WARP_MAX, AddIntruder, Warp
from console.runtime import Simulation
from console.scenarios.demo import DemoConfig, DemoScenario
from console.server.app import ConsoleServer
from console.server.runner import Runner, make_simulation

WS_CLIENT = r"""
import asyncio, json, sys, time
import viser, websockets.asyncio.client as wsc
import msgspec
CAMERA = {"type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0],
          "position": [0.0, -1.0, 800.0], "fov": 0.87, "near": 0.5, "far": 20000.0,
          "image_height": 768, "image_width": 1366, "look_at": [0.0, 0.0, 0.0],
          "up_direction": [0.0, 0.0, 1.0]}
async def main(url, seconds):
    async with wsc.connect(url, subprotocols=[f"viser-v{viser.__version__}"],
                           max_size=None, compression=None) as ws:
        await ws.send(msgspec.msgpack.encode(CAMERA))  # viser: connected from now
        t_end = time.monotonic() + 3.0           # the initial scene; the selection
        while time.monotonic() < t_end:
            try: await asyncio.wait_for(ws.recv(), 0.5)
            except asyncio.TimeoutError: pass
        total, msgs, t0 = 0, 0, time.monotonic()
        while time.monotonic() - t0 < seconds:
            try:
                m = await asyncio.wait_for(ws.recv(), 0.5)
                total += len(m); msgs += 1
            except asyncio.TimeoutError: pass
        print(json.dumps({"bytes": total, "messages": msgs, "seconds": time.monotonic() - t0}))
asyncio.run(main(sys.argv[1], float(sys.argv[2])))
"""

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]


def fleets() -> dict[str, Any]:
    """Name → factory of a fresh simulation."""
    return {
        "hvu-7": lambda: make_simulation("hvu", 0),
        "demo-7": lambda: Simulation(DemoScenario(DemoConfig(boats=7)), 0),
        "demo-100": lambda: Simulation(
            DemoScenario(DemoConfig(boats=100, start_spread=150.0, comm_range=120.0)), 0),
    }


def cpu_percent(seconds: float) -> float:
    """Process CPU over the next ``seconds`` of wall time, % of one core."""
    c0, w0 = time.process_time(), time.monotonic()
    time.sleep(seconds)
    return 100.0 * (time.process_time() - c0) / (time.monotonic() - w0)


def measure_floor(make: Any, seconds: float) -> dict[str, float]:
    runner = Runner(make()).start()
    try:
        time.sleep(1.0)
        t0 = runner.sim.t
        cpu = cpu_percent(seconds)
        rate = (runner.sim.t - t0) / (seconds * runner.sim.dt)
        return {"cpu_pct": cpu, "ticks_per_s": rate, **runner.stats()}
    finally:
        runner.stop()


def measure_console(make: Any, seconds: float, fill_s: float) -> dict[str, float]:
    """Fill ``fill_s`` sim seconds at WARP_MAX, then measure one client at 1×."""
    runner = Runner(make(), warp=WARP_MAX)
    server = ConsoleServer(runner, port=0, api_port=0).start()
    ui = server.ui
    assert ui is not None
    try:
        deadline = time.monotonic() + max(120.0, 0.2 * fill_s)
        while runner.latest_snapshot().get("t", 0.0) < fill_s and time.monotonic() < deadline:
            time.sleep(0.2)
        runner.submit(Warp(factor=1.0)).result(10)
        filled = float(runner.latest_snapshot().get("t", 0.0))
        client = subprocess.Popen(
            [sys.executable, "-c", WS_CLIENT, f"ws://127.0.0.1:{server.port}", str(seconds)],
            stdout=subprocess.PIPE, text=True)
        end = time.monotonic() + 30.0
        while not ui.views and time.monotonic() < end:
            time.sleep(0.05)
        for view in list(ui.views.values()):
            view.select(0)  # the budget is for a client with a vehicle selected
        time.sleep(3.0)  # the client's warm-up window
        f0, w0 = ui.frames, time.monotonic()
        cpu = cpu_percent(seconds)
        map_hz = (ui.frames - f0) / (time.monotonic() - w0)
        out, _ = client.communicate(timeout=seconds + 30)
        got = json.loads(out)
        return {"cpu_pct": cpu, "client_bytes_per_s": got["bytes"] / got["seconds"],
                "client_msgs_per_s": got["messages"] / got["seconds"], "map_hz": map_hz,
                "filled_sim_s": filled, "selected": float(bool(ui.views))}
    finally:
        server.stop()


def measure_api_latency(n: int = 20) -> dict[str, float]:
    import httpx

    runner = Runner(make_simulation("hvu", 0))
    server = ConsoleServer(runner, port=0, api_port=0).start()
    try:
        lat = []
        with httpx.Client(base_url=f"http://127.0.0.1:{server.api_port}") as c:
            for k in range(n):
                t0 = time.perf_counter()
                r = c.post("/api/intruders", json={"x": 300.0 + k, "y": 300.0})
                r.raise_for_status()
                lat.append(time.perf_counter() - t0)
        return {"api_ms_median": 1e3 * float(np.median(lat)),
                "api_ms_max": 1e3 * float(np.max(lat))}
    finally:
        server.stop()


def measure_click_latency(n: int = 5) -> dict[str, float] | None:
    if not os.path.exists("/usr/bin/chromium"):
        return None
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        return None
    runner = Runner(make_simulation("hvu", 0))
    server = ConsoleServer(runner, port=0, api_port=0).start()
    lat: list[float] = []
    try:
        with tempfile.TemporaryDirectory() as profile, sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(
                profile, executable_path="/usr/bin/chromium", args=FLAGS, headless=True,
                viewport={"width": 1600, "height": 900})
            page = ctx.new_page()
            page.goto(server.urls.ui)
            page.locator("[data-testid=status]").wait_for(timeout=60_000)
            time.sleep(3.0)  # camera framing settles
            box = page.locator("canvas").first.bounding_box()
            for k in range(n):
                before = _drops(runner)
                x = box["x"] + box["width"] * (0.2 + 0.12 * k)
                y = box["y"] + box["height"] * 0.12
                t0 = time.perf_counter()
                page.mouse.click(x, y)
                deadline = t0 + 20.0
                while _drops(runner) == before and time.perf_counter() < deadline:
                    time.sleep(0.002)
                if _drops(runner) > before:
                    lat.append(time.perf_counter() - t0)
            ctx.close()
    finally:
        server.stop()
    if not lat:
        return None
    return {"click_ms_median": 1e3 * float(np.median(lat)),
            "click_ms_max": 1e3 * float(np.max(lat)), "clicks": float(len(lat))}


def _drops(runner: Runner) -> int:
    return sum(e["command"]["kind"] == AddIntruder.kind for e in runner.sim.events)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="measurement window (s)")
    ap.add_argument("--fill-minutes", type=float, default=30.0,
                    help="sim minutes run at the top warp before measuring (100 boats: "
                         "at most 5)")
    ap.add_argument("--fleets", default=",".join(fleets()),
                    help="comma-separated fleets to run (default: all)")
    ap.add_argument("--no-browser", action="store_true", help="skip the browser click")
    args = ap.parse_args(argv)
    seconds = min(max(args.seconds, 1.0), 30.0)
    out: dict[str, Any] = {"fleets": {}}
    print(f"{'fleet':10} {'floor CPU%':>10} {'console CPU%':>13} {'UI extra':>9} "
          f"{'KB/s/client':>12} {'map Hz':>7} {'tick ms':>8} {'after sim':>9}")
    chosen = [f.strip() for f in args.fleets.split(",") if f.strip()]
    for name, make in fleets().items():
        if name not in chosen:
            continue
        fill_min = min(args.fill_minutes, 5.0) if name.endswith("-100") else args.fill_minutes
        floor = measure_floor(make, seconds)
        cons = measure_console(make, seconds, 60.0 * fill_min)
        row = {"floor": floor, "console": cons,
               "ui_extra_cpu_pct": cons["cpu_pct"] - floor["cpu_pct"]}
        out["fleets"][name] = row
        print(f"{name:10} {floor['cpu_pct']:10.1f} {cons['cpu_pct']:13.1f} "
              f"{row['ui_extra_cpu_pct']:9.1f} {cons['client_bytes_per_s'] / 1e3:12.1f} "
              f"{cons['map_hz']:7.1f} {1e3 * floor['tick_wall_mean_s']:8.2f} "
              f"{cons['filled_sim_s'] / 60:7.1f} m")
    out["api"] = measure_api_latency()
    print(f"REST POST /api/intruders round trip: median {out['api']['api_ms_median']:.1f} ms, "
          f"max {out['api']['api_ms_max']:.1f} ms")
    out["click"] = None if args.no_browser else measure_click_latency()
    if out["click"]:
        print(f"browser click → intruder on the server: median "
              f"{out['click']['click_ms_median']:.0f} ms, max {out['click']['click_ms_max']:.0f}"
              f" ms over {int(out['click']['clicks'])} clicks (headless SwiftShader Chromium)")
    elif not args.no_browser:
        print("browser click latency: skipped (no chromium/playwright, or no click landed)")
    return out


if __name__ == "__main__":
    main()
