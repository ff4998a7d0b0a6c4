"""Active-set Newton polish: solve the KKT equations of the active set exactly.

Once the SCP iterates have identified which constraints are active, the KKT
point is the root of ::

    grad f(z) + A^T lam + G_A(z)^T mu_A = 0,   h(z) = 0,   g_A(z) = 0,

which Newton's method (with the exact Lagrangian Hessian) finds in a few
steps with quadratic convergence -- this removes the linear tail of SCP and
brings stationarity to ~1e-12.  The result is accepted only if every
multiplier is >= 0 and every inactive row stays feasible; otherwise rows
with negative multipliers are dropped / violated rows added and it retries.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.sparse.csgraph import reverse_cuthill_mckee

from .nlp import NLP


@dataclass
class PolishOutcome:
    ok: bool
    z: np.ndarray
    lam: np.ndarray
    mu: np.ndarray
    newton_steps: int
    reason: str
    active: np.ndarray


#: budget of one polish call over all its active-set corrections (each restart costs a Newton solve)
MAX_TOTAL_NEWTON_STEPS = 40


def _dedupe_active(nlp: NLP, z: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Drop rows whose gradient duplicates another's: in continuous mode the
    closest point of segments t and t+1 can both be waypoint t+1."""
    if not nlp.checks.continuous or rows.size == 0:
        return rows
    T = nlp.T
    geo = nlp.check_points(z)
    keep, seen = [], set()
    for r in rows:
        if r < T:
            keep.append(r)
            continue
        k = r - T
        a = geo["alpha"][k]
        if a <= 0.0 or a >= 1.0:
            wp = int(geo["i0"][k] + (1 if a >= 1.0 else 0))
            key = (wp, int(nlp.checks.obs[k]))
            if key in seen:
                continue
            seen.add(key)
        keep.append(r)
    return np.array(keep, dtype=int)


def solve_kkt(K: sp.spmatrix, rhs: np.ndarray, *, max_band: int = 400) -> np.ndarray:
    """Solve the (symmetric, indefinite, possibly singular) KKT system ``K d = rhs``.

    The trajectory structure makes ``K`` banded after a reverse Cuthill-McKee
    ordering (each row couples neighbouring waypoints only), so the solve is a
    banded LU with partial pivoting (LAPACK ``gbsv``): linear in T and robust
    on rank-deficient matrices (it reports singularity; SuperLU once crashed on
    one).  Wide bands (many coincident rows) fall back to dense LU.  Raises
    ``np.linalg.LinAlgError`` when ``K`` is singular.
    """
    K = sp.csr_matrix(K)
    n = K.shape[0]
    perm = reverse_cuthill_mckee(K, symmetric_mode=True)
    Kp = K[perm][:, perm].tocoo()
    band = int(np.max(np.abs(Kp.row - Kp.col), initial=0))
    if band > max_band or n <= 3 * band:
        with np.errstate(all="ignore"):
            d = np.linalg.solve(K.toarray(), rhs)
    else:
        ab = np.zeros((2 * band + 1, n))
        np.add.at(ab, (band + Kp.row - Kp.col, Kp.col), Kp.data)
        with np.errstate(all="ignore"):
            dp = sla.solve_banded((band, band), ab, rhs[perm], check_finite=False)
        d = np.empty(n)
        d[perm] = dp
    if not np.all(np.isfinite(d)):
        raise np.linalg.LinAlgError("singular KKT matrix")
    return d


def equality_multipliers(nlp: NLP, z: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Least-squares ``lam`` for given ``mu``: ``min ||grad f + A^T lam + G^T mu||`` (A has 4 rows)."""
    A = nlp.eq_jac()
    r = nlp.gradient(z) + nlp.ineq_jac(z).T @ np.asarray(mu, dtype=float)
    AAt = (A @ A.T).toarray()
    return np.linalg.solve(AAt, -(A @ r))


def newton_kkt(
    nlp: NLP,
    z: np.ndarray,
    active: np.ndarray,
    lam: np.ndarray,
    mu: np.ndarray,
    *,
    max_steps: int = 30,
    tol: float = 1e-12,
    max_move: float | None = None,
) -> PolishOutcome:
    """Newton's method on the KKT equations of ``active`` rows (equalities kept)."""
    z = np.array(z, dtype=float)
    lam = np.array(lam, dtype=float)
    mu_full = np.zeros(nlp.m)
    active = np.asarray(active, dtype=int)
    mu_full[active] = np.maximum(mu[active], 0.0)
    A = nlp.eq_jac()
    n, ne, na = nlp.n, A.shape[0], active.size
    z_start = z.copy()
    # evaluate only the active rows: a view with the active keep-out rows (all speed rows are cheap)
    if hasattr(nlp, "restricted") and active.size and np.all(np.diff(active) > 0):
        T = nlp.T
        ko = active[active >= T] - T
        ev = nlp.restricted(ko)
        vidx = np.concatenate([active[active < T], T + np.arange(ko.size)])
    else:
        ev, vidx = nlp, active
    mu_ev = np.zeros(ev.m)
    steps = 0
    for steps in range(1, max_steps + 1):
        mu_ev[vidx] = mu_full[active]
        G = ev.ineq_jac(z)[vidx] if na else sp.csr_matrix((0, n))
        H = ev.lagrangian_hessian(z, mu_ev)
        r1 = nlp.gradient(z) + A.T @ lam + (G.T @ mu_full[active] if na else 0.0)
        r2 = nlp.eq(z)
        r3 = ev.ineq(z)[vidx] if na else np.zeros(0)
        r = np.concatenate([r1, r2, r3])
        if np.max(np.abs(r)) <= tol:
            steps -= 1
            break
        K = sp.bmat([[H, A.T, G.T], [A, None, None], [G, None, None]], format="csc")
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(K.data))):
            return PolishOutcome(False, z_start, lam, mu_full, steps, "non-finite KKT data", active)
        try:
            d = solve_kkt(K, -r)
            if not np.all(np.isfinite(d)) or np.max(np.abs(K @ d + r)) > 1e-6 * (1 + np.max(np.abs(r))):
                raise np.linalg.LinAlgError("singular KKT matrix")
        except (RuntimeError, np.linalg.LinAlgError):
            if K.shape[0] > 160:  # dense least squares only for small systems (cost is cubic: ~5 ms at 160)
                return PolishOutcome(False, z_start, lam, mu_full, steps, "singular KKT matrix", active)
            d = np.linalg.lstsq(K.toarray(), -r, rcond=None)[0]
        z = z + d[:n]
        lam = lam + d[n : n + ne]
        mu_full[active] = mu_full[active] + d[n + ne :]
        if max_move is not None and np.max(np.abs(z - z_start)) > max_move:
            return PolishOutcome(False, z_start, lam, mu_full, steps, "Newton moved too far", active)
        if not np.all(np.isfinite(z)):
            return PolishOutcome(False, z_start, lam, mu_full, steps, "non-finite Newton step", active)
    else:
        return PolishOutcome(False, z, lam, mu_full, steps, "Newton did not converge", active)
    return PolishOutcome(True, z, lam, mu_full, steps, "ok", active)


def polish(
    nlp: NLP,
    z: np.ndarray,
    lam: np.ndarray,
    mu: np.ndarray,
    *,
    active: np.ndarray,
    feas_tol: float = 1e-9,
    max_move: float = 0.5,
    rounds: int = 6,
) -> PolishOutcome:
    """Active-set Newton with simple active-set corrections.

    Returns ``ok=True`` only for a point with all multipliers >= -1e-12 and all
    rows ``g <= feas_tol``.

    Keep-out rows farther than ``max_move * sqrt(2)`` inside the boundary at ``z``
    cannot be reached by any accepted Newton iterate (each point moves at most
    that far), so the work is done on the restricted NLP of the other rows and the
    multipliers are mapped back.
    """
    full = nlp
    T = nlp.T
    restrict = False
    if hasattr(nlp, "restricted"):  # single-robot row layout (speed rows, then keep-out rows)
        g0 = nlp.ineq(z)
        near = np.flatnonzero(g0[T:] >= -np.sqrt(2.0) * max_move * (1 + 1e-9))
        restrict = near.size < nlp.checks.size
    if restrict:
        pos = np.full(nlp.m, -1, dtype=int)
        pos[:T] = np.arange(T)
        pos[T + near] = T + np.arange(near.size)
        act = np.asarray(active, dtype=int)
        active = pos[act[pos[act] >= 0]]
        mu = np.concatenate([np.asarray(mu, dtype=float)[:T], np.asarray(mu, dtype=float)[T + near]])
        nlp = nlp.restricted(near)
    out = _polish(nlp, z, lam, mu, active=active, feas_tol=feas_tol, max_move=max_move, rounds=rounds)
    if restrict:
        back = np.concatenate([np.arange(T), T + near])
        mu_full = np.zeros(full.m)
        mu_full[back] = out.mu
        out.mu = mu_full
        out.active = back[out.active]
    return out


def _polish(nlp: NLP, z: np.ndarray, lam: np.ndarray, mu: np.ndarray, *, active: np.ndarray, feas_tol: float,
            max_move: float, rounds: int) -> PolishOutcome:
    active = _dedupe_active(nlp, z, np.unique(np.asarray(active, dtype=int)))
    out = PolishOutcome(False, z, lam, mu, 0, "not run", active)
    total = 0
    for _ in range(rounds):
        out = newton_kkt(nlp, z, active, lam, mu, max_move=max_move)
        total += out.newton_steps
        out.newton_steps = total
        if not out.ok:
            return out
        if total > MAX_TOTAL_NEWTON_STEPS:
            out.ok = False
            out.reason = f"active set did not settle within {MAX_TOTAL_NEWTON_STEPS} Newton steps"
            return out
        g = nlp.ineq(out.z)
        neg = active[out.mu[active] < -1e-12]
        viol = np.setdiff1d(np.flatnonzero(g > feas_tol), active)
        if neg.size == 0 and viol.size == 0:
            out.mu = np.where(out.mu < 0, 0.0, out.mu)
            return out
        # drop the most negative multiplier, add violated rows, restart from the input point
        if neg.size:
            worst = neg[np.argmin(out.mu[neg])]
            active = active[active != worst]
        active = _dedupe_active(nlp, z, np.union1d(active, viol))
    out.ok = False
    out.reason = "active set did not settle"
    return out
