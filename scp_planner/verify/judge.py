"""The one rule every result passes, for one robot or a team (:func:`judge`), and the metrics' re-check."""

from __future__ import annotations

import numpy as np

from scp_planner.model.problem import Problem
from scp_planner.nlp.program import NLP
from scp_planner.verify.kkt import KKTReport, certify
from scp_planner.verify.result import Status, demoted_message


def judge(nlp, z: np.ndarray, raw_status: Status, message: str, *, feas_tol: float, kkt_tol: float,
          lam: np.ndarray | None = None, mu: np.ndarray | None = None, own_report: KKTReport | None = None,
          cross=lambda: None, violated_row=lambda: "", cross_last: bool = False
          ) -> tuple[Status, str, KKTReport, KKTReport]:
    """The one rule every result passes, for one robot or a team: ``(status, message, kkt, kkt_estimate)``.

    A non-finite point is ``solver_error``; a claimed ``converged`` stands only if the certificate can be
    evaluated, ``cross()`` (an independent re-check from separate code: the reason it fails, or ``None``)
    passes, the max violation is <= ``feas_tol`` and the KKT residuals (the method's multipliers or estimated
    ones, whichever is better) are <= ``kkt_tol``; otherwise ``not_converged`` with the reason.
    ``violated_row()`` may name the worst row for the message.  ``cross_last``: the re-check runs after the
    violation and KKT checks (a team: their messages name the row).
    """
    status = raw_status
    if not np.all(np.isfinite(z)):
        # a method handed back NaN/inf: never a result to stand on
        status = Status.SOLVER_ERROR
        message += " -- the returned point is not finite"
    with np.errstate(all="ignore"):
        est = _certify_or_none(nlp, z, None, None)
        if lam is None or mu is None:
            own = None
        elif own_report is not None:
            own = own_report
        else:
            own = _certify_or_none(nlp, z, lam, mu)
    if est is None:
        est = _failed_report(nlp)
        if status == Status.CONVERGED:
            status = Status.NOT_CONVERGED
            message = demoted_message(message, "the KKT certificate could not be evaluated")
    kkt = own if own is not None else est
    if status == Status.CONVERGED and not cross_last:
        reason = cross()
        if reason:
            status = Status.NOT_CONVERGED
            message = demoted_message(message, reason)
    if status != Status.CONVERGED:
        return status, message, kkt, est
    # the best certificate available: the method's multipliers or the estimate
    best = min((r for r in (own, est) if r is not None), key=lambda r: r.max_residual)
    if est.primal_feasibility > feas_tol:
        row = violated_row()
        return Status.NOT_CONVERGED, demoted_message(
            message, f"max constraint violation {est.primal_feasibility:.3e} > {feas_tol:.1e}{row}"), kkt, est
    if not best.satisfied(kkt_tol, feas_tol):
        return Status.NOT_CONVERGED, demoted_message(message, (
            f"KKT residuals (stationarity {best.stationarity:.3e}, dual "
            f"{best.dual_feasibility:.3e}, complementarity {best.complementarity:.3e}) exceed {kkt_tol:.1e} x gradient scale {best.grad_scale:.3g}"
        )), kkt, est
    reason = cross() if cross_last else None
    if reason:
        return Status.NOT_CONVERGED, demoted_message(message, reason), kkt, est
    return status, message, best, est


def _certify_or_none(nlp: NLP, z: np.ndarray, lam: np.ndarray | None, mu: np.ndarray | None) -> KKTReport | None:
    """:func:`certify`, or ``None`` when the certificate itself fails (non-finite point, linear algebra)."""
    if not np.all(np.isfinite(z)):
        return None
    try:
        return certify(nlp, z, lam, mu)
    except (ValueError, ArithmeticError, np.linalg.LinAlgError):
        return None


def _failed_report(nlp: NLP) -> KKTReport:
    """A report that satisfies nothing (used when the certificate cannot be computed)."""
    inf = float("inf")
    return KKTReport(inf, inf, inf, inf, [], "unavailable (certificate failed)",
                     np.full(nlp.eq_jac().shape[0], np.nan), np.full(nlp.m, np.nan))


def cross_check(problem: Problem, metrics: dict, feas_tol: float) -> str | None:
    """Feasibility re-checked from :mod:`scp_planner.verify.metrics` (code independent of :mod:`nlp`).

    Returns the reason the point fails, or ``None`` when it passes.
    """
    scale = 1.0 + max(abs(c) for c in (*problem.start, *problem.goal))
    tol = feas_tol + 1e-12 * scale
    excess = metrics.get("max_speed_violation")
    if excess is None or not np.isfinite(excess) or excess > tol:
        return f"independent speed check: max speed exceeds v_max by {excess!r}"
    clear = metrics.get("min_clearance_checked")
    if clear is not None and (not np.isfinite(clear) or clear < problem.collision.margin - tol):
        return (f"independent clearance check: min clearance {clear!r} < margin "
                f"{problem.collision.margin!r} - {tol:.1e}")
    return None
