"""A team's front door: :func:`solve_multi` dispatches to SCP (:mod:`scp_planner.scp.team_loop`, the one SCP
loop on the stacked model), SLSQP on the stacked program, or the one-robot-at-a-time baseline."""

from __future__ import annotations

import inspect
import time
import warnings
from typing import Any

import numpy as np
from scipy.optimize import minimize

from scp_planner.geometry.guesses import sine_guess
from scp_planner.methods import local_solve
from scp_planner.model.team import MultiProblem
from scp_planner.nlp.team import MultiNLP
from scp_planner.reference.blas import one_blas_thread
from scp_planner.reference.slsqp import MODE4_NOTE, MODE_STATUS
from scp_planner.scp.restarts import solve_scp
from scp_planner.scp.team_loop import MULTI_GUESSES, check_multi_scp_size, multi_guess, solve_multi_scp
from scp_planner.validation import check_solver, integer_in, positive_number
from scp_planner.verify.bounds import team_certificate, upgrade_team_with_waypoint_certificate
from scp_planner.verify.finalize import finalize
from scp_planner.verify.result import Status
from scp_planner.verify.team_result import MultiResult

MULTI_METHODS = ("scp", "slsqp", "independent")


def solve_multi_slsqp(
    problem: MultiProblem,
    *,
    guess: Any = "sine",
    ftol: float = 1e-10,
    maxiter: int = 500,
    feas_tol: float = 1e-8,
    kkt_tol: float = 1e-5,
) -> MultiResult:
    """Reference: scipy SLSQP on the stacked NLP with analytic Jacobians (tolerances as in
    :func:`scp_planner.reference.slsqp.solve_slsqp`)."""
    integer_in("maxiter", maxiter, 1, 10**7)
    maxiter = int(maxiter)
    for name, v in (("ftol", ftol), ("feas_tol", feas_tol), ("kkt_tol", kkt_tol)):
        positive_number(name, v)
    ftol, feas_tol, kkt_tol = float(ftol), float(feas_tol), float(kkt_tol)
    nlp = MultiNLP(problem)
    z0 = problem.pack(multi_guess(problem, guess))
    t0 = time.perf_counter()
    found = team_certificate(problem, nlp)
    if found is not None:  # the same proofs the SCP checks
        return finalize(problem, nlp, z0, method="slsqp", raw_status=Status.INFEASIBLE, message=found[1],
                              iterations=0, elapsed=time.perf_counter() - t0, history=[], feas_tol=feas_tol,
                              kkt_tol=kkt_tol, info={"solver": "scipy-SLSQP", "certificate": found[0]})
    A = nlp.eq_jac().toarray()
    cons = [{"type": "eq", "fun": nlp.eq, "jac": lambda z: A},
            {"type": "ineq", "fun": lambda z: -nlp.ineq(z), "jac": lambda z: -nlp.ineq_jac(z).toarray()}]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            with one_blas_thread():  # reproducible iterates (see scp_planner.reference.blas)
                res = minimize(nlp.objective, z0, jac=nlp.gradient, method="SLSQP", constraints=cons,
                               options={"ftol": ftol, "maxiter": maxiter})
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            return finalize(problem, nlp, z0, method="slsqp", raw_status=Status.SOLVER_ERROR,
                                  message=f"SLSQP raised {type(exc).__name__}: {exc}", iterations=0,
                                  elapsed=time.perf_counter() - t0, history=[], feas_tol=feas_tol,
                                  kkt_tol=kkt_tol, info={"solver": "scipy-SLSQP"})
    mode = int(res.status)
    # mode 4 ("inequality constraints incompatible") is the linearized subproblem at one iterate: a local
    # failure, not a proof, as for one robot (slsqp.MODE_STATUS)
    raw = MODE_STATUS.get(mode, Status.SOLVER_ERROR)
    note = MODE4_NOTE if mode == 4 else ""
    z = np.asarray(res.x, dtype=float)
    if not np.all(np.isfinite(z)):
        raw, z = Status.SOLVER_ERROR, z0
    return upgrade_team_with_waypoint_certificate(problem, finalize(
        problem, nlp, z, method="slsqp", raw_status=raw, message=f"SLSQP: {res.message}{note}",
        iterations=int(getattr(res, "nit", 0)), elapsed=time.perf_counter() - t0, history=[], feas_tol=feas_tol,
        kkt_tol=kkt_tol, info={"solver": "scipy-SLSQP", "scipy_status": mode, "nfev": int(getattr(res, "nfev", 0))}))


def solve_independent(problem: MultiProblem, *, method: str = "scp", guess: Any = "sine", **options: Any) -> MultiResult:
    """Baseline: plan each robot alone (obstacles only), then judge the stacked plan.

    Every robot's own result is in ``info['robots']``.  The status is ``converged``
    only if the combined plan passes the full check -- separation included -- so a
    plan whose robots collide comes back ``not_converged`` with the violated row named.
    """
    t0 = time.perf_counter()
    nlp = MultiNLP(problem)
    probs = problem.robot_problems()
    trajs, per = [], []
    for r, p in enumerate(probs):
        g = guess
        if isinstance(guess, str) and guess == "sine":
            g = sine_guess(p, 3.0)  # each robot alone gets the paper's guess
        elif not isinstance(guess, str):
            g = np.asarray(guess, dtype=float)[r]
        res = local_solve(p, method=method, guess=g, **options)
        trajs.append(res.trajectory)
        per.append({"status": res.status.value, "objective": res.objective, "message": res.message})
    z = problem.pack(np.array(trajs))
    all_ok = all(x["status"] == "converged" for x in per)
    feas_tol = options.get("feas_tol", 1e-9 if method == "scp" else 1e-8)
    kkt_tol = options.get("kkt_tol", 1e-8 if method == "scp" else 1e-5)
    return finalize(
        problem, nlp, z, method=f"independent-{method}",
        raw_status=Status.CONVERGED if all_ok else Status.NOT_CONVERGED,
        message="each robot planned alone" + ("" if all_ok else " (some robot did not converge)"),
        iterations=0, elapsed=time.perf_counter() - t0, history=[], feas_tol=feas_tol, kkt_tol=kkt_tol,
        info={"robots": per})


def solve_multi(problem: MultiProblem, method: str = "scp", **options: Any) -> MultiResult:
    """Solve a multi-robot problem with ``method`` (``'scp'``, ``'slsqp'`` or ``'independent'``).

    Options go to :func:`solve_multi_scp`, :func:`solve_multi_slsqp` or
    :func:`solve_independent`; an unknown option raises ``ValueError``.
    """
    if not isinstance(problem, MultiProblem):
        raise ValueError(f"problem: expected a MultiProblem, got {type(problem).__name__}")
    fns = {"scp": solve_multi_scp, "slsqp": solve_multi_slsqp, "independent": solve_independent}
    if method not in fns:
        raise ValueError(f"method: unknown {method!r} (choose from {', '.join(MULTI_METHODS)})")
    fn = fns[method]
    if method != "independent":
        allowed = set(inspect.signature(fn).parameters) - {"problem"}
    else:  # the options go to each robot's own SCP solve
        allowed = (set(inspect.signature(solve_scp).parameters) - {"problem"}) | {"guess"}
    unknown = set(options) - allowed
    if unknown:
        raise ValueError(f"{sorted(unknown)[0]}: unknown option for method {method!r} "
                         f"(allowed: {', '.join(sorted(allowed))})")
    if method == "scp" and "solver" in options:  # a bad name is an error even when a certificate ends the solve early
        check_solver(options["solver"])
    return fn(problem, **options)


__all__ = ["MULTI_GUESSES", "MULTI_METHODS", "check_multi_scp_size", "multi_guess", "solve_independent", "solve_multi",
           "solve_multi_scp", "solve_multi_slsqp"]
