"""02 · A new helm behavior: an objective function over course × speed.

Run it:  python examples/02_new_behavior.py

A behavior (``console.agents.ivp.Behavior``) returns, for the agents it runs for, an
IvP objective over the decision domain (360 courses × 21 speeds): here a ZAIC peak at a
fixed compass course, coupled with a peak at a cruising speed. A scenario lists its
behaviors and A_c (which option runs which); the helm weights the active ones by their
priority and takes the argmax. Below, the demo scenario's fleet is given a third
behavior, ``hold_course``, for both options, and the helm's choice is shown.
"""

from __future__ import annotations

import numpy as np

from console.agents.ivp import Behavior, HelmContext, Objective, course_peak, speed_peak
from console.runtime import Simulation
from console.scenarios.demo import DemoScenario


class HoldCourse(Behavior):
    """Steer a fixed course at a fixed speed (nautical degrees, m/s)."""

    def __init__(self, name: str, priority: float, *, course_deg: float,
                 speed: float) -> None:
        super().__init__(name, priority)
        self.course_deg = float(course_deg) % 360.0
        self.speed = float(speed)

    def objective(self, ctx: HelmContext, agents: np.ndarray) -> Objective:
        """Peak at ``course_deg`` (±90° base) and at ``speed`` (±1 m/s base)."""
        k = len(agents)
        course = course_peak(ctx.domain, np.full(k, self.course_deg), peakwidth=0.0,
                             basewidth=90.0)
        speeds = ctx.domain.speed_grid(ctx.speed_max[agents])
        speed = speed_peak(speeds, np.full(k, self.speed), peakwidth=0.0, basewidth=1.0)
        return Objective.couple(course, speed)


class DemoHeadingEast(DemoScenario):
    """The demo, with every boat also asked to hold course 090 at 1.2 m/s."""

    def behaviors(self) -> tuple[list[Behavior], np.ndarray]:
        """The demo's waypoints, plus ``hold_course`` in both options' rows of A_c."""
        behaviors, a_c = super().behaviors()
        hold = HoldCourse("hold_course", 300.0, course_deg=90.0, speed=1.2)
        return [*behaviors, hold], np.column_stack([a_c, np.ones(len(a_c), dtype=int)])


def main() -> None:
    sim = Simulation(DemoHeadingEast(), seed=0)
    sim.run(20.0)
    print("active behaviors:", sim.snapshot()["fleet"][0]["active_behaviors"])
    print("desired headings (deg):", np.round(sim.desired_heading, 1).tolist())


if __name__ == "__main__":
    main()
