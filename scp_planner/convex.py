"""The convex subproblem of one SCP round, posed in CVXPY and built once.

Per problem we build a DPP-compliant ``cp.Problem`` whose *parameters* carry
everything that changes between rounds (the linearization, the trust region
centre and radius, the penalty weight); each round only assigns parameter
values and re-solves.  Parameters enter as vectors multiplied elementwise with
affine expressions, so the DPP compile stays linear in problem size.

Subproblem (all exact except the linearized keep-outs)::

    min  J(z) + w * (sum s_obs + sum s_spd)
    s.t. x_0 = start, x_T = goal
         ||x_{t+1} - x_t||_2 <= v_max + s_spd_t                (SOC form)
         a_j . (x_{t+1} - x_t) <= v_max cos(pi/N) + s_spd_t    (QP form: inscribed N-gon)
         n_k . ((1-a_k) x_i + a_k x_{i+1} - c_k) >= R_k - s_obs_k  (linearized keep-out)
         |z - z_ref| <= Delta                                 (trust region, inf-norm box)
         s >= 0

The trust region is an infinity-norm box: it is linear (so the QP form stays a
QP), separable per coordinate, and it bounds the Euclidean motion of every point
by ``sqrt(2) * Delta``, which the screening and the ratio test rely on.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from .nlp import NLP

#: solvers that take only QPs: the speed cone is replaced by an inscribed polygon
QP_ONLY_SOLVERS = {"OSQP", "PIQP", "PROXQP", "DAQP", "QPALM", "HIGHS", "CVXOPT_QP"}

DEFAULT_SOLVER_OPTIONS: dict[str, dict] = {
    "CLARABEL": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10, "max_iter": 200},
    "OSQP": {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iter": 50000, "polishing": True, "verbose": False},
    "SCS": {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iters": 100000},
    "ECOS": {"abstol": 1e-9, "reltol": 1e-9, "feastol": 1e-9},
}


def installed_solvers() -> list[str]:
    return list(cp.installed_solvers())


def resolve_solver(name: str) -> str:
    """Canonical CVXPY solver name or ``ValueError`` naming the field."""
    if not isinstance(name, str):
        raise ValueError(f"solver: expected a solver name, got {name!r}")
    up = name.upper()
    inst = installed_solvers()
    if up not in inst:
        raise ValueError(f"solver: {name!r} is not an installed CVXPY solver (installed: {', '.join(inst)})")
    return up


@dataclass
class SubproblemSolution:
    """Outcome of one convex solve."""

    ok: bool
    status: str
    z: np.ndarray | None
    s_obs: np.ndarray | None
    s_spd: np.ndarray | None
    model_value: float  # J(z) + w * sum(slack) at the solution
    dual_obs: np.ndarray | None
    dual_spd: np.ndarray | None
    solve_time: float  # the solver's own time
    wall_time: float  # wall time of problem.solve (CVXPY overhead included)
    solver: str


class ConvexSubproblem:
    """The parametrized CVXPY subproblem for one :class:`~scp_planner.nlp.NLP`.

    Parameters
    ----------
    nlp : NLP
    solver : str
        CVXPY solver name (default Clarabel).
    polygon_sides : int
        Sides of the inscribed polygon replacing the speed cone for QP-only solvers.
    solver_options : dict, optional
        Overrides of :data:`DEFAULT_SOLVER_OPTIONS` for this solver.
    """

    def __init__(self, nlp: NLP, solver: str = "CLARABEL", polygon_sides: int = 16, solver_options: dict | None = None):
        self.nlp = nlp
        self.solver = resolve_solver(solver)
        self.qp_form = self.solver in QP_ONLY_SOLVERS
        if not (isinstance(polygon_sides, int) and polygon_sides >= 3):
            raise ValueError(f"polygon_sides: must be an integer >= 3, got {polygon_sides!r}")
        self.polygon_sides = polygon_sides
        self.options = dict(DEFAULT_SOLVER_OPTIONS.get(self.solver, {}))
        if solver_options:
            self.options.update(solver_options)
        t0 = time.perf_counter()
        self._build()
        self.build_time = time.perf_counter() - t0
        self.compiled = False

    # ------------------------------------------------------------------ model
    def _build(self) -> None:
        nlp = self.nlp
        pb = nlp.problem
        N, T = nlp.N, nlp.T
        m = nlp.checks.size
        x = cp.Variable(N, name="x")
        y = cp.Variable(N, name="y")
        s_spd = cp.Variable(T, nonneg=True, name="s_speed")
        self.x, self.y, self.s_spd = x, y, s_spd
        self.x_ref = cp.Parameter(N, name="x_ref")
        self.y_ref = cp.Parameter(N, name="y_ref")
        self.delta = cp.Parameter(nonneg=True, name="trust_radius")
        self.weight = cp.Parameter(nonneg=True, name="penalty_weight")
        D1, D2 = nlp.D1, nlp.D2
        dx, dy = D1 @ x, D1 @ y
        cost = cp.sum_squares(dx) + cp.sum_squares(dy)
        if pb.beta > 0 and T >= 2:
            cost = cost + pb.beta * (cp.sum_squares(D2 @ x) + cp.sum_squares(D2 @ y))
        self.cost_expr = cost
        slack_sum = cp.sum(s_spd)
        cons = [
            x[0] == pb.start[0], y[0] == pb.start[1], x[T] == pb.goal[0], y[T] == pb.goal[1],
            x - self.x_ref <= self.delta, self.x_ref - x <= self.delta,
            y - self.y_ref <= self.delta, self.y_ref - y <= self.delta,
        ]
        v = pb.v_max
        if self.qp_form:
            K = self.polygon_sides
            th = 2 * np.pi * np.arange(K) / K
            C, S = np.cos(th), np.sin(th)
            # every face: cos(th) dx + sin(th) dy <= v cos(pi/K) + s
            face = np.outer(C, np.ones(T))
            self.speed_con = cp.multiply(face, cp.vstack([dx] * K)) + cp.multiply(
                np.outer(S, np.ones(T)), cp.vstack([dy] * K)
            ) <= v * np.cos(np.pi / K) + cp.vstack([s_spd] * K)
        else:
            self.speed_con = cp.SOC(v + s_spd, cp.vstack([dx, dy]), axis=0)
        cons.append(self.speed_con)
        self.obs_con = None
        if m:
            s_obs = cp.Variable(m, nonneg=True, name="s_obs")
            self.s_obs = s_obs
            i0 = nlp.checks.seg
            i1 = np.minimum(i0 + 1, T)
            self.u0x = cp.Parameter(m, name="u0x")
            self.u1x = cp.Parameter(m, name="u1x")
            self.u0y = cp.Parameter(m, name="u0y")
            self.u1y = cp.Parameter(m, name="u1y")
            self.rhs = cp.Parameter(m, name="rhs")
            lin = (
                cp.multiply(self.u0x, x[i0]) + cp.multiply(self.u1x, x[i1])
                + cp.multiply(self.u0y, y[i0]) + cp.multiply(self.u1y, y[i1])
            )
            self.obs_con = lin + s_obs >= self.rhs
            cons.append(self.obs_con)
            slack_sum = slack_sum + cp.sum(s_obs)
        else:
            self.s_obs = None
        self.prob = cp.Problem(cp.Minimize(cost + self.weight * slack_sum), cons)
        if not self.prob.is_dpp():  # pragma: no cover - a modelling bug
            raise RuntimeError("internal error: SCP subproblem is not DPP")

    # ------------------------------------------------------------------ update / solve
    def update(self, z_ref: np.ndarray, delta: float, weight: float) -> None:
        """Linearize the keep-out rows at ``z_ref`` and set the trust region and penalty."""
        nlp = self.nlp
        N = nlp.N
        self.x_ref.value = z_ref[:N]
        self.y_ref.value = z_ref[N:]
        self.delta.value = float(delta)
        self.weight.value = float(weight)
        if self.obs_con is not None:
            geo = nlp.check_points(z_ref)
            a, n, c = geo["alpha"], geo["n"], geo["c"]
            self.u0x.value = (1 - a) * n[:, 0]
            self.u1x.value = a * n[:, 0]
            self.u0y.value = (1 - a) * n[:, 1]
            self.u1y.value = a * n[:, 1]
            # n.(p - c) >= R  <=>  n.p >= R + n.c
            self.rhs.value = nlp.checks.R + np.einsum("ij,ij->i", n, c)

    def solve(self, solver: str | None = None, options: dict | None = None) -> SubproblemSolution:
        """Solve with the current parameter values (warm structures kept by CVXPY)."""
        name = solver or self.solver
        opts = dict(self.options if name == self.solver else DEFAULT_SOLVER_OPTIONS.get(name, {}))
        if options:
            opts.update(options)
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # inaccuracy is reported through the status
                self.prob.solve(solver=name, warm_start=True, **opts)
            status = self.prob.status
        except (cp.error.SolverError, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            status = f"error: {type(exc).__name__}: {exc}"
        wall = time.perf_counter() - t0
        self.compiled = True
        stats = getattr(self.prob, "solver_stats", None)
        st = float(getattr(stats, "solve_time", None) or 0.0) if stats is not None else 0.0
        ok = status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and self.x.value is not None
        if not ok:
            return SubproblemSolution(False, str(status), None, None, None, np.nan, None, None, st, wall, name)
        z = np.concatenate([self.x.value, self.y.value])
        s_spd = np.maximum(self.s_spd.value, 0.0)
        s_obs = np.maximum(self.s_obs.value, 0.0) if self.s_obs is not None else np.zeros(0)
        cost = self.nlp.objective(z)
        model = cost + self.weight.value * (float(s_spd.sum()) + float(s_obs.sum()))
        d_obs = np.maximum(np.asarray(self.obs_con.dual_value, dtype=float), 0.0) if self.obs_con is not None else np.zeros(0)
        d_spd = self._speed_duals()
        if not (np.all(np.isfinite(z)) and np.isfinite(model)):
            return SubproblemSolution(False, "nonfinite", None, None, None, np.nan, None, None, st, wall, name)
        return SubproblemSolution(True, str(status), z, s_obs, s_spd, model, d_obs, d_spd, st, wall, name)

    def _speed_duals(self) -> np.ndarray:
        T = self.nlp.T
        dv = self.speed_con.dual_value
        if dv is None:
            return np.zeros(T)
        if self.qp_form:
            # sum of the face multipliers of each step, as a multiplier of ||d|| <= v
            return np.maximum(np.asarray(dv, dtype=float), 0.0).sum(axis=0)
        t_dual = np.asarray(dv[0] if isinstance(dv, (list, tuple)) else dv, dtype=float).ravel()
        return np.maximum(t_dual[:T], 0.0)
