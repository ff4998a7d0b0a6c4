"""A program stacked from row families: the general implementation of the :class:`~scp_planner.nlp.interface.Program`
rows for one robot or a team.

``rows`` lists the families in row order -- every robot's :class:`~scp_planner.nlp.families.speed.SpeedLimit`
first (the ``n_speed`` speed rows), then the nonconvex families -- and ``prefixes`` the label prefix of each
(``robot[r].`` in a team).  A family offers ``size``, ``cols`` (the columns each row touches), ``values(z)``,
``jacobian(z)`` (on ``cols``), ``hessians(z, rows)``, ``labels(rows)`` and ``duplicate_keys(z, rows)``; this
class assembles them.  The one-robot :class:`~scp_planner.nlp.program.NLP` overrides the numerical methods
with its fast paths and keeps these for the rest.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from scp_planner.nlp.interface import QuadraticCostWithEnds


class StackedProgram(QuadraticCostWithEnds):
    """Constraint rows assembled from ``rows`` (families); the cost and endpoints come from the subclass."""

    rows: list
    prefixes: list[str]
    n: int
    m: int

    def row_starts(self) -> list[int]:
        """The first row of each family."""
        return list(np.cumsum([0] + [f.size for f in self.rows])[:-1])

    def ineq(self, z: np.ndarray) -> np.ndarray:
        """All inequality rows ``g(z)``, family after family."""
        return np.concatenate([f.values(z) for f in self.rows if f.size])

    def ineq_jac(self, z: np.ndarray) -> sp.csr_matrix:
        """Sparse Jacobian of ``g`` (m x n)."""
        rows, cols, vals = [], [], []
        for f, r0 in zip(self.rows, self.row_starts()):
            if f.size:
                rows.append(np.repeat(r0 + np.arange(f.size), f.cols.shape[1]))
                cols.append(f.cols.ravel())
                vals.append(f.jacobian(z).ravel())
        return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(self.m, self.n))

    def ineq_jac_triplets(self, z: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(row, col, value)`` of the Jacobian rows ``rows``, from the sparse Jacobian."""
        G = sp.coo_matrix(self.ineq_jac(z)[rows])
        return G.row, G.col, G.data

    def lagrangian_gradient(self, z: np.ndarray, lam: np.ndarray, mu: np.ndarray) -> np.ndarray:
        return self.gradient(z) + self.A_eq.T @ lam + self.ineq_jac(z).T @ mu

    def lagrangian_hessian(self, z: np.ndarray, mu: np.ndarray) -> sp.csr_matrix:
        """Hessian of L in z: the cost's plus each row's, weighted by its multiplier (rows with ``mu = 0`` skipped)."""
        mu = np.asarray(mu, dtype=float)
        rows, cols, vals = [], [], []
        for f, r0 in zip(self.rows, self.row_starts()):
            mf = mu[r0 : r0 + f.size]
            nz = np.flatnonzero(mf != 0)
            if nz.size:
                idx, w = f.cols[nz], f.cols.shape[1]
                rows.append(np.repeat(idx, w, axis=1).ravel())
                cols.append(np.tile(idx, (1, w)).ravel())
                vals.append((mf[nz, None, None] * f.hessians(z, nz)).ravel())
        if not rows:
            return self.H_f.tocsr()
        Hc = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(self.n, self.n))
        return (self.H_f + Hc).tocsr()

    def _split(self, rows: np.ndarray):
        """``(family, its prefix, positions in rows, the family's own row numbers)`` for each family ``rows`` touch."""
        for f, p, r0 in zip(self.rows, self.prefixes, self.row_starts()):
            sel = np.flatnonzero((rows >= r0) & (rows < r0 + f.size))
            if sel.size:
                yield f, p, sel, rows[sel] - r0

    def constraint_labels(self, rows: np.ndarray | None = None) -> list[str]:
        """A readable name for each row (or each of ``rows``)."""
        rows = np.arange(self.m) if rows is None else np.asarray([int(i) for i in rows], dtype=int)
        out = [""] * rows.size
        for f, p, sel, local in self._split(rows):
            for i, lab in zip(sel, f.labels(local)):
                out[i] = p + lab
        return out

    def dedupe_active(self, z: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """``rows`` without the rows whose gradient duplicates an earlier one's (continuous mode: the closest point
        of segments t and t+1 can both be waypoint t+1)."""
        rows = np.asarray(rows)
        if self.problem.collision.mode != "continuous" or rows.size == 0:
            return rows
        keys: list = [None] * rows.size
        for f, _, sel, local in self._split(rows):
            for i, key in zip(sel, f.duplicate_keys(z, local)):
                keys[i] = key
        keep, seen = [], set()
        for r, key in zip(rows, keys):
            if key is not None:
                if key in seen:
                    continue
                seen.add(key)
            keep.append(r)
        return np.array(keep, dtype=int)
