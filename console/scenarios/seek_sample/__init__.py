"""``seek_sample``: adaptive seek and sample with migration (paper §IX).

Modules: :mod:`.scenario` (the scenario class, wiring and per-run state), :mod:`.config`
(parameters, option indices), :mod:`.world` (zones, blooms, storms), :mod:`.rules` (the
per-tick world rules), :mod:`.belief` (belief grid, MVI and search rewards, MDP), :mod:`.targets`
(Voronoi/MDP search targets, J2), :mod:`.assignment` (Hungarian sampling cost J1),
:mod:`.inputs` (f_search, f_sample), :mod:`.couplings` (the option-pair coupling matrices,
critical attentions, the §VI Hessian derivation), :mod:`.behaviours` (A_c),
:mod:`.metrics` (metrics JSON, figure), :mod:`.figures` (acceptance figures) and
:mod:`.render` (the console picture).
"""

from console.scenarios.seek_sample.assignment import marginal_sample, sampling_cost
from console.scenarios.seek_sample.belief import (
    BeliefGrid,
    BeliefParams,
    best_discounted,
    mdp_value,
    mvi_reward,
    search_reward,
    voronoi_labels,
)
from console.scenarios.seek_sample.config import MIGRATE, SAMPLE, SEARCH, SeekSampleConfig
from console.scenarios.seek_sample.scenario import SeekSampleScenario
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
    "search_reward",
    "voronoi_labels",
]
