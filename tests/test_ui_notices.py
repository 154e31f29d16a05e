"""A refusal notice reaches the operator whose action it was, with two browsers acting at
once (viser runs callbacks in a thread pool)."""

from __future__ import annotations

import threading
from typing import Any

from console.commands import SetNOD
from console.server.runner import Runner, make_simulation


class Client:
    def __init__(self, name: str) -> None:
        self.name = name
        self.notes: list[str] = []

    def add_notification(self, title: str, body: str, **_: Any) -> None:
        self.notes.append(body)


class Event:
    def __init__(self, client: Client) -> None:
        self.client = client
        self.target = None


def test_each_operator_gets_their_own_refusal() -> None:
    import viser

    from console.server.ui.console import ConsoleUI

    runner = Runner(make_simulation("demo", seed=0), paused=True)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    ui = ConsoleUI(server, runner)
    try:
        both_in = threading.Barrier(2, timeout=10)
        refusals = []

        def act(values: dict[str, float]) -> None:
            both_in.wait()  # the other browser's callback has begun too
            refusals.append(ui._submit(SetNOD(values=values)))

        a, b = Client("a"), Client("b")
        threads = [threading.Thread(target=ui._guarded(lambda _: act({"alpha": 1000.0})),
                                    args=(Event(a),)),
                   threading.Thread(target=ui._guarded(lambda _: act({"d": -5.0})),
                                    args=(Event(b),))]
        for t in threads:
            t.start()
        for t in threads:
            t.join(10)
        for f in refusals:
            f.exception(10)
        assert len(a.notes) == 1 and "alpha" in a.notes[0]
        assert len(b.notes) == 1 and "d:" in b.notes[0]
    finally:
        server.stop()
        runner.stop()
