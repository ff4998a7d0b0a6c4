"""Reference solve: scipy's SLSQP with analytic derivatives."""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np
from scipy.optimize import minimize

from .finalize import finalize
from .guesses import initial_guess
from .nlp import NLP
from .problem import Problem
from .result import Result, Status

# scipy SLSQP exit modes -> our statuses (anything else is a solver error)
_MODE_STATUS = {
    0: Status.CONVERGED,  # provisional: still checked independently
    4: Status.INFEASIBLE,  # inequality constraints incompatible (locally)
    8: Status.NOT_CONVERGED,  # positive directional derivative in line search
    9: Status.ITERATION_LIMIT,
}


def solve_slsqp(
    problem: Problem,
    *,
    guess: Any = "sine",
    ftol: float = 1e-10,
    maxiter: int = 500,
    feas_tol: float = 1e-8,
    kkt_tol: float = 1e-5,
    verbose: bool = False,
) -> Result:
    """Solve with ``scipy.optimize.minimize(method='SLSQP')`` and analytic Jacobians.

    Parameters
    ----------
    problem : Problem
    guess : 'sine' | 'straight' | array (T+1, 2)
        Initial guess (default: the paper's sine wave).
    ftol, maxiter
        SLSQP's own stopping tolerance and iteration cap.
    feas_tol, kkt_tol
        The result is ``converged`` only if SLSQP reports success *and* the
        independent check finds max violation <= ``feas_tol`` and KKT residuals
        (estimated multipliers) <= ``kkt_tol``.
    """
    if not (isinstance(maxiter, int) and maxiter >= 1):
        raise ValueError(f"maxiter: must be a positive integer, got {maxiter!r}")
    for name, v in (("ftol", ftol), ("feas_tol", feas_tol), ("kkt_tol", kkt_tol)):
        if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
            raise ValueError(f"{name}: must be a positive number, got {v!r}")
    nlp = NLP(problem)
    z0 = problem.pack(initial_guess(problem, guess))
    history: list[dict] = []
    t0 = time.perf_counter()

    def record(zk: np.ndarray) -> None:
        g = nlp.ineq(zk)
        history.append(
            {
                "iteration": len(history) + 1,
                "objective": nlp.objective(zk),
                "max_violation": float(max(np.max(g, initial=0.0), np.max(np.abs(nlp.eq(zk))))),
                "wall_time_s": time.perf_counter() - t0,
            }
        )

    cons = [
        {"type": "eq", "fun": nlp.eq, "jac": lambda z: nlp.eq_jac().toarray()},
    ]
    if nlp.m:
        cons.append({"type": "ineq", "fun": lambda z: -nlp.ineq(z), "jac": lambda z: -nlp.ineq_jac(z).toarray()})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            res = minimize(
                nlp.objective,
                z0,
                jac=nlp.gradient,
                method="SLSQP",
                constraints=cons,
                callback=record,
                options={"ftol": ftol, "maxiter": maxiter, "disp": verbose},
            )
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:  # numerical failure
            elapsed = time.perf_counter() - t0
            return finalize(
                problem, nlp, z0, method="slsqp", raw_status=Status.SOLVER_ERROR,
                message=f"SLSQP raised {type(exc).__name__}: {exc}", iterations=0, elapsed=elapsed,
                history=history, feas_tol=feas_tol, kkt_tol=kkt_tol, info={"solver": "scipy-SLSQP"},
            )
    elapsed = time.perf_counter() - t0
    mode = int(res.status)
    raw = _MODE_STATUS.get(mode, Status.SOLVER_ERROR)
    z = np.asarray(res.x, dtype=float)
    if not np.all(np.isfinite(z)):
        raw, z = Status.SOLVER_ERROR, z0
    info = {
        "solver": "scipy-SLSQP",
        "scipy_status": mode,
        "scipy_message": str(res.message),
        "scipy_success": bool(res.success),
        "nfev": int(getattr(res, "nfev", 0)),
        "njev": int(getattr(res, "njev", 0)),
        "ftol": ftol,
        "maxiter": maxiter,
    }
    return finalize(
        problem, nlp, z, method="slsqp", raw_status=raw, message=f"SLSQP: {res.message}",
        iterations=int(getattr(res, "nit", len(history))), elapsed=elapsed, history=history,
        feas_tol=feas_tol, kkt_tol=kkt_tol, info=info,
    )
