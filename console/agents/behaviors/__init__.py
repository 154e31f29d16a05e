"""Helm behaviours, one module each; every behaviour implements
:class:`console.agents.ivp.Behavior`."""

from console.agents.behaviors._cells import Region
from console.agents.behaviors._common import SteeringBehavior, steer_course, steer_toward
from console.agents.behaviors.avoid_collision import AvoidCollision
from console.agents.behaviors.intercept import Intercept
from console.agents.behaviors.loiter import Loiter
from console.agents.behaviors.move_to_region import MoveToRegion
from console.agents.behaviors.op_region import OpRegion
from console.agents.behaviors.trail import Trail
from console.agents.behaviors.voronoi import Voronoi
from console.agents.behaviors.voronoi_search import VoronoiSearch
from console.agents.behaviors.waypoint import Waypoint

__all__ = [
    "AvoidCollision",
    "Intercept",
    "Loiter",
    "MoveToRegion",
    "OpRegion",
    "Region",
    "SteeringBehavior",
    "Trail",
    "Voronoi",
    "VoronoiSearch",
    "Waypoint",
    "steer_course",
    "steer_toward",
]
