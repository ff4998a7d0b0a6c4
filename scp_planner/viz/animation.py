"""Animation of the SCP iterates (one frame per SCP round) as a GIF.

Needs a result solved with ``solve(..., method="scp", store_iterates=True)``.
Frame ``k`` shows the iterate after round ``k`` (solid), the one before it
(dashed), the keep-out constraints linearized at the current iterate
(tangent half-plane boundaries) and the trust-region boxes of the round.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from scp_planner.verify.history import iterates
from scp_planner.viz.plotting import dedupe_legend, plot_halfplanes, plot_obstacles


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


def draw_frame(result: Any, k: int, ax: Any, *, previous: np.ndarray | None = None,
               Ps: list[np.ndarray] | None = None, show_trust: bool = True) -> Any:
    """Draw frame ``k`` (0-based: the iterate after round ``k + 1``) on ``ax``; returns ``ax``."""
    from matplotlib.patches import Rectangle

    pb = result.problem
    Ps = iterates(result) if Ps is None else Ps
    rec = result.history[k]
    P = Ps[k]
    prev = Ps[k - 1] if k > 0 else previous
    plot_obstacles(pb, ax)
    if show_trust and prev is not None and rec.get("trust_radius") is not None:
        d = float(rec["trust_radius"])
        for i, p in enumerate(prev[1:-1]):
            ax.add_patch(Rectangle(p - d, 2 * d, 2 * d, fill=False, ec="tab:purple", lw=0.6, alpha=0.5,
                                   label=f"trust region (box, half-width {d:.3g} m)" if i == 0 else None))
    if prev is not None:
        ax.plot(prev[:, 0], prev[:, 1], "--", marker=".", color="0.45", lw=1.0, label="previous iterate")
    plot_halfplanes(pb, P, ax)
    ax.plot(P[:, 0], P[:, 1], "-o", color="tab:blue", ms=4, lw=1.8, label=f"iterate {rec['iteration']}")
    ax.plot(*pb.start, marker="s", color="tab:green", ms=8, ls="none", label="start")
    ax.plot(*pb.goal, marker="*", color="tab:red", ms=12, ls="none", label="goal")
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
    ax.set_title(
        f"SCP iteration {rec['iteration']}/{len(result.history)}  "
        f"({'accepted' if rec.get('accepted') else 'rejected'}, ratio {ratio_s})\n"
        f"J = {rec['objective']:.8g}   max violation {rec['max_violation']:.1e}"
        + ("   [polished]" if "polish:" in event and "rejected" not in event else ""),
        fontsize=10,
    )
    dedupe_legend(ax)
    leg = ax.get_legend()
    if leg is not None:
        handles, labels = leg.legend_handles, [t.get_text() for t in leg.get_texts()]
        leg.remove()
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


__all__ = ["animate_scp", "draw_frame"]
