"""Active-set Newton polish: solve the KKT equations of the active set exactly.

Once the SCP iterates have identified which constraints are active, the KKT
point is the root of ::

    grad f(z) + A^T lam + G_A(z)^T mu_A = 0,   h(z) = 0,   g_A(z) = 0,

which Newton's method (with the exact Lagrangian Hessian) finds in a few
steps with quadratic convergence -- this removes the linear tail of SCP and
brings stationarity to ~1e-12.  The result is accepted only if every
multiplier is >= 0 and every inactive row stays feasible; otherwise rows
with negative multipliers are dropped / violated rows added (at most one per
segment and obstacle, see :func:`violated_to_add`) and it retries.

For the single-robot NLP the KKT matrix is assembled straight into LAPACK band
storage (:class:`BandedKKT`: unknowns ordered along the path, endpoints fixed,
no ``scipy.sparse`` per step); other NLPs (the stacked multi-robot one) use a
general sparse KKT matrix with a reverse Cuthill-McKee banded solve.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.sparse.csgraph import reverse_cuthill_mckee

from scp_planner.model.fields import boolean, integer_in, positive_number
from scp_planner.nlp.interface import Program
from scp_planner.nlp.program import NLP, cost_hessian_triplets


@dataclass
class PolishOutcome:
    ok: bool
    z: np.ndarray
    lam: np.ndarray
    mu: np.ndarray
    newton_steps: int
    reason: str
    active: np.ndarray


#: a singular KKT system is solved by dense least squares only up to this size (its cost is cubic)
DENSE_LSTSQ_MAX = 160


@dataclass(frozen=True)
class PolishRules:
    """How the polish corrects its active set and when its Newton gives up (the why: docs/design_notes_scp.md).

    ``budget``: Newton steps of one polish call over all its corrections.  ``drop_fraction``: a restart drops
    every row whose multiplier is <= this x the most negative one.  ``grouped_adds``: a restart adds at most one
    violated keep-out row per (segment, obstacle) group and none to a group with ``group_cap`` active rows
    (:func:`violated_to_add`; False: every violated row).  Newton gives up after ``newton_patience`` steps while
    its KKT residual is above ``newton_progress`` x the first one (a stalled run has a wrong active set)."""

    budget: int = 40
    drop_fraction: float = 0.7
    grouped_adds: bool = True
    group_cap: int = 2
    newton_patience: int = 12
    newton_progress: float = 1e-3

    def __post_init__(self) -> None:
        for name in ("budget", "group_cap", "newton_patience"):
            integer_in(f"polish_rules.{name}", getattr(self, name), 1, 10**9)
        positive_number("polish_rules.newton_progress", self.newton_progress)
        positive_number("polish_rules.drop_fraction", self.drop_fraction)
        if self.drop_fraction > 1:  # above 1 no row would ever be dropped
            raise ValueError(f"polish_rules.drop_fraction: must be in (0, 1], got {self.drop_fraction!r}")
        boolean("polish_rules.grouped_adds", self.grouped_adds)


def _dedupe(nlp: Program, z: np.ndarray, rows: np.ndarray) -> np.ndarray:
    # only one robot's rows are deduplicated here; a stacked program dedupes its candidate sets before the polish
    return nlp.dedupe_active(z, rows) if nlp.robot_layout else rows


def solve_kkt(K: sp.spmatrix, rhs: np.ndarray, *, max_band: int = 400) -> np.ndarray:
    """Solve the (symmetric, indefinite, possibly singular) KKT system ``K d = rhs``.

    The trajectory structure makes ``K`` banded after a reverse Cuthill-McKee
    ordering (each row couples neighbouring waypoints only), so the solve is a
    banded LU with partial pivoting (LAPACK ``gbsv``): linear in T and robust
    on rank-deficient matrices (it reports singularity, where SuperLU can
    crash).  Wide bands (many coincident rows) fall back to dense LU.  Raises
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
    # a singular matrix does not always give an exact zero pivot in floating point: also demand a residual
    if not np.all(np.isfinite(d)) or np.max(np.abs(K @ d - rhs), initial=0.0) > 1e-6 * (1.0 + np.max(np.abs(rhs), initial=0.0)):
        raise np.linalg.LinAlgError("singular KKT matrix")
    return d


def equality_multipliers(nlp: Program, z: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Least-squares ``lam`` for given ``mu``: ``min ||grad f + A^T lam + G^T mu||`` (A has 4 rows)."""
    A = nlp.eq_jac()
    if nlp.robot_layout:  # A selects the four endpoint coordinates: A A^T = I
        r = nlp.gradient(z) + nlp.ineq_jac_t_dot(z, mu)
        return -r[[0, nlp.N, nlp.T, nlp.N + nlp.T]]
    r = nlp.gradient(z) + nlp.ineq_jac(z).T @ np.asarray(mu, dtype=float)
    AAt = (A @ A.T).toarray()
    return np.linalg.solve(AAt, -(A @ r))


class BandedKKT:
    """The KKT matrix of one active set, assembled straight into LAPACK band storage.

    Unknowns are the interior waypoints and the active rows' multipliers; the
    endpoints are fixed (the equality constraints are solved exactly by setting
    them, and their multipliers follow from the endpoint rows of the gradient).
    The unknowns are ordered along the path -- waypoint ``t``'s ``x_t, y_t``, then
    the multipliers of the active rows on segment ``t`` -- so the matrix is
    banded with a width set by the rows per segment, never by ``T``: assembly is
    a few numpy ``bincount`` calls, and the solve is LAPACK's banded LU with
    partial pivoting (``gbsv``), linear in ``T``.  The sparsity pattern is built
    once per active set; each Newton step only writes new values.
    """

    def __init__(self, nlp: NLP, active: np.ndarray):
        T, N = nlp.T, nlp.N
        self.T, self.N = T, N
        active = np.asarray(active, dtype=int)
        self.spd = active[active < T]
        self.ko = active[active >= T] - T
        # anchor segment of each active row: speed row t -> t, keep-out row -> its segment
        anchor = np.concatenate([self.spd, nlp.checks.seg[self.ko]]).astype(int)
        order = np.argsort(anchor, kind="stable")
        interior = np.zeros(T, dtype=int)
        interior[1:] = 2  # block t holds (x_t, y_t) for 1 <= t <= T-1, then its rows' multipliers
        rows_per = np.bincount(anchor, minlength=T)
        self.max_rows_per_segment = int(rows_per.max(initial=0))
        size = interior + rows_per
        off = np.concatenate([[0], np.cumsum(size)[:-1]])
        self.size = int(size.sum())
        zpos = np.full(2 * N, -1, dtype=int)
        zpos[1:T] = off[1:T]
        zpos[N + 1 : N + T] = off[1:T] + 1
        self.zpos = zpos
        rank = np.empty(anchor.size, dtype=int)  # position of each row within its block
        sorted_anchor = anchor[order]
        first = np.searchsorted(sorted_anchor, sorted_anchor, side="left")
        rank[order] = np.arange(anchor.size) - first
        self.mpos = off[anchor] + interior[anchor] + rank  # (spd rows, then keep-out rows)
        self.n_mult = anchor.size
        # constant part: the cost Hessian 2Q on x and on y, restricted to free coordinates
        hr, hc, hv = cost_hessian_triplets(T, float(nlp.problem.beta))
        ri, ci, vi = zpos[hr], zpos[hc], hv
        keep = (ri >= 0) & (ci >= 0)
        self.c_rows, self.c_cols, self.c_vals = ri[keep], ci[keep], vi[keep]
        # speed rows: gradient entries on (x_t, x_t+1, y_t, y_t+1) and Hessian (1/v)[[1,-1],[-1,1]] per axis
        t = self.spd
        self.spd_z = np.stack([t, t + 1, N + t, N + t + 1], axis=1)
        self._rc: tuple | None = None  # (rows, cols, kept-entry mask) of K, set by the first assemble

    def assemble(self, nlp: NLP, z: np.ndarray, mu_spd: np.ndarray, mu_ko: np.ndarray, ev: NLP):
        """Triplets of K (values at ``z``) and the gradient blocks of the active rows."""
        v = nlp.problem.v_max
        zp = self.zpos
        N = self.N
        # active rows' gradients: (rows, 4 z-indices, 4 values)
        t = self.spd
        dx = (z[t + 1] - z[t]) / v
        dy = (z[N + t + 1] - z[N + t]) / v
        g_spd = np.stack([-dx, dx, -dy, dy], axis=1)
        if self.ko.size:
            geo = ev.check_points(z)
            a, n = geo["alpha"], geo["n"]
            i0, i1 = geo["i0"], geo["i1"]
            ko_z = np.stack([i0, i1, N + i0, N + i1], axis=1)
            g_ko = np.stack([-(1 - a) * n[:, 0], -a * n[:, 0], -(1 - a) * n[:, 1], -a * n[:, 1]], axis=1)
            idx_h, Hloc = ev.keepout_local_hessians(z, np.arange(self.ko.size))
        else:
            ko_z = np.zeros((0, 4), dtype=int)
            g_ko = np.zeros((0, 4))
            idx_h, Hloc = ko_z, np.zeros((0, 4, 4))
        Gz = np.vstack([self.spd_z, ko_z])
        Gv = np.vstack([g_spd, g_ko])
        if self._rc is None:
            # the positions depend on the active set only (a row's waypoints are fixed): built once
            R, C = [self.c_rows], [self.c_cols]
            for a_, b_ in ((0, 0), (1, 1), (0, 1), (1, 0)):  # speed Hessians (only same-axis pairs)
                for o in (0, 2):
                    R.append(zp[self.spd_z[:, o + a_]])
                    C.append(zp[self.spd_z[:, o + b_]])
            if self.ko.size:
                R.append(zp[np.repeat(idx_h, 4, axis=1)].ravel())
                C.append(zp[np.tile(idx_h, (1, 4))].ravel())
            mrow = np.repeat(self.mpos, 4)
            gcol = zp[Gz.ravel()]
            R, C = np.concatenate(R + [mrow, gcol]), np.concatenate(C + [gcol, mrow])
            ok = (R >= 0) & (C >= 0)
            self._rc = (R[ok], C[ok], ok)
        R, C, ok = self._rc
        ms = mu_spd / v
        V = [self.c_vals, ms, ms, ms, ms, -ms, -ms, -ms, -ms]
        if self.ko.size:
            V.append((mu_ko[:, None, None] * Hloc).reshape(-1))
        gv = Gv.ravel()
        V = np.concatenate(V + [gv, gv])[ok]
        return R, C, V, Gz, Gv

    def solve(self, R: np.ndarray, C: np.ndarray, V: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        n = self.size
        band = int(np.max(np.abs(R - C), initial=0))
        if n <= 3 * band + 1 or band > 400:
            K = np.zeros((n, n))
            np.add.at(K, (R, C), V)
            with np.errstate(all="ignore"):
                d = np.linalg.solve(K, rhs)
        else:
            ab = np.bincount((band + R - C) * n + C, weights=V, minlength=(2 * band + 1) * n).reshape(2 * band + 1, n)
            with np.errstate(all="ignore"):
                d = sla.solve_banded((band, band), ab, rhs, check_finite=False)
        if not np.all(np.isfinite(d)):
            raise np.linalg.LinAlgError("singular KKT matrix")
        return d

    def dense(self, R: np.ndarray, C: np.ndarray, V: np.ndarray) -> np.ndarray:
        K = np.zeros((self.size, self.size))
        np.add.at(K, (R, C), V)
        return K


def _roundoff_floor(nlp: NLP, z: np.ndarray) -> float:
    """The KKT residual that rounding alone leaves: ``16 eps (max|H_f| max|z| + max|grad f| + 1)``.

    A fixed absolute tolerance (1e-12) is out of reach when the cost Hessian is large, at points the
    relative KKT test accepts."""
    return 16.0 * np.finfo(float).eps * (nlp.hf_absmax * float(np.max(np.abs(z), initial=0.0))
                                          + float(np.max(np.abs(nlp.gradient(z)), initial=0.0)) + 1.0)


def _bad_step(z: np.ndarray, z_start: np.ndarray, max_move: float | None) -> str | None:
    """Why a Newton iterate is refused (moved beyond ``max_move`` from the start, or not finite), else None."""
    if max_move is not None and np.max(np.abs(z - z_start)) > max_move:
        return "Newton moved too far"
    if not np.all(np.isfinite(z)):
        return "non-finite Newton step"
    return None


def _stalled(step: int, residual: float, first: float, rules: PolishRules) -> bool:
    """Whether Newton at ``step`` with KKT ``residual`` (``first`` at step 1) is not converging: near a regular
    KKT point the residual falls quadratically, so after ``rules.newton_patience`` steps it is far below the first."""
    return step > rules.newton_patience and residual > rules.newton_progress * first


@dataclass(frozen=True)
class NewtonLimits:
    """When a Newton run stops: ``max_steps``; converged at KKT residual ``tol`` (raised to the rounding floor);
    refused if an iterate moves more than ``max_move`` (inf-norm) from the start; ``rules`` for the stall test."""

    max_steps: int = 30
    tol: float = 1e-12
    max_move: float | None = None
    rules: PolishRules = PolishRules()


def newton_kkt(nlp: NLP, z: np.ndarray, active: np.ndarray, lam: np.ndarray, mu: np.ndarray,
               **limits: Any) -> PolishOutcome:
    """Newton's method on the KKT equations of the ``active`` rows (equalities kept); ``limits`` are the
    fields of :class:`NewtonLimits`.

    The endpoints are set exactly (the four equality constraints); the unknowns
    are the interior waypoints and the active multipliers (:class:`BandedKKT`);
    the equality multipliers ``lam`` are recovered from the endpoint rows of the
    stationarity condition at the end (``lam`` on input is not needed).
    """
    if not nlp.robot_layout:  # another row layout (the stacked team program): the general sparse path
        return newton_generic(nlp, z, active, lam, mu, **limits)
    lim = NewtonLimits(**limits)
    z = np.array(z, dtype=float)
    z_start = z.copy()
    active = np.asarray(active, dtype=int)
    mu_full = np.zeros(nlp.m)
    mu_full[active] = np.maximum(np.asarray(mu, dtype=float)[active], 0.0)
    T, N = nlp.T, nlp.N
    ends = np.array([0, N, T, N + T])  # A_eq's columns, in its row order
    z[ends] = nlp.b_eq
    kkt = BandedKKT(nlp, active)
    if kkt.size > DENSE_LSTSQ_MAX and kkt.max_rows_per_segment > 4:
        # five or more active rows on one segment touch the same four coordinates: singular whatever z, so
        # skip the assembly and factorization
        return PolishOutcome(False, z_start, lam, mu_full, 0, "singular KKT matrix", active)
    lim = replace(lim, tol=max(lim.tol, _roundoff_floor(nlp, z)))
    return _banded_newton(nlp, kkt, z, z_start, np.asarray(lam, dtype=float), mu_full, active, ends, lim)


def _banded_newton(nlp: NLP, kkt: BandedKKT, z: np.ndarray, z_start: np.ndarray, lam: np.ndarray,
                   mu_full: np.ndarray, active: np.ndarray, ends: np.ndarray, lim: NewtonLimits) -> PolishOutcome:
    """The Newton steps of :func:`newton_kkt` from ``z`` (endpoints set); ``z`` and ``mu_full`` are updated
    in place."""
    T = nlp.T
    # evaluate only the active keep-out rows (a restricted view; speed rows are computed inline)
    ev = nlp.restricted(kkt.ko) if kkt.ko.size else nlp
    free = np.flatnonzero(kkt.zpos >= 0)
    mu_spd = mu_full[kkt.spd]
    mu_ko = mu_full[T + kkt.ko]
    steps = 0
    lam_out = lam
    r0 = np.inf  # the first step's KKT residual
    for steps in range(1, lim.max_steps + 1):
        R, C, V, r, lam_out = _banded_residual(nlp, kkt, ev, z, mu_spd, mu_ko, free, ends)
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(V))):
            return PolishOutcome(False, z_start, lam_out, mu_full, steps, "non-finite KKT data", active)
        rmax = float(np.max(np.abs(r), initial=0.0))
        if rmax <= lim.tol:
            steps -= 1
            break
        if steps == 1:
            r0 = rmax
        elif _stalled(steps, rmax, r0, lim.rules):
            return PolishOutcome(False, z, lam_out, mu_full, steps, "Newton stalled", active)
        d = _banded_step(kkt, R, C, V, r)
        if d is None:
            return PolishOutcome(False, z_start, lam_out, mu_full, steps, "singular KKT matrix", active)
        z[free] += d[kkt.zpos[free]]
        dm = d[kkt.mpos]
        mu_spd = mu_spd + dm[: kkt.spd.size]
        mu_ko = mu_ko + dm[kkt.spd.size :]
        mu_full[kkt.spd] = mu_spd
        mu_full[T + kkt.ko] = mu_ko
        bad = _bad_step(z, z_start, lim.max_move)
        if bad:
            return PolishOutcome(False, z_start, lam_out, mu_full, steps, bad, active)
    else:
        return PolishOutcome(False, z, lam_out, mu_full, steps, "Newton did not converge", active)
    return PolishOutcome(True, z, lam_out, mu_full, steps, "ok", active)


def _banded_residual(nlp: NLP, kkt: BandedKKT, ev: NLP, z: np.ndarray, mu_spd: np.ndarray, mu_ko: np.ndarray,
                     free: np.ndarray, ends: np.ndarray) -> tuple:
    """``(R, C, V, r, lam)``: the KKT matrix's triplets and residual at ``z``, and the equality multipliers
    read off the endpoint rows of the gradient."""
    N, v = nlp.N, nlp.problem.v_max
    R, C, V, Gz, Gv = kkt.assemble(nlp, z, mu_spd, mu_ko, ev)
    mu_a = np.concatenate([mu_spd, mu_ko])
    grad = nlp.gradient(z) + np.bincount(Gz.ravel(), weights=(Gv * mu_a[:, None]).ravel(), minlength=nlp.n)
    t = kkt.spd
    dx, dy = z[t + 1] - z[t], z[N + t + 1] - z[N + t]
    g_spd = (dx * dx + dy * dy - v * v) / (2 * v)
    g_ko = nlp.checks.R[kkt.ko] - ev.check_points(z)["dist"] if kkt.ko.size else np.zeros(0)
    r = np.zeros(kkt.size)
    r[kkt.zpos[free]] = grad[free]
    r[kkt.mpos] = np.concatenate([g_spd, g_ko])
    return R, C, V, r, -grad[ends]


def _banded_step(kkt: BandedKKT, R: np.ndarray, C: np.ndarray, V: np.ndarray, r: np.ndarray) -> np.ndarray | None:
    """The Newton step ``K d = -r`` (least squares when ``K`` is singular and small; None when large)."""
    try:
        d = kkt.solve(R, C, V, -r)
        Kd = np.bincount(R, weights=V * d[C], minlength=kkt.size)
        if np.max(np.abs(Kd + r)) > 1e-6 * (1 + np.max(np.abs(r))):
            raise np.linalg.LinAlgError("singular KKT matrix")
    except (RuntimeError, np.linalg.LinAlgError, ValueError):
        if kkt.size > DENSE_LSTSQ_MAX:
            return None
        d = np.linalg.lstsq(kkt.dense(R, C, V), -r, rcond=None)[0]
    return d


def newton_generic(nlp: Program, z: np.ndarray, active: np.ndarray, lam: np.ndarray, mu: np.ndarray,
                   **limits: Any) -> PolishOutcome:
    """Newton on the KKT equations with a general sparse KKT matrix (any
    :class:`~scp_planner.nlp.interface.Program`, e.g. the stacked team one); ``limits``: :class:`NewtonLimits`."""
    lim = NewtonLimits(**limits)
    z = np.array(z, dtype=float)
    lam = np.array(lam, dtype=float)
    mu_full = np.zeros(nlp.m)
    active = np.asarray(active, dtype=int)
    mu_full[active] = np.maximum(mu[active], 0.0)
    A = nlp.eq_jac()
    n, ne = nlp.n, A.shape[0]
    z_start = z.copy()
    ev, vidx = _active_view(nlp, active)
    mu_ev = np.zeros(ev.m)
    steps = 0
    tol = max(lim.tol, _roundoff_floor(nlp, z))
    r0 = np.inf  # the first step's KKT residual
    for steps in range(1, lim.max_steps + 1):
        mu_ev[vidx] = mu_full[active]
        G, H, r = _generic_residual(nlp, ev, vidx, A, z, lam, mu_full[active], mu_ev)
        rmax = float(np.max(np.abs(r)))
        if rmax <= tol:
            steps -= 1
            break
        if steps == 1:
            r0 = rmax
        elif _stalled(steps, rmax, r0, lim.rules):
            return PolishOutcome(False, z, lam, mu_full, steps, "Newton stalled", active)
        K = sp.bmat([[H, A.T, G.T], [A, None, None], [G, None, None]], format="csc")
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(K.data))):
            return PolishOutcome(False, z_start, lam, mu_full, steps, "non-finite KKT data", active)
        d = _generic_step(K, r)
        if d is None:
            return PolishOutcome(False, z_start, lam, mu_full, steps, "singular KKT matrix", active)
        z = z + d[:n]
        lam = lam + d[n : n + ne]
        mu_full[active] = mu_full[active] + d[n + ne :]
        bad = _bad_step(z, z_start, lim.max_move)
        if bad:
            return PolishOutcome(False, z_start, lam, mu_full, steps, bad, active)
    else:
        return PolishOutcome(False, z, lam, mu_full, steps, "Newton did not converge", active)
    return PolishOutcome(True, z, lam, mu_full, steps, "ok", active)


def _active_view(nlp: Program, active: np.ndarray) -> tuple[Program, np.ndarray]:
    """The program whose rows :func:`newton_generic` evaluates, and the active rows' indices in it: one
    robot's NLP restricted to its active keep-out rows (all speed rows are cheap), else ``nlp`` itself."""
    if nlp.robot_layout and active.size and np.all(np.diff(active) > 0):
        T = nlp.T
        ko = active[active >= T] - T
        return nlp.restricted(ko), np.concatenate([active[active < T], T + np.arange(ko.size)])
    return nlp, active


def _generic_residual(nlp: Program, ev: Program, vidx: np.ndarray, A: sp.spmatrix, z: np.ndarray, lam: np.ndarray,
                      mu_a: np.ndarray, mu_ev: np.ndarray) -> tuple:
    """``(G, H, r)``: the active rows' Jacobian, the Lagrangian Hessian and the KKT residual at ``z``."""
    n, na = nlp.n, vidx.size
    G = ev.ineq_jac(z)[vidx] if na else sp.csr_matrix((0, n))
    H = ev.lagrangian_hessian(z, mu_ev)
    r1 = nlp.gradient(z) + A.T @ lam + (G.T @ mu_a if na else 0.0)
    r2 = nlp.eq(z)
    r3 = ev.ineq(z)[vidx] if na else np.zeros(0)
    return G, H, np.concatenate([r1, r2, r3])


def _generic_step(K: sp.spmatrix, r: np.ndarray) -> np.ndarray | None:
    """The Newton step ``K d = -r`` (least squares when ``K`` is singular and small; None when large)."""
    try:
        d = solve_kkt(K, -r)
        if not np.all(np.isfinite(d)) or np.max(np.abs(K @ d + r)) > 1e-6 * (1 + np.max(np.abs(r))):
            raise np.linalg.LinAlgError("singular KKT matrix")
    except (RuntimeError, np.linalg.LinAlgError):
        if K.shape[0] > DENSE_LSTSQ_MAX:
            return None
        d = np.linalg.lstsq(K.toarray(), -r, rcond=None)[0]
    return d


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
    budget: int | None = None,
    rules: PolishRules = PolishRules(),
) -> PolishOutcome:
    """Active-set Newton with simple active-set corrections (``budget``: Newton steps, default ``rules.budget``).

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
    if nlp.robot_layout:  # speed rows, then keep-out rows: a restricted view of the rows near the boundary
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
    out = _polish(nlp, z, lam, mu, active=active, feas_tol=feas_tol, max_move=max_move, rounds=rounds,
                  budget=rules.budget if budget is None else int(budget), rules=rules)
    if restrict:
        back = np.concatenate([np.arange(T), T + near])
        mu_full = np.zeros(full.m)
        mu_full[back] = out.mu
        out.mu = mu_full
        out.active = back[out.active]
    return out


def violated_to_add(nlp: NLP, g: np.ndarray, viol: np.ndarray, active: np.ndarray, group_cap: int = 2) -> np.ndarray:
    """The violated rows a restart adds: every speed row, and of the keep-out rows at most the most
    violated one per (segment, obstacle) group, none to a group that already has
    ``group_cap`` active rows (single-robot NLP; other NLPs: all of ``viol``).

    A segment's sampled points for one obstacle all touch the same four coordinates, and along an
    arc the points next to an active one are violated together after a Newton step: adding them all
    makes the KKT matrix singular (five rows on one segment) or Newton wander (three); the distance
    along a segment is convex in the fraction, so one or two neighbouring points bind."""
    if not nlp.robot_layout or nlp.checks.continuous or viol.size == 0:
        return viol
    T = nlp.T
    spd, ko = viol[viol < T], viol[viol >= T] - T
    if ko.size == 0:
        return viol
    ch = nlp.checks
    n_obs = int(ch.obs.max()) + 1
    key = ch.seg[ko].astype(np.int64) * n_obs + ch.obs[ko]
    order = np.lexsort((-g[T + ko], key))  # by group, most violated first
    ko, key = ko[order], key[order]
    first = np.r_[True, key[1:] != key[:-1]]
    ko, key = ko[first], key[first]
    act = active[active >= T] - T
    akey, cnt = np.unique(ch.seg[act].astype(np.int64) * n_obs + ch.obs[act], return_counts=True)
    full = akey[cnt >= group_cap]
    ko = ko[~np.isin(key, full)]
    return np.concatenate([spd, T + ko])


def _polish(nlp: NLP, z: np.ndarray, lam: np.ndarray, mu: np.ndarray, *, active: np.ndarray, feas_tol: float,
            max_move: float, rounds: int, budget: int, rules: PolishRules) -> PolishOutcome:
    active = _dedupe(nlp, z, np.unique(np.asarray(active, dtype=int)))
    out = PolishOutcome(False, z, lam, mu, 0, "not run", active)
    total = 0
    for _ in range(rounds):
        out = newton_kkt(nlp, z, active, lam, mu, max_move=max_move, rules=rules)
        total += out.newton_steps
        out.newton_steps = total
        if not out.ok:
            return out
        if total > budget:
            out.ok = False
            out.reason = f"active set did not settle within {budget} Newton steps"
            return out
        g = nlp.ineq(out.z)
        neg = active[out.mu[active] < -1e-12]
        viol = np.setdiff1d(np.flatnonzero(g > feas_tol), active)
        if neg.size == 0 and viol.size == 0:
            out.mu = np.where(out.mu < 0, 0.0, out.mu)
            return out
        # drop the most negative multipliers, add violated rows, restart from the input point
        before = active
        if neg.size:
            # the rows at least drop_fraction as negative as the worst one leave together (the milder ones
            # may turn positive once those are gone, so they stay for the next restart)
            drop = neg[out.mu[neg] <= rules.drop_fraction * float(np.min(out.mu[neg]))]
            active = np.setdiff1d(active, drop)
        if rules.grouped_adds:
            viol = violated_to_add(nlp, g, viol, active, rules.group_cap)
        active = _dedupe(nlp, z, np.union1d(active, viol))
        if np.array_equal(active, before):  # every violated row sits in a full group: nothing left to try
            break
    out.ok = False
    out.reason = "active set did not settle"
    return out
