"""Second-order information on the keep-out rows for the SCP subproblem (an SQP step).

Linearizing ``R - ||p - c|| <= 0`` drops its curvature.  At a solution where
the path slides along a circle the cost Hessian and the constraint curvature
nearly cancel in the tangential direction, so plain SCP contracts only by a
factor ``~ (mu / rho) / H_f`` per round -- the linear tail.  Adding the
keep-out part of the Lagrangian Hessian ::

    M = sum_k mu_k * Hess g_k(z_ref)      (negative semidefinite: g_k is concave in p)

to the subproblem's quadratic turns the round into an SQP step with the exact
Lagrangian Hessian (the cost and the speed cones are already exact), which
converges superlinearly once the multipliers settle.  The subproblem must stay
convex.  ``H_f + M`` is positive definite only on the tangent space of the
active rows (second-order sufficiency), not on the whole space, so -- as in
augmented-Lagrangian SQP -- a normal-direction term ``rho * G_A^T W G_A`` (the
active rows' gradients, rows with a positive multiplier, weighted by
``W = diag(mu_k / dist_k)``, the scale of each row's own curvature) is added: by
Finsler's lemma it makes the matrix definite for ``rho`` large enough, and it
does not change the step along the active rows (only their multiplier shifts
by ``rho * g``, which vanishes at the solution).  :func:`keepout_curvature`
tries ``rho`` in :data:`RHO_GRID` and, failing those, scales ``M`` by
``theta = 1/2, 1/4, ...`` (Cholesky tests on band storage assembled straight
from the rows' 4x4 blocks: linear in T); it returns ``None`` when even the
smallest ``theta`` fails.  The fixed endpoints get a diagonal term ``E``
that vanishes on the feasible set (``x_0 = start``, ``x_T = goal``) and keeps
the whole matrix PSD, as Clarabel and OSQP require.

The model added to the subproblem is ``1/2 (z - z_ref)^T Q (z - z_ref)`` with
``Q = theta * M + rho * G_A^T W G_A + E``; the trust-region ratio test uses the same model, so a
poor multiplier estimate only costs a rejected step.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from scp_planner.nlp.program import NLP, cost_hessian_triplets


@dataclass
class Curvature:
    """``Q`` (n x n, symmetric, in z = [x; y] coordinates) and the scale that made it convex.

    ``rows, cols, vals`` are ``Q``'s triplets (duplicates summed); ``Q`` itself is built on demand."""

    theta: float
    rows: int  # keep-out rows with a positive multiplier that contributed
    rho: float = 0.0  # weight of the normal-direction term rho * G_A^T W G_A (see keepout_curvature)
    triplets: tuple = ()
    n: int = 0

    @property
    def Q(self) -> sp.csr_matrix:
        r, c, v = self.triplets
        return sp.csr_matrix((v, (r, c)), shape=(self.n, self.n))

    def matvec(self, x: np.ndarray) -> np.ndarray:
        r, c, v = self.triplets
        return np.bincount(r, weights=v * x[c], minlength=self.n)

    def quad(self, x: np.ndarray) -> float:
        r, c, v = self.triplets
        return float(np.sum(v * x[r] * x[c]))


#: multiples of the rows' own curvature scale tried for the normal-direction term
RHO_GRID = (1.0, 10.0, 100.0)


class _Band:
    """Symmetric matrices on the interleaved order (x_0, y_0, x_1, y_1, ...) in LAPACK upper band
    storage.  Every term here couples a waypoint with its neighbours only (the cost's second
    differences reach two waypoints away), so the half-bandwidth is 5 whatever ``T``: assembling is
    one ``bincount`` and a Cholesky test is linear in ``T``."""

    U = 5

    def __init__(self, N: int, free: bool):
        self.N = N
        pos = np.empty(2 * N, dtype=np.int64)
        pos[:N] = 2 * np.arange(N)
        pos[N:] = 2 * np.arange(N) + 1
        if free:  # waypoints 1..T-1 only (the endpoints are fixed)
            pos = pos - 2
            pos[[0, N - 1, N, 2 * N - 1]] = -1
            self.n = 2 * N - 4
        else:
            self.n = 2 * N
        self.pos = pos

    def upper(self, r: np.ndarray, c: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Band storage ``ab[U + i - j, j] = A[i, j]`` (i <= j) of the symmetric matrix with these triplets."""
        i, j = self.pos[r], self.pos[c]
        ok = (i >= 0) & (j >= 0) & (i <= j)
        i, j, v = i[ok], j[ok], v[ok]
        if np.any(j - i > self.U):  # pragma: no cover - the row structure guarantees the band
            raise ValueError("curvature: entry outside the band")
        n, U = self.n, self.U
        # float even when empty (np.bincount of no entries is an integer array)
        return np.bincount((U + i - j) * n + j, weights=v, minlength=(U + 1) * n).astype(float).reshape(U + 1, n)


@functools.lru_cache(maxsize=32)
def _band(N: int, free: bool) -> _Band:
    return _Band(N, free)


@functools.lru_cache(maxsize=32)
def _cost_band(T: int, beta: float, free: bool) -> np.ndarray:
    """``H_f`` in band storage (cached per ``(T, beta)``; read-only: callers add to a copy)."""
    ab = _band(T + 1, free).upper(*cost_hessian_triplets(T, beta))
    ab.flags.writeable = False
    return ab


def _is_pd(ab: np.ndarray) -> bool:
    """Cholesky test of a symmetric matrix in upper band storage."""
    try:
        sla.cholesky_banded(ab, lower=False, check_finite=False)
    except (np.linalg.LinAlgError, ValueError):
        return False
    return True


def _row_triplets(nlp: NLP, z: np.ndarray, k: np.ndarray, mk: np.ndarray) -> tuple | None:
    """Triplets ``(rr, cc, mv, gv)`` (4x4 per row ``k``) of ``M = sum mu_k Hess g_k`` and of ``G^T diag(w) G``;
    None when every curvature entry is zero."""
    sub = nlp.restricted(k)  # only the rows that contribute
    idx, Hloc = sub.keepout_local_hessians(z, np.arange(k.size))
    geo = sub.check_points(z)
    a, nrm, dist = geo["alpha"], geo["n"], geo["dist"]
    g = np.stack([-(1 - a) * nrm[:, 0], -a * nrm[:, 0], -(1 - a) * nrm[:, 1], -a * nrm[:, 1]], axis=1)
    rr = np.repeat(idx, 4, axis=1).ravel()
    cc = np.tile(idx, (1, 4)).ravel()
    mv = (mk[:, None, None] * Hloc).ravel()
    if not np.any(mv != 0):
        return None
    # normal-direction weights mu_k / dist_k: the same scale as the row's (tangential) curvature, so a
    # row about to leave the active set (mu_k -> 0) is not held in place by the term
    wk = mk / np.maximum(dist, 1e-12)
    gv = (wk[:, None, None] * g[:, :, None] * g[:, None, :]).ravel()
    return rr, cc, mv, gv


def _convex_scale(nlp: NLP, rr: np.ndarray, cc: np.ndarray, mv: np.ndarray, gv: np.ndarray, min_theta: float,
                  margin: float) -> tuple[float, float, float] | None:
    """``(theta, rho, shift)``: the first ``theta`` (halving from 1) and ``rho`` in :data:`RHO_GRID` that make
    ``H_f + theta M + rho GG`` definite on the free waypoints, with ``shift`` the test's diagonal margin."""
    bf = _band(nlp.N, True)
    abH, abM, abG = _cost_band(nlp.T, float(nlp.problem.beta), True).copy(), bf.upper(rr, cc, mv), bf.upper(rr, cc, gv)
    hscale = float(np.max(np.abs(abH[_Band.U]), initial=1.0))
    shift = margin * hscale
    abH[_Band.U] -= shift
    theta, rho, found = 1.0, 0.0, False
    while theta >= min_theta and not found:
        for rho in RHO_GRID:
            if _is_pd(abH + theta * abM + rho * abG):
                found = True
                break
        else:
            theta *= 0.5
    return (theta, rho, shift) if found else None


def _endpoint_cap(nlp: NLP, qr: np.ndarray, qc: np.ndarray, qv: np.ndarray, shift: float,
                  ends: np.ndarray) -> float | None:
    """The diagonal term on the fixed endpoints that makes ``H_f + Q`` PSD on the whole space (None: none of
    the tried sizes does).  It vanishes on the feasible set, where the endpoints are fixed."""
    ba = _band(nlp.N, False)
    abQ = ba.upper(qr, qc, qv)
    abF = _cost_band(nlp.T, float(nlp.problem.beta), False) + abQ
    abF[_Band.U] += shift
    # H_f is PSD, so its largest |entry| (nlp.hf_absmax) is on its diagonal
    base = float(max(nlp.hf_absmax, 1.0) + np.max(np.abs(abQ[_Band.U]), initial=0.0))
    diag_end = ba.pos[ends]
    for cap in (10.0 * base, 1e3 * base, 1e5 * base):
        trial = abF.copy()
        trial[_Band.U, diag_end] += cap
        if _is_pd(trial):
            return cap
    return None


def keepout_curvature(nlp: NLP, z: np.ndarray, mu_obs: np.ndarray, *, min_theta: float = 1.0 / 64,
                      margin: float = 1e-6) -> Curvature | None:
    """The convexified keep-out curvature at ``z`` for multipliers ``mu_obs`` (one per keep-out row).

    Returns ``None`` when no row has a positive multiplier or when
    ``H_f + theta * M`` is not positive definite on the free waypoints even
    for ``theta = min_theta`` (``margin`` is a relative shift of the test).
    """
    mu_obs = np.maximum(np.asarray(mu_obs, dtype=float), 0.0)
    if mu_obs.size == 0 or not np.any(mu_obs > 0) or nlp.T < 2:  # T = 1: no free waypoint to curve
        return None
    T, N, n = nlp.T, nlp.N, nlp.n
    k = np.flatnonzero(mu_obs > 0)
    terms = _row_triplets(nlp, z, k, mu_obs[k])
    if terms is None:
        return None
    rr, cc, mv, gv = terms
    scale = _convex_scale(nlp, rr, cc, mv, gv, min_theta, margin)
    if scale is None:
        return None
    theta, rho, shift = scale
    qr, qc, qv = np.concatenate([rr, rr]), np.concatenate([cc, cc]), np.concatenate([theta * mv, rho * gv])
    ends = np.array([0, T, N, N + T])
    cap = _endpoint_cap(nlp, qr, qc, qv, shift, ends)
    if cap is None:
        return None
    trip = (np.concatenate([qr, ends]), np.concatenate([qc, ends]), np.concatenate([qv, np.full(4, cap)]))
    return Curvature(theta=theta, rows=int(k.size), rho=rho, triplets=trip, n=n)


__all__ = ["Curvature", "keepout_curvature"]
