"""Animation of the SCP iterates (one frame per SCP round) as a GIF.

Needs a result solved with ``solve(..., method="scp", store_iterates=True)``.
Frame ``k`` shows round ``k``: the iterate after it (solid), the one before it
(dashed) with the round's trust-region boxes around it, and only the keep-out
rows of the round's subproblem that bind at the new iterate (tangent half-plane
boundaries; the history records no multipliers, so "active" is read from the
slack).  Every frame has the same legend, entries in the same order.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from scp_planner.nlp.program import NLP
from scp_planner.verify.history import iterates


def _limits(problem: Any, Ps: list[np.ndarray]) -> tuple[tuple[float, float], tuple[float, float]]:
    pts = [np.vstack(Ps), np.array([problem.start, problem.goal])]
    for o in problem.obstacles:
        R = o.radius + problem.collision.margin
        c = np.asarray(o.center)
        pts.append(np.array([c - R, c + R]))
    allp = np.vstack(pts)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    span = float(max(hi - lo)) or 1.0
    mid = (lo + hi) / 2
    half = 0.55 * span + 0.5
    return (mid[0] - half, mid[0] + half), (mid[1] - half, mid[1] + half)


def active_rows(problem: Any, reference: np.ndarray, current: np.ndarray, *, tol: float = 1e-4) -> dict[str, np.ndarray]:
    """The keep-out rows linearized at ``reference`` that bind at ``current``.

    A row ``n . (p - c) >= R`` (``n``, ``c`` taken at ``reference``, as the SCP round's subproblem wrote it)
    is active when its slack ``n . (p - c) - R`` at ``current`` is at most ``tol`` metres (violated rows of an
    elastic step count too).  With ``reference = current`` these are the rows the iterate touches.

    Returns ``rows`` (indices), the tangent point ``q = c + R n`` and normal ``n`` of each row's boundary,
    and each row's checked point ``p`` at ``current``."""
    nlp = NLP(problem)
    ko = nlp.keepout
    empty = np.zeros((0, 2))
    if ko.size == 0:
        return {"rows": np.zeros(0, dtype=int), "q": empty, "n": empty, "p": empty}
    zr, zc = problem.pack(reference), problem.pack(current)
    coef, rhs = ko.linearize(zr).rows()
    slack = np.einsum("ij,ij->i", coef, zc[ko.cols]) - rhs
    rows = np.flatnonzero(slack <= tol)
    geo = ko.check_points(zr)
    n, c, a = geo["n"][rows], geo["c"][rows], geo["alpha"][rows]
    q = c + ko.checks.R[rows, None] * n
    cols = ko.cols[rows]  # (x_i0, x_i1, y_i0, y_i1) of each row
    p = np.stack([(1 - a) * zc[cols[:, 0]] + a * zc[cols[:, 1]], (1 - a) * zc[cols[:, 2]] + a * zc[cols[:, 3]]], axis=1)
    return {"rows": rows, "q": q, "n": n, "p": p}


#: the legend of every frame: the same entries in the same order, whatever the frame draws
_LEGEND = ("obstacle", "margin", "trust region", "previous iterate", "active linearized keep-out", "iterate",
           "start", "goal")


def _legend_handles(problem: Any) -> tuple[list, list[str]]:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch, Rectangle

    m = problem.collision.margin
    art = {
        "obstacle": (Patch(facecolor="0.35", alpha=0.35, edgecolor="0.35"), "obstacle"),
        "margin": (Patch(fill=False, ls="--", edgecolor="0.35"), f"margin {m:g} m"),
        "trust region": (Rectangle((0, 0), 1, 1, fill=False, ec="tab:purple", lw=0.8),
                         "trust box (around previous iterate)"),
        "previous iterate": (Line2D([], [], ls="--", marker=".", color="0.45", lw=1.0), "previous iterate"),
        "active linearized keep-out": (Line2D([], [], color="tab:red", lw=1.8, marker=".", ms=6),
                                       "active keep-out row (tangent; its point)"),
        "iterate": (Line2D([], [], ls="-", marker="o", color="tab:blue", ms=4, lw=1.8), "iterate after the round"),
        "start": (Line2D([], [], marker="s", color="tab:green", ms=8, ls="none"), "start"),
        "goal": (Line2D([], [], marker="*", color="tab:red", ms=12, ls="none"), "goal"),
    }
    keys = [k for k in _LEGEND if k != "margin" or m > 0]
    return [art[k][0] for k in keys], [art[k][1] for k in keys]


def draw_frame(result: Any, k: int, ax: Any, *, previous: np.ndarray | None = None,
               Ps: list[np.ndarray] | None = None, show_trust: bool = True, active_tol: float = 1e-4) -> Any:
    """Draw frame ``k`` (0-based: the iterate after round ``k + 1``) on ``ax``; returns ``ax``.

    The frame shows round ``k + 1``: its trust box around the iterate it started from, the keep-out rows of
    its subproblem that bind at the new iterate (:func:`active_rows`; the others would hide the picture) and
    the new iterate, with one fixed legend for every frame."""
    from matplotlib.patches import Circle, Rectangle

    pb = result.problem
    Ps = iterates(result) if Ps is None else Ps
    rec = result.history[k]
    P = Ps[k]
    prev = Ps[k - 1] if k > 0 else previous
    m = pb.collision.margin
    for o in pb.obstacles:
        ax.add_patch(Circle(o.center_at(0.0), o.radius, facecolor="0.35", alpha=0.35, edgecolor="0.35", lw=1.0))
        if m > 0:
            ax.add_patch(Circle(o.center_at(0.0), o.radius + m, fill=False, ls="--", edgecolor="0.35", lw=0.8))
    d = rec.get("trust_radius")
    if show_trust and prev is not None and d is not None:
        d = float(d)
        for p in prev[1:-1]:
            ax.add_patch(Rectangle(p - d, 2 * d, 2 * d, fill=False, ec="tab:purple", lw=0.6, alpha=0.5))
    if prev is not None:
        ax.plot(prev[:, 0], prev[:, 1], "--", marker=".", color="0.45", lw=1.0)
    act = active_rows(pb, P if prev is None else prev, P, tol=active_tol)
    R = NLP(pb).checks.R[act["rows"]]
    for q, n, p, r in zip(act["q"], act["n"], act["p"], R):
        u = np.array([-n[1], n[0]]) * 0.6 * r
        ax.plot([q[0] - u[0], q[0] + u[0]], [q[1] - u[1], q[1] + u[1]], color="tab:red", lw=1.8)
        ax.plot([p[0], q[0]], [p[1], q[1]], ":", color="tab:red", lw=0.8)
        ax.plot(p[0], p[1], ".", color="tab:red", ms=6)
    ax.plot(P[:, 0], P[:, 1], "-o", color="tab:blue", ms=4, lw=1.8)
    ax.plot(*pb.start, marker="s", color="tab:green", ms=8, ls="none")
    ax.plot(*pb.goal, marker="*", color="tab:red", ms=12, ls="none")
    xl, yl = _limits(pb, Ps + ([previous] if previous is not None else []))
    ax.set_xlim(*xl)
    ax.set_ylim(*yl)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ratio = rec.get("ratio")
    ratio_s = "-" if ratio is None else f"{ratio:.3f}"
    event = rec.get("event") or ""
    d_s = "-" if d is None else f"{float(d):.3g} m"
    ax.set_title(
        f"SCP round {rec['iteration']}/{len(result.history)}: {'accepted' if rec.get('accepted') else 'rejected'}, "
        f"ratio {ratio_s}, trust half-width {d_s}\n"
        f"J = {rec['objective']:.8g}   max violation {rec['max_violation']:.1e}   "
        f"{len(act['rows'])} active keep-out rows"
        + ("   [polished]" if "polish:" in event and "rejected" not in event else ""),
        fontsize=9,
    )
    handles, labels = _legend_handles(pb)
    ax.legend(handles, labels, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.11), ncol=2, frameon=False)
    return ax


def animate_scp(result: Any, path: str, *, initial: np.ndarray | None = None, fps: float = 1.5,
                dpi: int = 100, figsize: tuple[float, float] = (6.5, 7.6)) -> int:
    """Write a GIF of the SCP iterates to ``path``: one frame per SCP round.

    Parameters
    ----------
    result : Result
        An SCP result solved with ``store_iterates=True``.
    path : str
        Output file (``.gif``; written with matplotlib's PillowWriter).
    initial : array (T+1, 2), optional
        The initial guess, drawn as the "previous iterate" of the first frame.
    fps, dpi, figsize
        Frame rate and size.

    Returns
    -------
    int
        Number of frames written (``len(result.history)``).

    Raises
    ------
    ValueError
        No stored iterates, or an empty history.
    """
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    Ps = iterates(result)
    n = len(Ps)
    fig, ax = plt.subplots(figsize=figsize)
    fig.subplots_adjust(left=0.1, right=0.97, top=0.9, bottom=0.22)

    def update(k: int) -> list:
        ax.clear()
        draw_frame(result, k, ax, previous=None if initial is None else np.asarray(initial, float), Ps=Ps)
        return []

    anim = FuncAnimation(fig, update, frames=n, blit=False, repeat=False)
    try:
        anim.save(path, writer=PillowWriter(fps=fps), dpi=dpi)
    finally:
        plt.close(fig)
    return n


__all__ = ["active_rows", "animate_scp", "draw_frame"]
