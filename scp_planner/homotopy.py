"""Homotopy classes: labels of trajectories and the k shortest distinct classes.

A class is identified by the winding angle of the path around every obstacle
centre (the abelian part of the homotopy class in the punctured plane).  Its
human label has one letter per obstacle: ``'L'`` if the path passes to the left
of the obstacle (the obstacle is on the path's right), ``'R'`` if it passes to
its right; a path that winds around an obstacle gets the integer side index
instead (``0`` = L, ``1`` = R, other integers = extra loops).

:func:`k_shortest_classes` runs Dijkstra on the product of the tangent graph
(:mod:`scp_planner.bounds`) with the winding vector, so the first ``k`` distinct
classes that reach the goal are the ``k`` shortest classes, each with its
shortest collision-free continuous path ``L_c`` (a lower bound on the length of
any path of that class).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from .bounds import Disk, TangentGraph, _Piece, _winding_increments, build_tangent_graph
from .problem import Problem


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
            theta = float(_winding_increments(rel, np.zeros((1, 2)))[0])
            idx.append(_side_index(theta, rel[0], rel[-1], np.zeros(2)))
        else:
            c = np.asarray(o.center)
            theta = float(_winding_increments(P, c[None])[0])
            idx.append(_side_index(theta, P[0], P[-1], c))
    return _label_from_indices(idx)


@dataclass
class PathClass:
    """One homotopy class found in the tangent graph."""

    label: str
    length: float
    pieces: list[_Piece]
    key: tuple[int, ...]

    def polyline(self) -> np.ndarray:
        pts = [self.pieces[0].points()[0:1]] + [p.points()[1:] for p in self.pieces]
        return np.concatenate(pts)


def k_shortest_classes(
    problem: Problem, disks: list[Disk], k: int, *, max_pops: int = 50_000, graph: TangentGraph | None = None
) -> tuple[list[PathClass], dict]:
    """The ``k`` shortest distinct homotopy classes among ``disks``.

    Returns the classes (shortest first) and search statistics (``pops``,
    ``exhausted`` when the budget ``max_pops`` ran out first).
    """
    start, goal = np.asarray(problem.start, float), np.asarray(problem.goal, float)
    centers = np.array([o.center for o in problem.obstacles], dtype=float).reshape(-1, 2)
    G = graph or build_tangent_graph(start, goal, disks, label_centers=centers)
    scale = 1e6
    heap: list = [(0.0, 0, 0, ())]
    theta_of: dict = {(0, ()): np.zeros(len(centers))}
    prev: dict = {}
    best: dict = {(0, ()): 0.0}
    done = set()
    found: list[PathClass] = []
    seen_goal = set()
    pops = 0
    counter = 1
    exhausted = False
    while heap and len(found) < k:
        if pops >= max_pops:
            exhausted = True
            break
        d, _, u, key = heapq.heappop(heap)
        state = (u, key)
        if state in done:
            continue
        done.add(state)
        pops += 1
        th = theta_of[state]
        if u == 1:
            if key not in seen_goal:
                seen_goal.add(key)
                pieces = []
                s = state
                while s != (0, ()):
                    s, pc = prev[s]
                    pieces.append(pc)
                pieces.reverse()
                idx = [_side_index(float(th[i]), start, goal, centers[i]) for i in range(len(centers))]
                found.append(PathClass(_label_from_indices(idx), d, pieces, key))
            continue
        for v, w, piece, dth in G.adj[u]:
            nth = th + dth
            nkey = tuple(np.round(nth * scale).astype(np.int64).tolist())
            ns = (v, nkey)
            nd = d + w
            if ns in done or nd >= best.get(ns, math.inf):
                continue
            best[ns] = nd
            theta_of[ns] = nth
            prev[ns] = (state, piece)
            heapq.heappush(heap, (nd, counter, v, nkey))
            counter += 1
    return found, {"pops": pops, "budget_exhausted": exhausted, "graph_nodes": len(G.nodes)}


def resample(pieces: list[_Piece], n_steps: int) -> np.ndarray:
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


def guess_from_class(problem: Problem, cls: PathClass) -> np.ndarray:
    """Resample the class's path to ``T + 1`` waypoints and push waypoints that lie
    inside an inflated obstacle (plus the chord depth of the spacing) out radially."""
    P = resample(cls.pieces, problem.steps)
    T = problem.steps
    spacing = cls.length / T
    m = problem.collision.margin
    for o in problem.obstacles:
        if o.moving:
            continue
        c = np.asarray(o.center)
        R = o.radius + m
        Rg = R + spacing * spacing / (8 * R) + 1e-3 * max(R, 1.0)
        w = P[1:-1] - c
        d = np.hypot(w[:, 0], w[:, 1])
        inside = (d < Rg) & (d > 1e-12)
        P[1:-1][inside] = c + w[inside] * (Rg / d[inside])[:, None]
    return P


__all__ = ["PathClass", "k_shortest_classes", "resample", "guess_from_class", "trajectory_label"]
