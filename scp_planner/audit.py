"""An audit of a trajectory against the problem statement, in plain numpy.

Written from the problem's definition only -- it shares no code with
:mod:`scp_planner.nlp` (the constraints the solvers use) or
:mod:`scp_planner.metrics` -- so a bug in either cannot hide a violation:
speeds are recomputed from the waypoints, keep-outs at the points the collision
model checks (waypoints / interpolation points, or the exact closest approach of
each segment to the moving centre in ``continuous`` mode), the end points from
``start`` and ``goal``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .problem import Problem

#: relative rounding allowance between two formulas for the same distance
ROUNDING = 1e-11


def violations(problem: Problem, P: np.ndarray) -> dict[str, float]:
    """Worst violation per constraint family (> 0 means violated, metres).

    Keys: ``boundary`` (max |x_0 - start|, |x_T - goal|), ``speed`` (max step length
    minus ``v_max``) and ``keepout`` (max of radius + margin minus distance; ``-inf``
    without obstacles).
    """
    P = np.asarray(P, dtype=float)
    T = problem.steps
    if P.shape != (T + 1, 2) or not np.all(np.isfinite(P)):
        return {"boundary": math.inf, "speed": math.inf, "keepout": math.inf}
    out = {
        "boundary": float(max(np.abs(P[0] - problem.start).max(), np.abs(P[-1] - problem.goal).max())),
        "speed": float((np.sqrt(((P[1:] - P[:-1]) ** 2).sum(axis=1)) - problem.v_max).max()),
    }
    col = problem.collision
    worst = -math.inf
    for ob in problem.obstacles:
        R = ob.radius + col.margin
        c = np.asarray(ob.center, dtype=float)
        v = np.asarray(ob.velocity, dtype=float)
        if col.mode == "continuous":
            a = P[:-1] - (c + np.arange(T)[:, None] * v)  # offset at the segment's start time
            b = (P[1:] - P[:-1]) - v  # relative motion over the segment
            bb = (b * b).sum(axis=1)
            s = np.zeros(T)
            nz = bb > 0
            s[nz] = np.clip(-(a[nz] * b[nz]).sum(axis=1) / bb[nz], 0.0, 1.0)
            d = np.sqrt(((a + s[:, None] * b) ** 2).sum(axis=1))
        else:
            times = [np.arange(1, T, dtype=float)]  # interior waypoints (the end points are validated)
            if col.mode == "sampled":
                k = col.points_per_segment
                times.append((np.arange(T)[:, None] + np.arange(1, k + 1)[None, :] / (k + 1)).ravel())
            t = np.concatenate(times)
            if t.size == 0:
                continue
            i = np.minimum(t.astype(int), T - 1)
            f = (t - i)[:, None]
            pts = (1 - f) * P[i] + f * P[i + 1]
            d = np.sqrt(((pts - (c + t[:, None] * v)) ** 2).sum(axis=1))
        worst = max(worst, float((R - d).max()))
    out["keepout"] = worst
    return out


def gradient_scale(problem: Problem, P: np.ndarray) -> float:
    """``max(1, ||grad J||_inf)`` for ``J = sum ||p_{t+1} - p_t||^2 + beta sum ||p_{t+1} - 2 p_t + p_{t-1}||^2``,
    differentiated by hand over every waypoint coordinate (endpoints included)."""
    P = np.asarray(P, dtype=float)
    if not np.all(np.isfinite(P)):
        return math.inf
    grad = np.zeros_like(P)
    d = P[1:] - P[:-1]
    grad[1:] += 2 * d
    grad[:-1] -= 2 * d
    if P.shape[0] >= 3 and problem.beta:
        a = P[2:] - 2 * P[1:-1] + P[:-2]
        b = 2 * problem.beta * a
        grad[2:] += b
        grad[1:-1] -= 2 * b
        grad[:-2] += b
    return max(1.0, float(np.max(np.abs(grad))))


def audit(result: Any) -> dict[str, Any]:
    """Judge a :class:`~scp_planner.result.Result` independently.

    Returns a dict with the violations, ``feasible`` (every violation <= the result's
    feasibility tolerance plus rounding), ``kkt_ok`` (the reported residuals meet the
    stated KKT tolerance, relative to the gradient scale :func:`gradient_scale`), ``false_success`` (``converged`` but not feasible or not
    KKT) and ``false_certificate`` (an infeasibility certificate whose claim
    ``T * v_max < |goal - start|`` does not hold).
    """
    pb = result.problem
    v = violations(pb, result.trajectory)
    tol = result.tolerances.get("feasibility", 1e-9)
    scale = 1.0 + float(np.max(np.abs(result.trajectory))) if np.all(np.isfinite(result.trajectory)) else math.inf
    slack = tol + ROUNDING * scale
    feasible = v["boundary"] <= 1e-9 * scale and v["speed"] <= slack and v["keepout"] <= slack
    k = result.kkt
    # the stated KKT test is relative: residuals <= kkt_tol x max(1, ||grad J||_inf), the scale recomputed here
    kt = result.tolerances.get("kkt", 0.0) * gradient_scale(pb, result.trajectory)
    kkt_ok = k is not None and (k.stationarity <= kt and k.dual_feasibility <= kt and k.complementarity <= kt
                                and k.primal_feasibility <= tol)
    converged = result.status.value == "converged"
    cert = result.info.get("certificate")
    dist = math.hypot(pb.goal[0] - pb.start[0], pb.goal[1] - pb.start[1])
    false_cert = cert is not None and not (pb.steps * pb.v_max < dist)
    return {
        **{f"viol_{key}": val for key, val in v.items()},
        "feasible": bool(feasible),
        "kkt_ok": bool(kkt_ok),
        "false_success": bool(converged and not (feasible and kkt_ok)),
        "false_certificate": bool(false_cert),
    }
