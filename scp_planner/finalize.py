"""Turn a method's raw outcome into an honest :class:`Result`."""

from __future__ import annotations

import numpy as np

from .kkt import certify
from .metrics import compute_metrics
from .nlp import NLP
from .problem import Problem
from .result import Result, Status


def finalize(
    problem: Problem,
    nlp: NLP,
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
) -> Result:
    """Check the point independently and demote the status when it fails.

    A method's ``converged`` stands only if the point's max violation is
    <= ``feas_tol`` and the KKT residuals (with the method's multipliers when
    given, else estimated ones) are <= ``kkt_tol``; otherwise it becomes
    ``not_converged`` with the reason in the message.
    """
    P = problem.unpack(z)
    est = certify(nlp, z)
    own = certify(nlp, z, lam, mu) if lam is not None and mu is not None else None
    kkt = own if own is not None else est
    status = raw_status
    if status == Status.CONVERGED:
        # the best certificate available: the method's multipliers or the estimate
        best = min((r for r in (own, est) if r is not None), key=lambda r: r.max_residual)
        if est.primal_feasibility > feas_tol:
            status = Status.NOT_CONVERGED
            message += f" -- rejected: max constraint violation {est.primal_feasibility:.3e} > {feas_tol:.1e}"
        elif not best.satisfied(kkt_tol, feas_tol):
            status = Status.NOT_CONVERGED
            message += (
                f" -- rejected: KKT residuals (stationarity {best.stationarity:.3e}, dual "
                f"{best.dual_feasibility:.3e}, complementarity {best.complementarity:.3e}) exceed {kkt_tol:.1e}"
            )
        else:
            kkt = best
    return Result(
        method=method,
        status=status,
        message=message,
        objective=float(nlp.objective(z)),
        trajectory=P,
        metrics=compute_metrics(problem, P),
        kkt=kkt,
        kkt_estimate=est,
        iterations=iterations,
        solve_time=elapsed,
        problem=problem,
        history=history,
        tolerances={"feasibility": feas_tol, "kkt": kkt_tol},
        info=info,
    )
