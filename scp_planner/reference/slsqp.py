"""Reference solve: scipy's SLSQP with analytic derivatives, for one robot or a team."""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.optimize import minimize

from scp_planner.geometry.guesses import initial_guess, team_guess
from scp_planner.model.budget import check_slsqp_memory
from scp_planner.model.fields import SLSQP_MAX_ITERATIONS, slsqp_iteration_cap
from scp_planner.model.problem import Problem
from scp_planner.model.team import MultiProblem
from scp_planner.nlp.program import NLP
from scp_planner.nlp.team import MultiNLP
from scp_planner.progress import report_round
from scp_planner.reference.blas import one_blas_thread
from scp_planner.verify.bounds import (
    certificate_message,
    solver_certificate,
    team_certificate,
    upgrade_team_with_waypoint_certificate,
    upgrade_with_waypoint_certificate,
)
from scp_planner.verify.finalize import finalize
from scp_planner.verify.result import Result, Status

# scipy SLSQP exit modes -> our statuses (anything else is a solver error)
MODE_STATUS = {
    0: Status.CONVERGED,  # provisional: still checked independently
    4: Status.NOT_CONVERGED,  # linearized constraints incompatible at an iterate: a local failure, not a proof
    8: Status.NOT_CONVERGED,  # positive directional derivative in line search
    9: Status.ITERATION_LIMIT,
}
#: the message suffix of mode 4
MODE4_NOTE = " (a local failure of the linearized subproblem, not a proof of infeasibility)"


def solve_slsqp(
    problem: Problem | MultiProblem,
    *,
    guess: Any = "sine",
    ftol: float = 1e-10,
    max_iterations: int = SLSQP_MAX_ITERATIONS,
    maxiter: int | None = None,
    feas_tol: float = 1e-8,
    kkt_tol: float = 1e-5,
    verbose: bool = False,
    memory_limit: float | None = None,
) -> Result:
    """Solve one robot or a team with ``scipy.optimize.minimize(method='SLSQP')`` and analytic Jacobians.

    Parameters
    ----------
    problem : Problem or MultiProblem
    guess : 'sine' | 'straight' | 'shortest' | array
        Initial guess (default: the paper's sine; a team: ``'sine'``, ``'straight'`` or an ``(R, T+1, 2)`` array).
    ftol : float
        SLSQP's own stopping tolerance.
    max_iterations, maxiter : int
        SLSQP's iteration cap (reaching it gives ``iteration_limit``); ``max_iterations`` is the name SCP uses,
        ``maxiter`` scipy's (an alias: both with different values is a ``ValueError``).
    feas_tol, kkt_tol
        The result is ``converged`` only if SLSQP reports success *and* the
        independent check finds max violation <= ``feas_tol`` and KKT residuals
        (estimated multipliers) <= ``kkt_tol``.
    verbose : bool
        Print SLSQP's own iteration output (scipy's ``disp``).
    memory_limit : float, optional
        Bytes SLSQP may use (default: half the machine's available memory); SLSQP is dense, and a problem
        whose estimate (:func:`scp_planner.model.budget.slsqp_bytes`) is above it is refused with a
        ``ValueError`` before anything is allocated.
    """
    maxiter = check_args(slsqp_iteration_cap(max_iterations, maxiter), ftol, feas_tol, kkt_tol, verbose)
    team = isinstance(problem, MultiProblem)
    z0 = problem.pack(team_guess(problem, guess) if team else initial_guess(problem, guess))
    return slsqp_from(problem, z0, ftol=ftol, maxiter=maxiter, feas_tol=feas_tol, kkt_tol=kkt_tol, verbose=verbose,
                      memory_limit=memory_limit)


def slsqp_from(problem: Problem | MultiProblem, z0: np.ndarray, *, ftol: float = 1e-10,
               max_iterations: int = SLSQP_MAX_ITERATIONS, maxiter: int | None = None, feas_tol: float = 1e-8,
               kkt_tol: float = 1e-5, verbose: bool = False, memory_limit: float | None = None) -> Result:
    """:func:`solve_slsqp` from the packed start ``z0``, used as it is."""
    maxiter = check_args(slsqp_iteration_cap(max_iterations, maxiter), ftol, feas_tol, kkt_tol, verbose)
    nlp = MultiNLP(problem) if isinstance(problem, MultiProblem) else NLP(problem)
    # before scipy allocates its dense work arrays (gigabytes at a few thousand steps)
    check_slsqp_memory(problem, memory_limit, sizes=(nlp.n, int(nlp.A_eq.shape[0]), nlp.m))
    history: list[dict] = []
    t0 = time.perf_counter()
    found = _certificate(problem, nlp)
    if found is not None:  # proven infeasible before any iteration (the same certificates SCP uses)
        return finalize(
            problem, nlp, z0, method="slsqp", raw_status=Status.INFEASIBLE, message=found[1],
            iterations=0, elapsed=time.perf_counter() - t0, history=history, feas_tol=feas_tol, kkt_tol=kkt_tol,
            info={"solver": "scipy-SLSQP", "certificate": found[0]},
        )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            with one_blas_thread():  # reproducible iterates (see scp_planner.reference.blas)
                res = minimize(nlp.objective, z0, jac=nlp.gradient, method="SLSQP", constraints=_constraints(nlp),
                               callback=_recorder(nlp, history, t0),
                               options={"ftol": ftol, "maxiter": maxiter, "disp": verbose})
        except Exception as exc:  # any failure inside scipy's routine is a solver fault, never a crash
            return _raised(problem, nlp, z0, exc, t0, history, feas_tol, kkt_tol)
    elapsed = time.perf_counter() - t0
    return _judged(problem, nlp, z0, res, elapsed, history, ftol=ftol, maxiter=maxiter, feas_tol=feas_tol,
                   kkt_tol=kkt_tol)


def _certificate(problem: Problem | MultiProblem, nlp: Any) -> tuple[dict, str] | None:
    """A proof of infeasibility found before iterating, with its message."""
    if isinstance(problem, MultiProblem):
        return team_certificate(problem, nlp)
    cert = solver_certificate(problem)
    return None if cert is None else (cert, certificate_message(cert))


def check_args(maxiter: Any, ftol: Any, feas_tol: Any, kkt_tol: Any, verbose: Any) -> int:
    """The options checked (``ValueError`` naming the bad one); returns ``maxiter`` as an int."""
    if isinstance(maxiter, bool) or not isinstance(maxiter, (int, np.integer)) or not 1 <= maxiter <= 10**7:
        raise ValueError(f"maxiter: must be an integer in [1, 10000000], got {maxiter!r}")
    maxiter = int(maxiter)
    for name, v in (("ftol", ftol), ("feas_tol", feas_tol), ("kkt_tol", kkt_tol)):
        if isinstance(v, bool) or not (isinstance(v, (int, float, np.integer, np.floating)) and np.isfinite(v) and v > 0):
            raise ValueError(f"{name}: must be a positive number, got {v!r}")
    if not isinstance(verbose, (bool, np.bool_)):
        raise ValueError(f"verbose: must be True or False, got {verbose!r}")
    return maxiter


def _recorder(nlp: NLP, history: list[dict], t0: float) -> Callable[[np.ndarray], None]:
    """SLSQP's callback: one history entry per iteration."""

    def record(zk: np.ndarray) -> None:
        g = nlp.ineq(zk)
        rec = {
            "iteration": len(history) + 1,
            "objective": nlp.objective(zk),
            "max_violation": float(max(np.max(g, initial=0.0), np.max(np.abs(nlp.eq(zk))))),
            "wall_time_s": time.perf_counter() - t0,
        }
        history.append(rec)
        report_round(rec["iteration"], rec["objective"], rec["max_violation"], step="iteration", value="objective")

    return record


def _constraints(nlp: NLP) -> list[dict]:
    """The NLP's rows in scipy's form (``ineq`` means ``>= 0`` there, so the signs flip)."""
    cons = [
        {"type": "eq", "fun": nlp.eq, "jac": lambda z: nlp.eq_jac().toarray()},
    ]
    if nlp.m:
        cons.append({"type": "ineq", "fun": lambda z: -nlp.ineq(z), "jac": lambda z: -nlp.ineq_jac(z).toarray()})
    return cons


def _raised(problem: Problem, nlp: NLP, z0: np.ndarray, exc: Exception, t0: float, history: list[dict],
            feas_tol: float, kkt_tol: float) -> Result:
    """The initial guess as ``solver_error`` when scipy's routine raised."""
    elapsed = time.perf_counter() - t0
    history.append({"iteration": len(history) + 1,
                    "event": f"SLSQP raised {type(exc).__name__}; reporting the initial guess as solver_error"})
    return finalize(
        problem, nlp, z0, method="slsqp", raw_status=Status.SOLVER_ERROR,
        message=f"SLSQP raised {type(exc).__name__}: {exc}", iterations=0, elapsed=elapsed,
        history=history, feas_tol=feas_tol, kkt_tol=kkt_tol, info={"solver": "scipy-SLSQP"},
    )


def _judged(problem: Problem, nlp: NLP, z0: np.ndarray, res: Any, elapsed: float, history: list[dict], *,
            ftol: float, maxiter: int, feas_tol: float, kkt_tol: float) -> Result:
    """SLSQP's answer judged independently (exit mode to status, a non-finite point to ``solver_error``), then
    certified infeasible by a waypoint's reach when it did not converge."""
    try:
        mode = int(res.status)
    except (TypeError, ValueError, AttributeError):
        mode = -1
    raw = MODE_STATUS.get(mode, Status.SOLVER_ERROR)
    note = MODE4_NOTE if mode == 4 else ""
    try:
        z = np.asarray(res.x, dtype=float).reshape(z0.shape)
    except (TypeError, ValueError, AttributeError):
        z = np.full_like(z0, np.nan)
    if not np.all(np.isfinite(z)):
        history.append({"iteration": len(history) + 1, "event": "SLSQP returned a non-finite point; "
                        "reporting the initial guess as solver_error"})
        raw, z = Status.SOLVER_ERROR, z0
    info = {
        "solver": "scipy-SLSQP",
        "scipy_status": mode,
        "scipy_message": str(getattr(res, "message", "")),
        "scipy_success": bool(getattr(res, "success", False)),
        "nfev": _int_or(getattr(res, "nfev", 0)),
        "njev": _int_or(getattr(res, "njev", 0)),
        "ftol": ftol,
        "maxiter": maxiter,
    }
    upgrade = (upgrade_team_with_waypoint_certificate if isinstance(problem, MultiProblem)
               else upgrade_with_waypoint_certificate)
    return upgrade(problem, finalize(
        problem, nlp, z, method="slsqp", raw_status=raw, message=f"SLSQP: {info['scipy_message']}{note}",
        iterations=_int_or(getattr(res, "nit", len(history)), len(history)), elapsed=elapsed, history=history,
        feas_tol=feas_tol, kkt_tol=kkt_tol, info=info,
    ))


def _int_or(value: Any, default: int = 0) -> int:
    """``int(value)``, or ``default`` when scipy returned something that is not a count."""
    try:
        return int(value)
    except (TypeError, ValueError, OverflowError):
        return default
