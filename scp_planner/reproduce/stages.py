"""The reproduction's stages, each ``run(ctx, out) -> list of written paths``.

The thin scripts in ``experiments/`` call these; ``scp-planner reproduce`` runs
the scripts in :data:`ORDER` in one process so each solve happens once.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from typing import Any

from scp_planner.model.scenarios import PRESETS, SCENARIOS, scenario
from scp_planner.reproduce import analysis, figures, paper
from scp_planner.reproduce.context import Context
from scp_planner.reproduce.tables import table
from scp_planner.verify.result import Status

ORDER = ("table1_beta", "table2_steps", "table3_scenarios", "table4_speed", "figures", "future_work", "report")


def _table_stage(name: str) -> Callable[[Context, str], list[str]]:
    def run(ctx: Context, out: str) -> list[str]:
        return table(ctx, name).write(out)

    run.__name__ = f"run_{name}"
    run.__doc__ = f"Solve and write ``{name}.csv`` and ``{name}.md``."
    return run


run_table1_beta = _table_stage("table1_beta")
run_table2_steps = _table_stage("table2_steps")
run_table3_scenarios = _table_stage("table3_scenarios")
run_table4_speed = _table_stage("table4_speed")


def ensure_analysis(ctx: Context) -> dict[str, Any]:
    """Compute (once) every number the report and figures need beyond the tables."""
    A = ctx.analysis
    if A.get("_done"):
        return A
    for name in ("table1_beta", "table2_steps", "table3_scenarios", "table4_speed"):
        table(ctx, name)
    t1 = table(ctx, "table1_beta")
    base = SCENARIOS["baseline"]
    (c, r), = base["obstacles"]
    A["tangent_arc"] = {
        "radius": r, "length": analysis.tangent_arc_length(base["start"], base["goal"], c, r),
        "radius_with_margin": r + PRESETS["tables2-5"]["collision"].margin,
        "length_with_margin": analysis.tangent_arc_length(
            base["start"], base["goal"], c, r + PRESETS["tables2-5"]["collision"].margin),
        "straight": math.dist(base["start"], base["goal"]),
    }
    A["formulations"] = analysis.formulations(ctx)
    A["equal_cost_family"] = {}
    for case, m, res in t1.results:
        if m == "scp" and res.status == Status.CONVERGED:
            A["equal_cost_family"][str(case.value)] = analysis.equal_cost_family(case.problem, res.trajectory)
    A["min_v_max"] = {p: analysis.min_feasible_v_max(ctx, p) for p in PRESETS}
    # Table 1's iteration counts with the published script's own SLSQP setup (finite differences, squared rows)
    A["published_slsqp"] = {str(case.value): analysis.published_style_slsqp(case.problem)
                            for case, m, _ in t1.results if m == "scp"}
    # the 36% claim under both presets that matter (beta 0.01 vs 1.0, T=6)
    drops = {}
    ctx.expect(8, "acceleration drop")
    for preset in ("table1", "tables2-5"):
        for method in ("scp", "slsqp"):
            lo = ctx.solve(scenario("baseline", preset, beta=0.01), method, table="accel_drop", value=0.01)
            hi = ctx.solve(scenario("baseline", preset, beta=1.0), method, table="accel_drop", value=1.0)
            ok = lo.status == Status.CONVERGED and hi.status == Status.CONVERGED
            drops[f"{preset}/{method}"] = {
                "converged": ok,
                "peak": [lo.metrics["peak_acceleration"], hi.metrics["peak_acceleration"]],
                "sum": [lo.metrics["sum_acceleration"], hi.metrics["sum_acceleration"]],
                "path": [lo.metrics["path_length"], hi.metrics["path_length"]],
                "peak_drop_percent": analysis.percent_drop(lo.metrics["peak_acceleration"], hi.metrics["peak_acceleration"]),
                "sum_drop_percent": analysis.percent_drop(lo.metrics["sum_acceleration"], hi.metrics["sum_acceleration"]),
                "path_increase_percent": -analysis.percent_drop(lo.metrics["path_length"], hi.metrics["path_length"]),
            }
    A["accel_drop"] = drops
    A["paper_claims"] = paper.CLAIMS
    A["_done"] = True
    return A


def run_figures(ctx: Context, out: str) -> list[str]:
    """Draw the five figures (PNG + SVG)."""
    ensure_analysis(ctx)
    t = {n: table(ctx, n) for n in ("table1_beta", "table2_steps", "table3_scenarios", "table4_speed")}
    paths: list[str] = []
    paths += figures.fig1_trajectories_beta(ctx, t["table1_beta"], out)
    paths += figures.fig2_metrics_beta(ctx, t["table1_beta"], out)
    paths += figures.fig3_steps(ctx, t["table2_steps"], out)
    paths += figures.fig4_scenarios(ctx, t["table3_scenarios"], out)
    paths += figures.fig5_speed(ctx, t["table4_speed"], out)
    return paths


def run_future_work(ctx: Context, out: str) -> list[str]:
    """The paper's Section 7.2: a moving obstacle (fig6) and three robots planned together (fig7)."""
    from scp_planner.viz.team_plots import future_work_figures

    done = future_work_figures(out, animations=True)
    ctx.analysis["future_work"] = {k: v for k, v in done.items() if k != "files"}
    return list(done["files"])


def run_report(ctx: Context, out: str) -> list[str]:
    """Write ``REPORT.md`` from the numbers computed in this run."""
    from scp_planner.reproduce.report import render

    ensure_analysis(ctx)
    os.makedirs(out, exist_ok=True)
    path = os.path.join(out, "REPORT.md")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(render(ctx))
    return [path]


STAGES: dict[str, Callable[[Context, str], list[str]]] = {
    "table1_beta": run_table1_beta,
    "table2_steps": run_table2_steps,
    "table3_scenarios": run_table3_scenarios,
    "table4_speed": run_table4_speed,
    "figures": run_figures,
    "future_work": run_future_work,
    "report": run_report,
}


# ---------------------------------------------------------------------- the run record
def versions() -> dict[str, str]:
    """Versions of Python, the platform and the numerical packages used."""
    import platform
    from importlib import metadata

    v = {"python": platform.python_version(), "platform": platform.platform()}
    for pkg in ("scp_planner", "numpy", "scipy", "cvxpy", "clarabel", "osqp", "matplotlib", "tqdm"):
        try:
            v[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            v[pkg] = "not installed"
    return v


def record(ctx: Context, config: dict) -> dict:
    """The JSON record: config, versions, stages, analysis and every result's ``to_dict()``."""
    from scp_planner.verify.result import jsonable

    analysis_out = {k: v for k, v in ctx.analysis.items() if not k.startswith("_")}
    return jsonable({
        "config": config,
        "versions": versions(),
        "stages": ctx.stages,
        "wall_time_s": ctx.elapsed,
        "n_solves": len(ctx.results),
        "analysis": analysis_out,
        "results": [{"label": ctx.labels[k], "result": r.to_dict()} for k, r in ctx.results.items()],
    })


def write_record(ctx: Context, out: str, config: dict, filename: str = "record.json") -> str:
    os.makedirs(out, exist_ok=True)
    path = os.path.join(out, filename)
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(record(ctx, config), fh, indent=1)
    return path
