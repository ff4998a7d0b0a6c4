"""The smallest feasible speed limit of a problem, searched locally and bracketed by a certified bound.

``v_min = min_z max_t ||x_{t+1} - x_t||`` subject to the problem's endpoints and
keep-outs (its collision model, margin and moving obstacles; its own ``v_max`` is
ignored).  Solved as the epigraph NLP ::

    min s   s.t.  s^2 - ||d_t||^2 >= 0,   keep-out rows of nlp.NLP <= 0,   h(z) = 0

with scipy's SLSQP and the analytic keep-out Jacobians of :class:`~scp_planner.nlp.program.NLP`,
started from the same homotopy-class guesses as the global search (the problem
is non-convex: each class has its own local minimum), keeping the best point
that satisfies every keep-out row to ``1e-9``.  When no start reaches a feasible
point, an SCP solve at a non-binding speed limit (with its restarts) supplies one.

``v_max_min`` is therefore an upper bound on the true minimum (the best local
minimum found), not a proof of minimality.

What is certified: the returned trajectory is a *witness* -- it is feasible for
any ``v_max >= v_max_min`` -- and ``lower_bound`` (``T v >= L(v)``, from
:mod:`scp_planner.verify.bounds`) proves no ``v_max`` below it is feasible.  With moving obstacles (which ``L``
leaves out) it is raised by :func:`~scp_planner.verify.bounds.waypoint_speed_lower_bound` where that proves more:
every ``v_max`` up to it leaves some waypoint without an admissible position (``lower_bound_kind`` says which).
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import scipy.sparse as sp
from scipy.optimize import minimize

from scp_planner.geometry.guesses import sine_guess, straight_guess
from scp_planner.geometry.homotopy import guess_from_class, k_shortest_classes, trajectory_label
from scp_planner.geometry.tangent import Disk
from scp_planner.model.problem import Problem
from scp_planner.nlp.program import NLP
from scp_planner.reference.blas import one_blas_thread
from scp_planner.scp.restarts import solve_scp
from scp_planner.search.global_search import check_max_classes, default_max_classes
from scp_planner.verify.bounds import min_speed_lower_bound, waypoint_speed_lower_bound


def _epigraph_slsqp(nlp: NLP, P0: np.ndarray, *, ftol: float = 1e-14, maxiter: int = 1000) -> tuple[np.ndarray, float, bool]:
    pb = nlp.problem
    N, T = nlp.N, nlp.T
    z0 = pb.pack(P0)
    d0 = np.diff(P0, axis=0)
    s0 = float(np.max(np.hypot(d0[:, 0], d0[:, 1])))
    u0 = np.concatenate([z0, [s0]])
    A = nlp.eq_jac().toarray()
    A_u = np.hstack([A, np.zeros((A.shape[0], 1))])
    D1 = nlp.D1.toarray()

    def speed(u):
        z, s = u[:-1], u[-1]
        dx, dy = D1 @ z[:N], D1 @ z[N:]
        return s * s - dx * dx - dy * dy

    def speed_jac(u):
        z, s = u[:-1], u[-1]
        dx, dy = D1 @ z[:N], D1 @ z[N:]
        J = np.zeros((T, 2 * N + 1))
        J[:, :N] = -2 * dx[:, None] * D1
        J[:, N : 2 * N] = -2 * dy[:, None] * D1
        J[:, -1] = 2 * s
        return J

    cons = [
        {"type": "eq", "fun": lambda u: nlp.eq(u[:-1]), "jac": lambda u: A_u},
        {"type": "ineq", "fun": speed, "jac": speed_jac},
    ]
    if nlp.checks.size:
        def keep(u):
            return -nlp.ineq(u[:-1])[T:]

        def keep_jac(u):
            G = nlp.ineq_jac(u[:-1])[T:]
            return -sp.hstack([G, sp.csr_matrix((G.shape[0], 1))]).toarray()

        cons.append({"type": "ineq", "fun": keep, "jac": keep_jac})
    c = np.zeros(2 * N + 1)
    c[-1] = 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with one_blas_thread():  # reproducible iterates (see scp_planner.reference.blas)
            res = minimize(lambda u: u[-1], u0, jac=lambda u: c, method="SLSQP", constraints=cons,
                           bounds=[(None, None)] * (2 * N) + [(0.0, None)], options={"ftol": ftol, "maxiter": maxiter})
    z = np.asarray(res.x[:-1], dtype=float)
    return z, float(res.x[-1]), bool(res.success)


def min_speed(problem: Problem, *, max_classes: int | None = None, feas_tol: float = 1e-9) -> dict:
    """Smallest speed limit for which ``problem`` is feasible (see module docstring).

    Returns
    -------
    dict
        ``v_max_min`` (max step of the best feasible witness), ``lower_bound``
        (certified), ``homotopy_class``, ``trajectory``, ``max_keepout_violation``,
        ``classes`` (every start tried), ``time_s``.
    """
    max_classes = check_max_classes(max_classes)
    t0 = time.perf_counter()
    nlp = NLP(problem)
    K = default_max_classes(len(problem.obstacles)) if max_classes is None else max_classes
    witnesses = _Witnesses(problem, nlp, feas_tol)
    for src, P0 in _starts(problem, K):
        ts = time.perf_counter()
        z, _s, ok = _epigraph_slsqp(nlp, P0)
        witnesses.judge(src, z, ok, ts)
    lb = min_speed_lower_bound(problem)
    if witnesses.best is None and np.isfinite(lb):
        # no start reached a feasible point (moving disks are not in the class guesses): SCP at a loose limit finds one
        _scp_witness(problem, nlp, lb, witnesses)
    lb_w = _waypoint_bound(problem, lb, witnesses.best)
    return _min_speed_result(lb, lb_w, witnesses, t0)


def _starts(problem: Problem, K: int) -> list[tuple[str, np.ndarray]]:
    """The epigraph SLSQP's starts: the ``K`` shortest classes of the static keep-out disks, the straight line, the sine."""
    m = problem.collision.margin
    disks = [Disk(i, o.center, o.radius + m) for i, o in enumerate(problem.obstacles) if not o.moving]
    classes, _ = k_shortest_classes(problem, disks, K) if (K and disks) else ([], {})
    starts = [(f"tangent-graph #{i + 1}", guess_from_class(problem, c)) for i, c in enumerate(classes)]
    starts += [("straight", straight_guess(problem)), ("sine", sine_guess(problem))]
    return starts


class _Witnesses:
    """Every candidate witness judged (the ``classes`` table) and the best feasible one,
    ``(v_max, waypoints, violation, label)``."""

    def __init__(self, problem: Problem, nlp: NLP, feas_tol: float) -> None:
        self.problem, self.nlp, self.feas_tol = problem, nlp, feas_tol
        self.rows: list[dict] = []
        self.best: tuple | None = None

    def judge(self, src: str, z: np.ndarray, ok: bool | None, ts: float) -> None:
        """Record one candidate witness ``z`` (``ok``: SLSQP's own success flag, None when not from SLSQP)."""
        problem, nlp = self.problem, self.nlp
        P = problem.unpack(z)
        d = np.diff(P, axis=0)
        vmax = float(np.max(np.hypot(d[:, 0], d[:, 1])))
        g = nlp.ineq(z)[nlp.T :]
        viol = float(max(np.max(g, initial=0.0), np.max(np.abs(nlp.eq(z)))))
        feasible = viol <= self.feas_tol and bool(np.all(np.isfinite(z)))
        self.rows.append({"source": src, "label": trajectory_label(problem, P), "v_max": vmax, "feasible": feasible,
                          "slsqp_success": ok, "max_keepout_violation": viol, "time_s": time.perf_counter() - ts})
        if feasible and (self.best is None or vmax < self.best[0]):
            self.best = (vmax, P, viol, self.rows[-1]["label"])


def _scp_witness(problem: Problem, nlp: NLP, lb: float, witnesses: _Witnesses) -> None:
    """Judge the SCP solution at a non-binding speed limit, then the epigraph SLSQP from it."""
    ts = time.perf_counter()
    dist = float(np.hypot(problem.goal[0] - problem.start[0], problem.goal[1] - problem.start[1]))
    loose = problem.with_(v_max=float(min(1e99, 10.0 * max(lb, dist / problem.steps, 1e-6))))
    res = solve_scp(loose)
    if res.status.value == "converged":
        witnesses.judge("scp witness", problem.pack(res.trajectory), None, ts)
        ts = time.perf_counter()
        z, _s, ok = _epigraph_slsqp(nlp, res.trajectory)
        witnesses.judge("scp witness, then the epigraph SLSQP", z, ok, ts)


def _waypoint_bound(problem: Problem, lb: float, best: tuple | None) -> float:
    """The waypoint-reach bound (``lb`` without moving obstacles)."""
    # moving obstacles: a waypoint with no admissible position at its time may prove more than T v >= L(v) does
    lb_w = lb
    if np.isfinite(lb) and lb > 0 and any(o.moving for o in problem.obstacles):
        dist = float(np.hypot(problem.goal[0] - problem.start[0], problem.goal[1] - problem.start[1]))
        upper = best[0] if best is not None else 10.0 * max(lb, dist / problem.steps)
        lb_w = waypoint_speed_lower_bound(problem, lb, upper)
    return lb_w


_STATEMENT = ("v_max_min: largest step of a feasible witness trajectory (local minima over the homotopy-class "
              "starts, best kept); lower_bound: no v_max below it is feasible (T v >= L(v); with moving "
              "obstacles also: every v_max up to it leaves some waypoint without an admissible position)")


def _min_speed_result(lb: float, lb_w: float, witnesses: _Witnesses, t0: float) -> dict:
    best = witnesses.best
    out = {"v_max_min": None if best is None else best[0], "lower_bound": max(lb, lb_w),
           "lower_bound_kind": "waypoint reach" if lb_w > lb else "shortest-path reach",
           "statement": _STATEMENT, "classes": witnesses.rows, "time_s": time.perf_counter() - t0}
    if best is not None:
        out.update({"homotopy_class": best[3], "trajectory": best[1].tolist(), "max_keepout_violation": best[2]})
    return out


__all__ = ["min_speed"]
