"""The one entry point: :func:`solve`."""

from __future__ import annotations

from typing import Any

import numpy as np

from scp_planner.model.problem import Problem
from scp_planner.verify.result import Result

METHODS = ("scp", "slsqp")


def method_function(method: str):
    """The local solver function of ``method`` (``'scp'`` or ``'slsqp'``), or ``ValueError`` naming the field."""
    if method == "slsqp":
        from scp_planner.reference.slsqp import solve_slsqp as fn
    elif method == "scp":
        from scp_planner.scp.loop import solve_scp as fn
    else:
        raise ValueError(f"method: unknown {method!r} (choose from {', '.join(METHODS)})")
    return fn


def method_options(method: str) -> set[str]:
    """The options ``method``'s solver function takes (its keyword parameters)."""
    import inspect

    return set(inspect.signature(method_function(method)).parameters) - {"problem"}


def solve(problem: Problem, method: str = "scp", **options: Any) -> Result:
    """Solve ``problem`` with ``method`` (``'scp'`` or ``'slsqp'``).

    ``global_search=True`` runs :func:`scp_planner.search.global_search.global_solve` (its own
    options ``max_classes``, ``workers``, ``max_pops``, ``extra_guesses``, ``refine``;
    ``guess`` is not allowed there).
    Options are passed to the method (see :func:`scp_planner.scp.loop.solve_scp` and
    :func:`scp_planner.reference.slsqp.solve_slsqp`); an unknown option raises ``ValueError``.

    Returns
    -------
    Result
        Always a result, never an exception for numerical trouble: its ``status``
        says whether it converged (and to what tolerance), is infeasible, hit the
        iteration limit, or failed.
    """
    if not isinstance(problem, Problem):
        raise ValueError(f"problem: expected a Problem, got {type(problem).__name__}")
    if not isinstance(method, str):
        raise ValueError(f"method: expected a name ({', '.join(METHODS)}), got {type(method).__name__}")
    global_search = options.pop("global_search", False)
    if not isinstance(global_search, (bool, np.bool_)):  # numpy's bool too, as for every other boolean option
        raise ValueError(f"global_search: expected True or False, got {global_search!r}")
    global_search = bool(global_search)
    if global_search:  # homotopy-class global search (issue 5)
        from scp_planner.search.global_search import global_solve

        return global_solve(problem, method=method, **options)
    fn = method_function(method)
    allowed = method_options(method)
    unknown = set(options) - allowed
    if unknown:
        raise ValueError(f"{sorted(unknown)[0]}: unknown option for method {method!r} (allowed: {', '.join(sorted(allowed))})")
    from scp_planner.validation import check_scp_options, check_slsqp_options

    (check_scp_options if method == "scp" else check_slsqp_options)(problem, options)
    return fn(problem, **options)
