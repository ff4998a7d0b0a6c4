"""SCP for a team: the one loop of :mod:`scp_planner.scp.loop` on the stacked model of several robots.

:class:`TeamRun` is :class:`~scp_planner.scp.loop.Run` on the stacked program (:mod:`scp_planner.nlp.team`) and
the one subproblem (:mod:`scp_planner.scp.subproblem`); it overrides only the steps where the team still differs --
its polish active sets (and no curvature term: that is written for one robot's rows) -- each said where it is.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import asdict
from typing import Any

import numpy as np

from scp_planner.geometry.guesses import TEAM_GUESSES, sine_guess, team_guess
from scp_planner.model.budget import SCP_BYTES_PER_ENTRY, fmt_bytes, memory_budget, scp_entries
from scp_planner.model.fields import boolean
from scp_planner.model.team import MultiProblem
from scp_planner.nlp.team import MultiNLP
from scp_planner.scp.loop import (
    Merit,
    Run,
    SCPSettings,
    Step,
    TailRules,
    fallback_solvers,
    format_history,
    iterate,
    relaxed_options,
    run_info,
    subproblem_info,
)
from scp_planner.scp.restarts import (
    RANDOM_START_MAX_SIZE,
    RANDOM_START_MAX_STEPS,
    RANDOM_STARTS,
    SETTINGS_KEYWORDS,
    Chain,
    Plan,
    Start,
    before,
    first_note,
    random_start_guess,
    run_chain,
    settings_from,
    solve_scp,
    worth_a_restart,
)
from scp_planner.scp.subproblem import QP_ONLY_SOLVERS, ConvexSubproblem, resolve_solver
from scp_planner.verify.bounds import team_certificate, upgrade_team_with_waypoint_certificate
from scp_planner.verify.finalize import finalize
from scp_planner.verify.kkt import certify, estimate_multipliers
from scp_planner.verify.result import Status
from scp_planner.verify.team_result import MultiResult

MULTI_GUESSES = TEAM_GUESSES


def independent_plan(problem: MultiProblem) -> np.ndarray:
    """Each robot solved alone (SCP from the paper's guess, obstacles only, separation ignored): ``(R, T+1, 2)``."""
    return np.array([solve_scp(p, guess=sine_guess(p, 3.0)).trajectory for p in problem.robot_problems()])


def multi_guess(problem: MultiProblem, guess: Any = "sine") -> np.ndarray:
    """Initial trajectories ``(R, T+1, 2)``: :func:`~scp_planner.geometry.guesses.team_guess`, or
    ``'independent'``: each robot solved alone (SCP, obstacles only, separation ignored)."""
    if isinstance(guess, str) and guess == "independent":
        return independent_plan(problem)
    return team_guess(problem, guess)


#: the settings keywords of :func:`~scp_planner.scp.restarts.solve_scp` a team takes (no curvature term yet)
TEAM_SETTINGS_KEYWORDS = tuple(k for k in SETTINGS_KEYWORDS if k != "second_order")


def solve_multi_scp(problem: MultiProblem, *, solver: str = "CLARABEL", guess: Any = "sine",
                    solver_options: dict | None = None, verbose: bool = False, fallback: bool = True,
                    settings: SCPSettings | None = None, **keywords: Any) -> MultiResult:
    """Plan all robots together by sequential convex programming.

    ``solver``, ``solver_options``, ``verbose``, ``settings`` and the settings keywords
    (:data:`TEAM_SETTINGS_KEYWORDS`: ``max_iterations``, ``trust_radius``, ``penalty``, ``penalty_max``,
    ``feas_tol``, ``kkt_tol``, ``polish_kkt``, ``polygon_sides``) are those of
    :func:`scp_planner.scp.restarts.solve_scp`, validated by the same rule; ``guess`` is resolved by
    :func:`multi_guess`.  ``converged`` means the independent check passed over speed, keep-out and separation
    rows.  ``fallback``: an uncertified run from a named guess is followed by the team's restarts
    (:data:`TEAM_STARTS`, run by the one chain driver) until one is certified; the best result is returned,
    each start that ran leaves its note in ``info`` (``fallback``, ``straight_start``, ``random_starts``), and
    every run's time is counted.
    """
    boolean("fallback", fallback)
    unknown = sorted(set(keywords) - set(TEAM_SETTINGS_KEYWORDS))
    if unknown:
        raise ValueError(f"{unknown[0]}: unknown option for a team's SCP (allowed: solver, guess, solver_options, "
                         f"verbose, fallback, settings, {', '.join(TEAM_SETTINGS_KEYWORDS)})")
    S = settings_from(settings, {k: keywords.get(k, SETTINGS_KEYWORDS[k][1]) for k in TEAM_SETTINGS_KEYWORDS})
    if S.tail_rules != TailRules():
        raise ValueError("settings.tail_rules: a team's polish chooses its own active sets (the tail rules are "
                         "one robot's); leave them at their defaults")
    boolean("verbose", verbose)
    run = dict(solver=solver, solver_options=solver_options)
    res = upgrade_team_with_waypoint_certificate(problem, run_team_scp(problem, guess, S, **run))
    if fallback and isinstance(guess, str) and guess in ("sine", "straight"):
        chain = Chain(problem, S, run, guess, True, run=lambda g, fb: run_team_scp(problem, g, S, **run, solver_fallbacks=fb))
        res = run_chain(chain, res, TEAM_STARTS)
    if verbose:  # the round table and the verdict, as for one robot
        print(format_history(res.history))
        print(res.message)
    return res


def _plan_independent(c: Chain, first: MultiResult) -> Plan:
    why = (f"from the independent plans: the {c.first_guess} guess ended {first.status.value} "
           f"after {first.iterations} rounds")
    return Plan([("independent", why)], {"first_guess": c.first_guess, **first_note(first),
                                         "first_iterations": first.iterations, "guess": "each robot planned alone"})


def _plan_straight(c: Chain, first: MultiResult) -> Plan:
    return Plan([("straight", f"from the straight lines: {before(first)} ended {first.status.value}")],
                {"guess": "straight lines", **first_note(first)})


def _plan_random(c: Chain, first: MultiResult) -> Plan:
    probs = c.problem.robot_problems()
    why = "from seeded random start {seed}, perturbed straight lines: " + f"{before(first)} ended {first.status.value}"
    guesses = [(np.array([random_start_guess(p, seed * len(probs) + r) for r, p in enumerate(probs)]),
                why.format(seed=seed)) for seed in range(RANDOM_STARTS)]
    return Plan(guesses, {"tried": [], **first_note(first)}, solver_fallbacks=False, until_converged=True)


#: the restarts of an uncertified team run from a named guess, in order (the one chain driver of
#: :mod:`scp_planner.scp.restarts`): each robot's own plan, the straight lines, and on small problems
#: ``RANDOM_STARTS`` seeded perturbations of every robot's straight line (:func:`team_random_starts_affordable`)
TEAM_STARTS = (
    Start("fallback", lambda c, r: worth_a_restart(r), _plan_independent),
    Start("straight_start", lambda c, r: c.first_guess != "straight" and worth_a_restart(r), _plan_straight),
    Start("random_starts", lambda c, r: (worth_a_restart(r)
                                         and team_random_starts_affordable(c.problem, c.kwargs["solver"])), _plan_random),
)


#: the subproblem's one-off compile and the solver's copy need memory ~ entries of the constraint matrix
#: (:data:`scp_planner.model.budget.SCP_BYTES_PER_ENTRY`, about twice the measured peak, docs/design_notes_scp.md);
#: models above this limit, or above the machine's memory budget, are refused
MAX_MULTI_SCP_BYTES = 4e9
MULTI_SCP_BYTES_PER_ENTRY = SCP_BYTES_PER_ENTRY


def check_multi_scp_size(problem: MultiProblem, nlp: MultiNLP | None = None, polygon_sides: int | None = None) -> None:
    """``ValueError`` naming the sizes when the multi-robot SCP model would be too large to build
    (``polygon_sides``: the QP form, whose speed rows are that many half-planes)."""
    nlp = MultiNLP(problem) if nlp is None else nlp
    entries = scp_entries(nlp.n, nlp.n_speed, nlp.n_keepout, nlp.n_sep, polygon_sides)
    est = MULTI_SCP_BYTES_PER_ENTRY * entries
    budget = memory_budget()
    limit = MAX_MULTI_SCP_BYTES if budget is None else min(MAX_MULTI_SCP_BYTES, budget[0])
    if est > limit:
        raise ValueError(
            f"robots: {problem.n_robots} robots x {problem.steps} steps give {nlp.n_sep} separation and "
            f"{nlp.n_keepout} keep-out rows; the multi-robot SCP model would need about "
            f"{est / 1e9:.0f} GB (limit {fmt_bytes(limit)}: the smaller of {fmt_bytes(MAX_MULTI_SCP_BYTES)} and the "
            f"memory budget): use fewer robots, steps or checked "
            "points, or method='independent'")


def team_random_starts_affordable(problem: MultiProblem, solver: str = "CLARABEL") -> bool:
    """Random starts only where a run is cheap: Clarabel, at most ``RANDOM_START_MAX_STEPS`` steps and
    robots x steps x (obstacles + other robots) within the single-robot rule's ``RANDOM_START_MAX_SIZE``
    (each start is a whole SCP run with its own compile)."""
    R, T = problem.n_robots, problem.steps
    return (2 <= T <= RANDOM_START_MAX_STEPS and str(solver).upper() == "CLARABEL"
            and R * T * max(1, len(problem.obstacles) + R - 1) <= RANDOM_START_MAX_SIZE)


class TeamRun(Run):
    """:class:`~scp_planner.scp.loop.Run` on the stacked team model; the overrides are where it still differs."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.tried: set[tuple] = set()

    def after_ratio_test(self, st: Step) -> None:
        if st.stalled and self.last_duals is None:
            # started at (or next to) a KKT point: the rejected step is ~0, so its duals are multipliers of the
            # current point -- let the polish use them
            self.accept(st)

    def polish(self, st: Step) -> tuple | None:
        """Candidate active sets when the binding set repeats or the iterate stalls: binding rows at the boundary,
        binding rows near it (robots converge at different rates), the geometric set."""
        S, scale = self.S, self.scale
        st.as_is = None
        # the polish may start from a slightly infeasible iterate (continuous-mode linearizations are not
        # conservative); it returns only points with every row <= feas_tol
        if not (S.polish and self.last_duals is not None and st.viol <= max(S.feas_tol, 1e-6 * scale)
                and (st.accepted or st.stalled)):
            return None
        mu = np.concatenate([self.last_duals[1], self.last_duals[0]])
        thr = 1e-9 * max(1.0, float(np.max(mu, initial=0.0)))
        act = np.flatnonzero((mu > thr) & (st.g >= -1e-6 * scale))
        key, done = tuple(act.tolist()), None
        if key == self.prev_active or st.stalled:
            wide = np.flatnonzero((mu > thr) & (st.g >= -1e-2 * scale))
            for cand in (act, wide, np.flatnonzero(st.g >= -1e-9 * scale)):
                ck = tuple(cand.tolist())
                if done is None and ck not in self.tried:
                    self.tried.add(ck)
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")  # a singular KKT matrix is handled (and reported) by polish
                        done = self.try_polish(st, mu, self.nlp.dedupe_active(self.z, cand))
        self.prev_active = key
        return done

    def vanished(self, st: Step) -> None:
        if self.last_duals is not None:
            mu = np.concatenate([self.last_duals[1], self.last_duals[0]])
            lam_e, _ = estimate_multipliers(self.nlp, self.z)
            if certify(self.nlp, self.z, lam_e, mu).satisfied(self.S.kkt_tol, self.S.feas_tol):
                self.lam, self.mu = lam_e, mu


def run_team_scp(problem: MultiProblem, guess: Any, S: SCPSettings, *, solver: str, solver_options: dict | None,
                 solver_fallbacks: bool = True) -> MultiResult:
    """One team SCP run from one guess (see :func:`solve_multi_scp`); ``solver_fallbacks=False``: no fallback
    solvers after the primary's retries (the random starts, as for one robot)."""
    nlp = MultiNLP(problem)
    t0 = time.perf_counter()
    info: dict[str, Any] = {"settings": asdict(S), "n_robots": problem.n_robots, "n_vars": nlp.n,
                            "rows": {"speed": nlp.n_speed, "keepout": nlp.n_keepout, "separation": nlp.n_sep}}
    z = problem.pack(multi_guess(problem, guess))
    found = team_certificate(problem, nlp)
    if found is not None:
        info["certificate"], message = found
        return finalize(problem, nlp, z, method="scp", raw_status=Status.INFEASIBLE, message=message,
                              iterations=0, elapsed=time.perf_counter() - t0, history=[], feas_tol=S.feas_tol,
                              kkt_tol=S.kkt_tol, info=info)
    qp = resolve_solver(solver) in QP_ONLY_SOLVERS
    # after the certificates: a provably infeasible scene needs no model
    check_multi_scp_size(problem, nlp, S.polygon_sides if qp else None)
    sub = ConvexSubproblem(nlp, solver=solver, polygon_sides=S.polygon_sides, solver_options=solver_options)
    info.update(subproblem_info(sub, S))
    dists = [float(np.hypot(*np.subtract(p.goal, p.start))) for p in problem.robot_problems()]
    run = TeamRun(nlp, S, sub, Merit(nlp, sub.qp_form, S.polygon_sides), z, scale=max(max(dists), 1.0),
                  delta=S.trust_radius if S.trust_radius is not None else max(max(dists) / problem.steps, 1e-3),
                  fallbacks=fallback_solvers(sub.solver, sub.qp_form) if solver_fallbacks else [],
                  relaxed=relaxed_options(sub.solver, solver_options), t0=t0)
    status, message, it = iterate(run)
    info.update(run_info(run, it))
    if status == Status.ITERATION_LIMIT:
        run.lam = run.mu = None
    return finalize(problem, nlp, run.z, method="scp", raw_status=status, message=message,
                    iterations=it if run.history else 0, elapsed=time.perf_counter() - t0, history=run.history,
                    feas_tol=S.feas_tol, kkt_tol=S.kkt_tol, info=info, lam=run.lam, mu=run.mu)
