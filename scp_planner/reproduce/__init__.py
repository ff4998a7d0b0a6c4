"""Reproduction of the paper: tables, figures, REPORT.md and a JSON run record.

``scp-planner reproduce --out DIR`` runs the thin scripts of ``experiments/``
(each also runnable alone: ``python experiments/table1_beta.py --out DIR``);
they call the stages of :mod:`scp_planner.reproduce.stages`, which share one
:class:`~scp_planner.reproduce.context.Context` (solve cache + progress bar).

Imports go one way, lower to higher: ``context``, ``paper`` -> ``tables``,
``analysis`` -> ``findings``, ``record`` -> ``report``, ``figures``,
``future_work`` -> ``stages`` -> ``runner``.
"""

from __future__ import annotations

from scp_planner.reproduce.analysis import equal_cost_family, min_feasible_v_max, speed_lower_bound, tangent_arc_length
from scp_planner.reproduce.context import Context
from scp_planner.reproduce.runner import reproduce, script_main
from scp_planner.reproduce.stages import ORDER, STAGES

__all__ = [
    "Context", "ORDER", "STAGES", "equal_cost_family", "min_feasible_v_max", "reproduce", "script_main",
    "speed_lower_bound", "tangent_arc_length",
]
