"""Second-order information on the keep-out rows for the SCP subproblem (an SQP step).

Linearizing ``R - ||p - c|| <= 0`` drops its curvature.  At a solution where
the path slides along a circle the cost Hessian and the constraint curvature
nearly cancel in the tangential direction, so plain SCP contracts only by a
factor ``~ (mu / rho) / H_f`` per round -- the linear tail (tens of rounds with
10 obstacles at T >= 100).  Adding the keep-out part of the Lagrangian Hessian ::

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
tries ``rho`` in :data:`RHO_GRID` and, failing those,
scales ``M`` by ``theta = 1/2, 1/4, ...`` (banded Cholesky tests: linear in
T); it returns ``None`` when even the smallest ``theta`` fails.  The fixed endpoints get a diagonal term ``E``
that vanishes on the feasible set (``x_0 = start``, ``x_T = goal``) and keeps
the whole matrix PSD, as Clarabel and OSQP require.

The model added to the subproblem is ``1/2 (z - z_ref)^T Q (z - z_ref)`` with
``Q = theta * M + rho * G_A^T W G_A + E``; the trust-region ratio test uses the same model, so a
poor multiplier estimate only costs a rejected step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from .nlp import NLP


@dataclass
class Curvature:
    """``Q`` (n x n, symmetric, in z = [x; y] coordinates) and the scale that made it convex."""

    Q: sp.csr_matrix
    theta: float
    rows: int  # keep-out rows with a positive multiplier that contributed
    rho: float = 0.0  # weight of the normal-direction term rho * G_A^T W G_A (see keepout_curvature)


#: multiples of the rows' own curvature scale tried for the normal-direction term
RHO_GRID = (1.0, 10.0, 100.0)


def _interleave(N: int) -> np.ndarray:
    """Order (x_0, y_0, x_1, y_1, ...) of the z indices: every block is banded in it."""
    return np.stack([np.arange(N), N + np.arange(N)], axis=1).ravel()


#: below this size the tests run on dense arrays (scipy.sparse bookkeeping costs more than the flops)
DENSE_MAX = 80


def _is_pd_banded(K) -> bool:
    """Cholesky test of a symmetric banded matrix (already in banded order; dense arrays too)."""
    if isinstance(K, np.ndarray):
        try:
            np.linalg.cholesky(K)
        except np.linalg.LinAlgError:
            return False
        return True
    Kc = sp.triu(K).tocoo()
    u = int(np.max(Kc.col - Kc.row, initial=0))
    n = K.shape[0]
    ab = np.zeros((u + 1, n))
    np.add.at(ab, (u + Kc.row - Kc.col, Kc.col), Kc.data)
    try:
        sla.cholesky_banded(ab, lower=False, check_finite=False)
    except (np.linalg.LinAlgError, ValueError):
        return False
    return True


def keepout_curvature(nlp: NLP, z: np.ndarray, mu_obs: np.ndarray, *, min_theta: float = 1.0 / 64,
                      margin: float = 1e-6) -> Curvature | None:
    """The convexified keep-out curvature at ``z`` for multipliers ``mu_obs`` (one per keep-out row).

    Returns ``None`` when no row has a positive multiplier or when
    ``H_f + theta * M`` is not positive definite on the free waypoints even
    for ``theta = min_theta`` (``margin`` is a relative shift of the test).
    """
    mu_obs = np.maximum(np.asarray(mu_obs, dtype=float), 0.0)
    if mu_obs.size == 0 or not np.any(mu_obs > 0):
        return None
    T, N, n = nlp.T, nlp.N, nlp.n
    k = np.flatnonzero(mu_obs > 0)
    sub = nlp.restricted(k) if hasattr(nlp, "restricted") else None  # only the rows that contribute
    if sub is not None:
        M = (sub.lagrangian_hessian(z, np.concatenate([np.zeros(T), mu_obs[k]])) - nlp.H_f).tocsr()
        dist = sub.check_points(z)["dist"]
        G = sub.ineq_jac(z)[T:]
    else:
        M = (nlp.lagrangian_hessian(z, np.concatenate([np.zeros(T), mu_obs])) - nlp.H_f).tocsr()
        dist = nlp.check_points(z)["dist"][k]
        G = nlp.ineq_jac(z)[T + k]
    M.eliminate_zeros()
    if M.nnz == 0:
        return None
    order = _interleave(N)
    free = order[2:-2]  # waypoints 1..T-1 (endpoints are fixed)
    H = nlp.H_f.tocsr()
    # normal-direction weights mu_k / dist_k: the same scale as the row's (tangential) curvature, so a
    # row about to leave the active set (mu_k -> 0) is not held in place by the term
    wk = mu_obs[k] / np.maximum(dist, 1e-12)
    GG = (G.T @ sp.diags(wk) @ G).tocsr()
    dense = n <= DENSE_MAX
    if dense:
        Hd, Md, GGd = H.toarray(), M.toarray(), GG.toarray()
        Hff, Mff, GGff = Hd[np.ix_(free, free)], Md[np.ix_(free, free)], GGd[np.ix_(free, free)]
        eye = np.eye(free.size)
    else:
        Hff, Mff, GGff = H[free][:, free], M[free][:, free], GG[free][:, free]
        eye = sp.eye(free.size)
    hscale = float(np.max(np.abs(Hff.diagonal()), initial=1.0))
    shift = margin * hscale
    theta, rho, found = 1.0, 0.0, False
    while theta >= min_theta and not found:
        for rho in RHO_GRID:
            K = Hff + theta * Mff + rho * GGff - shift * eye
            if _is_pd_banded(K if dense else K.tocsr()):
                found = True
                break
        else:
            theta *= 0.5
    if not found:
        return None
    M = theta * M + rho * GG
    # endpoint term: zero on the feasible set, large enough that the full matrix is PSD
    ends = np.array([0, T, N, N + T])
    base = float(np.max(np.abs(H.diagonal()), initial=1.0) + np.max(np.abs(M.diagonal()), initial=0.0))
    for cap in (10.0 * base, 1e3 * base, 1e5 * base):
        E = sp.csr_matrix((np.full(4, cap), (ends, ends)), shape=(n, n))
        Q = (M + E).tocsr()
        if dense:
            ok = _is_pd_banded(Hd + Q.toarray() + shift * np.eye(n))
        else:
            ok = _is_pd_banded((H[order][:, order] + Q[order][:, order] + shift * sp.eye(n)).tocsr())
        if ok:
            break
    else:
        return None
    rows = int(np.count_nonzero(mu_obs > 0))
    return Curvature(Q=Q, theta=theta, rows=rows, rho=rho)


__all__ = ["Curvature", "keepout_curvature"]
