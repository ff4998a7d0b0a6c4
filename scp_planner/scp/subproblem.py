"""The convex subproblem of one SCP round, posed in CVXPY and compiled once.

Subproblem (all exact except the linearized keep-outs)::

    min  J(z) + w * (sum s_obs + sum s_spd)
    s.t. x_0 = start, x_T = goal
         ||x_{t+1} - x_t||_2 <= v_max + s_spd_t                (SOC form)
         a_j . (x_{t+1} - x_t) <= v_max cos(pi/N) + s_spd_t    (QP form: inscribed N-gon)
         n_k . ((1-a_k) x_i + a_k x_{i+1}) + s_obs_k >= R_k + n_k . c_k   (linearized keep-out)
         z_ref - Delta <= z <= z_ref + Delta                   (trust region, inf-norm box)
         s >= 0

The trust region is an infinity-norm box: it is linear (so the QP form stays a
QP), separable per coordinate, and it bounds the Euclidean motion of every
checked point by ``sqrt(2) * Delta``, which the screening and the ratio test
rely on.

How the round data reach the solver
-----------------------------------
The model is written once in CVXPY (:func:`pose`).  A DPP formulation with
``cp.Parameter`` vectors multiplying the variables compiles in time and memory
*quadratic* in the number of keep-out rows, and ``problem.solve()`` costs
milliseconds of Python per round (numbers in ``docs/design_notes_scp.md``).
So instead:

1. the model is posed with *placeholder constants* -- distinct random values
   where the round-dependent numbers go (keep-out coefficients and right-hand
   sides, trust-box bounds, slack bounds and penalty weights);
2. ``problem.get_problem_data(CLARABEL)`` canonicalizes it once (linear time,
   no parameters) into ``(P, c, A, b, cones)``;
3. :class:`_Layout` finds every placeholder in that data (each must occur
   exactly once, up to sign, or we fall back -- see below) and thereby learns
   where CVXPY put every round-dependent number, every variable column and
   every constraint row;
4. each round writes the new numbers into those positions and calls Clarabel
   (``clarabel.DefaultSolver``) or OSQP directly on the compiled arrays.

*Exact screening*: a keep-out row whose checked point is farther than
``R + sqrt(2) * Delta`` from its centre at ``z_ref`` is satisfied (with zero
slack) by every point of the trust box, so it is redundant in this round's
subproblem; the row, its slack column and the slack's bound row are dropped
from the data handed to the solver (multiplier 0).  The subproblem's solution
set is unchanged.  The drop works on CSC arrays precomputed with the layout (a
slack column has entries only in its own two rows, and the cost none), so a
round costs a few numpy gathers, not ``scipy.sparse`` slicing.

*Layout cache*: the compiled data depend only on the problem's *structure*
(:func:`layout_key`: steps, beta, the segment of every keep-out row, SOC or
polygon form) -- start, goal and ``v_max`` are placeholders too, written per
problem by :meth:`_Layout.bind`.  So a process keeps the last
:data:`LAYOUT_CACHE_SIZE` compiled layouts and a second problem of the same
shape (a global search's classes, a sweep, a re-solve) skips the compile.
Cached layouts are read-only; every :class:`ConvexSubproblem` works on its own
copy of ``b`` and ``A.data``.

The model itself uses one stacked variable ``z = [x, y, s_speed, s_obs]`` and
three constraint objects (endpoints, speed, and one stacked linear inequality
for the trust box, slack bounds and keep-out rows), which keeps CVXPY's one-off
canonicalization short.

For any other solver (SCS, ECOS, ...) or if the layout check ever fails, the
model is posed with the real numbers and solved with ``problem.solve()``.
"""

from __future__ import annotations

import copy
import functools
import threading
import time
import warnings
from collections import OrderedDict
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from scp_planner.nlp.program import NLP

#: solvers that take only QPs: the speed cone is replaced by an inscribed polygon
QP_ONLY_SOLVERS = {"OSQP", "PIQP", "PROXQP", "DAQP", "QPALM", "HIGHS", "CVXOPT_QP"}
#: solvers called directly on the compiled data
DIRECT_SOLVERS = {"CLARABEL", "OSQP"}

DEFAULT_SOLVER_OPTIONS: dict[str, dict] = {
    "CLARABEL": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10, "max_iter": 200},
    "OSQP": {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iter": 50000, "polishing": True, "verbose": False},
    "SCS": {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iters": 100000},
    "ECOS": {"abstol": 1e-9, "reltol": 1e-9, "feastol": 1e-9},
}


#: CVXPY's canonicalization backend for our compiles: the SciPy one builds the same data faster than the
#: default C++ one.  None (CVXPY's default) where this CVXPY has no such backend.
CANON_BACKEND: str | None = getattr(cp, "SCIPY_CANON_BACKEND", None)


def _canon_options() -> dict:
    return {"canon_backend": CANON_BACKEND} if CANON_BACKEND else {}


@functools.lru_cache(maxsize=1)
def _installed() -> tuple[str, ...]:
    return tuple(cp.installed_solvers())  # slow in CVXPY: it probes every interface


def installed_solvers() -> list[str]:
    """CVXPY's installed solvers (cached per process)."""
    return list(_installed())


def resolve_solver(name: str) -> str:
    """Canonical CVXPY solver name or ``ValueError`` naming the field."""
    if not isinstance(name, str):
        raise ValueError(f"solver: expected a solver name, got {name!r}")
    up = name.upper()
    inst = installed_solvers()
    if up not in inst:
        raise ValueError(f"solver: {name!r} is not an installed CVXPY solver (installed: {', '.join(inst)})")
    return up


@dataclass
class SubproblemSolution:
    """Outcome of one convex solve."""

    ok: bool
    status: str
    z: np.ndarray | None
    s_obs: np.ndarray | None
    s_spd: np.ndarray | None
    model_value: float  # J(z) + w * sum(slack) at the solution
    dual_obs: np.ndarray | None
    dual_spd: np.ndarray | None
    solve_time: float  # the solver library's own time (setup + solve, measured around the call)
    wall_time: float  # wall time of the whole solve call (data assembly + solver + unpacking)
    solver: str
    rows_kept: int = -1  # keep-out rows handed to the solver (-1: all, no screening)
    path: str = "direct"  # "direct" (compiled data) or "cvxpy" (problem.solve)


def _row_coefficients(geo: dict, R: np.ndarray, rows=slice(None)) -> tuple[np.ndarray, np.ndarray]:
    """The linearized keep-out rows ``coef . (x_i0, x_i1, y_i0, y_i1) >= rhs`` (of ``rows``) at a geometry."""
    a, n, c = geo["alpha"][rows], geo["n"][rows], geo["c"][rows]
    coef = np.stack([(1 - a) * n[:, 0], a * n[:, 0], (1 - a) * n[:, 1], a * n[:, 1]], axis=1)
    # n.(p - c) >= R  <=>  n.p >= R + n.c
    return coef, R[rows] + np.einsum("ij,ij->i", n, c)


@dataclass
class RoundData:
    """The numbers that change between rounds (what ``update`` computes).

    The keep-out rows' ``coef`` (m, 4: on x_i0, x_i1, y_i0, y_i1) and ``rhs`` (m,) are computed when first
    asked for; :meth:`kept_rows` gives the kept rows' only (all a screened round needs)."""

    geo: dict | None  # the keep-out geometry at the round's reference point (None without rows)
    R: np.ndarray  # (m,) keep-out radii (obstacle radius + margin)
    lb: np.ndarray  # (2N,) trust-box lower bounds on z
    ub: np.ndarray  # (2N,)
    weight: float
    keep: np.ndarray  # (m,) bool: keep-out rows not screened out
    extra: dict = field(default_factory=dict)

    @functools.cached_property
    def _full(self) -> tuple[np.ndarray, np.ndarray]:
        if self.geo is None:
            return np.zeros((0, 4)), np.zeros(0)
        return _row_coefficients(self.geo, self.R)

    @property
    def coef(self) -> np.ndarray:
        return self._full[0]

    @property
    def rhs(self) -> np.ndarray:
        return self._full[1]

    def kept_rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(indices, coef, rhs)`` of the kept rows."""
        kept = np.flatnonzero(self.keep)
        if "_full" in self.__dict__ or self.geo is None:
            return kept, self.coef[kept], self.rhs[kept]
        return (kept, *_row_coefficients(self.geo, self.R, kept))


# ---------------------------------------------------------------------- the model
@dataclass
class PosedModel:
    """The CVXPY model: one stacked variable ``z = [x, y, s_speed, s_obs]``.

    ``ineq_con`` is the one linear inequality ``G z <= h`` holding, in this order, the
    trust box (upper, then lower bounds on ``x, y``), the slack bounds and the keep-out
    rows; the keep-out rows' duals are its last ``m`` entries."""

    prob: cp.Problem
    z: cp.Variable
    N: int
    T: int
    m: int
    ineq_con: cp.Constraint
    speed_con: cp.Constraint

    def values(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``(z_xy, s_speed, s_obs)`` after a solve, or None."""
        v = self.z.value
        if v is None:
            return None
        n = 2 * self.N
        return v[:n], v[n : n + self.T], v[n + self.T :]

    def obs_duals(self) -> np.ndarray:
        """The keep-out rows' multipliers after a solve (zeros when there are none or no duals)."""
        dv = self.ineq_con.dual_value
        if not self.m or dv is None:
            return np.zeros(self.m)
        return np.asarray(dv, dtype=float).ravel()[-self.m :]


def _speed_rows(N: int, T: int, n_var: int, qp_form: bool, sides: int) -> sp.csr_matrix:
    """Speed constraint matrix on ``z``: SOC form ``[s_t; dx_t; dy_t]`` blocks as three
    stacked T-blocks; QP form the rows ``C_j dx_t + S_j dy_t - s_t`` (row ``j*T + t``)."""
    t = np.arange(T)
    if not qp_form:
        # rows 0..T-1: s_t ; rows T..2T-1: dx_t ; rows 2T..3T-1: dy_t
        r = np.concatenate([t, T + t, T + t, 2 * T + t, 2 * T + t])
        c = np.concatenate([2 * N + t, t + 1, t, N + t + 1, N + t])
        v = np.concatenate([np.ones(T), np.ones(T), -np.ones(T), np.ones(T), -np.ones(T)])
        return sp.csr_matrix((v, (r, c)), shape=(3 * T, n_var))
    th = 2 * np.pi * np.arange(sides) / sides
    C, S = np.cos(th), np.sin(th)
    j = np.repeat(np.arange(sides), T)
    tt = np.tile(t, sides)
    row = j * T + tt
    r = np.concatenate([row, row, row, row, row])
    c = np.concatenate([tt + 1, tt, N + tt + 1, N + tt, 2 * N + tt])
    v = np.concatenate([C[j], -C[j], S[j], -S[j], -np.ones(sides * T)])
    return sp.csr_matrix((v, (r, c)), shape=(sides * T, n_var))


def pose(nlp: NLP, qp_form: bool, sides: int, coef: np.ndarray, rhs: np.ndarray, lb: np.ndarray, ub: np.ndarray,
         w_spd: np.ndarray, w_obs: np.ndarray, l_spd: np.ndarray, l_obs: np.ndarray,
         ends: np.ndarray | None = None, v_rhs: np.ndarray | None = None) -> PosedModel:
    """The subproblem in CVXPY with the given numbers (see the module docstring).

    One stacked variable and three constraint objects (endpoints, speed, and one
    stacked linear inequality for the trust box, the slack bounds and the keep-out
    rows) keep the CVXPY compile short: CVXPY's cost is per constraint object.  ``ends`` are
    ``(x_0, y_0, x_T, y_T)`` (default the problem's start and goal) and ``v_rhs`` the
    right-hand sides of the speed rows (default ``v_max``, SOC: one per step; QP:
    ``v_max cos(pi/sides)`` per polygon row ``j*T + t``); both are placeholders when
    the layout is compiled.
    """
    pb = nlp.problem
    N, T = nlp.N, nlp.T
    m = nlp.checks.size
    n_var = 2 * N + T + m
    if ends is None:
        ends = nlp.b_eq
    if v_rhs is None:
        v_rhs = np.full(sides * T if qp_form else T, pb.v_max * (np.cos(np.pi / sides) if qp_form else 1.0))
    z = cp.Variable(n_var, name="z")
    # cost: x'Qx + y'Qy with Q = D1'D1 + beta D2'D2 (the NLP's own matrix)
    Pq = sp.block_diag([nlp.Q, nlp.Q, sp.csr_matrix((T + m, T + m))], format="csr")
    c_lin = np.concatenate([np.zeros(2 * N), w_spd, w_obs])
    objective = cp.quad_form(z, Pq, assume_PSD=True) + c_lin @ z
    E = sp.hstack([nlp.A_eq, sp.csr_matrix((4, T + m))], format="csr")
    # G z <= h: x,y <= ub; -x,-y <= -lb; -s <= -l (slack bounds); -(keep-out row) <= -rhs
    nxy, ns = 2 * N, T + m
    i0 = nlp.checks.seg
    i1 = np.minimum(i0 + 1, T)
    k = np.arange(m)
    r = np.concatenate([np.arange(nxy), nxy + np.arange(nxy), 2 * nxy + np.arange(ns),
                        np.tile(2 * nxy + ns + k, 5)])
    c = np.concatenate([np.arange(nxy), np.arange(nxy), nxy + np.arange(ns),
                        i0, i1, N + i0, N + i1, 2 * N + T + k])
    v = np.concatenate([np.ones(nxy), -np.ones(nxy), -np.ones(ns), -coef.T.ravel(), -np.ones(m)])
    G = sp.csr_matrix((v, (r, c)), shape=(2 * nxy + ns + m, n_var))
    h = np.concatenate([ub, -lb, -l_spd, -l_obs, -rhs])
    ineq_con = G @ z <= h
    Gs = _speed_rows(N, T, n_var, qp_form, sides)
    if qp_form:
        speed_con = Gs @ z <= v_rhs
    else:
        u = Gs @ z
        speed_con = cp.SOC(u[:T] + v_rhs, cp.reshape(u[T:], (2, T), order="C"), axis=0)
    prob = cp.Problem(cp.Minimize(objective), [E @ z == ends, ineq_con, speed_con])
    return PosedModel(prob, z, N, T, m, ineq_con, speed_con)


class _LayoutError(RuntimeError):
    pass


#: placeholders lie on the grid ``_MAGIC_LO + k * step`` inside [_MAGIC_LO, _MAGIC_HI) (exact in
#: binary floating point); the compiled model's own numbers (differences, polygon normals,
#: unit slack coefficients, zeros) all lie far below, and a sum of two placeholders above
_MAGIC_LO, _MAGIC_HI = 1024.0, 2048.0


def _magic_step(total: int) -> float:
    """The largest power-of-two grid step that fits ``total`` placeholders below ``_MAGIC_HI``."""
    step = 1.0
    while total * step >= _MAGIC_HI - _MAGIC_LO:
        step *= 0.5
    return step


def _locate(values: np.ndarray, magic: np.ndarray, step: float, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Index in ``values`` and sign of every ``magic`` entry (each must occur exactly once).

    ``magic`` is a contiguous run of the placeholder grid, so an entry's grid index is
    read off its value (no search).
    """
    av = np.abs(values)
    k0 = int(round((magic[0] - _MAGIC_LO) / step)) if magic.size else 0
    kf = (av - _MAGIC_LO) / step - k0
    cand = np.flatnonzero((kf > -0.5) & (kf < magic.size - 0.5))
    which = np.rint(kf[cand]).astype(np.int64)
    exact = av[cand] == magic[which]
    idx, which = cand[exact], which[exact]
    if idx.size != magic.size or np.any(np.bincount(which, minlength=magic.size) != 1):
        raise _LayoutError(f"{what}: found {idx.size} placeholders for {magic.size}")
    pos = np.empty(magic.size, dtype=np.int64)
    sign = np.empty(magic.size)
    pos[which] = idx
    sign[which] = np.sign(values[idx])
    return pos, sign


def _ragged_range(start: np.ndarray, count: np.ndarray) -> np.ndarray:
    """``concatenate([arange(s, s + c) for s, c in zip(start, count)])`` without the Python loop."""
    count = np.asarray(count, dtype=np.int64)
    total = int(count.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    first = np.repeat(np.cumsum(count) - count, count)
    return np.repeat(np.asarray(start, dtype=np.int64), count) + (np.arange(total) - first)


def _drop_screened(L: _Layout, A_data: np.ndarray, P: sp.csc_matrix, b: np.ndarray, c: np.ndarray,
                   kept: np.ndarray) -> tuple:
    """The solver data without the screened rows (keep-out row + slack bound row) and their slack columns.

    A slack column has entries only in its own two rows (and the cost none), so the kept matrix holds the fixed
    entries and the kept rows' entries: their CSC positions, merged in order, give the kept matrix in CSC order
    directly (the kept rows, columns and positions are sorted, so every index is a searchsorted); the work
    scales with the fixed and kept entries, not with all keep-out rows."""
    ko_sel = L.ko_csc[_ragged_range(L.ko_ptr[kept], np.diff(L.ko_ptr)[kept])]
    ko_sel.sort()
    sel = np.concatenate([L.fixed_csc, ko_sel])
    sel.sort(kind="stable")  # two sorted runs: a linear merge
    rows = np.concatenate([L.fixed_rows, L.obs_row[kept], L.lobs_row[kept]])
    rows.sort()
    cols = np.concatenate([L.fixed_cols, L.obs_col[kept]])
    cols.sort()
    it = L.fixed_rows.dtype  # int32 where the sizes allow (scipy checks int64 indices more slowly)
    ent_col = L.csc_col[sel]
    indptr = np.concatenate([np.searchsorted(ent_col, cols), [sel.size]]).astype(it)
    As = sp.csc_matrix((A_data[L.csc_perm[sel]], np.searchsorted(rows, L.csc_indices[sel]).astype(it), indptr),
                       shape=(rows.size, cols.size), copy=False)
    Ps = sp.csc_matrix((P.data, np.searchsorted(cols, P.indices).astype(it),
                        np.concatenate([P.indptr[cols], [P.nnz]]).astype(it)), shape=(cols.size, cols.size), copy=False)
    n_nonneg = L.n_nonneg - 2 * (L.m - kept.size)
    return Ps, c[cols], As, b[rows], n_nonneg, rows, cols


class _Layout:
    """Where CVXPY's canonicalization put every round-dependent number."""

    def __init__(self, nlp: NLP, qp_form: bool, sides: int):
        N, T, m = nlp.N, nlp.T, nlp.checks.size
        n_v = sides * T if qp_form else T
        # distinct placeholders, one block per role, on an exact grid
        sizes = [4 * m, m, 2 * N, 2 * N, T, m, T, m, 4, n_v]
        total = int(np.sum(sizes))
        step = _magic_step(total)
        if step < 2.0 ** -30:  # pragma: no cover - ~10^12 placeholders
            raise _LayoutError("too many placeholders")
        mag = _MAGIC_LO + step * np.arange(total)
        coef, rhs, ub, lb, w_spd, w_obs, l_spd, l_obs, ends, v_rhs = np.split(mag, np.cumsum(sizes)[:-1])
        # lb must stay below ub only for the model's meaning, not for compiling
        model = pose(nlp, qp_form, sides, coef.reshape(4, m).T, rhs, lb, ub, w_spd, w_obs, l_spd, l_obs,
                     ends=ends, v_rhs=v_rhs)
        A, b, c, P, z0 = self._compile(model)
        nrow, ncol = A.shape
        self.xcol = z0 + np.arange(N)
        self.ycol = z0 + N + np.arange(N)
        self.spd_col = z0 + 2 * N + np.arange(T)
        # problem constants that enter only b: endpoints and speed limit (filled per problem by bind())
        self.b_ends_pos, self.b_ends_sign = _locate(b, ends, step, "endpoint constraints")
        self.b_v_pos, self.b_v_sign = _locate(b, v_rhs, step, "speed limit right-hand sides")
        self.qp_form, self.sides = qp_form, sides
        # locate placeholders
        self.c_spd_pos, _ = _locate(c, w_spd, step, "objective weights (speed slack)")
        self.b_ub_pos, self.b_ub_sign = _locate(b, ub, step, "trust box upper bounds")
        self.b_lb_pos, self.b_lb_sign = _locate(b, lb, step, "trust box lower bounds")
        self.b_lspd_pos, self.b_lspd_sign = _locate(b, l_spd, step, "speed slack bounds")
        self.m = m
        Acsc = A.tocsc()
        if m:
            self.obs_col = z0 + 2 * N + T + np.arange(m)
            self._locate_keepouts(A, Acsc, b, c, (coef, rhs, w_obs, l_obs), step)
        else:
            self.obs_col = np.zeros(0, dtype=int)
        self._speed_multiplier_rows(Acsc, T)
        self.A, self.b, self.c, self.P = A, b, c, P
        self.nrow, self.ncol = nrow, ncol
        self._csc_view(A, P)
        self._screening_index(A)
        if m and np.any(np.diff(P.indptr)[self.obs_col]):
            raise _LayoutError("the cost touches keep-out slack columns")

    def _compile(self, model: PosedModel) -> tuple:
        """``(A, b, c, P, z0)`` of the canonicalized model (A in sorted CSR, P its upper triangle in CSC, z0 the
        first column of ``z``); sets the cone sizes and ``compile_time``."""
        t0 = time.perf_counter()
        data, _chain, _inv = model.prob.get_problem_data(cp.CLARABEL, **_canon_options())
        self.compile_time = time.perf_counter() - t0
        pp = data["param_prob"]
        cols = pp.var_id_to_col
        if model.z.id not in cols:
            raise _LayoutError("variable z not found in the compiled problem")
        A = sp.csr_matrix(data["A"])
        A.sort_indices()
        b = np.asarray(data["b"], dtype=float).copy()
        c = np.asarray(data["c"], dtype=float).copy()
        P = data["P"]
        P = sp.csc_matrix((A.shape[1], A.shape[1])) if P is None else sp.triu(sp.csc_matrix(P)).tocsc()
        dims = data["dims"]
        self.n_zero, self.n_nonneg = int(dims.zero), int(dims.nonneg)
        self.soc = [int(q) for q in dims.soc]
        if dims.exp or dims.psd or dims.p3d:
            raise _LayoutError("unexpected cone types")
        return A, b, c, P, cols[model.z.id]

    def _locate_keepouts(self, A: sp.csr_matrix, Acsc: sp.csc_matrix, b: np.ndarray, c: np.ndarray,
                         magic: tuple, step: float) -> None:
        """Positions of the keep-out rows' placeholders ``magic = (coef, rhs, w_obs, l_obs)``, and checks that
        each row and its slack sit where screening expects them."""
        coef, rhs, w_obs, l_obs = magic
        m = self.m
        self.c_obs_pos, _ = _locate(c, w_obs, step, "objective weights (keep-out slack)")
        self.a_pos, self.a_sign = _locate(A.data, coef, step, "keep-out coefficients")
        self.b_rhs_pos, self.b_rhs_sign = _locate(b, rhs, step, "keep-out right-hand sides")
        self.b_lobs_pos, self.b_lobs_sign = _locate(b, l_obs, step, "keep-out slack bounds")
        row_of_entry = np.repeat(np.arange(A.shape[0]), np.diff(A.indptr))
        rows = row_of_entry[self.a_pos].reshape(4, m)
        if not np.all(rows == rows[0]) or not np.array_equal(rows[0], self.b_rhs_pos):
            raise _LayoutError("keep-out rows are not where expected")
        self.obs_row = self.b_rhs_pos
        self.lobs_row = self.b_lobs_pos
        nonneg = slice(self.n_zero, self.n_zero + self.n_nonneg)
        rr = np.concatenate([self.obs_row, self.lobs_row])
        if rr.min() < nonneg.start or rr.max() >= nonneg.stop:
            raise _LayoutError("keep-out rows outside the nonnegative cone block")
        # the keep-out slack columns must appear only in their two rows
        cnt = np.diff(Acsc.indptr)[self.obs_col]
        if not np.all(cnt == 2):
            raise _LayoutError("keep-out slack columns touch other rows")

    def _speed_multiplier_rows(self, Acsc: sp.csc_matrix, T: int) -> None:
        """The rows (other than its bound) touching each speed slack column: where the speed multipliers are."""
        lo, hi = Acsc.indptr[self.spd_col], Acsc.indptr[self.spd_col + 1]
        which = np.repeat(np.arange(T), hi - lo)
        rws = Acsc.indices[lo[0] : hi[-1]]  # the speed slack columns are contiguous
        keep = rws != self.b_lspd_pos[which]
        self.spd_rows = rws[keep]
        self.spd_which = which[keep]

    def _csc_view(self, A: sp.csr_matrix, P: sp.csc_matrix) -> None:
        """CSC view of A's pattern for the solver: csc data = csr data[csc_perm] (Clarabel and OSQP take CSC)."""
        Pc = P.tocoo()
        self.P_triplets = (Pc.row.astype(np.int64), Pc.col.astype(np.int64), Pc.data.copy())
        probe = sp.csr_matrix((np.arange(A.nnz, dtype=float), A.indices, A.indptr), shape=A.shape).tocsc()
        probe.sort_indices()
        self.csc_perm = probe.data.astype(np.int64)
        self.csc_indices, self.csc_indptr = probe.indices.astype(np.int64), probe.indptr.astype(np.int64)

    def _screening_index(self, A: sp.csr_matrix) -> None:
        """Index arrays for rounds that screen rows out, so that a round's matrix is gathered from the fixed
        entries and the kept rows' only: its cost scales with the kept rows, not with all keep-out rows."""
        nrow, ncol, m = self.nrow, self.ncol, self.m
        # int32 where the sizes allow: these are per-entry arrays, large on big scenes
        itype = np.int32 if max(A.nnz, nrow, ncol) < 2**31 - 1 else np.int64
        self.entry_row = np.repeat(np.arange(nrow, dtype=itype), np.diff(A.indptr))
        if not m:
            return
        # A's entries outside the keep-out rows (fixed), and per keep-out row k the CSR positions of its row's
        # and its slack-bound row's entries (a ragged list)
        is_ko = np.zeros(nrow, dtype=bool)
        is_ko[self.obs_row] = True
        is_ko[self.lobs_row] = True
        self.fixed_pos = np.flatnonzero(~is_ko[self.entry_row]).astype(itype)
        lo = np.stack([A.indptr[self.obs_row], A.indptr[self.lobs_row]], axis=1).ravel()
        hi = np.stack([A.indptr[self.obs_row + 1], A.indptr[self.lobs_row + 1]], axis=1).ravel()
        cnt = (hi - lo).reshape(m, 2).sum(axis=1)
        self.ko_ptr = np.concatenate([[0], np.cumsum(cnt)])
        self.ko_pos = _ragged_range(lo, hi - lo).astype(itype)
        # the same in CSC numbering, so that a screened round's matrix comes out in CSC order from a merge of
        # two sorted position lists (no COO -> CSC conversion, no sort of the kept matrix): the fixed entries'
        # CSC positions (sorted), each keep-out row's (ragged, like ko_pos), the column of every CSC entry,
        # and the rows and columns that are never dropped
        csr_to_csc = np.empty(A.nnz, dtype=itype)
        csr_to_csc[self.csc_perm] = np.arange(A.nnz, dtype=itype)
        self.fixed_csc = np.sort(csr_to_csc[self.fixed_pos])
        self.ko_csc = csr_to_csc[self.ko_pos]
        self.csc_col = np.repeat(np.arange(ncol, dtype=itype), np.diff(self.csc_indptr))
        self.fixed_rows = np.flatnonzero(~is_ko).astype(itype)
        is_slack = np.zeros(ncol, dtype=bool)
        is_slack[self.obs_col] = True
        self.fixed_cols = np.flatnonzero(~is_slack).astype(itype)

    def bind(self, nlp: NLP) -> _Layout:
        """A per-problem copy: start, goal and ``v_max`` written into its own ``b``,
        and its own ``A.data`` (rounds write the keep-out coefficients there).  All
        other arrays are shared with ``self``, which is never written."""
        out = copy.copy(self)
        b = self.b.copy()
        b[self.b_ends_pos] = self.b_ends_sign * nlp.b_eq
        v = nlp.problem.v_max * (np.cos(np.pi / self.sides) if self.qp_form else 1.0)
        b[self.b_v_pos] = self.b_v_sign * v
        out.b = b
        out.A_data = self.A.data.copy()  # A's values in CSR order (A itself, the pattern, stays shared)
        return out


# ---------------------------------------------------------------------- the layout cache
#: compiled layouts kept per process (least recently used dropped first)
LAYOUT_CACHE_SIZE = 16
#: the cached (frozen) layouts by :func:`layout_key`, least recently used first; changed only under the lock
LAYOUT_CACHE: OrderedDict[tuple, _Layout] = OrderedDict()
_LAYOUT_LOCK = threading.Lock()


def layout_key(nlp: NLP, qp_form: bool, sides: int) -> tuple:
    """What the compiled data depend on: steps, beta (the cost matrix), which segment
    every keep-out row sits on (obstacle count and collision model), and the form
    (and polygon sides for the QP form).  Every other problem number -- start,
    goal, ``v_max``, obstacle centres, radii and velocities, the linearization,
    trust box and penalty -- is written into the data per problem or per round."""
    return (int(nlp.T), float(nlp.problem.beta), bool(qp_form), int(sides) if qp_form else 0,
            nlp.checks.seg.astype(np.int64).tobytes())


def _freeze(L: _Layout) -> _Layout:
    """Make every array of a shared layout read-only: a write raises instead of corrupting the cache."""
    for v in vars(L).values():
        if isinstance(v, np.ndarray):
            v.flags.writeable = False
        elif sp.issparse(v):
            for a in (v.data, v.indices, v.indptr):
                a.flags.writeable = False
    return L


def cached_layout(nlp: NLP, qp_form: bool, sides: int) -> tuple[_Layout, bool]:
    """The compiled layout for ``nlp``'s structure and whether it came from the cache."""
    key = layout_key(nlp, qp_form, sides)
    with _LAYOUT_LOCK:
        L = LAYOUT_CACHE.get(key)
        if L is not None:
            LAYOUT_CACHE.move_to_end(key)
            return L, True
    L = _freeze(_Layout(nlp, qp_form, sides))  # compile outside the lock
    with _LAYOUT_LOCK:
        LAYOUT_CACHE[key] = L
        LAYOUT_CACHE.move_to_end(key)
        while len(LAYOUT_CACHE) > LAYOUT_CACHE_SIZE:
            LAYOUT_CACHE.popitem(last=False)
    return L, False


def clear_layout_cache() -> None:
    """Forget every compiled layout (the next solve of each structure compiles again)."""
    with _LAYOUT_LOCK:
        LAYOUT_CACHE.clear()


def layout_cache_size() -> int:
    """Number of compiled layouts currently cached."""
    with _LAYOUT_LOCK:
        return len(LAYOUT_CACHE)


class ConvexSubproblem:
    """The SCP subproblem for one :class:`~scp_planner.nlp.program.NLP`.

    Parameters
    ----------
    nlp : NLP
    solver : str
        CVXPY solver name (default Clarabel).  ``CLARABEL`` and ``OSQP`` are
        called directly on the data CVXPY compiled once; any other installed
        CVXPY solver goes through ``problem.solve()``.
    polygon_sides : int
        Sides of the inscribed polygon replacing the speed cone for QP-only solvers.
    solver_options : dict, optional
        Overrides of :data:`DEFAULT_SOLVER_OPTIONS` for this solver.
    screening : bool
        Drop keep-out rows that provably cannot become active in this round (exact).
    cache : bool
        Reuse a compiled layout of the same structure (:func:`layout_key`) from this
        process's LRU cache, and store a new one there.  ``cache_hit`` says whether
        the compile was skipped; ``build_time`` is the time actually spent.
    """

    def __init__(self, nlp: NLP, solver: str = "CLARABEL", polygon_sides: int = 16, solver_options: dict | None = None,
                 screening: bool = True, cache: bool = True):
        self.nlp = nlp
        self.solver = resolve_solver(solver)
        self.qp_form = self.solver in QP_ONLY_SOLVERS
        if not (isinstance(polygon_sides, int) and polygon_sides >= 3):
            raise ValueError(f"polygon_sides: must be an integer >= 3, got {polygon_sides!r}")
        self.polygon_sides = polygon_sides
        self.options = dict(DEFAULT_SOLVER_OPTIONS.get(self.solver, {}))
        if solver_options:
            self.options.update(solver_options)
        self.screening = bool(screening)
        self.layout: _Layout | None = None
        self.layout_error: str | None = None
        self.cache_hit = False
        t0 = time.perf_counter()
        try:
            if cache:
                shared, self.cache_hit = cached_layout(nlp, self.qp_form, polygon_sides)
            else:
                shared = _Layout(nlp, self.qp_form, polygon_sides)
            self.layout = shared.bind(nlp)
        except _LayoutError as exc:  # pragma: no cover - exercised only if CVXPY changes its canonical form
            self.layout_error = str(exc)
        self.build_time = time.perf_counter() - t0
        self.compiled = self.layout is not None
        self.data: RoundData | None = None
        self.last_overhead = 0.0
        self._soc_cones: list | None = None  # Clarabel's speed cone objects (the same every round)
        self._settings: dict[str, object] = {}
        self.osqp_warm: tuple | None = None  # OSQP's last solution (x, y in the full layout), rho, penalty

    # ------------------------------------------------------------------ update
    @property
    def supports_curvature(self) -> bool:
        """Whether :meth:`update` accepts a curvature term: the direct Clarabel path (an
        interior-point solve of the modified P is as accurate as of the plain one; OSQP's
        first-order iterations on it stall with spurious slack)."""
        return self.layout is not None and self.solver == "CLARABEL"

    def update(self, z_ref: np.ndarray, delta: float, weight: float, curvature=None) -> None:
        """Linearize the keep-out rows at ``z_ref`` and set the trust region and penalty.

        ``curvature`` (a :class:`~scp_planner.scp.curvature.Curvature`, direct path only) adds
        ``1/2 (z - z_ref)^T Q (z - z_ref)`` to the objective (an SQP step; see that module).
        """
        if curvature is not None and not self.supports_curvature:
            raise ValueError(f"curvature: not supported on the {self.solver} problem.solve path")
        nlp = self.nlp
        m = nlp.checks.size
        delta = float(delta)
        z_ref = np.asarray(z_ref, dtype=float)
        geo = None
        if m:
            geo = nlp.check_points(z_ref)
            if self.screening:
                # every point of the box moves <= sqrt(2) delta, so n.(p - c) >= dist - sqrt(2) delta
                keep = geo["dist"] - np.sqrt(2.0) * delta * (1 + 1e-9) - 1e-12 < nlp.checks.R
            else:
                keep = np.ones(m, dtype=bool)
        else:
            keep = np.zeros(0, dtype=bool)
        self.data = RoundData(geo, nlp.checks.R, z_ref - delta, z_ref + delta, float(weight), keep)
        if curvature is not None:
            L = self.layout
            zc = np.concatenate([L.xcol, L.ycol])
            qr, qc, qv = curvature.triplets
            up = qr <= qc  # P is stored as its upper triangle
            pr, pc, pv = L.P_triplets
            P = sp.csc_matrix((np.concatenate([pv, qv[up]]), (np.concatenate([pr, zc[qr[up]]]), np.concatenate([pc, zc[qc[up]]]))),
                              shape=L.P.shape)
            self.data.extra.update({"curvature": curvature, "P": P, "q_add": zc,
                                    "q_val": -curvature.matvec(z_ref), "z_ref": z_ref.copy()})

    # ------------------------------------------------------------------ solve
    def solve(self, solver: str | None = None, options: dict | None = None, *,
              objective_scale: float = 1.0) -> SubproblemSolution:
        """Solve with the current round data.

        ``objective_scale`` (direct path only) hands the solver the objective divided by it -- the same
        minimiser, better scaled when the penalty weight dwarfs the cost -- and multiplies the duals back.
        """
        if self.data is None:
            raise RuntimeError("update() must be called before solve()")
        name = solver or self.solver
        opts = dict(self.options if name == self.solver else DEFAULT_SOLVER_OPTIONS.get(name, {}))
        if options:
            opts.update(options)
        if self.uses_direct_path(name):
            # OSQP warm-starts only the first attempt of a round: a retry (relaxed options) starts cold, so that
            # it is a different attempt, not the same iterations again
            return self._solve_direct(name, opts, objective_scale=float(objective_scale), warm=not options)
        return self.solve_cvxpy(name, opts)

    def uses_direct_path(self, solver: str | None = None) -> bool:
        """Whether ``solve(solver)`` calls the solver on the compiled data (not ``problem.solve``).

        The data are compiled for this instance's form (SOC, or polygon for QP-only solvers); Clarabel
        solves either form, OSQP only the polygon form."""
        name = solver or self.solver
        return self.layout is not None and name in DIRECT_SOLVERS and (name not in QP_ONLY_SOLVERS or self.qp_form)

    def assemble(self) -> tuple:
        """This round's solver data ``(P, q, A, b, n_nonneg, rows, cols)``; ``rows``/``cols`` index the kept
        rows and columns of the full layout (None when no row is screened out)."""
        L, d = self.layout, self.data
        A_data = L.A_data
        b = L.b.copy()
        c = L.c.copy()
        b[L.b_ub_pos] = L.b_ub_sign * d.ub
        b[L.b_lb_pos] = L.b_lb_sign * d.lb
        b[L.b_lspd_pos] = 0.0
        c[L.c_spd_pos] = d.weight
        P = d.extra.get("P", L.P)
        if "q_add" in d.extra:
            c[d.extra["q_add"]] += d.extra["q_val"]
        dropping = bool(L.m) and not np.all(d.keep)
        if L.m:
            kept = self._write_keepouts(A_data, b, c, dropping)
        if dropping:
            return _drop_screened(L, A_data, P, b, c, kept)
        Af = sp.csc_matrix((A_data[L.csc_perm], L.csc_indices, L.csc_indptr), shape=L.A.shape)
        return P, c, Af, b, L.n_nonneg, None, None

    def _write_keepouts(self, A_data: np.ndarray, b: np.ndarray, c: np.ndarray, dropping: bool) -> np.ndarray | None:
        """Write the keep-out rows' coefficients, right-hand sides, slack bounds and weights; returns the kept
        rows when ``dropping`` (then only theirs are written: the others are dropped)."""
        L, d = self.layout, self.data
        kept = None
        if dropping:
            kept, coef, rhs = d.kept_rows()
            a_pos = L.a_pos.reshape(4, L.m)[:, kept].ravel()
            A_data[a_pos] = L.a_sign.reshape(4, L.m)[:, kept].ravel() * coef.T.ravel()
            b[L.b_rhs_pos[kept]] = L.b_rhs_sign[kept] * rhs
        else:
            A_data[L.a_pos] = L.a_sign * d.coef.T.ravel()
            b[L.b_rhs_pos] = L.b_rhs_sign * d.rhs
        b[L.b_lobs_pos] = 0.0
        c[L.c_obs_pos] = d.weight
        return kept

    def _solve_direct(self, name: str, opts: dict, objective_scale: float = 1.0, warm: bool = True) -> SubproblemSolution:
        """Assemble this round's data, call Clarabel or OSQP on them, and map the solution back."""
        L, d = self.layout, self.data
        t0 = time.perf_counter()
        P, q, A, b, n_nonneg, rows, cols = self.assemble()
        if objective_scale != 1.0:
            P, q = P / objective_scale, q / objective_scale
        solve_time = 0.0
        try:
            if name == "CLARABEL":
                status, xs, zs, solve_time, res = self._call_clarabel(P, q, A, b, n_nonneg, opts)
            else:
                start = self.osqp_warm if warm and objective_scale == 1.0 else None
                status, xs, zs, solve_time, res = self._call_osqp(P, q, A, b, opts, start, rows, cols)
        except Exception as exc:  # any solver fault (native crash, bad status, bad data) is a failed round, never a crash
            wall = time.perf_counter() - t0
            return SubproblemSolution(False, f"error: {type(exc).__name__}: {exc}", None, None, None, np.nan, None,
                                      None, solve_time, wall, name, path="direct")
        kept = int(d.keep.sum()) if L.m else 0
        ok = status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and xs.size and np.all(np.isfinite(xs))
        if not ok:
            wall = time.perf_counter() - t0
            return SubproblemSolution(False, str(status), None, None, None, np.nan, None, None, solve_time, wall, name,
                                      rows_kept=kept, path="direct")
        if objective_scale != 1.0:
            zs = zs * objective_scale  # the duals of the unscaled objective
        if cols is not None:
            xf = np.zeros(L.ncol)
            xf[cols] = xs
            zf = np.zeros(L.nrow)
            zf[rows] = zs
        else:
            xf, zf = xs, zs
        if name == "OSQP" and objective_scale == 1.0:
            rho = getattr(res.info, "rho_estimate", None)
            rho = float(rho) if isinstance(rho, (int, float)) and np.isfinite(rho) and rho > 0 else None
            self.osqp_warm = (xf, zf, rho, self.data.weight)  # fresh arrays: nothing else writes them
        return self._unpack(xf, zf, status, solve_time, t0, name, kept)

    def _call_clarabel(self, P, q, A, b, n_nonneg: int, opts: dict) -> tuple:
        """``(status, x, z, solve_time, result)`` of Clarabel on the assembled data."""
        import clarabel

        L = self.layout
        cones = []
        if L.n_zero:
            cones.append(clarabel.ZeroConeT(L.n_zero))
        if n_nonneg:
            cones.append(clarabel.NonnegativeConeT(n_nonneg))
        if self._soc_cones is None:
            self._soc_cones = [clarabel.SecondOrderConeT(k) for k in L.soc]
        cones += self._soc_cones
        st = self._settings.get(name_opts := repr(sorted(opts.items())))
        if st is None:  # one settings object per option set (the solver only reads it)
            st = clarabel.DefaultSettings()
            st.verbose = False
            for k, v in opts.items():
                if k != "verbose":
                    setattr(st, k, v)
            self._settings[name_opts] = st
        ts = time.perf_counter()
        res = clarabel.DefaultSolver(P, q, A, b, cones, st).solve()
        # the solver library's own time: setup (copy, equilibration, symbolic factorization) + solve
        solve_time = time.perf_counter() - ts
        raw = str(res.status)
        status = {"Solved": cp.OPTIMAL, "AlmostSolved": cp.OPTIMAL_INACCURATE}.get(raw, raw)
        return status, np.asarray(res.x), np.asarray(res.z), solve_time, res

    def _call_osqp(self, P, q, A, b, opts: dict, warm: tuple | None, rows, cols) -> tuple:
        """``(status, x, y, solve_time, result)`` of OSQP on the same (zero + nonneg cone) data: ``A x <= b``,
        equalities on the zero rows; ``warm`` is :attr:`osqp_warm` to start from, or None."""
        import osqp

        L = self.layout
        lo = np.full(b.size, -np.inf)
        lo[: L.n_zero] = b[: L.n_zero]
        solver = osqp.OSQP()
        o = {k: v for k, v in opts.items()}
        o.setdefault("verbose", False)
        if warm is not None and warm[2] is not None and warm[3] == self.data.weight:
            o.setdefault("rho", warm[2])  # the last round's step size (OSQP adapts rho), same penalty only
        ts = time.perf_counter()
        solver.setup(P, q, A, lo, b, **o)
        if warm is not None:
            # start from the last round's primal and dual solution, mapped to this round's kept rows and
            # columns (a row screened out last round starts at 0): fewer OSQP iterations, the same solutions
            solver.warm_start(x=warm[0] if cols is None else warm[0][cols],
                              y=warm[1] if rows is None else warm[1][rows])
        res = solver.solve(raise_error=False)
        solve_time = time.perf_counter() - ts  # setup + solve + polish, as for Clarabel
        raw = str(res.info.status)
        status = {"solved": cp.OPTIMAL, "solved inaccurate": cp.OPTIMAL_INACCURATE}.get(raw, raw)
        return status, np.asarray(res.x), np.asarray(res.y), solve_time, res

    def _unpack(self, xf: np.ndarray, zf: np.ndarray, status: str, solve_time: float, t0: float, name: str,
                kept: int) -> SubproblemSolution:
        """The solution in the model's terms (waypoints, slacks, multipliers, model value) from the solver's
        primal ``xf`` and dual ``zf`` in the full layout."""
        L, d = self.layout, self.data
        z = np.concatenate([xf[L.xcol], xf[L.ycol]])
        s_spd = np.maximum(xf[L.spd_col], 0.0)
        s_obs = np.maximum(xf[L.obs_col], 0.0) if L.m else np.zeros(0)
        d_obs = np.maximum(zf[L.obs_row], 0.0) if L.m else np.zeros(0)
        d_spd = np.zeros(self.nlp.T)
        np.add.at(d_spd, L.spd_which, np.maximum(zf[L.spd_rows], 0.0) if self.qp_form else zf[L.spd_rows])
        d_spd = np.maximum(d_spd, 0.0)
        model = self.nlp.objective(z) + d.weight * (float(s_spd.sum()) + float(s_obs.sum()))
        if "curvature" in d.extra:
            model += 0.5 * d.extra["curvature"].quad(z - d.extra["z_ref"])
        wall = time.perf_counter() - t0
        if not np.isfinite(model):
            return SubproblemSolution(False, "nonfinite", None, None, None, np.nan, None, None, solve_time, wall, name)
        return SubproblemSolution(True, str(status), z, s_obs, s_spd, model, d_obs, d_spd, solve_time, wall, name,
                                  rows_kept=kept if L.m else 0, path="direct")

    def solve_cvxpy(self, name: str, opts: dict) -> SubproblemSolution:
        """Pose the model with the round's numbers and call ``problem.solve`` (any CVXPY solver)."""
        d = self.data
        nlp = self.nlp
        T, m = nlp.T, nlp.checks.size
        qp = self.qp_form
        t0 = time.perf_counter()
        model = pose(nlp, qp, self.polygon_sides, d.coef, d.rhs, d.lb, d.ub, np.full(T, d.weight),
                     np.full(m, d.weight), np.zeros(T), np.zeros(m))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # inaccuracy is reported through the status
                model.prob.solve(solver=name, **{**_canon_options(), **opts})
            status = model.prob.status
        except Exception as exc:  # any solver fault is a failed round, never a crash
            status = f"error: {type(exc).__name__}: {exc}"
        wall = time.perf_counter() - t0
        stats = getattr(model.prob, "solver_stats", None)
        st = float(getattr(stats, "solve_time", None) or 0.0) if stats is not None else 0.0
        vals = model.values() if status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) else None
        if vals is None:
            return SubproblemSolution(False, str(status), None, None, None, np.nan, None, None, st, wall, name, path="cvxpy")
        z = np.array(vals[0], dtype=float)
        s_spd = np.maximum(vals[1], 0.0)
        s_obs = np.maximum(vals[2], 0.0)
        mv = nlp.objective(z) + d.weight * (float(s_spd.sum()) + float(s_obs.sum()))
        d_obs = np.maximum(model.obs_duals(), 0.0)
        dv = model.speed_con.dual_value
        if dv is None:
            d_spd = np.zeros(T)
        elif qp:  # polygon row j*T + t
            d_spd = np.maximum(np.asarray(dv, dtype=float), 0.0).reshape(self.polygon_sides, T).sum(axis=0)
        else:
            t_dual = np.asarray(dv[0] if isinstance(dv, (list, tuple)) else dv, dtype=float).ravel()
            d_spd = np.maximum(t_dual[:T], 0.0)
        if not (np.all(np.isfinite(z)) and np.isfinite(mv)):
            return SubproblemSolution(False, "nonfinite", None, None, None, np.nan, None, None, st, wall, name, path="cvxpy")
        return SubproblemSolution(True, str(status), z, s_obs, s_spd, mv, d_obs, d_spd, st, wall, name, path="cvxpy")


def solve_with_retries(sub, relaxed: dict, fallbacks, *, objective_scale: float | None = None
                       ) -> tuple[SubproblemSolution, list[str]]:
    """One round's convex solve with its retries, shared by the single- and multi-robot loops.

    In order, until one succeeds: ``sub.solve()``; the same with the ``relaxed`` options; with
    ``objective_scale`` (direct path only, when given); each solver in ``fallbacks``.  Returns the last
    solution and the events (one line per retry).  The solution's ``solve_time`` and ``wall_time`` are
    the sums over *every* attempt, so that a failed first try's time is not lost.
    """
    events: list[str] = []
    spent = [0.0, 0.0]

    def attempt(**kw) -> SubproblemSolution:
        s = sub.solve(**kw)
        spent[0] += s.solve_time
        spent[1] += s.wall_time
        s.solve_time, s.wall_time = spent
        return s

    sol = attempt()
    if sol.ok:
        return sol, events
    events.append(f"{sol.solver} returned {sol.status}; retrying with relaxed settings")
    sol = attempt(options=relaxed or None)
    if sol.ok:
        return sol, events
    if objective_scale is not None and getattr(sub, "uses_direct_path", lambda: False)():
        events.append(f"{sol.solver} returned {sol.status}; retrying with the objective scaled by 1/{objective_scale:.1e}")
        sol = attempt(options=relaxed or None, objective_scale=objective_scale)
        if sol.ok:
            return sol, events
    for fb in fallbacks:
        events.append(f"{sol.solver} returned {sol.status}; falling back to {fb}")
        sol = attempt(solver=fb)
        if sol.ok:
            return sol, events
    events.append(f"all solvers failed (last: {sol.solver} {sol.status})")
    return sol, events
