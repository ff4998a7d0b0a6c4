"""The compiled layout: the subproblem canonicalized once, and where every round-dependent number went.

The model is written once in CVXPY (:func:`scp_planner.scp.pose.pose`).  A DPP formulation with
``cp.Parameter`` vectors multiplying the variables compiles in time and memory *quadratic* in the number of
linearized rows, and ``problem.solve()`` costs milliseconds of Python per round (numbers in
``docs/design_notes_scp.md``).  So instead:

1. the model is posed with *placeholder constants* -- distinct values where the round-dependent numbers go
   (row coefficients and right-hand sides, trust-box bounds, slack bounds and penalty weights);
2. ``problem.get_problem_data(CLARABEL)`` canonicalizes it once (linear time, no parameters) into
   ``(P, c, A, b, cones)``;
3. :class:`Layout` finds every placeholder in that data (each must occur exactly once, up to sign, or the
   subproblem falls back to ``problem.solve()``) and thereby learns where CVXPY put every round-dependent
   number, every variable column and every constraint row;
4. each round writes the new numbers into those positions, and the subproblem calls Clarabel or OSQP directly
   on the compiled arrays.

*Exact screening* (:func:`drop_screened`): a row whose checked point is farther than ``R + motion * Delta``
from its boundary at ``z_ref`` holds (with zero slack) at every point of the trust box, so it is redundant in
this round; the row, its slack column and the slack's bound row are dropped from the data handed to the solver
(multiplier 0).  The drop works on CSC arrays precomputed with the layout (a slack column has entries only in
its own two rows, and the cost none), so a round costs a few numpy gathers, not ``scipy.sparse`` slicing.

*Layout cache*: the compiled data depend only on the program's *structure* (:func:`layout_key`) -- start, goal
and speed limits are placeholders too, written per problem by :meth:`Layout.bind`.  So a process keeps the
last :func:`set_layout_cache_limit` (16) compiled layouts and a second problem of the same shape (a global
search's classes, a sweep, a re-solve, a team of the same size) skips the compile.  Cached layouts are
read-only; every subproblem works on its own copy of ``b`` and ``A.data``.
"""

from __future__ import annotations

import copy
import threading
import time
from collections import OrderedDict

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from scp_planner.scp.pose import CANON_BACKEND, PosedModel, canon_options, pose, speed_rhs


class LayoutError(RuntimeError):
    """The compiled data are not where the layout expects them (the subproblem falls back to problem.solve)."""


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
        raise LayoutError(f"{what}: found {idx.size} placeholders for {magic.size}")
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


def drop_screened(L: Layout, A_data: np.ndarray, P: sp.csc_matrix, b: np.ndarray, c: np.ndarray,
                   kept: np.ndarray) -> tuple:
    """The solver data without the screened rows (linearized row + slack bound row) and their slack columns.

    A slack column has entries only in its own two rows (and the cost none), so the kept matrix holds the fixed
    entries and the kept rows' entries: their CSC positions, merged in order, give the kept matrix in CSC order
    directly (the kept rows, columns and positions are sorted, so every index is a searchsorted); the work
    scales with the fixed and kept entries, not with all linearized rows."""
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


class Layout:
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
            raise LayoutError("too many placeholders")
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
            raise LayoutError("the cost touches row slack columns")

    def _compile(self, model: PosedModel) -> tuple:
        """``(A, b, c, P, z0)`` of the canonicalized model (A in sorted CSR, P its upper triangle in CSC, z0 the
        first column of ``z``); sets the cone sizes and ``compile_time``."""
        t0 = time.perf_counter()
        data, _chain, _inv = model.prob.get_problem_data(cp.CLARABEL, **canon_options(self.canon_backend))
        self.compile_time = time.perf_counter() - t0
        pp = data["param_prob"]
        cols = pp.var_id_to_col
        if model.z.id not in cols:
            raise LayoutError("variable z not found in the compiled problem")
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
            raise LayoutError("unexpected cone types")
        return A, b, c, P, cols[model.z.id]

    def _locate_keepouts(self, A: sp.csr_matrix, Acsc: sp.csc_matrix, b: np.ndarray, c: np.ndarray,
                         magic: tuple, step: float) -> None:
        """Positions of the linearized rows' placeholders ``magic = (coef, rhs, w_obs, l_obs)``, and checks that
        each row and its slack sit where screening expects them."""
        coef, rhs, w_obs, l_obs = magic
        self.c_obs_pos, _ = _locate(c, w_obs, step, "objective weights (row slack)")
        self.a_pos, self.a_sign = _locate(A.data, coef, step, "row coefficients")
        self.b_rhs_pos, self.b_rhs_sign = _locate(b, rhs, step, "row right-hand sides")
        self.b_lobs_pos, self.b_lobs_sign = _locate(b, l_obs, step, "row slack bounds")
        row_of_entry = np.repeat(np.arange(A.shape[0]), np.diff(A.indptr))
        for w, mf, k0, c0 in self.fams:
            rows = row_of_entry[self.a_pos[c0 : c0 + w * mf]].reshape(w, mf)
            if not np.all(rows == rows[0]) or not np.array_equal(rows[0], self.b_rhs_pos[k0 : k0 + mf]):
                raise LayoutError("linearized rows are not where expected")
        self.obs_row = self.b_rhs_pos
        self.lobs_row = self.b_lobs_pos
        nonneg = slice(self.n_zero, self.n_zero + self.n_nonneg)
        rr = np.concatenate([self.obs_row, self.lobs_row])
        if rr.min() < nonneg.start or rr.max() >= nonneg.stop:
            raise LayoutError("linearized rows outside the nonnegative cone block")
        # the row slack columns must appear only in their two rows
        cnt = np.diff(Acsc.indptr)[self.obs_col]
        if not np.all(cnt == 2):
            raise LayoutError("keep-out slack columns touch other rows")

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
        entries and the kept rows' only: its cost scales with the kept rows, not with all linearized rows."""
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

    def bind(self, nlp) -> Layout:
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


#: compiled layouts kept per process (least recently used dropped first); see :func:`set_layout_cache_limit`
_cache_limit = 16
#: the cached (frozen) layouts by :func:`layout_key`, least recently used first; changed only under the lock
LAYOUT_CACHE: OrderedDict[tuple, Layout] = OrderedDict()
_LAYOUT_LOCK = threading.Lock()


def layout_key(nlp, qp_form: bool, sides: int) -> tuple:
    """What the compiled data depend on: the position count and steps, beta (the cost matrix), the columns
    every linearized row touches (obstacle count, collision model, robots), and the form (and polygon sides
    for the QP form).  Every other problem number -- start, goal, speed limits, obstacle centres, radii and
    velocities, the linearization, trust box and penalty -- is written into the data per problem or round."""
    return (int(nlp.n), int(nlp.N), float(nlp.problem.beta), bool(qp_form), int(sides) if qp_form else 0,
            tuple(f.key for f in nlp.families()))


def _freeze(L: Layout) -> Layout:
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


def cached_layout(nlp, qp_form: bool, sides: int, canon_backend: str | None = CANON_BACKEND) -> tuple[Layout, bool]:
    """The compiled layout for ``nlp``'s structure and whether it came from the cache."""
    key = (*layout_key(nlp, qp_form, sides), canon_backend)
    with _LAYOUT_LOCK:
        L = LAYOUT_CACHE.get(key)
        if L is not None:
            LAYOUT_CACHE.move_to_end(key)
            return L, True
    L = _freeze(Layout(nlp, qp_form, sides, canon_backend))  # compile outside the lock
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
