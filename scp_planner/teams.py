"""Solving several robots together: SCP (one convex program per round), SLSQP, and the
one-robot-at-a-time baseline.

The SCP loop follows :mod:`scp_planner.scp.loop` (ratio test on the exact l1 merit,
box trust region, penalty raised x10 while slack persists on an unlimited step,
active-set Newton polish, status judged by an independent certificate); the only
difference is the stacked model of :mod:`scp_planner.nlp.team` /
:mod:`scp_planner.scp.team_subproblem`.  History records have the fields documented in
:mod:`scp_planner.scp.loop` so :func:`scp_planner.scp.loop.format_history` prints them.
"""

from __future__ import annotations

import inspect
import time
import warnings
from dataclasses import asdict
from typing import Any

import numpy as np
from scipy.optimize import minimize

from scp_planner.geometry.guesses import guess_values, sine_guess, straight_guess
from scp_planner.model.team import MultiProblem
from scp_planner.nlp.team import MultiNLP
from scp_planner.reference.blas import one_blas_thread
from scp_planner.reference.slsqp import MODE4_NOTE, MODE_STATUS
from scp_planner.scp.loop import SCPSettings, penalty_cap_ending
from scp_planner.scp.restarts import (
    RANDOM_START_MAX_SIZE,
    RANDOM_START_MAX_STEPS,
    RANDOM_STARTS,
    random_start_guess,
    rank,
    worth_a_restart,
)
from scp_planner.scp.subproblem import installed_solvers, solve_with_retries
from scp_planner.scp.team_subproblem import MultiSubproblem
from scp_planner.verify.bounds import (
    certificate_message,
    length_certificate,
    mark_certified,
    straight_line_certificate,
    waypoint_certificate,
)
from scp_planner.verify.kkt import certify, estimate_multipliers
from scp_planner.verify.result import Status
from scp_planner.verify.team_result import MultiResult, finalize_multi

MULTI_METHODS = ("scp", "slsqp", "independent")
MULTI_GUESSES = ("sine", "straight", "independent")


def multi_guess(problem: MultiProblem, guess: Any = "sine") -> np.ndarray:
    """Initial trajectories ``(R, T+1, 2)``.

    ``'sine'``: the paper's sine guess for every robot with the sign of the
    amplitude alternating (robot 0: +3 m, robot 1: -3 m, ...), so robots that swap
    ends do not start on the same curve; ``'straight'``: straight lines;
    ``'independent'``: each robot solved alone (SCP, obstacles only, separation
    ignored); or an array of shape ``(R, T+1, 2)`` (endpoints are reset).
    """
    probs = problem.robot_problems()
    if isinstance(guess, str):
        if guess == "sine":
            return np.array([sine_guess(p, 3.0 * (-1) ** r) for r, p in enumerate(probs)])
        if guess == "straight":
            return np.array([straight_guess(p) for p in probs])
        if guess == "independent":
            return solve_independent(problem).trajectories
        raise ValueError(f"guess: unknown name {guess!r} (choose from {', '.join(MULTI_GUESSES)} or pass an array)")
    P = guess_values(guess, (problem.n_robots, problem.n_waypoints, 2), "an (R, T+1, 2) array")
    for r, p in enumerate(probs):
        P[r, 0], P[r, -1] = p.start, p.goal
    return P


class _Merit:
    """``J(z) + w * (sum max(0, ||d|| - v) + sum max(0, g_geo))``."""

    def __init__(self, nlp: MultiNLP):
        self.nlp = nlp

    def violation(self, z: np.ndarray) -> float:
        nlp = self.nlp
        Z = z.reshape(nlp.R, 2, nlp.N)
        d = np.diff(Z, axis=2)
        spd = np.maximum(0.0, np.hypot(d[:, 0], d[:, 1]).ravel() - nlp.v_rows)
        _, _, g = nlp.geometric_rows(z)
        return float(spd.sum() + np.maximum(g, 0.0).sum())

    def __call__(self, z: np.ndarray, w: float) -> float:
        return self.nlp.objective(z) + w * self.violation(z)


def _robot_message(r: int, cert: dict) -> str:
    """A single-robot certificate's message, said of robot ``r`` alone."""
    return certificate_message(cert).replace("infeasible (certified): ", f"infeasible (certified): robot {r} alone: ", 1)


def _upgrade_multi(problem: MultiProblem, res: MultiResult) -> MultiResult:
    """``res`` certified infeasible when it did not converge and some robot alone has a waypoint with no admissible
    position (:func:`scp_planner.verify.bounds.waypoint_certificate`: a relaxation of the scene), else ``res``."""
    if res.status == Status.CONVERGED or "certificate" in res.info:
        return res
    for r, p in enumerate(problem.robot_problems()):
        cert = waypoint_certificate(p)
        if cert is not None:
            return mark_certified(res, dict(cert, robot=r), _robot_message(r, cert))
    return res


def _multi_certificate(problem: MultiProblem, nlp: MultiNLP) -> tuple[dict, str] | None:
    """A proof of infeasibility checked before iterating, with its message, or None: some robot's
    ``T v_max < |goal - start|``, or, with ``T = 1`` (every path is the fixed segment from start to goal),
    a violated keep-out or separation row of those fixed segments."""
    for r, p in enumerate(problem.robot_problems()):
        cert = straight_line_certificate(p)
        if cert is not None:
            return dict(cert, robot=r), (f"infeasible (certified): robot {r} needs v_max >= {cert['v_max_needed']:.6g} "
                                         f"to reach its goal in {p.steps} steps")
    # each robot alone among the obstacles is a relaxation (the separation rows dropped): its shortest-path
    # certificate proves the scene infeasible too
    for r, p in enumerate(problem.robot_problems()):
        cert = length_certificate(p) if problem.steps != 1 else None
        if cert is not None:
            return dict(cert, robot=r), _robot_message(r, cert)
    if problem.steps != 1:
        return None
    from scp_planner.verify.bounds import fixed_path_scale

    z = problem.pack(np.array([[rb.start, rb.goal] for rb in problem.robots], dtype=float))
    g = nlp.ineq(z)[nlp.n_speed:]  # the speed rows are the straight-line certificate's (with its slack)
    if g.size == 0:
        return None
    k = int(np.argmax(g))
    scale = max(fixed_path_scale(p) for p in problem.robot_problems())
    if not g[k] > 1e-10 * scale:
        return None
    kind = "keep-out" if k < nlp.n_keepout else "separation"
    cert = {"kind": "fixed path", "statement": ("with T = 1 every robot's path is the fixed segment from its start to "
                                                 "its goal, and these segments violate a constraint"),
            "row_kind": kind, "max_violation": float(g[k]), "steps": 1}
    return cert, (f"infeasible (certified): with T = 1 every path is the fixed segment from start to goal, and a "
                  f"{kind} row of those segments is violated by {float(g[k]):.6g}")


def solve_multi_scp(
    problem: MultiProblem,
    *,
    solver: str = "CLARABEL",
    guess: Any = "sine",
    max_iterations: int = 100,
    trust_radius: float | None = None,
    penalty: float = 1e2,
    penalty_max: float = 1e6,
    feas_tol: float = 1e-9,
    kkt_tol: float = 1e-8,
    polish_kkt: bool = True,
    solver_options: dict | None = None,
    verbose: bool = False,
    fallback: bool = True,
) -> MultiResult:
    """Plan all robots together by sequential convex programming.

    Parameters are those of :func:`scp_planner.scp.restarts.solve_scp` (a conic ``solver`` is
    required); ``guess`` is resolved by :func:`multi_guess`.  ``converged`` means
    the independent check passed: max violation <= ``feas_tol`` over speed, keep-out
    and separation rows, and KKT residuals <= ``kkt_tol``.

    ``fallback``: when the run from a named guess (``'sine'``, ``'straight'``) ends without a certified
    point (locally infeasible, not converged, iteration limit), run once more from
    :data:`MULTI_RESTARTS` -- each robot's own plan (``'independent'``, which goes round the obstacles),
    then the straight lines -- until one is certified, and return the best result
    (``info['fallback']`` lists the runs; each run's time is counted).  Measured by an adversarial sweep:
    7 of 109 and 2 of 136 random scenes ended uncertified from the sine while SLSQP or the independent
    plan found a feasible point; with the restarts a fresh 139-scene seed leaves 1.  Still uncertified after
    those, a small problem (:func:`_multi_random_starts_affordable`) tries up to ``scp.RANDOM_STARTS`` seeded
    perturbations of the straight lines (``'random start k'`` in the runs).
    """
    from scp_planner.validation import boolean

    boolean("fallback", fallback)
    S = SCPSettings(max_iterations=max_iterations, trust_radius=trust_radius, penalty=penalty,
                    penalty_max=penalty_max, feas_tol=feas_tol, kkt_tol=kkt_tol, polish=polish_kkt)
    run = dict(solver=solver, solver_options=solver_options, verbose=verbose)
    res = _upgrade_multi(problem, _solve_multi_scp_once(problem, guess, S, **run))
    if not (fallback and isinstance(guess, str) and guess in ("sine", "straight") and worth_a_restart(res)):
        return res
    runs = [{"guess": guess, "status": res.status.value, "objective": res.objective, "iterations": res.iterations,
             "message": res.message}]
    best, chosen, total = res, guess, res.solve_time
    build = float(res.info.get("model_build_time_s", 0.0))

    def restarts():
        """(name, guess) of each restart, in order; read lazily, so the random starts see the best result so far."""
        yield from ((g, g) for g in MULTI_RESTARTS if g != guess)
        if worth_a_restart(best) and _multi_random_starts_affordable(problem, solver):
            # as for one robot (scp.RANDOM_STARTS): seeded perturbations of every robot's straight line (found by
            # the fourth adversarial sweep: 2 of 320 random scenes ended locally infeasible after the named
            # restarts, both feasible; these starts certify a point on one of them, random start 1)
            probs = problem.robot_problems()
            for seed in range(RANDOM_STARTS):
                yield (f"random start {seed}",
                       np.array([random_start_guess(p, seed * len(probs) + r) for r, p in enumerate(probs)]))

    for name, g in restarts():
        t0 = time.perf_counter()
        nxt = _solve_multi_scp_once(problem, g, S, **run, solver_fallbacks=isinstance(g, str))
        total += max(nxt.solve_time, time.perf_counter() - t0)  # the independent guess's own solves included
        build += float(nxt.info.get("model_build_time_s", 0.0))
        runs.append({"guess": name, "status": nxt.status.value, "objective": nxt.objective,
                     "iterations": nxt.iterations, "message": nxt.message})
        if rank(nxt) < rank(best):
            best, chosen = nxt, name
        if best.status == Status.CONVERGED:
            break
    if best is not res:
        best.message = (f"{best.message} (from the {chosen} guess: the {guess} guess ended {res.status.value} "
                        f"after {res.iterations} rounds)")
    best.info["fallback"] = {"runs": runs, "chosen": chosen}
    best.solve_time = total
    best.info["model_build_time_s"] = build  # every run's compile, like the time
    return best


#: the multi-robot SCP's subproblem is a DPP-parametrized CVXPY problem whose one-off compile needs memory that
#: grows with (keep-out + separation rows) x (variables incl. slacks): 140-440 bytes per unit, measured at 1.2 GB
#: (16 robots x 10 steps, 2400 rows), 4.6 GB (16 x 20, 4800 rows), 3.1 / 6.1 GB (2 robots, waypoints, T = 1000 /
#: 2000), 2.4 / 9.2 GB (2 robots, 4 sampled points, T = 400 / 800), and 64 robots x 10 steps asked for a 100 GiB
#: array.  At 450 bytes per unit the estimate is above every measured case; models estimated above
#: MAX_MULTI_SCP_BYTES are refused.
MAX_MULTI_SCP_BYTES = 4e9
MULTI_SCP_BYTES_PER_UNIT = 450.0


def check_multi_scp_size(problem: MultiProblem, nlp: MultiNLP | None = None) -> None:
    """``ValueError`` naming the sizes when the multi-robot SCP model would be too large to compile."""
    nlp = MultiNLP(problem) if nlp is None else nlp
    est = MULTI_SCP_BYTES_PER_UNIT * nlp.n_geo * (nlp.n + nlp.n_speed + nlp.n_geo)
    if est > MAX_MULTI_SCP_BYTES:
        raise ValueError(
            f"robots: {problem.n_robots} robots x {problem.steps} steps give {nlp.n_sep} separation and "
            f"{nlp.n_keepout} keep-out rows; compiling the multi-robot SCP's CVXPY model would need about "
            f"{est / 1e9:.0f} GB (limit {MAX_MULTI_SCP_BYTES / 1e9:.0f} GB): use fewer robots, steps or checked "
            "points, or method='independent'")


#: the restarts of an uncertified multi-robot SCP run, in order (see :func:`solve_multi_scp`), then up to
#: ``scp.RANDOM_STARTS`` seeded random starts on small problems (:func:`_multi_random_starts_affordable`)
MULTI_RESTARTS = ("independent", "straight")


def _multi_random_starts_affordable(problem: MultiProblem, solver: str = "CLARABEL") -> bool:
    """Random starts only where a run is cheap: Clarabel, at most ``RANDOM_START_MAX_STEPS`` steps and
    robots x steps x (obstacles + other robots) within the single-robot rule's ``RANDOM_START_MAX_SIZE``
    (each start is a whole SCP run with its own compile)."""
    R, T = problem.n_robots, problem.steps
    return (2 <= T <= RANDOM_START_MAX_STEPS and str(solver).upper() == "CLARABEL"
            and R * T * max(1, len(problem.obstacles) + R - 1) <= RANDOM_START_MAX_SIZE)


def _solve_multi_scp_once(problem: MultiProblem, guess: Any, S: SCPSettings, *, solver: str,
                          solver_options: dict | None, verbose: bool, solver_fallbacks: bool = True) -> MultiResult:
    """One multi-robot SCP run from one guess (see :func:`solve_multi_scp`); ``solver_fallbacks=False``: no
    fallback solvers after the primary's retries (the random starts, as for one robot)."""
    nlp = MultiNLP(problem)
    t0 = time.perf_counter()
    info: dict[str, Any] = {"settings": asdict(S), "n_robots": problem.n_robots, "n_vars": nlp.n,
                            "rows": {"speed": nlp.n_speed, "keepout": nlp.n_keepout, "separation": nlp.n_sep}}
    P0 = multi_guess(problem, guess)
    z = problem.pack(P0)
    found = _multi_certificate(problem, nlp)
    if found is not None:
        info["certificate"], message = found
        return finalize_multi(
            problem, nlp, z, method="scp", raw_status=Status.INFEASIBLE, message=message,
            iterations=0, elapsed=time.perf_counter() - t0, history=[], feas_tol=S.feas_tol,
            kkt_tol=S.kkt_tol, info=info)
    check_multi_scp_size(problem, nlp)  # after the certificates: a provably infeasible scene needs no model
    sub = MultiSubproblem(nlp, solver=solver, solver_options=solver_options)
    info.update({"solver": sub.solver, "form": "SOCP (exact speed cones), one program for all robots",
                 "model_build_time_s": sub.build_time})
    fallbacks = [s for s in ("CLARABEL", "ECOS", "SCS") if s in installed_solvers() and s != sub.solver] if solver_fallbacks else []
    merit = _Merit(nlp)
    dists = [float(np.hypot(*np.subtract(p.goal, p.start))) for p in problem.robot_problems()]
    scale = max(max(dists), 1.0)
    delta = S.trust_radius if S.trust_radius is not None else max(max(dists) / problem.steps, 1e-3)
    delta_max = 2.0 * scale + 10.0
    gscale = max(1.0, float(np.max(np.abs(nlp.gradient(z)))))
    w, w_max = S.penalty * gscale, S.penalty_max * gscale
    history: list[dict] = []
    prev_active: tuple | None = None
    tried: set[tuple] = set()
    last_duals: np.ndarray | None = None
    status, message = Status.ITERATION_LIMIT, f"iteration limit ({S.max_iterations}) reached"
    lam_out = mu_out = None
    it = 0
    phi = merit(z, w)

    relaxed = {"max_iter": 1000, "tol_gap_abs": 1e-8, "tol_gap_rel": 1e-8, "tol_feas": 1e-8} if sub.solver == "CLARABEL" else {}

    def subsolve() -> tuple[Any, list[str]]:
        return solve_with_retries(sub, relaxed, fallbacks)

    def try_polish(act: np.ndarray, mu_sub: np.ndarray, events: list[str]):
        # the single-robot polish step, on the stacked NLP (its own duplicate-row filter first)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a singular KKT matrix is handled (and reported) by polish
            return try_polish(nlp, z, mu_sub, nlp.dedupe_active(z, act), S, merit, w, phi, scale, events)

    for it in range(1, S.max_iterations + 1):
        sub.update(z, delta, w)
        sol, events = subsolve()
        rec: dict[str, Any] = {"iteration": it, "merit_before": phi, "trust_radius": delta, "penalty_weight": w,
                               "subproblem_status": sol.status, "solver": sol.solver,
                               "subproblem_solve_time_s": sol.solve_time, "subproblem_wall_time_s": sol.wall_time}
        if not sol.ok:
            rec.update({"objective": nlp.objective(z), "merit": phi, "max_violation": float(max(nlp.ineq(z).max(initial=0), 0)),
                        "ratio": None, "accepted": False, "predicted": None, "actual": None, "step_inf": 0.0,
                        "wall_time_s": time.perf_counter() - t0, "event": "; ".join(events)})
            history.append(rec)
            status, message = Status.SOLVER_ERROR, f"subproblem failed in round {it}: {'; '.join(events)}"
            break
        zc = sol.z
        phi_c = merit(zc, w)
        pred, actual = phi - sol.model_value, phi - phi_c
        step_inf = float(np.max(np.abs(zc - z)))
        tiny = 1e-12 * (1.0 + abs(phi))
        ratio = (1.0 if actual >= -tiny else -1.0) if pred <= tiny else actual / pred
        accepted = ratio > S.eta0 or (pred <= tiny and actual >= -tiny)
        slack = float(sol.s_obs.sum() + sol.s_spd.sum())
        if accepted:
            z, phi = zc, phi_c
            last_duals = np.concatenate([sol.dual_spd, sol.dual_obs])
        limited = step_inf >= 0.99 * delta
        if ratio < S.eta1:
            delta = max(delta * S.shrink, S.trust_min * 0.5)
        elif ratio > S.eta2 and limited:
            delta = min(delta * S.grow, delta_max)
        stalled = step_inf <= S.xtol * scale or pred <= 1e-12 * (1.0 + abs(phi))
        if stalled and last_duals is None:
            # started at (or next to) a KKT point: the rejected step is ~0, so its duals are
            # multipliers of the current point -- let the polish use them
            last_duals = np.concatenate([sol.dual_spd, sol.dual_obs])
        g = nlp.ineq(z)
        viol = float(np.max(g, initial=0.0))
        rec.update({"objective": nlp.objective(z), "merit": phi, "max_violation": viol, "ratio": ratio,
                    "accepted": bool(accepted), "predicted": pred, "actual": actual, "step_inf": step_inf})
        if (slack > S.feas_tol and (stalled or not limited)) or (stalled and viol > S.feas_tol):
            if w < w_max:
                w = min(w * 10.0, w_max)
                phi = merit(z, w)
                events.append(f"penalty raised to {w:.1e}")
                delta = max(delta, 1e-3 * scale)
            elif stalled:
                feasible = viol <= S.feas_tol
                rec.update({"wall_time_s": time.perf_counter() - t0,
                            "event": "; ".join(events + ["stalled at the penalty cap with a feasible iterate" if feasible
                                                         else "stalled with positive slack at the penalty cap"])})
                history.append(rec)
                status, message = penalty_cap_ending(nlp, z, viol, slack, w_max, S.feas_tol)
                break
        done = None
        # polish may also start from a slightly infeasible iterate (continuous-mode linearizations
        # are not conservative); it returns only points with every row <= feas_tol
        if S.polish and last_duals is not None and viol <= max(S.feas_tol, 1e-6 * scale) and (accepted or stalled):
            thr = 1e-9 * max(1.0, float(np.max(last_duals, initial=0.0)))
            act = np.flatnonzero((last_duals > thr) & (g >= -1e-6 * scale))
            key = tuple(act.tolist())
            if key == prev_active or stalled:
                # candidate active sets: binding rows at the boundary; binding rows near it (robots
                # converge at different rates, a row can still be approaching); the geometric set
                wide = np.flatnonzero((last_duals > thr) & (g >= -1e-2 * scale))
                for cand in (act, wide, np.flatnonzero(g >= -1e-9 * scale)):
                    ck = tuple(cand.tolist())
                    if done is None and ck not in tried:
                        tried.add(ck)
                        done = try_polish(cand, last_duals, events)
            prev_active = key
        if done is not None:
            z, phi, lam_out, mu_out, rep = done
            rec.update({"objective": nlp.objective(z), "merit": phi, "max_violation": rep.primal_feasibility})
            status, message = Status.CONVERGED, (
                f"converged: KKT point certified (stationarity {rep.stationarity:.1e} <= {S.kkt_tol:.0e} x gradient scale {rep.grad_scale:.3g}, "
                f"max violation {rep.primal_feasibility:.1e} <= {S.feas_tol:.0e})")
        rec["wall_time_s"] = time.perf_counter() - t0
        rec["event"] = "; ".join(events)
        history.append(rec)
        if verbose:
            print(f"{it:>3} J={rec['objective']:.10g} viol={viol:.2e} radius={rec['trust_radius']:.2e} "
                  f"ratio={ratio:.3f} {'acc' if accepted else 'rej'} w={w:.1e} {rec['event']}")
        if done is not None:
            break
        if stalled and viol <= S.feas_tol and slack <= S.feas_tol:
            if last_duals is not None:
                lam_e, _ = estimate_multipliers(nlp, z)
                if certify(nlp, z, lam_e, last_duals).satisfied(S.kkt_tol, S.feas_tol):
                    lam_out, mu_out = lam_e, last_duals
            status, message = Status.CONVERGED, "converged: SCP step vanished"
            break
        if delta < S.trust_min:
            status, message = Status.NOT_CONVERGED, f"trust radius fell below {S.trust_min:.0e} without a certified KKT point"
            break
    info.update({"final_trust_radius": delta, "final_penalty_weight": w})
    if status == Status.ITERATION_LIMIT:
        lam_out = mu_out = None
    return finalize_multi(problem, nlp, z, method="scp", raw_status=status, message=message,
                          iterations=it if history else 0, elapsed=time.perf_counter() - t0, history=history,
                          feas_tol=S.feas_tol, kkt_tol=S.kkt_tol, info=info, lam=lam_out, mu=mu_out)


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
    from scp_planner.validation import integer_in, positive_number

    integer_in("maxiter", maxiter, 1, 10**7)
    maxiter = int(maxiter)
    for name, v in (("ftol", ftol), ("feas_tol", feas_tol), ("kkt_tol", kkt_tol)):
        positive_number(name, v)
    ftol, feas_tol, kkt_tol = float(ftol), float(feas_tol), float(kkt_tol)
    nlp = MultiNLP(problem)
    z0 = problem.pack(multi_guess(problem, guess))
    t0 = time.perf_counter()
    found = _multi_certificate(problem, nlp)
    if found is not None:  # the same proofs the SCP checks
        return finalize_multi(problem, nlp, z0, method="slsqp", raw_status=Status.INFEASIBLE, message=found[1],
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
            return finalize_multi(problem, nlp, z0, method="slsqp", raw_status=Status.SOLVER_ERROR,
                                  message=f"SLSQP raised {type(exc).__name__}: {exc}", iterations=0,
                                  elapsed=time.perf_counter() - t0, history=[], feas_tol=feas_tol,
                                  kkt_tol=kkt_tol, info={"solver": "scipy-SLSQP"})
    mode = int(res.status)
    # mode 4 ("inequality constraints incompatible") is the linearized subproblem at one iterate: a local
    # failure, not a proof (found by the fourth adversarial sweep: a feasible 3-robot scene was reported
    # infeasible), as for one robot (slsqp.MODE_STATUS)
    raw = MODE_STATUS.get(mode, Status.SOLVER_ERROR)
    note = MODE4_NOTE if mode == 4 else ""
    z = np.asarray(res.x, dtype=float)
    if not np.all(np.isfinite(z)):
        raw, z = Status.SOLVER_ERROR, z0
    return _upgrade_multi(problem, finalize_multi(
        problem, nlp, z, method="slsqp", raw_status=raw, message=f"SLSQP: {res.message}{note}",
        iterations=int(getattr(res, "nit", 0)), elapsed=time.perf_counter() - t0, history=[], feas_tol=feas_tol,
        kkt_tol=kkt_tol, info={"solver": "scipy-SLSQP", "scipy_status": mode, "nfev": int(getattr(res, "nfev", 0))}))


def solve_independent(problem: MultiProblem, *, method: str = "scp", guess: Any = "sine", **options: Any) -> MultiResult:
    """Baseline: plan each robot alone (obstacles only), then judge the stacked plan.

    Every robot's own result is in ``info['robots']``.  The status is ``converged``
    only if the combined plan passes the full check -- separation included -- so a
    plan whose robots collide comes back ``not_converged`` with the violated row named.
    """
    from scp_planner.methods import local_solve as solve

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
        res = solve(p, method=method, guess=g, **options)
        trajs.append(res.trajectory)
        per.append({"status": res.status.value, "objective": res.objective, "message": res.message})
    z = problem.pack(np.array(trajs))
    all_ok = all(x["status"] == "converged" for x in per)
    feas_tol = options.get("feas_tol", 1e-9 if method == "scp" else 1e-8)
    kkt_tol = options.get("kkt_tol", 1e-8 if method == "scp" else 1e-5)
    return finalize_multi(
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
        from scp_planner.scp.restarts import solve_scp

        allowed = (set(inspect.signature(solve_scp).parameters) - {"problem"}) | {"guess"}
    unknown = set(options) - allowed
    if unknown:
        raise ValueError(f"{sorted(unknown)[0]}: unknown option for method {method!r} "
                         f"(allowed: {', '.join(sorted(allowed))})")
    if method == "scp" and "solver" in options:  # a bad name is an error even when a certificate ends the solve early
        from scp_planner.validation import check_solver

        check_solver(options["solver"])
    return fn(problem, **options)
