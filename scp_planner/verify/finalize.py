"""Turn a method's raw outcome into an honest :class:`Result`, for one robot or a team."""

from __future__ import annotations

import numpy as np

from scp_planner.model.problem import Problem
from scp_planner.model.team import MultiProblem
from scp_planner.verify.judge import cross_check, judge
from scp_planner.verify.kkt import KKTReport
from scp_planner.verify.metrics import compute_metrics
from scp_planner.verify.result import Result, Status
from scp_planner.verify.team_result import MultiResult, multi_metrics, team_cross_check


def finalize(
    problem: Problem | MultiProblem,
    nlp,
    z: np.ndarray,
    *,
    method: str,
    raw_status: Status,
    message: str,
    iterations: int,
    elapsed: float,
    history: list[dict],
    feas_tol: float,
    kkt_tol: float,
    info: dict,
    lam: np.ndarray | None = None,
    mu: np.ndarray | None = None,
    own_report: KKTReport | None = None,
) -> Result:
    """Check the point independently and demote the status when it fails (:func:`~scp_planner.verify.judge.judge`).

    A team (:class:`~scp_planner.model.team.MultiProblem`) gets a :class:`MultiResult`, its metrics per robot and
    its separation re-checked too.

    A method's ``converged`` stands only if the point's max violation is
    <= ``feas_tol`` and the KKT residuals (with the method's multipliers when
    given, else estimated ones) are <= ``kkt_tol`` and the speeds and clearances
    recomputed by :mod:`scp_planner.verify.metrics` (separate code from the NLP) agree;
    otherwise it becomes ``not_converged`` with the reason in the message.  A
    non-finite point is always ``solver_error``.  ``own_report`` is the method's own
    :func:`~scp_planner.verify.kkt.certify` of exactly ``(z, lam, mu)`` when it already has one (the
    same deterministic computation, not repeated); the estimated-multiplier check and the
    metrics cross-check are always computed here.
    """
    z = np.asarray(z, dtype=float)
    P = problem.unpack(z)
    team = isinstance(problem, MultiProblem)
    with np.errstate(all="ignore"):
        metrics = (multi_metrics if team else compute_metrics)(problem, P)
        objective = float(nlp.objective(z))
    recheck = team_cross_check if team else cross_check
    status, message, kkt, est = judge(nlp, z, raw_status, message, feas_tol=feas_tol, kkt_tol=kkt_tol, lam=lam, mu=mu,
                                      own_report=own_report, cross=lambda: recheck(problem, metrics, feas_tol),
                                      violated_row=(lambda: _worst_row(nlp, z)) if team else (lambda: ""),
                                      cross_last=team)
    return (MultiResult if team else Result)(
        method=method, status=status, message=message, objective=objective, trajectory=P, metrics=metrics, kkt=kkt,
        kkt_estimate=est, iterations=iterations, solve_time=elapsed, problem=problem, history=history,
        tolerances={"feasibility": feas_tol, "kkt": kkt_tol}, info=info)


def _worst_row(nlp, z: np.ndarray) -> str:
    """The name of the most violated row (a team's message names it)."""
    worst = int(np.argmax(np.concatenate([np.abs(nlp.eq(z)), nlp.ineq(z)])))
    labels = [f"endpoint[{i}]" for i in range(nlp.eq(z).size)] + nlp.constraint_labels()
    return f" ({labels[worst]})"
