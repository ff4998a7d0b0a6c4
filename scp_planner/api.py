"""The one entry point: :func:`solve`."""

from __future__ import annotations

from typing import Any

import numpy as np

from scp_planner.methods import METHODS, MULTI_METHODS, canonical_method, check_problem_and_method, local_solve
from scp_planner.model.problem import Problem
from scp_planner.model.team import MultiProblem
from scp_planner.verify.result import Result


class _MethodDefault:
    """The default of an option of :func:`solve`: the chosen method's own (they differ, e.g. ``feas_tol``)."""

    def __repr__(self) -> str:
        return "<method default>"


#: an option of :func:`solve` left out: the method's own default applies
DEFAULT: Any = _MethodDefault()


def solve(
    problem: Problem | MultiProblem, method: str = "scp", *,
    # both methods
    guess: Any = DEFAULT, feas_tol: float = DEFAULT, kkt_tol: float = DEFAULT, max_iterations: int = DEFAULT,
    verbose: bool = DEFAULT, memory_limit: float | None = DEFAULT,
    # SCP
    solver: str = DEFAULT, solver_options: dict | None = DEFAULT, trust_radius: float | None = DEFAULT,
    penalty: float = DEFAULT, penalty_max: float = DEFAULT, polish_kkt: bool = DEFAULT, second_order: bool = DEFAULT,
    polygon_sides: int = DEFAULT, fallback: bool = DEFAULT, random_starts: bool = DEFAULT,
    store_iterates: bool = DEFAULT, settings: Any = DEFAULT,
    # SLSQP
    ftol: float = DEFAULT, maxiter: int = DEFAULT,
    # global search
    global_search: bool = False, max_classes: int | None = DEFAULT, workers: int = DEFAULT, max_pops: int = DEFAULT,
    extra_guesses: bool = DEFAULT, refine: bool = DEFAULT,
    **options: Any,
) -> Result:
    """Solve ``problem`` -- one robot (:class:`~scp_planner.model.problem.Problem`) or a team
    (:class:`~scp_planner.model.team.MultiProblem`) -- with ``method``.

    Parameters
    ----------
    problem : Problem or MultiProblem
    method : {'scp', 'slsqp'}; a team also ``'independent'`` (each robot alone, then checked together)
        ``'scp'``: sequential convex programming with the independent KKT certificate; ``'slsqp'``: scipy's
        SLSQP, the paper's reference.  Any case (``'SLSQP'``), as for ``solver``.
    options
        Keyword-only.  An option left out takes the method's own default (in parentheses below).  Every option
        is checked before solving; one the method does not take, or an unknown one, is a ``ValueError``
        naming it.

        Both methods: ``guess`` (``'sine'`` default, ``'straight'``, ``'shortest'``, or an array of waypoints,
        metres), ``feas_tol``, ``kkt_tol`` (what ``converged`` requires; scp 1e-9 and 1e-8, slsqp 1e-8 and
        1e-5), ``max_iterations`` (the iteration cap: SCP rounds, 100; SLSQP iterations, 500), ``verbose``,
        ``memory_limit`` (bytes; default half the available memory: a solve estimated above it is refused with
        a ``ValueError`` before solving).

        ``'scp'`` (:func:`scp_planner.scp.restarts.solve_scp`): ``solver`` (``'CLARABEL'`` default, ``'OSQP'``,
        another installed CVXPY solver, any case), ``solver_options``, ``trust_radius`` (metres), ``penalty``,
        ``penalty_max``, ``polish_kkt`` (True), ``second_order`` (True), ``polygon_sides`` (16, OSQP's speed
        polygon), ``fallback`` (True: the restart chain after an uncertified run), ``random_starts`` (True),
        ``store_iterates`` (False), ``settings`` (an :class:`~scp_planner.scp.loop.SCPSettings` instead of the
        settings keywords: both at once is a ``ValueError``).

        ``'slsqp'`` (:func:`scp_planner.reference.slsqp.solve_slsqp`): ``ftol`` (1e-10), ``maxiter`` (scipy's name
        for ``max_iterations``; both with different values is a ``ValueError``).

        ``global_search=True`` (one robot): the homotopy-class search
        (:func:`scp_planner.search.global_search.global_solve`), with ``max_classes``, ``workers``,
        ``max_pops``, ``extra_guesses``, ``refine`` and the method's options except ``guess``.

    Returns
    -------
    Result (a team: MultiResult)
        Always a result, never an exception for numerical trouble: its ``status`` says whether it converged
        (and to what tolerance), is infeasible (certified, or locally), hit the iteration limit, or failed.
        scipy's names work too: ``x``, ``fun``, ``nit``, ``success``, ``message``.
    """
    given = {k: v for k, v in locals().items() if k in OPTION_NAMES and v is not DEFAULT}
    options = {**given, **options}
    if isinstance(problem, MultiProblem):  # a team: one SCP loop over the stacked robots
        return _solve_team(problem, canonical_method(method, MULTI_METHODS), options)
    check_problem_and_method(problem, method)
    method = canonical_method(method)
    if _global_flag(options.pop("global_search", False)):  # homotopy-class global search
        # imported here: the search pulls in the whole SCP stack (cvxpy), which `import scp_planner` need not pay
        from scp_planner.search.global_search import global_solve

        return global_solve(problem, method=method, **options)
    return local_solve(problem, method, **options)


#: the options :func:`solve` names in its signature (every method's and the global search's)
OPTION_NAMES = frozenset(
    ("guess feas_tol kkt_tol max_iterations verbose memory_limit solver solver_options trust_radius penalty penalty_max "
     "polish_kkt second_order polygon_sides fallback random_starts store_iterates settings ftol maxiter "
     "global_search max_classes workers max_pops extra_guesses refine").split())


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
