"""Restarts as data: when a run from a named guess ends uncertified, further starts are tried in order.

A :class:`Start` names itself (its key in ``result.info``), says when it applies, and makes its guesses
(:meth:`Start.prepare`).  :func:`run_chain` runs a chain of starts -- :data:`STARTS` for one robot
(:func:`solve_from`), the team's in :mod:`scp_planner.scp.team_loop`: every start's runs are counted in the
returned result's times, the better result wins (:func:`rank`), and each start that ran leaves a note.  The
global search reads the same starts' guesses as candidates (:func:`late_start_guesses`).
Why each start exists, with the scenes that found it: ``docs/design_notes.md``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from scp_planner.geometry.guesses import shortest_path_guess, straight_guess
from scp_planner.model.budget import slsqp_fits
from scp_planner.model.problem import Collision, Problem
from scp_planner.reference.slsqp import solve_slsqp
from scp_planner.scp import loop
from scp_planner.verify.bounds import upgrade_with_waypoint_certificate
from scp_planner.verify.result import Result, Status

#: the notes of the restarts (in the order they run), carried to a later restart's result when it is returned
RESTART_NOTES = ("fallback", "straight_start", "sampled_start", "random_starts", "slsqp_start")
#: per-run numbers in ``result.info`` that a returned result sums over every run of its restart chain
RUN_SUM_KEYS = ("model_build_time_s", "solver_time_s", "cvxpy_wall_time_s", "subproblem_wall_time_s", "rounds_all_runs")

#: points per segment of the sampled relaxation whose solution restarts an uncertified continuous-mode run
SAMPLED_START_POINTS = 8
#: seeded random starts tried, in order (the first that converges wins), on small problems with Clarabel only:
#: at most RANDOM_START_MAX_SIZE steps x obstacles and RANDOM_START_MAX_STEPS steps (each is a whole SCP run)
RANDOM_STARTS = 4
RANDOM_START_MAX_SIZE = 500
RANDOM_START_MAX_STEPS = 50
#: the random starts' waypoint perturbation, as a fraction of max(|goal - start|, largest radius)
RANDOM_START_SPREAD = 0.25
#: the SLSQP start runs only where SLSQP's dense work per iteration (rows x variables^2) is at most this, T <= 50
SLSQP_START_MAX_WORK = 5e7
SLSQP_START_MAX_STEPS = 50


def worth_a_restart(res: Result) -> bool:
    """An uncertified ending that another start might fix (a certificate of infeasibility is final)."""
    if res.status in (Status.NOT_CONVERGED, Status.ITERATION_LIMIT):
        return True
    return res.status == Status.INFEASIBLE and "certificate" not in res.info


def rank(res: Result) -> tuple:
    """Order results: converged first (lower objective first), then everything else as it was."""
    return (0, res.objective) if res.status == Status.CONVERGED else (1, 0.0)


def count_runs(res: Result, runs) -> None:
    """Add the time of ``runs`` (results not returned) to ``res``: ``solve_time`` and :data:`RUN_SUM_KEYS`."""
    for r in runs:
        res.solve_time += r.solve_time
        for k in RUN_SUM_KEYS:
            if k in res.info and k in r.info:
                res.info[k] = res.info[k] + r.info[k]


def better_of(first: Result, second: Result, key: str, note: dict, why: str, extra=()) -> Result:
    """The better of an earlier result and a restart's, with the restart's ``note`` under ``info[key]``, the
    earlier notes kept, ``why`` appended to the message when the restart wins, and every run's time counted
    (``extra``: runs that produced neither result)."""
    better = second if rank(second) < rank(first) else first
    better.info[key] = note
    if better is second:
        better.message = f"{second.message} ({why})"
        for k in RESTART_NOTES:
            if k in first.info and k not in better.info:
                better.info[k] = first.info[k]
    count_runs(better, [first if better is second else second, *extra])
    return better


def random_starts_affordable(problem: Problem, solver: str = "CLARABEL") -> bool:
    """Whether the random starts run for ``problem`` (see :data:`RANDOM_START_MAX_SIZE`)."""
    return (2 <= problem.steps <= RANDOM_START_MAX_STEPS and str(solver).upper() == "CLARABEL"
            and problem.steps * max(1, len(problem.obstacles)) <= RANDOM_START_MAX_SIZE)


def random_start_guess(problem: Problem, seed: int) -> np.ndarray:
    """The straight line with every interior waypoint moved by a seeded normal perturbation of standard
    deviation ``RANDOM_START_SPREAD * max(|goal - start|, largest radius)``."""
    G = straight_guess(problem)
    dist = float(np.hypot(problem.goal[0] - problem.start[0], problem.goal[1] - problem.start[1]))
    spread = RANDOM_START_SPREAD * max([dist] + [o.radius for o in problem.obstacles])
    G[1:-1] += np.random.default_rng(seed).normal(0.0, spread, G[1:-1].shape)
    return G


def slsqp_start_affordable(problem: Problem) -> bool:
    """Whether the SLSQP start runs for ``problem`` (see :data:`SLSQP_START_MAX_WORK`; and SLSQP's dense work
    arrays fit the memory budget, :func:`scp_planner.model.budget.slsqp_fits`)."""
    T = problem.steps
    rows = T + problem.keepout_rows_bound
    return (2 <= T <= SLSQP_START_MAX_STEPS and rows * (2.0 * (T + 1)) ** 2 <= SLSQP_START_MAX_WORK
            and slsqp_fits(problem))


def slsqp_start(problem: Problem) -> Result:
    """SLSQP from the sine guess (the reference method), the source of the last start's guess."""
    return solve_slsqp(problem, guess="sine")


def sampled_relaxation(problem: Problem) -> Problem:
    """``problem`` checked at :data:`SAMPLED_START_POINTS` points per segment (a relaxation of continuous mode)."""
    return replace(problem, collision=Collision("sampled", SAMPLED_START_POINTS, problem.collision.margin))


@dataclass
class Chain:
    """What every start of one chain reads: the problem, the SCP settings and run options, the first guess, and
    ``run(guess, solver_fallbacks)``, one SCP run from a guess (one robot's by default)."""

    problem: Any
    settings: Any
    kwargs: dict
    first_guess: Any
    random_starts: bool
    run: Callable[[Any, bool], Result] | None = None

    def __post_init__(self) -> None:
        if self.run is None:
            self.run = lambda g, fb: loop.run_scp(self.problem, g, self.settings, **self.kwargs, solver_fallbacks=fb)


@dataclass
class Plan:
    """A start's guesses (tried in order until one converges), the note they share, and the runs made to
    produce them (counted in the time); ``skip``: the note left on the earlier result when nothing runs."""

    guesses: list[tuple[Any, str]] = field(default_factory=list)  # (guess, why the winner is said to come from it)
    note: dict = field(default_factory=dict)
    runs: list[Result] = field(default_factory=list)
    solver_fallbacks: bool = True
    skip: dict | None = None
    until_converged: bool = False  # several guesses: the first that converges wins, none -> "none converged"


def before(first: Result) -> str:
    """How a restart's message names what came before it."""
    return "the earlier starts" if any(k in first.info for k in RESTART_NOTES) else "the first run"


def first_note(first: Result) -> dict:
    """What every restart's note says of the result it tries to beat."""
    return {"first_status": first.status.value, "first_message": first.message}


def _plan_shortest(c: Chain, first: Result) -> Plan | None:
    g = shortest_path_guess(c.problem)
    if g is None:
        return None
    why = (f"from the shortest-path guess: the {c.first_guess} guess ended {first.status.value} "
           f"after {first.iterations} rounds")
    return Plan([(g, why)], {"first_guess": c.first_guess, **first_note(first), "first_iterations": first.iterations,
                             "first_objective": first.objective, "guess": "shortest collision-free path"})


def _plan_straight(c: Chain, first: Result) -> Plan:
    before = "the earlier starts" if "fallback" in first.info else "the first start"
    return Plan([(straight_guess(c.problem), f"from the straight line: {before} ended {first.status.value}")],
                {"guess": "straight line", **first_note(first)})


def _plan_sampled(c: Chain, first: Result) -> Plan:
    # the relaxation gets its own restart chain, but no random starts: those run once, on the problem itself
    start = solve_from(sampled_relaxation(c.problem), "sine", c.settings, c.kwargs, True, False)
    note = {"relaxation": f"sampled, {SAMPLED_START_POINTS} points per segment",
            "relaxation_status": start.status.value, **first_note(first)}
    if start.status != Status.CONVERGED:
        return Plan(note=note, runs=[start], skip=dict(note, status="not run (the relaxation did not converge)"))
    why = f"from the solution of the sampled relaxation: {before(first)} ended {first.status.value}"
    return Plan([(start.trajectory, why)], note, runs=[start])


def _plan_random(c: Chain, first: Result) -> Plan:
    why = "from seeded random start {seed}, a perturbed straight line: " + f"{before(first)} ended {first.status.value}"
    guesses = [(random_start_guess(c.problem, s), why.format(seed=s)) for s in range(RANDOM_STARTS)]
    return Plan(guesses, {"tried": [], **first_note(first)}, solver_fallbacks=False, until_converged=True)


def _plan_slsqp(c: Chain, first: Result) -> Plan:
    ref = slsqp_start(c.problem)
    note = {"slsqp_status": ref.status.value, "slsqp_iterations": ref.iterations, **first_note(first)}
    if not np.all(np.isfinite(ref.trajectory)):
        return Plan(note=note, runs=[ref], skip=dict(note, status="not run (SLSQP's point is not finite)"))
    why = (f"from SLSQP's point (SLSQP from the sine ended {ref.status.value}): {before(first)} ended "
           f"{first.status.value}")
    return Plan([(ref.trajectory, why)], note, runs=[ref], solver_fallbacks=False)


@dataclass(frozen=True)
class Start:
    """One restart: its ``name`` (key in ``result.info``), when it ``applies`` and how it makes its guesses."""

    name: str
    applies: Callable[[Chain, Result], bool]
    prepare: Callable[[Chain, Result], Plan | None]


def _solver(c: Chain) -> str:
    return c.kwargs.get("solver", "CLARABEL")


#: the chain of one robot's SCP solve from a named guess, in order
STARTS = (
    Start("fallback", lambda c, r: worth_a_restart(r), _plan_shortest),
    Start("straight_start", lambda c, r: c.first_guess != "straight" and worth_a_restart(r), _plan_straight),
    Start("sampled_start", lambda c, r: c.problem.collision.mode == "continuous" and worth_a_restart(r), _plan_sampled),
    Start("random_starts", lambda c, r: (c.random_starts and worth_a_restart(r)
                                         and random_starts_affordable(c.problem, _solver(c))), _plan_random),
    # only a claim of local infeasibility is put to the other method: an iteration limit (often the caller's own
    # cap) or an inaccurate stall stays what it is
    Start("slsqp_start", lambda c, r: (c.random_starts and r.status == Status.INFEASIBLE and worth_a_restart(r)
                                       and slsqp_start_affordable(c.problem)), _plan_slsqp),
)


def _run_start(c: Chain, start: Start, first: Result) -> Result:
    """Run one start's plan against ``first``; the better result, with the start's note."""
    t0 = time.perf_counter()
    plan = start.prepare(c, first)
    if plan is None:
        return first
    if plan.skip is not None:
        first.info[start.name] = dict(plan.skip, time_s=time.perf_counter() - t0)
        count_runs(first, plan.runs)
        return first
    failed: list[Result] = []
    for guess, why in plan.guesses:
        res = c.run(guess, plan.solver_fallbacks)
        if plan.until_converged:
            plan.note["tried"].append({"seed": len(failed), "status": res.status.value, "iterations": res.iterations})
        if res.status == Status.CONVERGED or not plan.until_converged:
            note = dict(plan.note, status=res.status.value, time_s=time.perf_counter() - t0)
            return better_of(first, res, start.name, note, why, extra=[*plan.runs, *failed])
        failed.append(res)
    first.info[start.name] = {"tried": plan.note["tried"], "status": "none converged", "time_s": time.perf_counter() - t0}
    count_runs(first, failed)
    return first


def solve_from(problem: Problem, guess: Any, settings: Any, kwargs: dict, fallback: bool,
               random_starts: bool = True) -> Result:
    """The run from ``guess`` and, with ``fallback`` and a named guess, the restart chain :data:`STARTS`."""
    res = loop.run_scp(problem, guess, settings, **kwargs)
    # a run that did not converge: is some waypoint provably without a place?  (cheap next to the restarts it spares)
    res = upgrade_with_waypoint_certificate(problem, res)
    named = guess is None or (isinstance(guess, str) and guess != "shortest")  # 'shortest' is the fallback's own start
    if not (fallback and named):
        return res
    return run_chain(Chain(problem, settings, kwargs, "sine" if guess is None else guess, random_starts), res, STARTS)


def run_chain(chain: Chain, res: Result, starts) -> Result:
    """Each of ``starts`` that applies to the result so far, in order, against ``res``; the best result."""
    for start in starts:
        if start.applies(chain, res):
            res = _run_start(chain, start, res)
    return res


def late_start_guesses(problem: Problem, method: str, options: dict, solve_relaxed: Callable[[Problem], Result],
                       locally_infeasible: Callable[[], bool]) -> Iterator[tuple[str, np.ndarray, str]]:
    """The chain's last starts as candidates of the global search: ``(source, guess, note)``, each made only
    when needed; ``solve_relaxed`` solves the sampled relaxation in continuous mode, and the SLSQP start only
    follows a claim of local infeasibility (``locally_infeasible()``), as in :data:`STARTS`."""
    if options.get("fallback", True) is False:  # solve() would run no restarts either
        return
    if problem.collision.mode == "continuous":
        rel = solve_relaxed(sampled_relaxation(problem))
        if rel.status == Status.CONVERGED:
            yield ("sampled relaxation", rel.trajectory,
                   f"no class certified a point; from the solution of the sampled relaxation ({SAMPLED_START_POINTS} points)")
    solver = options.get("solver", "CLARABEL") if method == "scp" else "CLARABEL"
    if options.get("random_starts", True) and random_starts_affordable(problem, solver):
        for seed in range(RANDOM_STARTS):
            yield f"random start {seed}", random_start_guess(problem, seed), "no class certified a point"
    if (method == "scp" and options.get("random_starts", True) and locally_infeasible()
            and slsqp_start_affordable(problem)):
        ref = slsqp_start(problem)
        if np.all(np.isfinite(ref.trajectory)):
            yield ("SLSQP point", ref.trajectory,
                   f"no class certified a point; from SLSQP's point (SLSQP from the sine ended {ref.status.value})")


#: keywords of :func:`solve_scp` that set a field of :class:`~scp_planner.scp.loop.SCPSettings`, with their defaults
SETTINGS_KEYWORDS = {"max_iterations": ("max_iterations", 100), "trust_radius": ("trust_radius", None),
                     "penalty": ("penalty", 1e2), "penalty_max": ("penalty_max", 1e6), "feas_tol": ("feas_tol", 1e-9),
                     "kkt_tol": ("kkt_tol", 1e-8), "polish_kkt": ("polish", True), "polygon_sides": ("polygon_sides", 16),
                     "second_order": ("second_order", True)}


def settings_from(settings: loop.SCPSettings | None, passed: dict) -> loop.SCPSettings:
    """One :class:`~scp_planner.scp.loop.SCPSettings` from ``settings=`` or from the settings keywords ``passed``;
    ``settings=`` together with a keyword off its default is a ``ValueError`` naming the keyword (the keywords
    used to be dropped silently)."""
    if settings is None:
        return loop.SCPSettings(**{SETTINGS_KEYWORDS[k][0]: v for k, v in passed.items()})
    given = {k: v for k, v in passed.items() if not _is_default(v, SETTINGS_KEYWORDS[k][1])}
    if given:
        k = sorted(given)[0]
        raise ValueError(f"{k}: given together with settings=; set settings.{SETTINGS_KEYWORDS[k][0]} instead "
                         "(or drop settings=)")
    return settings


def solve_scp(
    problem: Problem, *, solver: str = "CLARABEL", guess: Any = "sine", max_iterations: int = 100,
    trust_radius: float | None = None, penalty: float = 1e2, penalty_max: float = 1e6, feas_tol: float = 1e-9,
    kkt_tol: float = 1e-8, polish_kkt: bool = True, polygon_sides: int = 16, second_order: bool = True,
    solver_options: dict | None = None, verbose: bool = False, settings: loop.SCPSettings | None = None,
    store_iterates: bool = False, fallback: bool = True, random_starts: bool = True, memory_limit: float | None = None,
) -> Result:
    """Solve ``problem`` by sequential convex programming.

    Parameters
    ----------
    solver : str
        CVXPY solver of the subproblems: ``'CLARABEL'`` (SOCP), ``'OSQP'`` (QP form: the speed cone becomes an
        inscribed ``polygon_sides``-gon, stated in ``result.info``), or another installed CVXPY solver.
    guess : 'sine' | 'straight' | 'shortest' | array (T+1, 2)
        Initial guess (default: the paper's sine; ``'shortest'``: the shortest collision-free path).
    max_iterations, trust_radius : int, float
        Rounds per run (reaching it gives ``iteration_limit``); initial box half-width (default |goal-start| / T).
    penalty, penalty_max : float
        Initial and largest l1 penalty weight, in units of ``max(1, ||grad J(z0)||_inf)``.
    feas_tol, kkt_tol : float
        ``converged`` requires max violation <= ``feas_tol`` and KKT residuals <= ``kkt_tol``.
    polish_kkt, second_order : bool
        The active-set Newton polish; the keep-out rows' convexified curvature in the subproblem (SQP rounds).
    solver_options, verbose, store_iterates : dict, bool, bool
        Extra solver options; print the iteration table; keep each round's ``iterate`` in its history record.
    settings : SCPSettings, optional
        All the settings above at once; a settings keyword as well is a ``ValueError``.
    fallback, random_starts : bool
        From a named guess, an uncertified run is followed by the chain :data:`STARTS` (each start that ran
        leaves its note in ``info``; times are sums over every run); ``random_starts`` allows its last-ditch
        starts (seeded random starts, SLSQP's point).
    memory_limit : float, optional
        Bytes the run may use (default: half the available memory); :func:`scp_planner.solve` refuses a problem
        whose estimate (:func:`scp_planner.model.budget.check_scp_memory`) is above it before solving.
    """
    passed = dict(max_iterations=max_iterations, trust_radius=trust_radius, penalty=penalty, penalty_max=penalty_max,
                  feas_tol=feas_tol, kkt_tol=kkt_tol, polish_kkt=polish_kkt, polygon_sides=polygon_sides,
                  second_order=second_order)
    S = settings_from(settings, passed)
    kwargs = dict(solver=solver, solver_options=solver_options, store_iterates=store_iterates)
    res = solve_from(problem, guess, S, kwargs, fallback, random_starts=random_starts)
    if verbose:
        print(loop.format_history(res.history))
        print(res.message)
    return res


def _is_default(value: Any, default: Any) -> bool:
    """``value`` is the keyword's default (by value: ``penalty=100`` is the default ``1e2``)."""
    if default is None or isinstance(default, bool):
        return value is default or (isinstance(value, np.bool_) and bool(value) is default)
    return not isinstance(value, (bool, np.bool_)) and value == default
