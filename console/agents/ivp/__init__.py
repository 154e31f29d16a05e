"""Individual choice: the IvP helm (paper §IV-B, MOOS-IvP).

Behaviours return objective functions over a course × speed domain; the helm weights
those of the behaviours the chosen option activates (A_c) and takes the argmax.
"""

from console.agents.ivp.behavior import Behavior, HelmContext
from console.agents.ivp.domain import IvPDomain
from console.agents.ivp.helm import Helm, HelmInspection, HelmResult
from console.agents.ivp.objective import Coupling, Objective
from console.agents.ivp.pieces import (
    PiecewiseLinear,
    course_peak,
    heq,
    leq,
    reflect,
    speed_peak,
)
from console.agents.ivp.solver import HelmDecision, solve

__all__ = [
    "Behavior",
    "Coupling",
    "Helm",
    "HelmContext",
    "HelmDecision",
    "HelmInspection",
    "HelmResult",
    "IvPDomain",
    "Objective",
    "PiecewiseLinear",
    "course_peak",
    "heq",
    "leq",
    "reflect",
    "solve",
    "speed_peak",
]
