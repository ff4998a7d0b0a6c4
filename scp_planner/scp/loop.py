"""Sequential convex programming with trust regions and an exact l1 merit.

Each round solves the convex subproblem of :mod:`scp_planner.scp.subproblem` (exact
cost, exact speed cones, keep-outs linearized at the iterate, l1-penalized
slacks, box trust region; by default plus the keep-out rows' convexified
Lagrangian curvature, which makes the round an SQP step -- see
:mod:`scp_planner.scp.curvature`) and applies the classic ratio test on the merit ::

    phi(z) = J(z) + w * ( sum max(0, g_keepout(z)) + sum max(0, speed excess) )
    rho    = (phi(z) - phi(z+)) / (phi(z) - model(z+))

Accept if ``rho > eta0``; shrink the radius to ``shrink`` x min(radius, step length)
if ``rho < eta1`` or rejected; grow it (x ``grow``) if ``rho > eta2`` and the step reached the box.
A round whose iterate is clear of every disk uses the larger of the radius and
the *obstacle-free box* (half-width ``min_k (dist_k - R_k) / sqrt(2)``: no checked
point can reach a disk inside it, so every keep-out row is screened out and the
model *is* the problem there); the radius itself keeps its own history.
The penalty ``w`` (relative to the cost-gradient scale ``max(1, ||grad J(z0)||_inf)``)
is raised x10 whenever a round ends with positive slack although the trust
region did not limit the step (or the iterate stalled); stalled at
``penalty_max`` with positive slack, the problem is declared locally
infeasible.  When the active set repeats (or the iterate stalls) an
active-set Newton polish on the exact KKT system is attempted; the result is
``converged`` only if the independent check passes (max violation <=
``feas_tol`` and KKT residuals <= ``kkt_tol``).

History fields (one dict per round): ``iteration``, ``objective`` and
``merit`` of the iterate after the round, ``merit_before``, ``max_violation``,
``trust_radius`` (used in the round), ``ratio``, ``accepted``,
``penalty_weight``, ``predicted`` and ``actual`` reduction, ``step_inf``,
``subproblem_status``, ``solver``, ``subproblem_solve_time_s`` (solver's own),
``subproblem_wall_time_s`` (data assembly + solver + unpacking), ``wall_time_s``
(since start), ``event`` (polish / retry / fallback notes),
``curvature_theta`` (scale of the keep-out curvature term in the round's model, None
without one; see :mod:`scp_planner.scp.curvature`), ``keepout_rows_kept`` (keep-out rows handed to the solver after exact screening;
-1 on the ``problem.solve`` path) and ``subproblem_path`` (``"direct"``: compiled
CVXPY data passed to Clarabel/OSQP; ``"cvxpy"``: ``problem.solve``).

``result.info`` carries ``model_build_time_s`` (posing + compiling the CVXPY
model once, or only binding this problem's numbers to a cached compile of the
same structure), ``model_cache_hit`` (whether that cached compile was used),
``solver_time_s`` (sum of the solver's own times), ``cvxpy_wall_time_s`` (sum of the subproblem wall times; the name is kept for
compatibility, ``subproblem_wall_time_s`` is the same number) and
``subproblem_path``.  When restarts ran (``fallback``), these times and ``result.solve_time`` are sums over
every run, and ``rounds_all_runs`` counts every run's rounds; ``history`` and ``iterations`` are the
returned run's.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from scp_planner.geometry.guesses import initial_guess
from scp_planner.model.problem import Problem
from scp_planner.nlp.program import NLP
from scp_planner.scp.curvature import keepout_curvature
from scp_planner.scp.polish import equality_multipliers, polish
from scp_planner.scp.subproblem import (
    ConvexSubproblem,
    SubproblemSolution,
    installed_solvers,
    solve_with_retries,
)
from scp_planner.verify.bounds import (
    certificate_message,
    solver_certificate,
)
from scp_planner.verify.finalize import finalize
from scp_planner.verify.kkt import certify
from scp_planner.verify.result import Result, Status

#: the linear tail: a round whose merit decrease is below this (relative) tries the geometric polish
TAIL_DECREASE = 1e-4
TAIL_NEEDS_REPEAT = False
#: boundary tolerances (x scene scale) of the geometric active sets tried by the tail polish
TAIL_TOLS = (1e-9, 1e-6, 1e-4, 1e-3)
#: the tail polish also tries the rows whose multiplier is above this x the largest and that lie within
#: TAIL_NEAR x scene scale of their boundary (0: off), with a budget of TAIL_NEWTON_BUDGET Newton steps
TAIL_SIGNIFICANT = 1e-3
TAIL_NEAR = 1e-2
TAIL_NEWTON_BUDGET = 120


@dataclass
class SCPSettings:
    """Validated settings of :func:`solve_scp` (see there)."""

    max_iterations: int = 100
    trust_radius: float | None = None
    trust_min: float = 1e-10
    eta0: float = 1e-4
    eta1: float = 0.1
    eta2: float = 0.7
    shrink: float = 0.5
    grow: float = 2.0
    penalty: float = 1e2
    penalty_max: float = 1e6
    feas_tol: float = 1e-9
    kkt_tol: float = 1e-8
    xtol: float = 1e-10
    polish: bool = True
    polygon_sides: int = 16
    second_order: bool = True

    def __post_init__(self) -> None:
        if isinstance(self.max_iterations, bool) or not isinstance(self.max_iterations, (int, np.integer)) or self.max_iterations < 1:
            raise ValueError(f"max_iterations: must be a positive integer, got {self.max_iterations!r}")
        self.max_iterations = int(self.max_iterations)
        names = ("trust_min", "eta1", "eta2", "shrink", "grow", "penalty", "penalty_max", "feas_tol", "kkt_tol", "xtol")
        for name in names + (("trust_radius",) if self.trust_radius is not None else ()):
            v = getattr(self, name)
            try:  # an int too large for a float is not finite
                fv = None if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)) else float(v)
            except OverflowError:
                fv = None
            if fv is None or not np.isfinite(fv) or fv <= 0:
                raise ValueError(f"{name}: must be a positive finite number, got {str(v)[:40]}")
            setattr(self, name, fv)  # numpy scalars (np.float32, ...) become plain floats
        if not (0 <= self.eta0 < self.eta1 < self.eta2 < 1):
            raise ValueError("eta0, eta1, eta2: need 0 <= eta0 < eta1 < eta2 < 1")
        if not (self.shrink < 1 < self.grow):
            raise ValueError("shrink, grow: need shrink < 1 < grow")
        if self.penalty_max < self.penalty:
            raise ValueError("penalty_max: must be >= penalty")


class _Merit:
    def __init__(self, nlp: NLP, qp_form: bool, sides: int):
        self.nlp = nlp
        self.qp_form = qp_form
        if qp_form:
            th = 2 * np.pi * np.arange(sides) / sides
            self.faces = np.stack([np.cos(th), np.sin(th)], axis=1)
            self.v_face = nlp.problem.v_max * np.cos(np.pi / sides)

    def violation_terms(self, z: np.ndarray) -> tuple[float, float]:
        nlp = self.nlp
        N = nlp.N
        d = np.stack([z[1:N] - z[: N - 1], z[N + 1 :] - z[N:-1]], axis=1)
        if self.qp_form:
            spd = np.maximum(0.0, (d @ self.faces.T).max(axis=1) - self.v_face)
        else:
            spd = np.maximum(0.0, np.hypot(d[:, 0], d[:, 1]) - nlp.problem.v_max)
        g = nlp.ineq(z)[nlp.T :]
        return float(spd.sum()), float(np.maximum(g, 0.0).sum())

    def __call__(self, z: np.ndarray, w: float) -> float:
        a, b = self.violation_terms(z)
        return self.nlp.objective(z) + w * (a + b)


def _fallback_chain(primary: str) -> list[str]:
    inst = set(installed_solvers())
    soc_capable = [s for s in ("CLARABEL", "ECOS", "SCS") if s in inst]
    chain = [s for s in soc_capable if s != primary]
    return chain


def run_scp(problem: Problem, guess: Any, settings: SCPSettings, *, solver: str, solver_options: dict | None,
            store_iterates: bool, solver_fallbacks: bool = True) -> Result:
    """One SCP run from one guess (see :func:`solve_scp`); ``solver_fallbacks=False``: a subproblem the primary
    solver fails (after its retries) ends the run instead of going to the fallback solvers."""
    S = settings
    nlp = NLP(problem)
    t0 = time.perf_counter()
    base_info: dict[str, Any] = {"settings": asdict(S)}

    # straight-line reach, shortest collision-free path reach T*v_max < L (issue 5), the fixed path of T = 1
    cert = solver_certificate(problem)
    if cert is not None:
        z = problem.pack(initial_guess(problem, guess))
        base_info["certificate"] = cert
        return finalize(
            problem, nlp, z, method="scp", raw_status=Status.INFEASIBLE, message=certificate_message(cert),
            iterations=0, elapsed=time.perf_counter() - t0, history=[], feas_tol=S.feas_tol,
            kkt_tol=S.kkt_tol, info=base_info,
        )

    sub = ConvexSubproblem(nlp, solver=solver, polygon_sides=S.polygon_sides, solver_options=solver_options)
    base_info.update({
        "solver": sub.solver,
        "form": "QP (speed cone -> inscribed polygon)" if sub.qp_form else "SOCP (exact speed cones)",
        "model_build_time_s": sub.build_time,
        "model_cache_hit": sub.cache_hit,
    })
    if sub.qp_form:
        base_info["approximation"] = (
            f"speed limit ||d|| <= v_max replaced by an inscribed regular {S.polygon_sides}-gon "
            f"(conservative: steps are <= v_max; up to {1 - np.cos(np.pi / S.polygon_sides):.2%} of v_max lost)"
        )
    merit = _Merit(nlp, sub.qp_form, S.polygon_sides)
    fallbacks = _fallback_chain(sub.solver) if not sub.qp_form else [s for s in ("CLARABEL",) if s in installed_solvers() and s != sub.solver]
    if not solver_fallbacks:
        fallbacks = []

    z = problem.pack(initial_guess(problem, guess))
    dist = float(np.hypot(problem.goal[0] - problem.start[0], problem.goal[1] - problem.start[1]))
    scale = max(dist, 1.0)
    delta = S.trust_radius if S.trust_radius is not None else max(dist / problem.steps, 1e-3)
    delta_max = 2.0 * scale + 10.0
    gscale = max(1.0, float(np.max(np.abs(nlp.gradient(z)))))
    w = w0 = S.penalty * gscale
    w_max = S.penalty_max * gscale
    history: list[dict] = []
    prev_active: tuple | None = None
    polished_sets: set[tuple] = set()
    last_duals: tuple[np.ndarray, np.ndarray] | None = None
    status, message = Status.ITERATION_LIMIT, f"iteration limit ({S.max_iterations}) reached"
    lam_out = mu_out = None
    own_report = None  # the certificate of (z, lam_out, mu_out) when one was computed here
    cvx_solve_time = cvx_wall_time = 0.0
    it = 0

    relaxed = {"CLARABEL": {"max_iter": 1000, "tol_gap_abs": 1e-8, "tol_gap_rel": 1e-8, "tol_feas": 1e-8},
               "OSQP": {"max_iter": max(50000, int((solver_options or {}).get("max_iter", 0) or 0)),
                        "eps_abs": 1e-6, "eps_rel": 1e-6}}.get(sub.solver, {})

    def subsolve() -> tuple[SubproblemSolution, list[str]]:
        # a penalty weight far above the cost scale (measured: 3e8 on a T = 4 wall of 500 small disks)
        # can make Clarabel misjudge the subproblem as dual infeasible; the same objective divided by the
        # weight is the same problem, well scaled -- and far cheaper than re-posing it for SCS each round
        return solve_with_retries(sub, relaxed, fallbacks, objective_scale=w / gscale if w > gscale else None)

    phi = merit(z, w)
    # not in continuous mode: there the closest point moves with z and the fixed-point curvature
    # misleads the model (measured: iteration limit on a moving-obstacle scene that plain SCP solves in 5)
    plain_rounds = 0  # rounds to run without the curvature term (after a second-order model stalled)
    use_curv = S.second_order and sub.supports_curvature and nlp.checks.size > 0 and not nlp.checks.continuous
    for it in range(1, S.max_iterations + 1):
        # every keep-out row is screened out of a box this wide and holds exactly inside it, so the
        # round's model equals the problem there: such a step is exact whatever the trust radius.  The
        # radius itself keeps its own history (a wide box keeps many rows through screening later on).
        delta_round = max(delta, min(_obstacle_free_radius(nlp, z), delta_max))
        curv = (keepout_curvature(nlp, z, last_duals[0])
                if use_curv and last_duals is not None and plain_rounds == 0 else None)
        plain_rounds = max(0, plain_rounds - 1)
        sub.update(z, delta_round, w, curvature=curv)
        sol, events = subsolve()
        cvx_solve_time += sol.solve_time
        cvx_wall_time += sol.wall_time
        rec: dict[str, Any] = {
            "iteration": it, "merit_before": phi, "trust_radius": delta_round, "penalty_weight": w,
            "subproblem_status": sol.status, "solver": sol.solver,
            "subproblem_solve_time_s": sol.solve_time, "subproblem_wall_time_s": sol.wall_time,
            "keepout_rows_kept": sol.rows_kept, "subproblem_path": sol.path,
            "curvature_theta": None if curv is None else curv.theta,
        }
        if not sol.ok:
            rec.update({"objective": nlp.objective(z), "merit": phi, "max_violation": float(max(np.max(nlp.ineq(z), initial=0.0), 0.0)),
                        "ratio": None, "accepted": False, "predicted": None, "actual": None, "step_inf": 0.0,
                        "wall_time_s": time.perf_counter() - t0, "event": "; ".join(events)})
            if store_iterates:
                rec["iterate"] = problem.unpack(z).tolist()
            history.append(rec)
            status, message = Status.SOLVER_ERROR, f"subproblem failed in round {it}: {'; '.join(events)}"
            break
        zc = sol.z
        phi_c = merit(zc, w)
        pred = phi - sol.model_value
        actual = phi - phi_c
        step_inf = float(np.max(np.abs(zc - z)))
        tiny = 1e-12 * (1.0 + abs(phi))
        if pred <= tiny:
            ratio = 1.0 if actual >= -tiny else -1.0
        else:
            ratio = actual / pred
        accepted = ratio > S.eta0 or (pred <= tiny and actual >= -tiny)
        slack = float(sol.s_obs.sum() + sol.s_spd.sum())
        if accepted:
            z, phi = zc, phi_c
            last_duals = (sol.dual_obs, sol.dual_spd)
        if ratio < S.eta1:
            # shrink from the step actually taken: a step far inside the box (the curvature term or the
            # cost held it short) would otherwise need several rejected rounds before the box binds.  Not
            # when the predicted decrease is at noise level (the ratio then says nothing about the step)
            # and at most x1000 below the box per round.
            base = min(delta, max(step_inf, 1e-3 * delta)) if pred > tiny else delta
            delta = max(base * S.shrink, S.trust_min * 0.5)
        elif ratio > S.eta2 and step_inf >= 0.99 * delta:
            delta = min(delta * S.grow, delta_max)
        stalled = step_inf <= S.xtol * scale or pred <= 1e-12 * (1.0 + abs(phi))
        if stalled and curv is not None:
            # the curvature model uses last round's multipliers; a row that should leave the active set is
            # held by its normal term, so "no predicted progress" is not trusted: judge with a plain round
            stalled = False
            plain_rounds = 1
            events.append("second-order model predicts no progress; next round without it")
        g = nlp.ineq(z)
        viol = float(np.max(g, initial=0.0))
        rec.update({"objective": nlp.objective(z), "merit": phi, "max_violation": viol, "ratio": ratio,
                    "accepted": bool(accepted), "predicted": pred, "actual": actual, "step_inf": step_inf})
        # ---- penalty update: stalled with slack -> raise w, or declare local infeasibility
        limited = step_inf >= 0.99 * delta_round
        if (slack > S.feas_tol and (stalled or not limited)) or (stalled and viol > S.feas_tol):
            if w < w_max:
                w = min(w * 10.0, w_max)
                phi = merit(z, w)
                events.append(f"penalty raised to {w:.1e}")
                delta = max(delta, 1e-3 * scale)
            elif stalled:
                # a feasible iterate whose subproblem keeps a slack (solver inaccuracy) is no infeasibility
                # certificate of any kind; a violated one is a local certificate only
                feasible = viol <= S.feas_tol
                rec["wall_time_s"] = time.perf_counter() - t0
                rec["event"] = "; ".join(events + ["stalled at the penalty cap with a feasible iterate" if feasible
                                                   else "stalled with positive slack at the penalty cap"])
                if store_iterates:
                    rec["iterate"] = problem.unpack(z).tolist()
                history.append(rec)
                status, message = penalty_cap_ending(nlp, z, viol, slack, w_max, S.feas_tol)
                break
        elif accepted and viol <= S.feas_tol and slack <= S.feas_tol and w >= w_max > w0:
            # feasible again with no slack while w sits at the cap: an exact penalty only needs w above the
            # multipliers, and the cap (reached while the guess was infeasible) scales the subproblem's
            # slack noise into the ratio test (measured: stalls at T=1000).  Lower it back to that need.
            need = 10.0 * float(max(np.max(sol.dual_obs, initial=0.0), np.max(sol.dual_spd, initial=0.0)))
            w_new = max(w0, need)
            if w_new < w:
                w = w_new
                phi = merit(z, w)
                events.append(f"penalty lowered to {w:.1e} (feasible, multipliers <= {need / 10:.2e})")
        # ---- polish attempt: active set repeated, or stalled feasibly
        done = None
        as_is = None
        if stalled and viol <= S.feas_tol and slack <= S.feas_tol and last_duals is not None:
            as_is = _certified_as_is(nlp, z, last_duals, S)
        exact = as_is is not None and as_is[2].stationarity <= 1e-12 * as_is[2].grad_scale  # nothing to polish
        if S.polish and not exact and (accepted or stalled) and last_duals is not None and viol <= max(S.feas_tol, 1e-6):  # polish restores small violations (continuous mode)
            d_obs, d_spd = last_duals
            mu_sub = np.concatenate([d_spd, d_obs])
            thr = 1e-9 * max(1.0, float(np.max(mu_sub, initial=0.0)))
            near = g >= -1e-6 * scale
            act = np.flatnonzero((mu_sub > thr) & near)
            key = tuple(act.tolist())
            if (key == prev_active or stalled) and key not in polished_sets:
                polished_sets.add(key)
                done = try_polish(nlp, z, mu_sub, act, S, merit, w, phi, scale, events)
            tail = stalled or (accepted and actual <= TAIL_DECREASE * (1.0 + abs(phi)))
            if done is None and tail and TAIL_SIGNIFICANT:
                # in the tail: the rows whose subproblem multiplier is significant (the tiny ones belong to
                # sampled points next to a binding one, and five rows on one segment make the KKT singular)
                top = float(np.max(mu_sub, initial=0.0))
                sig = np.flatnonzero((mu_sub > TAIL_SIGNIFICANT * top) & (g >= -TAIL_NEAR * scale)) if top > 0 else act[:0]
                k3 = tuple(sig.tolist())
                if sig.size and k3 not in polished_sets:
                    polished_sets.add(k3)
                    done = try_polish(nlp, z, mu_sub, sig, S, merit, w, phi, scale, events, rounds=30,
                                       budget=TAIL_NEWTON_BUDGET)
            if done is None and tail and (key == prev_active or stalled or not TAIL_NEEDS_REPEAT):
                # second chance in the tail: geometric active sets (rows within tol of the boundary; the
                # SCP iterates approach it from inside, and sampled rows switch one by one)
                for tol in TAIL_TOLS:
                    act2 = np.flatnonzero(g >= -tol * scale)
                    k2 = tuple(act2.tolist())
                    if act2.size == 0 or k2 in polished_sets:
                        continue
                    polished_sets.add(k2)
                    done = try_polish(nlp, z, mu_sub, act2, S, merit, w, phi, scale, events, rounds=30)
                    break  # at most one new geometric set per round (each failed attempt costs Newton solves)
            prev_active = key
        if done is not None and as_is is not None and nlp.objective(done[0]) > nlp.objective(z) - 1e-12 * (1.0 + abs(nlp.objective(z))):
            # the stalled point was already certified and the polish bought nothing (on a flat minimum,
            # e.g. table1's, Newton slides along the valley): keep the point as it is
            events.append("polish gained nothing over the certified point; kept it")
            done = None
        if done is not None:
            z, phi, lam_out, mu_out, rep = done
            own_report = rep
            rec.update({"objective": nlp.objective(z), "merit": phi, "max_violation": rep.primal_feasibility})
            status, message = Status.CONVERGED, (
                f"converged: KKT point certified (stationarity {rep.stationarity:.1e} <= {S.kkt_tol:.0e} x gradient scale {rep.grad_scale:.3g}, "
                f"max violation {rep.primal_feasibility:.1e} <= {S.feas_tol:.0e})")
        rec["wall_time_s"] = time.perf_counter() - t0
        rec["event"] = "; ".join(events)
        if store_iterates:
            rec["iterate"] = problem.unpack(z).tolist()
        history.append(rec)
        if done is not None:
            break
        if stalled and viol <= S.feas_tol and slack <= S.feas_tol:
            # no further progress possible: judge the point as it is (finalize checks it)
            if as_is is not None:
                lam_out, mu_out, own_report = as_is
            status = Status.CONVERGED
            message = "converged: SCP step vanished"
            break
        if delta < S.trust_min:
            status, message = Status.NOT_CONVERGED, f"trust radius fell below {S.trust_min:.0e} without a certified KKT point"
            break

    elapsed = time.perf_counter() - t0
    info = dict(base_info)
    info.update({
        "cvxpy_wall_time_s": cvx_wall_time,
        "subproblem_wall_time_s": cvx_wall_time,
        "solver_time_s": cvx_solve_time,
        "rounds_all_runs": it,  # with restarts: the rounds of every run (``iterations`` is the returned run's)
        "subproblem_path": "direct" if sub.layout is not None and sub.solver in ("CLARABEL", "OSQP") else "cvxpy",
        "second_order": bool(use_curv),  # the keep-out curvature term was available to the rounds
        "final_trust_radius": delta,
        "final_penalty_weight": w,
    })
    if status == Status.ITERATION_LIMIT:
        lam_out = mu_out = own_report = None
    return finalize(
        problem, nlp, z, method="scp", raw_status=status, message=message, iterations=it if history else 0,
        elapsed=elapsed, history=history, feas_tol=S.feas_tol, kkt_tol=S.kkt_tol, info=info,
        lam=lam_out, mu=mu_out, own_report=own_report,
    )



def penalty_cap_ending(nlp: Any, z: np.ndarray, viol: float, slack: float, w_max: float,
                       feas_tol: float) -> tuple[Status, str]:
    """The status of a run stalled at the penalty cap with positive subproblem slack, for one robot or a team:
    a feasible iterate is ``not_converged`` (inaccurate subproblem solves prove nothing), a violated one
    ``infeasible`` -- a local certificate only."""
    if viol > feas_tol:
        return Status.INFEASIBLE, (f"locally infeasible: SCP stalled at the penalty cap {w_max:.1e} with constraint "
                                   f"violation {viol:.3e} (slack {slack:.3e}); this is a local certificate only")
    # the endpoints too: at coordinates near 1e9 they come back 1-2 ulp off, above feas_tol
    ends = float(np.max(np.abs(nlp.eq(z))))
    off = f", endpoints off by {ends:.1e}" if ends > feas_tol else ""
    return Status.NOT_CONVERGED, (f"not converged: stalled at the penalty cap {w_max:.1e} with a feasible iterate "
                                  f"(max inequality violation {viol:.1e}{off}) but subproblem slack {slack:.3e} "
                                  "(inaccurate subproblem solves)")

def _obstacle_free_radius(nlp: NLP, z: np.ndarray) -> float:
    """Largest box half-width around ``z`` in which no checked point can reach a keep-out disk.

    Each checked point moves at most ``sqrt(2) * Delta`` within the box, so with the smallest
    clearance ``d_min - R`` the box of half-width ``(d_min - R) / sqrt(2)`` keeps every keep-out row
    strictly satisfied: there the subproblem (exact cost and speed cones, keep-out rows screened out)
    *is* the problem.  0 when some row is at or past its boundary; infinite without obstacles.
    """
    if nlp.checks.size == 0:
        return np.inf
    clear = float(np.min(nlp.check_points(z)["dist"] - nlp.checks.R))
    return max(0.0, clear / np.sqrt(2.0) * (1.0 - 1e-6))


def _certified_as_is(nlp, z, last_duals, S):
    """(lam, mu, report) when ``z`` with the last accepted round's duals already passes the KKT check, else None."""
    d_obs, d_spd = last_duals
    mu_e = np.concatenate([d_spd, d_obs])
    lam_e = equality_multipliers(nlp, z, mu_e)
    rep = certify(nlp, z, lam_e, mu_e)
    return (lam_e, mu_e, rep) if rep.satisfied(S.kkt_tol, S.feas_tol) else None


def _no_worse(phi: float, phi_p: float, J: float, J_p: float) -> bool:
    """Whether a certified polish point (merit ``phi_p``, cost ``J_p``) may replace the iterate (``phi``, ``J``):
    its merit is not higher, or its cost is lower.  A certified point may violate rows by up to ``feas_tol``,
    and the merit charges that at the penalty weight: measured at T=1000 with 10 obstacles, every polish of the
    tail lowered the cost by 1e-10 - 1e-8 but raised the merit by 1e-7 at the penalty cap, was rejected, and
    the run ended ``not_converged`` after 35 rounds (now certified in 9)."""
    return phi_p <= phi + 1e-9 * (1 + abs(phi)) or J_p < J - 1e-12 * (1 + abs(J))


def try_polish(nlp, z, mu_sub, act, S, merit, w, phi, scale, events, rounds=6, budget=None):
    """Active-set Newton from ``z``; returns (z, phi, lam, mu, report) when it yields a
    certified KKT point that is no worse than ``z`` (:func:`_no_worse`), else None (reason in ``events``)."""
    lam0 = equality_multipliers(nlp, z, mu_sub)
    # the move limit keeps Newton in the basin of the iterate's local minimum; without keep-out rows the
    # problem is convex (quadratic cost, speed cones): every KKT point is the global minimum, and Newton
    # may go as far as it needs (measured: T=20000 without obstacles, Clarabel 'optimal_inaccurate' on the
    # ill-conditioned cost halved the gap per round, Newton "moved too far" from the sine: iteration limit)
    # (the single-robot NLP only: the multi-robot one always has separation rows)
    max_move = np.inf if type(nlp) is NLP and nlp.checks.size == 0 else 0.1 * scale
    out = polish(nlp, z, lam0, mu_sub, active=act, feas_tol=S.feas_tol, max_move=max_move, rounds=rounds, budget=budget)
    if not out.ok:
        events.append(f"polish failed: {out.reason}")
        return None
    rep = certify(nlp, out.z, out.lam, out.mu)
    phi_p = merit(out.z, w)
    if not rep.satisfied(S.kkt_tol, S.feas_tol):
        events.append(f"polish rejected: certificate not met (stationarity {rep.stationarity:.1e})")
        return None
    if not _no_worse(phi, phi_p, nlp.objective(z), nlp.objective(out.z)):
        events.append("polish rejected: merit increased")
        return None
    events.append(f"active-set Newton polish: {out.newton_steps} steps, stationarity {rep.stationarity:.1e}")
    return out.z, phi_p, out.lam, out.mu, rep


def format_history(history: list[dict]) -> str:
    """The per-iteration table printed by ``--verbose``."""
    head = f"{'it':>3} {'objective':>14} {'merit':>14} {'viol':>9} {'radius':>9} {'ratio':>8} {'acc':>3} {'weight':>8} {'sub':>8} {'t_sub ms':>8}  event"
    lines = [head, "-" * len(head)]
    for r in history:
        ratio = "-" if r.get("ratio") is None else f"{r['ratio']:.3f}"
        lines.append(
            f"{r['iteration']:>3} {r['objective']:>14.10g} {r['merit']:>14.10g} {r['max_violation']:>9.2e} "
            f"{r['trust_radius']:>9.2e} {ratio:>8} {'y' if r.get('accepted') else 'n':>3} {r['penalty_weight']:>8.1e} "
            f"{str(r['subproblem_status'])[:8]:>8} {1e3 * r['subproblem_wall_time_s']:>8.2f}  {r.get('event', '')}"
        )
    return "\n".join(lines)


__all__ = ["SCPSettings", "run_scp", "format_history"]
