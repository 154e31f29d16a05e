"""Recorded runs: the MCAP recorder and the replay of its files.

* :mod:`~console.server.recording.recorder` — :class:`Recorder` writes a run to MCAP
  (JSON-schema channels Foxglove opens), the run's header (``run_meta``) and the scenario
  info a client lays out its controls from (``scenario_info``);
* :mod:`~console.server.recording.replay` — :func:`open_log` reads a file (damaged ones
  too) into a :class:`RunLog`, :func:`verify_log` re-runs it to the bit, and
  :class:`ReplaySource` serves it to the console as a snapshot source.
"""

from __future__ import annotations

from console.server._lazy import lazy_attributes

_PUBLIC = {
    "Recorder": "console.server.recording.recorder",
    "FailedRecording": "console.server.recording.recorder",
    "default_run_path": "console.server.recording.recorder",
    "run_meta": "console.server.recording.recorder",
    "scenario_info": "console.server.recording.recorder",
    "RunLog": "console.server.recording.replay",
    "ReplaySource": "console.server.recording.replay",
    "open_log": "console.server.recording.replay",
    "verify_log": "console.server.recording.replay",
}

__all__ = sorted(_PUBLIC)

__getattr__ = lazy_attributes(__name__, _PUBLIC)
