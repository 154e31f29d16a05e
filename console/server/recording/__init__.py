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

_PUBLIC = {
    "Recorder": "console.server.recording.recorder",
    "FailedRecording": "console.server.recording.recorder",
    "default_run_path": "console.server.recording.recorder",
    "run_meta": "console.server.recording.recorder",
    "scenario_info": "console.server.recording.recorder",
    "LogError": "console.server.recording.scan",
    "iter_messages": "console.server.recording.scan",
    "RunLog": "console.server.recording.log",
    "open_log": "console.server.recording.log",
    "verify_log": "console.server.recording.verify",
    "ReplaySource": "console.server.recording.replay",
}

__all__ = sorted(_PUBLIC)

__getattr__ = lazy_attributes(__name__, _PUBLIC)
