"""Experiments on Ray: an interrupted sweep resumes to the complete store with the numbers
of a 1-worker run, and ``--address`` reaches a ``ray start --head`` on 127.0.0.1."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

pytest.importorskip("ray")
pq = pytest.importorskip("pyarrow.parquet")

ROOT = Path(__file__).resolve().parents[1]

# 2 gains × 2 opponents × 4 seeds = 16 short games (about 0.2-0.5 s each here).
SWEEP = ["sweep", "ctf", "--grid", "select_gain=1,3", "--red", "default,rule-based",
         "--seeds", "4", "--set", "duration=45", "--quiet"]
N_TASKS = 16


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(
        os.pathsep)
    env["RAY_USAGE_STATS_ENABLED"] = "0"
    env["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"  # keep every Ray socket on 127.0.0.1
    return env


def _cbpa(*argv: str, timeout: float = 600.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "console", *argv], cwd=ROOT, env=_env(),
                          capture_output=True, text=True, timeout=timeout)


def _wait_for(cond: Callable[[], bool], timeout: float, what: str,
              proc: subprocess.Popen[str] | None = None) -> None:
    """Poll ``cond`` until it holds; fail naming ``what`` after ``timeout`` s."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return
        if proc is not None and proc.poll() is not None:
            _out, err = proc.communicate()
            pytest.fail(f"process ended (rc {proc.returncode}) before {what}: {err[-2000:]}")
        time.sleep(0.05)
    pytest.fail(f"timed out after {timeout} s waiting for {what}")


def _children(pid: int) -> list[int]:
    """The process ids whose parent is ``pid``."""
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True,
                         text=True, check=False).stdout
    return [int(x) for x in out.split()]


def _alive(pid: int) -> bool:
    """The process exists and is not a zombie."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


def _raw_rows(store: Path) -> list[dict]:
    """Every row of every part, duplicates included (what is really on disk)."""
    rows = []
    for part in sorted(store.glob("part-*.parquet")):
        rows += pq.read_table(part).to_pylist()
    return rows


def _numbers(rows: list[dict]) -> dict[str, dict]:
    """task id → every metric and the record (wall time left out)."""
    return {r["task_id"]: {k: v for k, v in r.items() if k != "wall_s"} for r in rows}


@pytest.mark.slow
@pytest.mark.timeout(1800)  # generous bounds for a loaded machine; each wait is on a condition
def test_interrupted_sweep_resumes_complete_and_matches_one_worker(tmp_path: Path) -> None:
    store = tmp_path / "store"
    proc = subprocess.Popen([sys.executable, "-m", "console", *SWEEP, "--workers", "2",
                             "--out", str(store)], cwd=ROOT, env=_env(), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        _wait_for(lambda: len(list(store.glob("part-*.parquet"))) >= 2, 600,
                  "two finished parts", proc)
        ray_pids = _children(proc.pid)  # the embedded Ray's GCS and raylet, at least
        proc.send_signal(signal.SIGINT)
        _out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    # the first lines name a Python error, the last ones a crash in Ray's own code
    assert proc.returncode == 130, err[:1500] + "\n…\n" + err[-1500:]
    assert "interrupted" in err
    assert len(ray_pids) >= 2
    _wait_for(lambda: not any(_alive(p) for p in ray_pids), 120, "the embedded Ray to stop")
    # consistent: no temporary file is left, every part reads, no task twice
    assert not list(store.glob(".tmp-*"))
    partial = _raw_rows(store)
    ids = [r["task_id"] for r in partial]
    assert len(ids) == len(set(ids))
    assert 2 <= len(ids) < N_TASKS, f"{len(ids)} rows: not interrupted midway"

    again = _cbpa(*SWEEP, "--workers", "2", "--out", str(store))
    assert again.returncode == 0, again.stderr[-2000:]
    assert f"{N_TASKS - len(ids)} run now, {len(ids)} already in the store" in again.stdout
    full = _raw_rows(store)
    full_ids = [r["task_id"] for r in full]
    assert len(full_ids) == len(set(full_ids)) == N_TASKS
    assert {(r["seed"], r["labels"], r["params"]) for r in full} == {
        (s, f'{{"blue":"cbpa","red":"{red}"}}', f'{{"select_gain":{g}}}')
        for s in range(4) for red in ("default", "rule-based") for g in ("1.0", "3.0")}
    # the rows written before the interruption are kept as they were
    assert _numbers(partial).items() <= _numbers(full).items()

    one = tmp_path / "one-worker"  # one worker: every game in turn, in one process
    single = _cbpa(*SWEEP, "--workers", "1", "--out", str(one))
    assert single.returncode == 0, single.stderr[-2000:]
    assert _numbers(_raw_rows(one)) == _numbers(full)
    # a third run finds everything done and changes nothing
    parts = sorted(p.name for p in store.glob("part-*.parquet"))
    third = _cbpa(*SWEEP, "--workers", "2", "--out", str(store))
    assert third.returncode == 0 and f"0 run now, {N_TASKS} already" in third.stdout
    assert sorted(p.name for p in store.glob("part-*.parquet")) == parts


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def ray_head() -> Iterator[tuple[str, Path]]:
    """A one-CPU Ray head on 127.0.0.1 (``ray start --head --block`` in its own process
    group), stopped at the end by signalling that group: the processes this test
    started, and no other Ray on the machine."""
    port = _free_port()
    temp = Path(tempfile.mkdtemp(prefix="rayh", dir="/tmp"))  # short: socket paths
    ray_bin = Path(sys.executable).with_name("ray")
    cmd = [str(ray_bin) if ray_bin.exists() else "ray", "start", "--head", "--block",
           "--node-ip-address=127.0.0.1", f"--port={port}", "--num-cpus=1",
           "--include-dashboard=false", "--disable-usage-stats", f"--temp-dir={temp}"]
    log = (temp / "start.log").open("w")
    head = subprocess.Popen(cmd, env=_env(), stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True, cwd=ROOT)
    address = f"127.0.0.1:{port}"
    try:
        _wait_for(lambda: "block forever" in (temp / "start.log").read_text(), 300,
                  "ray start --head", head)
        yield address, temp
    finally:
        try:
            os.killpg(head.pid, signal.SIGTERM)
            head.wait(timeout=5)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            pass
        # Ray drains for up to 30 s on SIGTERM; the group is ours: end it now
        with contextlib.suppress(ProcessLookupError):
            os.killpg(head.pid, signal.SIGKILL)
        head.wait(timeout=10)
        log.close()
        subprocess.run(["rm", "-rf", str(temp)], check=False)


@pytest.mark.slow
@pytest.mark.timeout(1800)  # generous bounds for a loaded machine; each wait is on a condition
def test_address_reaches_a_ray_head_on_localhost(tmp_path: Path,
                                                 ray_head: tuple[str, Path]) -> None:
    address, temp = ray_head
    store = tmp_path / "store"
    argv = ["sweep", "ctf", "--grid", "select_gain=1,3", "--red", "default", "--seeds", "2",
            "--set", "duration=20", "--quiet", "--out", str(store)]
    res = _cbpa(*argv, "--address", address)
    assert res.returncode == 0, res.stderr[-2000:]
    assert f"on Ray cluster at {address} (1 CPU)" in res.stdout
    # the tasks ran in the head's workers: their logs are in its session folder
    assert list(temp.glob("session_*/logs/worker-*")), "no worker of the head ran"
    local = _cbpa(*argv[:-1], str(tmp_path / "local"), "--engine", "local", "--workers", "1")
    assert local.returncode == 0, local.stderr[-2000:]
    assert _numbers(_raw_rows(store)) == _numbers(_raw_rows(tmp_path / "local"))
    bad = _cbpa(*argv[:-1], str(tmp_path / "nowhere"), "--address",
                f"127.0.0.1:{_free_port()}", timeout=600)
    assert bad.returncode == 2 and "cannot start or reach Ray" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1


def test_embedded_ray_workers_run_at_the_callers_niceness() -> None:
    """Ray's raylet would start them at nice 15, starving them beside any other work
    while the pool's processes (which inherit ours) are not."""
    import ray

    from console.experiments.engine import Engine, EngineConfig

    def niceness() -> int:  # nested: shipped to the worker by value, not by module name
        return os.nice(0)

    with Engine(EngineConfig(engine="ray", workers=2)) as engine:
        engine.start()
        assert ray.get(ray.remote(niceness).remote(), timeout=120) == os.nice(0)


_NICE_CALLER = """
import os, ray
from console.experiments.engine import Engine, EngineConfig
def niceness() -> int:
    return os.nice(0)
with Engine(EngineConfig(engine="ray", workers=2)) as engine:
    engine.start()
    print(os.nice(0), ray.get(ray.remote(niceness).remote(), timeout=120))
"""


def test_embedded_ray_workers_of_a_niced_caller_keep_its_niceness() -> None:
    """Ray's worker niceness is an increment on the raylet's, which is the caller's: a
    caller at nice 5 got workers at 10 when the setting was the caller's niceness (and
    a caller at nice 10 workers at 19, starved beside its own nice-10 work)."""
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "RAY_worker_niceness"}
    out = subprocess.run(["nice", "-n", "5", sys.executable, "-c", _NICE_CALLER],
                         capture_output=True, text=True, timeout=300, env=env, check=True)
    caller, worker = (int(x) for x in out.stdout.split()[-2:])
    assert caller == os.nice(0) + 5 and worker == caller
