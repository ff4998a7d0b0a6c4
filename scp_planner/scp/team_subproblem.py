"""The convex subproblem of one multi-robot SCP round: one CVXPY program for all robots.

Built once (DPP, parameters carry the linearization, trust region and penalty)::

    min  sum_r J_r(z_r) + w * (sum s_spd + sum s_geo)
    s.t. x^r_0 = start_r, x^r_T = goal_r                          (every robot)
         ||x^r_{t+1} - x^r_t||_2 <= v_r + s_spd                     (exact speed cones)
         g_k(z_ref) + grad g_k(z_ref) . (z - z_ref) <= s_geo_k      (keep-out and separation rows)
         |z - z_ref| <= Delta,   s >= 0

Keep-out rows linearize to ``n . (p - c) >= R`` as in :mod:`scp_planner.scp.subproblem`;
a separation row linearizes to ``n . (p_a(t) - p_b(t)) >= d`` -- the other robot
is a moving centre, and both robots move in the same program.  Only conic
solvers are accepted (the speed cones stay exact).
"""

from __future__ import annotations

import time
import warnings

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from scp_planner.nlp.team import MultiNLP
from scp_planner.scp.subproblem import DEFAULT_SOLVER_OPTIONS, QP_ONLY_SOLVERS, SubproblemSolution, resolve_solver


class MultiSubproblem:
    """Parametrized CVXPY subproblem of a :class:`~scp_planner.nlp.team.MultiNLP`.

    Parameters
    ----------
    nlp : MultiNLP
    solver : str
        A conic CVXPY solver (default Clarabel).
    solver_options : dict, optional
        Overrides of :data:`scp_planner.scp.subproblem.DEFAULT_SOLVER_OPTIONS`.
    """

    def __init__(self, nlp: MultiNLP, solver: str = "CLARABEL", solver_options: dict | None = None):
        self.nlp = nlp
        self.solver = resolve_solver(solver)
        if self.solver in QP_ONLY_SOLVERS:
            raise ValueError(f"solver: {self.solver} takes only QPs; multi-robot SCP needs a conic solver (e.g. CLARABEL)")
        self.options = dict(DEFAULT_SOLVER_OPTIONS.get(self.solver, {}))
        if solver_options:
            self.options.update(solver_options)
        t0 = time.perf_counter()
        self._build()
        self.build_time = time.perf_counter() - t0

    def _build(self) -> None:
        nlp = self.nlp
        R, T = nlp.R, nlp.T
        pb = nlp.problem
        q0 = nlp.robot_nlps[0]
        z = cp.Variable(nlp.n, name="z")
        self.z = z
        self.z_ref = cp.Parameter(nlp.n, name="z_ref")
        self.delta = cp.Parameter(nonneg=True, name="trust_radius")
        self.weight = cp.Parameter(nonneg=True, name="penalty_weight")
        eye2R = sp.identity(2 * R, format="csr")
        D1 = sp.kron(eye2R, q0.D1, format="csr")
        cost = cp.sum_squares(D1 @ z)
        if pb.beta > 0 and T >= 2:
            cost = cost + pb.beta * cp.sum_squares(sp.kron(eye2R, q0.D2, format="csr") @ z)
        self.cost_expr = cost
        Zn = sp.csr_matrix(q0.D1.shape)
        Sx = sp.kron(sp.identity(R), sp.hstack([q0.D1, Zn]), format="csr")
        Sy = sp.kron(sp.identity(R), sp.hstack([Zn, q0.D1]), format="csr")
        self.s_spd = cp.Variable(nlp.n_speed, nonneg=True, name="s_speed")
        self.speed_con = cp.SOC(nlp.v_rows + self.s_spd, cp.vstack([Sx @ z, Sy @ z]), axis=0)
        cons = [
            nlp.A_eq @ z == nlp.b_eq,
            z - self.z_ref <= self.delta,
            self.z_ref - z <= self.delta,
            self.speed_con,
        ]
        slack = cp.sum(self.s_spd)
        self.geo_con = None
        self.s_geo = None
        m = nlp.n_geo
        if m:
            idx, _, _ = nlp.geometric_rows(np.zeros(nlp.n))  # the sparsity pattern does not depend on z
            self.idx = idx
            self.coef = [cp.Parameter(m, name=f"coef{j}") for j in range(8)]
            self.rhs = cp.Parameter(m, name="rhs")
            self.s_geo = cp.Variable(m, nonneg=True, name="s_geo")
            lin = sum(cp.multiply(self.coef[j], z[idx[:, j]]) for j in range(8))
            self.geo_con = lin - self.s_geo <= self.rhs
            cons.append(self.geo_con)
            slack = slack + cp.sum(self.s_geo)
        self.prob = cp.Problem(cp.Minimize(cost + self.weight * slack), cons)
        if not self.prob.is_dpp():  # pragma: no cover - a modelling bug
            raise RuntimeError("internal error: multi-robot SCP subproblem is not DPP")

    def update(self, z_ref: np.ndarray, delta: float, weight: float) -> None:
        """Linearize keep-out and separation rows at ``z_ref``; set trust region and penalty."""
        self.z_ref.value = np.asarray(z_ref, dtype=float)
        self.delta.value = float(delta)
        self.weight.value = float(weight)
        if self.geo_con is not None:
            idx, coef, g = self.nlp.geometric_rows(z_ref)
            for j in range(8):
                self.coef[j].value = coef[:, j]
            # g + coef.(u - u_ref) <= s   <=>   coef.u - s <= coef.u_ref - g
            self.rhs.value = np.einsum("kj,kj->k", coef, z_ref[idx]) - g

    def solve(self, solver: str | None = None, options: dict | None = None) -> SubproblemSolution:
        """Solve with the current parameter values; never raises for solver trouble."""
        name = solver or self.solver
        opts = dict(self.options if name == self.solver else DEFAULT_SOLVER_OPTIONS.get(name, {}))
        if options:
            opts.update(options)
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                self.prob.solve(solver=name, warm_start=True, **opts)
            status = self.prob.status
        except (cp.error.SolverError, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            status = f"error: {type(exc).__name__}: {exc}"
        wall = time.perf_counter() - t0
        stats = getattr(self.prob, "solver_stats", None)
        st = float(getattr(stats, "solve_time", None) or 0.0) if stats is not None else 0.0
        ok = status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and self.z.value is not None
        if not ok:
            return SubproblemSolution(False, str(status), None, None, None, np.nan, None, None, st, wall, name, path="cvxpy")
        z = np.asarray(self.z.value, dtype=float)
        s_spd = np.maximum(self.s_spd.value, 0.0)
        s_geo = np.maximum(self.s_geo.value, 0.0) if self.s_geo is not None else np.zeros(0)
        model = self.nlp.objective(z) + self.weight.value * (float(s_spd.sum()) + float(s_geo.sum()))
        if not (np.all(np.isfinite(z)) and np.isfinite(model)):
            return SubproblemSolution(False, "nonfinite", None, None, None, np.nan, None, None, st, wall, name, path="cvxpy")
        d_geo = (np.maximum(np.asarray(self.geo_con.dual_value, dtype=float), 0.0)
                 if self.geo_con is not None else np.zeros(0))
        dv = self.speed_con.dual_value
        if dv is None:
            d_spd = np.zeros(self.nlp.n_speed)
        else:
            t_dual = np.asarray(dv[0] if isinstance(dv, (list, tuple)) else dv, dtype=float).ravel()
            d_spd = np.maximum(t_dual[: self.nlp.n_speed], 0.0)
        return SubproblemSolution(True, str(status), z, s_geo, s_spd, model, d_geo, d_spd, st, wall, name, path="cvxpy")
