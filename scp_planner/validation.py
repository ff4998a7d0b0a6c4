"""Validation of :func:`scp_planner.solve` options before any solving starts.

Bad arguments fail here with a ``ValueError`` whose message starts with the
option name; numerical trouble later becomes a result status, never an
exception.  The problem itself is validated by :class:`~scp_planner.model.problem.Problem`.
"""

from __future__ import annotations

from typing import Any

from scp_planner.geometry.guesses import check_guess
from scp_planner.model.budget import check_scp_memory, check_slsqp_memory
from scp_planner.model.fields import (
    MAX_ITERATIONS,
    SLSQP_MAX_ITERATIONS,
    boolean,
    integer_in,
    positive_number,
    slsqp_iteration_cap,
)
from scp_planner.model.fields import short_repr as _short

#: upper bound on iteration caps: a clear limit instead of a run that never ends

_probe_cache: dict[tuple[str, str], str | None] = {}


def check_solver(solver: Any) -> str:
    """Canonical name of an installed CVXPY solver able to take the SCP subproblem.

    Solvers in :data:`scp_planner.scp.subproblem.QP_ONLY_SOLVERS` get the QP form; every
    other solver must accept second-order cones.
    """
    from scp_planner.scp.subproblem import QP_ONLY_SOLVERS, resolve_solver

    name = resolve_solver(solver)
    if name in QP_ONLY_SOLVERS:
        return name
    try:
        from cvxpy.reductions.solvers.defines import SOLVER_MAP_CONIC
    except ImportError:  # pragma: no cover - cvxpy internals moved; let the solve decide
        return name
    cls = SOLVER_MAP_CONIC.get(name)
    supported = {c.__name__ for c in getattr(cls, "SUPPORTED_CONSTRAINTS", [])} if cls is not None else set()
    if "SOC" not in supported:
        raise ValueError(
            f"solver: {name} cannot solve the second-order-cone subproblem "
            f"(use CLARABEL, SCS, or a QP solver such as OSQP)"
        )
    return name


def _probe(solver: str, options: dict) -> str | None:
    """Solve a two-variable problem of the subproblem's class with ``options``.

    Returns the error text when the options (not the solver) are rejected, else ``None``.
    """
    import cvxpy as cp

    from scp_planner.scp.subproblem import QP_ONLY_SOLVERS

    def attempt(opts: dict) -> str | None:
        x = cp.Variable(2)
        t = cp.Variable()
        cons = [x >= 1]
        if solver not in QP_ONLY_SOLVERS:
            cons.append(cp.SOC(t, x))
        try:
            cp.Problem(cp.Minimize(cp.sum_squares(x) + t), cons).solve(solver=solver, **opts)
        except Exception as exc:  # the probe only classifies, every failure is an answer
            return f"{type(exc).__name__}: {exc}"
        return None

    err = attempt(options)
    if err is None or attempt({}) is not None:
        return None  # the options are fine, or the solver itself fails (left to the SCP fallbacks)
    return err


def check_solver_options(solver: str, options: Any) -> None:
    """Raise ``ValueError`` naming ``solver_options`` when ``solver`` rejects ``options``."""
    if options is None:
        return
    if not isinstance(options, dict) or not all(isinstance(k, str) for k in options):
        raise ValueError(f"solver_options: expected a dict of solver settings, got {_short(options)}")
    if not options:
        return
    key = (solver, repr(sorted(options.items())))
    if key not in _probe_cache:
        _probe_cache[key] = _probe(solver, options)
    err = _probe_cache[key]
    if err is not None:
        msg = " ".join(err.split())
        raise ValueError(f"solver_options: rejected by {solver} ({msg[:160]})")


def check_scp_options(problem: Any, options: dict) -> None:
    """Validate the keyword options of :func:`scp_planner.scp.restarts.solve_scp`."""
    check_scp_settings(options)
    check_guess(problem, options.get("guess", "sine"))
    check_scp_memory(problem, options.get("memory_limit"), _qp_polygon(options))


def _qp_polygon(options: dict) -> int | None:
    """The sides of the QP form's speed polygon when the solver takes the QP form, else ``None`` (cones)."""
    from scp_planner.scp.subproblem import QP_ONLY_SOLVERS, resolve_solver

    if resolve_solver(options.get("solver", "CLARABEL")) not in QP_ONLY_SOLVERS:
        return None
    s = options.get("settings")
    return int(s.polygon_sides if s is not None else options.get("polygon_sides", 16))


def check_scp_settings(options: dict) -> None:
    """Validate the solver, solver options and settings of an SCP solve (one robot or a team)."""
    # the SCP stack is imported here: cvxpy costs `import scp_planner` and `scp-planner --help` most of a second
    from scp_planner.scp.loop import SCPSettings
    from scp_planner.scp.restarts import SETTINGS_KEYWORDS

    solver = check_solver(options.get("solver", "CLARABEL"))
    check_solver_options(solver, options.get("solver_options"))
    if "max_iterations" in options:
        integer_in("max_iterations", options["max_iterations"], 1, MAX_ITERATIONS)
    if options.get("trust_radius") is not None:
        positive_number("trust_radius", options["trust_radius"])
    for name in ("penalty", "penalty_max", "feas_tol", "kkt_tol"):
        if name in options:
            positive_number(name, options[name])
    for name in ("polish_kkt", "verbose", "second_order", "fallback", "random_starts", "store_iterates"):
        if name in options:
            boolean(name, options[name])
    if "polygon_sides" in options:
        integer_in("polygon_sides", options["polygon_sides"], 3, 1000)
    s = options.get("settings")
    if s is not None:
        if not isinstance(s, SCPSettings):
            raise ValueError(f"settings: expected an SCPSettings, got {type(s).__name__}")
        both = sorted(set(options) & set(SETTINGS_KEYWORDS))
        if both:  # keywords and settings= would otherwise have to be merged by a silent rule
            raise ValueError(f"{both[0]}: given together with settings=; set "
                             f"settings.{SETTINGS_KEYWORDS[both[0]][0]} instead (or drop settings=)")
        SCPSettings(**{f: getattr(s, f) for f in s.__dataclass_fields__})  # re-validate edited fields
        integer_in("settings.max_iterations", s.max_iterations, 1, MAX_ITERATIONS)
        integer_in("settings.polygon_sides", s.polygon_sides, 3, 1000)
        boolean("settings.polish", s.polish)


def check_slsqp_options(problem: Any, options: dict) -> None:
    """Validate the keyword options of :func:`scp_planner.reference.slsqp.solve_slsqp`."""
    slsqp_iteration_cap(options.get("max_iterations", SLSQP_MAX_ITERATIONS), options.get("maxiter"))
    for name in ("ftol", "feas_tol", "kkt_tol"):
        if name in options:
            positive_number(name, options[name])
    if "verbose" in options:
        boolean("verbose", options["verbose"])
    check_guess(problem, options.get("guess", "sine"))
    check_slsqp_memory(problem, options.get("memory_limit"))  # before scipy's dense work arrays
