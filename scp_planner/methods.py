"""The local methods behind :func:`scp_planner.solve`: one validated dispatch, used by the global search too."""

from __future__ import annotations

import inspect
from typing import Any

from scp_planner.model.fields import short_repr
from scp_planner.model.problem import Problem
from scp_planner.validation import check_scp_options, check_slsqp_options
from scp_planner.verify.result import Result

METHODS = ("scp", "slsqp")
#: a team's methods (``'independent'``: each robot alone, then checked together)
MULTI_METHODS = ("scp", "slsqp", "independent")


def canonical_method(method: Any, choices: tuple[str, ...] = METHODS) -> str:
    """``method`` as its canonical lower-case name (``'SLSQP'`` is ``'slsqp'``, as ``solver='clarabel'`` is
    ``'CLARABEL'``), or ``ValueError`` naming the field."""
    name = method.lower() if isinstance(method, str) else None
    if name not in choices:
        raise ValueError(f"method: unknown {short_repr(method)} (choose from {', '.join(choices)})")
    return name


def method_function(method: str):
    """The local solver function of ``method`` (``'scp'`` or ``'slsqp'``, any case), or ``ValueError`` naming
    the field."""
    # imported here: cvxpy and scipy.optimize take most of a second, which `import scp_planner` and
    # `scp-planner --help` need not pay
    method = canonical_method(method)
    if method == "slsqp":
        from scp_planner.reference.slsqp import solve_slsqp

        return solve_slsqp
    from scp_planner.scp.restarts import solve_scp

    return solve_scp


def method_options(method: str) -> set[str]:
    """The options ``method``'s solver function takes (its keyword parameters)."""
    return set(inspect.signature(method_function(method)).parameters) - {"problem"}


def check_problem_and_method(problem: Any, method: Any) -> None:
    """``ValueError`` naming the field unless ``problem`` is a :class:`Problem` and ``method`` a method's name."""
    if not isinstance(problem, Problem):
        raise ValueError(f"problem: expected a Problem, got {type(problem).__name__}")
    canonical_method(method)


def local_solve(problem: Problem, method: str = "scp", **options: Any) -> Result:
    """One local solve with ``method`` (any case); every option is checked before any solving starts."""
    check_problem_and_method(problem, method)
    method = canonical_method(method)
    fn = method_function(method)
    allowed = method_options(method)
    unknown = set(options) - allowed
    if unknown:
        raise ValueError(f"{sorted(unknown)[0]}: unknown option for method {method!r} (allowed: {', '.join(sorted(allowed))})")
    (check_scp_options if method == "scp" else check_slsqp_options)(problem, options)
    return fn(problem, **options)
