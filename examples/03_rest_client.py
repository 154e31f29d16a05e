"""03 · A REST client: drive a console over its HTTP API (httpx).

Run it against a running console:  python examples/03_rest_client.py --url http://127.0.0.1:8081
or on its own (it starts a paused demo console on free loopback ports, then stops it):
python examples/03_rest_client.py

Every endpoint is in the OpenAPI page (``/docs``, which works offline). Writes are the
console's commands, applied at the next tick boundary; a refused one is a 422 that names
the field, and changes nothing.
"""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator

import httpx


@contextlib.contextmanager
def local_console() -> Iterator[str]:
    """A paused demo console on free loopback ports; its API's base URL."""
    from console.runtime import Simulation
    from console.scenarios import make_scenario
    from console.server import ConsoleServer, Runner

    server = ConsoleServer(Runner(Simulation(make_scenario("demo"), seed=0), paused=True),
                           port=0, api_port=0).start()
    try:
        yield server.urls.api.removesuffix("/api")
    finally:
        server.stop()


def drive(base: str) -> None:
    with httpx.Client(base_url=base, timeout=30.0) as api:
        info = api.get("/api/scenario").raise_for_status().json()
        print(f"scenario {info['name']}: options {info['options']}, "
              f"vehicles {info['vehicles']}")
        api.post("/api/clock/step", json={"ticks": 50}).raise_for_status()
        state = api.get("/api/state").raise_for_status().json()
        print(f"t = {state['t']:.1f} s, fleet count {state['census']}")
        api.put("/api/parameters", json={"nod": {"alpha": 0.3}}).raise_for_status()
        refused = api.post("/api/clock/warp", json={"factor": 1000})
        print(f"warp 1000: {refused.status_code} {refused.json()['detail']}")
        first = info["vehicles"][0]
        print(f"{first}: {api.get(f'/api/vehicles/{first}').json()['neighbors']}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--url", help="the console's API base URL (default: start one here)")
    args = p.parse_args()
    if args.url:
        drive(args.url)
    else:
        with local_console() as base:
            drive(base)


if __name__ == "__main__":
    main()
