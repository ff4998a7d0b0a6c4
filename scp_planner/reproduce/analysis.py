"""The computations behind REPORT.md's answers (bounds, bisection, families).

Everything here is general (any start, goal and circles); the report calls it
on the paper's scenes.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.optimize import LinearConstraint, NonlinearConstraint, minimize, minimize_scalar

from scp_planner.geometry.guesses import initial_guess
from scp_planner.model.problem import Problem
from scp_planner.model.scenarios import PRESETS, scenario
from scp_planner.nlp.program import NLP
from scp_planner.reproduce.context import Context
from scp_planner.verify.bounds import min_speed_lower_bound
from scp_planner.verify.kkt import certify
from scp_planner.verify.metrics import compute_metrics
from scp_planner.verify.result import Status


# ------------------------------------------------------------------ geometry
def tangent_arc_length(start: Any, goal: Any, center: Any, radius: float) -> float:
    """Length of the shortest path from ``start`` to ``goal`` that stays outside one
    open disk (``||p - center|| >= radius`` everywhere on the path).

    If the straight segment misses the disk it is the segment; otherwise the
    path is tangent -- arc -- tangent: ``sqrt(da^2 - r^2) + sqrt(db^2 - r^2) +
    r * (angle(a, b) - acos(r / da) - acos(r / db))`` with ``da, db`` the
    distances of the endpoints to the centre and ``angle(a, b)`` the angle they
    subtend at the centre.

    Raises
    ------
    ValueError
        If ``start`` or ``goal`` lies inside the disk, or ``radius <= 0``.
    """
    a, b, c = (np.asarray(v, dtype=float) for v in (start, goal, center))
    r = float(radius)
    if not r > 0:
        raise ValueError(f"radius: must be > 0, got {radius!r}")
    da, db = float(np.linalg.norm(a - c)), float(np.linalg.norm(b - c))
    for name, d in (("start", da), ("goal", db)):
        if d < r:
            raise ValueError(f"{name}: lies inside the disk (distance {d:.6g} < radius {r:.6g})")
    e = b - a
    L = float(np.linalg.norm(e))
    if L == 0.0:
        return 0.0
    s = float(np.clip(np.dot(c - a, e) / (L * L), 0.0, 1.0))
    if np.linalg.norm(a + s * e - c) >= r:
        return L
    u, v = a - c, b - c
    ang = math.atan2(abs(float(u[0] * v[1] - u[1] * v[0])), float(np.dot(u, v)))  # well conditioned near pi
    arc = ang - math.acos(r / da) - math.acos(r / db)
    return math.sqrt(da * da - r * r) + math.sqrt(db * db - r * r) + r * max(arc, 0.0)


def speed_lower_bound(problem: Problem, samples: int = 7200) -> dict:
    """A certified lower bound on the speed limit any feasible trajectory needs.

    Two arguments, both valid for every collision mode (all check the waypoints):

    * reach: ``T * v_max >= |goal - start|``;
    * waypoint ``t`` must lie outside every (inflated) disk at time ``t`` and
      within ``t * v`` of the start and ``(T - t) * v`` of the goal, so
      ``v >= min over x outside the disks of max(|x - a| / t, |b - x| / (T - t))``.
      That function is quasi-convex with its minimum on the segment; when the
      minimiser lies inside a disk the constrained minimum is on a disk's
      boundary, found by dense sampling of each circle and local refinement.

    Returns a dict with ``bound`` and the binding ``reason``/``waypoint``.
    """
    a, b = np.asarray(problem.start), np.asarray(problem.goal)
    T = problem.steps
    R_add = problem.collision.margin
    best = {"bound": float(np.linalg.norm(b - a)) / T, "reason": "straight-line reach |goal - start| / T",
            "waypoint": None}
    for t in range(1, T):
        centers = [o.center_at(float(t)) for o in problem.obstacles]
        radii = [o.radius + R_add for o in problem.obstacles]
        m = a + (t / T) * (b - a)
        if all(np.linalg.norm(m - c) >= R for c, R in zip(centers, radii)):
            continue

        def f(x: np.ndarray, t: int = t) -> np.ndarray:
            return np.maximum(np.linalg.norm(x - a, axis=-1) / t, np.linalg.norm(x - b, axis=-1) / (T - t))

        lb_t = np.inf
        for j, (c, R) in enumerate(zip(centers, radii)):
            th = np.linspace(0.0, 2 * np.pi, samples, endpoint=False)
            pts = c + R * np.stack([np.cos(th), np.sin(th)], axis=1)
            ok = np.ones(samples, dtype=bool)
            for k, (c2, R2) in enumerate(zip(centers, radii)):
                if k != j:
                    ok &= np.linalg.norm(pts - c2, axis=1) >= R2
            if not ok.any():
                continue
            vals = np.where(ok, f(pts), np.inf)
            i = int(np.argmin(vals))
            h = 2 * np.pi / samples

            def g(theta: float, c: np.ndarray = c, R: float = R) -> float:
                return float(f(c + R * np.array([math.cos(theta), math.sin(theta)])))

            ref = minimize_scalar(g, bounds=(th[i] - h, th[i] + h), method="bounded", options={"xatol": 1e-12})
            lb_t = min(lb_t, float(vals[i]), float(ref.fun))
        if lb_t > best["bound"]:
            best = {"bound": float(lb_t), "reason": f"waypoint {t} must clear the obstacles and stay within reach",
                    "waypoint": t}
    return best


def certified_speed_bound(problem: Problem) -> dict:
    """The larger of two certified lower bounds on the speed limit: :func:`speed_lower_bound` (one waypoint
    must clear the disks and stay within reach of both ends) and :func:`~scp_planner.verify.bounds.min_speed_lower_bound`
    (the shortest collision-free path must fit in ``T`` steps: ``T v >= L(v)``).  Neither dominates, so both
    are computed: on the paper's baseline the first is tighter with waypoint checks (``table1``), the second
    with interpolation points (``tables2-5``)."""
    best = speed_lower_bound(problem)
    sp = float(min_speed_lower_bound(problem))
    if sp > best["bound"]:
        best = {"bound": sp, "reason": "the shortest collision-free path must fit in T steps (T v >= L(v))",
                "waypoint": None}
    return best


# ------------------------------------------------------------------ the paper's own SLSQP setup
def published_style_slsqp(problem: Problem, *, ftol: float = 1e-7, maxiter: int = 800) -> dict:
    """SLSQP set up as the paper's published Table 1 script does, for comparing iteration counts only.

    That script passes no derivatives (scipy differentiates the objective and constraints by finite
    differences), writes the rows squared (``||d_t||^2 <= v_max^2``, ``||x_t - c||^2 >= r^2`` at every
    waypoint) and stops at ``ftol = 1e-7``, ``maxiter = 800``, from the sine guess.  Our
    :func:`~scp_planner.reference.slsqp.solve_slsqp` uses analytic Jacobians of the unsquared rows, which changes
    the iteration count but not the answer.  Waypoint checks (preset ``table1``) only."""
    if problem.collision.mode != "waypoints":
        raise ValueError("collision.mode: the published script checks waypoints only")
    if any(o.velocity[0] or o.velocity[1] for o in problem.obstacles):
        raise ValueError("obstacles: the published script has static obstacles only")
    T, N = problem.steps, problem.steps + 1
    nlp = NLP(problem)
    centers = np.array([o.center for o in problem.obstacles], dtype=float).reshape(-1, 2)
    radii = np.array([o.radius for o in problem.obstacles], dtype=float) + problem.collision.margin

    def speed_sq(z: np.ndarray) -> np.ndarray:
        d = np.diff(np.asarray(z).reshape(2, N), axis=1)
        return np.einsum("it,it->t", d, d)

    def clearance_sq(z: np.ndarray) -> np.ndarray:
        P = np.asarray(z).reshape(2, N).T
        return ((P[:, None, :] - centers[None]) ** 2).sum(axis=-1).ravel()  # (waypoint, obstacle)

    ends = np.zeros((4, 2 * N))
    ends[[0, 1, 2, 3], [0, N, T, N + T]] = 1.0
    b = np.array([problem.start[0], problem.start[1], problem.goal[0], problem.goal[1]], dtype=float)
    cons = [LinearConstraint(ends, b, b), NonlinearConstraint(speed_sq, -np.inf, problem.v_max ** 2)]
    if radii.size:
        cons.append(NonlinearConstraint(clearance_sq, np.tile(radii ** 2, N), np.inf))
    z0 = problem.pack(initial_guess(problem, "sine"))
    res = minimize(nlp.objective, z0, method="SLSQP", constraints=cons, options={"ftol": ftol, "maxiter": maxiter})
    return {"iterations": int(res.nit), "success": bool(res.success), "objective": float(res.fun),
            "message": str(res.message), "ftol": ftol, "maxiter": maxiter}


# ------------------------------------------------------------------ bisection on v_max
def min_feasible_v_max(ctx: Context, preset: str, *, steps: int = 6, beta: float = 0.1, tol: float = 1e-3,
                       hi: float = 3.0, name: str = "baseline") -> dict:
    """Bracket the smallest feasible speed limit of one preset.

    ``upper``: the smallest ``v_max`` at which SCP (sine guess, then straight
    guess) returned a ``converged`` point -- a proof of feasibility there, found
    by a local method, so an upper bound on the true minimum.  ``lower``: the
    certified :func:`certified_speed_bound`.  Bisection between them to ``tol``.
    """
    pb0 = scenario(name, preset, steps=steps, beta=beta)
    lb = certified_speed_bound(pb0)
    lo = lb["bound"]
    n_expected = max(1, int(math.ceil(math.log2(max(hi - lo, tol) / tol)))) + 1
    ctx.expect(2 * n_expected, f"v_max bisection ({preset})")
    trials: list[dict] = []

    def feasible(v: float) -> bool:
        pb = pb0.with_(v_max=v)
        for guess in ("sine", "straight"):
            res = ctx.solve(pb, "scp", guess, table="bisection", param="v_max", value=v, preset=preset)
            if res.status == Status.CONVERGED:
                trials.append({"v_max": v, "guess": guess, "status": res.status.value,
                               "max_speed": res.metrics["max_speed"], "path_length": res.metrics["path_length"]})
                return True
        trials.append({"v_max": v, "guess": "sine+straight", "status": res.status.value})
        return False

    while not feasible(hi):
        lo, hi = hi, 2 * hi
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if feasible(mid):
            hi = mid
        else:
            lo = mid
    return {"preset": preset, "steps": steps, "beta": beta, "upper": hi, "last_failed": lo if lo > lb["bound"] else None,
            "lower": lb["bound"], "lower_reason": lb["reason"], "tol": tol, "trials": trials}


# ------------------------------------------------------------------ Table 1's flat family
def equal_cost_family(problem: Problem, P: np.ndarray, n: int = 3601, span: float = math.pi) -> dict:
    """Rotate the deviation of ``P`` from the straight line about the line's points.

    ``J(line + D)`` depends on ``D`` only through ``D^T H D`` (the straight line is
    the unconstrained minimiser and the cost is isotropic), so every rotation
    ``R(theta) D`` has the same cost.  Returns the contiguous range of
    ``theta`` around 0 whose rotated trajectory is feasible, and the ranges of
    path length, max speed and peak acceleration over it.  A non-empty range
    means the solver's point is one of a continuum of equal-cost points and the
    metrics other than the cost are not determined by the problem.
    """
    P = np.asarray(P, dtype=float)
    nlp = NLP(problem)
    s = np.linspace(0.0, 1.0, problem.steps + 1)[:, None]
    line = np.asarray(problem.start) + s * (np.asarray(problem.goal) - np.asarray(problem.start))
    D = P - line
    J0 = nlp.objective(problem.pack(P))
    thetas = np.linspace(-span, span, n)
    feas = np.zeros(n, dtype=bool)
    J = np.empty(n)
    Ps = []
    for i, th in enumerate(thetas):
        Rm = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
        Q = line + D @ Rm.T
        z = problem.pack(Q)
        g = nlp.ineq(z)
        feas[i] = float(np.max(g, initial=0.0)) <= 1e-9
        J[i] = nlp.objective(z)
        Ps.append(Q)
    i0 = int(np.argmin(np.abs(thetas)))
    lo = hi = i0
    while lo - 1 >= 0 and feas[lo - 1]:
        lo -= 1
    while hi + 1 < n and feas[hi + 1]:
        hi += 1
    idx = range(lo, hi + 1)
    mets = [compute_metrics(problem, Ps[i]) for i in idx]

    def rng(key: str) -> list[float]:
        v = [m[key] for m in mets]
        return [float(min(v)), float(max(v))]

    i_mid = (i0 + hi) // 2
    mid_cert = certify(nlp, problem.pack(Ps[i_mid]))
    return {
        "theta_mid_deg": float(np.degrees(thetas[i_mid])),
        "kkt_stationarity_mid": mid_cert.stationarity,
        "kkt_primal_mid": mid_cert.primal_feasibility,
        "theta_range_deg": [float(np.degrees(thetas[lo])), float(np.degrees(thetas[hi]))],
        "objective": float(J0),
        "objective_spread": float(np.max(np.abs(J[list(idx)] - J0))),
        "path_length": rng("path_length"),
        "max_speed": rng("max_speed"),
        "peak_acceleration": rng("peak_acceleration"),
        "min_clearance_continuous": rng("min_clearance_continuous"),
        "endpoints": [Ps[lo].tolist(), Ps[hi].tolist()],
    }


# ------------------------------------------------------------------ formulations
def formulations(ctx: Context, betas: tuple[float, ...] = (0.01, 0.1, 1.0), steps: int = 6) -> list[dict]:
    """Solve the baseline under every preset at each beta (both methods)."""
    ctx.expect(len(PRESETS) * len(betas) * 2, "formulations")
    rows = []
    for preset in PRESETS:
        for b in betas:
            pb = scenario("baseline", preset, steps=steps, beta=b)
            for method in ("scp", "slsqp"):
                res = ctx.solve(pb, method, "sine", table="formulations", param="preset", value=preset)
                rows.append({"preset": preset, "beta": b, "method": method, "status": res.status.value,
                             "path_length": res.metrics["path_length"],
                             "peak_acceleration": res.metrics["peak_acceleration"],
                             "max_speed": res.metrics["max_speed"],
                             "min_clearance_waypoints": res.metrics["min_clearance_waypoints"],
                             "min_clearance_continuous": res.metrics["min_clearance_continuous"]})
    return rows


def percent_drop(a: float, b: float) -> float:
    """``100 * (a - b) / a``."""
    return 100.0 * (a - b) / a
