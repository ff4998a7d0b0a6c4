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
A round whose iterate is clear of every linearized row's boundary uses the larger of the radius and
the *obstacle-free box* (half-width ``min_k (dist_k - R_k) / motion_k``, ``motion = sqrt(2)`` for a keep-out
point and ``2 sqrt(2)`` for a pair: no row can reach its boundary inside it, so every row is screened out and
the model *is* the problem there); the radius itself keeps its own history.
The penalty ``w`` (relative to the cost-gradient scale ``max(1, ||grad J(z0)||_inf)``)
is raised x10 whenever a round ends with positive slack although the trust
region did not limit the step (or the iterate stalled); stalled at
``penalty_max`` with positive slack, the problem is declared locally
infeasible.  When the active set repeats (or the iterate stalls) an
active-set Newton polish on the exact KKT system is attempted; the result is
``converged`` only if the independent check passes (max violation <=
``feas_tol`` and KKT residuals <= ``kkt_tol``).

History: one :class:`~scp_planner.scp.round.Round` per round (every field documented there).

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
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from scp_planner.geometry.guesses import initial_guess
from scp_planner.model.fields import boolean, integer_in, positive_number
from scp_planner.model.problem import Problem
from scp_planner.nlp.program import NLP
from scp_planner.progress import report_round
from scp_planner.scp.curvature import keepout_curvature
from scp_planner.scp.polish import PolishRules, equality_multipliers, polish
from scp_planner.scp.round import Round, format_history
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
from scp_planner.verify.kkt import KKTReport, certify
from scp_planner.verify.result import Result, Status


@dataclass(frozen=True)
class TailRules:
    """When the loop tries the polish in the linear tail (the why: docs/design_notes_scp.md).

    A round whose merit decrease is below ``decrease`` (relative) tries the geometric active sets of rows within
    ``tols`` x scene scale of their boundary (with ``needs_repeat``: only once the multiplier set repeats), and
    first the rows whose multiplier is above ``significant`` x the largest and that lie within ``near`` x scene
    scale of their boundary (``significant=0``: off), with a budget of ``newton_budget`` Newton steps."""

    decrease: float = 1e-4
    needs_repeat: bool = False
    tols: tuple[float, ...] = (1e-9, 1e-6, 1e-4, 1e-3)
    significant: float = 1e-3
    near: float = 1e-2
    newton_budget: int = 120

    def __post_init__(self) -> None:
        for name in ("decrease", "near"):
            positive_number(f"tail_rules.{name}", getattr(self, name))
        if not (isinstance(self.significant, (int, float)) and 0 <= self.significant < 1):
            raise ValueError(f"tail_rules.significant: must be in [0, 1), got {self.significant!r}")
        if not (isinstance(self.tols, tuple) and all(isinstance(t, float) and t > 0 for t in self.tols)):
            raise ValueError(f"tail_rules.tols: must be a tuple of positive floats, got {self.tols!r}")
        integer_in("tail_rules.newton_budget", self.newton_budget, 1, 10**9)
        boolean("tail_rules.needs_repeat", self.needs_repeat)


@dataclass
class SCPSettings:
    """Validated settings of :func:`~scp_planner.scp.restarts.solve_scp` (see there)."""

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
    #: the polish's active-set and Newton rules, and when the tail tries it (reachable only through settings=)
    polish_rules: PolishRules = field(default_factory=PolishRules)
    tail_rules: TailRules = field(default_factory=TailRules)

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
        for name, cls in (("polish_rules", PolishRules), ("tail_rules", TailRules)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name}: expected a {cls.__name__}, got {type(getattr(self, name)).__name__}")


class Merit:
    """``J(z) + w * (speed excess + positive part of every linearized row)``, for one robot or a team; with the
    QP form the speed excess is measured against the inscribed polygon the subproblem poses."""

    def __init__(self, nlp: Any, qp_form: bool, sides: int):
        self.nlp = nlp
        self.qp_form = qp_form
        if qp_form:
            th = 2 * np.pi * np.arange(sides) / sides
            self.faces = np.stack([np.cos(th), np.sin(th)], axis=1)
            self.v_face = nlp.speed_pattern.v * np.cos(np.pi / sides)

    def violation_terms(self, z: np.ndarray) -> tuple[float, float]:
        nlp, sp_ = self.nlp, self.nlp.speed_pattern
        d = np.stack([z[sp_.px] - z[sp_.mx], z[sp_.py] - z[sp_.my]], axis=1)
        if self.qp_form:
            spd = np.maximum(0.0, (d @ self.faces.T).max(axis=1) - self.v_face)
        else:
            spd = np.maximum(0.0, np.hypot(d[:, 0], d[:, 1]) - sp_.v)
        g = nlp.ineq(z)[nlp.n_speed :]
        return float(spd.sum()), float(np.maximum(g, 0.0).sum())

    def __call__(self, z: np.ndarray, w: float) -> float:
        a, b = self.violation_terms(z)
        return self.nlp.objective(z) + w * (a + b)


@dataclass
class Step:
    """The working values of one round between its named steps (its record is :attr:`rec`)."""

    rec: Round
    sol: SubproblemSolution
    events: list[str]
    delta_round: float
    curv: Any = None
    pred: float = 0.0
    actual: float = 0.0
    step_inf: float = 0.0
    tiny: float = 0.0
    ratio: float = 0.0
    accepted: bool = False
    slack: float = 0.0
    stalled: bool = False
    g: np.ndarray | None = None
    viol: float = 0.0
    as_is: Any = None  # (lam, mu, report) when the iterate already passes the KKT check with last round's duals


class Run:
    """The state of one SCP run and its named steps; :func:`iterate` strings them together.

    Subclasses (the team run) override the steps where their model differs; each override says why.
    """

    lowers_penalty = True  # feasible again at the cap: lower w back to what the multipliers need

    def __init__(self, nlp: Any, S: SCPSettings, sub: Any, merit: Any, z: np.ndarray, *, scale: float, delta: float,
                 fallbacks: list[str], relaxed: dict, store_iterates: bool = False, t0: float | None = None):
        self.nlp, self.S, self.sub, self.merit, self.z = nlp, S, sub, merit, z
        self.scale, self.delta, self.delta_max = scale, delta, 2.0 * scale + 10.0
        self.fallbacks, self.relaxed, self.store_iterates = fallbacks, relaxed, store_iterates
        self.gscale = max(1.0, float(np.max(np.abs(nlp.gradient(z)))))
        self.w = self.w0 = S.penalty * self.gscale
        self.w_max = S.penalty_max * self.gscale
        self.phi = merit(z, self.w)
        self.t0 = time.perf_counter() if t0 is None else t0  # the run's clock may start before the model build
        self.history: list[dict] = []
        self.prev_active: tuple | None = None
        self.polished_sets: set[tuple] = set()
        self.last_duals: tuple[np.ndarray, np.ndarray] | None = None  # (keep-out, speed) of the last accepted round
        self.lam = self.mu = self.own_report = None
        self.solve_time = self.wall_time = 0.0
        self.plain_rounds = 0  # rounds to run without the curvature term (after a second-order model stalled)
        self.use_curv = False

    # ---- the round's model and its convex solve
    def model(self) -> tuple[float, Any]:
        """The round's box half-width and curvature term; the subproblem is updated with them."""
        nlp, z = self.nlp, self.z
        # every keep-out row is screened out of the obstacle-free box and holds exactly inside it, so the model
        # equals the problem there; the radius itself keeps its own history
        delta_round = max(self.delta, min(obstacle_free_radius(nlp, z), self.delta_max))
        curv = (keepout_curvature(nlp, z, self.last_duals[0])
                if self.use_curv and self.last_duals is not None and self.plain_rounds == 0 else None)
        self.plain_rounds = max(0, self.plain_rounds - 1)
        self.sub.update(z, delta_round, self.w, curvature=curv)
        return delta_round, curv

    def subsolve(self) -> tuple[SubproblemSolution, list[str]]:
        # a penalty weight far above the cost scale can make Clarabel misjudge the subproblem as dual
        # infeasible; the same objective divided by the weight is the same problem, well scaled
        w, gs = self.w, self.gscale
        return solve_with_retries(self.sub, self.relaxed, self.fallbacks, objective_scale=w / gs if w > gs else None)

    def solve_round(self, it: int) -> Step:
        delta_round, curv = self.model()
        sol, events = self.subsolve()
        self.solve_time += sol.solve_time
        self.wall_time += sol.wall_time
        rec = Round(iteration=it, merit_before=self.phi, trust_radius=delta_round, penalty_weight=self.w,
                    subproblem_status=sol.status, solver=sol.solver, subproblem_solve_time_s=sol.solve_time,
                    subproblem_wall_time_s=sol.wall_time, keepout_rows_kept=sol.rows_kept, subproblem_path=sol.path,
                    curvature_theta=None if curv is None else curv.theta)
        return Step(rec, sol, events, delta_round, curv)

    # ---- the ratio test and the trust region
    def shrink_base(self, st: Step) -> float:
        # shrink from the step actually taken (the curvature term or the cost may hold it far inside the box),
        # not when the predicted decrease is at noise level, and at most x1000 below the box per round
        return min(self.delta, max(st.step_inf, 1e-3 * self.delta)) if st.pred > st.tiny else self.delta

    def accept(self, st: Step) -> None:
        self.last_duals = (st.sol.dual_obs, st.sol.dual_spd)

    def ratio_test(self, st: Step) -> None:
        S, sol, z, phi = self.S, st.sol, self.z, self.phi
        phi_c = self.merit(sol.z, self.w)
        st.pred, st.actual = phi - sol.model_value, phi - phi_c
        st.step_inf = float(np.max(np.abs(sol.z - z)))
        st.tiny = tiny = 1e-12 * (1.0 + abs(phi))
        st.ratio = (1.0 if st.actual >= -tiny else -1.0) if st.pred <= tiny else st.actual / st.pred
        st.accepted = st.ratio > S.eta0 or (st.pred <= tiny and st.actual >= -tiny)
        st.slack = float(sol.s_obs.sum() + sol.s_spd.sum())
        if st.accepted:
            self.z, self.phi = sol.z, phi_c
            self.accept(st)
        if st.ratio < S.eta1:
            self.delta = max(self.shrink_base(st) * S.shrink, S.trust_min * 0.5)
        elif st.ratio > S.eta2 and st.step_inf >= 0.99 * self.delta:
            self.delta = min(self.delta * S.grow, self.delta_max)
        st.stalled = st.step_inf <= S.xtol * self.scale or st.pred <= 1e-12 * (1.0 + abs(self.phi))
        if st.stalled and st.curv is not None:
            # the curvature model uses last round's multipliers and holds a row that should leave the active
            # set: "no predicted progress" is judged again by a plain round
            st.stalled = False
            self.plain_rounds = 1
            st.events.append("second-order model predicts no progress; next round without it")
        self.after_ratio_test(st)
        st.g = self.nlp.ineq(self.z)
        st.viol = float(np.max(st.g, initial=0.0))
        rec = st.rec
        rec.objective, rec.merit, rec.max_violation = self.nlp.objective(self.z), self.phi, st.viol
        rec.ratio, rec.accepted, rec.predicted, rec.actual = st.ratio, bool(st.accepted), st.pred, st.actual
        rec.step_inf = st.step_inf

    def after_ratio_test(self, st: Step) -> None:
        """A hook between the ratio test and the feasibility check (the team run uses it)."""

    # ---- the penalty
    def update_penalty(self, st: Step) -> tuple[Status, str] | None:
        """Raise ``w`` while slack persists on an unlimited (or stalled) step; stalled at the cap, end the run."""
        S = self.S
        limited = st.step_inf >= 0.99 * st.delta_round
        if (st.slack > S.feas_tol and (st.stalled or not limited)) or (st.stalled and st.viol > S.feas_tol):
            if self.w < self.w_max:
                self.w = min(self.w * 10.0, self.w_max)
                self.phi = self.merit(self.z, self.w)
                st.events.append(f"penalty raised to {self.w:.1e}")
                self.delta = max(self.delta, 1e-3 * self.scale)
            elif st.stalled:
                feasible = st.viol <= S.feas_tol
                st.events.append("stalled at the penalty cap with a feasible iterate" if feasible
                                 else "stalled with positive slack at the penalty cap")
                return penalty_cap_ending(self.nlp, self.z, st.viol, st.slack, self.w_max, S.feas_tol)
        elif (self.lowers_penalty and st.accepted and st.viol <= S.feas_tol and st.slack <= S.feas_tol
              and self.w >= self.w_max > self.w0):
            self.lower_penalty(st)
        return None

    def lower_penalty(self, st: Step) -> None:
        # an exact penalty only needs w above the multipliers; the cap (reached while the guess was infeasible)
        # scales the subproblem's slack noise into the ratio test
        sol = st.sol
        need = 10.0 * float(max(np.max(sol.dual_obs, initial=0.0), np.max(sol.dual_spd, initial=0.0)))
        w_new = max(self.w0, need)
        if w_new < self.w:
            self.w = w_new
            self.phi = self.merit(self.z, self.w)
            st.events.append(f"penalty lowered to {self.w:.1e} (feasible, multipliers <= {need / 10:.2e})")

    # ---- the polish and the stop test
    def polish(self, st: Step) -> tuple | None:
        """A certified KKT point from an active-set Newton polish, ``(z, phi, lam, mu, report)``, or None."""
        S, nlp, z = self.S, self.nlp, self.z
        st.as_is = None
        if st.stalled and st.viol <= S.feas_tol and st.slack <= S.feas_tol and self.last_duals is not None:
            st.as_is = certified_as_is(nlp, z, self.last_duals, S)
        exact = st.as_is is not None and st.as_is[2].stationarity <= 1e-12 * st.as_is[2].grad_scale
        done = None
        # the polish restores small violations (continuous mode), so it may start slightly outside
        if (S.polish and not exact and (st.accepted or st.stalled) and self.last_duals is not None
                and st.viol <= max(S.feas_tol, 1e-6)):
            done = self.polish_attempts(st)
        if (done is not None and st.as_is is not None
                and nlp.objective(done[0]) > nlp.objective(z) - 1e-12 * (1.0 + abs(nlp.objective(z)))):
            # the stalled point was already certified and the polish bought nothing (on a flat minimum Newton
            # slides along the valley): keep the point as it is
            st.events.append("polish gained nothing over the certified point; kept it")
            done = None
        return done

    def try_polish(self, st: Step, mu_sub: np.ndarray, act: np.ndarray, **kw) -> tuple | None:
        return try_polish(self.nlp, self.z, mu_sub, act, self.S, self.merit, self.w, self.phi, self.scale, st.events, **kw)

    def polish_attempts(self, st: Step) -> tuple | None:
        """The active sets tried: the repeated multiplier set, then in the tail the significant multipliers and
        one new geometric set per round (rows within a tolerance of their boundary)."""
        d_obs, d_spd = self.last_duals
        mu_sub = np.concatenate([d_spd, d_obs])
        g, scale, sets = st.g, self.scale, self.polished_sets
        thr = 1e-9 * max(1.0, float(np.max(mu_sub, initial=0.0)))
        act = np.flatnonzero((mu_sub > thr) & (g >= -1e-6 * scale))
        key = tuple(act.tolist())
        done = None
        if (key == self.prev_active or st.stalled) and key not in sets:
            sets.add(key)
            done = self.try_polish(st, mu_sub, act)
        tr = self.S.tail_rules
        tail = st.stalled or (st.accepted and st.actual <= tr.decrease * (1.0 + abs(self.phi)))
        if done is None and tail and tr.significant:
            # the tiny multipliers belong to sampled points next to a binding one (and make the KKT singular)
            top = float(np.max(mu_sub, initial=0.0))
            sig = np.flatnonzero((mu_sub > tr.significant * top) & (g >= -tr.near * scale)) if top > 0 else act[:0]
            k3 = tuple(sig.tolist())
            if sig.size and k3 not in sets:
                sets.add(k3)
                done = self.try_polish(st, mu_sub, sig, rounds=30, budget=tr.newton_budget)
        if done is None and tail and (key == self.prev_active or st.stalled or not tr.needs_repeat):
            for tol in tr.tols:
                act2 = np.flatnonzero(g >= -tol * scale)
                k2 = tuple(act2.tolist())
                if act2.size == 0 or k2 in sets:
                    continue
                sets.add(k2)
                done = self.try_polish(st, mu_sub, act2, rounds=30)
                break  # at most one new geometric set per round (each failed attempt costs Newton solves)
        self.prev_active = key
        return done

    def take(self, st: Step, done: tuple) -> KKTReport:
        """Move to the polished point; its report."""
        self.z, self.phi, self.lam, self.mu, rep = done
        self.own_report = rep
        st.rec.objective, st.rec.merit, st.rec.max_violation = self.nlp.objective(self.z), self.phi, rep.primal_feasibility
        return rep

    def vanished(self, st: Step) -> None:
        """The step vanished at a feasible point: keep the multipliers that certify it as it is, if any."""
        if st.as_is is not None:
            self.lam, self.mu, self.own_report = st.as_is

    def stop_test(self, st: Step) -> tuple[Status, str] | None:
        S = self.S
        if st.stalled and st.viol <= S.feas_tol and st.slack <= S.feas_tol:
            self.vanished(st)  # no further progress possible: finalize judges the point as it is
            return Status.CONVERGED, "converged: SCP step vanished"
        if self.delta < S.trust_min:
            return Status.NOT_CONVERGED, f"trust radius fell below {S.trust_min:.0e} without a certified KKT point"
        return None

    # ---- the history
    def record(self, st: Step, *, ending: bool = False) -> None:
        rec = st.rec
        rec.wall_time_s = time.perf_counter() - self.t0
        rec.event = "; ".join(st.events)
        if self.store_iterates:
            rec.iterate = self.nlp.problem.unpack(self.z).tolist()
        self.history.append(rec.as_dict())
        report_round(rec.iteration, rec.merit, rec.max_violation)  # silent unless a progress reporter is active

    def fail(self, st: Step) -> None:
        """Record a round whose subproblem failed (after every retry)."""
        nlp, rec = self.nlp, st.rec
        rec.objective, rec.merit = nlp.objective(self.z), self.phi
        rec.max_violation = float(max(np.max(nlp.ineq(self.z), initial=0.0), 0.0))
        self.record(st, ending=True)


def converged_message(rep: KKTReport, S: SCPSettings) -> str:
    return (f"converged: KKT point certified (stationarity {rep.stationarity:.1e} <= {S.kkt_tol:.0e} x gradient scale "
            f"{rep.grad_scale:.3g}, max violation {rep.primal_feasibility:.1e} <= {S.feas_tol:.0e})")


def iterate(run: Run) -> tuple[Status, str, int]:
    """The SCP loop: model and convex solve, ratio test, penalty update, polish, stop test.

    Returns the raw status, its message and the number of rounds; the caller's finalize judges the point.
    """
    S, it = run.S, 0
    for it in range(1, S.max_iterations + 1):
        st = run.solve_round(it)
        if not st.sol.ok:
            run.fail(st)
            return Status.SOLVER_ERROR, f"subproblem failed in round {it}: {'; '.join(st.events)}", it
        run.ratio_test(st)
        ending = run.update_penalty(st)
        if ending is not None:
            run.record(st, ending=True)
            return (*ending, it)
        done = run.polish(st)
        if done is not None:
            rep = run.take(st, done)
            run.record(st)
            return Status.CONVERGED, converged_message(rep, S), it
        run.record(st)
        ending = run.stop_test(st)
        if ending is not None:
            return (*ending, it)
    return Status.ITERATION_LIMIT, f"iteration limit ({S.max_iterations}) reached", it


def run_scp(problem: Problem, guess: Any, settings: SCPSettings, *, solver: str, solver_options: dict | None,
            store_iterates: bool, solver_fallbacks: bool = True) -> Result:
    """One SCP run from one guess; ``solver_fallbacks=False``: a subproblem the primary solver fails (after its
    retries) ends the run instead of going to the fallback solvers."""
    S, nlp, t0 = settings, NLP(problem), time.perf_counter()
    info: dict[str, Any] = {"settings": asdict(S)}
    # straight-line reach, shortest collision-free path reach T*v_max < L, the fixed path of T = 1
    cert = solver_certificate(problem)
    if cert is not None:
        info["certificate"] = cert
        return finalize(problem, nlp, problem.pack(initial_guess(problem, guess)), method="scp",
                        raw_status=Status.INFEASIBLE, message=certificate_message(cert), iterations=0,
                        elapsed=time.perf_counter() - t0, history=[], feas_tol=S.feas_tol, kkt_tol=S.kkt_tol, info=info)
    sub = ConvexSubproblem(nlp, solver=solver, polygon_sides=S.polygon_sides, solver_options=solver_options)
    info.update(subproblem_info(sub, S))
    z = problem.pack(initial_guess(problem, guess))
    dist = float(np.hypot(problem.goal[0] - problem.start[0], problem.goal[1] - problem.start[1]))
    run = Run(nlp, S, sub, Merit(nlp, sub.qp_form, S.polygon_sides), z, scale=max(dist, 1.0),
              delta=S.trust_radius if S.trust_radius is not None else max(dist / problem.steps, 1e-3),
              fallbacks=fallback_solvers(sub.solver, sub.qp_form) if solver_fallbacks else [],
              relaxed=relaxed_options(sub.solver, solver_options), store_iterates=store_iterates, t0=t0)
    # not in continuous mode: there the closest point moves with z and the fixed-point curvature misleads the model
    run.use_curv = S.second_order and sub.supports_curvature and nlp.checks.size > 0 and not nlp.checks.continuous
    status, message, it = iterate(run)
    info.update(run_info(run, it))
    if status == Status.ITERATION_LIMIT:
        run.lam = run.mu = run.own_report = None
    return finalize(problem, nlp, run.z, method="scp", raw_status=status, message=message,
                    iterations=it if run.history else 0, elapsed=time.perf_counter() - t0, history=run.history,
                    feas_tol=S.feas_tol, kkt_tol=S.kkt_tol, info=info, lam=run.lam, mu=run.mu, own_report=run.own_report)


def run_info(run: Run, it: int) -> dict:
    """What ``result.info`` says of a finished run: its times, rounds, subproblem path and final radius and weight."""
    sub = run.sub
    return {
        "cvxpy_wall_time_s": run.wall_time, "subproblem_wall_time_s": run.wall_time, "solver_time_s": run.solve_time,
        "rounds_all_runs": it,  # with restarts: the rounds of every run (``iterations`` is the returned run's)
        "subproblem_path": "direct" if sub.uses_direct_path() else "cvxpy",
        "second_order": bool(run.use_curv),  # the keep-out curvature term was available to the rounds
        "final_trust_radius": run.delta, "final_penalty_weight": run.w,
    }


def subproblem_info(sub: ConvexSubproblem, S: SCPSettings) -> dict:
    """What ``result.info`` says of the subproblem: solver, form, build time, cache hit, approximation."""
    info = {"solver": sub.solver, "form": "QP (speed cone -> inscribed polygon)" if sub.qp_form else "SOCP (exact speed cones)",
            "model_build_time_s": sub.build_time, "model_cache_hit": sub.cache_hit}
    if sub.qp_form:
        info["approximation"] = (
            f"speed limit ||d|| <= v_max replaced by an inscribed regular {S.polygon_sides}-gon "
            f"(conservative: steps are <= v_max; up to {1 - np.cos(np.pi / S.polygon_sides):.2%} of v_max lost)")
    return info


def fallback_solvers(solver: str, qp_form: bool = False) -> list[str]:
    """The solvers tried, in order, when the primary ``solver`` fails a round after its retries."""
    inst = set(installed_solvers())
    return [s for s in (("CLARABEL",) if qp_form else ("CLARABEL", "ECOS", "SCS")) if s in inst and s != solver]


def relaxed_options(solver: str, solver_options: dict | None) -> dict:
    """The primary solver's relaxed settings for a round's second try."""
    return {"CLARABEL": {"max_iter": 1000, "tol_gap_abs": 1e-8, "tol_gap_rel": 1e-8, "tol_feas": 1e-8},
            "OSQP": {"max_iter": max(50000, int((solver_options or {}).get("max_iter", 0) or 0)),
                     "eps_abs": 1e-6, "eps_rel": 1e-6}}.get(solver, {})


def penalty_cap_ending(nlp: Any, z: np.ndarray, viol: float, slack: float, w_max: float,
                       feas_tol: float) -> tuple[Status, str]:
    """The status of a run stalled at the penalty cap with positive subproblem slack, for one robot or a team:
    a feasible iterate is ``not_converged`` (inaccurate subproblem solves prove nothing), a violated one
    ``infeasible`` -- a local certificate only."""
    if not viol <= feas_tol:  # NaN too: only a measured feasible iterate is called feasible
        return Status.INFEASIBLE, (f"locally infeasible: SCP stalled at the penalty cap {w_max:.1e} with constraint "
                                   f"violation {viol:.3e} (slack {slack:.3e}); this is a local certificate only")
    # the endpoints too: at coordinates near 1e9 they come back 1-2 ulp off, above feas_tol
    ends = float(np.max(np.abs(nlp.eq(z))))
    off = f", endpoints off by {ends:.1e}" if ends > feas_tol else ""
    return Status.NOT_CONVERGED, (f"not converged: stalled at the penalty cap {w_max:.1e} with a feasible iterate "
                                  f"(max inequality violation {viol:.1e}{off}) but subproblem slack {slack:.3e} "
                                  "(inaccurate subproblem solves)")

def obstacle_free_radius(nlp: Any, z: np.ndarray) -> float:
    """Largest box half-width around ``z`` in which no linearized row can reach its boundary.

    A family's checked point moves at most ``motion * Delta`` within the box (``sqrt(2) Delta`` for a keep-out
    point), so with its smallest clearance ``d_min - R`` the box of half-width ``(d_min - R) / motion`` keeps
    every such row strictly satisfied: there the subproblem (exact cost and speed cones, those rows screened
    out) *is* the problem.  0 when some row is at or past its boundary; infinite without such rows.
    """
    free = np.inf
    for f in nlp.families():
        if not f.size:
            continue
        lin = f.linearize(z)
        free = min(free, float(np.min(lin.dist - lin.R)) / f.motion)
    return max(0.0, free * (1.0 - 1e-6)) if np.isfinite(free) else np.inf


def certified_as_is(nlp, z, last_duals, S):
    """(lam, mu, report) when ``z`` with the last accepted round's duals already passes the KKT check, else None."""
    d_obs, d_spd = last_duals
    mu_e = np.concatenate([d_spd, d_obs])
    lam_e = equality_multipliers(nlp, z, mu_e)
    rep = certify(nlp, z, lam_e, mu_e)
    return (lam_e, mu_e, rep) if rep.satisfied(S.kkt_tol, S.feas_tol) else None


def _no_worse(phi: float, phi_p: float, J: float, J_p: float) -> bool:
    """Whether a certified polish point (merit ``phi_p``, cost ``J_p``) may replace the iterate (``phi``, ``J``):
    its merit is not higher, or its cost is lower (a certified point may violate rows by up to ``feas_tol``,
    which the merit charges at the penalty weight)."""
    return phi_p <= phi + 1e-9 * (1 + abs(phi)) or J_p < J - 1e-12 * (1 + abs(J))


def try_polish(nlp, z, mu_sub, act, S, merit, w, phi, scale, events, rounds=6, budget=None):
    """Active-set Newton from ``z``; returns (z, phi, lam, mu, report) when it yields a
    certified KKT point that is no worse than ``z`` (:func:`_no_worse`), else None (reason in ``events``)."""
    lam0 = equality_multipliers(nlp, z, mu_sub)
    # the move limit keeps Newton in the basin of the iterate's local minimum; a convex program has only the
    # global one, and Newton may go as far as it needs
    max_move = np.inf if nlp.convex else 0.1 * scale
    out = polish(nlp, z, lam0, mu_sub, active=act, feas_tol=S.feas_tol, max_move=max_move, rounds=rounds, budget=budget,
                 rules=S.polish_rules)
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




__all__ = ["SCPSettings", "Round", "Run", "iterate", "run_scp", "format_history"]
