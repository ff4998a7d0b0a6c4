"""The paper's future work (Section 7.2), done: fig6 (a moving obstacle) and fig7 (three robots).

The solves happen here; :mod:`scp_planner.viz.team_plots` only draws.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from scp_planner.api import solve
from scp_planner.geometry.moving import timing_guesses
from scp_planner.model.problem import Problem
from scp_planner.model.scenarios import scenario
from scp_planner.model.team import MultiProblem, multi_scenario
from scp_planner.verify.metrics import checked_points
from scp_planner.verify.result import Result
from scp_planner.verify.team_result import MultiResult
from scp_planner.viz.plotting import save
from scp_planner.viz.team_plots import ROBOT_COLORS, add_time_colorbar, animate, figure_legend, plot_plan, position_at

TIMING_CLASSES = ("ahead", "behind")


def future_work_figures(out_dir: str, *, animations: bool = True) -> dict[str, Any]:
    """Write ``fig6_moving_obstacle`` and ``fig7_multi_robot`` (PNG + SVG, and GIFs when
    ``animations``) into ``out_dir``; returns the paths and the numbers shown.

    fig6: scenario ``crossing`` -- the two time-dependent local optima (pass behind / in
    front of the mover) found by SCP, and their clearance over time.
    fig7: scenario ``swap3`` -- each robot planned alone (collides) vs. planned together.
    """
    os.makedirs(out_dir, exist_ok=True)
    pb = scenario("crossing")
    guesses = timing_guesses(pb)
    runs = {key: solve(pb, method="scp", guess=guesses[key]) for key in TIMING_CLASSES}
    best = min(runs, key=lambda k: runs[k].objective)
    out: dict[str, Any] = {"files": fig6_moving_obstacle(pb, runs, best, out_dir)}
    out["fig6"] = {k: {"objective": r.objective, "status": r.status.value,
                       "stationarity": r.kkt.stationarity} for k, r in runs.items()}

    mp = multi_scenario("swap3")
    joint = solve(mp, method="scp")
    alone = solve(mp, method="independent")
    out["files"] += fig7_multi_robot(mp, joint, alone, out_dir)
    out["fig7"] = {"joint": {"objective": joint.objective, "status": joint.status.value,
                             "min_pair_distance_checked": joint.metrics["min_pair_distance_checked"],
                             "min_pair_distance_continuous": joint.metrics["min_pair_distance_continuous"],
                             "separation": mp.separation},
                   "alone": {"objective": alone.objective, "status": alone.status.value,
                             "min_pair_distance_checked": alone.metrics["min_pair_distance_checked"]}}
    if animations:
        out["files"].append(animate(pb, runs[best].trajectory, os.path.join(out_dir, "fig6_moving_obstacle.gif")))
        out["files"].append(animate(mp, joint.trajectories, os.path.join(out_dir, "fig7_multi_robot.gif")))
    return out


# ---------------------------------------------------------------------- fig6: moving obstacle
def fig6_moving_obstacle(pb: Problem, runs: dict[str, Result], best: str, out_dir: str) -> list[str]:
    """Both timing classes' plans and their clearance over time; returns the PNG and SVG paths."""
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 3, figsize=(17, 5.6), gridspec_kw={"width_ratios": [1, 1, 1.05]})
    how = {"ahead": "crosses the mover's track before it arrives", "behind": "crosses the track after it passed"}
    for ax, key in zip(axs[:2], TIMING_CLASSES):
        r = runs[key]
        tag = "best" if key == best else "other local optimum"
        plot_plan(pb, r.trajectory, ax, labels=["robot (SCP; waypoint fill = time)"], legend="none",
                  title=f"{how[key]}: J = {r.objective:.4f} ({tag})\n{r.status.value}, min clearance "
                        f"{r.metrics['min_clearance_checked']:.3f} m at checked points, KKT {r.kkt.stationarity:.0e}")
    add_time_colorbar(axs[1], pb.steps)
    _clearance_panel(axs[2], pb, runs)
    fig.suptitle("Moving obstacle c(t) = c0 + v t: pass behind it or in front of it (two KKT points)", fontsize=12)
    figure_legend(fig, axs[0], ncol=4)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    paths = save(fig, os.path.join(out_dir, "fig6_moving_obstacle"))
    plt.close(fig)
    return paths


def _clearance_panel(ax: Any, pb: Problem, runs: dict[str, Result]) -> None:
    """Distance to the mover minus (r + margin) against time, dense and at the checked points."""
    o = pb.obstacles[0]
    tt = np.linspace(0, pb.steps, 40 * pb.steps + 1)
    for key, ls in zip(TIMING_CLASSES, ("-", "--")):
        P = runs[key].trajectory
        d = np.array([np.linalg.norm(position_at(P, t) - o.center_at(t)) for t in tt]) - o.radius - pb.collision.margin
        (ln,) = ax.plot(tt, d, ls, lw=1.6, label=f"from '{key}' guess (J = {runs[key].objective:.3f})")
        cp_, ct = checked_points(pb, P)
        dc = np.linalg.norm(cp_ - o.center_at(ct), axis=1) - o.radius - pb.collision.margin
        ax.plot(ct, dc, "o", ms=3.5, color=ln.get_color(), label=f"checked points ('{key}')")
    ax.axhline(0, color="tab:red", lw=1, label="r + margin")
    ax.set_ylim(-0.1, 1.5)
    for t in range(pb.steps + 1):
        ax.axvline(t, color="0.85", lw=0.6, zorder=0)
    ax.set_xlabel("time step t")
    ax.set_ylabel("distance to moving obstacle - (r + margin) [m]")
    ax.set_title("clearance over time (zoom; dots = the 4 checked points per step)", fontsize=10)
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8)


# ---------------------------------------------------------------------- fig7: three robots
def fig7_multi_robot(mp: MultiProblem, joint: MultiResult, alone: MultiResult, out_dir: str) -> list[str]:
    """The robots planned alone and together, and their pair distances; returns the PNG and SVG paths."""
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 3, figsize=(18, 5.8), gridspec_kw={"width_ratios": [1, 1, 1.05]})
    plot_plan(mp, alone.trajectories, axs[0], legend="none",
              title=f"each robot planned alone: J = {alone.objective:.3f}\n"
                    f"min pair distance {alone.metrics['min_pair_distance_checked']:.3f} m < d = {mp.separation:g} m "
                    f"(collision)\n{_closest(alone)}")
    plot_plan(mp, joint.trajectories, axs[1], legend="none",
              title=f"planned together (SCP): {joint.status.value}, J = {joint.objective:.3f}, "
                    f"KKT {joint.kkt.stationarity:.0e}\nmin pair distance {joint.metrics['min_pair_distance_checked']:.3f} m "
                    f"at the checked points (sampled model)\n{_closest(joint)}")
    figure_legend(fig, axs[1])
    add_time_colorbar(axs[1], mp.steps)
    _pair_distance_panel(axs[2], mp, joint, alone)
    fig.suptitle("Three robots (swap + crossing) around the baseline obstacle", fontsize=12)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    paths = save(fig, os.path.join(out_dir, "fig7_multi_robot"))
    plt.close(fig)
    return paths


def _closest(res: MultiResult) -> str:
    a, b, t = res.metrics["closest_pair"]
    return (f"dotted discs (diameter d): closest approach, robots {a}-{b} "
            f"{res.metrics['min_pair_distance_continuous']:.2f} m at t = {t:.2f}")


def _pair_distance_panel(ax: Any, mp: MultiProblem, joint: MultiResult, alone: MultiResult) -> None:
    """Every pair's distance against time, planned alone (dashed) and together (solid)."""
    tt = np.linspace(0, mp.steps, 40 * mp.steps + 1)
    for res, ls, name in ((alone, "--", "alone"), (joint, "-", "together")):
        P = res.trajectories
        for a in range(mp.n_robots):
            for b in range(a + 1, mp.n_robots):
                d = [np.linalg.norm(position_at(P[a], t) - position_at(P[b], t)) for t in tt]
                ax.plot(tt, d, ls, lw=1.5, color=ROBOT_COLORS[(a + b + 2) % len(ROBOT_COLORS)],
                        label=f"pair {a}-{b} ({name})")
    ax.axhline(mp.separation, color="tab:red", lw=1, label=f"separation d = {mp.separation:g} m")
    ax.set_ylim(bottom=0)
    ax.set_xlabel("time step t")
    ax.set_ylabel("pair distance [m]")
    ax.set_title("pairwise distance over time", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
