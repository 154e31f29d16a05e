"""Soak of ``cbpa serve``: hours at warp 50 with many UI clients and a stream of intruders.

Starts ``cbpa serve --warp 50`` (HVU, default scenario, seed 0) as a subprocess on two
free loopback ports, recording into a temporary folder, and for ``--duration`` seconds of
wall time:

* ``--clients`` websocket clients stay connected to viser's socket (subprotocol
  ``viser-v<version>``, the console's own ``Origin``) and read every message. A client is
  **dropped** when its connection closes or nothing arrives for 30 s; it then reconnects
  (bounded) so the soak goes on, and the drop is counted.
* every 10 s of wall time one ``POST /api/intruders`` (JSON, no Origin: a script) at a
  random point 60–110 m from the HVU (inside its 120 m patrol region), heading for the
  HVU at 1 m/s. Answers are counted by status; a refusal (the 50-intruder cap) must be a
  clean 422 with the server still healthy.
* every 30 s: the server's RSS (``/proc/<pid>/status`` VmRSS, or psutil), CPU time,
  threads and open files; ``/api/health``; sim time and the real-time factor (sim s per
  wall s) since the last sample; the live intruders and the recording's size.

At the end: RSS first / last / max after the warm-up (``--warmup``, 300 s by default,
at most half the run) and its growth (flat within 10 % passes), clients dropped (0
passes), intruders posted / accepted / refused, the real-time factor over time and the
recording's size; a table on stdout and a JSON summary (``--out FILE``, rewritten after
every sample so a run cut short still leaves its figures).

Run from the repository root::

    python benchmarks/soak_server.py --duration 3600 --clients 10 --out soak.json

Every loop is bounded in count and time; all traffic stays on 127.0.0.1; the server is
stopped (SIGINT, then SIGKILL after 20 s) and the temporary folder removed on exit,
Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import importlib.metadata
import json
import math
import os
import random
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
import websockets.asyncio.client as ws_client
from websockets.exceptions import ConnectionClosed, InvalidHandshake

HOST = "127.0.0.1"
WARP = 50.0
SILENCE_DROP_S = 30.0
"""A client that receives nothing for this long (wall s) counts as dropped."""
INTRUDER_PERIOD_S = 10.0
"""Wall seconds between intruder posts."""
SAMPLE_PERIOD_S = 30.0
"""Wall seconds between samples of RSS, health and sim time."""
PATROL_RADIUS_M = 120.0
"""The HVU scenario's default patrol radius (m); intruders are dropped inside it."""
STARTUP_TIMEOUT_S = 180.0
"""Most wall seconds to wait for the banner and a healthy ``/api/health``."""
STOP_GRACE_S = 20.0
"""Wall seconds between SIGINT and SIGKILL when stopping the server."""
MAX_RECONNECTS = 100
"""Most reconnections of one client over the whole soak."""
RSS_FLAT_PCT = 10.0
"""Acceptance: RSS after the warm-up stays within this % of its first value."""


# -- the server process -------------------------------------------------------------------


def free_port() -> int:
    """A TCP port free right now on 127.0.0.1."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


def rss_bytes(pid: int) -> int | None:
    """Resident set size of ``pid`` (bytes), or None once it is gone."""
    try:
        import psutil  # optional

        return int(psutil.Process(pid).memory_info().rss)
    except ImportError:
        pass
    except Exception:
        return None
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def proc_counters(pid: int) -> dict[str, float | int | None]:
    """CPU time (user + system, s), threads and open file descriptors of ``pid``."""
    out: dict[str, float | int | None] = {"cpu_s": None, "threads": None, "fds": None}
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        fields = stat[stat.rindex(")") + 2:].split()
        tick = os.sysconf("SC_CLK_TCK")
        out["cpu_s"] = (int(fields[11]) + int(fields[12])) / tick
        out["threads"] = int(fields[17])
        out["fds"] = len(os.listdir(f"/proc/{pid}/fd"))
    except (OSError, ValueError, IndexError):
        pass
    return out


def folder_bytes(folder: Path) -> tuple[int, int]:
    """(total bytes, number of files) under ``folder``."""
    total, files = 0, 0
    for p in folder.rglob("*"):
        with contextlib.suppress(OSError):
            if p.is_file():
                total += p.stat().st_size
                files += 1
    return total, files


@dataclasses.dataclass
class Server:
    """A running ``cbpa serve`` subprocess and where it listens."""

    proc: subprocess.Popen[bytes]
    log: Path
    ui_port: int
    api_port: int
    recording: str | None

    @property
    def api(self) -> str:
        """Base URL of the REST API."""
        return f"http://{HOST}:{self.api_port}"

    @property
    def ws_url(self) -> str:
        """viser's websocket."""
        return f"ws://{HOST}:{self.ui_port}"

    @property
    def origin(self) -> str:
        """The Origin a browser on the console's own page sends."""
        return f"http://{HOST}:{self.ui_port}"


def start_server(workdir: Path, seed: int) -> Server:
    """Start ``cbpa serve --warp 50`` and wait for its banner (bounded)."""
    ui, api = free_port(), free_port()
    while api == ui:
        api = free_port()
    log = workdir / "serve.log"
    cmd = [sys.executable, "-m", "console", "serve", "--scenario", "hvu", "--seed", str(seed),
           "--host", HOST, "--port", str(ui), "--api-port", str(api), "--warp", str(WARP),
           "--out", str(workdir / "runs")]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with log.open("wb") as fh:
        proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env,
                                stdin=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    text = ""
    while time.monotonic() < deadline:
        text = log.read_text(errors="replace")
        if "Ctrl-C to stop" in text or proc.poll() is not None:
            break
        time.sleep(0.25)
    m_ui = re.search(r"UI\s+http://[^:/\s]+:(\d+)", text)
    m_api = re.search(r"REST API\s+http://[^:/\s]+:(\d+)", text)
    m_rec = re.search(r"recording\s+(\S+)", text)
    if proc.poll() is not None or not (m_ui and m_api):
        stop_server(proc)
        raise RuntimeError(f"cbpa serve did not start:\n{text[-2000:]}")
    return Server(proc=proc, log=log, ui_port=int(m_ui.group(1)), api_port=int(m_api.group(1)),
                  recording=m_rec.group(1) if m_rec else None)


def stop_server(proc: subprocess.Popen[bytes]) -> dict[str, Any]:
    """SIGINT, then SIGKILL after ``STOP_GRACE_S``; how it ended."""
    if proc.poll() is not None:
        return {"returncode": proc.returncode, "how": "already exited", "stop_s": 0.0}
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=STOP_GRACE_S)
        how = "SIGINT"
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=10)
        how = "SIGKILL after SIGINT timed out"
    return {"returncode": proc.returncode, "how": how,
            "stop_s": round(time.monotonic() - t0, 2)}


# -- clients ------------------------------------------------------------------------------


@dataclasses.dataclass
class ClientStats:
    """What one websocket client saw."""

    index: int
    bytes: int = 0
    messages: int = 0
    connects: int = 0
    drops: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    max_gap_s: float = 0.0
    """Longest wall-time gap between two messages while connected (s)."""
    connected: bool = False


async def run_client(stats: ClientStats, server: Server, stop: asyncio.Event,
                     t_start: float) -> None:
    """Stay connected to viser's websocket and read every message until ``stop``."""
    protocol = f"viser-v{importlib.metadata.version('viser')}"
    while not stop.is_set() and stats.connects <= MAX_RECONNECTS:
        try:
            async with ws_client.connect(
                    server.ws_url, origin=server.origin,  # type: ignore[arg-type]
                    subprotocols=[protocol],  # type: ignore[list-item]
                    max_size=None, compression=None, proxy=None, open_timeout=30,
                    ping_interval=20, ping_timeout=20, close_timeout=5) as ws:
                stats.connects += 1
                stats.connected = True
                last = time.monotonic()
                while not stop.is_set():
                    try:
                        msg = await asyncio.wait_for(ws.recv(), timeout=1.0)
                    except TimeoutError:
                        if time.monotonic() - last > SILENCE_DROP_S:
                            stats.drops.append({"t_s": round(time.monotonic() - t_start, 1),
                                                "reason": f"nothing for {SILENCE_DROP_S} s"})
                            break
                        continue
                    now = time.monotonic()
                    stats.max_gap_s = max(stats.max_gap_s, now - last)
                    last = now
                    stats.bytes += len(msg)
                    stats.messages += 1
        except ConnectionClosed as exc:
            stats.drops.append({"t_s": round(time.monotonic() - t_start, 1),
                                "reason": f"closed: {exc}"})
        except (OSError, InvalidHandshake, TimeoutError) as exc:
            stats.drops.append({"t_s": round(time.monotonic() - t_start, 1),
                                "reason": f"connect failed: {type(exc).__name__}: {exc}"})
        stats.connected = False
        if not stop.is_set():
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), timeout=1.0)


# -- the soak -----------------------------------------------------------------------------


@dataclasses.dataclass
class Soak:
    """Everything measured, shared by the tasks of one soak."""

    server: Server
    duration_s: float
    warmup_s: float
    clients: list[ClientStats]
    t_start: float = 0.0
    samples: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    posts: dict[str, Any] = dataclasses.field(default_factory=lambda: {
        "posted": 0, "accepted": 0, "refused": 0, "by_status": {}, "errors": [],
        "refusal_details": {}, "latency_ms": [], "refused_while_unhealthy": 0})
    latest_state: dict[str, Any] = dataclasses.field(default_factory=dict)
    state_bytes: int = 0
    health_status: dict[str, int] = dataclasses.field(default_factory=dict)
    interrupted: str | None = None

    def elapsed(self) -> float:
        """Wall seconds since the soak started."""
        return time.monotonic() - self.t_start


async def post_intruders(soak: Soak, http: httpx.AsyncClient, stop: asyncio.Event,
                         rng: random.Random) -> None:
    """One intruder every ``INTRUDER_PERIOD_S`` of wall time inside the patrol region."""
    n_max = int(soak.duration_s / INTRUDER_PERIOD_S) + 1
    p = soak.posts
    for k in range(n_max):
        due = soak.t_start + (k + 1) * INTRUDER_PERIOD_S
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(stop.wait(), timeout=max(due - time.monotonic(), 0.0))
        if stop.is_set():
            return
        try:
            r = await http.get("/api/state")
            soak.state_bytes = len(r.content)
            soak.latest_state = r.json()
            hvu = next(o for o in soak.latest_state["world"]["objects"] if o["kind"] == "hvu")
            hx, hy = float(hvu["x"]), float(hvu["y"])
        except Exception as exc:  # the post below still goes, at the HVU's start
            p["errors"].append({"t_s": round(soak.elapsed(), 1), "what": "GET /api/state",
                                "error": f"{type(exc).__name__}: {exc}"[:300]})
            hx, hy = 0.0, 0.0
        r_m = rng.uniform(60.0, 110.0)
        th = rng.uniform(0.0, 2.0 * math.pi)
        x, y = hx + r_m * math.sin(th), hy + r_m * math.cos(th)
        heading = math.degrees(math.atan2(hx - x, hy - y)) % 360.0  # nautical: toward HVU
        body = {"x": round(x, 2), "y": round(y, 2), "heading": round(heading, 2), "speed": 1.0}
        p["posted"] += 1
        t0 = time.perf_counter()
        try:
            r = await http.post("/api/intruders", json=body)
        except Exception as exc:
            p["errors"].append({"t_s": round(soak.elapsed(), 1), "what": "POST /api/intruders",
                                "error": f"{type(exc).__name__}: {exc}"[:300]})
            continue
        p["latency_ms"].append(round(1e3 * (time.perf_counter() - t0), 2))
        p["by_status"][str(r.status_code)] = p["by_status"].get(str(r.status_code), 0) + 1
        if r.status_code == 200:
            p["accepted"] += 1
            continue
        p["refused"] += 1
        try:
            detail = str(r.json().get("detail"))[:200]
        except Exception:
            detail = r.text[:200]
        key = f"{r.status_code}: {re.sub(r'[0-9]+', 'N', detail)}"
        p["refusal_details"][key] = p["refusal_details"].get(key, 0) + 1
        with contextlib.suppress(Exception):
            h = (await http.get("/api/health")).json()
            if h.get("status") != "ok":
                p["refused_while_unhealthy"] += 1


async def sample(soak: Soak, http: httpx.AsyncClient) -> dict[str, Any]:
    """One sample of the server process, its health and the clients."""
    pid = soak.server.proc.pid
    row: dict[str, Any] = {"wall_s": round(soak.elapsed(), 1), "rss_bytes": rss_bytes(pid),
                           **proc_counters(pid)}
    try:
        h = (await http.get("/api/health")).json()
        row["health"] = {k: h.get(k) for k in ("status", "t", "tick", "paused", "warp",
                                               "error", "stalled_s")}
        status = str(h.get("status"))
    except Exception as exc:
        row["health"] = {"status": "unreachable", "error": f"{type(exc).__name__}: {exc}"[:200]}
        status = "unreachable"
    soak.health_status[status] = soak.health_status.get(status, 0) + 1
    state = soak.latest_state
    clock = state.get("clock", {}) if state else {}
    row["rtf_reported"] = clock.get("real_time_factor")
    metrics = state.get("metrics", {}) if state else {}
    row["intruders_active"] = metrics.get("intruders_active")
    row["intrusions_decided"] = len(metrics.get("intrusions", []) or [])
    row["intruders_out"] = intruder_census(state)
    row["state_bytes"] = soak.state_bytes
    rec_folder = soak.server.log.parent / "runs"
    row["recording_bytes"], row["recording_files"] = folder_bytes(rec_folder)
    row["clients_connected"] = sum(c.connected for c in soak.clients)
    row["client_bytes"] = [c.bytes for c in soak.clients]
    row["client_messages"] = [c.messages for c in soak.clients]
    prev = soak.samples[-1] if soak.samples else None
    t_now = row["health"].get("t")
    if prev and t_now is not None and prev["health"].get("t") is not None:
        dw = row["wall_s"] - prev["wall_s"]
        row["rtf"] = round((t_now - prev["health"]["t"]) / dw, 2) if dw > 0 else None
        if row.get("cpu_s") is not None and prev.get("cpu_s") is not None and dw > 0:
            row["cpu_pct"] = round(100.0 * (row["cpu_s"] - prev["cpu_s"]) / dw, 1)
    return row


def intruder_census(state: dict[str, Any]) -> dict[str, int]:
    """Intruders in a snapshot: dropped / scripted, inside the patrol region (known),
    interrogated, and dropped ones outside it never interrogated (they sail on)."""
    objs = [o for o in (state.get("world", {}) or {}).get("objects", []) if
            o.get("kind") == "intruder"] if state else []
    dropped = [o for o in objs if not str(o.get("name", "")).startswith("intruder-")]
    return {"total": len(objs), "dropped": len(dropped), "scripted": len(objs) - len(dropped),
            "known": sum(bool(o.get("known")) for o in objs),
            "interrogated": sum(bool(o.get("interrogated")) for o in objs),
            "dropped_outside_uninterrogated": sum(
                not o.get("known") and not o.get("interrogated") for o in dropped)}


async def sampler(soak: Soak, http: httpx.AsyncClient, stop: asyncio.Event,
                  out: Path | None) -> None:
    """Sample every ``SAMPLE_PERIOD_S`` (and once at the start); rewrite the summary."""
    n_max = int(soak.duration_s / SAMPLE_PERIOD_S) + 2
    for k in range(n_max):
        due = soak.t_start + k * SAMPLE_PERIOD_S
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(stop.wait(), timeout=max(due - time.monotonic(), 0.0))
        if stop.is_set():
            return
        row = await sample(soak, http)
        soak.samples.append(row)
        h = row["health"]
        rss = row["rss_bytes"] / 2**20 if row["rss_bytes"] else float("nan")
        print(f"[{row['wall_s']:7.0f} s] RSS {rss:7.1f} MB  health {h.get('status')}  "
              f"sim t {h.get('t') or 0:9.0f} s  rtf {row.get('rtf')}  cpu {row.get('cpu_pct')} %  "
              f"intruders {row['intruders_active']} "
              f"(escaped {row['intruders_out']['dropped_outside_uninterrogated']})  "
              f"posts {soak.posts['accepted']}/"
              f"{soak.posts['posted']}  clients {row['clients_connected']}/{len(soak.clients)}  "
              f"rec {row['recording_bytes'] / 1e6:.1f} MB", flush=True)
        if out is not None:
            write_json(out, summarise(soak, final=None))
        if soak.server.proc.poll() is not None:
            soak.interrupted = f"server exited with {soak.server.proc.returncode}"
            stop.set()
            return


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write ``data`` atomically."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(path)


def _pct(a: float, b: float) -> float:
    return round(100.0 * (b - a) / a, 2)


def summarise(soak: Soak, final: dict[str, Any] | None) -> dict[str, Any]:
    """The figures and the pass/fail of each acceptance point."""
    rows = [s for s in soak.samples if s["rss_bytes"]]
    after = [s for s in rows if s["wall_s"] >= soak.warmup_s] or rows[-1:]
    rss: dict[str, Any] = {}
    if after:
        v = [s["rss_bytes"] for s in after]
        w = [s["wall_s"] for s in after]
        slope = None
        if len(v) >= 3 and w[-1] > w[0]:
            mw, mv = sum(w) / len(w), sum(v) / len(v)
            slope = (sum((a - mw) * (b - mv) for a, b in zip(w, v, strict=True))
                     / sum((a - mw) ** 2 for a in w))
        rss = {"warmup_s": soak.warmup_s, "samples_after_warmup": len(v),
               "start_mb": round(rows[0]["rss_bytes"] / 2**20, 1),
               "first_mb": round(v[0] / 2**20, 1), "last_mb": round(v[-1] / 2**20, 1),
               "max_mb": round(max(v) / 2**20, 1), "min_mb": round(min(v) / 2**20, 1),
               "growth_last_pct": _pct(v[0], v[-1]), "growth_max_pct": _pct(v[0], max(v)),
               "slope_mb_per_hour": (round(slope * 3600 / 2**20, 2)
                                     if slope is not None else None)}
        rss["flat_within_10pct"] = bool(rss["growth_max_pct"] <= RSS_FLAT_PCT
                                        and rss["growth_last_pct"] >= -RSS_FLAT_PCT)
    rtf = [s["rtf"] for s in soak.samples if s.get("rtf") is not None]
    sim_t = [s["health"].get("t") for s in soak.samples if s["health"].get("t") is not None]
    wall = soak.samples[-1]["wall_s"] if soak.samples else 0.0
    elapsed = max(wall - soak.samples[0]["wall_s"], 1e-9) if soak.samples else 1e-9
    drops = sum(len(c.drops) for c in soak.clients)
    p = soak.posts
    lat = sorted(p["latency_ms"])
    last = soak.samples[-1] if soak.samples else {}
    cpu = [s["cpu_pct"] for s in soak.samples if s.get("cpu_pct") is not None]
    return {
        "command": " ".join([os.path.basename(sys.executable), *sys.argv]),
        "server_command": soak.server.proc.args if isinstance(soak.server.proc.args, list)
        else str(soak.server.proc.args),
        "finished": final is not None and soak.interrupted is None,
        "interrupted": soak.interrupted,
        "duration_asked_s": soak.duration_s,
        "wall_s": wall,
        "machine": {"cpus": os.cpu_count(), "load_avg_end": [round(x, 2) for x in os.getloadavg()]},
        "rss": rss,
        "clients": {"n": len(soak.clients), "dropped": drops,
                    "no_client_dropped": drops == 0,
                    "per_client": [{"index": c.index, "bytes": c.bytes, "messages": c.messages,
                                    "kb_per_s": round(c.bytes / 1e3 / max(wall, 1e-9), 1),
                                    "max_gap_s": round(c.max_gap_s, 2), "connects": c.connects,
                                    "drops": c.drops[:20]} for c in soak.clients]},
        "intruders": {"posted": p["posted"], "accepted": p["accepted"], "refused": p["refused"],
                      "by_status": p["by_status"], "refusal_details": p["refusal_details"],
                      "refused_while_unhealthy": p["refused_while_unhealthy"],
                      "request_errors": len(p["errors"]), "errors": p["errors"][:20],
                      "latency_ms_median": lat[len(lat) // 2] if lat else None,
                      "latency_ms_max": lat[-1] if lat else None,
                      "active_last": last.get("intruders_active"),
                      "active_max": max((s["intruders_active"] or 0 for s in soak.samples),
                                        default=None),
                      "intrusions_decided_last": last.get("intrusions_decided")},
        "clock": {"warp_asked": WARP,
                  "sim_s": round(sim_t[-1] - sim_t[0], 1) if len(sim_t) >= 2 else None,
                  "rtf_mean": (round((sim_t[-1] - sim_t[0]) / elapsed, 2)
                               if len(sim_t) >= 2 else None),
                  "rtf_min": min(rtf, default=None), "rtf_max": max(rtf, default=None),
                  "rtf_over_time": [[s["wall_s"], s.get("rtf")] for s in soak.samples],
                  "health_status_counts": soak.health_status,
                  "server_cpu_pct_mean": round(sum(cpu) / len(cpu), 1) if cpu else None},
        "recording": {"path": soak.server.recording,
                      "bytes": last.get("recording_bytes"),
                      "files": last.get("recording_files"),
                      "mb_per_sim_hour": (round(last["recording_bytes"] / 1e6 / (
                          (sim_t[-1] - sim_t[0]) / 3600), 1)
                          if len(sim_t) >= 2 and sim_t[-1] > sim_t[0] and last else None)},
        "state_bytes_first_last": ([soak.samples[0]["state_bytes"], last.get("state_bytes")]
                                   if soak.samples else None),
        "server_end": final,
        "samples": soak.samples,
    }


def print_table(s: dict[str, Any]) -> None:
    """The headline figures, one per line."""
    rss, cl, it, ck, rec = s["rss"], s["clients"], s["intruders"], s["clock"], s["recording"]
    rows = [
        ("wall time (s)", f"{s['wall_s']:.0f} of {s['duration_asked_s']:.0f}"
         + (f"  (cut short: {s['interrupted']})" if s["interrupted"] else "")),
        ("RSS start / after warm-up first / last / max (MB)",
         f"{rss.get('start_mb')} / {rss.get('first_mb')} / {rss.get('last_mb')} / "
         f"{rss.get('max_mb')}"),
        ("RSS growth last / max vs first (%)",
         f"{rss.get('growth_last_pct')} / {rss.get('growth_max_pct')}  "
         f"(slope {rss.get('slope_mb_per_hour')} MB/h)"),
        ("RSS flat within 10 %", "PASS" if rss.get("flat_within_10pct") else "FAIL"),
        ("clients / dropped", f"{cl['n']} / {cl['dropped']}  "
         + ("PASS" if cl["no_client_dropped"] else "FAIL")),
        ("client KB/s min / max", f"{min(c['kb_per_s'] for c in cl['per_client'])} / "
         f"{max(c['kb_per_s'] for c in cl['per_client'])}"),
        ("longest gap between messages (s)",
         f"{max(c['max_gap_s'] for c in cl['per_client'])}"),
        ("intruders posted / accepted / refused",
         f"{it['posted']} / {it['accepted']} / {it['refused']}  by status {it['by_status']}"),
        ("refusals", json.dumps(it["refusal_details"], ensure_ascii=False)),
        ("request errors / refused while unhealthy",
         f"{it['request_errors']} / {it['refused_while_unhealthy']}"),
        ("POST latency median / max (ms)", f"{it['latency_ms_median']} / {it['latency_ms_max']}"),
        ("intruders out at the end / max seen", f"{it['active_last']} / {it['active_max']}"),
        ("sim time (s), real-time factor mean / min / max",
         f"{ck['sim_s']}, {ck['rtf_mean']} / {ck['rtf_min']} / {ck['rtf_max']} "
         f"(warp asked {ck['warp_asked']})"),
        ("health", json.dumps(ck["health_status_counts"])),
        ("server CPU (% of a core, mean)", f"{ck['server_cpu_pct_mean']}"),
        ("recording", f"{(rec['bytes'] or 0) / 1e6:.1f} MB in {rec['files']} file(s), "
         f"{rec['mb_per_sim_hour']} MB per sim hour"),
        ("server stop", json.dumps({k: v for k, v in (s["server_end"] or {}).items()
                                    if k != "log_tail"})),
    ]
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{width}}  {v}")


async def soak_main(server: Server, duration_s: float, warmup_s: float, n_clients: int,
                    out: Path | None, seed: int) -> Soak:
    """Run the clients, the poster and the sampler for ``duration_s`` of wall time."""
    soak = Soak(server=server, duration_s=duration_s, warmup_s=warmup_s,
                clients=[ClientStats(index=k) for k in range(n_clients)])
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()

    def on_signal(name: str) -> None:
        soak.interrupted = f"{name} received"
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, on_signal, sig.name)
    async with httpx.AsyncClient(base_url=server.api, timeout=30.0, trust_env=False) as http:
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        while time.monotonic() < deadline and not stop.is_set():
            with contextlib.suppress(httpx.HTTPError):
                if (await http.get("/api/health")).json().get("status") == "ok":
                    break
            await asyncio.sleep(0.5)
        else:
            raise RuntimeError("/api/health never said ok")
        soak.t_start = time.monotonic()
        tasks = [asyncio.create_task(run_client(c, server, stop, soak.t_start))
                 for c in soak.clients]
        tasks.append(asyncio.create_task(post_intruders(soak, http, stop, random.Random(seed))))
        tasks.append(asyncio.create_task(sampler(soak, http, stop, out)))
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(stop.wait(), timeout=duration_s + 1.0)
        if not stop.is_set():  # one last sample at the end of the run
            soak.samples.append(await sample(soak, http))
        stop.set()
        await asyncio.wait(tasks, timeout=30.0)
        for t in tasks:
            t.cancel()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.remove_signal_handler(sig)
    return soak


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Parse options, run the soak, stop the server, print and write the summary."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=3600.0, help="wall seconds (default 3600)")
    ap.add_argument("--clients", type=int, default=10, help="websocket clients (default 10)")
    ap.add_argument("--warmup", type=float, default=300.0,
                    help="wall seconds before RSS counts (default 300, at most half the run)")
    ap.add_argument("--seed", type=int, default=0, help="server seed and intruder points")
    ap.add_argument("--out", type=Path, default=None, help="JSON summary file")
    ap.add_argument("--keep", action="store_true", help="keep the temporary folder")
    args = ap.parse_args(argv)
    if not 10.0 <= args.duration <= 6 * 3600.0:
        ap.error("--duration must be within 10..21600 s")
    if not 1 <= args.clients <= 100:
        ap.error("--clients must be within 1..100")
    warmup = min(max(args.warmup, 0.0), args.duration / 2)
    workdir = Path(tempfile.mkdtemp(prefix="cbpa-soak-"))
    server: Server | None = None
    summary: dict[str, Any] = {}
    try:
        server = start_server(workdir, args.seed)
        print(f"cbpa serve pid {server.proc.pid}: UI {server.ws_url}, API {server.api}, "
              f"recording {server.recording}", flush=True)
        soak = asyncio.run(soak_main(server, args.duration, warmup, args.clients, args.out,
                                     args.seed))
        final = stop_server(server.proc)
        log = server.log.read_text(errors="replace")
        final["log_tail"] = log.splitlines()[-15:]
        final["tracebacks_in_log"] = log.count("Traceback")
        final["errors_in_log"] = sum("error" in ln.lower() for ln in log.splitlines())
        rec_bytes, rec_files = folder_bytes(workdir / "runs")
        final["recording_bytes_closed"], final["recording_files"] = rec_bytes, rec_files
        summary = summarise(soak, final)
        print_table(summary)
        if args.out is not None:
            write_json(args.out, summary)
            print(f"summary written to {args.out}")
    finally:
        if server is not None and server.proc.poll() is None:
            stop_server(server.proc)
        if args.keep:
            print(f"kept {workdir}")
        else:
            shutil.rmtree(workdir, ignore_errors=True)
    return summary


if __name__ == "__main__":
    main()
