"""Result of a multi-robot solve: per-robot trajectories and metrics, honest status."""

from __future__ import annotations

from typing import Any

import numpy as np

from scp_planner.model.team import MultiProblem
from scp_planner.verify.judge import cross_check
from scp_planner.verify.metrics import checked_points, compute_metrics
from scp_planner.verify.result import Result, kkt_line


def pair_distances(problem: MultiProblem, trajectories: np.ndarray) -> dict[str, Any]:
    """Independent separation metrics (metres, not minus ``separation``).

    ``min_pair_distance_waypoints`` -- at the waypoints; ``min_pair_distance_checked`` --
    at every time the collision model checks (interpolation points in ``sampled``
    mode; the exact segment-pair closest approach in ``continuous`` mode);
    ``min_pair_distance_continuous`` -- exact closest approach of every segment pair
    under the two robots' relative motion; ``closest_pair`` -- ``[a, b, time]`` of the
    continuous minimum.  ``None`` with fewer than two robots.
    """
    P = np.asarray(trajectories, dtype=float)
    R = P.shape[0]
    out: dict[str, Any] = {"separation": problem.separation, "min_pair_distance_waypoints": None,
                           "min_pair_distance_checked": None, "min_pair_distance_continuous": None,
                           "closest_pair": None}
    if R < 2:
        return out
    rp = problem.robot_problems()[0]
    best_w = best_c = best_k = np.inf
    closest = None
    for a in range(R):
        for b in range(a + 1, R):
            best_w = min(best_w, float(np.min(np.hypot(*(P[a] - P[b]).T))))
            pa, _ = checked_points(rp, P[a])
            pb, _ = checked_points(rp, P[b])
            best_k = min(best_k, float(np.min(np.hypot(*(pa - pb).T))))
            w = P[a, :-1] - P[b, :-1]
            e = np.diff(P[a], axis=0) - np.diff(P[b], axis=0)
            ee = np.einsum("ij,ij->i", e, e)
            with np.errstate(divide="ignore", invalid="ignore"):
                s = np.clip(np.where(ee > 0, -np.einsum("ij,ij->i", w, e) / ee, 0.0), 0.0, 1.0)
            d = np.hypot(*(w + s[:, None] * e).T)
            i = int(np.argmin(d))
            if d[i] < best_c:
                best_c, closest = float(d[i]), [a, b, float(i + s[i])]
    out.update({
        "min_pair_distance_waypoints": best_w,
        "min_pair_distance_checked": best_c if problem.collision.mode == "continuous" else best_k,
        "min_pair_distance_continuous": best_c,
        "closest_pair": closest,
    })
    return out


def multi_metrics(problem: MultiProblem, trajectories: np.ndarray) -> dict[str, Any]:
    """Per-robot :func:`~scp_planner.verify.metrics.compute_metrics` plus separation and totals."""
    P = np.asarray(trajectories, dtype=float)
    per = [compute_metrics(p, P[r]) for r, p in enumerate(problem.robot_problems())]
    out: dict[str, Any] = {"robots": per}
    out.update(pair_distances(problem, P))
    out["path_length_total"] = float(sum(m["path_length"] for m in per))
    out["max_speed_violation"] = float(max(m["max_speed_violation"] for m in per))
    return out


class MultiResult(Result):
    """A team's :class:`~scp_planner.verify.result.Result`: ``trajectory`` (also ``trajectories``) has shape
    ``(R, T+1, 2)``, ``metrics = {"robots": [per-robot metrics], separation metrics, totals}`` and the JSON
    says ``trajectories``."""

    trajectory_key = "trajectories"

    @property
    def trajectories(self) -> np.ndarray:
        return self.trajectory

    def __repr__(self) -> str:
        return (f"MultiResult(method={self.method!r}, status={self.status.value!r}, objective={self.reported_objective:.10g}, "
                f"robots={self.trajectory.shape[0]}, iterations={self.iterations})")

    def summary(self) -> str:
        """A few lines for humans."""
        m = self.metrics

        def f(v: Any, fmt: str = ".4f") -> str:
            return "n/a" if v is None else format(v, fmt)

        lines = [f"method {self.method}: {self.status.value} -- {self.message}"]
        if not self.has_iterate:  # the guess's numbers would read as a result: none are printed
            lines.append(f"  no solution ({self.status.value}): no objective or metrics")
        else:
            if not self.success:
                what = "the initial guess (no iteration ran)" if self.iterations == 0 else "the last iterate"
                lines.append(f"  not a solution: the numbers below are of {what}")
            lines.append(f"  objective {self.objective:.10g}   total path {m['path_length_total']:.6f} m   "
                         f"separation >= {self.problem.separation:g} m: min pair distance checked "
                         f"{f(m['min_pair_distance_checked'])}  continuous {f(m['min_pair_distance_continuous'])} m")
            for r, mr in enumerate(m["robots"]):
                lines.append(f"  robot {r}: path {mr['path_length']:.6f} m  max speed {mr['max_speed']:.4f}  "
                             f"peak accel {mr['peak_acceleration']:.4f}  clearance checked "
                             f"{f(mr['min_clearance_checked'])} m")
            if self.kkt is not None:
                lines.append(kkt_line(self.kkt))
        lines.append(f"  iterations {self.iterations}   time {self.solve_time * 1e3:.1f} ms")
        return "\n".join(lines)


def team_cross_check(problem: MultiProblem, metrics: dict, feas_tol: float) -> str | None:
    """Each robot's :func:`~scp_planner.verify.finalize.cross_check` and the separation at the checked times,
    from the metrics (code independent of the NLP); the reason the plan fails, or ``None``."""
    for r, (p, m) in enumerate(zip(problem.robot_problems(), metrics["robots"])):
        reason = cross_check(p, m, feas_tol)
        if reason:
            return f"robot {r}: {reason}"
    d = metrics.get("min_pair_distance_checked")
    if d is None:
        return None
    scale = 1.0 + max(abs(c) for rb in problem.robots for c in (*rb.start, *rb.goal))
    if not np.isfinite(d) or d < problem.separation - (feas_tol + 1e-12 * scale):
        return f"independent separation check: closest pair {d!r} < separation {problem.separation!r}"
    return None
