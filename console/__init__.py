"""cbpa-console: an operator console for fleets running census-based population autonomy.

Subpackages:
    console.agents: the model of one agent and of a fleet (NOD, IvP helm, behaviours,
        USV dynamics, comms) — pure numpy/scipy/shapely.
    console.scenarios: missions (world rules, option inputs, behaviours, metrics).
    console.server: everything that touches the network or the UI (viser, FastAPI,
        MAVLink, recording).
"""

__version__ = "0.1.0"
