"""A team's front door: :func:`solve_multi` dispatches to SCP (:mod:`scp_planner.scp.team_loop`, the one SCP
loop on the stacked model), SLSQP on the stacked program, or the one-robot-at-a-time baseline."""

from __future__ import annotations

import inspect
import time
from typing import Any

import numpy as np

from scp_planner.geometry.guesses import sine_guess
from scp_planner.methods import MULTI_METHODS, canonical_method, local_solve
from scp_planner.model.fields import SLSQP_MAX_ITERATIONS, boolean, positive_number, slsqp_iteration_cap
from scp_planner.model.team import MultiProblem
from scp_planner.nlp.team import MultiNLP
from scp_planner.reference.slsqp import slsqp_from, solve_slsqp
from scp_planner.scp.restarts import solve_scp
from scp_planner.scp.team_loop import (
    MULTI_GUESSES,
    TEAM_SETTINGS_KEYWORDS,
    check_multi_scp_size,
    multi_guess,
    solve_multi_scp,
)
from scp_planner.validation import check_scp_settings
from scp_planner.verify.finalize import finalize
from scp_planner.verify.result import Status
from scp_planner.verify.team_result import MultiResult


def solve_multi_slsqp(problem: MultiProblem, *, guess: Any = "sine", **options: Any) -> MultiResult:
    """Reference: :func:`scp_planner.reference.slsqp.solve_slsqp` on the stacked program (``guess`` also
    ``'independent'``: each robot's own SCP plan)."""
    slsqp_iteration_cap(options.get("max_iterations", SLSQP_MAX_ITERATIONS), options.get("maxiter"))
    for name in ("ftol", "feas_tol", "kkt_tol"):
        if name in options:
            positive_number(name, options[name])
    boolean("verbose", options.get("verbose", False))
    if isinstance(guess, str) and guess == "independent":  # the robots' own plans, used as they are
        return slsqp_from(problem, problem.pack(multi_guess(problem, guess)), **options)
    return solve_slsqp(problem, guess=guess, **options)


def solve_independent(problem: MultiProblem, *, method: str = "scp", guess: Any = "sine", **options: Any) -> MultiResult:
    """Baseline: plan each robot alone (obstacles only), then judge the stacked plan.

    Every robot's own result is in ``info['robots']``.  The status is ``converged``
    only if the combined plan passes the full check -- separation included -- so a
    plan whose robots collide comes back ``not_converged`` with the violated row named.
    """
    method = canonical_method(method)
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
    """Solve a multi-robot problem with ``method`` (``'scp'``, ``'slsqp'`` or ``'independent'``, any case).

    Options go to :func:`solve_multi_scp`, :func:`solve_multi_slsqp` or
    :func:`solve_independent`; an unknown option raises ``ValueError``.
    """
    if not isinstance(problem, MultiProblem):
        raise ValueError(f"problem: expected a MultiProblem, got {type(problem).__name__}")
    fns = {"scp": solve_multi_scp, "slsqp": solve_multi_slsqp, "independent": solve_independent}
    method = canonical_method(method, MULTI_METHODS)
    fn = fns[method]
    # the options a method takes: its solver function's keywords (independent: each robot's own SCP solve)
    sig = {"scp": solve_multi_scp, "slsqp": solve_slsqp, "independent": solve_scp}[method]
    allowed = (set(inspect.signature(sig).parameters) - {"problem", "keywords"}) | {"guess"}
    if method == "scp":
        allowed |= set(TEAM_SETTINGS_KEYWORDS)
    unknown = set(options) - allowed
    if unknown:
        raise ValueError(f"{sorted(unknown)[0]}: unknown option for method {method!r} "
                         f"(allowed: {', '.join(sorted(allowed))})")
    if method == "scp":  # bad options are an error even when a certificate ends the solve early
        check_scp_settings(options)
    return fn(problem, **options)


__all__ = ["MULTI_GUESSES", "MULTI_METHODS", "check_multi_scp_size", "multi_guess", "solve_independent", "solve_multi",
           "solve_multi_scp", "solve_multi_slsqp"]
