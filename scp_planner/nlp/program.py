"""The nonlinear program behind a :class:`~scp_planner.model.problem.Problem`.

One sign convention everywhere::

    minimise f(z)   subject to   h(z) = 0,   g(z) <= 0,
    L(z, lam, mu) = f(z) + lam . h(z) + mu . g(z).

Constraint rows of ``g``, in order:

* ``T`` speed rows  ``g_t = (||d_t||^2 - v^2) / (2 v)`` with ``d_t = x_{t+1} - x_t``.
  Smooth everywhere, zero exactly when ``||d_t|| = v``, and at an active row its
  gradient equals that of ``||d_t|| - v`` -- so its multiplier is the multiplier
  of the plain norm constraint.
* keep-out rows of :mod:`scp_planner.nlp.families.circle` (signed distance to each inflated circle at
  each checked point, or to each segment in continuous mode), in the family's order.
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.sparse as sp

from scp_planner.model.problem import Problem
from scp_planner.nlp.families.circle import CheckSet, CircleKeepout
from scp_planner.nlp.families.speed import SpeedLimit
from scp_planner.nlp.interface import SpeedPattern
from scp_planner.nlp.stacked import StackedProgram


def difference_matrices(T: int) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """First (T x T+1) and second ((T-1) x T+1) difference matrices."""
    n = T + 1
    D1 = sp.diags([-np.ones(T), np.ones(T)], [0, 1], shape=(T, n), format="csr")
    if T >= 2:
        D2 = sp.diags([np.ones(T - 1), -2 * np.ones(T - 1), np.ones(T - 1)], [0, 1, 2], shape=(T - 1, n), format="csr")
    else:
        D2 = sp.csr_matrix((0, n))
    return D1, D2


@functools.lru_cache(maxsize=32)
def _cost_matrices(T: int, beta: float) -> tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix, sp.csr_matrix]:
    """``D1, D2, Q = D1^T D1 + beta D2^T D2`` and the cost Hessian ``H_f = diag(2Q, 2Q)``
    (cached per ``(T, beta)``: a sweep or a global search builds many NLPs of one shape)."""
    D1, D2 = difference_matrices(T)
    Q = (D1.T @ D1 + beta * (D2.T @ D2)).tocsr()
    return D1, D2, Q, sp.block_diag([2 * Q, 2 * Q], format="csr")


@functools.lru_cache(maxsize=32)
def _hf_absmax(T: int, beta: float) -> float:
    """Largest |entry| of ``H_f`` (cached with it)."""
    H = _cost_matrices(T, beta)[3]
    return float(np.max(np.abs(H.data))) if H.nnz else 0.0




@functools.lru_cache(maxsize=32)
def _endpoint_matrix(T: int) -> sp.csr_matrix:
    """``A_eq`` (4 x 2(T+1)): rows x_0, y_0, x_T, y_T (cached per ``T``; read-only)."""
    N = T + 1
    return sp.csr_matrix((np.ones(4), ([0, 1, 2, 3], [0, N, T, N + T])), shape=(4, 2 * N))


@functools.lru_cache(maxsize=32)
def cost_hessian_triplets(T: int, beta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``H_f`` as (row, col, value) triplets in z coordinates (cached per ``(T, beta)``; read-only)."""
    H = sp.coo_matrix(_cost_matrices(T, beta)[3])
    out = (H.row.astype(np.int64), H.col.astype(np.int64), H.data.copy())
    for a in out:
        a.flags.writeable = False
    return out


class NLP(StackedProgram):
    """Cost, constraints and derivatives of a problem (analytic, sparse); a
    :class:`~scp_planner.nlp.interface.Program` with one robot's row layout.  The rows are the
    :class:`~scp_planner.nlp.stacked.StackedProgram` of its speed limit and circle keep-out families; the
    numerical methods are written for this layout (fast paths), labels and de-duplication are the stack's."""

    robot_layout = True

    def __init__(self, problem: Problem):
        self.problem = problem
        T = problem.steps
        self.T = T
        self.N = T + 1
        self.n = 2 * self.N
        # shared by every NLP of the same (T, beta): treat as read-only
        self.D1, self.D2, self.Q, self.H_f = _cost_matrices(T, float(problem.beta))
        #: largest |entry| of H_f (the polish's rounding floor scales with it)
        self.hf_absmax = _hf_absmax(T, float(problem.beta))
        self.keepout = CircleKeepout(problem)
        # equality constraints: x_0, y_0, x_T, y_T
        self.A_eq = _endpoint_matrix(T)
        self.b_eq = np.array([problem.start[0], problem.start[1], problem.goal[0], problem.goal[1]])
        self.n_speed = T
        self.m = T + self.checks.size
        self.speed_pattern = SpeedPattern.of_robots(self.N, [problem.v_max])
        self.rows, self.prefixes = [SpeedLimit(T, problem.v_max), self.keepout], ["", ""]

    @property
    def checks(self) -> CheckSet:
        """The keep-out rows (see :class:`~scp_planner.nlp.families.circle.CheckSet`)."""
        return self.keepout.checks

    def families(self) -> list[CircleKeepout]:
        """The linearized row families, in row order after the speed rows (the subproblem reads these)."""
        return [self.keepout] if self.keepout.size else []

    def restricted(self, rows: np.ndarray) -> NLP:
        """A view with only the keep-out rows ``rows`` (indices into the keep-out block; the
        speed rows and everything else are shared).  Used where a method works near the
        boundary (the polish): rows far from it cost time and cannot change the answer
        there, and the caller re-checks every row of the full problem afterwards."""
        rows = np.asarray(rows, dtype=int)
        view = object.__new__(NLP)
        view.__dict__.update(self.__dict__)
        view.keepout = self.keepout.restricted(rows)
        view.rows = [self.rows[0], view.keepout]
        view.m = self.T + rows.size
        return view

    def check_points(self, z: np.ndarray) -> dict[str, np.ndarray]:
        """The keep-out geometry at ``z`` (:meth:`~scp_planner.nlp.families.circle.CircleKeepout.check_points`)."""
        return self.keepout.check_points(z)

    def keepout_local_hessians(self, z: np.ndarray, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Per keep-out row (all, or ``rows``): its 4 variable indices (x_i0, x_i1, y_i0, y_i1) and 4x4 Hessian."""
        return self.keepout.local_hessians(z, rows)

    @property
    def convex(self) -> bool:
        """No keep-out rows: a quadratic cost and speed cones."""
        return self.checks.size == 0

    # ----------------------------------------------------------- objective
    def objective(self, z: np.ndarray) -> float:
        """``sum ||d_t||^2 + beta sum ||a_t||^2`` (= ``x^T Q x + y^T Q y``), by differences."""
        P = np.asarray(z, dtype=float).reshape(2, self.N)
        d1 = P[:, 1:] - P[:, :-1]  # np.diff's arithmetic without its per-call overhead (hot at small T)
        J = float(np.einsum("ij,ij->", d1, d1))
        if self.T >= 2 and self.problem.beta:
            d2 = d1[:, 1:] - d1[:, :-1]
            J += float(self.problem.beta) * float(np.einsum("ij,ij->", d2, d2))
        return J

    def gradient(self, z: np.ndarray) -> np.ndarray:
        """``2 Q x, 2 Q y`` by differences: ``D^T v`` is minus the difference of ``v`` padded with zeros."""
        P = np.asarray(z, dtype=float).reshape(2, self.N)
        d1 = P[:, 1:] - P[:, :-1]
        e = np.zeros((2, self.N + 1))
        e[:, 1:-1] = d1
        g = e[:, :-1] - e[:, 1:]
        if self.T >= 2 and self.problem.beta:
            e2 = np.zeros((2, self.N + 2))
            e2[:, 2:-2] = d1[:, 1:] - d1[:, :-1]
            a = e2[:, 1:] - e2[:, :-1]
            g += float(self.problem.beta) * (a[:, 1:] - a[:, :-1])
        return 2.0 * g.ravel()

    # ----------------------------------------------------------- keep-out geometry
    # ----------------------------------------------------------- inequalities
    def ineq(self, z: np.ndarray) -> np.ndarray:
        """All inequality rows ``g(z)`` (speed first, then keep-out)."""
        x, y = z[: self.N], z[self.N :]
        dx, dy = x[1:] - x[:-1], y[1:] - y[:-1]
        v = self.problem.v_max
        g_speed = (dx * dx + dy * dy - v * v) / (2 * v)
        if self.checks.size == 0:
            return g_speed
        geo = self.check_points(z)
        return np.concatenate([g_speed, self.checks.R - geo["dist"]])

    def ineq_jac(self, z: np.ndarray) -> sp.csr_matrix:
        """Sparse Jacobian of ``g`` (m x n)."""
        i, c, v = self.ineq_jac_triplets(z, np.arange(self.m))
        return sp.csr_matrix((v, (i, c)), shape=(self.m, self.n))

    def ineq_jac_triplets(self, z: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(i, col, val)`` of the Jacobian rows ``rows`` (``i`` indexes into ``rows``; duplicates are to be
        summed): the same entries as ``ineq_jac(z)[rows]`` without building the full matrix."""
        T, N = self.T, self.N
        rows = np.asarray(rows, dtype=np.int64)
        sp_i = np.flatnonzero(rows < T)
        ko_i = np.flatnonzero(rows >= T)
        t = rows[sp_i]
        v = self.problem.v_max
        dx, dy = (z[t + 1] - z[t]) / v, (z[N + t + 1] - z[N + t]) / v
        ii = [np.tile(sp_i, 4)]
        cc = [np.concatenate([t + 1, t, N + t + 1, N + t])]
        vv = [np.concatenate([dx, -dx, dy, -dy])]
        if ko_i.size:
            k = rows[ko_i] - T
            geo = self.check_points(z)
            a, n = geo["alpha"][k], geo["n"][k]
            i0, i1 = geo["i0"][k], geo["i1"][k]
            ii.append(np.tile(ko_i, 4))
            cc.append(np.concatenate([i0, i1, N + i0, N + i1]))
            vv.append(np.concatenate([-(1 - a) * n[:, 0], -a * n[:, 0], -(1 - a) * n[:, 1], -a * n[:, 1]]))
        return np.concatenate(ii), np.concatenate(cc), np.concatenate(vv)

    # ----------------------------------------------------------- Lagrangian
    def ineq_jac_t_dot(self, z: np.ndarray, mu: np.ndarray) -> np.ndarray:
        """``ineq_jac(z).T @ mu`` without forming the Jacobian (each row touches 4 coordinates)."""
        T, N = self.T, self.N
        mu = np.asarray(mu, dtype=float)
        x, y = z[:N], z[N:]
        v = self.problem.v_max
        ms = mu[:T] / v
        dx, dy = (x[1:] - x[:-1]) * ms, (y[1:] - y[:-1]) * ms
        out = np.zeros(self.n)
        out[1:N] += dx
        out[: N - 1] -= dx
        out[N + 1 :] += dy
        out[N : 2 * N - 1] -= dy
        if self.checks.size:
            geo = self.check_points(z)
            # only the rows with a multiplier contribute (a zero weight adds an exact 0): at T=1000 with 50
            # obstacles ~1% of the 200000 rows, and the full sum cost 13 ms a call
            k = np.flatnonzero(mu[T:])
            a, n, i0, i1 = geo["alpha"][k], geo["n"][k], geo["i0"][k], geo["i1"][k]
            mk = mu[T:][k]
            idx = np.concatenate([i0, i1, N + i0, N + i1])
            vals = np.concatenate([-(1 - a) * n[:, 0] * mk, -a * n[:, 0] * mk, -(1 - a) * n[:, 1] * mk, -a * n[:, 1] * mk])
            out += np.bincount(idx, weights=vals, minlength=self.n)
        return out

    def lagrangian_gradient(self, z: np.ndarray, lam: np.ndarray, mu: np.ndarray) -> np.ndarray:
        r = self.gradient(z) + self.ineq_jac_t_dot(z, mu)
        r[[0, self.N, self.T, self.N + self.T]] += np.asarray(lam, dtype=float)  # A_eq's columns, in its row order
        return r

    def lagrangian_hessian(self, z: np.ndarray, mu: np.ndarray) -> sp.csr_matrix:
        """Hessian of L in z (equalities are linear).  Keep-out rows: analytic at
        fixed fraction; in continuous mode by central differences of each row's
        local gradient (each row touches four coordinates)."""
        T, N = self.T, self.N
        v = self.problem.v_max
        mu = np.asarray(mu, dtype=float)
        ms = mu[:T] / v
        # speed: (1/v) * [I -I; -I I] on (x_t, x_{t+1}) for x and y separately
        t = np.arange(T)
        rows, cols, vals = [], [], []
        for off in (0, N):
            rows += [off + t, off + t + 1, off + t, off + t + 1]
            cols += [off + t, off + t + 1, off + t + 1, off + t]
            vals += [ms, ms, -ms, -ms]
        mk = mu[T:]
        if self.checks.size and np.any(mk != 0):
            nz = np.flatnonzero(mk != 0)  # only rows with a multiplier contribute
            loc_idx, Hloc = self.keepout_local_hessians(z, nz)
            for a in range(4):
                for b in range(4):
                    rows.append(loc_idx[:, a])
                    cols.append(loc_idx[:, b])
                    vals.append(mk[nz] * Hloc[:, a, b])
        Hc = sp.csr_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(self.n, self.n)
        )
        return (self.H_f + Hc).tocsr()
