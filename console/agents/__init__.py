"""The agent model: group choice (NOD), individual choice (IvP helm), and the world.

Pure numpy/scipy/shapely: nothing here touches the network, threads or a UI.
"""

from console.agents.analysis import (
    BifurcationDiagram,
    Branch,
    CriticalAttention,
    bifurcation_diagram,
    cascade_reached,
    cascade_threshold,
    critical_attention,
    graph_eigenvectors,
    linearization,
    max_real_eigenvalue,
    selected_branch,
    simulated_branch,
)
from console.agents.graphs import parse_graph_spec
from console.agents.input_design import (
    consensus_reduction_params,
    grad_f_obs,
    hessian_f_unobs,
    mean_field_restriction,
    second_order_rate,
)
from console.agents.nod import (
    AgentParams,
    Decision,
    GraphCoupling,
    HeldCoupling,
    HillSaturation,
    NODParams,
    OpinionNetwork,
    Trajectory,
    nod_rates,
    nod_step,
    project,
    strongest_option,
)

__all__ = [
    "AgentParams",
    "BifurcationDiagram",
    "Branch",
    "CriticalAttention",
    "Decision",
    "GraphCoupling",
    "HeldCoupling",
    "HillSaturation",
    "NODParams",
    "OpinionNetwork",
    "Trajectory",
    "bifurcation_diagram",
    "cascade_reached",
    "cascade_threshold",
    "consensus_reduction_params",
    "critical_attention",
    "grad_f_obs",
    "graph_eigenvectors",
    "hessian_f_unobs",
    "linearization",
    "max_real_eigenvalue",
    "mean_field_restriction",
    "nod_rates",
    "nod_step",
    "parse_graph_spec",
    "project",
    "second_order_rate",
    "selected_branch",
    "simulated_branch",
    "strongest_option",
]
