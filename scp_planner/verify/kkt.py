"""Solver-independent KKT certificate.

For a candidate ``z`` and (optionally) multipliers ``(lam, mu)`` it reports the
four KKT residuals of the NLP in :mod:`scp_planner.nlp.program`:

* ``stationarity``     ``||grad f + A^T lam + G^T mu||_inf``
* ``primal_feasibility`` ``max(|h|, max(g, 0))``  (metres / scaled m/s)
* ``dual_feasibility`` ``max(0, -min mu)``
* ``complementarity``  ``max |mu_i g_i|``

When no multipliers are given they are *estimated*: bounded least squares
(``lam`` free, ``mu >= 0``) on the near-active rows, ``mu = 0`` elsewhere.

Tolerances: stationarity, dual feasibility and complementarity are judged
relative to ``grad_scale = max(1, ||grad f(z)||_inf)`` (multipliers scale with
the cost gradient; in double precision an absolute 1e-8 is out of reach when
the gradient is 1e4, e.g. beta = 1000).  For the paper's problems the
gradient is O(1..10) so the test is within a factor 10 of absolute.  Primal
feasibility is always absolute (metres).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.optimize import lsq_linear, nnls

from scp_planner.nlp.program import NLP


@dataclass
class KKTReport:
    """The four KKT residuals at a point, with the multipliers used."""

    stationarity: float
    primal_feasibility: float
    dual_feasibility: float
    complementarity: float
    active_set: list[str]
    multiplier_source: str
    lam: np.ndarray = field(repr=False)
    mu: np.ndarray = field(repr=False)
    active_tol: float = 1e-6
    grad_scale: float = 1.0

    @property
    def max_residual(self) -> float:
        return max(self.stationarity, self.primal_feasibility, self.dual_feasibility, self.complementarity)

    def satisfied(self, tol: float, feas_tol: float | None = None) -> bool:
        """True when stationarity, dual feasibility and complementarity are <= ``tol * grad_scale``
        and primal feasibility is <= ``feas_tol`` (default ``tol``, absolute)."""
        ft = tol if feas_tol is None else feas_tol
        rt = tol * self.grad_scale
        return (
            self.stationarity <= rt
            and self.dual_feasibility <= rt
            and self.complementarity <= rt
            and self.primal_feasibility <= ft
        )

    def to_dict(self) -> dict:
        """JSON-ready fields, with ``max_residual`` and ``stationarity_relative`` (each multiplier list once)."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}  # not asdict: it deep-copies the arrays
        d["active_set"] = list(self.active_set)
        d["lam"] = self.lam.tolist()
        d["mu"] = self.mu.tolist()
        d["max_residual"] = self.max_residual
        d["stationarity_relative"] = self.stationarity / self.grad_scale
        return d


def _bounded_lstsq(M: np.ndarray, rhs: np.ndarray, n_free: int, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
    """``min ||M x - rhs||`` with the first ``n_free`` entries free and the rest ``>= 0``.

    Lawson-Hanson NNLS (``scipy.optimize.nnls``) on ``[M_free, -M_free, M_rest]`` (a free entry is the
    difference of two nonnegative ones); BVLS if NNLS stops at its iteration cap.  The optimal residual
    ``M x - rhs`` of this convex problem is unique, so both give the same stationarity; NNLS is far faster
    on many active rows (timings: docs/design_notes_lab.md)."""
    F = M[:, :n_free]
    try:
        y, _ = nnls(np.hstack([F, -F, M[:, n_free:]]), rhs, maxiter=50 * M.shape[1] + 100)
    except (RuntimeError, ValueError):  # iteration cap, or non-finite data: the slower BVLS decides
        return lsq_linear(M, rhs, bounds=(lb, ub), method="bvls", tol=1e-14, lsmr_tol=None, max_iter=None).x
    return np.concatenate([y[:n_free] - y[n_free:2 * n_free], y[2 * n_free:]])


#: the estimate's least squares is dense up to this much work (rows x columns^2 of its matrix); above it a
#: sparse solve whose cost grows about linearly with T (the dense one's time and memory: docs/design_notes_lab.md)
DENSE_LSTSQ_WORK = 1e9
#: sparse solves of the sparse path's active-set loop (see :func:`sparse_bounded_lstsq`)
SPARSE_SIGN_ROUNDS = 60


def _sparse_lstsq(M: sp.csc_matrix, rhs: np.ndarray) -> np.ndarray:
    """``argmin ||M x - rhs||`` through the sparse augmented system ``[[I, M], [M^T, -d I]] [r; x] = [rhs; 0]``
    (SuperLU; conditioned like ``M``, not like ``M^T M``).  The tiny ``d`` keeps a rank-deficient ``M``
    (dependent rows: the result is then one of the minimisers, which is all a certificate needs)
    solvable."""
    m, k = M.shape
    scale = max(1.0, float(np.max(np.abs(M.data), initial=0.0)))
    d = 1e-14 * scale * scale
    K = sp.bmat([[sp.identity(m, format="csc"), M], [M.T, -d * sp.identity(k, format="csc")]], format="csc")
    sol = spla.splu(K).solve(np.concatenate([rhs, np.zeros(k)]))
    return sol[m:]


def sparse_bounded_lstsq(M: sp.csc_matrix, rhs: np.ndarray, n_free: int) -> np.ndarray:
    """A nonnegative-multiplier least-squares estimate for matrices too large for the dense path, in the manner
    of Lawson-Hanson with sparse solves: solve on the kept columns without bounds; drop the bounded ones that came
    out negative; once none is negative, add back the dropped column that would lower the residual most
    (gradient ``M^T r > 0``), and repeat.  A column dropped again right after being added back stays out (no
    cycling).  At a KKT point with positive multipliers it is one solve.  Every value returned is ``>= 0`` on the
    bounded part, and the certificate recomputes the KKT residual from it, so an imperfect estimate (the round
    cap) can only fail a check, never pass a wrong one.  The add-back step is what finds the nonnegative solution of
    rank-deficient systems (docs/design_notes_lab.md)."""
    k = M.shape[1]
    keep = np.ones(k, dtype=bool)
    banned = np.zeros(k, dtype=bool)
    x = np.zeros(k)
    added = -1
    for _ in range(SPARSE_SIGN_ROUNDS):
        idx = np.flatnonzero(keep)
        xk = _sparse_lstsq(M[:, idx], rhs) if idx.size else np.zeros(0)
        neg = idx[(idx >= n_free) & (xk < 0)]
        if neg.size:
            keep[neg] = False
            if added in neg:
                banned[added] = True
            added = -1
            continue
        x = np.zeros(k)
        x[idx] = xk
        w = M.T @ (rhs - M @ x)
        out = np.flatnonzero(~keep & ~banned)
        tol = 1e-12 * max(1.0, float(np.max(np.abs(w), initial=0.0)))
        cand = out[w[out] > tol]
        if cand.size == 0:
            break
        added = int(cand[np.argmax(w[cand])])
        keep[added] = True
    x[n_free:] = np.maximum(x[n_free:], 0.0)
    return x


def estimate_multipliers(nlp: NLP, z: np.ndarray, active_tol: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares multipliers: ``lam`` free, ``mu >= 0`` on rows with ``g >= -active_tol``."""
    g = nlp.ineq(z)
    active = np.flatnonzero(g >= -active_tol)
    A = sp.coo_matrix(nlp.eq_jac())
    n_eq = A.shape[0]
    # only the coordinates some multiplier's column touches: on the others the residual is -grad whatever
    # the multipliers, so the least-squares solution is the same, with far fewer rows
    gi, gc, gv = nlp.ineq_jac_triplets(z, active)
    col = np.concatenate([A.row, n_eq + np.asarray(gi, dtype=np.int64)])  # M's columns: lam, then mu_active
    coord = np.concatenate([A.col, np.asarray(gc, dtype=np.int64)])
    used, where = np.unique(coord, return_inverse=True)
    vals = np.concatenate([A.data, gv])
    rhs = -nlp.gradient(z)[used]
    k = n_eq + active.size
    if float(used.size) * k * k > DENSE_LSTSQ_WORK:
        Ms = sp.csc_matrix((vals, (where, col)), shape=(used.size, k))  # duplicates summed, as np.add.at does
        ok = np.all(np.isfinite(Ms.data)) and np.all(np.isfinite(rhs))
        x = sparse_bounded_lstsq(Ms, rhs, n_eq) if ok else np.full(k, np.nan)
        mu = np.zeros(nlp.m)
        mu[active] = x[n_eq:]
        return x[:n_eq], mu
    M = np.zeros((used.size, k))
    np.add.at(M, (where, col), vals)
    lb = np.concatenate([np.full(n_eq, -np.inf), np.zeros(active.size)])
    ub = np.full(k, np.inf)
    if M.shape[1] == 0:
        return np.zeros(n_eq), np.zeros(nlp.m)
    # the unconstrained least-squares solution, when its mu is already >= 0, is the bounded one (one dense solve)
    x = np.linalg.lstsq(M, rhs, rcond=None)[0] if np.all(np.isfinite(M)) and np.all(np.isfinite(rhs)) else None
    if x is None or np.any(x[n_eq:] < 0):
        x = _bounded_lstsq(M, rhs, n_eq, lb, ub)
    sol_x = x
    lam = sol_x[:n_eq]
    mu = np.zeros(nlp.m)
    mu[active] = sol_x[n_eq:]
    return lam, mu


def certify(
    nlp: NLP,
    z: np.ndarray,
    lam: np.ndarray | None = None,
    mu: np.ndarray | None = None,
    *,
    active_tol: float = 1e-6,
) -> KKTReport:
    """KKT residuals of ``z``; multipliers are estimated when ``lam``/``mu`` are not given."""
    z = np.asarray(z, dtype=float)
    if lam is None or mu is None:
        lam, mu = estimate_multipliers(nlp, z, active_tol)
        source = "estimated (bounded least squares on near-active rows)"
    else:
        lam = np.asarray(lam, dtype=float)
        mu = np.asarray(mu, dtype=float)
        source = "given"
    g = nlp.ineq(z)
    h = nlp.eq(z)
    r = nlp.lagrangian_gradient(z, lam, mu)
    primal = max(float(np.max(np.abs(h))) if h.size else 0.0, float(np.max(g, initial=0.0)))
    grad = nlp.gradient(z)
    scale = max(1.0, float(np.max(np.abs(grad)))) if grad.size and np.all(np.isfinite(grad)) else 1.0
    return KKTReport(
        stationarity=float(np.max(np.abs(r))),
        primal_feasibility=primal,
        dual_feasibility=float(max(0.0, -np.min(mu, initial=0.0))),
        complementarity=float(np.max(np.abs(mu * g), initial=0.0)),
        active_set=nlp.constraint_labels(np.flatnonzero(g >= -active_tol)),
        multiplier_source=source,
        lam=lam,
        mu=mu,
        active_tol=active_tol,
        grad_scale=scale,
    )
