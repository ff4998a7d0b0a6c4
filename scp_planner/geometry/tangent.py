"""The tangent (visibility) graph of a set of disks and the shortest collision-free path through it.

Which disks every feasible polyline of a problem avoids (:func:`bound_disks`) depends on the collision
mode (see :mod:`scp_planner.verify.bounds`); among those disks the tangent segments and arcs below give
the exact shortest continuous path.  Every geometric test errs on the side of *accepting* an edge, which
can only lower the length -- so a length computed here is a valid lower bound.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np

from scp_planner.model.problem import Problem

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Disk:
    """A keep-out disk of the bound geometry: obstacle ``index`` with centre and radius."""

    index: int
    center: tuple[float, float]
    radius: float


def bound_disks(problem: Problem, v_max: float | None = None) -> list[Disk]:
    """The disks every feasible polyline of ``problem`` avoids (see module docstring).

    Parameters
    ----------
    problem : Problem
    v_max : float, optional
        Speed limit used for the chord shrink in sampled/waypoints modes
        (default ``problem.v_max``).
    """
    v = problem.v_max if v_max is None else float(v_max)
    col = problem.collision
    out = []
    for i, o in enumerate(problem.obstacles):
        if o.moving:
            continue
        R = o.radius + col.margin - 2e-9
        if col.mode != "continuous":
            k = col.points_per_segment if col.mode == "sampled" else 0
            half = 0.5 * v * (1 + 1e-8) / (k + 1)
            R = math.sqrt(max(R * R - half * half, 0.0))
        R *= 1 - 1e-9
        if R > 1e-12:
            out.append(Disk(i, (float(o.center[0]), float(o.center[1])), R))
    return out


# ---------------------------------------------------------------- the tangent graph
@dataclass
class Piece:
    """A segment (``kind='seg'``: p -> q) or an arc (``kind='arc'``: centre c, radius r,
    from angle a0 through signed sweep da)."""

    kind: str
    p: np.ndarray
    q: np.ndarray
    c: np.ndarray | None = None
    r: float = 0.0
    a0: float = 0.0
    da: float = 0.0

    @property
    def length(self) -> float:
        if self.kind == "seg":
            return float(np.hypot(*(self.q - self.p)))
        return abs(self.da) * self.r

    def points(self, max_angle: float = 0.05) -> np.ndarray:
        """Polyline approximation (exact for segments)."""
        if self.kind == "seg":
            return np.stack([self.p, self.q])
        n = max(2, int(math.ceil(abs(self.da) / max_angle)) + 1)
        a = self.a0 + np.linspace(0.0, self.da, n)
        return self.c + self.r * np.stack([np.cos(a), np.sin(a)], axis=1)


def _seg_clear(p: np.ndarray, q: np.ndarray, C: np.ndarray, Rr: np.ndarray) -> bool:
    """True unless the segment p-q clearly enters a disk (permissive tolerance)."""
    if C.shape[0] == 0:
        return True
    d = q - p
    dd = float(d @ d)
    w = C - p
    s = np.clip((w @ d) / dd, 0.0, 1.0) if dd > 0 else np.zeros(C.shape[0])
    near = p + s[:, None] * d
    dist = np.hypot(*(near - C).T)
    return bool(np.all(dist >= Rr * (1 - 1e-9) - 1e-12))


def _segs_clear(P: np.ndarray, Q: np.ndarray, C: np.ndarray, Rr: np.ndarray, block: int = 4096) -> np.ndarray:
    """:func:`_seg_clear` for many segments ``P[e] - Q[e]`` at once (same tolerance)."""
    out = np.ones(P.shape[0], dtype=bool)
    if C.shape[0] == 0:
        return out
    for s0 in range(0, P.shape[0], block):
        p, q = P[s0 : s0 + block], Q[s0 : s0 + block]
        d = q - p
        dd = np.einsum("ij,ij->i", d, d)
        w = C[None, :, :] - p[:, None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(dd[:, None] > 0, np.einsum("ekj,ej->ek", w, d) / dd[:, None], 0.0)
        s = np.clip(s, 0.0, 1.0)
        near = p[:, None, :] + s[..., None] * d[:, None, :]
        dist = np.hypot(near[..., 0] - C[None, :, 0], near[..., 1] - C[None, :, 1])
        out[s0 : s0 + block] = np.all(dist >= Rr[None, :] * (1 - 1e-9) - 1e-12, axis=1)
    return out


def winding_increments(pts: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Signed angle swept around each centre by the polyline ``pts``."""
    if C.shape[0] == 0:
        return np.zeros(0)
    u = pts[:-1, None, :] - C[None]
    v = pts[1:, None, :] - C[None]
    cr = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
    dt = np.einsum("ijk,ijk->ij", u, v)
    return np.arctan2(cr, dt).sum(axis=0)


@dataclass
class TangentGraph:
    """Shortest-path graph among disks: nodes 0 (start), 1 (goal) and oriented tangent
    points ``(disk, angle, dir)`` (``dir=+1`` counter-clockwise travel)."""

    start: np.ndarray
    goal: np.ndarray
    disks: list[Disk]
    label_centers: np.ndarray
    nodes: list[tuple[int, float, int]] = field(default_factory=list)
    pos: list[np.ndarray] = field(default_factory=list)
    adj: list[list[tuple[int, float, Piece, np.ndarray]]] = field(default_factory=list)

    def _node(self, j: int, ang: float, dr: int) -> int:
        d = self.disks[j]
        self.nodes.append((j, ang, dr))
        self.pos.append(np.array(d.center) + d.radius * np.array([math.cos(ang), math.sin(ang)]))
        self.adj.append([])
        return len(self.nodes) - 1

    def _edge(self, a: int, b: int, piece: Piece) -> None:
        dth = winding_increments(piece.points(), self.label_centers) if self.label_centers.shape[0] else np.zeros(0)
        self.adj[a].append((b, piece.length, piece, dth))


def build_tangent_graph(start, goal, disks: list[Disk], label_centers: np.ndarray | None = None) -> TangentGraph:
    """Build the tangent/visibility graph of ``disks`` between ``start`` and ``goal``.

    ``label_centers`` (default: the disks' centres) are the points whose winding
    angles are tracked on every edge (for homotopy classes).
    """
    s, g = np.asarray(start, float), np.asarray(goal, float)
    disks = _drop_contained(disks)
    C = np.array([d.center for d in disks]).reshape(-1, 2)
    Rr = np.array([d.radius for d in disks])
    lc = C if label_centers is None else np.asarray(label_centers, float).reshape(-1, 2)
    G = TangentGraph(s, g, disks, lc)
    for p in (s, g):
        G.nodes.append((-1, 0.0, 0))
        G.pos.append(p)
        G.adj.append([])
    build = _GraphBuild(G, C, Rr)
    if _seg_clear(s, g, C, Rr):
        G._edge(0, 1, Piece("seg", s, g))
    build.point_tangents()
    build.bitangents()
    build.arcs()
    return G


def _drop_contained(disks: list[Disk]) -> list[Disk]:
    """``disks`` without those contained in another disk (they never touch a shortest path)."""
    keep = []
    for i, a in enumerate(disks):
        inside = any(
            j != i and math.hypot(a.center[0] - b.center[0], a.center[1] - b.center[1]) + a.radius <= b.radius
            and (b.radius > a.radius or j < i)
            for j, b in enumerate(disks)
        )
        if not inside:
            keep.append(a)
    return keep


def _orient(travel: np.ndarray, t: np.ndarray, c: np.ndarray) -> int:
    """Travel direction round centre ``c`` at tangent point ``t``: +1 counter-clockwise, -1 clockwise."""
    cr = travel[0] * (c[1] - t[1]) - travel[1] * (c[0] - t[0])
    return 1 if cr > 0 else -1


def _bitangent_candidates(disks: list[Disk]) -> list[tuple[int, int, float, float]]:
    """Every outer and inner bitangent ``(i, j, angle on i, angle on j)`` of each disk pair, clear or not."""
    cands = []
    for i in range(len(disks)):
        ci, ri = np.array(disks[i].center), disks[i].radius
        for j in range(i + 1, len(disks)):
            cj, rj = np.array(disks[j].center), disks[j].radius
            D = float(np.hypot(*(cj - ci)))
            th = math.atan2(cj[1] - ci[1], cj[0] - ci[0])
            if D > abs(ri - rj):
                a = math.acos(max(-1.0, min(1.0, (ri - rj) / D)))
                cands += [(i, j, th + a, th + a), (i, j, th - a, th - a)]
            if D > ri + rj:
                a = math.acos(max(-1.0, min(1.0, (ri + rj) / D)))
                cands += [(i, j, th + a, th + a + math.pi), (i, j, th - a, th - a + math.pi)]
    return cands


def _blocked_arcs(c: np.ndarray, r: float, Co: np.ndarray, Ro: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """Angular intervals ``(starts, lengths)`` of circle (c, r) inside the disks (Co, Ro), and whether the
    whole circle is; the disks shrink by 1e-6 relative, so grazing is allowed."""
    Dv = Co - c
    D = np.hypot(Dv[:, 0], Dv[:, 1])
    Rs = Ro * (1 - 1e-6)
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = (r * r + D * D - Rs * Rs) / (2 * r * D)
    hit = kappa < 1.0
    b_lo = np.arctan2(Dv[hit, 1], Dv[hit, 0]) - np.arccos(np.clip(kappa[hit], -1.0, 1.0))
    b_len = 2 * np.arccos(np.clip(kappa[hit], -1.0, 1.0))
    b_all = bool(np.any(kappa[hit] <= -1.0))  # circle j lies inside another disk entirely
    return b_lo, b_len, b_all


class _GraphBuild:
    """The edges of a :class:`TangentGraph` under construction, with the tangent points made so far
    (one node per disk, angle and direction) and the nodes on each circle."""

    def __init__(self, G: TangentGraph, C: np.ndarray, Rr: np.ndarray) -> None:
        self.G, self.C, self.Rr = G, C, Rr
        self.on_circle: list[list[int]] = [[] for _ in G.disks]
        self.cache: dict[tuple[int, int, int], int] = {}

    def node(self, j: int, ang: float, dr: int) -> int:
        ang = ang % _TWO_PI
        key = (j, int(round(ang * 1e9)), dr)
        if key not in self.cache:
            self.cache[key] = self.G._node(j, ang, dr)
            self.on_circle[j].append(self.cache[key])
        return self.cache[key]

    def point_tangents(self) -> None:
        """Clear tangents from the start to each circle and from each circle to the goal."""
        G, C, Rr = self.G, self.C, self.Rr
        for j, d in enumerate(G.disks):
            c, r = np.array(d.center), d.radius
            for idx, p in ((0, G.start), (1, G.goal)):
                w = p - c
                dist = float(np.hypot(*w))
                if dist <= r:
                    continue
                base = math.atan2(w[1], w[0])
                beta = math.acos(min(1.0, r / dist))
                for ang in (base + beta, base - beta):
                    t = c + r * np.array([math.cos(ang), math.sin(ang)])
                    if not _seg_clear(p, t, C, Rr):
                        continue
                    if idx == 0:  # start -> t
                        G._edge(0, self.node(j, ang, _orient(t - p, t, c)), Piece("seg", p, t))
                    else:  # t -> goal
                        G._edge(self.node(j, ang, _orient(p - t, t, c)), 1, Piece("seg", t, p))

    def bitangents(self) -> None:
        """Clear circle <-> circle bitangents, both ways: all candidates first, their clearance tested in one batch."""
        G, disks = self.G, self.G.disks
        cands = _bitangent_candidates(disks)
        if cands:
            ci_ = np.array([disks[c[0]].center for c in cands], dtype=float)
            cj_ = np.array([disks[c[1]].center for c in cands], dtype=float)
            ri_ = np.array([disks[c[0]].radius for c in cands])
            rj_ = np.array([disks[c[1]].radius for c in cands])
            ai_ = np.array([c[2] for c in cands])
            aj_ = np.array([c[3] for c in cands])
            TI = ci_ + ri_[:, None] * np.stack([np.cos(ai_), np.sin(ai_)], axis=1)
            TJ = cj_ + rj_[:, None] * np.stack([np.cos(aj_), np.sin(aj_)], axis=1)
            clear = _segs_clear(TI, TJ, self.C, self.Rr)
        for e, (i, j, ai, aj) in enumerate(cands):
            if not clear[e]:
                continue
            ci, cj = np.array(disks[i].center), np.array(disks[j].center)
            ti, tj = TI[e], TJ[e]
            trav = tj - ti
            di, dj = _orient(trav, ti, ci), _orient(trav, tj, cj)
            G._edge(self.node(i, ai, di), self.node(j, aj, dj), Piece("seg", ti, tj))
            G._edge(self.node(j, aj, -dj), self.node(i, ai, -di), Piece("seg", tj, ti))

    def arcs(self) -> None:
        """Arcs between consecutive tangent points of the same orientation that no other disk blocks."""
        G, C, Rr = self.G, self.C, self.Rr
        for j, d in enumerate(G.disks):
            c, r = np.array(d.center), d.radius
            others = [k for k in range(len(G.disks)) if k != j]
            blocked = _blocked_arcs(c, r, C[others], Rr[others])
            for dr in (1, -1):
                self._arcs_on(j, c, r, dr, blocked)

    def _arcs_on(self, j: int, c: np.ndarray, r: float, dr: int, blocked: tuple[np.ndarray, np.ndarray, bool]) -> None:
        G = self.G
        b_lo, b_len, b_all = blocked
        ids = [n for n in self.on_circle[j] if G.nodes[n][2] == dr]
        if len(ids) < 2:
            return
        ids.sort(key=lambda n: G.nodes[n][1])
        if dr < 0:
            ids = ids[::-1]
        for a_id, b_id in zip(ids, ids[1:] + ids[:1]):
            a0, a1 = G.nodes[a_id][1], G.nodes[b_id][1]
            sweep = (a1 - a0) % _TWO_PI if dr > 0 else -((a0 - a1) % _TWO_PI)
            piece = Piece("arc", G.pos[a_id], G.pos[b_id], c, r, a0, sweep)
            if b_all:
                continue
            if b_len.size:
                s0, ln = (a0, sweep) if sweep > 0 else (a0 + sweep, -sweep)
                # two arcs of a circle overlap iff one's start lies inside the other
                if np.any(((b_lo - s0) % _TWO_PI < ln) | ((s0 - b_lo) % _TWO_PI < b_len)):
                    continue
            G._edge(a_id, b_id, piece)


def shortest_path(G: TangentGraph) -> tuple[float, list[Piece]]:
    """Dijkstra from start to goal: ``(length, pieces)``; ``(inf, [])`` if unreachable."""
    dist = {0: 0.0}
    prev: dict[int, tuple[int, Piece]] = {}
    heap = [(0.0, 0)]
    done = set()
    while heap:
        d, u = heapq.heappop(heap)
        if u in done:
            continue
        done.add(u)
        if u == 1:
            break
        for v, w, piece, _ in G.adj[u]:
            nd = d + w
            if nd < dist.get(v, math.inf):
                dist[v] = nd
                prev[v] = (u, piece)
                heapq.heappush(heap, (nd, v))
    if 1 not in dist:
        return math.inf, []
    pieces = []
    u = 1
    while u != 0:
        u, pc = prev[u]
        pieces.append(pc)
    return dist[1], pieces[::-1]


def shortest_length(problem: Problem, v_max: float | None = None) -> float:
    """Length ``L`` of the shortest continuous path every feasible polyline must exceed."""
    disks = bound_disks(problem, v_max)
    if not disks:
        return float(np.hypot(problem.goal[0] - problem.start[0], problem.goal[1] - problem.start[1]))
    # no winding labels needed for a length (they are most of the graph's build time)
    L, _ = shortest_path(build_tangent_graph(problem.start, problem.goal, disks, label_centers=np.zeros((0, 2))))
    return L


def _arc_clear(c: np.ndarray, r: float, a0: float, sweep: float, C: np.ndarray, Rr: np.ndarray) -> bool:
    """True when the arc of circle (c, r) from angle ``a0`` through signed ``sweep`` enters none of the
    disks (C, Rr) -- exact angular intervals, with a tolerance that errs towards *not* clear."""
    if C.shape[0] == 0:
        return True
    Dv = C - c
    D = np.hypot(Dv[:, 0], Dv[:, 1])
    Rs = Rr * (1 + 1e-9) + 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = (r * r + D * D - Rs * Rs) / (2 * r * D)
    if np.any(D + r <= Rs):  # the whole circle lies inside another disk
        return False
    hit = kappa < 1.0
    if not np.any(hit):
        return True
    half = np.arccos(np.clip(kappa[hit], -1.0, 1.0))
    lo = np.arctan2(Dv[hit, 1], Dv[hit, 0]) - half
    s0, ln = (a0, sweep) if sweep > 0 else (a0 + sweep, -sweep)
    return not bool(np.any(((lo - s0) % _TWO_PI < ln) | ((s0 - lo) % _TWO_PI < 2 * half)))


def detour_length(start, goal, disks: list[Disk]) -> float | None:
    """Length of an explicit collision-free path: the straight line, going round every disk it
    crosses along that disk's shorter clear arc -- or ``None`` when this simple construction does
    not give a clear path (crossed disks overlap along the line, an arc meets another disk, or an
    endpoint lies in a disk).  An upper bound on the shortest path length ``L``."""
    s, g = np.asarray(start, float), np.asarray(goal, float)
    d = g - s
    dd = float(d @ d)
    total = math.sqrt(dd)
    if not disks:
        return total
    if dd == 0.0:
        return None
    C = np.array([k.center for k in disks], dtype=float).reshape(-1, 2)
    Rr = np.array([k.radius for k in disks], dtype=float)
    w = C - s
    tc = (w @ d) / dd  # foot of each centre on the line, as a fraction
    h2 = np.einsum("ij,ij->i", w, w) - tc * tc * dd  # squared distance centre -> line
    cross = np.flatnonzero(h2 < Rr * Rr)
    if cross.size == 0:
        return total
    half = np.sqrt(np.maximum(Rr[cross] ** 2 - h2[cross], 0.0)) / math.sqrt(dd)
    t1, t2 = tc[cross] - half, tc[cross] + half
    if np.any(t1 <= 0.0) or np.any(t2 >= 1.0):
        return None  # the line starts or ends inside a disk (or the chord reaches past an endpoint)
    order = np.argsort(t1)
    if np.any(t1[order][1:] <= t2[order][:-1]):
        return None  # overlapping crossings: the simple detour does not apply
    for k in order:
        j = int(cross[k])
        c, r = C[j], float(Rr[j])
        p1, p2 = s + t1[k] * d, s + t2[k] * d
        a1 = math.atan2(p1[1] - c[1], p1[0] - c[0])
        a2 = math.atan2(p2[1] - c[1], p2[0] - c[0])
        ccw = (a2 - a1) % _TWO_PI
        others = np.arange(C.shape[0]) != j
        best = None
        for sweep in sorted((ccw, ccw - _TWO_PI), key=abs):
            if _arc_clear(c, r, a1, sweep, C[others], Rr[others]):
                best = abs(sweep) * r
                break
        if best is None:
            return None
        total += best - float(np.hypot(*(p2 - p1)))
    return total
