"""The agent model: group choice (NOD), individual choice (IvP helm), and the world.

Pure numpy/scipy/shapely: nothing here touches the network, threads or a UI.
"""

from console.agents.nod import (
    Decision,
    HillSaturation,
    NODParams,
    OpinionNetwork,
    Trajectory,
    homogeneous_rate,
    project,
    scalar_two_option_rate,
    strongest_option,
)

__all__ = [
    "Decision",
    "HillSaturation",
    "NODParams",
    "OpinionNetwork",
    "Trajectory",
    "homogeneous_rate",
    "project",
    "scalar_two_option_rate",
    "strongest_option",
]
