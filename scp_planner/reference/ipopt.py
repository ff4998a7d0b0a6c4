"""IPOPT through CasADi (optional ``bench`` extra): the same NLP, exact Hessian.

Constraints are posed in the smooth squared forms ``||d_t||^2 <= v^2`` and
``||p_k - c_k||^2 >= R_k^2`` (equivalent feasible set); endpoints are fixed by
variable bounds.  The answer is judged by the same :func:`scp_planner.verify.finalize.finalize`
(independent KKT check) as every other method.  Sampled / waypoint collision
models only (continuous mode raises ``ValueError``).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from scp_planner.geometry.guesses import initial_guess
from scp_planner.model.problem import Problem
from scp_planner.nlp.program import NLP
from scp_planner.verify.finalize import finalize
from scp_planner.verify.result import Result, Status


def available() -> bool:
    try:
        import casadi  # noqa: F401
    except ImportError:
        return False
    return True


def solve_ipopt(problem: Problem, *, guess: Any = "sine", tol: float = 1e-10, max_iter: int = 3000,
                feas_tol: float = 1e-9, kkt_tol: float = 1e-6) -> Result:
    """Solve with IPOPT (CasADi, exact Hessian, MUMPS).  ``converged`` only if IPOPT
    succeeds *and* the independent check passes at ``feas_tol`` / ``kkt_tol``."""
    import casadi as ca

    if problem.collision.mode == "continuous":
        raise ValueError("collision.mode: the IPOPT reference supports 'waypoints' and 'sampled' only")
    nlp = NLP(problem)
    N, T = nlp.N, nlp.T
    t0 = time.perf_counter()
    z = ca.SX.sym("z", 2 * N)
    x, y = z[:N], z[N:]
    Q = nlp.Q.tocoo()
    Qc = ca.DM(ca.Sparsity.triplet(N, N, Q.row.tolist(), Q.col.tolist()), Q.data.tolist())
    f = ca.dot(x, ca.mtimes(Qc, x)) + ca.dot(y, ca.mtimes(Qc, y))
    dx, dy = x[1:] - x[:-1], y[1:] - y[:-1]
    g = [dx * dx + dy * dy]
    lbg = [np.full(T, -np.inf)]
    ubg = [np.full(T, problem.v_max**2)]
    ch = nlp.checks
    if ch.size:
        i0 = ch.seg
        i1 = np.minimum(i0 + 1, T)
        a = ch.alpha
        geo = nlp.check_points(np.zeros(2 * N))  # centres do not depend on z in these modes
        c = geo["c"]
        px = (1 - a) * x[i0.tolist()] + a * x[i1.tolist()]
        py = (1 - a) * y[i0.tolist()] + a * y[i1.tolist()]
        g.append((px - c[:, 0]) ** 2 + (py - c[:, 1]) ** 2)
        lbg.append(ch.R**2)
        ubg.append(np.full(ch.size, np.inf))
    lbx = np.full(2 * N, -np.inf)
    ubx = np.full(2 * N, np.inf)
    for idx, val in zip([0, N, T, N + T], nlp.b_eq):
        lbx[idx] = ubx[idx] = val
    opts = {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "tol": tol, "max_iter": max_iter,
                                             "constr_viol_tol": 1e-10, "fixed_variable_treatment": "make_constraint"}}
    solver = ca.nlpsol("ipopt", "ipopt", {"x": z, "f": f, "g": ca.vertcat(*g)}, opts)
    build = time.perf_counter() - t0
    z0 = problem.pack(initial_guess(problem, guess))
    sol = solver(x0=z0, lbx=lbx, ubx=ubx, lbg=np.concatenate(lbg), ubg=np.concatenate(ubg))
    st = solver.stats()
    elapsed = time.perf_counter() - t0
    zs = np.asarray(sol["x"]).ravel()
    ok = bool(st.get("success", False))
    raw = Status.CONVERGED if ok else (Status.ITERATION_LIMIT if st.get("return_status") == "Maximum_Iterations_Exceeded"
                                       else Status.NOT_CONVERGED)
    if not np.all(np.isfinite(zs)):
        raw, zs = Status.SOLVER_ERROR, z0
    info = {"solver": "IPOPT (CasADi, exact Hessian)", "return_status": st.get("return_status"),
            "model_build_time_s": build, "solver_time_s": float(st.get("t_wall_total", elapsed - build)),
            "casadi_version": ca.__version__}
    return finalize(problem, nlp, zs, method="ipopt", raw_status=raw, message=f"IPOPT: {st.get('return_status')}",
                    iterations=int(st.get("iter_count", 0)), elapsed=elapsed, history=[], feas_tol=feas_tol,
                    kkt_tol=kkt_tol, info=info)
