"""The nonlinear program behind a :class:`~scp_planner.model.problem.Problem`.

One sign convention everywhere::

    minimise f(z)   subject to   h(z) = 0,   g(z) <= 0,
    L(z, lam, mu) = f(z) + lam . h(z) + mu . g(z).

Constraint rows of ``g``, in order:

* ``T`` speed rows  ``g_t = (||d_t||^2 - v^2) / (2 v)`` with ``d_t = x_{t+1} - x_t``.
  Smooth everywhere, zero exactly when ``||d_t|| = v``, and at an active row its
  gradient equals that of ``||d_t|| - v`` -- so its multiplier is the multiplier
  of the plain norm constraint.
* keep-out rows ``g_k = R_k - ||p_k - c_k||`` (signed distance, metres) where
  ``p_k = (1 - a_k) x_{i_k} + a_k x_{i_k + 1}`` is a checked point at time
  ``i_k + a_k``, ``c_k`` the obstacle centre at that time and ``R_k`` radius +
  margin.  In ``continuous`` mode there is one row per (segment, obstacle) and
  ``a_k`` is the closest-approach fraction of the segment to the (moving) centre,
  a function of ``z``; the distance is C^1 there and the gradient formula is the
  same (envelope theorem).
* *tangent rows* (continuous mode only): where a fixed endpoint lies on an inflated
  circle (up to rounding, :data:`ON_CIRCLE_RTOL`), the closest approach of its segment is
  that endpoint whatever the free waypoint, so the distance row has a zero gradient in
  it (tilting the step into the disk violates the row only to second order) and no
  multiplier can certify a point where it binds.  With ``w = x_0 - c(0)``, ``|w| = R``
  and ``e = x_1 - x_0 - (c(1) - c(0))`` the segment keeps out exactly when
  ``|w + t e|^2 = R^2 + 2 t w.e + t^2 |e|^2 >= R^2`` on ``[0, 1]``, i.e. ``w.e >= 0``:
  that row is linear, exact and regular, and replaces the distance row
  (``g = -n . e``, ``n = w / |w|``; the goal end likewise with the segment reversed).
  It is written in the keep-out form (fraction 1 at the start end, 0 at the goal end,
  normal ``n``, an effective centre with ``n . (p - c) = R + n . e``), so every
  consumer of the geometry (subproblem, polish, KKT check) handles it unchanged.

Endpoint waypoints are fixed by ``h`` and validated to lie outside every
inflated obstacle, so they carry no keep-out rows.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from scp_planner.model.problem import Problem
from scp_planner.nlp.interface import QuadraticCostWithEnds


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


#: a fixed endpoint at distance ``d <= R (1 + ON_CIRCLE_RTOL)`` from an obstacle's centre is *on* its inflated
#: circle (rounding of the input: the problem refuses ``d < R``), and its segment's continuous row becomes the
#: tangent row of the module docstring.  Kept at rounding level: the tangent row is exact only at ``d = R``;
#: at ``d = R + eps`` it forbids a wedge of step directions of half-angle ``sqrt(2 eps / R)`` that the
#: distance row allows (1e-7 rad here)
ON_CIRCLE_RTOL = 8 * np.finfo(float).eps

#: how many points' keep-out geometry an NLP remembers (see :meth:`NLP.check_points`)
_GEO_MEMO_SIZE = 4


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


@dataclass(frozen=True)
class CheckSet:
    """Keep-out rows: checked point ``k`` sits on segment ``seg[k]`` at fraction ``alpha[k]``
    (NaN in continuous mode: computed from z) and is tested against obstacle ``obs[k]``.
    ``tangent[k]`` (continuous mode) is 1 for a tangent row at the start end of its segment,
    2 at the goal end, 0 for a distance row (see the module docstring); None: no tangent rows."""

    seg: np.ndarray
    alpha: np.ndarray
    obs: np.ndarray
    R: np.ndarray
    continuous: bool
    tangent: np.ndarray | None = None

    @property
    def size(self) -> int:
        return int(self.seg.size)


def build_checks(problem: Problem) -> CheckSet:
    """Enumerate the keep-out rows of ``problem``'s collision model."""
    T = problem.steps
    col = problem.collision
    n_obs = len(problem.obstacles)
    if n_obs == 0:
        e = np.zeros(0)
        return CheckSet(e.astype(int), e, e.astype(int), e, col.mode == "continuous")
    radii = np.array([o.radius for o in problem.obstacles]) + col.margin
    if col.mode == "continuous":
        seg = np.repeat(np.arange(T), n_obs)
        obs = np.tile(np.arange(n_obs), T)
        alpha = np.full(seg.size, np.nan)
        tangent = np.zeros(seg.size, dtype=np.int8)
        # only where a free waypoint exists (T >= 2): with T = 1 the one segment is fixed and its row a constant
        # whose value is the penetration depth (the fixed-path certificate reads it as such)
        for code, p, t, s in ((2, problem.goal, float(T), T - 1), (1, problem.start, 0.0, 0)) if T >= 2 else ():
            for j, o in enumerate(problem.obstacles):
                c = o.center_at(t)
                if math.hypot(p[0] - c[0], p[1] - c[1]) <= radii[j] * (1 + ON_CIRCLE_RTOL):
                    tangent[s * n_obs + j] = code
        return CheckSet(seg.astype(int), alpha, obs.astype(int), radii[obs], True,
                        tangent if np.any(tangent) else None)
    else:
        segs, alphas = [], []
        # interior waypoints t = 1..T-1, as the start (a=0) of segment t
        segs.append(np.arange(1, T))
        alphas.append(np.zeros(T - 1))
        if col.mode == "sampled":
            k = col.points_per_segment
            fr = np.arange(1, k + 1) / (k + 1)
            segs.append(np.repeat(np.arange(T), k))
            alphas.append(np.tile(fr, T))
        seg1 = np.concatenate(segs)
        alpha1 = np.concatenate(alphas)
        order = np.lexsort((alpha1, seg1))
        seg1, alpha1 = seg1[order], alpha1[order]
        seg = np.repeat(seg1, n_obs)
        alpha = np.repeat(alpha1, n_obs)
        obs = np.tile(np.arange(n_obs), seg1.size)
    return CheckSet(seg.astype(int), alpha, obs.astype(int), radii[obs], col.mode == "continuous")


class NLP(QuadraticCostWithEnds):
    """Cost, constraints and derivatives of a problem (analytic, sparse); a
    :class:`~scp_planner.nlp.interface.Program` with one robot's row layout."""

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
        self.checks = build_checks(problem)
        obs = problem.obstacles
        self._c0 = np.array([o.center for o in obs]).reshape(-1, 2)
        self._vel = np.array([o.velocity for o in obs]).reshape(-1, 2)
        # equality constraints: x_0, y_0, x_T, y_T
        self.A_eq = _endpoint_matrix(T)
        self.b_eq = np.array([problem.start[0], problem.start[1], problem.goal[0], problem.goal[1]])
        self.n_speed = T
        self.m = T + self.checks.size

    def restricted(self, rows: np.ndarray) -> NLP:
        """A view with only the keep-out rows ``rows`` (indices into the keep-out block; the
        speed rows and everything else are shared).  Used where a method works near the
        boundary (the polish): rows far from it cost time and cannot change the answer
        there, and the caller re-checks every row of the full problem afterwards."""
        rows = np.asarray(rows, dtype=int)
        ch = self.checks
        view = object.__new__(NLP)
        view.__dict__.update(self.__dict__)
        tan = None if ch.tangent is None else ch.tangent[rows]
        view.checks = CheckSet(ch.seg[rows], ch.alpha[rows], ch.obs[rows], ch.R[rows], ch.continuous,
                               tan if tan is not None and np.any(tan) else None)
        view._geo_memo = None
        view._rowc = None
        view.m = self.T + rows.size
        return view

    @property
    def convex(self) -> bool:
        """No keep-out rows: a quadratic cost and speed cones."""
        return self.checks.size == 0

    def dedupe_active(self, z: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Drop rows whose gradient duplicates another's: in continuous mode the
        closest point of segments t and t+1 can both be waypoint t+1."""
        if not self.checks.continuous or rows.size == 0:
            return rows
        T = self.T
        geo = self.check_points(z)
        tan = self.checks.tangent
        keep, seen = [], set()
        for r in rows:
            if r < T:
                keep.append(r)
                continue
            k = r - T
            a = geo["alpha"][k]
            if (a <= 0.0 or a >= 1.0) and (tan is None or not tan[k]):  # a tangent row's normal is its own
                wp = int(geo["i0"][k] + (1 if a >= 1.0 else 0))
                key = (wp, int(self.checks.obs[k]))
                if key in seen:
                    continue
                seen.add(key)
            keep.append(r)
        return np.array(keep, dtype=int)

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
    def check_points(self, z: np.ndarray) -> dict[str, np.ndarray]:
        """Geometry of every keep-out row at ``z``: fraction ``alpha``, point ``p``,
        centre ``c``, distance ``dist``, unit normal ``n`` (from the centre to the point).

        The last few results are memoized (``ineq``, ``ineq_jac`` and the Hessian are usually
        asked at the same ``z`` in a row); the returned arrays must not be modified."""
        z = np.asarray(z, dtype=float)
        memo = self.__dict__.get("_geo_memo")
        if memo is None:
            memo = self._geo_memo = []
        for i, (zk, geo) in enumerate(memo):
            if zk.shape == z.shape and np.array_equal(zk, z):
                if i:
                    memo.insert(0, memo.pop(i))
                return geo
        geo = self._check_points(z)
        for v in geo.values():
            v.flags.writeable = False  # shared with later callers: an in-place write would corrupt them
        memo.insert(0, (z.copy(), geo))
        del memo[_GEO_MEMO_SIZE:]  # the last few points: a round alternates between iterate and candidate
        return geo

    def _row_constants(self) -> dict[str, np.ndarray]:
        """What the keep-out geometry needs that does not depend on z (per check set, computed once):
        each row's second waypoint, its obstacle's centre and velocity at the segment start and, with
        fixed fractions, the centre at the checked instant (at T=1000 x 50 obstacles these were a third
        of every geometry evaluation)."""
        rc = self.__dict__.get("_rowc")
        if rc is None:
            ch = self.checks
            i0 = ch.seg
            vel = self._vel[ch.obs]
            c0 = self._c0[ch.obs] + i0[:, None] * vel
            rc = {"i1": np.minimum(i0 + 1, self.T), "vel": vel, "c0": c0}
            if not ch.continuous:
                rc["c"] = c0 + ch.alpha[:, None] * vel
                rc["a1"] = 1 - ch.alpha
            elif ch.tangent is not None:
                # tangent rows: the fixed endpoint q, its normal n = (q - c) / |q - c| at its instant, the fraction
                # of the free waypoint, and the effective centre c_eff = c(other end) + (|q - c| - R) n, for which
                # n . (p_free - c_eff) = R + n . e (see the module docstring)
                k = np.flatnonzero(ch.tangent)
                at_start = ch.tangent[k] == 1
                pb = self.problem
                q = np.where(at_start[:, None], np.asarray(pb.start, dtype=float), np.asarray(pb.goal, dtype=float))
                cq = np.where(at_start[:, None], c0[k], c0[k] + vel[k])  # centre at the endpoint's instant
                w = q - cq
                dq = np.hypot(w[:, 0], w[:, 1])
                n = w / dq[:, None]
                c_other = np.where(at_start[:, None], cq + vel[k], cq - vel[k])
                rc["tan"] = k
                rc["tan_a"] = np.where(at_start, 1.0, 0.0)
                rc["tan_n"] = n
                rc["tan_c"] = c_other + (dq - ch.R[k])[:, None] * n
            for v in rc.values():
                v.flags.writeable = False
            self._rowc = rc
        return rc

    def _check_points(self, z: np.ndarray) -> dict[str, np.ndarray]:
        ch = self.checks
        N = self.N
        rc = self._row_constants()
        i0, i1 = ch.seg, rc["i1"]
        x, y = z[:N], z[N:]
        if ch.continuous:
            P = np.stack([x, y], axis=1)
            p0, p1 = P[i0], P[i1]
            c0 = rc["c0"]
            w = p0 - c0
            e = (p1 - p0) - rc["vel"]
            ee = np.einsum("ij,ij->i", e, e)
            with np.errstate(divide="ignore", invalid="ignore"):
                s = np.where(ee > 1e-300, -np.einsum("ij,ij->i", w, e) / ee, 0.0)
            alpha = np.clip(s, 0.0, 1.0)
            p = (1 - alpha)[:, None] * p0 + alpha[:, None] * p1
            c = c0 + alpha[:, None] * rc["vel"]
        else:
            # per coordinate on 1-D arrays (the same arithmetic as on the (m, 2) point arrays, less copying)
            alpha, a1 = ch.alpha, rc["a1"]
            p = np.stack([a1 * x[i0] + alpha * x[i1], a1 * y[i0] + alpha * y[i1]], axis=1)
            c = rc["c"]
        diff = p - c
        dist = np.hypot(diff[:, 0], diff[:, 1])
        safe = np.where(dist > 1e-300, dist, 1.0)
        nrm = diff / safe[:, None]
        nrm[dist <= 1e-300] = (1.0, 0.0)  # any unit vector is a subgradient direction
        if ch.continuous and "tan" in rc:
            # tangent rows: linear in the free waypoint (the "distance" is R + n . e, signed)
            k, a, n, ce = rc["tan"], rc["tan_a"], rc["tan_n"], rc["tan_c"]
            alpha[k] = a
            p[k] = (1 - a)[:, None] * p0[k] + a[:, None] * p1[k]
            c[k] = ce
            dist[k] = np.einsum("ij,ij->i", n, p[k] - ce)
            nrm[k] = n
        return {"alpha": alpha, "i0": i0, "i1": i1, "p": p, "c": c, "dist": dist, "n": nrm}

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

    def constraint_labels(self, rows: np.ndarray | None = None) -> list[str]:
        """Human-readable name of every inequality row (or of the given row indices)."""
        T, ch = self.T, self.checks
        idx = range(self.m) if rows is None else (int(i) for i in rows)
        labels = []
        for i in idx:
            if i < T:
                labels.append(f"speed[{i}]")
                continue
            k = i - T
            s, o = ch.seg[k], ch.obs[k]
            if ch.continuous:
                labels.append(f"segment[{s}]~obstacle[{o}]")
            else:
                labels.append(f"point[t={s + ch.alpha[k]:.4g}]~obstacle[{o}]")
        return labels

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

    def keepout_local_hessians(self, z: np.ndarray, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Per keep-out row (all, or the given ``rows``): its 4 variable indices
        (x_i0, x_i1, y_i0, y_i1) and 4x4 Hessian."""
        N = self.N
        geo = self.check_points(z)
        i0, i1 = geo["i0"], geo["i1"]
        idx = np.stack([i0, i1, N + i0, N + i1], axis=1)
        m = self.checks.size
        if not self.checks.continuous:
            sel = slice(None) if rows is None else np.asarray(rows, dtype=int)
            idx = idx[sel]
            a = geo["alpha"][sel]
            n = geo["n"][sel]
            d = np.maximum(geo["dist"][sel], 1e-12)
            m = a.size
            # Hessian in p of R - ||p - c|| is -(I - n n^T)/d
            Hp = -(np.eye(2)[None] - n[:, :, None] * n[:, None, :]) / d[:, None, None]
            w = np.stack([1 - a, a], axis=1)  # weights on (i0, i1)
            ww = w[:, :, None] * w[:, None, :]
            # H[(ci, a), (cj, b)] = Hp[ci, cj] * w_a * w_b  (local order x_i0, x_i1, y_i0, y_i1)
            H = (Hp[:, :, None, :, None] * ww[:, None, :, None, :]).reshape(m, 4, 4)
            return idx, H
        # continuous: differentiate the local gradient numerically
        zz = np.asarray(z, dtype=float)
        h = 1e-6 * max(1.0, float(np.max(np.abs(zz))))
        H = np.zeros((m, 4, 4))
        for b in range(4):
            zp_loc = self._local_grad_perturbed(zz, idx, b, h)
            zm_loc = self._local_grad_perturbed(zz, idx, b, -h)
            H[:, :, b] = (zp_loc - zm_loc) / (2 * h)
        H = 0.5 * (H + np.transpose(H, (0, 2, 1)))
        if rows is not None:
            return idx[rows], H[rows]
        return idx, H

    def _local_grad_perturbed(self, z: np.ndarray, idx: np.ndarray, b: int, h: float) -> np.ndarray:
        P = np.stack([z[: self.N], z[self.N :]], axis=1)
        p0, p1 = P[idx[:, 0]].copy(), P[idx[:, 1]].copy()
        # local coordinate order: x_i0, x_i1, y_i0, y_i1
        target, coord = [(p0, 0), (p1, 0), (p0, 1), (p1, 1)][b]
        target[:, coord] += h
        return self._local_grad_from(p0, p1)

    def _local_grad_from(self, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        ch = self.checks
        i0 = ch.seg
        vel = self._vel[ch.obs]
        c0 = self._c0[ch.obs] + i0[:, None] * vel
        w = p0 - c0
        e = (p1 - p0) - vel
        ee = np.einsum("ij,ij->i", e, e)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(ee > 1e-300, -np.einsum("ij,ij->i", w, e) / ee, 0.0)
        a = np.clip(s, 0.0, 1.0)
        diff = w + a[:, None] * e
        d = np.maximum(np.hypot(diff[:, 0], diff[:, 1]), 1e-300)
        n = diff / d[:, None]
        rc = self._row_constants()
        if "tan" in rc:  # tangent rows are linear: a constant gradient
            a[rc["tan"]] = rc["tan_a"]
            n[rc["tan"]] = rc["tan_n"]
        return np.stack([-(1 - a) * n[:, 0], -a * n[:, 0], -(1 - a) * n[:, 1], -a * n[:, 1]], axis=1)
