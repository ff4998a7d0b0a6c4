"""The stacked nonlinear program of a :class:`~scp_planner.model.team.MultiProblem`.

Same interface and sign convention as :class:`scp_planner.nlp.program.NLP` (so
:func:`scp_planner.verify.kkt.certify` and :func:`scp_planner.scp.polish.polish` work on it
unchanged)::

    minimise sum_r f_r(z_r)   subject to   h(z) = 0,   g(z) <= 0.

Inequality rows, in order: the speed rows of robot 0, 1, ... (``T`` each, as in
:mod:`scp_planner.nlp.program`); the keep-out rows of robot 0, 1, ... (each robot's
:class:`~scp_planner.nlp.families.circle.CircleKeepout` at its block); the separation rows
(:mod:`scp_planner.nlp.families.separation`).
"""

from __future__ import annotations

import copy

import numpy as np
import scipy.sparse as sp

from scp_planner.model.team import MultiProblem
from scp_planner.nlp.families.separation import PairSeparation, local_gradient
from scp_planner.nlp.interface import QuadraticCostWithEnds, SpeedPattern
from scp_planner.nlp.program import NLP


class MultiNLP(QuadraticCostWithEnds):
    """Cost, constraints and derivatives of a multi-robot problem (analytic, sparse); a
    :class:`~scp_planner.nlp.interface.Program` without one robot's row layout (general sparse paths)."""

    robot_layout = False
    convex = False  # separation rows are never convex

    def __init__(self, problem: MultiProblem):
        self.problem = problem
        self.robot_nlps = [NLP(p) for p in problem.robot_problems()]
        R, T = problem.n_robots, problem.steps
        self.R, self.T, self.N = R, T, T + 1
        self.nr = 2 * self.N
        self.n = R * self.nr
        self.offsets = np.arange(R) * self.nr
        self.H_f = sp.block_diag([q.H_f for q in self.robot_nlps], format="csr")
        self.hf_absmax = max((q.hf_absmax for q in self.robot_nlps), default=0.0)
        self.A_eq = sp.block_diag([q.A_eq for q in self.robot_nlps], format="csr")
        self.b_eq = np.concatenate([q.b_eq for q in self.robot_nlps])
        self.v_rows = np.repeat([q.problem.v_max for q in self.robot_nlps], T)
        self.n_speed = R * T
        self.Q = self.robot_nlps[0].Q  # one T and beta for the team
        self.speed_pattern = SpeedPattern.of_robots(self.N, [q.problem.v_max for q in self.robot_nlps])
        self.keepout_sizes = [q.checks.size for q in self.robot_nlps]
        self.n_keepout = int(sum(self.keepout_sizes))
        self.separation = PairSeparation(problem)
        self.sep = self.separation.sep
        self.n_sep = self.separation.size
        self.keepouts = []  # each robot's keep-out family at its block of z
        for r, q in enumerate(self.robot_nlps):
            ko = copy.copy(q.keepout)
            ko.offset = int(self.offsets[r])
            self.keepouts.append(ko)
        self.n_geo = self.n_keepout + self.n_sep
        self.m = self.n_speed + self.n_geo

    # ----------------------------------------------------------- blocks
    def block(self, z: np.ndarray, r: int) -> np.ndarray:
        return z[self.offsets[r] : self.offsets[r] + self.nr]

    # ----------------------------------------------------------- objective
    def objective(self, z: np.ndarray) -> float:
        return float(sum(q.objective(self.block(z, r)) for r, q in enumerate(self.robot_nlps)))

    def gradient(self, z: np.ndarray) -> np.ndarray:
        return np.concatenate([q.gradient(self.block(z, r)) for r, q in enumerate(self.robot_nlps)])

    # ----------------------------------------------------------- geometry
    def families(self) -> list:
        """The linearized row families, in row order after the speed rows (the subproblem reads these)."""
        return [f for f in (*self.keepouts, self.separation) if f.size]

    def geometric_values(self, z: np.ndarray) -> np.ndarray:
        """The keep-out and separation rows ``g(z)`` (after the speed rows)."""
        g = [ko.checks.R - ko.check_points(ko.block(z))["dist"] for ko in self.keepouts if ko.size]
        if self.n_sep:
            g.append(self.separation.values(self.separation.points(z)))
        return np.concatenate(g) if g else np.zeros(0)

    def _geometric_triplets(self, z: np.ndarray) -> tuple[list, list, list]:
        """``(rows, cols, vals)`` lists of the keep-out and separation rows' Jacobian entries (global rows)."""
        rows, cols, vals = [], [], []
        r0 = self.n_speed
        for ko in self.keepouts:
            if not ko.size:
                continue
            geo = ko.check_points(ko.block(z))
            a, n = geo["alpha"], geo["n"]
            k = r0 + np.arange(ko.size)
            rows.append(np.repeat(k, 4))
            cols.append(ko.cols.ravel())
            vals.append(np.stack([-(1 - a) * n[:, 0], -a * n[:, 0], -(1 - a) * n[:, 1], -a * n[:, 1]], axis=1).ravel())
            r0 += ko.size
        if self.n_sep:
            s = self.separation.points(z)
            rows.append(np.repeat(r0 + np.arange(self.n_sep), 8))
            cols.append(self.separation.cols.ravel())
            vals.append(local_gradient(s["alpha"], s["n"]).ravel())
        return rows, cols, vals

    # ----------------------------------------------------------- inequalities
    def speed_rows(self, z: np.ndarray) -> np.ndarray:
        Z = np.asarray(z, dtype=float).reshape(self.R, 2, self.N)
        d = np.diff(Z, axis=2)  # (R, 2, T)
        v = self.v_rows
        return ((d[:, 0] ** 2 + d[:, 1] ** 2).ravel() - v * v) / (2 * v)

    def ineq(self, z: np.ndarray) -> np.ndarray:
        """All inequality rows ``g(z)`` (speed, keep-out, separation)."""
        return np.concatenate([self.speed_rows(z), self.geometric_values(z)])

    def ineq_jac(self, z: np.ndarray) -> sp.csr_matrix:
        """Sparse Jacobian of ``g`` (m x n)."""
        T, N, R = self.T, self.N, self.R
        Z = np.asarray(z, dtype=float).reshape(R, 2, N)
        d = np.diff(Z, axis=2) / self.v_rows.reshape(R, 1, T)
        rows, cols, vals = [], [], []
        t = np.arange(T)
        for r in range(R):
            k = r * T + t
            off = self.offsets[r]
            rows += [k, k, k, k]
            cols += [off + t + 1, off + t, off + N + t + 1, off + N + t]
            vals += [d[r, 0], -d[r, 0], d[r, 1], -d[r, 1]]
        gr, gc, gv = self._geometric_triplets(z)
        rows += gr
        cols += gc
        vals += gv
        return sp.csr_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(self.m, self.n)
        )

    def constraint_labels(self, rows: np.ndarray | None = None) -> list[str]:
        """Human-readable name of every inequality row (or of the given row indices)."""
        if rows is not None:
            every = self.constraint_labels()
            return [every[int(i)] for i in rows]
        labels = [f"robot[{r}].speed[{t}]" for r in range(self.R) for t in range(self.T)]
        for r, q in enumerate(self.robot_nlps):
            labels += [f"robot[{r}].{s}" for s in q.constraint_labels()[self.T :]]
        sp_ = self.sep
        for a, b, s, al in zip(sp_.a, sp_.b, sp_.seg, sp_.alpha):
            where = f"segment[{s}]" if sp_.continuous else f"point[t={s + al:.4g}]"
            labels.append(f"separation[{a},{b}]@{where}")
        return labels

    def row_slices(self) -> dict[str, slice]:
        """Row ranges of the three row groups."""
        s0, s1 = self.n_speed, self.n_speed + self.n_keepout
        return {"speed": slice(0, s0), "keepout": slice(s0, s1), "separation": slice(s1, self.m)}

    # ----------------------------------------------------------- Lagrangian
    def lagrangian_gradient(self, z: np.ndarray, lam: np.ndarray, mu: np.ndarray) -> np.ndarray:
        return self.gradient(z) + self.A_eq.T @ lam + self.ineq_jac(z).T @ mu

    def lagrangian_hessian(self, z: np.ndarray, mu: np.ndarray) -> sp.csr_matrix:
        """Hessian of L in z: each robot's own (cost, speed, keep-out) plus separation rows
        (analytic at fixed fraction; continuous mode by central differences of the local
        gradient, as in ``nlp.py``)."""
        mu = np.asarray(mu, dtype=float)
        T = self.T
        blocks = []
        ko = self.n_speed
        for r, q in enumerate(self.robot_nlps):
            mr = np.concatenate([mu[r * T : (r + 1) * T], mu[ko : ko + q.checks.size]])
            ko += q.checks.size
            blocks.append(q.lagrangian_hessian(self.block(z, r), mr))
        H = sp.block_diag(blocks, format="csr")
        ms = mu[self.n_speed + self.n_keepout :]
        if self.n_sep and np.any(ms != 0):
            idx, Hloc = self.separation.cols, self.separation.local_hessians(z)
            rows = np.repeat(idx, 8, axis=1).ravel()
            cols = np.tile(idx, (1, 8)).ravel()
            vals = (ms[:, None, None] * Hloc).ravel()
            H = H + sp.csr_matrix((vals, (rows, cols)), shape=(self.n, self.n))
        return H.tocsr()

    def ineq_jac_triplets(self, z: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(row, col, value)`` of the Jacobian rows ``rows``, from the sparse Jacobian."""
        G = sp.coo_matrix(self.ineq_jac(z)[rows])
        return G.row, G.col, G.data

    # ----------------------------------------------------------- active-set helper
    def dedupe_active(self, z: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Drop rows whose gradient duplicates another's (continuous mode: the closest
        point of segments i and i+1 can both be waypoint i+1)."""
        rows = np.unique(np.asarray(rows, dtype=int))
        if self.problem.collision.mode != "continuous" or rows.size == 0:
            return rows
        keep, seen = [], set()
        ko_geo = [q.check_points(self.block(z, r)) if q.checks.size else None for r, q in enumerate(self.robot_nlps)]
        ko_start = np.cumsum([0] + self.keepout_sizes)
        sep_geo = self.separation.points(z) if self.n_sep else None
        for row in rows:
            k = row - self.n_speed
            if k < 0:
                keep.append(row)
                continue
            if k < self.n_keepout:
                r = int(np.searchsorted(ko_start, k, side="right") - 1)
                j = k - ko_start[r]
                geo, a = ko_geo[r], ko_geo[r]["alpha"][j]
                ident: tuple = ("ko", r, int(self.robot_nlps[r].checks.obs[j]))
                i0 = int(geo["i0"][j])
                tan = self.robot_nlps[r].checks.tangent
                if tan is not None and tan[j]:  # a tangent row's normal is its own: never a duplicate
                    keep.append(row)
                    continue
            else:
                j = k - self.n_keepout
                a = sep_geo["alpha"][j]
                ident = ("sep", int(self.sep.a[j]), int(self.sep.b[j]))
                i0 = int(sep_geo["i0"][j])
            if a <= 0.0 or a >= 1.0:
                key = ident + (i0 + (1 if a >= 1.0 else 0),)
                if key in seen:
                    continue
                seen.add(key)
            keep.append(row)
        return np.array(keep, dtype=int)
