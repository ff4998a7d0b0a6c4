"""Trajectory metrics, computed independently of any solver.

Clearances are measured against the *nominal* radius (no margin): a negative
clearance means the path enters the circle itself.
"""

from __future__ import annotations

import numpy as np

from scp_planner.model.problem import Problem


def segment_clearance(P: np.ndarray, problem: Problem) -> np.ndarray:
    """Exact minimum distance, minus the nominal radius, between each segment and
    each (possibly moving) obstacle over the segment's time interval.

    Returns an array of shape ``(T, n_obstacles)``.
    """
    P = np.asarray(P, dtype=float)
    T = P.shape[0] - 1
    out = np.empty((T, len(problem.obstacles)))
    t = np.arange(T)
    for j, o in enumerate(problem.obstacles):
        c0 = o.center_at(t)
        vel = np.asarray(o.velocity)
        w = P[:-1] - c0
        e = (P[1:] - P[:-1]) - vel
        ee = np.einsum("ij,ij->i", e, e)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(ee > 1e-300, -np.einsum("ij,ij->i", w, e) / ee, 0.0)
        s = np.clip(s, 0.0, 1.0)
        d = w + s[:, None] * e
        out[:, j] = np.hypot(d[:, 0], d[:, 1]) - o.radius
    return out


def checked_points(problem: Problem, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All points the collision model checks (waypoints plus interpolation points
    in ``sampled`` mode) and their times.  ``continuous`` mode checks whole segments;
    its point set here is the waypoints."""
    P = np.asarray(P, dtype=float)
    T = problem.steps
    col = problem.collision
    times = [np.arange(T + 1, dtype=float)]
    if col.mode == "sampled":
        k = col.points_per_segment
        fr = np.arange(1, k + 1) / (k + 1)
        times.append((np.arange(T)[:, None] + fr[None, :]).ravel())
    tt = np.sort(np.concatenate(times))
    i0 = np.minimum(np.floor(tt).astype(int), T - 1) if T >= 1 else np.zeros_like(tt, dtype=int)
    a = tt - i0
    pts = (1 - a)[:, None] * P[i0] + a[:, None] * P[np.minimum(i0 + 1, T)]
    return pts, tt


def _point_clearance(pts: np.ndarray, times: np.ndarray, problem: Problem) -> float | None:
    if not problem.obstacles:
        return None
    best = np.inf
    for o in problem.obstacles:
        c = o.center_at(times)
        best = min(best, float(np.min(np.hypot(*(pts - c).T)) - o.radius))
    return best


def compute_metrics(problem: Problem, P: np.ndarray) -> dict[str, float | None]:
    """Path length, peak acceleration, max speed and clearances of a trajectory.

    Keys: ``path_length`` (sum of segment lengths, m), ``peak_acceleration`` (max norm
    of the second difference), ``sum_acceleration`` (sum of those norms),
    ``max_speed`` (max step length), ``min_clearance_waypoints``,
    ``min_clearance_checked`` (every point the collision model checks),
    ``min_clearance_continuous`` (exact polyline distance), ``max_speed_violation``
    (``max_speed - v_max`` clipped at 0), ``step_cost`` and ``accel_cost`` (the two
    terms of the objective before ``beta``).  Clearances are ``None`` with no obstacles.
    """
    P = np.asarray(P, dtype=float)
    d = np.diff(P, axis=0)
    steps = np.hypot(d[:, 0], d[:, 1])
    acc = np.diff(P, n=2, axis=0)
    accn = np.hypot(acc[:, 0], acc[:, 1]) if acc.size else np.zeros(0)
    T = problem.steps
    wp_times = np.arange(T + 1, dtype=float)
    pts, tt = checked_points(problem, P)
    cont = segment_clearance(P, problem) if problem.obstacles else None
    return {
        "path_length": float(steps.sum()),
        "peak_acceleration": float(accn.max(initial=0.0)),
        "sum_acceleration": float(accn.sum()),
        "max_speed": float(steps.max(initial=0.0)),
        "max_speed_violation": float(max(0.0, steps.max(initial=0.0) - problem.v_max)),
        "min_clearance_waypoints": _point_clearance(P, wp_times, problem),
        "min_clearance_checked": (
            float(cont.min()) if problem.collision.mode == "continuous" and cont is not None
            else _point_clearance(pts, tt, problem)
        ),
        "min_clearance_continuous": float(cont.min()) if cont is not None else None,
        "step_cost": float(np.sum(steps**2)),
        "accel_cost": float(np.sum(accn**2)),
    }
