"""scp_planner: trajectory optimization by sequential convex programming.

>>> from scp_planner import Problem, solve, scenario
>>> res = solve(scenario("baseline", "tables2-5"), method="scp")
"""

from __future__ import annotations

from scp_planner.api import METHODS, solve
from scp_planner.model.problem import Collision, Obstacle, Problem
from scp_planner.model.scenarios import PRESETS, SCENARIOS, scenario
from scp_planner.model.team import MultiProblem, Robot
from scp_planner.nlp.program import NLP
from scp_planner.verify.kkt import KKTReport, certify
from scp_planner.verify.metrics import compute_metrics
from scp_planner.verify.result import Result, Status

__all__ = [
    "Collision", "KKTReport", "METHODS", "MultiProblem", "NLP", "Obstacle", "PRESETS", "Problem", "Result", "Robot",
    "SCENARIOS", "Status", "certify", "compute_metrics", "scenario", "solve",
]
__version__ = "0.1.0"
