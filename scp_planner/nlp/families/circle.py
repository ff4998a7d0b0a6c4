"""Keep-out of circles (moving or not): the circle keep-out rows of one robot.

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

Endpoint waypoints are fixed and validated to lie outside every inflated obstacle, so they carry no rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scp_planner.model.problem import Problem
from scp_planner.nlp.families import Linearized

#: a fixed endpoint at distance ``d <= R (1 + ON_CIRCLE_RTOL)`` from an obstacle's centre is *on* its inflated
#: circle (rounding of the input: the problem refuses ``d < R``), and its segment's continuous row becomes the
#: tangent row of the module docstring.  Kept at rounding level: the tangent row is exact only at ``d = R``;
#: at ``d = R + eps`` it forbids a wedge of step directions of half-angle ``sqrt(2 eps / R)`` that the
#: distance row allows (1e-7 rad here)
ON_CIRCLE_RTOL = 8 * np.finfo(float).eps

#: how many points' keep-out geometry a family remembers (see :meth:`CircleKeepout.check_points`)
_GEO_MEMO_SIZE = 4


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



class CircleKeepout:
    """The circle keep-out rows of one robot: their geometry, Hessians and convex model (a
    :class:`~scp_planner.nlp.families.RowFamily`).  ``offset``: the first column of the robot's block in a
    stacked ``z`` (a team); the geometry methods take the robot's own block ``[x_0..x_T, y_0..y_T]``."""

    #: a trust box of half-width Delta moves a checked point at most sqrt(2) Delta
    motion = math.sqrt(2.0)

    def __init__(self, problem: Problem, checks: CheckSet | None = None, offset: int = 0):
        self.problem = problem
        self.T = problem.steps
        self.N = self.T + 1
        self.offset = int(offset)
        self.checks = build_checks(problem) if checks is None else checks
        obs = problem.obstacles
        self._c0 = np.array([o.center for o in obs]).reshape(-1, 2)
        self._vel = np.array([o.velocity for o in obs]).reshape(-1, 2)
        self._geo_memo: list | None = None
        self._rowc: dict | None = None

    @property
    def size(self) -> int:
        return self.checks.size

    @property
    def cols(self) -> np.ndarray:
        """``(m, 4)``: the columns ``x_i0, x_i1, y_i0, y_i1`` of each row in the stacked ``z``."""
        ch = self.checks
        i0 = ch.seg
        i1 = np.minimum(i0 + 1, self.T)
        return self.offset + np.stack([i0, i1, self.N + i0, self.N + i1], axis=1)

    @property
    def key(self) -> tuple:
        """What :attr:`cols` depend on (with the robot's steps): the compiled subproblem layout is keyed by it."""
        return ("circle", self.offset, self.checks.seg.astype(np.int64).tobytes())

    def restricted(self, rows: np.ndarray) -> CircleKeepout:
        """The same family with only the rows ``rows``."""
        ch = self.checks
        tan = None if ch.tangent is None else ch.tangent[rows]
        sub = CheckSet(ch.seg[rows], ch.alpha[rows], ch.obs[rows], ch.R[rows], ch.continuous,
                       tan if tan is not None and np.any(tan) else None)
        return CircleKeepout(self.problem, sub, self.offset)

    def block(self, z: np.ndarray) -> np.ndarray:
        """The robot's own block of a stacked ``z``."""
        n = 2 * self.N
        return z if self.offset == 0 and z.shape[0] == n else z[self.offset : self.offset + n]

    # ---- what a stacked program reads (z is the stacked vector; rows are this family's own)
    def values(self, z: np.ndarray) -> np.ndarray:
        return self.checks.R - self.check_points(self.block(z))["dist"]

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        """``(m, 4)`` gradient of each row on :attr:`cols`."""
        geo = self.check_points(self.block(z))
        a, n = geo["alpha"], geo["n"]
        return np.stack([-(1 - a) * n[:, 0], -a * n[:, 0], -(1 - a) * n[:, 1], -a * n[:, 1]], axis=1)

    def hessians(self, z: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """``(k, 4, 4)`` Hessian of each of ``rows`` on its :attr:`cols`."""
        return self.local_hessians(self.block(z), rows)[1]

    def labels(self, rows) -> list[str]:
        ch = self.checks
        if ch.continuous:
            return [f"segment[{ch.seg[k]}]~obstacle[{ch.obs[k]}]" for k in rows]
        return [f"point[t={ch.seg[k] + ch.alpha[k]:.4g}]~obstacle[{ch.obs[k]}]" for k in rows]

    def duplicate_keys(self, z: np.ndarray, rows: np.ndarray) -> list:
        """Per row, what makes its gradient another row's (None: its own): in continuous mode the closest point
        of segments t and t+1 can both be waypoint t+1 (a tangent row's normal is its own)."""
        if not self.checks.continuous:
            return [None] * len(rows)
        geo = self.check_points(self.block(z))
        tan = self.checks.tangent
        keys = []
        for k in rows:
            a = geo["alpha"][k]
            if (a <= 0.0 or a >= 1.0) and (tan is None or not tan[k]):
                keys.append(("circle", self.offset, int(geo["i0"][k] + (1 if a >= 1.0 else 0)), int(self.checks.obs[k])))
            else:
                keys.append(None)
        return keys

    def linearize(self, z: np.ndarray) -> CircleLinearization:
        """The rows at the stacked ``z``: ``n . ((1-a) p_i0 + a p_i1) >= R + n . c``."""
        return CircleLinearization(self.check_points(self.block(z)), self.checks.R)

    def check_points(self, z: np.ndarray) -> dict[str, np.ndarray]:
        """Geometry of every keep-out row at ``z``: fraction ``alpha``, point ``p``,
        centre ``c``, distance ``dist``, unit normal ``n`` (from the centre to the point).

        The last few results are memoized (``ineq``, ``ineq_jac`` and the Hessian are usually
        asked at the same ``z`` in a row); the returned arrays must not be modified."""
        z = np.asarray(z, dtype=float)
        memo = self._geo_memo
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
        rc = self._rowc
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


    def local_hessians(self, z: np.ndarray, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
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


def row_coefficients(geo: dict, R: np.ndarray, rows=slice(None)) -> tuple[np.ndarray, np.ndarray]:
    """The linearized keep-out rows ``coef . (x_i0, x_i1, y_i0, y_i1) >= rhs`` (of ``rows``) at a geometry."""
    a, n, c = geo["alpha"][rows], geo["n"][rows], geo["c"][rows]
    coef = np.stack([(1 - a) * n[:, 0], a * n[:, 0], (1 - a) * n[:, 1], a * n[:, 1]], axis=1)
    # n.(p - c) >= R  <=>  n.p >= R + n.c
    return coef, R[rows] + np.einsum("ij,ij->i", n, c)


class CircleLinearization(Linearized):
    """The keep-out rows at one reference point (a :class:`~scp_planner.nlp.families.Linearization`)."""

    def rows(self, idx=slice(None)) -> tuple[np.ndarray, np.ndarray]:
        return row_coefficients(self.geo, self.R, idx)
