"""Plots for moving obstacles and several robots (functions take ``ax`` and return it).

* :func:`plot_plan` -- robots' paths with a moving obstacle drawn where it is at every
  waypoint time (outline coloured by time, fill fading in), separation discs at the
  closest approach of the closest pair;
* :func:`plot_distances` -- clearance / pair distance against time;
* :func:`animate` -- GIF of robots and obstacles moving together (PillowWriter).

Drawing only: the solves behind the paper's fig6/fig7 are in :mod:`scp_planner.reproduce.future_work`.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from scp_planner.model.problem import Problem
from scp_planner.model.team import MultiProblem
from scp_planner.verify.team_result import pair_distances
from scp_planner.viz.plotting import save

ROBOT_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
ROBOT_STYLES = ("-", "--", "-.", ":")
TIME_CMAP = "viridis"


def _axes(ax: Any = None, figsize: tuple[float, float] = (6, 6)) -> Any:
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    _, ax = plt.subplots(figsize=figsize)
    return ax


def _as_multi(problem: Problem | MultiProblem, trajectories: Any) -> tuple[MultiProblem | Problem, np.ndarray]:
    P = np.asarray(trajectories, dtype=float)
    if P.ndim == 2:
        P = P[None]
    return problem, P


def _robots(problem: Problem | MultiProblem) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    if isinstance(problem, MultiProblem):
        return [(r.start, r.goal) for r in problem.robots]
    return [(problem.start, problem.goal)]


def position_at(P: np.ndarray, t: float) -> np.ndarray:
    """Position on the polyline ``P`` (one waypoint per time step) at time ``t``, linearly interpolated."""
    s = np.arange(len(P))
    return np.array([np.interp(t, s, P[:, 0]), np.interp(t, s, P[:, 1])])


def plot_obstacles_over_time(problem: Problem | MultiProblem, ax: Any = None, *, times: Sequence[float] | None = None,
                             label_times: bool = True) -> Any:
    """Each obstacle at each time in ``times`` (default: every waypoint time).

    A static obstacle is drawn once; a moving one as a series of circles whose outline
    colour encodes time (the colormap of :data:`TIME_CMAP`) and whose fill fades in.
    """
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    ax = _axes(ax)
    T = problem.steps
    times = np.arange(T + 1, dtype=float) if times is None else np.asarray(times, dtype=float)
    cmap = plt.get_cmap(TIME_CMAP)
    m = problem.collision.margin
    for i, o in enumerate(problem.obstacles):
        if not o.moving:
            ax.add_patch(Circle(o.center, o.radius, facecolor="0.55", alpha=0.45, edgecolor="0.3", lw=1.0,
                                label="obstacle" if i == 0 else None))
            if m > 0:
                ax.add_patch(Circle(o.center, o.radius + m, fill=False, ls="--", edgecolor="0.3", lw=0.8))
            continue
        for t in times:
            c = o.center_at(t)
            col = cmap(t / max(T, 1))
            ax.add_patch(Circle(c, o.radius, facecolor="0.5", alpha=0.05 + 0.12 * t / max(T, 1), edgecolor="none"))
            ax.add_patch(Circle(c, o.radius, fill=False, edgecolor=col, lw=1.2, alpha=0.9,
                                label="moving obstacle at t = 0..T" if (i == 0 and t == times[0]) else None))
            if label_times:
                ax.text(c[0], c[1], f"t={t:g}", ha="center", va="center", fontsize=7, color="0.1",
                        bbox={"boxstyle": "round,pad=0.15", "fc": col, "ec": "none", "alpha": 0.55})
        end = o.center_at(times[-1])
        start = o.center_at(times[0])
        ax.annotate("", xy=end, xytext=start, arrowprops={"arrowstyle": "->", "color": "0.35", "lw": 1.0, "ls": "--"})
    ax.set_aspect("equal", adjustable="datalim")
    return ax


def plot_plan(
    problem: Problem | MultiProblem,
    trajectories: Any,
    ax: Any = None,
    *,
    title: str | None = None,
    labels: Sequence[str] | None = None,
    show_separation: bool = True,
    time_colored_waypoints: bool = True,
    linestyle: str = "-",
    legend: str = "below",
) -> Any:
    """Robots' paths (one colour each) over the obstacles drawn at every waypoint time.

    Waypoint markers are filled with the time colour, so a robot's position at time
    ``t`` can be matched with the obstacle outline of the same colour.  With several
    robots, discs of diameter ``separation`` mark the closest approach of the closest pair.
    ``legend``: ``'below'`` (outside the axes, never hiding a start or goal), ``'inside'``
    or ``'none'`` (e.g. for one figure-level legend, see :func:`figure_legend`).
    """
    import matplotlib.pyplot as plt

    ax = _axes(ax)
    problem, P = _as_multi(problem, trajectories)
    plot_obstacles_over_time(problem, ax)
    cmap = plt.get_cmap(TIME_CMAP)
    for r, p in enumerate(P):
        lab = labels[r] if labels is not None else (f"robot {r}" if len(P) > 1 else "robot")
        # coinciding paths (e.g. a swap planned one robot at a time) stay visible: widths and dashes differ
        ls = linestyle if len(P) == 1 else ROBOT_STYLES[r % len(ROBOT_STYLES)]
        _robot_path(ax, p, r, lab, ls, cmap if time_colored_waypoints else None, problem.steps)
    if show_separation and isinstance(problem, MultiProblem) and len(P) > 1:
        _closest_approach(ax, problem, P)
    ax.plot([], [], "s", color="0.4", mec="k", label="start")
    ax.plot([], [], "*", color="0.4", mec="k", ms=11, label="goal")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    if title:
        ax.set_title(title, fontsize=10)
    if legend == "below":
        ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.11), ncol=3, framealpha=0.9)
    elif legend == "inside":
        ax.legend(fontsize=8, loc="best", framealpha=0.9)
    return ax


def _robot_path(ax: Any, p: np.ndarray, r: int, label: str, ls: str, cmap: Any, T: int) -> None:
    """One robot's path, its waypoints (time-coloured with ``cmap``, else plain), start and goal."""
    col = ROBOT_COLORS[r % len(ROBOT_COLORS)]
    ax.plot(p[:, 0], p[:, 1], ls=ls, color=col, lw=max(3.4 - 0.9 * r, 1.2), label=label, zorder=3)
    if cmap is not None:
        ax.scatter(p[:, 0], p[:, 1], c=np.arange(T + 1), cmap=cmap, vmin=0, vmax=T, s=34,
                   edgecolors=col, linewidths=1.2, zorder=4)
    else:
        ax.plot(p[:, 0], p[:, 1], "o", color=col, ms=4, zorder=4)
    ax.plot(*p[0], marker="s", color=col, ms=9, mec="k", ls="none", zorder=5)
    ax.plot(*p[-1], marker="*", color=col, ms=14, mec="k", ls="none", zorder=5)


def _closest_approach(ax: Any, problem: MultiProblem, P: np.ndarray) -> None:
    """Discs of diameter ``separation`` around the closest pair at its exact closest approach."""
    from matplotlib.patches import Circle

    pdist = pair_distances(problem, P)
    a, b, t = pdist["closest_pair"]
    d = problem.separation
    for k in (a, b):
        q = position_at(P[k], t)
        ax.add_patch(Circle(q, d / 2, fill=False, ls=":", lw=1.4, edgecolor=ROBOT_COLORS[k % len(ROBOT_COLORS)], zorder=6))
    qa, qb = position_at(P[a], t), position_at(P[b], t)
    ax.plot([qa[0], qb[0]], [qa[1], qb[1]], "k-", lw=0.8, zorder=6)
    ax.plot([], [], "o", mfc="none", mec="0.3", ms=9, ls="none",
            label=f"closest approach (exact): robots {a}-{b}, {pdist['min_pair_distance_continuous']:.2f} m "
                  f"at t = {t:.2f}; discs of diameter d = {d:g} m")


def figure_legend(fig: Any, ax: Any, ncol: int = 6) -> None:
    """One legend for the whole figure from ``ax``'s artists, without the per-panel closest-approach entry."""
    handles, labels = ax.get_legend_handles_labels()
    keep = [(h, lab) for h, lab in zip(handles, labels) if not lab.startswith("closest approach")]
    fig.legend([h for h, _ in keep], [lab for _, lab in keep], loc="lower center", ncol=ncol, fontsize=9,
               framealpha=0.9)


def add_time_colorbar(ax: Any, T: int) -> Any:
    """Colourbar for the time colour of waypoints and obstacle outlines."""
    import matplotlib.pyplot as plt
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    sm = ScalarMappable(norm=Normalize(0, T), cmap=plt.get_cmap(TIME_CMAP))
    cb = ax.figure.colorbar(sm, ax=ax, fraction=0.04, pad=0.02)
    cb.set_label("time step t")
    return cb


def plot_distances(problem: Problem | MultiProblem, trajectories: Any, ax: Any = None, *, samples: int = 40) -> Any:
    """Clearance to each obstacle (minus radius + margin) and each pair's distance minus the
    separation, against time (dense in time; checked times marked)."""
    ax = _axes(ax, (7, 3.5))
    problem, P = _as_multi(problem, trajectories)
    T = problem.steps
    tt = np.linspace(0, T, samples * T + 1)
    pos = np.array([[position_at(p, t) for t in tt] for p in P])  # (R, K, 2)
    m = problem.collision.margin
    for r in range(len(P)):
        for j, o in enumerate(problem.obstacles):
            d = np.linalg.norm(pos[r] - o.center_at(tt), axis=1) - o.radius - m
            ax.plot(tt, d, color=ROBOT_COLORS[r % len(ROBOT_COLORS)], lw=1.4,
                    label=f"robot {r} to obstacle {j}" if len(P) > 1 else f"clearance to obstacle {j}")
    if isinstance(problem, MultiProblem):
        for a in range(len(P)):
            for b in range(a + 1, len(P)):
                d = np.linalg.norm(pos[a] - pos[b], axis=1) - problem.separation
                ax.plot(tt, d, "--", lw=1.4, color="0.2" if len(P) == 2 else None, label=f"pair {a}-{b} distance - d")
    ax.axhline(0, color="tab:red", lw=1.0)
    for t in range(T + 1):
        ax.axvline(t, color="0.85", lw=0.6, zorder=0)
    ax.set_xlabel("time step t")
    ax.set_ylabel("distance above the limit [m]")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    return ax


def plot_frame(problem: Problem | MultiProblem, trajectories: Any, t: float, ax: Any = None) -> Any:
    """Snapshot at time ``t``: trails so far, robots as discs of diameter ``separation``
    (or markers), obstacles where they are at ``t``."""
    from matplotlib.patches import Circle

    ax = _axes(ax)
    problem, P = _as_multi(problem, trajectories)
    m = problem.collision.margin
    for i, o in enumerate(problem.obstacles):
        c = o.center_at(t)
        ax.add_patch(Circle(c, o.radius, facecolor="0.5", alpha=0.5, edgecolor="0.25",
                            label="obstacle (at time t)" if i == 0 else None))
        if m > 0:
            ax.add_patch(Circle(c, o.radius + m, fill=False, ls="--", edgecolor="0.25", lw=0.8,
                                label=f"margin {m:g} m" if i == 0 else None))
    d = problem.separation if isinstance(problem, MultiProblem) else 0.3
    for r, p in enumerate(P):
        col = ROBOT_COLORS[r % len(ROBOT_COLORS)]
        k = int(np.floor(t))
        trail = np.vstack([p[: k + 1], position_at(p, t)[None]])
        ax.plot(p[:, 0], p[:, 1], ":", color=col, lw=0.8, alpha=0.5)
        ax.plot(trail[:, 0], trail[:, 1], "-", color=col, lw=2)
        ax.add_patch(Circle(position_at(p, t), d / 2, facecolor=col, alpha=0.8, edgecolor="k", lw=0.8,
                            label=f"robot {r + 1}" if len(P) > 1 else "robot"))
        ax.plot(*p[-1], marker="*", color=col, ms=12, mec="k", ls="none", label="goal" if r == 0 else None)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"t = {t:.2f} (time steps)", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", framealpha=0.8)
    return ax


def animate(problem: Problem | MultiProblem, trajectories: Any, path: str, *, frames_per_step: int = 5,
            fps: int = 10, dpi: int = 80) -> str:
    """Write a GIF of the plan (matplotlib ``PillowWriter``); returns ``path``."""
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    problem, P = _as_multi(problem, trajectories)
    T = problem.steps
    pts = np.concatenate([P.reshape(-1, 2)] + [
        np.vstack([o.center_at(0.0), o.center_at(float(T))]) for o in problem.obstacles])
    rad = max([o.radius + problem.collision.margin for o in problem.obstacles] + [1.0])
    lo, hi = pts.min(axis=0) - rad - 0.5, pts.max(axis=0) + rad + 0.5
    fig, ax = plt.subplots(figsize=(5, 5))
    times = np.linspace(0.0, T, T * frames_per_step + 1)

    def draw(i: int) -> list:
        ax.clear()
        plot_frame(problem, P, float(times[i]), ax)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        return []

    anim = FuncAnimation(fig, draw, frames=len(times), blit=False)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    anim.save(path, writer=PillowWriter(fps=fps), dpi=dpi)
    plt.close(fig)
    return path


def save_plot(result: Any, path: str) -> list[str]:
    """Plan and distance panels of a multi-robot result; ``path`` with .png/.svg (or a stem: both)."""
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(13, 5.5), gridspec_kw={"width_ratios": [1.1, 1]})
    plot_plan(result.problem, result.trajectories, a1,
              title=f"{result.method}: {result.status.value}, J = {result.objective:.4f}")
    add_time_colorbar(a1, result.problem.steps)
    plot_distances(result.problem, result.trajectories, a2)
    try:
        out = save(fig, path)
    finally:
        plt.close(fig)
    return out
