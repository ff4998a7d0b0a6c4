"""Homotopy classes: labels of trajectories and the k shortest distinct classes.

A class is identified by the winding angle of the path around every obstacle
centre (the abelian part of the homotopy class in the punctured plane).  Its
human label has one letter per obstacle: ``'L'`` if the path passes to the left
of the obstacle (the obstacle is on the path's right), ``'R'`` if it passes to
its right; a path that winds around an obstacle gets the integer side index
instead (``0`` = L, ``1`` = R, other integers = extra loops).

:func:`k_shortest_classes` runs Dijkstra on the product of the tangent graph
(:mod:`scp_planner.verify.bounds`) with the winding vector, so the first ``k`` distinct
classes that reach the goal are the ``k`` shortest classes, each with its
shortest collision-free continuous path ``L_c`` (a lower bound on the length of
any path of that class).

:func:`guess_from_class` turns a class path into waypoints outside every
keep-out disk.  Pushing a waypoint radially out of one disk at a time can leave it
wedged inside a neighbouring, overlapping disk, and SCP started there stalls at a
locally infeasible point (the violation stays constant while the penalty rises to
its cap); such a waypoint is moved to the *nearest point outside the union* of the
disks instead (exact: that point is a radial projection onto one circle or a
corner where two circles cross).  From a guess outside every disk the convexified
keep-out half-planes are inner approximations of the keep-out constraints, so the
SCP iterates stay collision-free.

:func:`obstacle_disks` are the full keep-out disks (radius ``r + margin``).  In
waypoints/sampled modes the bound disks shrink (or vanish when ``v_max`` is large
against the radius), so their tangent graph cannot tell the two sides of a
vanished obstacle apart; the classes of the full-disk graph supply those
arrangements as extra candidates (:mod:`scp_planner.search.global_search`).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from scp_planner.geometry.tangent import (
    Disk,
    Piece,
    TangentGraph,
    build_tangent_graph,
    shortest_path,
    winding_increments,
)
from scp_planner.model.problem import Problem


def _side_index(theta: float, start: np.ndarray, goal: np.ndarray, c: np.ndarray) -> int:
    """Winding of (path + straight line back) around ``c`` shifted so 0 = L and 1 = R."""
    u, v = goal - c, start - c
    back = math.atan2(u[0] * v[1] - u[1] * v[0], u @ v)
    w = (theta + back) / (2 * math.pi)
    ch = goal - start
    left = ch[0] * (c[1] - start[1]) - ch[1] * (c[0] - start[0]) > 0
    return int(round(w)) + (1 if left else 0)


def _label_from_indices(idx: list[int]) -> str:
    if all(a in (0, 1) for a in idx):
        return "".join("L" if a == 0 else "R" for a in idx)
    return ",".join("L" if a == 0 else "R" if a == 1 else str(a) for a in idx)


def trajectory_label(problem: Problem, P: np.ndarray) -> str:
    """Class label of waypoints ``P`` (one letter per obstacle; moving obstacles in
    relative coordinates ``p(t) - c(t)``)."""
    P = np.asarray(P, dtype=float)
    if not problem.obstacles:
        return ""
    T = problem.steps
    idx = []
    for o in problem.obstacles:
        if o.moving:
            c = o.center_at(np.arange(T + 1, dtype=float))
            rel = P - c
            theta = float(winding_increments(rel, np.zeros((1, 2)))[0])
            idx.append(_side_index(theta, rel[0], rel[-1], np.zeros(2)))
        else:
            c = np.asarray(o.center)
            theta = float(winding_increments(P, c[None])[0])
            idx.append(_side_index(theta, P[0], P[-1], c))
    return _label_from_indices(idx)


@dataclass
class PathClass:
    """One homotopy class found in the tangent graph."""

    label: str
    length: float
    pieces: list[Piece]
    key: tuple[int, ...]
    sides: tuple[int, ...] = ()

    def polyline(self) -> np.ndarray:
        pts = [self.pieces[0].points()[0:1]] + [p.points()[1:] for p in self.pieces]
        return np.concatenate(pts)


def k_shortest_classes(
    problem: Problem, disks: list[Disk], k: int, *, max_pops: int = 50_000, graph: TangentGraph | None = None,
    label_centers: np.ndarray | None = None,
) -> tuple[list[PathClass], dict]:
    """The ``k`` shortest distinct homotopy classes among ``disks``.

    Classes are told apart by the winding around ``label_centers`` (default: every
    obstacle centre; the ``graph``'s own when one is given).  Returns the classes
    (shortest first; ``sides`` holds one side index per label centre) and search
    statistics (``pops``, ``budget_exhausted`` when ``max_pops`` ran out first,
    ``complete`` when every class was found before ``k``).
    """
    start, goal = np.asarray(problem.start, float), np.asarray(problem.goal, float)
    if graph is not None:
        centers = graph.label_centers
    elif label_centers is not None:
        centers = np.asarray(label_centers, dtype=float).reshape(-1, 2)
    else:
        centers = np.array([o.center for o in problem.obstacles], dtype=float).reshape(-1, 2)
    G = graph or build_tangent_graph(start, goal, disks, label_centers=centers)
    search = _ClassDijkstra(G, start, goal, centers)
    search.run(k, max_pops)
    return search.found, search.stats()


#: winding angles are rounded to 1e-6 rad in a state key, so equal windings reached along different edges meet
_WINDING_SCALE = 1e6


class _ClassDijkstra:
    """Dijkstra on states ``(tangent-graph node, rounded winding vector)``: the first visit of the goal
    with a new winding vector is the shortest path of a new class."""

    def __init__(self, G: TangentGraph, start: np.ndarray, goal: np.ndarray, centers: np.ndarray) -> None:
        self.G, self.start, self.goal, self.centers = G, start, goal, centers
        self.heap: list = [(0.0, 0, 0, ())]
        self.theta_of: dict = {(0, ()): np.zeros(len(centers))}
        self.prev: dict = {}
        self.best: dict = {(0, ()): 0.0}
        self.done: set = set()
        self.found: list[PathClass] = []
        self.seen_goal: set = set()
        self.pops = 0
        self.counter = 1  # heap tie-break: insertion order
        self.exhausted = False

    def run(self, k: int, max_pops: int) -> None:
        """Pop states until ``k`` classes are found, the heap is empty or ``max_pops`` pops are done."""
        while self.heap and len(self.found) < k:
            if self.pops >= max_pops:
                self.exhausted = True
                break
            d, _, u, key = heapq.heappop(self.heap)
            state = (u, key)
            if state in self.done:
                continue
            self.done.add(state)
            self.pops += 1
            if u == 1:
                self._reach_goal(state, d)
                continue
            self._relax(state, d)

    def _reach_goal(self, state: tuple, d: float) -> None:
        key = state[1]
        if key in self.seen_goal:
            return
        self.seen_goal.add(key)
        pieces = []
        s = state
        while s != (0, ()):
            s, pc = self.prev[s]
            pieces.append(pc)
        pieces.reverse()
        th, centers = self.theta_of[state], self.centers
        idx = [_side_index(float(th[i]), self.start, self.goal, centers[i]) for i in range(len(centers))]
        self.found.append(PathClass(_label_from_indices(idx), d, pieces, key, tuple(idx)))

    def _relax(self, state: tuple, d: float) -> None:
        done, best, theta_of, prev, heap = self.done, self.best, self.theta_of, self.prev, self.heap
        th = theta_of[state]
        for v, w, piece, dth in self.G.adj[state[0]]:
            nth = th + dth
            nkey = tuple(np.round(nth * _WINDING_SCALE).astype(np.int64).tolist())
            ns = (v, nkey)
            nd = d + w
            if ns in done or nd >= best.get(ns, math.inf):
                continue
            best[ns] = nd
            theta_of[ns] = nth
            prev[ns] = (state, piece)
            heapq.heappush(heap, (nd, self.counter, v, nkey))
            self.counter += 1

    def stats(self) -> dict:
        return {"pops": self.pops, "budget_exhausted": self.exhausted, "graph_nodes": len(self.G.nodes),
                "complete": not self.heap and not self.exhausted}


def shortest_class(problem: Problem, disks: list[Disk] | None = None) -> PathClass | None:
    """The shortest collision-free continuous path around ``disks`` (default: the full keep-out
    disks), as a :class:`PathClass` without a label; ``None`` when no path exists.

    Plain Dijkstra on the tangent graph: unlike :func:`k_shortest_classes` with ``k = 1`` it does not
    track winding angles, whose product state space outgrows any search budget with many obstacles.
    """
    disks = obstacle_disks(problem) if disks is None else disks
    if not disks:
        return None

    G = build_tangent_graph(problem.start, problem.goal, disks, label_centers=np.zeros((0, 2)))
    L, pieces = shortest_path(G)
    if not pieces or not math.isfinite(L):
        return None
    return PathClass("", float(L), pieces, ())


def resample(pieces: list[Piece], n_steps: int) -> np.ndarray:
    """``n_steps + 1`` points equally spaced in arc length along the path."""
    lengths = np.array([p.length for p in pieces])
    total = float(lengths.sum())
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    out = np.empty((n_steps + 1, 2))
    for i, s in enumerate(np.linspace(0.0, total, n_steps + 1)):
        j = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(pieces) - 1))
        p = pieces[j]
        f = 0.0 if lengths[j] <= 0 else min(max((s - cum[j]) / lengths[j], 0.0), 1.0)
        if p.kind == "seg":
            out[i] = p.p + f * (p.q - p.p)
        else:
            a = p.a0 + f * p.da
            out[i] = p.c + p.r * np.array([math.cos(a), math.sin(a)])
    out[0], out[-1] = pieces[0].p, pieces[-1].q
    return out


def obstacle_disks(problem: Problem) -> list[Disk]:
    """The full keep-out disks (radius ``r + margin``) of the static obstacles."""
    m = problem.collision.margin
    return [Disk(i, (float(o.center[0]), float(o.center[1])), float(o.radius + m))
            for i, o in enumerate(problem.obstacles) if not o.moving]


def _circle_corners(C: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Points where two circles cross and that lie outside every disk."""
    out = []
    n = len(R)
    for i in range(n):
        for j in range(i + 1, n):
            e = C[j] - C[i]
            D = float(math.hypot(e[0], e[1]))
            if D >= R[i] + R[j] or D <= abs(R[i] - R[j]) or D <= 0.0:
                continue
            a = (R[i] ** 2 - R[j] ** 2 + D * D) / (2 * D)
            h = math.sqrt(max(R[i] ** 2 - a * a, 0.0))
            e = e / D
            mid, nrm = C[i] + a * e, np.array([-e[1], e[0]])
            out += [mid + h * nrm, mid - h * nrm]
    if not out:
        return np.zeros((0, 2))
    Q = np.array(out)
    d = np.hypot(Q[:, None, 0] - C[None, :, 0], Q[:, None, 1] - C[None, :, 1])
    return Q[np.all(d >= R[None] * (1 - 1e-12), axis=1)]


def project_outside(P: np.ndarray, C: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, int]:
    """Move every interior waypoint of ``P`` that lies inside a disk ``(C, R)`` to the
    nearest point outside the union of the disks.

    The nearest exterior point lies on the union's boundary: either the radial
    projection onto one circle or a corner where two circles cross, so the
    candidates are enumerated exactly.  Returns the new waypoints and the number of
    waypoints that had no exterior candidate (left to a radial push).
    """
    P = np.array(P, dtype=float)
    if len(R) == 0:
        return P, 0
    corners = _circle_corners(C, R)
    left = 0
    for t in range(1, len(P) - 1):
        p = P[t]
        w = p - C
        d = np.hypot(w[:, 0], w[:, 1])
        if np.all(d >= R):
            continue
        u = np.where(d[:, None] > 1e-12, w / np.maximum(d, 1e-300)[:, None], np.array([1.0, 0.0]))
        rad = C + R[:, None] * u
        dr = np.hypot(rad[:, None, 0] - C[None, :, 0], rad[:, None, 1] - C[None, :, 1])
        cand = np.concatenate([rad[np.all(dr >= R[None] * (1 - 1e-12), axis=1)], corners])
        if cand.shape[0] == 0:
            left += 1
            j = int(np.argmin(d - R))  # no exterior candidate: push out of the deepest disk only
            P[t] = C[j] + R[j] * u[j]
            continue
        P[t] = cand[int(np.argmin(np.hypot(cand[:, 0] - p[0], cand[:, 1] - p[1])))]
    return P, left


def guess_from_class(problem: Problem, cls: PathClass, *, unwedge: bool = False) -> np.ndarray:
    """Waypoints for a class: the path resampled to ``T + 1`` points (equal arc length,
    so steps are ``L_c / T`` long), then waypoints inside a static obstacle's inflated
    keep-out disk (radius plus the chord depth of the spacing plus ``1e-3 max(R, 1)``)
    are pushed out radially, one disk after the other.  With ``unwedge`` a waypoint
    that this push leaves inside another disk (overlapping obstacles: it is wedged)
    is put at the nearest point outside the union of the disks instead
    (:func:`project_outside`), so every waypoint is outside every disk."""
    P0 = resample(cls.pieces, problem.steps)
    spacing = cls.length / problem.steps
    disks = obstacle_disks(problem)
    if not disks:
        return P0
    C = np.array([d.center for d in disks])
    R = np.array([d.radius for d in disks])
    Rg = R + spacing * spacing / (8 * R) + 1e-3 * np.maximum(R, 1.0)
    P = P0.copy()
    for c, r in zip(C, Rg):
        w = P[1:-1] - c
        d = np.hypot(w[:, 0], w[:, 1])
        inside = (d < r) & (d > 1e-12)
        P[1:-1][inside] = c + w[inside] * (r / d[inside])[:, None]
    d = np.hypot(P[:, None, 0] - C[None, :, 0], P[:, None, 1] - C[None, :, 1])
    wedged = np.any(d < Rg[None] * (1 - 1e-9), axis=1)
    wedged[[0, -1]] = False
    if unwedge and np.any(wedged):
        Q, _ = project_outside(P0, C, Rg)
        P[wedged] = Q[wedged]
    return P


__all__ = ["PathClass", "k_shortest_classes", "shortest_class", "resample", "guess_from_class", "obstacle_disks", "project_outside",
           "trajectory_label"]
