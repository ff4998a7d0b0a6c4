"""Certified lower bounds and infeasibility certificates from the circles' geometry.

Every feasible trajectory is a polyline from ``start`` to ``goal`` that stays out
of certain disks, so its length is at least the length ``L`` of the shortest
collision-free *continuous* path among those disks (tangent segments and arcs:
the tangent/visibility graph below is exact for circles).  Because the step term
alone satisfies ``sum ||d_t||^2 >= (sum ||d_t||)^2 / T`` (Cauchy-Schwarz) and the
``beta`` term is ``>= 0``::

    J(z) >= L^2 / T        and        T * v_max >= sum ||d_t|| >= L.

Which disks every feasible polyline avoids depends on the collision mode:

* ``continuous``: whole segments keep ``||p - c|| >= R = r + margin``: disk radius ``R``.
* ``sampled`` with ``k`` interior points (``waypoints``: ``k = 0``): consecutive
  checked points on a segment are at most ``v_max / (k + 1)`` apart, and a chord of
  length ``s`` whose ends are outside a circle of radius ``R`` stays outside the
  concentric circle of radius ``sqrt(R^2 - (s/2)^2)`` -- the shrunk radius used.

Moving obstacles are left out (dropping an obstacle can only lower ``L``, so the
bound stays valid).  Radii are further reduced by ``2e-9`` m and ``1e-9``
relative so that points accepted at the solvers' feasibility tolerance
(``1e-9``) are covered, and every geometric test in the graph errs on the side
of *accepting* an edge (which can only lower ``L``).
"""

from __future__ import annotations

import copy
import functools
import math

import numpy as np

from scp_planner.geometry.tangent import bound_disks, detour_length, shortest_length
from scp_planner.model.problem import Problem
from scp_planner.model.team import MultiProblem
from scp_planner.nlp.program import NLP
from scp_planner.verify.result import Status


def lower_bound(problem: Problem) -> dict:
    """Certified lower bound on the objective: ``{"lower_bound": L^2/T, "length": L, ...}``."""
    L = shortest_length(problem)
    return {
        "lower_bound": L * L / problem.steps if math.isfinite(L) else math.inf,
        "length": L,
        "statement": "J >= (sum ||d_t||)^2 / T >= L^2 / T; L = shortest continuous path around the bound disks",
        "disks": [{"obstacle": d.index, "radius": d.radius} for d in bound_disks(problem)],
    }


def min_speed_lower_bound(problem: Problem, tol: float = 1e-10, *, max_evals: int = 200,
                          start: tuple[float, float] | None = None) -> float:
    """Smallest ``v`` with ``T v >= L(v)`` (``L`` shrinks as ``v`` grows in sampled modes):
    no speed limit below it is feasible.

    With ``f(v) = L(v) / T`` nonincreasing, ``v - f(v)`` is increasing, so the answer ``v*`` splits the line:
    ``v < f(v)`` exactly below it.  A point ``lo`` with ``lo < f(lo)`` is below ``v*`` and ``f(lo)`` is above
    it; a point ``hi`` above ``v*`` maps to ``f(hi) <= v*``.  So the iteration ``lo -> f(lo) -> f(f(lo))``
    brackets ``v*`` from both sides and every lower end is a valid bound -- a few shortest paths when ``L``
    depends weakly on ``v`` (as the chord shrink makes it), bisection where a step makes no progress.
    ``start = (lo, f(lo))`` with ``lo < f(lo)`` skips the first evaluation; ``max_evals`` caps the
    shortest-path computations (the result is then the best lower end found, still a valid bound).
    """
    T = problem.steps
    dist = float(np.hypot(problem.goal[0] - problem.start[0], problem.goal[1] - problem.start[1]))
    if problem.collision.mode == "continuous":
        return shortest_length(problem) / T

    memo: dict[float, float] = {}

    def f(v: float) -> float:  # one shortest path per distinct v (a bisection step re-reads the last midpoint)
        if v not in memo:
            memo[v] = shortest_length(problem, v) / T
        return memo[v]

    if start is None:
        lo = dist / T
        f_lo = f(lo)
    else:
        lo, f_lo = float(start[0]), float(start[1])
        memo[lo] = f_lo
    if lo >= f_lo:  # the reach of the straight line already suffices at the smallest possible speed
        return lo
    hi = f_lo  # above v* (lo is below it)
    evals = 0
    while hi - lo > tol * max(1.0, hi) and evals < max_evals:
        evals += hi not in memo
        c = f(hi)  # <= v*
        fixed_point_step = c > lo
        if not fixed_point_step:  # no progress from the fixed-point step (L jumps where disks part): bisect
            c = 0.5 * (lo + hi)
        evals += c not in memo
        fc = f(c)
        if c < fc:
            lo, hi = c, min(hi, fc)
        elif fixed_point_step:  # c <= v* <= c: the answer itself
            return c
        else:
            hi = c
    return lo


def length_certificate(problem: Problem) -> dict | None:
    """Infeasibility certificate ``T * v_max < L`` (or ``None`` when it does not apply); memoized per problem
    (every run of a restart chain asks again), a fresh copy each call."""
    cert = _length_certificate(problem)
    return None if cert is None else copy.deepcopy(cert)


@functools.lru_cache(maxsize=32)
def _length_certificate(problem: Problem) -> dict | None:
    T, v = problem.steps, problem.v_max
    reach = T * v
    if not problem.obstacles:
        return None
    # an explicit clear path no longer than the reach proves L <= reach: no certificate, and no graph
    W = detour_length(problem.start, problem.goal, bound_disks(problem))
    if W is not None and W <= reach:
        return None
    L = shortest_length(problem)
    if not reach < L * (1 - 1e-12):
        return None
    disks = bound_disks(problem)
    return {
        "kind": "shortest-path reach",
        "statement": (
            "every feasible polyline avoids the listed disks, so its length is >= L (shortest continuous path "
            "among them); T steps of length <= v_max cover at most T*v_max < L"
        ),
        "collision_mode": problem.collision.mode,
        "disks": [{"obstacle": d.index, "center": list(d.center), "radius": d.radius} for d in disks],
        "distance": L,
        "distance_name": "L (shortest collision-free path)",
        "straight_distance": float(np.hypot(problem.goal[0] - problem.start[0], problem.goal[1] - problem.start[1])),
        "steps": T,
        "v_max": v,
        "reach": reach,
        # bracketing from (v_max, L / T): a few shortest paths where L(v) is smooth, <= 40 where it jumps (design notes)
        "v_max_needed": min_speed_lower_bound(problem, tol=1e-9, max_evals=40, start=(v, L / T)),
    }


def straight_line_certificate(problem: Problem) -> dict | None:
    """``T * v_max < |goal - start|`` proves infeasibility: returns the certificate or None."""
    dist = float(np.hypot(problem.goal[0] - problem.start[0], problem.goal[1] - problem.start[1]))
    reach = problem.steps * problem.v_max
    if reach < dist * (1 - 1e-12):
        return {
            "kind": "straight-line reach",
            "statement": "every path needs length >= |goal - start| but T steps of length <= v_max cover at most T*v_max",
            "distance": dist,
            "distance_name": "|goal - start|",
            "steps": problem.steps,
            "v_max": problem.v_max,
            "reach": reach,
            "v_max_needed": dist / problem.steps,
        }
    return None


def fixed_path_certificate(problem: Problem) -> dict | None:
    """With ``T = 1`` both waypoints are fixed, so the only path is the segment from start to goal: if
    it violates a keep-out row, no feasible path exists.  Returns that certificate or None.

    The violation must exceed the rounding of the distance computation to count: ``1e-10`` x the
    largest magnitude involved (waypoint coordinates, and centre plus radius of every disk -- a huge
    disk standing in for a wall rounds ``R - ||p - c||`` at ``1e-16 R``); a violation above that but
    below ``feas_tol`` is still an infeasible problem, exactly."""
    if problem.steps != 1 or not problem.obstacles:
        return None

    nlp = NLP(problem)
    z = problem.pack(np.array([problem.start, problem.goal], dtype=float))
    g = nlp.ineq(z)[nlp.T:]
    if g.size == 0:
        return None
    k = int(np.argmax(g))
    if not g[k] > 1e-10 * fixed_path_scale(problem):
        return None
    obs = int(nlp.checks.obs[k])
    return {
        "kind": "fixed path",
        "statement": ("with T = 1 both waypoints are the fixed start and goal, so the only path is the segment "
                      "between them, and it enters a keep-out disk"),
        "collision_mode": problem.collision.mode,
        "obstacle": obs,
        "max_violation": float(g[k]),
        "steps": 1,
    }


def fixed_path_scale(problem: Problem) -> float:
    """The magnitude that bounds the rounding of a keep-out row of the fixed segment (see
    :func:`fixed_path_certificate`): waypoints, and each disk's centre (over the step) plus radius."""
    m = max(1.0, *(abs(v) for v in (*problem.start, *problem.goal)))
    for o in problem.obstacles:
        c = np.abs(np.asarray(o.center, dtype=float)) + np.abs(np.asarray(o.velocity, dtype=float)) * problem.steps
        m = max(m, float(np.max(c)) + o.radius + problem.collision.margin)
    return m


#: relaxation of every row of waypoint ``k``'s region (and of the candidates' test), x the scene's magnitude: above
#: the solvers' feas_tol (1e-9) and the points' rounding, so the test errs towards "feasible", never a false one
WAYPOINT_TOL = 1e-8

#: the solvers' default per-step speed slack: an accepted trajectory's steps are up to ``v_max + 1e-9`` long, so the
#: reach radii of waypoint ``k`` are widened by ``k`` (and ``T - k``) times this
WAYPOINT_STEP_SLACK = 1e-9


def _circle_pair_points(Q: np.ndarray, r: np.ndarray, gap: float = 0.0) -> np.ndarray:
    """The intersection points of every pair of circles (centres ``Q``, radii ``r``); a pair within
    ``1e-7`` (relative) of tangency contributes its tangent point, and a pair that misses tangency (outside each
    other or one inside the other) by at most ``gap`` contributes the points ``Q[i] +- r[i] u`` on the line of the
    centres, one of which is within that gap of both circles."""
    i, j = np.triu_indices(r.size, 1)
    d_vec = Q[j] - Q[i]
    d = np.hypot(d_vec[:, 0], d_vec[:, 1])
    ok = d > 0
    i, j, d_vec, d = i[ok], j[ok], d_vec[ok], d[ok]
    u = d_vec / d[:, None]
    miss = np.maximum(d - (r[i] + r[j]), np.abs(r[i] - r[j]) - d)
    close = (miss > 0) & (miss <= gap)
    extra = [Q[i[close]] + r[i[close], None] * u[close], Q[i[close]] - r[i[close], None] * u[close]]
    with np.errstate(over="ignore"):  # |a| past 1e154 (nearly concentric huge circles): no intersection, h2 = -inf
        a = (r[i] ** 2 - r[j] ** 2 + d * d) / (2 * d)
        h2 = r[i] ** 2 - a * a
    near = h2 >= -((1e-7 * (r[i] + r[j])) ** 2)
    i, j, u, a, h2 = i[near], j[near], u[near], a[near], h2[near]
    base = Q[i] + a[:, None] * u
    w = np.stack([-u[:, 1], u[:, 0]], axis=1) * np.sqrt(np.maximum(h2, 0.0))[:, None]
    return np.concatenate([base + w, base - w, *extra])


def _any_in_region(cand: np.ndarray, s, a, g, b, C: np.ndarray, R: np.ndarray, tol: float) -> bool:
    """Whether a candidate point is within ``tol`` of both reach disks and of outside every keep-out disk."""
    ok = (np.hypot(*(cand - s).T) <= a + tol) & (np.hypot(*(cand - g).T) <= b + tol)
    for c, rr in zip(C, R):
        if not ok.any():
            return False
        ok &= np.hypot(*(cand - c).T) >= rr - tol
    return bool(ok.any())


def waypoint_certificate(problem: Problem) -> dict | None:
    """Infeasibility certificate from one waypoint (see :func:`_waypoint_certificate`); memoized per problem
    (the global search's class solves ask for the same problem's), a fresh copy each call."""
    cert = _waypoint_certificate(problem)
    return None if cert is None else copy.deepcopy(cert)


@functools.lru_cache(maxsize=32)
def _waypoint_certificate(problem: Problem) -> dict | None:
    """Infeasibility certificate from one waypoint: some interior waypoint ``k`` has nowhere to go.

    Waypoint ``k`` is a checked point in every collision mode, so it lies outside every keep-out disk at
    time ``k`` (moving obstacles included: centre ``c + k * velocity``); and within ``k * v_max`` of the
    start and ``(T - k) * v_max`` of the goal.  If that region is empty for some ``k``, no trajectory exists.

    The region tested is ``F`` with every row relaxed by ``tol`` = :data:`WAYPOINT_TOL` x the scene's magnitude
    (the reach radii also by :data:`WAYPOINT_STEP_SLACK` per step): a waypoint the solvers would accept at their
    feasibility tolerance lies in it, so a certificate never contradicts a converged run.  That region is
    compact, and a linear function's minimum over it, when nonempty, lies at an intersection point of two of
    its circles or at the extreme point of one of the two reach disks (on a keep-out circle alone the function
    can always decrease further outside the disk), so it is empty iff none of those candidates is in it --
    tested with ``tol`` again for their rounding, and with the points of nearly tangent pairs that miss each
    other by rounding added.  Keep-out disks
    that cannot meet the reach disks' intersection are left out (which only enlarges ``F``).  Returns the
    certificate of the first such ``k``, or ``None``.  Costs ``O(T * n^2)`` for ``n`` obstacles (timing: see
    docs/design_notes_lab.md), so the solvers call it only after a run that did not converge
    (:func:`upgrade_with_waypoint_certificate`).
    """
    T, v = problem.steps, problem.v_max
    if T < 2 or not problem.obstacles:
        return None
    s = np.asarray(problem.start, dtype=float)
    g = np.asarray(problem.goal, dtype=float)
    R = np.array([o.radius for o in problem.obstacles], dtype=float) + problem.collision.margin
    C0 = np.array([o.center for o in problem.obstacles], dtype=float)
    V = np.array([o.velocity for o in problem.obstacles], dtype=float)
    for k in range(1, T):
        a, b = k * v, (T - k) * v
        C = C0 + k * V
        keep, tol = _waypoint_disks(k, T, a, b, s, g, C, R)
        # the relaxed region: reach radii widened (tolerance and the speed rows' slack), keep-out radii narrowed
        ar, br = a + tol + k * WAYPOINT_STEP_SLACK, b + tol + (T - k) * WAYPOINT_STEP_SLACK
        keep &= R > tol
        Ck, Rk = C[keep], R[keep] - tol
        if _waypoint_region_nonempty(s, g, ar, br, Ck, Rk, tol):
            continue
        return _waypoint_reach_dict(problem, k, a, b, C, R, keep, tol)
    return None


def _waypoint_disks(k: int, T: int, a: float, b: float, s: np.ndarray, g: np.ndarray, C: np.ndarray,
                    R: np.ndarray) -> tuple[np.ndarray, float]:
    """Which keep-out disks (centres ``C`` at time ``k``) can meet waypoint ``k``'s relaxed reach disks (radii
    ``a``, ``b``), and the relaxation ``tol`` = :data:`WAYPOINT_TOL` x the magnitude of the scene they form."""
    ds = np.hypot(*(C - s).T)
    dg = np.hypot(*(C - g).T)
    # the disks that can meet the relaxed reach disks (below: the sum of a relaxed reach and keep-out radius
    # does not depend on the tolerance)
    keep = (ds < a + R + k * WAYPOINT_STEP_SLACK) & (dg < b + R + (T - k) * WAYPOINT_STEP_SLACK)
    Q = np.concatenate([s[None], g[None], C[keep]])
    scale = 1.0 + float(np.max(np.abs(Q))) + max(a, b, float(np.max(R[keep], initial=0.0)))
    return keep, WAYPOINT_TOL * scale


def _waypoint_region_nonempty(s: np.ndarray, g: np.ndarray, ar: float, br: float, Ck: np.ndarray, Rk: np.ndarray,
                              tol: float) -> bool:
    """Whether a candidate minimiser (a reach disk's extreme point, or a point of two of the circles) lies in
    the relaxed region (reach radii ``ar``, ``br``; keep-out disks ``Ck``, ``Rk``)."""
    u = np.array([0.6, 0.8])  # any fixed direction
    Q = np.concatenate([s[None], g[None], Ck])
    r = np.concatenate([[ar, br], Rk])
    # the reach disks' own candidates first (most steps end there), then every pair
    own = np.concatenate([(s - ar * u)[None], (g - br * u)[None], _circle_pair_points(Q[:2], r[:2], 2 * tol)])
    return (_any_in_region(own, s, ar, g, br, Ck, Rk, tol)
            or _any_in_region(_circle_pair_points(Q, r, 2 * tol), s, ar, g, br, Ck, Rk, tol))


def _waypoint_reach_dict(problem: Problem, k: int, a: float, b: float, C: np.ndarray, R: np.ndarray,
                         keep: np.ndarray, tol: float) -> dict:
    """The ``waypoint reach`` certificate of step ``k`` (the kept disks at time ``k``)."""
    idx = np.flatnonzero(keep)
    return {
        "kind": "waypoint reach",
        "statement": (f"waypoint {k} must lie within k*v_max of the start and (T-k)*v_max of the goal, and every "
                      f"such point is inside a keep-out disk at time {k}" if idx.size else
                      f"waypoint {k} must lie within k*v_max of the start and (T-k)*v_max of the goal, and no point "
                      f"is within both"),
        "collision_mode": problem.collision.mode,
        "step": k,
        "start_reach": a,
        "goal_reach": b,
        "disks": [{"obstacle": int(i), "center": [float(C[i, 0]), float(C[i, 1])], "radius": float(R[i])}
                  for i in idx],
        "steps": problem.steps,
        "v_max": problem.v_max,
        "tolerance": tol,
    }


def waypoint_speed_lower_bound(problem: Problem, lower: float, upper: float, *, evals: int = 40) -> float:
    """The largest speed limit in ``[lower, upper]`` that :func:`waypoint_certificate` proves infeasible, found by
    bisection (``lower`` when it proves nothing there).  Feasibility only grows with ``v_max`` (every reach disk
    grows), so no ``v_max`` up to the returned value is feasible; moving obstacles count, unlike in
    :func:`min_speed_lower_bound`."""
    lo, hi = float(lower), float(upper)
    if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo < hi) or waypoint_certificate(problem.with_(v_max=lo)) is None:
        return lower
    for _ in range(int(evals)):
        mid = 0.5 * (lo + hi)
        if not lo < mid < hi:
            break
        if waypoint_certificate(problem.with_(v_max=mid)) is None:
            hi = mid
        else:
            lo = mid
    return lo


def upgrade_with_waypoint_certificate(problem: Problem, result):
    """``result`` certified infeasible by :func:`waypoint_certificate` when it did not converge and carries no
    certificate yet (its status, message and trajectory as they were otherwise).  The local ending is kept in
    ``info['local_ending']``."""

    if result.status == Status.CONVERGED or "certificate" in result.info:
        return result
    cert = waypoint_certificate(problem)
    if cert is None:
        return result
    return mark_certified(result, cert, certificate_message(cert))


def mark_certified(result, cert: dict, message: str):
    """``result`` (a single- or multi-robot result that did not converge) turned ``infeasible`` by ``cert``, its
    message ``message`` plus the ending of the run; that ending is kept in ``info['local_ending']``."""

    result.info["local_ending"] = {"status": result.status.value, "message": result.message}
    result.info["certificate"] = cert
    result.status = Status.INFEASIBLE
    result.message = f"{message} (the {result.method} run had ended {result.info['local_ending']['status']})"
    return result


def solver_certificate(problem: Problem) -> dict | None:
    """What the local solvers check before iterating: the straight-line reach, the shortest-path
    reach (:func:`length_certificate`), then the fixed path of ``T = 1``; the first that applies."""
    return straight_line_certificate(problem) or length_certificate(problem) or fixed_path_certificate(problem)


def certificate_message(cert: dict) -> str:
    """The one-line ``infeasible (certified): ...`` message of a certificate."""
    if cert.get("kind") == "waypoint reach":
        k = cert["step"]
        head = (f"infeasible (certified): waypoint {k} must lie within {k}*v_max = {cert['start_reach']:.6g} of the start "
                f"and {cert['steps'] - k}*v_max = {cert['goal_reach']:.6g} of the goal, and ")
        if not cert["disks"]:  # the two reach disks do not meet (T v_max < |goal - start|): no disk is involved
            return head + "no point is within both"
        return head + (f"every such point is inside a keep-out disk at time {k} "
                       f"(obstacles {', '.join(str(d['obstacle']) for d in cert['disks'])})")
    if cert.get("kind") == "fixed path":
        return (f"infeasible (certified): with T = 1 the only path is the fixed segment from start to goal, and it "
                f"enters obstacle {cert['obstacle']} by {cert['max_violation']:.6g}")
    need = cert["v_max_needed"]
    # the bound can equal v_max itself when the evaluation budget ran out just above it: then say "> v_max"
    if need > cert["v_max"]:
        digits = ".6g" if need > cert["v_max"] * (1 + 1e-5) else ".12g"  # never print v_max's own digits
        needs = f"needs v_max >= {need:{digits}}"
    else:
        needs = f"needs v_max > {cert['v_max']:.12g}"
    return (f"infeasible (certified): T*v_max = {cert['reach']:.6g} < {cert.get('distance_name', '|goal - start|')} = "
            f"{cert['distance']:.6g}; {needs}")


def infeasibility_certificate(problem: Problem) -> dict | None:
    """The straight-line certificate (``T v_max < |goal - start|``), the shortest-path one, the
    fixed path of ``T = 1``, or the waypoint reach (:func:`waypoint_certificate`)."""
    cert = straight_line_certificate(problem)
    if cert is None:
        return length_certificate(problem) or fixed_path_certificate(problem) or waypoint_certificate(problem)
    if problem.obstacles:
        cert["v_max_needed"] = max(cert["v_max_needed"], min_speed_lower_bound(problem))
    return cert



# ---------------------------------------------------------------- teams
def robot_message(r: int, cert: dict) -> str:
    """A single-robot certificate's message, said of robot ``r`` alone."""
    return certificate_message(cert).replace("infeasible (certified): ", f"infeasible (certified): robot {r} alone: ", 1)


def upgrade_team_with_waypoint_certificate(problem: MultiProblem, res):
    """``res`` certified infeasible when it did not converge and some robot alone has a waypoint with no admissible
    position (:func:`scp_planner.verify.bounds.waypoint_certificate`: a relaxation of the scene), else ``res``."""
    if res.status == Status.CONVERGED or "certificate" in res.info:
        return res
    for r, p in enumerate(problem.robot_problems()):
        cert = waypoint_certificate(p)
        if cert is not None:
            return mark_certified(res, dict(cert, robot=r), robot_message(r, cert))
    return res


def team_certificate(problem: MultiProblem, nlp) -> tuple[dict, str] | None:
    """A proof of infeasibility checked before iterating, with its message, or None: some robot's
    ``T v_max < |goal - start|``, or, with ``T = 1`` (every path is the fixed segment from start to goal),
    a violated keep-out or separation row of those fixed segments."""
    for r, p in enumerate(problem.robot_problems()):
        cert = straight_line_certificate(p)
        if cert is not None:
            return dict(cert, robot=r), (f"infeasible (certified): robot {r} needs v_max >= {cert['v_max_needed']:.6g} "
                                         f"to reach its goal in {p.steps} steps")
    # each robot alone among the obstacles is a relaxation (the separation rows dropped): its shortest-path
    # certificate proves the scene infeasible too
    for r, p in enumerate(problem.robot_problems()):
        cert = length_certificate(p) if problem.steps != 1 else None
        if cert is not None:
            return dict(cert, robot=r), robot_message(r, cert)
    if problem.steps != 1:
        return None
    z = problem.pack(np.array([[rb.start, rb.goal] for rb in problem.robots], dtype=float))
    g = nlp.ineq(z)[nlp.n_speed:]  # the speed rows are the straight-line certificate's (with its slack)
    if g.size == 0:
        return None
    k = int(np.argmax(g))
    scale = max(fixed_path_scale(p) for p in problem.robot_problems())
    if not g[k] > 1e-10 * scale:
        return None
    kind = "keep-out" if k < nlp.n_keepout else "separation"
    cert = {"kind": "fixed path", "statement": ("with T = 1 every robot's path is the fixed segment from its start to "
                                                 "its goal, and these segments violate a constraint"),
            "row_kind": kind, "max_violation": float(g[k]), "steps": 1}
    return cert, (f"infeasible (certified): with T = 1 every path is the fixed segment from start to goal, and a "
                  f"{kind} row of those segments is violated by {float(g[k]):.6g}")


__all__ = [
    "lower_bound", "min_speed_lower_bound", "length_certificate", "infeasibility_certificate",
    "fixed_path_certificate", "fixed_path_scale", "solver_certificate", "certificate_message",
    "straight_line_certificate", "waypoint_certificate", "upgrade_with_waypoint_certificate", "waypoint_speed_lower_bound", "mark_certified",
    "team_certificate", "upgrade_team_with_waypoint_certificate", "robot_message",
]
