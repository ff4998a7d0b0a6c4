"""Plots: every function takes an optional ``ax`` and returns it.

Use a non-interactive backend off-screen (``MPLBACKEND=Agg``); :func:`save`
writes PNG and SVG side by side.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from .metrics import checked_points
from .problem import Problem


def _axes(ax: Any = None, figsize: tuple[float, float] = (6, 6)) -> Any:
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    _, ax = plt.subplots(figsize=figsize)
    return ax


def plot_obstacles(problem: Problem, ax: Any = None, *, t: float = 0.0, color: str = "0.35") -> Any:
    """Obstacles to scale at time ``t`` (filled nominal circle, dashed margin ring)."""
    from matplotlib.patches import Circle

    ax = _axes(ax)
    m = problem.collision.margin
    for i, o in enumerate(problem.obstacles):
        c = o.center_at(t)
        ax.add_patch(Circle(c, o.radius, facecolor=color, alpha=0.35, edgecolor=color, lw=1.0,
                            label="obstacle" if i == 0 else None))
        if m > 0:
            ax.add_patch(Circle(c, o.radius + m, fill=False, ls="--", edgecolor=color, lw=0.8,
                                label=f"margin {m:g} m" if i == 0 else None))
    ax.set_aspect("equal", adjustable="datalim")
    return ax


def plot_trajectory(
    problem: Problem,
    trajectory: np.ndarray | None = None,
    ax: Any = None,
    *,
    label: str | None = None,
    color: str | None = None,
    show_obstacles: bool = True,
    show_checked: bool = True,
    marker: str = "o",
    linestyle: str = "-",
    title: str | None = None,
) -> Any:
    """Trajectory with obstacles to scale, equal axes, start/goal and the checked points."""
    ax = _axes(ax)
    if show_obstacles:
        plot_obstacles(problem, ax)
    if trajectory is not None:
        P = np.asarray(trajectory, dtype=float)
        (line,) = ax.plot(P[:, 0], P[:, 1], linestyle=linestyle, marker=marker, ms=4, lw=1.6, color=color, label=label)
        if show_checked and problem.collision.mode == "sampled" and problem.obstacles:
            pts, _ = checked_points(problem, P)
            ax.plot(pts[:, 0], pts[:, 1], ".", ms=2.5, color=line.get_color(), alpha=0.7,
                    label=f"checked points ({label})" if label else "checked points")
    ax.plot(*problem.start, marker="s", color="tab:green", ms=8, ls="none", label="start")
    ax.plot(*problem.goal, marker="*", color="tab:red", ms=12, ls="none", label="goal")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    if title:
        ax.set_title(title)
    _dedupe_legend(ax)
    return ax


def plot_result(result: Any, ax: Any = None, **kw: Any) -> Any:
    """:func:`plot_trajectory` of a :class:`~scp_planner.result.Result`."""
    label = kw.pop("label", f"{result.method} ({result.status.value}, J={result.objective:.4f})")
    return plot_trajectory(result.problem, result.trajectory, ax, label=label, **kw)


def plot_history(history: Sequence[dict], ax: Any = None, *, keys: Sequence[str] = ("merit", "max_violation", "trust_radius")) -> Any:
    """Convergence history on log axes (merit minus its final value, violation, trust radius)."""
    ax = _axes(ax, (7, 4))
    it = np.array([h["iteration"] for h in history])
    for key in keys:
        vals = np.array([np.nan if h.get(key) is None else float(h[key]) for h in history])
        if key in ("merit", "objective") and vals.size:
            vals = vals - np.nanmin(vals)
            key = f"{key} - final"
        vals = np.where(vals > 0, vals, np.nan)
        ax.semilogy(it, vals, marker="o", ms=3, label=key)
    ax.set_xlabel("iteration")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return ax


def _dedupe_legend(ax: Any) -> None:
    handles, labels = ax.get_legend_handles_labels()
    seen: dict[str, Any] = {}
    for handle, text in zip(handles, labels):
        if text and not text.startswith("_") and text not in seen:
            seen[text] = handle
    if seen:
        ax.legend(seen.values(), seen.keys(), fontsize=8, loc="best")


def save(fig: Any, path_stem: str, formats: Sequence[str] = ("png", "svg"), dpi: int = 150) -> list[str]:
    """Save ``fig`` as ``path_stem.png`` and ``path_stem.svg``; returns the paths."""
    os.makedirs(os.path.dirname(os.path.abspath(path_stem)), exist_ok=True)
    out = []
    for f in formats:
        p = f"{path_stem}.{f}"
        fig.savefig(p, dpi=dpi, bbox_inches="tight")
        out.append(p)
    return out
