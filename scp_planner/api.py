"""The one entry point: :func:`solve`."""

from __future__ import annotations

from typing import Any

import numpy as np

from scp_planner.methods import METHODS, check_problem_and_method, local_solve
from scp_planner.model.problem import Problem
from scp_planner.verify.result import Result


def solve(problem: Problem, method: str = "scp", **options: Any) -> Result:
    """Solve ``problem`` with ``method`` (``'scp'`` or ``'slsqp'``).

    ``global_search=True`` runs :func:`scp_planner.search.global_search.global_solve` (its own
    options ``max_classes``, ``workers``, ``max_pops``, ``extra_guesses``, ``refine``;
    ``guess`` is not allowed there).
    Options are passed to the method (see :func:`scp_planner.scp.restarts.solve_scp` and
    :func:`scp_planner.reference.slsqp.solve_slsqp`); an unknown option raises ``ValueError``.

    Returns
    -------
    Result
        Always a result, never an exception for numerical trouble: its ``status``
        says whether it converged (and to what tolerance), is infeasible, hit the
        iteration limit, or failed.
    """
    check_problem_and_method(problem, method)
    global_search = options.pop("global_search", False)
    if not isinstance(global_search, (bool, np.bool_)):  # numpy's bool too, as for every other boolean option
        raise ValueError(f"global_search: expected True or False, got {global_search!r}")
    if global_search:  # homotopy-class global search
        # imported here: the search pulls in the whole SCP stack (cvxpy), which `import scp_planner` need not pay
        from scp_planner.search.global_search import global_solve

        return global_solve(problem, method=method, **options)
    return local_solve(problem, method, **options)


__all__ = ["METHODS", "solve"]
