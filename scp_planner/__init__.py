"""scp_planner: trajectory optimization by sequential convex programming.

>>> from scp_planner import Problem, solve, scenario
>>> res = solve(scenario("baseline", "tables2-5"), method="scp")
"""

from __future__ import annotations

from .api import METHODS, solve
from .kkt import KKTReport, certify
from .metrics import compute_metrics
from .nlp import NLP
from .problem import Collision, Obstacle, Problem
from .result import Result, Status
from .scenarios import PRESETS, SCENARIOS, scenario

__all__ = [
    "Collision", "KKTReport", "METHODS", "NLP", "Obstacle", "PRESETS", "Problem", "Result",
    "SCENARIOS", "Status", "certify", "compute_metrics", "scenario", "solve",
]
__version__ = "0.1.0"
