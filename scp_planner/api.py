"""The one entry point: :func:`solve`."""

from __future__ import annotations

from typing import Any

import numpy as np

from scp_planner.methods import METHODS, check_problem_and_method, local_solve
from scp_planner.model.problem import Problem
from scp_planner.model.team import MultiProblem
from scp_planner.verify.result import Result


def solve(problem: Problem | MultiProblem, method: str = "scp", **options: Any) -> Result:
    """Solve ``problem`` -- one robot (:class:`~scp_planner.model.problem.Problem`) or a team
    (:class:`~scp_planner.model.team.MultiProblem`) -- with ``method``.

    Parameters
    ----------
    problem : Problem or MultiProblem
    method : {'scp', 'slsqp'}; a team also ``'independent'`` (each robot alone, then checked together)
        ``'scp'``: sequential convex programming with the independent KKT certificate; ``'slsqp'``: scipy's
        SLSQP, the paper's reference.
    **options
        Every option is checked before solving; an unknown one is a ``ValueError`` naming it.

        Both methods: ``guess`` (``'sine'`` default, ``'straight'``, ``'shortest'``, or an array of waypoints),
        ``feas_tol``, ``kkt_tol`` (what ``converged`` requires), ``verbose``, ``memory_limit`` (bytes; default half
        the available memory: a solve estimated above it is refused with a ``ValueError`` before solving).

        ``'scp'`` (:func:`scp_planner.scp.restarts.solve_scp`): ``solver`` (``'CLARABEL'`` default, ``'OSQP'``,
        another installed CVXPY solver), ``solver_options``, ``max_iterations`` (100), ``trust_radius``, ``penalty``,
        ``penalty_max``, ``polish_kkt`` (True), ``second_order`` (True), ``polygon_sides`` (16, OSQP's speed
        polygon), ``fallback`` (True: the restart chain after an uncertified run), ``random_starts`` (True),
        ``store_iterates`` (False), ``settings`` (an :class:`~scp_planner.scp.loop.SCPSettings` instead of the
        settings keywords: both at once is a ``ValueError``).

        ``'slsqp'`` (:func:`scp_planner.reference.slsqp.solve_slsqp`): ``ftol`` (1e-10), ``maxiter`` (500).

        ``global_search=True`` (one robot): the homotopy-class search
        (:func:`scp_planner.search.global_search.global_solve`), with ``max_classes``, ``workers``,
        ``max_pops``, ``extra_guesses``, ``refine`` and the method's options except ``guess``.

    Returns
    -------
    Result (a team: MultiResult)
        Always a result, never an exception for numerical trouble: its ``status`` says whether it converged
        (and to what tolerance), is infeasible (certified, or locally), hit the iteration limit, or failed.
    """
    if isinstance(problem, MultiProblem):  # a team: one SCP loop over the stacked robots
        return _solve_team(problem, method, options)
    check_problem_and_method(problem, method)
    if _global_flag(options.pop("global_search", False)):  # homotopy-class global search
        # imported here: the search pulls in the whole SCP stack (cvxpy), which `import scp_planner` need not pay
        from scp_planner.search.global_search import global_solve

        return global_solve(problem, method=method, **options)
    return local_solve(problem, method, **options)


def _global_flag(value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):  # numpy's bool too, as for every other boolean option
        raise ValueError(f"global_search: expected True or False, got {value!r}")
    return bool(value)


def _solve_team(problem: MultiProblem, method: str, options: dict) -> Any:
    if _global_flag(options.pop("global_search", False)):
        raise ValueError("global_search: not available for a team yet (solve each robot's problem globally, or "
                         "solve the team locally)")
    # imported here, like the global search: the team stack pulls in cvxpy
    from scp_planner.teams import solve_multi

    return solve_multi(problem, method=method, **options)


__all__ = ["METHODS", "solve"]
