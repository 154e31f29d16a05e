"""``seek_sample``: adaptive seek and sample with migration (paper §IX).

The scenario class lives in :mod:`.scenario`; the world (zones, blooms, storms) in
:mod:`.world`, the belief grid, MVI reward and MDP in :mod:`.belief`, and the Hungarian
sampling cost in :mod:`.assignment`.
"""

from console.scenarios.seek_sample.assignment import marginal_sample, sampling_cost
from console.scenarios.seek_sample.belief import (
    BeliefGrid,
    BeliefParams,
    best_discounted,
    mdp_value,
    mvi_reward,
    voronoi_labels,
)
from console.scenarios.seek_sample.scenario import (
    MIGRATE,
    SAMPLE,
    SEARCH,
    SeekSampleConfig,
    SeekSampleScenario,
)
from console.scenarios.seek_sample.world import Bloom, Storm, Zone, make_zones

__all__ = [
    "MIGRATE",
    "SAMPLE",
    "SEARCH",
    "BeliefGrid",
    "BeliefParams",
    "Bloom",
    "SeekSampleConfig",
    "SeekSampleScenario",
    "Storm",
    "Zone",
    "best_discounted",
    "make_zones",
    "marginal_sample",
    "mdp_value",
    "mvi_reward",
    "sampling_cost",
    "voronoi_labels",
]
