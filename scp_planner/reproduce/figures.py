"""The paper's five figures, redrawn from the computed results (SCP and SLSQP).

Obstacles are drawn to scale on equal axes with the margin ring and the checked
points (:mod:`scp_planner.viz.plotting`).  A result that did not converge is never
drawn as a solution: its last iterate is dotted grey and labelled with its status.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from scp_planner.reproduce.context import Context
from scp_planner.reproduce.tables import Table
from scp_planner.verify.result import Result, Status
from scp_planner.viz import plotting

STYLE = {
    "scp": {"color": "tab:blue", "linestyle": "-", "marker": "o"},
    "slsqp": {"color": "tab:orange", "linestyle": "--", "marker": "x"},
}
PAPER_STYLE = {"marker": "s", "mfc": "none", "color": "k", "ls": ":", "label": "paper"}


def _plt() -> Any:
    import matplotlib

    if os.environ.get("MPLBACKEND") is None:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def draw_result(res: Result, ax: Any, method: str, *, show_obstacles: bool, label: str | None = None) -> None:
    """A converged result in its method's style; anything else as a dotted grey iterate."""
    if res.status == Status.CONVERGED:
        st = STYLE[method]
        plotting.plot_trajectory(res.problem, res.trajectory, ax, label=label or method.upper(),
                                 show_obstacles=show_obstacles, **st)
    elif "certificate" in res.info:
        plotting.plot_trajectory(res.problem, None, ax, show_obstacles=show_obstacles)
        ax.text(0.02, 0.02 if method == "scp" else 0.09, f"{method.upper()}: {res.status.value} (certified)",
                transform=ax.transAxes, fontsize=7, color="tab:red")
    else:
        plotting.plot_trajectory(res.problem, res.trajectory, ax, label=f"{method.upper()} last iterate ({res.status.value})",
                                 show_obstacles=show_obstacles, show_checked=False, color="0.15", linestyle=":",
                                 marker=".")


def pair(ax: Any, scp: Result, slsqp: Result) -> None:
    """SCP and SLSQP results of one problem on one axes."""
    draw_result(scp, ax, "scp", show_obstacles=True)
    draw_result(slsqp, ax, "slsqp", show_obstacles=False)


def tidy(ax: Any, xlim: tuple[float, float], ylim: tuple[float, float], *, legend: bool = True) -> None:
    """Fixed limits on equal axes (the box adjusts, not the limits) and a legend below the plot."""
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal", adjustable="box")
    leg = ax.get_legend()
    if leg is not None:
        leg.remove()
    if legend:
        handles, labels = ax.get_legend_handles_labels()
        seen: dict[str, Any] = {}
        for h, lab in zip(handles, labels):
            if lab and not lab.startswith("_") and lab not in seen:
                seen[lab] = h
        ax.legend(seen.values(), seen.keys(), fontsize=6.5, loc="upper center", bbox_to_anchor=(0.5, -0.13),
                  ncol=2, frameon=False)


def _metric(res: Result, key: str) -> float:
    return res.metrics[key] if res.status == Status.CONVERGED else np.nan


def _metric_panel(ax: Any, table: Table, xs: list, key: str, paper_key: str | None, ylabel: str,
                  logx: bool = False) -> None:
    for method, st in STYLE.items():
        ys = [_metric(table.result(x, method), key) for x in xs]
        ax.plot(xs, ys, marker=st["marker"], ls=st["linestyle"], color=st["color"], label=method.upper())
    if paper_key:
        rows = {c.value: c.paper for c, m, _ in table.results if m == "scp"}
        pys = [float(rows[x][paper_key]) if paper_key in rows[x] else np.nan for x in xs]
        ax.plot(xs, pys, **PAPER_STYLE)
    if logx:
        ax.set_xscale("log")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)


def fig1_trajectories_beta(ctx: Context, t1: Table, out: str) -> list[str]:
    plt = _plt()
    fam = ctx.analysis.get("equal_cost_family", {})
    fig, axes = plt.subplots(1, 4, figsize=(20, 6.4), layout="constrained")
    cases = [c for c, m, _ in t1.results if m == "scp"]
    for ax, case in zip(axes, cases):
        b = case.value
        scp, sl = t1.result(b, "scp"), t1.result(b, "slsqp")
        f = fam.get(str(b))
        if f:
            for k, P in enumerate(f["endpoints"]):
                P = np.asarray(P)
                ax.plot(P[:, 0], P[:, 1], color="tab:purple", lw=0.9, alpha=0.7, ls=("-.", ":")[k],
                        label=f"same cost, rotated {f['theta_range_deg'][k]:+.0f} deg")
        pair(ax, scp, sl)
        ax.set_title(f"beta = {b:g}\npath: SCP {_metric(scp, 'path_length'):.3f} m, "
                     f"SLSQP {_metric(sl, 'path_length'):.3f} m, paper {case.paper['path_length']} m", fontsize=9)
        tidy(ax, (-0.5, 10.5), (-0.5, 10.5))
    ax = axes[3]
    c0 = cases[0]
    pair(ax, t1.result(c0.value, "scp"), t1.result(c0.value, "slsqp"))
    clr = t1.result(c0.value, "scp").metrics["min_clearance_continuous"]
    ax.set_title(f"zoom, beta = {c0.value:g}: waypoints on the circle,\nsegments cut {-100 * clr:.1f} cm into it",
                 fontsize=9)
    tidy(ax, (5.4, 7.4), (2.6, 4.6))
    fig.suptitle("Figure 1 -- trajectories across beta (preset table1: waypoints checked, no margin)")
    return _save(fig, out, "fig1_trajectories_beta")


def fig2_metrics_beta(ctx: Context, t1: Table, out: str) -> list[str]:
    plt = _plt()
    xs = [c.value for c, m, _ in t1.results if m == "scp"]
    fam = ctx.analysis.get("equal_cost_family", {})
    fig, axes = plt.subplots(1, 4, figsize=(20, 4.4))
    for ax, (key, pk, lab) in zip(axes[:3], (("path_length", "path_length", "path length [m]"),
                                         ("peak_acceleration", "peak_acceleration", "peak acceleration [m/step^2]"),
                                         ("max_speed", "max_speed", "max speed [m/step]"))):
        _metric_panel(ax, t1, xs, key, pk, lab, logx=True)
        if key in ("path_length", "max_speed") and fam:
            lo = [fam[str(x)][key][0] for x in xs]
            hi = [fam[str(x)][key][1] for x in xs]
            ax.fill_between(xs, lo, hi, color="tab:purple", alpha=0.15, label="equal-cost range")
            ax.legend(fontsize=7)
        ax.set_xlabel("beta")
    ax = axes[3]
    for method, st in STYLE.items():
        ys = []
        for x in xs:
            r = t1.result(x, method)
            rep = r.kkt_estimate if method == "slsqp" else r.kkt
            ys.append(rep.stationarity if r.status == Status.CONVERGED and rep is not None else np.nan)
        ax.plot(xs, ys, marker=st["marker"], ls=st["linestyle"], color=st["color"], label=method.upper())
    rows = {c.value: c.paper for c, m, _ in t1.results if m == "scp"}
    ax.plot(xs, [float(rows[x]["kkt_residual"]) for x in xs], **PAPER_STYLE)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("beta")
    ax.set_ylabel("KKT stationarity  max |grad L|")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.suptitle("Figure 2 -- metrics across beta (preset table1); shaded: values taken by equally optimal rotations")
    fig.tight_layout()
    return _save(fig, out, "fig2_metrics_beta")


def fig3_steps(ctx: Context, t2: Table, out: str) -> list[str]:
    plt = _plt()
    xs = [c.value for c, m, _ in t2.results if m == "scp"]
    fig = plt.figure(figsize=(18, 9.5), layout="constrained")
    gs = fig.add_gridspec(3, 20, height_ratios=[1.25, 0.12, 1])
    top = [fig.add_subplot(gs[0, 4 * k:4 * k + 4]) for k in range(len(xs))]
    for ax, T in zip(top, xs):
        scp, sl = t2.result(T, "scp"), t2.result(T, "slsqp")
        pair(ax, scp, sl)
        ax.set_title(f"T = {T}\nSCP {scp.status.value}, SLSQP {sl.status.value}", fontsize=8)
        tidy(ax, (2.0, 8.0), (2.0, 8.0), legend=False)
    seen: dict[str, Any] = {}
    for ax in top:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab and not lab.startswith("_") and lab not in seen and lab not in ("start", "goal"):
                seen[lab] = h
    lax = fig.add_subplot(gs[1, :])
    lax.axis("off")
    lax.legend(seen.values(), seen.keys(), loc="center", ncol=7, fontsize=7, frameon=False)
    bot = [fig.add_subplot(gs[2, 5 * k:5 * k + 5]) for k in range(4)]
    _metric_panel(bot[0], t2, xs, "path_length", "path_length", "path length [m]")
    _metric_panel(bot[1], t2, xs, "peak_acceleration", "peak_acceleration", "peak acceleration")
    _metric_panel(bot[2], t2, xs, "max_speed", "max_speed", "max speed [m/step]")
    bot[2].axhline(t2.results[0][0].problem.v_max, color="tab:red", lw=0.8, ls="--", label="v_max")
    bot[2].legend(fontsize=7)
    _metric_panel(bot[3], t2, xs, "min_clearance_waypoints", "min_clearance", "clearance at waypoints [m]")
    for ax in bot:
        ax.set_xlabel("T (steps)")
    fig.suptitle("Figure 3 -- discretization study (preset tables2-5, zoom on the obstacle); "
                    "non-converged results are not plotted as points")
    return _save(fig, out, "fig3_steps")


def fig4_scenarios(ctx: Context, t3: Table, out: str) -> list[str]:
    plt = _plt()
    names = list(dict.fromkeys(c.value for c, _, _ in t3.results))
    fig, axes = plt.subplots(1, len(names), figsize=(5 * len(names), 6.4), layout="constrained")
    for ax, name in zip(axes, names):
        scp, sl = t3.result(name, "scp", "sine"), t3.result(name, "slsqp", "sine")
        pair(ax, scp, sl)
        title = f"{name}: sine guess {_metric(scp, 'path_length'):.3f} m"
        s2 = t3.result(name, "scp", "straight")
        s2l = t3.result(name, "slsqp", "straight")
        if s2.status == Status.CONVERGED and abs(s2.metrics["path_length"] - scp.metrics["path_length"]) > 1e-6:
            plotting.plot_trajectory(s2.problem, s2.trajectory, ax, label="SCP, straight guess", color="tab:green",
                                     show_obstacles=False)
            if s2l.status == Status.CONVERGED:
                plotting.plot_trajectory(s2l.problem, s2l.trajectory, ax, label="SLSQP, straight guess",
                                         color="tab:olive", linestyle="--", marker="x", show_obstacles=False,
                                         show_checked=False)
            title += f"\nstraight guess {s2.metrics['path_length']:.3f} m"
        ax.set_title(title, fontsize=9)
        tidy(ax, (-0.5, 10.5), (-0.5, 10.5))
    fig.suptitle("Figure 4 -- the four scenarios of Section 5.3 (preset tables2-5)")
    return _save(fig, out, "fig4_scenarios")


def fig5_speed(ctx: Context, t4: Table, out: str) -> list[str]:
    plt = _plt()
    xs = [c.value for c, m, _ in t4.results if m == "scp"]
    bis = ctx.analysis.get("min_v_max", {}).get("tables2-5")
    fig, axes = plt.subplots(1, 4, figsize=(21, 5.6), layout="constrained")
    _metric_panel(axes[0], t4, xs, "path_length", "path_length", "path length [m]")
    _metric_panel(axes[1], t4, xs, "max_speed", "max_speed", "max speed used [m/step]")
    axes[1].plot(xs, xs, color="tab:red", lw=0.8, ls="--", label="v_max")
    for ax in axes[:2]:
        if bis:
            ax.axvspan(min(xs) - 0.05, bis["lower"], color="tab:red", alpha=0.12, label="certified infeasible")
            ax.axvline(bis["upper"], color="tab:green", lw=0.9, label=f"SCP feasible from {bis['upper']:.4f}")
        ax.set_xlabel("v_max [m/step]")
        ax.set_title("table rows (missing points: no converged solution, e.g. certified infeasible)", fontsize=9)
        ax.legend(fontsize=7)
    ax = axes[2]
    if bis:
        lo, hi = bis["lower"] - 0.01, max(bis["upper"] + 0.01, 2.5)
        tr = sorted((r for r in bis["trials"] if lo <= r["v_max"] <= hi), key=lambda r: r["v_max"])
        fv = [r["v_max"] for r in tr if r["status"] == "converged"]
        ax.plot(fv, [r["max_speed"] for r in tr if r["status"] == "converged"], "o", color="tab:blue",
                label="SCP converged: max speed used")
        nv = [r["v_max"] for r in tr if r["status"] != "converged"]
        ax.plot(nv, nv, "x", color="tab:red", ms=8, label="SCP not converged (no point)")
        grid = np.linspace(lo, hi, 50)
        ax.plot(grid, grid, color="tab:red", lw=0.8, ls="--", label="v_max")
        ax.axvspan(lo, bis["lower"], color="tab:red", alpha=0.12, label=f"certified infeasible (< {bis['lower']:.4f})")
        ax.axvspan(bis["lower"], bis["upper"], color="0.6", alpha=0.3, label="undecided")
        ax.set_xlim(lo, hi)
        ax.set_xlabel("v_max [m/step]")
        ax.set_ylabel("max speed used [m/step]")
        ax.set_title("zoom: bisection for the smallest feasible v_max", fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    ax = axes[3]
    if 2.5 in xs:
        pair(ax, t4.result(2.5, "scp"), t4.result(2.5, "slsqp"))
    if bis:
        vm = bis["upper"]
        best = next((r for k, r in ctx.results.items() if ctx.labels[k].get("table") == "bisection"
                     and ctx.labels[k].get("preset") == "tables2-5" and ctx.labels[k].get("value") == vm
                     and r.status == Status.CONVERGED), None)
        if best is not None:
            plotting.plot_trajectory(best.problem, best.trajectory, ax, label=f"SCP at v_max={vm:.4f}",
                                     color="tab:green", show_obstacles=False, linestyle="-.")
    ax.set_title("v_max = 2.5 (SCP, SLSQP) and the smallest v_max SCP solved", fontsize=9)
    tidy(ax, (2.0, 8.0), (2.0, 8.0))
    fig.suptitle("Figure 5 -- speed limit (preset tables2-5, T=6, beta=0.1)")
    return _save(fig, out, "fig5_speed")


def _save(fig: Any, out: str, name: str) -> list[str]:
    paths = plotting.save(fig, os.path.join(out, name))
    _plt().close(fig)
    return paths
