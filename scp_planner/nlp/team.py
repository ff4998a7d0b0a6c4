"""The stacked nonlinear program of a :class:`~scp_planner.model.team.MultiProblem`.

Same interface and sign convention as :class:`scp_planner.nlp.program.NLP` (so
:func:`scp_planner.verify.kkt.certify` and :func:`scp_planner.scp.polish.polish` work on it
unchanged)::

    minimise sum_r f_r(z_r)   subject to   h(z) = 0,   g(z) <= 0.

Inequality rows, in order:

* speed rows of robot 0, 1, ... (``T`` each, ``(||d||^2 - v^2) / (2 v)`` as in ``nlp.py``);
* keep-out rows of robot 0, 1, ... (exactly robot ``r``'s single-robot rows);
* separation rows ``g = d - ||p_a(t) - p_b(t)||`` for every pair ``a < b`` and
  every checked time ``t = i + alpha`` (same fraction for both robots: one clock).
  In ``continuous`` mode there is one row per (pair, segment) and ``alpha`` is the
  closest approach of the two segments under their relative motion, ``w + s e``
  with ``w = p_a(i) - p_b(i)``, ``e = (p_a(i+1) - p_a(i)) - (p_b(i+1) - p_b(i))``:
  the other robot plays the role of a moving obstacle centre.

Fixed endpoints carry no rows (they are validated to be separated).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from scp_planner.model.team import MultiProblem
from scp_planner.nlp.interface import QuadraticCostWithEnds
from scp_planner.nlp.program import NLP


@dataclass(frozen=True)
class SeparationSet:
    """Separation row ``k``: robots ``a[k] < b[k]`` on segment ``seg[k]`` at fraction
    ``alpha[k]`` (NaN in continuous mode: computed from z)."""

    a: np.ndarray
    b: np.ndarray
    seg: np.ndarray
    alpha: np.ndarray
    d: float
    continuous: bool

    @property
    def size(self) -> int:
        return int(self.seg.size)


def build_separation(mp: MultiProblem) -> SeparationSet:
    """Enumerate the separation rows of ``mp`` (pair-major, then time)."""
    T, col, R = mp.steps, mp.collision, mp.n_robots
    pairs = [(a, b) for a in range(R) for b in range(a + 1, R)]
    if col.mode == "continuous":
        seg1, alpha1 = np.arange(T), np.full(T, np.nan)
    else:
        segs, alphas = [np.arange(1, T)], [np.zeros(max(T - 1, 0))]
        if col.mode == "sampled":
            k = col.points_per_segment
            segs.append(np.repeat(np.arange(T), k))
            alphas.append(np.tile(np.arange(1, k + 1) / (k + 1), T))
        seg1, alpha1 = np.concatenate(segs), np.concatenate(alphas)
        order = np.lexsort((alpha1, seg1))
        seg1, alpha1 = seg1[order], alpha1[order]
    P = len(pairs)
    a = np.repeat([p[0] for p in pairs], seg1.size).astype(int)
    b = np.repeat([p[1] for p in pairs], seg1.size).astype(int)
    return SeparationSet(a, b, np.tile(seg1, P).astype(int), np.tile(alpha1, P), mp.separation, col.mode == "continuous")


def _closest(w: np.ndarray, e: np.ndarray) -> np.ndarray:
    ee = np.einsum("ij,ij->i", e, e)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(ee > 1e-300, -np.einsum("ij,ij->i", w, e) / ee, 0.0)
    return np.clip(s, 0.0, 1.0)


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
        self.keepout_sizes = [q.checks.size for q in self.robot_nlps]
        self.n_keepout = int(sum(self.keepout_sizes))
        self.sep = build_separation(problem)
        self.n_sep = self.sep.size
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
    def separation_points(self, z: np.ndarray) -> dict[str, np.ndarray]:
        """Per separation row: fraction ``alpha``, offset ``D = p_a - p_b``, ``dist`` and unit ``n``."""
        sp_ = self.sep
        Z = np.asarray(z, dtype=float).reshape(self.R, 2, self.N)
        i0 = sp_.seg
        i1 = np.minimum(i0 + 1, self.T)
        pa0, pa1 = Z[sp_.a, :, i0], Z[sp_.a, :, i1]
        pb0, pb1 = Z[sp_.b, :, i0], Z[sp_.b, :, i1]
        return self._sep_geo(pa0, pa1, pb0, pb1) | {"i0": i0, "i1": i1}

    def _sep_geo(self, pa0, pa1, pb0, pb1) -> dict[str, np.ndarray]:
        w = pa0 - pb0
        e = (pa1 - pa0) - (pb1 - pb0)
        alpha = _closest(w, e) if self.sep.continuous else self.sep.alpha
        D = w + alpha[:, None] * e
        dist = np.hypot(D[:, 0], D[:, 1])
        safe = np.where(dist > 1e-300, dist, 1.0)
        n = D / safe[:, None]
        zero = dist <= 1e-300
        if np.any(zero):
            # coincident robots: every unit vector is a subgradient; take the one perpendicular to
            # the relative motion, so the linearization asks the robots to step aside, not to stop
            ez = e[zero]
            en = np.hypot(ez[:, 0], ez[:, 1])
            perp = np.where(en[:, None] > 1e-300, np.stack([-ez[:, 1], ez[:, 0]], axis=1) / np.where(en > 1e-300, en, 1.0)[:, None],
                            np.array([1.0, 0.0]))
            n[zero] = perp
        return {"alpha": alpha, "D": D, "dist": dist, "n": n}

    def geometric_rows(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Keep-out and separation rows in local form: ``g_k(z)`` depends only on the
        8 coordinates ``z[idx[k]]`` (keep-out rows use 4; the rest have coefficient 0),
        ``coef[k]`` is its gradient there.  Returns ``(idx, coef, g)``."""
        N = self.N
        idx_l, coef_l, g_l = [], [], []
        for r, q in enumerate(self.robot_nlps):
            if not q.checks.size:
                continue
            zr = self.block(z, r)
            geo = q.check_points(zr)
            a, n = geo["alpha"], geo["n"]
            off = self.offsets[r]
            i0, i1 = geo["i0"] + off, geo["i1"] + off
            idx = np.stack([i0, i1, i0 + N, i1 + N, i0, i0, i0, i0], axis=1)
            c = np.zeros((a.size, 8))
            c[:, :4] = np.stack([-(1 - a) * n[:, 0], -a * n[:, 0], -(1 - a) * n[:, 1], -a * n[:, 1]], axis=1)
            idx_l.append(idx)
            coef_l.append(c)
            g_l.append(q.checks.R - geo["dist"])
        if self.n_sep:
            s = self.separation_points(z)
            i0, i1 = s["i0"], s["i1"]
            oa, ob = self.offsets[self.sep.a], self.offsets[self.sep.b]
            idx = np.stack([oa + i0, oa + i1, oa + N + i0, oa + N + i1, ob + i0, ob + i1, ob + N + i0, ob + N + i1], axis=1)
            idx_l.append(idx)
            coef_l.append(self._sep_local_grad(s["alpha"], s["n"]))
            g_l.append(self.sep.d - s["dist"])
        if not idx_l:
            return np.zeros((0, 8), dtype=int), np.zeros((0, 8)), np.zeros(0)
        return np.concatenate(idx_l).astype(int), np.concatenate(coef_l), np.concatenate(g_l)

    @staticmethod
    def _sep_local_grad(a: np.ndarray, n: np.ndarray) -> np.ndarray:
        ga = np.stack([-(1 - a) * n[:, 0], -a * n[:, 0], -(1 - a) * n[:, 1], -a * n[:, 1]], axis=1)
        return np.concatenate([ga, -ga], axis=1)

    # ----------------------------------------------------------- inequalities
    def speed_rows(self, z: np.ndarray) -> np.ndarray:
        Z = np.asarray(z, dtype=float).reshape(self.R, 2, self.N)
        d = np.diff(Z, axis=2)  # (R, 2, T)
        v = self.v_rows
        return ((d[:, 0] ** 2 + d[:, 1] ** 2).ravel() - v * v) / (2 * v)

    def ineq(self, z: np.ndarray) -> np.ndarray:
        """All inequality rows ``g(z)`` (speed, keep-out, separation)."""
        _, _, g = self.geometric_rows(z)
        return np.concatenate([self.speed_rows(z), g])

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
        idx, coef, _ = self.geometric_rows(z)
        if idx.size:
            k = np.repeat(self.n_speed + np.arange(idx.shape[0]), 8)
            rows.append(k)
            cols.append(idx.ravel())
            vals.append(coef.ravel())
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
            idx, Hloc = self._sep_local_hessians(z)
            rows = np.repeat(idx, 8, axis=1).ravel()
            cols = np.tile(idx, (1, 8)).ravel()
            vals = (ms[:, None, None] * Hloc).ravel()
            H = H + sp.csr_matrix((vals, (rows, cols)), shape=(self.n, self.n))
        return H.tocsr()

    def _sep_local_hessians(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        N = self.N
        s = self.separation_points(z)
        i0, i1 = s["i0"], s["i1"]
        oa, ob = self.offsets[self.sep.a], self.offsets[self.sep.b]
        idx = np.stack([oa + i0, oa + i1, oa + N + i0, oa + N + i1, ob + i0, ob + i1, ob + N + i0, ob + N + i1], axis=1)
        m = self.n_sep
        if not self.sep.continuous:
            a, n = s["alpha"], s["n"]
            dist = np.maximum(s["dist"], 1e-12)
            M = (np.eye(2)[None] - n[:, :, None] * n[:, None, :]) / dist[:, None, None]
            Jx = np.stack([1 - a, a, 0 * a, 0 * a, -(1 - a), -a, 0 * a, 0 * a], axis=1)
            Jy = np.stack([0 * a, 0 * a, 1 - a, a, 0 * a, 0 * a, -(1 - a), -a], axis=1)
            J = np.stack([Jx, Jy], axis=1)  # (m, 2, 8)
            return idx, -np.einsum("kia,kij,kjb->kab", J, M, J)
        # continuous: central differences of the local gradient (fraction re-optimised)
        zz = np.asarray(z, dtype=float)
        h = 1e-6 * max(1.0, float(np.max(np.abs(zz))))
        H = np.zeros((m, 8, 8))
        for b in range(8):
            H[:, :, b] = (self._sep_local_grad_perturbed(zz, idx, b, h) - self._sep_local_grad_perturbed(zz, idx, b, -h)) / (2 * h)
        return idx, 0.5 * (H + np.transpose(H, (0, 2, 1)))

    def _sep_local_grad_perturbed(self, z: np.ndarray, idx: np.ndarray, b: int, h: float) -> np.ndarray:
        # local order: xa0, xa1, ya0, ya1, xb0, xb1, yb0, yb1
        vals = z[idx].copy()
        vals[:, b] += h
        pa0 = vals[:, [0, 2]]
        pa1 = vals[:, [1, 3]]
        pb0 = vals[:, [4, 6]]
        pb1 = vals[:, [5, 7]]
        s = self._sep_geo(pa0, pa1, pb0, pb1)
        return self._sep_local_grad(s["alpha"], s["n"])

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
        sep_geo = self.separation_points(z) if self.n_sep else None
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
