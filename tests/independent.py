"""An independent feasibility check, written from the problem statement with plain numpy.

It deliberately shares no code with :mod:`scp_planner.nlp.program` or :mod:`scp_planner.verify.metrics`:
speeds are recomputed from the waypoints, clearances from the obstacle centres at the
right times (checked points for ``waypoints``/``sampled``, exact segment distance with
the relative obstacle motion for ``continuous``, plus a dense sampling as a second
opinion), and the boundary conditions from ``start``/``goal``.
"""

from __future__ import annotations

import numpy as np

#: relative rounding allowance between two different formulas for the same distance
ROUNDING = 1e-11


def _centre(ob: dict, t: np.ndarray) -> np.ndarray:
    c = np.asarray(ob["center"], dtype=float)
    v = np.asarray(ob.get("velocity", (0.0, 0.0)), dtype=float)
    return c[None, :] + np.asarray(t, dtype=float)[:, None] * v[None, :]


def violations(pd: dict, P: np.ndarray) -> dict[str, float]:
    """Worst violation of each constraint family (positive = violated), from the problem dict ``pd``."""
    P = np.asarray(P, dtype=float)
    T = int(pd["steps"])
    out: dict[str, float] = {}
    out["shape"] = 0.0 if P.shape == (T + 1, 2) else np.inf
    if out["shape"]:
        return out
    out["start"] = float(np.max(np.abs(P[0] - np.asarray(pd["start"], dtype=float))))
    out["goal"] = float(np.max(np.abs(P[-1] - np.asarray(pd["goal"], dtype=float))))
    steps = np.sqrt(((P[1:] - P[:-1]) ** 2).sum(axis=1))
    out["speed"] = float(np.max(steps - float(pd["v_max"]), initial=-np.inf))
    col = pd.get("collision", {})
    mode = col.get("mode", "sampled")
    k = int(col.get("points_per_segment", 4))
    margin = float(col.get("margin", 0.0))
    worst = -np.inf
    dense_worst = -np.inf
    for ob in pd.get("obstacles", []):
        R = float(ob["radius"]) + margin
        if mode == "continuous":
            # closest approach of the segment to the moving centre: relative motion p(s) - c(t+s)
            c0 = _centre(ob, np.arange(T))
            v = np.asarray(ob.get("velocity", (0.0, 0.0)), dtype=float)
            a = P[:-1] - c0
            b = (P[1:] - P[:-1]) - v[None, :]
            bb = (b * b).sum(axis=1)
            s = np.clip(np.where(bb > 0, -(a * b).sum(axis=1) / np.where(bb > 0, bb, 1.0), 0.0), 0.0, 1.0)
            d = np.sqrt(((a + s[:, None] * b) ** 2).sum(axis=1))
            worst = max(worst, float(np.max(R - d)))
            # second opinion: 200 samples per segment may only find a violation <= the exact one
            fr = np.linspace(0.0, 1.0, 201)
            tt = (np.arange(T)[:, None] + fr[None, :]).ravel()
            i0 = np.minimum(np.floor(tt).astype(int), T - 1)
            al = tt - i0
            pts = (1 - al)[:, None] * P[i0] + al[:, None] * P[i0 + 1]
            dd = np.sqrt(((pts - _centre(ob, tt)) ** 2).sum(axis=1))
            dense_worst = max(dense_worst, float(np.max(R - dd)))
        else:
            tt = [np.arange(1, T, dtype=float)]
            if mode == "sampled":
                tt.append((np.arange(T)[:, None] + (np.arange(1, k + 1) / (k + 1))[None, :]).ravel())
            tt = np.concatenate(tt)
            if tt.size == 0:
                continue
            i0 = np.minimum(np.floor(tt).astype(int), T - 1)
            al = tt - i0
            pts = (1 - al)[:, None] * P[i0] + al[:, None] * P[i0 + 1]
            d = np.sqrt(((pts - _centre(ob, tt)) ** 2).sum(axis=1))
            worst = max(worst, float(np.max(R - d)))
    out["keepout"] = worst
    if mode == "continuous" and pd.get("obstacles"):
        out["keepout_dense_minus_exact"] = dense_worst - worst  # must be <= ~0
    return out


def max_violation(pd: dict, P: np.ndarray) -> float:
    v = violations(pd, P)
    return max(val for key, val in v.items() if key != "keepout_dense_minus_exact")


def assert_feasible_independently(res) -> None:
    """A ``converged`` result must satisfy every constraint by this module's own arithmetic
    (to the result's own feasibility tolerance plus rounding) and report KKT residuals
    within its stated tolerance."""
    pd = res.problem.to_dict()
    scale = 1.0 + float(np.max(np.abs(res.trajectory)))
    slack = res.tolerances["feasibility"] + ROUNDING * scale
    v = violations(pd, res.trajectory)
    assert np.all(np.isfinite(res.trajectory))
    assert max(v["start"], v["goal"]) <= 1e-9 * (1 + np.max(np.abs(res.trajectory))), v
    assert v["speed"] <= slack, v
    assert v["keepout"] <= slack, v
    if "keepout_dense_minus_exact" in v:
        assert v["keepout_dense_minus_exact"] <= 1e-9, v
    tol = res.tolerances
    k = res.kkt
    assert k is not None
    assert k.primal_feasibility <= tol["feasibility"], k
    # the KKT tolerance is relative to max(1, ||grad J||_inf) (stated in the result); recompute that scale here
    P0 = np.asarray(res.trajectory, dtype=float)
    n1 = P0.shape[0]
    D1 = np.diff(np.eye(n1), axis=0)
    D2 = np.diff(np.eye(n1), n=2, axis=0)
    gJ = 2 * (D1.T @ D1 + pd["beta"] * D2.T @ D2) @ P0
    rt = tol["kkt"] * max(1.0, float(np.max(np.abs(gJ))))
    assert k.stationarity <= rt and k.dual_feasibility <= rt and k.complementarity <= rt, (k, rt)
    # the objective is what the result says it is (recomputed from the formula)
    P = res.trajectory
    d1 = np.diff(P, axis=0)
    d2 = np.diff(P, n=2, axis=0)
    J = float((d1**2).sum() + pd["beta"] * (d2**2).sum())
    assert abs(J - res.objective) <= 1e-9 * (1 + abs(J)), (J, res.objective)
