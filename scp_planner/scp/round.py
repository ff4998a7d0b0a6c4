"""The record of one SCP round: ``result.history`` is a list of :meth:`Round.as_dict`."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any


@dataclass
class Round:
    """One SCP round, as it goes into ``result.history``.

    Attributes
    ----------
    iteration : int
        Round number, from 1.
    merit_before : float
        The l1 merit ``J + w * violation`` of the iterate the round started from.
    trust_radius : float
        Box half-width used in the round (the obstacle-free box when that is wider).
    penalty_weight : float
        The penalty ``w`` of the round's merit and model.
    subproblem_status, solver : str
        The convex solver's status and name (after any retries or fallback solvers).
    subproblem_solve_time_s : float
        The solver library's own time, summed over the round's attempts.
    subproblem_wall_time_s : float
        Data assembly + solver + unpacking, summed over the round's attempts.
    keepout_rows_kept : int
        Linearized rows (keep-out; in a team also separation) handed to the solver after exact screening
        (-1: all, no screening).
    subproblem_path : str
        ``"direct"``: compiled CVXPY data passed to Clarabel/OSQP; ``"cvxpy"``: ``problem.solve``.
    curvature_theta : float or None
        Scale of the keep-out curvature term in the round's model (an SQP round), None without one.
    objective, merit, max_violation : float
        Cost, merit and largest constraint violation of the iterate after the round.
    ratio : float or None
        Actual over predicted merit decrease (None when the subproblem failed).
    accepted : bool
        Whether the step was taken.
    predicted, actual : float or None
        Predicted (model) and actual merit decrease of the step.
    step_inf : float
        Largest coordinate change of the step.
    wall_time_s : float
        Time since the run started.
    event : str
        What else happened: retries, penalty changes, polish attempts, the stop reason.
    iterate : list or None
        The iterate after the round (``store_iterates=True`` only).
    """

    iteration: int
    merit_before: float
    trust_radius: float
    penalty_weight: float
    subproblem_status: str
    solver: str
    subproblem_solve_time_s: float
    subproblem_wall_time_s: float
    keepout_rows_kept: int = -1
    subproblem_path: str = "cvxpy"
    curvature_theta: float | None = None
    objective: float = float("nan")
    merit: float = float("nan")
    max_violation: float = float("nan")
    ratio: float | None = None
    accepted: bool = False
    predicted: float | None = None
    actual: float | None = None
    step_inf: float = 0.0
    wall_time_s: float = 0.0
    event: str = ""
    iterate: list | None = None

    def as_dict(self) -> dict[str, Any]:
        """The history entry (``iterate`` only when stored)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        if out["iterate"] is None:
            del out["iterate"]
        return out


def format_history(history: list[dict]) -> str:
    """The per-iteration table printed by ``--verbose``."""
    head = (f"{'it':>3} {'objective':>14} {'merit':>14} {'viol':>9} {'radius':>9} {'ratio':>8} {'acc':>3} "
            f"{'weight':>8} {'sub':>8} {'t_sub ms':>8}  event")
    lines = [head, "-" * len(head)]
    for r in history:
        ratio = "-" if r.get("ratio") is None else f"{r['ratio']:.3f}"
        lines.append(
            f"{r['iteration']:>3} {r['objective']:>14.10g} {r['merit']:>14.10g} {r['max_violation']:>9.2e} "
            f"{r['trust_radius']:>9.2e} {ratio:>8} {'y' if r.get('accepted') else 'n':>3} {r['penalty_weight']:>8.1e} "
            f"{str(r['subproblem_status'])[:8]:>8} {1e3 * r['subproblem_wall_time_s']:>8.2f}  {r.get('event', '')}"
        )
    return "\n".join(lines)
