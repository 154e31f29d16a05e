"""Recorded runs: the MCAP recorder and the replay of its files.

* :mod:`~console.server.recording.recorder` — :class:`Recorder` writes a run to MCAP
  (JSON-schema channels Foxglove opens), the run's header (``run_meta``) and the scenario
  info a client lays out its controls from (``scenario_info``);
* :mod:`~console.server.recording.scan` — record-by-record reading, tolerant of damage
  (:func:`iter_messages`);
* :mod:`~console.server.recording.log` — :func:`open_log` reads a file (damaged ones
  too) into a :class:`RunLog`;
* :mod:`~console.server.recording.verify` — :func:`verify_log` re-runs it to the bit;
* :mod:`~console.server.recording.replay` — :class:`ReplaySource` serves it to the
  console as a snapshot source.
"""

from __future__ import annotations

from console.server._lazy import lazy_attributes

__getattr__, __all__ = lazy_attributes(__name__, {
    "console.server.recording.recorder": (
        "Recorder", "FailedRecording", "default_run_path", "run_meta", "scenario_info",
    ),
    "console.server.recording.scan": ("LogError", "iter_messages"),
    "console.server.recording.log": ("RunLog", "open_log"),
    "console.server.recording.verify": ("verify_log",),
    "console.server.recording.replay": ("ReplaySource",),
})
