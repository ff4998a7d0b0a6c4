"""The convex subproblem of one SCP round for one robot or a team: :class:`ConvexSubproblem`.

It poses the round's convex program once in CVXPY (:mod:`scp_planner.scp.pose`), compiles it once -- or takes
the compiled layout of a program of the same structure from the process cache (:mod:`scp_planner.scp.layout`)
-- and every round writes the new linearization, trust box and penalty into the compiled data and calls
Clarabel (``clarabel.DefaultSolver``) or OSQP directly, with the rows that cannot become active screened out.
For any other solver (SCS, ECOS, ...) or if the layout check ever fails, the model is posed with the real
numbers and solved with ``problem.solve()``.  :func:`solve_with_retries` is one round's solve with its retries.
"""

from __future__ import annotations

import functools
import time
import warnings
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from scp_planner.scp.layout import Layout, LayoutError, cached_layout, drop_screened
from scp_planner.scp.pose import CANON_BACKEND, canon_options, pose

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
    rows_kept: int = -1  # linearized rows (keep-out; a team's separation too) handed to the solver (-1: all, no screening)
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
        Drop linearized rows (keep-out, separation) that provably cannot become active in this round (exact).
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
        self.layout: Layout | None = None
        self.layout_error: str | None = None
        self.cache_hit = False
        t0 = time.perf_counter()
        try:
            if cache:
                shared, self.cache_hit = cached_layout(nlp, self.qp_form, polygon_sides, canon_backend)
            else:
                shared = Layout(nlp, self.qp_form, polygon_sides, canon_backend)
            self.layout = shared.bind(nlp)
        except LayoutError as exc:  # pragma: no cover - exercised only if CVXPY changes its canonical form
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
        """Linearize every family's rows at ``z_ref`` and set the trust region and penalty.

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
            return drop_screened(L, A_data, P, b, c, kept)
        Af = sp.csc_matrix((A_data[L.csc_perm], L.csc_indices, L.csc_indptr), shape=L.A.shape)
        return P, c, Af, b, L.n_nonneg, None, None

    def _write_keepouts(self, A_data: np.ndarray, b: np.ndarray, c: np.ndarray, dropping: bool) -> np.ndarray | None:
        """Write the linearized rows' coefficients, right-hand sides, slack bounds and weights; returns the kept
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
                model.prob.solve(solver=name, **{**canon_options(self.canon_backend), **opts})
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
