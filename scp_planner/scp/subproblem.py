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
:func:`set_layout_cache_limit` (16) compiled layouts and a second problem of the same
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

from scp_planner.nlp.interface import SpeedPattern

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


def _canon_options(backend: str | None) -> dict:
    return {"canon_backend": backend} if backend else {}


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


@dataclass
class RoundData:
    """The numbers that change between rounds (what ``update`` computes).

    Each family's rows ``coef . z[cols] >= rhs`` are computed when first asked for; :meth:`kept_rows` gives
    the kept rows' only (all a screened round needs)."""

    lins: list  # each family's Linearization at the round's reference point (the program's row order)
    lb: np.ndarray  # (n,) trust-box lower bounds on z
    ub: np.ndarray  # (n,)
    weight: float
    keep: np.ndarray  # (m,) bool: linearized rows not screened out
    extra: dict = field(default_factory=dict)

    @functools.cached_property
    def full(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """``(coef, rhs)`` of every row, per family."""
        return [lin.rows() for lin in self.lins]

    @property
    def rhs(self) -> np.ndarray:
        return np.concatenate([r for _, r in self.full]) if self.lins else np.zeros(0)

    def kept_rows(self) -> tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray, np.ndarray]]]:
        """The kept rows' indices (in all rows) and, per family, ``(local indices, coef, rhs)`` of its kept rows."""
        kept = np.flatnonzero(self.keep)
        out, k0 = [], 0
        for i, lin in enumerate(self.lins):
            m = lin.dist.shape[0]
            loc = kept[(kept >= k0) & (kept < k0 + m)] - k0
            if "full" in self.__dict__:
                c, r = self.full[i]
                out.append((loc, c[loc], r[loc]))
            else:
                out.append((loc, *lin.rows(loc)))
            k0 += m
        return kept, out


# ---------------------------------------------------------------------- the model
@dataclass
class PosedModel:
    """The CVXPY model: one stacked variable ``z = [positions, s_speed, s_rows]``.

    ``ineq_con`` is the one linear inequality ``G z <= h`` holding, in this order, the
    trust box (upper, then lower bounds on the positions), the slack bounds and the linearized
    rows; those rows' duals are its last ``m`` entries."""

    prob: cp.Problem
    z: cp.Variable
    n: int  # position variables
    S: int  # speed rows
    m: int  # linearized rows
    ineq_con: cp.Constraint
    speed_con: cp.Constraint

    def values(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``(positions, s_speed, s_rows)`` after a solve, or None."""
        v = self.z.value
        if v is None:
            return None
        n = self.n
        return v[:n], v[n : n + self.S], v[n + self.S :]

    def obs_duals(self) -> np.ndarray:
        """The linearized rows' multipliers after a solve (zeros when there are none or no duals)."""
        dv = self.ineq_con.dual_value
        if not self.m or dv is None:
            return np.zeros(self.m)
        return np.asarray(dv, dtype=float).ravel()[-self.m :]


def _speed_rows(sp_: SpeedPattern, n_xy: int, n_var: int, qp_form: bool, sides: int) -> sp.csr_matrix:
    """Speed constraint matrix on ``z``: SOC form ``[s_t; dx_t; dy_t]`` blocks as three
    stacked S-blocks; QP form the rows ``C_j dx_t + S_j dy_t - s_t`` (row ``j*S + t``)."""
    S = sp_.v.size
    t = np.arange(S)
    if not qp_form:
        # rows 0..S-1: s_t ; rows S..2S-1: dx_t ; rows 2S..3S-1: dy_t
        r = np.concatenate([t, S + t, S + t, 2 * S + t, 2 * S + t])
        c = np.concatenate([n_xy + t, sp_.px, sp_.mx, sp_.py, sp_.my])
        v = np.concatenate([np.ones(S), np.ones(S), -np.ones(S), np.ones(S), -np.ones(S)])
        return sp.csr_matrix((v, (r, c)), shape=(3 * S, n_var))
    th = 2 * np.pi * np.arange(sides) / sides
    C, Sn = np.cos(th), np.sin(th)
    j = np.repeat(np.arange(sides), S)
    tt = np.tile(t, sides)
    row = j * S + tt
    r = np.concatenate([row, row, row, row, row])
    c = np.concatenate([sp_.px[tt], sp_.mx[tt], sp_.py[tt], sp_.my[tt], n_xy + tt])
    v = np.concatenate([C[j], -C[j], Sn[j], -Sn[j], -np.ones(sides * S)])
    return sp.csr_matrix((v, (r, c)), shape=(sides * S, n_var))


def speed_rhs(nlp, qp_form: bool, sides: int) -> np.ndarray:
    """The speed rows' right-hand sides: ``v`` per row (SOC), ``v cos(pi/sides)`` per polygon row ``j*S + s``."""
    v = nlp.speed_pattern.v
    return np.tile(v * np.cos(np.pi / sides), sides) if qp_form else v.copy()


def pose(nlp, qp_form: bool, sides: int, coefs: list[np.ndarray], rhs: np.ndarray, lb: np.ndarray, ub: np.ndarray,
         w_spd: np.ndarray, w_obs: np.ndarray, l_spd: np.ndarray, l_obs: np.ndarray,
         ends: np.ndarray | None = None, v_rhs: np.ndarray | None = None) -> PosedModel:
    """The subproblem in CVXPY with the given numbers (see the module docstring).

    One stacked variable and three constraint objects (endpoints, speed, and one
    stacked linear inequality for the trust box, the slack bounds and the linearized
    rows) keep the CVXPY compile short: CVXPY's cost is per constraint object.  ``coefs``
    are each family's ``(m_f, width_f)`` row coefficients, ``ends`` the endpoint values
    (default the problem's) and ``v_rhs`` the speed rows' right-hand sides (default
    :func:`speed_rhs`); both are placeholders when the layout is compiled.
    """
    fams = nlp.families()
    n_xy, N, S = nlp.n, nlp.N, nlp.n_speed
    m = int(sum(f.size for f in fams))
    n_var = n_xy + S + m
    if ends is None:
        ends = nlp.b_eq
    if v_rhs is None:
        v_rhs = speed_rhs(nlp, qp_form, sides)
    z = cp.Variable(n_var, name="z")
    # cost: u'Qu for every coordinate block (the NLP's own matrix)
    Pq = sp.block_diag([nlp.Q] * (n_xy // N) + [sp.csr_matrix((S + m, S + m))], format="csr")
    c_lin = np.concatenate([np.zeros(n_xy), w_spd, w_obs])
    objective = cp.quad_form(z, Pq, assume_PSD=True) + c_lin @ z
    E = sp.hstack([nlp.A_eq, sp.csr_matrix((nlp.A_eq.shape[0], S + m))], format="csr")
    # G z <= h: z <= ub; -z <= -lb; -s <= -l (slack bounds); -(linearized row) <= -rhs
    ns = S + m
    k = np.arange(m)
    r0 = 2 * n_xy + ns
    r = [np.arange(n_xy), n_xy + np.arange(n_xy), 2 * n_xy + np.arange(ns)]
    c = [np.arange(n_xy), np.arange(n_xy), n_xy + np.arange(ns)]
    v = [np.ones(n_xy), -np.ones(n_xy), -np.ones(ns)]
    k0 = 0
    for f, coef in zip(fams, coefs):
        r.append(np.tile(r0 + k0 + np.arange(f.size), f.cols.shape[1]))
        c.append(f.cols.T.ravel())
        v.append(-coef.T.ravel())
        k0 += f.size
    r.append(r0 + k)
    c.append(n_xy + S + k)
    v.append(-np.ones(m))
    G = sp.csr_matrix((np.concatenate(v), (np.concatenate(r), np.concatenate(c))), shape=(r0 + m, n_var))
    h = np.concatenate([ub, -lb, -l_spd, -l_obs, -rhs])
    ineq_con = G @ z <= h
    Gs = _speed_rows(nlp.speed_pattern, n_xy, n_var, qp_form, sides)
    if qp_form:
        speed_con = Gs @ z <= v_rhs
    else:
        u = Gs @ z
        speed_con = cp.SOC(u[:S] + v_rhs, cp.reshape(u[S:], (2, S), order="C"), axis=0)
    prob = cp.Problem(cp.Minimize(objective), [E @ z == ends, ineq_con, speed_con])
    return PosedModel(prob, z, n_xy, S, m, ineq_con, speed_con)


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

    def __init__(self, nlp, qp_form: bool, sides: int, canon_backend: str | None = CANON_BACKEND):
        self.canon_backend = canon_backend
        fams = nlp.families()
        n_xy, S, n_eq = nlp.n, nlp.n_speed, nlp.A_eq.shape[0]
        m = int(sum(f.size for f in fams))
        n_v = sides * S if qp_form else S
        #: per family: (width, rows, first row, first coefficient placeholder)
        self.fams, k0, c0 = [], 0, 0
        for f in fams:
            w = int(f.cols.shape[1])
            self.fams.append((w, f.size, k0, c0))
            k0, c0 = k0 + f.size, c0 + w * f.size
        # distinct placeholders, one block per role, on an exact grid
        sizes = [c0, m, n_xy, n_xy, S, m, S, m, n_eq, n_v]
        total = int(np.sum(sizes))
        step = _magic_step(total)
        if step < 2.0 ** -30:  # pragma: no cover - ~10^12 placeholders
            raise _LayoutError("too many placeholders")
        mag = _MAGIC_LO + step * np.arange(total)
        coef, rhs, ub, lb, w_spd, w_obs, l_spd, l_obs, ends, v_rhs = np.split(mag, np.cumsum(sizes)[:-1])
        coefs = [coef[c0 : c0 + w * mf].reshape(w, mf).T for w, mf, _, c0 in self.fams]
        # lb must stay below ub only for the model's meaning, not for compiling
        model = pose(nlp, qp_form, sides, coefs, rhs, lb, ub, w_spd, w_obs, l_spd, l_obs, ends=ends, v_rhs=v_rhs)
        A, b, c, P, z0 = self._compile(model)
        nrow, ncol = A.shape
        self.zcol = z0 + np.arange(n_xy)
        self.spd_col = z0 + n_xy + np.arange(S)
        # problem constants that enter only b: endpoints and speed limits (filled per problem by bind())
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
            self.obs_col = z0 + n_xy + S + np.arange(m)
            self._locate_keepouts(A, Acsc, b, c, (coef, rhs, w_obs, l_obs), step)
        else:
            self.obs_col = np.zeros(0, dtype=int)
        self._speed_multiplier_rows(Acsc, S)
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
        data, _chain, _inv = model.prob.get_problem_data(cp.CLARABEL, **_canon_options(self.canon_backend))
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
        self.c_obs_pos, _ = _locate(c, w_obs, step, "objective weights (keep-out slack)")
        self.a_pos, self.a_sign = _locate(A.data, coef, step, "keep-out coefficients")
        self.b_rhs_pos, self.b_rhs_sign = _locate(b, rhs, step, "keep-out right-hand sides")
        self.b_lobs_pos, self.b_lobs_sign = _locate(b, l_obs, step, "keep-out slack bounds")
        row_of_entry = np.repeat(np.arange(A.shape[0]), np.diff(A.indptr))
        for w, mf, k0, c0 in self.fams:
            rows = row_of_entry[self.a_pos[c0 : c0 + w * mf]].reshape(w, mf)
            if not np.all(rows == rows[0]) or not np.array_equal(rows[0], self.b_rhs_pos[k0 : k0 + mf]):
                raise _LayoutError("linearized rows are not where expected")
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

    def bind(self, nlp) -> _Layout:
        """A per-problem copy: start, goal and ``v_max`` written into its own ``b``,
        and its own ``A.data`` (rounds write the keep-out coefficients there).  All
        other arrays are shared with ``self``, which is never written."""
        out = copy.copy(self)
        b = self.b.copy()
        b[self.b_ends_pos] = self.b_ends_sign * nlp.b_eq
        b[self.b_v_pos] = self.b_v_sign * speed_rhs(nlp, self.qp_form, self.sides)
        out.b = b
        out.A_data = self.A.data.copy()  # A's values in CSR order (A itself, the pattern, stays shared)
        return out


# ---------------------------------------------------------------------- the layout cache
#: compiled layouts kept per process (least recently used dropped first); see :func:`set_layout_cache_limit`
_cache_limit = 16
#: the cached (frozen) layouts by :func:`layout_key`, least recently used first; changed only under the lock
LAYOUT_CACHE: OrderedDict[tuple, _Layout] = OrderedDict()
_LAYOUT_LOCK = threading.Lock()


def layout_key(nlp, qp_form: bool, sides: int) -> tuple:
    """What the compiled data depend on: the position count and steps, beta (the cost matrix), the columns
    every linearized row touches (obstacle count, collision model, robots), and the form (and polygon sides
    for the QP form).  Every other problem number -- start, goal, speed limits, obstacle centres, radii and
    velocities, the linearization, trust box and penalty -- is written into the data per problem or round."""
    return (int(nlp.n), int(nlp.N), float(nlp.problem.beta), bool(qp_form), int(sides) if qp_form else 0,
            tuple(f.key for f in nlp.families()))


def _freeze(L: _Layout) -> _Layout:
    """Make every array of a shared layout read-only: a write raises instead of corrupting the cache."""
    for v in vars(L).values():
        if isinstance(v, np.ndarray):
            v.flags.writeable = False
        elif sp.issparse(v):
            for a in (v.data, v.indices, v.indptr):
                a.flags.writeable = False
    return L


def set_layout_cache_limit(n: int) -> int:
    """Keep at most ``n`` compiled layouts per process (0: none); returns the previous limit."""
    global _cache_limit
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise ValueError(f"n: must be an integer >= 0, got {n!r}")
    with _LAYOUT_LOCK:
        old, _cache_limit = _cache_limit, n
        while len(LAYOUT_CACHE) > n:
            LAYOUT_CACHE.popitem(last=False)
    return old


def cached_layout(nlp, qp_form: bool, sides: int, canon_backend: str | None = CANON_BACKEND) -> tuple[_Layout, bool]:
    """The compiled layout for ``nlp``'s structure and whether it came from the cache."""
    key = (*layout_key(nlp, qp_form, sides), canon_backend)
    with _LAYOUT_LOCK:
        L = LAYOUT_CACHE.get(key)
        if L is not None:
            LAYOUT_CACHE.move_to_end(key)
            return L, True
    L = _freeze(_Layout(nlp, qp_form, sides, canon_backend))  # compile outside the lock
    with _LAYOUT_LOCK:
        LAYOUT_CACHE[key] = L
        LAYOUT_CACHE.move_to_end(key)
        while len(LAYOUT_CACHE) > _cache_limit:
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
    """The SCP subproblem of one :class:`~scp_planner.nlp.interface.Program` (one robot or a team).

    Parameters
    ----------
    nlp : Program
        Reads its convex parts (``Q``, ``A_eq``, ``b_eq``, ``speed_pattern``) and its ``families()``.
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
    canon_backend : str or None
        CVXPY's canonicalization backend for the compile (default :data:`CANON_BACKEND`; None: CVXPY's own).
    """

    def __init__(self, nlp, solver: str = "CLARABEL", polygon_sides: int = 16, solver_options: dict | None = None,
                 screening: bool = True, cache: bool = True, canon_backend: str | None = CANON_BACKEND):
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
        self.canon_backend = canon_backend
        self.layout: _Layout | None = None
        self.layout_error: str | None = None
        self.cache_hit = False
        t0 = time.perf_counter()
        try:
            if cache:
                shared, self.cache_hit = cached_layout(nlp, self.qp_form, polygon_sides, canon_backend)
            else:
                shared = _Layout(nlp, self.qp_form, polygon_sides, canon_backend)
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
        delta = float(delta)
        z_ref = np.asarray(z_ref, dtype=float)
        lins, keep = [], []
        for f in self.nlp.families():
            lin = f.linearize(z_ref)
            lins.append(lin)
            if self.screening:
                # every point of the box moves <= motion * delta, so n.(p - c) >= dist - motion * delta
                keep.append(lin.dist - f.motion * delta * (1 + 1e-9) - 1e-12 < lin.R)
            else:
                keep.append(np.ones(f.size, dtype=bool))
        keep = np.concatenate(keep) if keep else np.zeros(0, dtype=bool)
        self.data = RoundData(lins, z_ref - delta, z_ref + delta, float(weight), keep)
        if curvature is not None:
            L = self.layout
            zc = L.zcol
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
            kept, per_family = d.kept_rows()
            for (w, mf, k0, c0), (loc, coef, rhs) in zip(L.fams, per_family):
                a_pos = L.a_pos[c0 : c0 + w * mf].reshape(w, mf)[:, loc].ravel()
                A_data[a_pos] = L.a_sign[c0 : c0 + w * mf].reshape(w, mf)[:, loc].ravel() * coef.T.ravel()
                b[L.b_rhs_pos[k0 + loc]] = L.b_rhs_sign[k0 + loc] * rhs
        else:
            full = d.full
            coef = full[0][0].T.ravel() if len(full) == 1 else np.concatenate([c.T.ravel() for c, _ in full])
            A_data[L.a_pos] = L.a_sign * coef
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
        z = xf[L.zcol]
        s_spd = np.maximum(xf[L.spd_col], 0.0)
        s_obs = np.maximum(xf[L.obs_col], 0.0) if L.m else np.zeros(0)
        d_obs = np.maximum(zf[L.obs_row], 0.0) if L.m else np.zeros(0)
        d_spd = np.zeros(self.nlp.n_speed)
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
        T, m = nlp.n_speed, d.keep.size  # T: speed rows
        qp = self.qp_form
        t0 = time.perf_counter()
        model = pose(nlp, qp, self.polygon_sides, [c for c, _ in d.full], d.rhs, d.lb, d.ub, np.full(T, d.weight),
                     np.full(m, d.weight), np.zeros(T), np.zeros(m))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # inaccuracy is reported through the status
                model.prob.solve(solver=name, **{**_canon_options(self.canon_backend), **opts})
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
        elif qp:  # polygon row j*T + t (T speed rows)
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
