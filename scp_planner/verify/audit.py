"""An audit of a trajectory against the problem statement, in plain numpy.

Written from the problem's definition only -- it shares no code with
:mod:`scp_planner.nlp.program` (the constraints the solvers use) or
:mod:`scp_planner.verify.metrics` -- so a bug in either cannot hide a violation:
speeds are recomputed from the waypoints, keep-outs at the points the collision
model checks (waypoints / interpolation points, or the exact closest approach of
each segment to the moving centre in ``continuous`` mode), the end points from
``start`` and ``goal``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from scp_planner.model.problem import Problem
from scp_planner.verify.bounds import fixed_path_scale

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


def _avoided_disks(problem: Problem) -> list[tuple[np.ndarray, float]]:
    """Disks every feasible polyline avoids entirely, derived here from the problem statement: the
    static keep-out circles (radius + margin), in ``sampled`` / ``waypoints`` mode shrunk to
    ``sqrt(R^2 - (s/2)^2)`` where ``s = v_max / (k + 1)`` bounds the spacing of checked points on a
    segment (a chord with both ends outside radius ``R`` stays outside that radius).  Moving obstacles
    are left out (fewer obstacles can only shorten paths)."""
    col = problem.collision
    out = []
    for ob in problem.obstacles:
        if np.any(np.asarray(ob.velocity, dtype=float) != 0):
            continue
        R = ob.radius + col.margin
        if col.mode != "continuous":
            k = col.points_per_segment if col.mode == "sampled" else 0
            half = problem.v_max / (2.0 * (k + 1))
            R = math.sqrt(max(R * R - half * half, 0.0))
        R *= 1 - 1e-7  # a little smaller again: a lower bound may only err downwards
        if R > 0:
            out.append((np.asarray(ob.center, dtype=float), R))
    return out


def path_length_lower_bound(problem: Problem, sides: int = 32, max_nodes: int = 700) -> float | None:
    """A lower bound on the length of every feasible trajectory: the shortest path from start to goal
    around regular ``sides``-gons *inscribed* in the avoided disks (smaller obstacles, so a shorter
    path), by Dijkstra on the exact visibility graph of the polygon vertices.  Segments that only
    graze a polygon count as free (again erring downwards).  ``None`` when the graph would be too large.

    Independent of :mod:`scp_planner.verify.bounds` (circles, tangent graph): used to check its certificates.
    """
    a, b = np.asarray(problem.start, dtype=float), np.asarray(problem.goal, dtype=float)
    disks = _avoided_disks(problem)
    if not disks:
        return float(np.hypot(*(b - a)))
    polys, nrm, h = _inscribed_polygons(disks, sides)
    nodes, eps = _graph_nodes(polys, nrm, h, a, b)
    if nodes.shape[0] > max_nodes:
        return None
    return _shortest_start_goal(_visibility_weights(nodes, polys, nrm, h, eps))


def _inscribed_polygons(disks: list[tuple[np.ndarray, float]], sides: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Regular ``sides``-gons inscribed in the disks, ``(n, sides, 2)`` counter-clockwise, with their edges'
    outward unit normals ``nrm`` and offsets ``h``: the inside of edge ``s`` of polygon ``i`` is ``nrm . x < h``."""
    th = 2 * np.pi * np.arange(sides) / sides
    unit = np.stack([np.cos(th), np.sin(th)], axis=1)
    polys = np.stack([c + r * unit for c, r in disks])  # (n, sides, 2), counter-clockwise
    # inside half-planes of every polygon edge: nrm . x < h
    e0, e1 = polys, np.roll(polys, -1, axis=1)
    d = e1 - e0
    nrm = np.stack([d[..., 1], -d[..., 0]], axis=-1)  # outward normals (ccw order)
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    h = np.einsum("nsk,nsk->ns", nrm, e0)
    return polys, nrm, h


def _graph_nodes(polys: np.ndarray, nrm: np.ndarray, h: np.ndarray, a: np.ndarray,
                 b: np.ndarray) -> tuple[np.ndarray, float]:
    """Start, goal and the polygon vertices not strictly inside another polygon, and the rounding allowance."""
    verts = polys.reshape(-1, 2)
    scale = 1.0 + float(np.max(np.abs(np.concatenate([verts, a[None], b[None]]))))
    eps = 1e-9 * scale
    inside_any = np.zeros(verts.shape[0], dtype=bool)
    for i in range(polys.shape[0]):  # vertices strictly inside another polygon are never on a path
        inside_any |= np.all(verts @ nrm[i].T - h[i][None] < -eps, axis=1)
    return np.concatenate([a[None], b[None], verts[~inside_any]]), eps


def _visibility_weights(nodes: np.ndarray, polys: np.ndarray, nrm: np.ndarray, h: np.ndarray,
                        eps: float) -> np.ndarray:
    """Symmetric edge lengths of the visibility graph (``inf`` where a segment passes through a polygon)."""
    V = nodes.shape[0]
    W = np.full((V, V), np.inf)
    iu, ju = np.triu_indices(V, 1)
    for s0 in range(0, iu.size, 20000):
        ia, ja = iu[s0 : s0 + 20000], ju[s0 : s0 + 20000]
        p, q = nodes[ia], nodes[ja]
        blocked = np.zeros(ia.size, dtype=bool)
        for i in range(polys.shape[0]):
            # x(t) = p + t (q - p) is strictly inside polygon i for t in (lo, hi)
            fp = p @ nrm[i].T - h[i][None]  # (E, sides): < 0 inside that edge's half-plane
            fd = (q - p) @ nrm[i].T
            lo = np.zeros(ia.size)
            hi = np.ones(ia.size)
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (-eps - fp) / fd  # where fp + t fd = -eps
            pos, neg = fd > 0, fd < 0
            hi = np.minimum(hi, np.where(pos, t, np.inf).min(axis=1))
            lo = np.maximum(lo, np.where(neg, t, -np.inf).max(axis=1))
            never = np.any((fd == 0) & (fp >= -eps), axis=1)
            blocked |= (hi - lo > 1e-12) & ~never
        L = np.hypot(*(q - p).T)
        W[ia[~blocked], ja[~blocked]] = L[~blocked]
        W[ja[~blocked], ia[~blocked]] = L[~blocked]
    return W


def _shortest_start_goal(W: np.ndarray) -> float:
    """Dijkstra from node 0 (start) to node 1 (goal) on the dense weight matrix ``W``."""
    V = W.shape[0]
    dist = np.full(V, np.inf)
    dist[0] = 0.0
    done = np.zeros(V, dtype=bool)
    for _ in range(V):
        u = int(np.argmin(np.where(done, np.inf, dist)))
        if done[u] or not np.isfinite(dist[u]):
            break
        done[u] = True
        if u == 1:
            break
        dist = np.minimum(dist, dist[u] + W[u])
    return float(dist[1])


#: the quadtree of :func:`waypoint_region_empty` gives up (unconfirmed) past this many boxes at one level
QUADTREE_MAX_BOXES = 400_000
QUADTREE_MAX_LEVELS = 120


def waypoint_region_empty(problem: Problem, k: int) -> bool:
    """Whether no point can be waypoint ``k``: within ``k v_max`` of ``start``, ``(T - k) v_max`` of ``goal`` and
    outside every keep-out disk (radius + margin) at time ``k`` (centre ``center + k * velocity``).

    A quadtree over the two reach disks' common bounding box, written here from the problem statement (no
    circle intersections, unlike :func:`scp_planner.verify.bounds.waypoint_certificate`): a box is discarded only when
    it provably holds no such point -- its nearest point is farther than a reach radius, or its farthest corner
    is inside one keep-out disk -- and the others are halved across their longer side.  ``True`` once none is left; ``False``
    as soon as a box centre satisfies every row (the region is not empty), and (unconfirmed) when the boxes exceed :data:`QUADTREE_MAX_BOXES` or the levels :data:`QUADTREE_MAX_LEVELS`.
    """
    T, v = problem.steps, problem.v_max
    if not (isinstance(k, int) and 1 <= k <= T - 1):
        return False
    s = np.asarray(problem.start, dtype=float)
    g = np.asarray(problem.goal, dtype=float)
    a, b = k * v, (T - k) * v
    C = np.array([np.asarray(o.center, dtype=float) + k * np.asarray(o.velocity, dtype=float)
                  for o in problem.obstacles]).reshape(-1, 2)
    R = np.array([o.radius + problem.collision.margin for o in problem.obstacles], dtype=float)
    lo = np.maximum(s - a, g - b)
    hi = np.minimum(s + a, g + b)
    if np.any(lo > hi):
        return True
    scale = 1.0 + float(np.max(np.abs(np.concatenate([s, g, C.ravel()])))) + a + b
    slack = 1e-13 * scale  # rounding of the distances below: a box is kept when in doubt
    LO, HI = lo[None, :], hi[None, :]
    for _ in range(QUADTREE_MAX_LEVELS):
        for c, r in ((s, a), (g, b)):
            near = np.clip(c, LO, HI)  # the box's point nearest to the reach disk's centre
            keep = np.hypot(*(near - c).T) <= r + slack
            LO, HI = LO[keep], HI[keep]
        for c, r in zip(C, R):
            far = np.where(np.abs(LO - c) > np.abs(HI - c), LO, HI)  # the box's corner farthest from the centre
            keep = np.hypot(*(far - c).T) >= r - slack
            LO, HI = LO[keep], HI[keep]
        if LO.shape[0] == 0:
            return True
        M = 0.5 * (LO + HI)  # a box centre that satisfies every row: the region is not empty
        ok = (np.hypot(*(M - s).T) <= a) & (np.hypot(*(M - g).T) <= b)
        for c, r in zip(C, R):
            ok &= np.hypot(*(M - c).T) >= r
        if ok.any():
            return False
        if 2 * LO.shape[0] > QUADTREE_MAX_BOXES:
            return False
        # halve each box across its longer side (a box of zero width -- the lens of T v_max = |goal - start| --
        # stays one box, not two copies)
        wide = (HI[:, 0] - LO[:, 0]) >= (HI[:, 1] - LO[:, 1])
        mid_hi = np.where(wide[:, None], np.stack([M[:, 0], HI[:, 1]], 1), np.stack([HI[:, 0], M[:, 1]], 1))
        mid_lo = np.where(wide[:, None], np.stack([M[:, 0], LO[:, 1]], 1), np.stack([LO[:, 0], M[:, 1]], 1))
        LO, HI = np.concatenate([LO, mid_lo]), np.concatenate([mid_hi, HI])
    return False


def certificate_holds(result: Any) -> bool | None:
    """Whether the result's infeasibility certificate is confirmed here: ``T * v_max`` below the straight
    distance, or below :func:`path_length_lower_bound` for a shortest-path certificate (32-gons, then
    64-gons when the margin is thin), or :func:`waypoint_region_empty` for a waypoint-reach one.  ``None``
    without a certificate."""
    pb = result.problem
    cert = result.info.get("certificate")
    if cert is None:
        return None
    if cert.get("kind") == "fixed path":
        # T = 1: the only path is the fixed segment; recompute its keep-out violation here (own code), with
        # the certificate's rounding allowance (bounds.fixed_path_scale)
        if pb.steps != 1:
            return False
        v = violations(pb, np.array([pb.start, pb.goal], dtype=float))
        return bool(v["keepout"] > 1e-10 * fixed_path_scale(pb))
    if cert.get("kind") == "waypoint reach":
        return waypoint_region_empty(pb, cert.get("step"))
    reach = pb.steps * pb.v_max
    if reach < math.hypot(pb.goal[0] - pb.start[0], pb.goal[1] - pb.start[1]):
        return True
    for sides in (32, 64):
        L = path_length_lower_bound(pb, sides=sides)
        if L is not None and reach < L:
            return True
    return False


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
    """Judge a :class:`~scp_planner.verify.result.Result` independently.

    Returns a dict with the violations, ``feasible`` (every violation <= the result's
    feasibility tolerance plus rounding), ``kkt_ok`` (the reported residuals meet the
    stated KKT tolerance, relative to the gradient scale :func:`gradient_scale`), ``false_success`` (``converged`` but not feasible or not
    KKT) and ``false_certificate`` (an infeasibility certificate that
    :func:`certificate_holds` cannot confirm: ``T * v_max`` is neither below ``|goal - start|`` nor below an
    independent lower bound on the length of every feasible path).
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
    false_cert = certificate_holds(result) is False
    return {
        **{f"viol_{key}": val for key, val in v.items()},
        "feasible": bool(feasible),
        "kkt_ok": bool(kkt_ok),
        "false_success": bool(converged and not (feasible and kkt_ok)),
        "false_certificate": bool(false_cert),
    }
