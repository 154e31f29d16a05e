"""Capture the flag (paper §VIII): Aquaticus rules, the CBPA team, opponents, batches.

``CTFScenario`` is the game on the runtime, in the console and headless alike;
:func:`play_game` plays one to the end and :func:`run_batch` many. See ``docs/ctf.md``.
"""

from console.scenarios.ctf.batch import evaluate, format_table, run_batch, summarise
from console.scenarios.ctf.cbpa_team import CBPAParams, CBPATeam, CBPATeamLogic
from console.scenarios.ctf.game import Game, play_game
from console.scenarios.ctf.opponents import POLICIES, DefaultTeam, RuleBasedTeam, make_policy
from console.scenarios.ctf.policy import TeamObservation, TeamPolicy, observe
from console.scenarios.ctf.rules import CTFRules, GameResult, GameState, StepEvents, apply_rules
from console.scenarios.ctf.scenario import CTFConfig, CTFScenario

__all__ = [
    "POLICIES",
    "CBPAParams",
    "CBPATeam",
    "CBPATeamLogic",
    "CTFConfig",
    "CTFRules",
    "CTFScenario",
    "DefaultTeam",
    "Game",
    "GameResult",
    "GameState",
    "RuleBasedTeam",
    "StepEvents",
    "TeamObservation",
    "TeamPolicy",
    "apply_rules",
    "evaluate",
    "format_table",
    "make_policy",
    "observe",
    "play_game",
    "run_batch",
    "summarise",
]
