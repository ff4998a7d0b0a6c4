"""Plots: every function takes an optional ``ax`` and returns it.

Use a non-interactive backend off-screen (``MPLBACKEND=Agg``); :func:`save`
writes the file named (``fig.png``) or, for a stem without suffix, PNG and SVG side by side.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from scp_planner.model.problem import Problem
from scp_planner.nlp.program import NLP
from scp_planner.verify.history import kkt_per_iterate
from scp_planner.verify.metrics import checked_points


def _axes(ax: Any = None, figsize: tuple[float, float] = (6, 6)) -> Any:
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    _, ax = plt.subplots(figsize=figsize)
    return ax


def plot_obstacles(problem: Problem, ax: Any = None, *, t: float = 0.0, color: str = "0.35") -> Any:
    """Obstacles to scale at time ``t`` (filled nominal circle, dashed margin ring;
    moving obstacles: see :func:`plot_moving_obstacles`)."""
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


def plot_moving_obstacles(problem: Problem, ax: Any = None, *, color: str = "0.35") -> Any:
    """Moving obstacles: faint outlines of the inflated circle at every waypoint time
    ``t = 0..T`` and the track of the centre (the robot's waypoint ``t`` must clear
    the outline ``t``)."""
    from matplotlib.patches import Circle

    ax = _axes(ax)
    ts = np.arange(problem.steps + 1, dtype=float)
    m = problem.collision.margin
    first = True
    for o in problem.obstacles:
        if not o.moving:
            continue
        cs = o.center_at(ts)
        ax.plot(cs[:, 0], cs[:, 1], ":", color=color, lw=1.0, marker=".", ms=3,
                label="obstacle centre track (t = 0..T)" if first else None)
        for t, c in zip(ts[1:], cs[1:]):
            ax.add_patch(Circle(c, o.radius + m, fill=False, edgecolor=color, lw=0.6, alpha=0.35,
                                label="obstacle at waypoint time t" if first else None))
            ax.annotate(f"{t:g}", c, fontsize=6, color=color, ha="center", va="center")
            first = False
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
    show_endpoints: bool = True,
) -> Any:
    """Trajectory with obstacles to scale, equal axes, start/goal and the checked points.

    ``trajectory=None`` draws only the scene.  When overlaying several
    trajectories pass ``show_obstacles=False, show_endpoints=False`` after the first.
    """
    ax = _axes(ax)
    if show_obstacles:
        plot_obstacles(problem, ax)
        if any(o.moving for o in problem.obstacles):
            plot_moving_obstacles(problem, ax)
    if trajectory is not None:
        P = np.asarray(trajectory, dtype=float)
        (line,) = ax.plot(P[:, 0], P[:, 1], linestyle=linestyle, marker=marker, ms=4, lw=1.6, color=color, label=label)
        if show_obstacles and any(o.moving for o in problem.obstacles):  # match waypoint t to obstacle t
            for t, p in enumerate(P[1:-1], start=1):
                ax.annotate(str(t), p, xytext=(4, -8), textcoords="offset points", fontsize=7, color=line.get_color())
        if show_checked and problem.collision.mode == "sampled" and problem.obstacles:
            pts, _ = checked_points(problem, P)
            ax.plot(pts[:, 0], pts[:, 1], ".", ms=2.5, color=line.get_color(), alpha=0.7,
                    label="checked points")
    if show_endpoints:
        ax.plot(*problem.start, marker="s", color="tab:green", ms=8, ls="none", label="start")
        ax.plot(*problem.goal, marker="*", color="tab:red", ms=12, ls="none", label="goal")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    if title:
        ax.set_title(title)
    dedupe_legend(ax)
    return ax


def result_title(result: Any, *, detail: str = "") -> str:
    """What was solved, for a plot title: method, local or global search, status and objective; a global
    result adds its homotopy class, the certified lower bound on the objective and the gap to it.

    ``detail`` is appended to the first line (e.g. the path length)."""
    info = result.info or {}
    status = result.status.value
    finite = result.objective is not None and math.isfinite(result.objective)
    J = f", J = {result.objective:.6g}" if finite and status != "infeasible" else ""
    if not info.get("global_search"):
        return f"{result.method}, local search: {status}{J}{detail}"
    cls = info.get("homotopy_class")
    head = f"{result.method}, global search{f' (class {cls})' if cls else ''}: {status}{J}{detail}"
    lb, gap = info.get("lower_bound"), info.get("gap")
    if lb is None:
        return head
    if not math.isfinite(lb):
        return f"{head}\ncertified lower bound +inf (no feasible path)"
    gap_s = f"gap {gap:.3%}" if gap is not None else "gap n/a (no certified KKT point)"
    return f"{head}\ncertified lower bound J >= {lb:.6g}, {gap_s}"


_AUTO = object()


def plot_result(result: Any, ax: Any = None, *, title: Any = _AUTO, **kw: Any) -> Any:
    """:func:`plot_trajectory` of a :class:`~scp_planner.verify.result.Result`.

    ``title`` defaults to :func:`result_title` on a new figure (``ax=None``) and to none on given axes (an
    overlay of several results titles itself); pass a string, or None for no title."""
    label = kw.pop("label", f"{result.method} ({result.status.value}, J={result.objective:.4f})")
    if title is _AUTO:
        title = result_title(result) if ax is None else None
    return plot_trajectory(result.problem, result.trajectory, ax, label=label, title=title, **kw)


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


def plot_convergence(result: Any, ax: Any = None, *, kkt: bool = True,
                     keys: Sequence[str] = ("merit", "max_violation", "trust_radius")) -> Any:
    """Convergence history of a result on log axes.

    Plots ``keys`` of ``result.history`` per iteration (``merit`` as merit minus
    its final value) and, with ``kkt`` and stored iterates (SCP with
    ``store_iterates=True``), the KKT stationarity of each iterate with estimated
    multipliers.  Zero or missing values are left out (log axes).
    """
    ax = _axes(ax, (7, 4))
    hist = result.history or []
    present = [k for k in keys if any(h.get(k) is not None for h in hist)]
    if hist and present:
        plot_history(hist, ax, keys=present)
    if kkt and hist and all("iterate" in h for h in hist):
        st = np.array([r.stationarity for r in kkt_per_iterate(result)])
        it = np.array([h["iteration"] for h in hist])
        ax.semilogy(it, np.where(st > 0, st, np.nan), marker="s", ms=3, label="KKT stationarity (est.)")
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("iteration")
    ax.set_ylabel("value (log scale; zeros not drawn)")
    info = result.info or {}
    search = (f"global search (the best class's run{', ' + info['homotopy_class'] if info.get('homotopy_class') else ''})"
              if info.get("global_search") else "local search")
    n = result.iterations
    ax.set_title(f"{result.method}, {search}: {result.status.value} after {n} iteration{'' if n == 1 else 's'}",
                 fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    return ax


def plot_tradeoff(
    df: Any,
    x: str,
    y: str,
    ax: Any = None,
    *,
    hue: str | None = None,
    label: str | None = None,
    marker: str = "o",
    logx: bool = False,
    logy: bool = False,
) -> Any:
    """Trade-off curve ``y`` against ``x`` from a sweep table (one line per ``hue`` value).

    Rows that did not converge (``success`` False) are marked by a dotted red
    vertical line at their ``x``, labelled by their status (their ``y`` is not a result and is not drawn).
    """
    ax = _axes(ax, (6, 4))
    for col in (x, y) + ((hue,) if hue else ()):
        if col not in df.columns:
            raise ValueError(f"{col}: not a column of the table (columns: {', '.join(map(str, df.columns))})")
    groups = [(None, df)] if hue is None else list(df.groupby(hue, sort=True))
    ok_col = df["success"] if "success" in df.columns else None
    for key, g in groups:
        g = g.sort_values(x)
        good = g[g["success"].astype(bool)] if ok_col is not None else g
        lab = label if hue is None else f"{hue}={key}"
        ax.plot(good[x], good[y], marker=marker, ms=4, lw=1.4, label=lab)
        if ok_col is not None:
            bad = g[~g["success"].astype(bool)]
            statuses = bad["status"] if "status" in bad.columns else ["not converged"] * len(bad)
            for xv, status in zip(bad[x], statuses):
                ax.axvline(xv, color="tab:red", ls=":", lw=1.2, alpha=0.8, label=f"{status} (no result shown)")
    if logx:
        ax.set_xscale("log")
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.grid(True, which="both", alpha=0.3)
    dedupe_legend(ax)
    return ax


def plot_halfplanes(problem: Problem, trajectory: np.ndarray, ax: Any = None, *, color: str = "tab:orange",
                    active_color: str = "tab:red", near: float | None = None, length: float | None = None,
                    active_tol: float = 1e-6) -> Any:
    """The keep-out constraints linearized at ``trajectory``, as the SCP subproblem sees them.

    Each keep-out row ``R - ||p - c|| <= 0`` becomes the half-plane
    ``n . (p - c) >= R`` with ``n`` the unit vector from the centre to the checked
    point: its boundary is the tangent to the inflated circle at ``c + R n``
    (drawn as a short line, joined by a dotted line to its checked point; the
    forbidden side holds the centre).  Rows whose
    checked point is on its boundary (gap <= ``active_tol``) are drawn in
    ``active_color``; rows within ``near`` (default ``0.3 R``) in ``color``; the
    remaining rows are left out to keep the picture readable.
    """
    ax = _axes(ax)
    nlp = NLP(problem)
    if nlp.checks.size == 0:
        return ax
    z = problem.pack(trajectory)
    geo = nlp.check_points(z)
    R = nlp.checks.R
    n, c = geo["n"], geo["c"]
    gap = geo["dist"] - R
    for k in range(nlp.checks.size):
        lim = 0.3 * R[k] if near is None else near
        if gap[k] > lim:
            continue
        L = length if length is not None else 0.6 * R[k]
        q = c[k] + R[k] * n[k]
        u = np.array([-n[k, 1], n[k, 0]])
        seg = np.stack([q - L * u, q + L * u])
        active = abs(gap[k]) <= active_tol
        col = active_color if active else color
        ax.plot([geo["p"][k, 0], q[0]], [geo["p"][k, 1], q[1]], ":", color=col, lw=0.8, alpha=0.8)
        ax.plot(seg[:, 0], seg[:, 1], color=col, lw=1.8 if active else 1.3, alpha=0.95 if active else 0.8,
                label="linearized keep-out, active" if active else "linearized keep-out, near")
    ax.set_aspect("equal", adjustable="datalim")
    return ax


def legend(ax: Any, *, outside: bool = False, fontsize: float = 8) -> Any:
    """One legend entry per label (overlaid plots repeat 'start', 'obstacle', ...);
    ``outside`` puts it right of the axes.  Returns ``ax``."""
    handles, labels = ax.get_legend_handles_labels()
    seen: dict[str, Any] = {}
    for handle, text in zip(handles, labels):
        if text and not text.startswith("_") and text not in seen:
            seen[text] = handle
    if seen:
        kw = {"loc": "upper left", "bbox_to_anchor": (1.02, 1.0)} if outside else {"loc": "best"}
        ax.legend(seen.values(), seen.keys(), fontsize=fontsize, **kw)
    return ax


def dedupe_legend(ax: Any) -> None:
    legend(ax)


def save(fig: Any, path: str | os.PathLike, formats: Sequence[str] | None = None, dpi: int = 150) -> list[str]:
    """Save ``fig``; returns the paths written.

    ``path`` with an image suffix (``.png``, ``.svg``, ``.pdf``, ... any format matplotlib writes) writes
    exactly that file, as ``fig.savefig`` does; a stem without suffix writes ``stem.png`` and ``stem.svg``
    (or one file per entry of ``formats``, which only a stem takes).

    Raises
    ------
    ValueError
        An unknown suffix (``run.v2`` is read as one: name the format, ``run.v2.png``), an unknown entry of
        ``formats``, or ``formats`` with a path that has a suffix.
    """
    path = os.fspath(path)
    known = set(fig.canvas.get_supported_filetypes())
    ext = os.path.splitext(path)[1].lower()
    if ext:
        if ext[1:] not in known:
            raise ValueError(f"save: path {path!r}: unknown image suffix {ext!r} "
                             f"(known: {', '.join('.' + k for k in sorted(known))}; a stem without suffix "
                             "writes .png and .svg)")
        if formats is not None:
            raise ValueError(f"save: path {path!r} has a suffix; formats={tuple(formats)!r} is for a stem only")
        paths = [path]
    else:
        fmts = ("png", "svg") if formats is None else tuple(formats)
        bad = [f for f in fmts if str(f).lower().lstrip(".") not in known]
        if bad or not fmts:
            raise ValueError(f"save: formats {fmts!r}: unknown or empty (known: {', '.join(sorted(known))})")
        paths = [f"{path}.{str(f).lower().lstrip('.')}" for f in fmts]
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    for p in paths:
        fig.savefig(p, dpi=dpi, bbox_inches="tight")
    return paths
